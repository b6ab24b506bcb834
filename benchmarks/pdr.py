"""Pedestrian dead reckoning with a foot-mounted IMU: ZUPT and ActionSLAM on real and simulated walks.

    .venv/bin/python benchmarks/pdr.py [--datasets ../shared/datasets] [--quick]

1. Hallway walks (foot-imu/hallway, 8 walks with a ground-truth footprint per stride): every searched
   parameter chosen by leave-one-walk-out (h4lo_actionslam.selection): each walk's figure comes from
   the set chosen on the other 7. Error at every annotated stride: the INS position at that sample
   against GCP_wcf, both moved to the first footprint and rotated by the heading fitted on the first
   3 strides; mean, final and final as % of the distance; the authors' reconstruction (traj_wcf)
   scored the same way. Also: the set chosen on all 8 walks (it must equal the plugin defaults) and
   its in-sample figures, and the defaults with drift control switched off (ZARU, HDE).
   ``--wide-grid`` searches the names set by design too (the defaults do not).
2. Nontraining walks (foot-imu/nontraining, 20 walks with annotated stride ends, seen by no choice):
   stride precision, recall and F1 of the default stance phases.
3. Vicon trials (foot-imu/vicon): horizontal RMSE against gt after one rigid 2D fit per trial, with
   the defaults for every trial; our flags against the dataset's per-trial tuned zv_shoe_opt.
4. x-io closed loops (foot-imu/xio, 400 Hz, another sensor): distance from the start at the end.
5. Drift control alone and together: plain ZUPT, HDE, ActionSLAM's landmarks, both (ActionSLAM's
   figures averaged over 5 particle-filter seeds); on hallway walks with 3 s standing-still events
   injected where the walk passes again within 0.6 m of an earlier footprint (as recorded and with
   a vertical gyro bias of ±0.002 rad/s added after the first 10 s, so that the first rest cannot
   learn it), and on simulated 2-floor walks (h4lo.simulate, synthetic foot IMU with a 0.002 rad/s
   vertical gyro bias after the first 10 s). Mean error (own 3-stride heading fit) and ATE (rigid 2D
   fit of the whole path).
6. Speed: the compiled filter loop against its own Python source; the particle filter with 1,000
   particles over a 100 m walk, pinned to one core.

Prints the figures and ends with one JSON line.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.io as sio  # noqa: E402

from h4lo.geometry import read_tum  # noqa: E402
from h4lo.session import Session  # noqa: E402
from h4lo.stage import no_progress  # noqa: E402
from h4lo_actionslam import eskf  # noqa: E402
from h4lo_actionslam.actions import recognise  # noqa: E402
from h4lo_actionslam.deadreckoning import dead_reckon  # noqa: E402
from h4lo_actionslam.evaluation import AnnotatedWalk, f1_score, stride_errors, walk_errors  # noqa: E402
from h4lo_actionslam.importer import read_mat, read_recording  # noqa: E402
from h4lo_actionslam.ins import filter_inputs, run_ins  # noqa: E402
from h4lo_actionslam.plugin import ActionSlam, ActionSlamParams, ZuptParams  # noqa: E402
from h4lo_actionslam.rbpf import ParticleFilter  # noqa: E402
from h4lo_actionslam.selection import GRID, WIDE_GRID, WalkCosts, changes, choose, leave_one_out, replace_path  # noqa: E402
from h4lo_actionslam.synth import add_foot_imu  # noqa: E402
from h4lo_actionslam.units import to_si  # noqa: E402
from h4lo_actionslam.zupt import detect, runs  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULTS = ActionSlamParams()
DRIFT_CONTROL = {"zupt": (False, 0), "HDE": (False, 4), "landmarks": (True, 0), "both": (True, 4)}


def counts_f1(rows: list[dict]) -> dict:
    return {k: round(v, 4) for k, v in f1_score(*(sum(r[k] for r in rows) for k in
                                                  ("found", "annotated", "detected"))).items()}


def without(params: ZuptParams, zaru: bool = True, hde: bool = True) -> ZuptParams:
    """The parameters with ZARU and/or HDE switched off."""
    if not zaru:
        params = replace_path(params, "ins.zaru", False)
    if not hde:
        params = replace_path(params, "ins.hde.directions", 0)
    return params


# -- 1. hallway walks: leave-one-walk-out -------------------------------------------------------
def hallway_walks(data: Path) -> tuple[list[AnnotatedWalk], dict]:
    walks, authors = [], {}
    for f in sorted((data / "foot-imu" / "hallway").glob("*_LLIO.mat")):
        rec = read_mat(f)
        name = f.stem.split("_")[1]
        walks.append(AnnotatedWalk(name, rec.t, rec.acc, rec.gyro, rec.extras["strides"], rec.extras["gcp"]))
        authors[name] = stride_errors(rec.extras["authors"], rec.extras["gcp"])
    return walks, authors


def hallway(data: Path, grid: dict[str, tuple]) -> tuple[list[dict], dict]:
    walks, authors = hallway_walks(data)
    costs = WalkCosts(walks)
    t0 = time.process_time()
    chosen = choose(costs, [w.name for w in walks], grid)
    folds = leave_one_out(costs, grid)
    seconds = time.process_time() - t0
    defaults = ZuptParams(detector=DEFAULTS.detector, ins=DEFAULTS.ins)
    rows = []
    for w in walks:
        loo, inside = costs.errors(folds[w.name], w.name), costs.errors(defaults, w.name)
        ablations = {label: walk_errors(w, p.detector, p.ins)["mean"] for label, p in
                     (("no_zaru", without(defaults, zaru=False)), ("no_hde", without(defaults, hde=False)),
                      ("neither", without(defaults, zaru=False, hde=False)))}
        rows.append({"walk": w.name, "strides": len(w.strides), "distance_m": round(loo["distance"], 1),
                     "loo_mean_m": round(loo["mean"], 3), "loo_final_m": round(loo["final"], 3),
                     "loo_final_pct": round(loo["final_pct"], 2),
                     "default_mean_m": round(inside["mean"], 3), "default_final_pct": round(inside["final_pct"], 2),
                     **{f"default_{k}_mean_m": round(v, 3) for k, v in ablations.items()},
                     "authors_mean_m": round(authors[w.name]["mean"], 3),
                     "authors_final_pct": round(authors[w.name]["final_pct"], 2),
                     "loo_found": loo["found"], "loo_detected": loo["detected"],
                     "fold_changes": changes(folds[w.name], chosen)})
    summary = {
        "loo_mean_error_m": round(float(np.mean([r["loo_mean_m"] for r in rows])), 3),
        "loo_median_final_pct": round(float(np.median([r["loo_final_pct"] for r in rows])), 2),
        "loo_stride_f1": counts_f1([costs.errors(folds[w.name], w.name) for w in walks]),
        "default_mean_error_m": round(float(np.mean([r["default_mean_m"] for r in rows])), 3),
        "default_median_final_pct": round(float(np.median([r["default_final_pct"] for r in rows])), 2),
        **{f"default_{k}_mean_error_m": round(float(np.mean([r[f"default_{k}_mean_m"] for r in rows])), 3)
           for k in ("no_zaru", "no_hde", "neither")},
        "authors_mean_error_m": round(float(np.mean([r["authors_mean_m"] for r in rows])), 3),
        "authors_median_final_pct": round(float(np.median([r["authors_final_pct"] for r in rows])), 2),
        "grid_names": len(grid), "chosen_on_all_equals_defaults": not changes(chosen, defaults),
        "chosen_on_all_differs": changes(chosen, defaults),
        "selection_cpu_s": round(seconds, 1), "parameter_sets_tried": costs.tried(),
    }
    return rows, summary


# -- 2. nontraining walks: stride detection -------------------------------------------------------
def nontraining(data: Path) -> tuple[list[dict], dict]:
    rows = []
    for f in sorted((data / "foot-imu" / "nontraining").glob("*.mat")):
        m = sio.loadmat(f)
        walk = AnnotatedWalk(f.stem.split("_")[1], m["timestamps"].ravel(), m["imu_data"][:, :3],
                             m["imu_data"][:, 3:], m["strideIndex"].ravel().astype(np.int64))
        rows.append({"walk": walk.name, **walk_errors(walk, DEFAULTS.detector, DEFAULTS.ins)})
    return rows, {"walks": len(rows), **counts_f1(rows)}


# -- 3. Vicon trials ------------------------------------------------------------------------------
def fit_2d(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Rigid 2D (rotation about z + translation) least-squares fit of est onto gt."""
    ce, cg = est.mean(axis=0), gt.mean(axis=0)
    u, _, vt = np.linalg.svd((est - ce).T @ (gt - cg))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, d]) @ u.T
    return (est - ce) @ R.T + cg


