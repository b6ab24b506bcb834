"""Pedestrian dead reckoning with a foot-mounted IMU: ZUPT and ActionSLAM on real and simulated walks.

    .venv/bin/python benchmarks/pdr.py [--datasets ../shared/datasets] [--quick]

1. Hallway walks (foot-imu/hallway): position error at every stride against GCP_wcf, the start
   aligned and the initial heading fitted on the first 3 strides; mean and final error, final error
   as % of the distance; the authors' reconstruction (traj_wcf) scored the same way. One parameter
   set (the plugin defaults) for every walk.
2. Vicon trials (foot-imu/vicon): RMSE against gt (after one rigid 2D fit per trial) with one fixed
   SHOE threshold for every trial, and with the adaptive threshold; agreement of the zero-velocity
   flags with zv_shoe_opt.
3. Injected standing-still events: where a hallway walk passes again within 0.6 m of an earlier
   footprint (ground truth), 3 s of standing still are inserted into the IMU at both strides;
   ActionSLAM against plain ZUPT, as recorded and with an added vertical gyro bias of ±0.002 rad/s. Also simulated 2-floor walks (h4lo.simulate) with sitting, standing and stairs
   and a synthetic foot IMU (gyro z bias 0.002 rad/s).
4. Speed: the particle filter with 1,000 particles over a 100 m walk, pinned to one core.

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
from h4lo_actionslam.actions import ActionParams, recognise  # noqa: E402
from h4lo_actionslam.importer import read_mat  # noqa: E402
from h4lo_actionslam.ins import run_ins  # noqa: E402
from h4lo_actionslam.plugin import ActionSlam, ActionSlamParams, Zupt, dead_reckoning  # noqa: E402
from h4lo_actionslam.rbpf import FilterParams, ParticleFilter  # noqa: E402
from h4lo_actionslam.synth import add_foot_imu  # noqa: E402
from h4lo_actionslam.zupt import runs, zero_velocity  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PARAMS = ActionSlamParams()


def heading_fit(est: np.ndarray, gt: np.ndarray, k: int = 3) -> float:
    """Rotation (rad) that best turns the estimated strides 1..k (from the start) onto the truth's."""
    p, g = est - est[0], gt - gt[0]
    da = np.arctan2(g[1:k + 1, 1], g[1:k + 1, 0]) - np.arctan2(p[1:k + 1, 1], p[1:k + 1, 0])
    return float(np.angle(np.mean(np.exp(1j * da))))


def stride_errors(est: np.ndarray, gt: np.ndarray, angle: float | None = None) -> dict:
    """Per-stride errors after moving est to the truth's start and rotating it by ``angle`` (default:
    fitted on its own first 3 strides)."""
    a = heading_fit(est, gt) if angle is None else angle
    c, s = np.cos(a), np.sin(a)
    aligned = (est - est[0]) @ np.array([[c, s], [-s, c]]) + gt[0]
    e = np.linalg.norm(aligned - gt, axis=1)
    dist = float(np.linalg.norm(np.diff(gt, axis=0), axis=1).sum())
    return {"mean": float(e.mean()), "final": float(e[-1]), "final_pct": float(100 * e[-1] / dist),
            "distance": dist}


def ate(est: np.ndarray, gt: np.ndarray) -> float:
    """Mean error after one rigid 2D fit of the whole path (as evo's ATE)."""
    return float(np.linalg.norm(fit_2d(est, gt) - gt, axis=1).mean())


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


# -- 1. hallway walks -----------------------------------------------------------------------------
def hallway(data: Path, tmp: Path) -> tuple[list[dict], dict]:
    rows = []
    for f in sorted((data / "foot-imu" / "hallway").glob("*_LLIO.mat")):
        rec = read_mat(f)
        gcp, idx = rec.extras["gcp"], rec.extras["strides"]
        s = write_walk(tmp / f"hall-{f.stem}", rec.t, rec.acc, rec.gyro)
        t0 = time.perf_counter()
        res = Zupt().run(s, PARAMS, no_progress)
        seconds = time.perf_counter() - t0
        ours = stride_errors(at_times(res.files["trajectory.tum"], rec.t[idx], tmp / "x.tum"), gcp)
        authors = stride_errors(rec.extras["authors"], gcp)
        fixed = Zupt().run(s, Zupt.Params(adaptive=False), no_progress)
        ours_fixed = stride_errors(at_times(fixed.files["trajectory.tum"], rec.t[idx], tmp / "x.tum"), gcp)
        rows.append({"walk": f.stem.split("_")[1], "strides": len(idx), "distance_m": round(ours["distance"], 1),
                     "mean_m": round(ours["mean"], 3), "final_m": round(ours["final"], 3),
                     "final_pct": round(ours["final_pct"], 2),
                     "fixed_mean_m": round(ours_fixed["mean"], 3), "fixed_final_pct": round(ours_fixed["final_pct"], 2),
                     "authors_mean_m": round(authors["mean"], 3), "authors_final_pct": round(authors["final_pct"], 2),
                     "seconds": round(seconds, 2)})
    summary = {
        "mean_error_m": round(float(np.mean([r["mean_m"] for r in rows])), 3),
        "median_final_pct": round(float(np.median([r["final_pct"] for r in rows])), 2),
        "fixed_mean_error_m": round(float(np.mean([r["fixed_mean_m"] for r in rows])), 3),
        "fixed_median_final_pct": round(float(np.median([r["fixed_final_pct"] for r in rows])), 2),
        "authors_mean_error_m": round(float(np.mean([r["authors_mean_m"] for r in rows])), 3),
        "authors_median_final_pct": round(float(np.median([r["authors_final_pct"] for r in rows])), 2),
    }
    return rows, summary