def rmse_2d(est: np.ndarray, gt: np.ndarray) -> float:
    e = fit_2d(est, gt) - gt
    return float(np.sqrt((e**2).sum(axis=1).mean()))


def vicon(data: Path, quick: bool) -> tuple[list[dict], dict]:
    rows = []
    files = sorted((data / "foot-imu" / "vicon").glob("*.mat"))
    for f in files[::4] if quick else files:
        m = sio.loadmat(f)
        imu, t, gt = m["imu"], m["ts"].ravel(), m["gt"][:, :2] * np.array([1.0, -1.0])
        ref = m["zv_shoe_opt"].ravel().astype(bool)
        track = dead_reckon(t, imu[:, :3], imu[:, 3:], DEFAULTS.detector, DEFAULTS.ins, f.name)
        a = track.start
        tuned = run_ins(t, imu[:, :3], imu[:, 3:], ref, params=without(DEFAULTS, zaru=False, hde=False).ins)
        zv = track.zv
        rows.append({
            "trial": f.stem, "rmse_m": round(rmse_2d(track.ins.position[:, :2], gt[a:]), 4),
            "no_hde_rmse_m": round(rmse_2d(dead_reckon(t, imu[:, :3], imu[:, 3:], DEFAULTS.detector,
                                                       without(DEFAULTS, hde=False).ins).ins.position[:, :2], gt[a:]), 4),
            "zv_shoe_opt_rmse_m": round(rmse_2d(tuned.position[:, :2], gt), 4),
            "authors_shoe_rmse_m": float(m["trial_error"].ravel()[0]),
            "zv_agreement": round(float((zv == ref).mean()), 4),
            "zv_precision": round(float((zv & ref).sum() / max(zv.sum(), 1)), 4),
            "zv_recall": round(float((zv & ref).sum() / max(ref.sum(), 1)), 4),
            "stances": int(len(runs(track.stance)[0])), "stances_ref": int(len(runs(ref)[0]))})
    keys = ("rmse_m", "no_hde_rmse_m", "zv_shoe_opt_rmse_m", "authors_shoe_rmse_m", "zv_agreement")
    summary = {f"mean_{k}": round(float(np.mean([r[k] for r in rows])), 4) for k in keys}
    summary["trials"] = len(rows)
    return rows, summary


# -- 4. x-io closed loops -------------------------------------------------------------------------------
def xio(data: Path) -> list[dict]:
    rows = []
    for f in sorted((data / "foot-imu" / "xio").glob("*.csv")):
        rec = read_recording(f)
        acc, gyro = to_si(rec.acc, rec.gyro, rec.acc_unit, rec.gyro_unit, str(f))
        keep = np.concatenate([[True], np.diff(rec.t) > 0])  # the files repeat timestamps
        for label, params in (("defaults", DEFAULTS), ("no_hde", without(DEFAULTS, hde=False)),
                              ("neither", without(DEFAULTS, zaru=False, hde=False))):
            track = dead_reckon(rec.t[keep], acc[keep], gyro[keep], params.detector, params.ins, f.name)
            xy = track.steps.position[:, :2]
            distance = float(track.steps.length.sum())
            rows.append({"walk": f.stem, "variant": label, "steps": len(xy), "distance_m": round(distance, 1),
                         "end_error_m": round(float(np.linalg.norm(xy[-1] - xy[0])), 3),
                         "end_error_pct": round(float(100 * np.linalg.norm(xy[-1] - xy[0]) / distance), 2)})
    return rows


# -- 5. drift control alone and together ------------------------------------------------------------
def at_times(tum_text: str, t: np.ndarray, tmp: Path) -> np.ndarray:
    """Positions of the steps nearest in time to ``t``."""
    tmp.write_text(tum_text)
    traj = read_tum(tmp)
    idx = np.argmin(np.abs(traj.t[None, :] - t[:, None]), axis=1)
    return traj.xy[idx]