# -- 2. Vicon trials ----------------------------------------------------------------------------
def fit_2d(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Rigid 2D (rotation about z + translation) least-squares fit of est onto gt."""
    ce, cg = est.mean(axis=0), gt.mean(axis=0)
    u, _, vt = np.linalg.svd((est - ce).T @ (gt - cg))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, d]) @ u.T
    return (est - ce) @ R.T + cg


def vicon_trial(imu, t, gt, zv):
    ins = run_ins(t, imu[:, :3], imu[:, 3:], zv, sigma_acc=PARAMS.sigma_acc,
                  sigma_gyro=np.radians(PARAMS.sigma_gyro_deg), sigma_zupt=PARAMS.sigma_zupt)
    e = fit_2d(ins.position[:, :2], gt[:, :2]) - gt[:, :2]
    return float(np.sqrt((e**2).sum(axis=1).mean()))


def vicon(data: Path, quick: bool) -> tuple[list[dict], dict]:
    rows = []
    files = sorted((data / "foot-imu" / "vicon").glob("*.mat"))
    for f in files[::4] if quick else files:
        m = sio.loadmat(f)
        imu, t, gt = m["imu"], m["ts"].ravel(), m["gt"] * np.array([1.0, -1.0, 1.0])
        ref = m["zv_shoe_opt"].ravel().astype(bool)
        det = dict(rate_hz=200.0, detector="shoe", window=PARAMS.window, sigma_a=PARAMS.sigma_a,
                   sigma_g=np.radians(PARAMS.sigma_g_deg))
        zv_fixed = zero_velocity(imu[:, :3], imu[:, 3:], threshold=PARAMS.shoe_threshold, adaptive=False, **det)
        zv_adapt = zero_velocity(imu[:, :3], imu[:, 3:], threshold=PARAMS.shoe_threshold, adaptive=True, **det)
        rows.append({
            "trial": f.stem, "fixed_rmse_m": round(vicon_trial(imu, t, gt, zv_fixed), 4),
            "adaptive_rmse_m": round(vicon_trial(imu, t, gt, zv_adapt), 4),
            "zv_shoe_opt_rmse_m": round(vicon_trial(imu, t, gt, ref), 4),
            "authors_shoe_rmse_m": float(m["trial_error"].ravel()[0]),
            "zv_agreement": round(float((zv_fixed == ref).mean()), 4),
            "zv_precision": round(float((zv_fixed & ref).sum() / max(zv_fixed.sum(), 1)), 4),
            "zv_recall": round(float((zv_fixed & ref).sum() / max(ref.sum(), 1)), 4),
            "stances": int(len(runs(zv_fixed)[0])), "stances_ref": int(len(runs(ref)[0])),
        })
    keys = ("fixed_rmse_m", "adaptive_rmse_m", "zv_shoe_opt_rmse_m", "authors_shoe_rmse_m", "zv_agreement")
    summary = {f"mean_{k}": round(float(np.mean([r[k] for r in rows])), 4) for k in keys}
    summary["trials"] = len(rows)
    return rows, summary


# -- 3. injected standing-still landmarks -------------------------------------------------------------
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
    zv = zero_velocity(acc, gyro, 200.0, "shoe", PARAMS.window, PARAMS.shoe_threshold, adaptive=True)
    starts, ends = runs(zv)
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


def injected(data: Path, tmp: Path, radius: float = 0.6, bias: float = 0.002) -> tuple[list[dict], dict]:
    """ActionSLAM vs ZUPT on hallway walks with standing-still events injected at revisits, as
    recorded and with an added gyro bias of ``bias`` rad/s about the vertical (a cheaper IMU)."""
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
        for variant, g in (("recorded", gyro), (f"gyro bias +{bias} rad/s", gyro + bias * up),
                           (f"gyro bias -{bias} rad/s", gyro - bias * up)):
            s = write_walk(tmp / f"inj-{f.stem}-{len(rows)}", t, acc, g)
            res = ActionSlam().run(s, PARAMS, no_progress)
            ts = rec.t[idx] + shift[idx]
            est_zupt = at_times(res.files["zupt.tum"], ts, tmp / "x.tum")
            est_slam = at_times(res.files["trajectory.tum"], ts, tmp / "x.tum")
            angle = heading_fit(est_zupt, gcp)  # one alignment, from the shared dead-reckoning start
            zupt, slam = stride_errors(est_zupt, gcp, angle), stride_errors(est_slam, gcp, angle)
            rows.append({"walk": f.stem.split("_")[1], "variant": variant, "events": len(where), "pairs": len(pairs),
                         "max_pair_distance_m": round(float(max(np.linalg.norm(gcp[i] - gcp[j]) for i, j in pairs)), 2),
                         "still_found": res.summary["actions"]["still"], "landmarks": res.summary["landmarks"],
                         "zupt_mean_m": round(zupt["mean"], 3), "actionslam_mean_m": round(slam["mean"], 3),
                         "zupt_final_m": round(zupt["final"], 3), "actionslam_final_m": round(slam["final"], 3),
                         "zupt_ate_m": round(ate(est_zupt, gcp), 3), "actionslam_ate_m": round(ate(est_slam, gcp), 3)})
    summary = {"radius_m": radius, "walks": len({r["walk"] for r in rows})}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        sel = [r for r in rows if r["variant"] == variant]
        summary[variant] = {k: round(float(np.mean([r[k] for r in sel])), 3)
                            for k in ("zupt_mean_m", "actionslam_mean_m", "zupt_ate_m", "actionslam_ate_m")}
        summary[variant]["improved_walks"] = sum(r["actionslam_mean_m"] < r["zupt_mean_m"] for r in sel)
    return rows, summary


def simulated(tmp: Path, seeds: list[int]) -> tuple[list[dict], dict]:
    from h4lo.simulate import simulate_session

    rows = []
    for seed in seeds:
        path = tmp / f"sim{seed}"
        simulate_session(path, seed=seed, floors=2, minutes=4.0)
        add_foot_imu(Session.open(path), seed=seed, gyro_bias=(0.0, 0.0, 0.002))
        s = Session.open(path)
        res = ActionSlam().run(s, PARAMS, no_progress)
        gt = s.read_trajectory("ground_truth")
        (tmp / "x.tum").write_text(res.files["trajectory.tum"])
        steps_t = read_tum(tmp / "x.tum").t
        truth = np.column_stack([np.interp(steps_t, gt.t, gt.xy[:, 0]), np.interp(steps_t, gt.t, gt.xy[:, 1])])
        est_zupt = at_times(res.files["zupt.tum"], steps_t, tmp / "x.tum")
        est_slam = at_times(res.files["trajectory.tum"], steps_t, tmp / "x.tum")
        angle = heading_fit(est_zupt, truth)
        zupt, slam = stride_errors(est_zupt, truth, angle), stride_errors(est_slam, truth, angle)
        rows.append({"seed": seed, "steps": len(steps_t), "distance_m": round(zupt["distance"], 1),
                     "actions": res.summary["actions"], "landmarks": res.summary["landmarks"],
                     "floors": res.summary["floors"],
                     "zupt_mean_m": round(zupt["mean"], 3), "actionslam_mean_m": round(slam["mean"], 3),
                     "zupt_final_m": round(zupt["final"], 3), "actionslam_final_m": round(slam["final"], 3),
                     "zupt_ate_m": round(ate(est_zupt, truth), 3), "actionslam_ate_m": round(ate(est_slam, truth), 3)})
    summary = {"walks": len(rows),
               "zupt_mean_m": round(float(np.mean([r["zupt_mean_m"] for r in rows])), 3),
               "actionslam_mean_m": round(float(np.mean([r["actionslam_mean_m"] for r in rows])), 3),
               "zupt_ate_m": round(float(np.mean([r["zupt_ate_m"] for r in rows])), 3),
               "actionslam_ate_m": round(float(np.mean([r["actionslam_ate_m"] for r in rows])), 3)}
    return rows, summary


# -- 4. speed -------------------------------------------------------------------------------------------
def speed(data: Path, tmp: Path) -> dict:
    """Filter time with the default 1,000 particles on one core: a real 99 m walk with an action every
    10th step (all new places), and a synthetic 128 m loop with 8 revisited stops (resampling)."""
    from h4lo_actionslam.steps import extract_steps
    from h4lo_actionslam.synth import loop_walk, synthesise

    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    except (AttributeError, OSError):
        pass
    rec = read_mat(data / "foot-imu" / "hallway" / "SensorConnectData_37_LLIO.mat")
    s = write_walk(tmp / "speed", rec.t, rec.acc, rec.gyro)
    t0 = time.perf_counter()
    steps, _ = dead_reckoning(s, PARAMS)
    t1 = time.perf_counter()
    labels = recognise(steps, PARAMS.sub(ActionParams))
    labels[::10] = "still"
    t2 = time.perf_counter()
    real = ParticleFilter(PARAMS.sub(FilterParams)).run(steps, labels)
    t3 = time.perf_counter()
    t, xyz = loop_walk(laps=4, stop_corners=(1, 3))
    imu = synthesise(t, xyz, gyro_bias=(0.0, 0.0, 0.002), seed=3)
    zv = zero_velocity(imu.acc, imu.gyro, 200.0, "shoe", PARAMS.window, PARAMS.shoe_threshold, adaptive=True)
    loop_steps = extract_steps(run_ins(imu.t, imu.acc, imu.gyro, zv))
    loop_labels = recognise(loop_steps, PARAMS.sub(ActionParams))
    t4 = time.perf_counter()
    loop = ParticleFilter(PARAMS.sub(FilterParams)).run(loop_steps, loop_labels)
    t5 = time.perf_counter()
    return {"particles": PARAMS.particles,
            "real_walk": {"distance_m": round(float(steps.length.sum()), 1), "steps": len(steps),
                          "actions": int((labels != "").sum()), "resamples": real.resamples,
                          "filter_seconds": round(t3 - t2, 3), "dead_reckoning_seconds": round(t1 - t0, 3)},
            "loop_walk": {"distance_m": round(float(loop_steps.length.sum()), 1), "steps": len(loop_steps),
                          "actions": int((loop_labels != "").sum()), "resamples": loop.resamples,
                          "filter_seconds": round(t5 - t4, 3)}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=Path, default=REPO.parent / "shared" / "datasets")
    ap.add_argument("--quick", action="store_true", help="every 4th Vicon trial, one simulated walk")
    args = ap.parse_args()
    out: dict = {"benchmark": "pdr", "date": time.strftime("%Y-%m-%d", time.gmtime())}
    with tempfile.TemporaryDirectory(prefix="h4lo-pdr-") as d:
        tmp = Path(d)
        rows, out["hallway"] = hallway(args.datasets, tmp)
        print("Hallway walks (per-stride error vs GCP_wcf, heading aligned on the first 3 strides)")
        print(f"{'walk':>4} {'strides':>7} {'dist m':>7} {'mean m':>7} {'final m':>7} {'final %':>7} "
              f"{'fixed mean':>10} {'fixed %':>7} {'authors mean':>12} {'authors %':>9}")
        for r in rows:
            print(f"{r['walk']:>4} {r['strides']:>7} {r['distance_m']:>7} {r['mean_m']:>7.2f} {r['final_m']:>7.2f} "
                  f"{r['final_pct']:>7.2f} {r['fixed_mean_m']:>10.2f} {r['fixed_final_pct']:>7.2f} "
                  f"{r['authors_mean_m']:>12.2f} {r['authors_final_pct']:>9.2f}")
        print("summary:", out["hallway"])
        rows, out["vicon"] = vicon(args.datasets, args.quick)
        print("\nVicon trials (horizontal RMSE after one rigid 2D fit; SHOE threshold fixed for all trials)")
        for r in rows:
            print(f"  {r['trial']}  fixed {r['fixed_rmse_m']:.3f}  adaptive {r['adaptive_rmse_m']:.3f}  "
                  f"zv_shoe_opt {r['zv_shoe_opt_rmse_m']:.3f}  authors {r['authors_shoe_rmse_m']:.3f}  "
                  f"ZV agreement {r['zv_agreement']:.3f} (P {r['zv_precision']:.3f} R {r['zv_recall']:.3f}, "
                  f"{r['stances']}/{r['stances_ref']} stances)")
        print("summary:", out["vicon"])
        rows, out["injected"] = injected(args.datasets, tmp)
        print("\nInjected standing-still events at revisited ground-truth footprints (hallway walks)")
        for r in rows:
            print("  ", r)
        print("summary:", out["injected"])
        rows, out["simulated"] = simulated(tmp, [1] if args.quick else [1, 2, 3])
        print("\nSimulated 2-floor walks (h4lo.simulate + synthetic foot IMU, gyro z bias 0.002 rad/s)")
        for r in rows:
            print("  ", r)
        print("summary:", out["simulated"])
        out["speed"] = speed(args.datasets, tmp)
        print("\nSpeed (one core):", out["speed"])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