def write_walk(path: Path, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> Session:
    """A session holding only a foot IMU (for walks modified in memory)."""
    s = Session.create(path, path.name, notes="benchmark walk")
    s.write_table("foot_imu", {"t": t, "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2],
                               "gx": gyro[:, 0], "gy": gyro[:, 1], "gz": gyro[:, 2]}, raw=[])
    return Session.open(path)


def drift_control(session: Session, t_eval: np.ndarray, truth: np.ndarray, tmp: Path, seeds=range(5)) -> dict:
    """Errors at ``t_eval`` of plain ZUPT, HDE, landmarks and both: the mean error with each path
    aligned on its own first 3 strides, and the ATE (mean error after a rigid 2D fit of the whole
    path); ActionSLAM's figures are the means over the particle filter's ``seeds``."""
    out = {}
    for hde in (0, 4):
        params = replace_path(DEFAULTS, "ins.hde.directions", hde)
        results = [ActionSlam().run(session, replace_path(params, "filter.seed", s), no_progress) for s in seeds]
        for label, (landmarks, directions) in DRIFT_CONTROL.items():
            if directions != hde:
                continue
            paths = [at_times(r.files["trajectory.tum" if landmarks else "zupt.tum"], t_eval, tmp / "x.tum")
                     for r in (results if landmarks else results[:1])]
            out[f"{label}_mean_m"] = round(float(np.mean([stride_errors(p, truth)["mean"] for p in paths])), 3)
            out[f"{label}_ate_m"] = round(float(np.mean([ate(p, truth) for p in paths])), 3)
        out.setdefault("still_found", results[0].summary["actions"]["still"])
        out.setdefault("landmarks", results[0].summary["landmarks"])
    return out


def ate(est: np.ndarray, truth: np.ndarray) -> float:
    """Mean error after one rigid 2D fit of the whole path (as evo's ATE)."""
    return float(np.linalg.norm(fit_2d(est, truth) - truth, axis=1).mean())


def revisits(gcp: np.ndarray, radius: float = 1.2, min_gap: int = 8) -> list[tuple[int, int]]:
    """Pairs (earlier, later) of strides whose footprints are within ``radius``, greedily disjoint."""
    d = np.linalg.norm(gcp[:, None] - gcp[None], axis=2)
    n = len(gcp)
    later = np.arange(n)[None, :] - np.arange(n)[:, None] >= min_gap
    cand = sorted((d[i, j], i, j) for i, j in zip(*np.nonzero(later & (d < radius))))
    used: set[int] = set()
    pairs = []
    for _, i, j in cand:
        if not ({i, j} | {i + 1, i - 1, j + 1, j - 1}) & used:
            pairs.append((int(i), int(j)))
            used |= {i, j}
    return pairs


def inject_stops(t, acc, gyro, stride_idx, where, seconds=3.0):
    """Insert ``seconds`` of standing still at the stance nearest each chosen stride.

    A standing foot is stiller than a stance within the gait: the inserted samples keep the stance's
    mean specific force (the foot's attitude there) and add the sensor's own noise, taken from the
    recording's initial rest (its first second, mirrored to fill the time)."""
    starts, ends = runs(detect(acc, gyro, 200.0, DEFAULTS.detector).stance)
    dt = float(np.median(np.diff(t)))
    rest = np.arange(min(200, max(stride_idx[0] - 50, 20)))
    n = int(round(seconds / dt))
    fill = np.resize(np.concatenate([rest, rest[::-1]]), n)
    noise_acc = acc[fill] - acc[rest].mean(axis=0)
    pieces_t, pieces_a, pieces_g, shift = [], [], [], np.zeros(len(t))
    cut = 0
    for k in sorted(where):
        s = stride_idx[k]
        r = int(np.argmin(np.abs((starts + ends) / 2 - s)))
        a, b = starts[r], ends[r]
        mid = slice(a + (b - a) // 3, max(b - (b - a) // 3, a + (b - a) // 3 + 1))
        pieces_t.append(t[cut:b] + shift[cut:b])
        pieces_a.append(acc[cut:b])
        pieces_g.append(gyro[cut:b])
        pieces_t.append(t[b - 1] + shift[b - 1] + dt * np.arange(1, n + 1))
        pieces_a.append(acc[mid].mean(axis=0) + noise_acc)
        pieces_g.append(gyro[fill])
        shift[b:] += n * dt
        cut = b
    pieces_t.append(t[cut:] + shift[cut:])
    pieces_a.append(acc[cut:])
    pieces_g.append(gyro[cut:])
    return np.concatenate(pieces_t), np.concatenate(pieces_a), np.concatenate(pieces_g), shift


def summarise(rows: list[dict], key: str) -> dict:
    out = {}
    for variant in dict.fromkeys(r[key] for r in rows):
        sel = [r for r in rows if r[key] == variant]
        out[variant] = {f"{k}_{m}_m": round(float(np.mean([r[f"{k}_{m}_m"] for r in sel])), 3)
                        for k in DRIFT_CONTROL for m in ("mean", "ate")}
    return out


def injected(data: Path, tmp: Path, radius: float = 0.6, bias: float = 0.002) -> tuple[list[dict], dict]:
    rows = []
    for f in sorted((data / "foot-imu" / "hallway").glob("*_LLIO.mat")):
        rec = read_mat(f)
        gcp, idx = rec.extras["gcp"], rec.extras["strides"]
        pairs = revisits(gcp, radius)
        if not pairs:
            continue
        where = [k for p in pairs for k in p]
        t, acc, gyro, shift = inject_stops(rec.t, rec.acc, rec.gyro, idx, where)
        up = acc[:100].mean(axis=0)
        up = up / np.linalg.norm(up)
        late = (t > t[0] + 10.0)[:, None]  # after the first rest: ZARU there cannot learn it
        for variant, g in (("recorded", gyro), (f"gyro bias +{bias} rad/s from 10 s", gyro + late * bias * up),
                           (f"gyro bias -{bias} rad/s from 10 s", gyro - late * bias * up)):
            s = write_walk(tmp / f"inj-{f.stem}-{len(rows)}", t, acc, g)
            rows.append({"walk": f.stem.split("_")[1], "variant": variant, "events": len(where),
                         "max_pair_distance_m": round(float(max(np.linalg.norm(gcp[i] - gcp[j]) for i, j in pairs)), 2),
                         **drift_control(s, rec.t[idx] + shift[idx], gcp, tmp)})
    return rows, {"radius_m": radius, "walks": len({r["walk"] for r in rows}), **summarise(rows, "variant")}


def simulated(tmp: Path, seeds: list[int]) -> tuple[list[dict], dict]:
    from h4lo.simulate import simulate_session

    rows = []
    for seed in seeds:
        path = tmp / f"sim{seed}"
        simulate_session(path, seed=seed, floors=2, minutes=4.0)
        add_foot_imu(Session.open(path), seed=seed, gyro_bias=(0.0, 0.0, 0.002), bias_from_s=10.0)
        s = Session.open(path)
        gt = s.read_trajectory("ground_truth")
        steps_t = dead_reckon(*_imu(s), DEFAULTS.detector, DEFAULTS.ins).steps.t
        truth = np.column_stack([np.interp(steps_t, gt.t, gt.xy[:, 0]), np.interp(steps_t, gt.t, gt.xy[:, 1])])
        rows.append({"seed": seed, "steps": len(steps_t), "variant": "simulated", **drift_control(s, steps_t, truth, tmp)})
    return rows, {"walks": len(rows), **summarise(rows, "variant")["simulated"]}


def _imu(session: Session) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    table = session.read_table("foot_imu")
    return (table["t"], np.column_stack([table["ax"], table["ay"], table["az"]]),
            np.column_stack([table["gx"], table["gy"], table["gz"]]))


# -- 6. speed -----------------------------------------------------------------------------------------
def speed(data: Path) -> dict:
    """CPU time (one core) of the compiled filter loop and of its Python source on the same samples;
    the particle filter with 1,000 particles over real walk 37 (an action every 10th step)."""
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    except (AttributeError, OSError):
        pass
    rec = read_mat(data / "foot-imu" / "hallway" / "SensorConnectData_37_LLIO.mat")
    found = detect(rec.acc, rec.gyro, 200.0, DEFAULTS.detector)
    n = 2000
    args = filter_inputs(rec.t[:n], rec.acc[:n], rec.gyro[:n], found.zv[:n], found.stance[:n], found.rest[:n],
                         found.gyro_noise, DEFAULTS.ins)
    eskf.run_filter(*args)  # compiled (or loaded from the cache) before timing

    def cpu(fn, repeat):
        times = []
        for _ in range(repeat):
            t0 = time.process_time()
            fn(*args)
            times.append(time.process_time() - t0)
        return float(np.median(times))
    compiled, python = cpu(eskf.run_filter, 7), cpu(eskf.run_filter.py_func, 3)
    t0 = time.process_time()
    track = dead_reckon(rec.t, rec.acc, rec.gyro, DEFAULTS.detector, DEFAULTS.ins)
    t1 = time.process_time()
    labels = recognise(track.steps, DEFAULTS.actions)
    labels[::10] = "still"
    t2 = time.process_time()
    real = ParticleFilter(DEFAULTS.filter).run(track.steps, labels)
    t3 = time.process_time()
    return {"filter_loop_us_per_sample": round(1e6 * compiled / n, 2),
            "python_source_us_per_sample": round(1e6 * python / n, 1), "compiled_speedup": round(python / compiled, 1),
            "dead_reckoning_s": round(t1 - t0, 3), "samples": len(rec.t),
            "particles": DEFAULTS.filter.particles, "distance_m": round(float(track.steps.length.sum()), 1),
            "steps": len(track.steps), "actions": int((labels != "").sum()), "resamples": real.resamples,
            "particle_filter_s": round(t3 - t2, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=Path, default=REPO.parent / "shared" / "datasets")
    ap.add_argument("--quick", action="store_true", help="every 4th Vicon trial, one simulated walk")
    ap.add_argument("--wide-grid", action="store_true",
                    help="search the names set by design too (selection.WIDE_GRID; the defaults do not)")
    args = ap.parse_args()
    out: dict = {"benchmark": "pdr", "date": time.strftime("%Y-%m-%d", time.gmtime())}
    with tempfile.TemporaryDirectory(prefix="h4lo-pdr-") as d:
        tmp = Path(d)
        rows, out["hallway"] = hallway(args.datasets, WIDE_GRID if args.wide_grid else GRID)
        print("1. Hallway walks, leave-one-walk-out (error at each stride vs GCP_wcf, heading on the first 3)")
        print(f"{'walk':>4} {'strides':>7} {'dist m':>7} {'LOO mean':>8} {'LOO fin %':>9} {'def mean':>8} "
              f"{'no ZARU':>7} {'no HDE':>7} {'neither':>7} {'authors':>7} {'auth %':>6}  strides  fold's set differs in")
        for r in rows:
            print(f"{r['walk']:>4} {r['strides']:>7} {r['distance_m']:>7} {r['loo_mean_m']:>8.2f} {r['loo_final_pct']:>9.2f} "
                  f"{r['default_mean_m']:>8.2f} {r['default_no_zaru_mean_m']:>7.2f} {r['default_no_hde_mean_m']:>7.2f} "
                  f"{r['default_neither_mean_m']:>7.2f} {r['authors_mean_m']:>7.2f} {r['authors_final_pct']:>6.2f}  "
                  f"{r['loo_found']}/{r['strides']}/{r['loo_detected']}  {r['fold_changes']}")
        print("summary:", out["hallway"])
        rows, out["nontraining"] = nontraining(args.datasets)
        print("\n2. Nontraining walks: stride ends found / annotated / stance phases, default parameters")
        print("  ", "  ".join(f"{r['walk']} {r['found']}/{r['annotated']}/{r['detected']}" for r in rows))
        print("summary:", out["nontraining"])
        rows, out["vicon"] = vicon(args.datasets, args.quick)
        print("\n3. Vicon trials (horizontal RMSE after one rigid 2D fit; the defaults for every trial)")
        for r in rows:
            print(f"  {r['trial']}  {r['rmse_m']:.3f}  no HDE {r['no_hde_rmse_m']:.3f}  zv_shoe_opt {r['zv_shoe_opt_rmse_m']:.3f}"
                  f"  authors {r['authors_shoe_rmse_m']:.3f}  ZV agreement {r['zv_agreement']:.3f} (P {r['zv_precision']:.3f}"
                  f" R {r['zv_recall']:.3f}, {r['stances']}/{r['stances_ref']} stances)")
        print("summary:", out["vicon"])
        out["xio"] = xio(args.datasets)
        print("\n4. x-io closed loops (distance between the first and the last step)")
        for r in out["xio"]:
            print("  ", r)
        rows, out["injected"] = injected(args.datasets, tmp)
        print("\n5. Drift control alone and together: error at the strides, injected standing-still events")
        for r in rows:
            print("  ", r)
        print("summary:", out["injected"])
        rows, out["simulated"] = simulated(tmp, [1] if args.quick else [1, 2, 3])
        print("   simulated 2-floor walks (synthetic foot IMU, vertical gyro bias 0.002 rad/s after 10 s)")
        for r in rows:
            print("  ", r)
        print("summary:", out["simulated"])
        out["speed"] = speed(args.datasets)
        print("\n6. Speed (CPU time, one core):", out["speed"])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
