"""Fingerprint localisation on the real BLE-RSS robot dataset (Kolakowski 2021), HMM vs kNN.

1. Leave one calibration run out (calib1-4): parameters chosen by an inner leave-one-run-out
   over the three training runs only (nested), then trained on those three, tested on the
   held-out run against its truth. Also printed: the coverage floor (mean distance of the
   held-out positions to the nearest training position).
2. The test walk (a person, RSS only): trained on all four runs with parameters chosen by
   leave-one-run-out over them; cross-track distance of the estimates to path_reference.csv,
   next to the chance baseline (a random calibration position's distance to that path).
3. Speed: training + localisation of 10^5 synthetic RSS samples with 500 states.
4. calib3/calib4 labelled with h4lo's own ``grid`` poses from the raw scans, when that poses
   plugin is installed.

Parameters are chosen on in-memory arrays (the plugins' own ``fit`` / ``infer`` on binned
observations, the same numbers as through model files); every reported held-out figure goes
through the plugins' ``train`` / ``localise`` (model files, ``estimates.csv``).

Usage: ``.venv/bin/python benchmarks/fingerprints.py [DATASET_DIR] [--quick] [--fixed] [--cache DIR]``:
``--quick`` runs the nested leave-one-run-out only (for iterating; the reported figures come
from a full run); ``--fixed`` only the leave-one-run-out of the HMM at the fixed parameter sets
``FIXED`` (states 0.6/0.2 with fill, ``bin_s`` 1 s; the check of a default before it moves);
``--cache DIR`` keeps the imported sessions in DIR between runs. Ends with one JSON line.
"""
from __future__ import annotations

import itertools
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from h4lo.evaluate.localisation import error_stats, segment_distance
from h4lo.fingerprint.data import (ap_positions, bin_states, ground_truth_at, labels_with_stream_columns, read_labels,
                                   read_states, receiver_channels, steps)
from h4lo.fingerprint.hmm import HmmFingerprints
from h4lo.fingerprint.knn import KnnFingerprints
from h4lo.fingerprint.model import bin_observations, train_radio_map, walking_speed
from h4lo.importers.ble_robot import BleRobotImporter, BleRobotParams
from h4lo.plugins import source_digest
from h4lo.rss import read_rss
from h4lo.session import Session
from h4lo.states.buffer import BufferParams, BufferStates
from h4lo.states.discretise import make_states
from h4lo.states.grid import grid_cutting

RUNS = ["calib1", "calib2", "calib3", "calib4"]
STATE_GRID = [(0.6, 0.2, False), (0.6, 0.2, True), (0.4, 0.1, True)]   # buffer states: size, buffer, fill
HMM_GRID = [dict(std_floor=f, stay=s, bin_s=b, shrinkage=k, smooth_m=m, trend_var=v) for f in (5.0, 7.0)
            for s in (0.5, 0.8) for b in (0.5, 1.0) for k in (3.0, 10.0) for m in (0.0, 1.0) for v in (1.0, 4.0)]
FIXED = {"defaults": {}, "kriging off": {"kriging": False}, "shrinkage 10, trend_var 4": {"shrinkage": 10.0, "trend_var": 4.0},
         "shrinkage 10, trend_var 4, kriging off": {"shrinkage": 10.0, "trend_var": 4.0, "kriging": False},
         "motion speed": {"motion": "speed"}}
KNN_GRID = [dict(k=k, bin_s=b, split_rx=x) for k in (1, 3, 5) for b in (0.5, 1.0) for x in (True, False)]


def write_model(result, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for rel, content in result.files.items():
        (folder / rel).write_bytes(content.encode() if isinstance(content, str) else content)
    return folder


class Bench:
    """Imported sessions and a cache of trained models."""

    def __init__(self, dataset: Path, work: Path, sessions_dir: Path, runs: list[str]):
        self.work = work
        self.sessions = {}
        code = source_digest(BleRobotImporter)   # a session imported by other code is not reused
        for run in runs:
            folder = sessions_dir / f"{run}-{code}"
            if (folder / "session.toml").is_file():
                self.sessions[run] = Session.open(folder)
            else:
                self.sessions[run] = BleRobotImporter().import_session(dataset, folder, BleRobotParams(run=run))
        self.truth = {r: self.sessions[r].read_trajectory("ground_truth") for r in RUNS}
        self.n = 0
        self.labelled = None
        self.label_cache: dict = {}
        self.obs_cache: dict = {}
        self.test_cache: dict = {}

    def label(self, train: list[str], size: float, buffer: float, fill: bool) -> tuple[dict, list[dict]]:
        """Label the ``train`` sessions with one state set (unless they already are); the states
        and each session's labels (with the receiver column)."""
        sessions = [self.sessions[r] for r in train]
        key = (tuple(train), size, buffer, fill)
        if key != self.labelled:   # the same labelling serves every parameter set that follows
            params = BufferParams(size=size, buffer=buffer, assign="nearest", fill=fill)
            for s, res in zip(sessions, BufferStates().run_many(sessions, params)):
                s.write_derived("states", res, {"plugin": "buffer", "benchmark": True})
            self.labelled = key
            if key not in self.label_cache:
                self.label_cache[key] = (read_states(sessions[0]), [labels_with_stream_columns(s, read_labels(s)) for s in sessions])
        return self.label_cache[key]

    def train(self, train: list[str], plugin, params, size: float, buffer: float, fill: bool) -> Path:
        self.label(train, size, buffer, fill)
        self.n += 1
        return write_model(plugin.train([self.sessions[r] for r in train], params), self.work / "models" / f"m{self.n}")

    def quick_errors(self, train: list[str], test: str, plugin, params, size, buffer, fill) -> np.ndarray:
        """Held-out per-sample errors from the plugin's ``fit`` / ``infer`` on cached arrays (the
        figures ``train`` + ``localise`` would give, without model files); for choosing parameters."""
        split_rx = getattr(params, "split_rx", False)
        key = (tuple(train), size, buffer, fill, params.bin_s, split_rx)
        if key not in self.obs_cache:
            if (tuple(train), size, buffer, fill) not in self.label_cache:
                self.label(train, size, buffer, fill)
            states, labs = self.label_cache[(tuple(train), size, buffer, fill)]
            labs = [receiver_channels(lab, split_rx) for lab in labs]
            aps = sorted(set().union(*[set(lab["ap"][lab["state"] >= 0].tolist()) for lab in labs]))
            obs = [bin_observations(lab["t"], lab["ap"], lab["tag"], lab["rssi"], aps, params.bin_s) for lab in labs]
            st = [bin_states(o.row_bin, lab["state"].astype(np.int64), len(o)) for o, lab in zip(obs, labs)]
            speed = walking_speed(np.concatenate([lab["t"] for lab in labs]),
                                  np.concatenate([np.column_stack([lab["x"], lab["y"]]) for lab in labs]),
                                  np.concatenate([np.full(len(lab["t"]), str(i)) for i, lab in enumerate(labs)]))
            self.obs_cache[key] = (states, aps, np.concatenate([o.rss for o in obs]), np.concatenate(st),
                                   ap_positions(self.sessions[train[0]], aps), speed)
        states, aps, rss, st, ap_pos, speed = self.obs_cache[key]
        rm = plugin.fit(rss, st, states, aps, params, ap_pos)
        rm.speed = speed
        tkey = (test, params.bin_s, split_rx, tuple(aps))
        if tkey not in self.test_cache:
            if test not in self.test_cache:
                rows = read_rss(self.sessions[test])[0]
                self.test_cache[test] = (rows, ground_truth_at(self.sessions[test], rows["t"]))
            rows, truth = self.test_cache[test]
            rows = receiver_channels(rows, split_rx)
            obs = bin_observations(rows["t"], rows["ap"], rows["tag"], rows["rssi"], aps, params.bin_s)
            self.test_cache[tkey] = (obs, truth)
        obs, truth = self.test_cache[tkey]
        dt, new = steps(obs)
        est = plugin.infer(obs.rss, dt, new, rm, params)
        rb = obs.row_bin
        ok = (rb >= 0) & est["explained"][np.maximum(rb, 0)] & np.isfinite(truth).all(axis=1)
        return np.linalg.norm(np.column_stack([est["x"], est["y"]])[rb[ok]] - truth[ok], axis=1)

    def evaluate(self, train: list[str], test: str, plugin, params, size, buffer, fill, covered: bool = False) -> dict:
        """Held-out statistics; with ``covered``, also the mean error over samples whose true
        position is within 0.5 m of a training position."""
        model = self.train(train, plugin, params, size, buffer, fill)
        res = plugin.localise(model, self.sessions[test], params)
        ev = json.loads(res.files["evaluation.json"])
        if covered:
            from scipy.spatial import cKDTree
            rows = [r.split(",") for r in res.files["estimates.csv"].splitlines()[1:]]
            arr = np.array([[float(v) if v else np.nan for v in (r[6], r[7], r[8])] for r in rows])
            ok = np.isfinite(arr).all(axis=1)
            d = cKDTree(np.concatenate([self.truth[r].xy for r in train])).query(arr[ok, :2])[0]
            ev["covered_fraction"] = float(np.mean(d <= 0.5))
            ev["covered_mean"] = float(arr[ok, 2][d <= 0.5].mean())
        return ev

    def choose(self, runs: list[str], plugin, grid: list[dict]) -> tuple[dict, float]:
        """Parameters with the lowest mean error under leave-one-run-out over ``runs``."""
        best, best_err = None, np.inf
        errors: dict = {}
        for (size, buffer, fill), t in itertools.product(STATE_GRID, runs):
            for i, kw in enumerate(grid):
                e = self.quick_errors([r for r in runs if r != t], t, plugin, plugin.Params(**kw), size, buffer, fill)
                errors.setdefault((size, buffer, fill, i), []).append(float(e.mean()))
        for (size, buffer, fill, i), errs in errors.items():
            if np.mean(errs) < best_err:
                best, best_err = {"size": size, "buffer": buffer, "fill": fill, **grid[i]}, float(np.mean(errs))
        return best, best_err

    def coverage_floor(self, train: list[str], test: str) -> float:
        from scipy.spatial import cKDTree
        tree = cKDTree(np.concatenate([self.truth[r].xy for r in train]))
        return float(tree.query(self.truth[test].xy)[0].mean())


def split(chosen: dict) -> tuple[dict, float, float, bool]:
    kw = dict(chosen)
    return kw, kw.pop("size"), kw.pop("buffer"), kw.pop("fill")


def leave_one_run_out(b: Bench) -> dict:
    out = {}
    for test in RUNS:
        train = [r for r in RUNS if r != test]
        row = {"coverage_floor_m": round(b.coverage_floor(train, test), 3)}
        for name, plugin, grid in (("hmm", HmmFingerprints(), HMM_GRID), ("knn", KnnFingerprints(), KNN_GRID)):
            chosen, inner = b.choose(train, plugin, grid)
            kw, size, buffer, fill = split(chosen)
            ev = b.evaluate(train, test, plugin, plugin.Params(**kw), size, buffer, fill, covered=True)
            row[name] = {k: round(ev[k], 3) for k in ("mean", "median", "p75", "p90", "rmse", "max",
                                                       "covered_mean", "covered_fraction")}
            row[name]["params"] = chosen
        out[test] = row
        print(f"  held out {test}: HMM mean {row['hmm']['mean']:.3f} p90 {row['hmm']['p90']:.3f} "
              f"(covered {row['hmm']['covered_mean']:.3f}) | kNN mean {row['knn']['mean']:.3f} "
              f"p90 {row['knn']['p90']:.3f} (covered {row['knn']['covered_mean']:.3f}) | "
              f"covered {100 * row['hmm']['covered_fraction']:.0f} % | coverage floor "
              f"{row['coverage_floor_m']:.3f} m | HMM {row['hmm']['params']} kNN {row['knn']['params']}", flush=True)
    return out


def test_walk(b: Bench, dataset: Path) -> dict:
    segs = np.loadtxt(dataset / "tests" / "path_reference.csv", delimiter=",", skiprows=1)
    calib_xy = np.concatenate([b.truth[r].xy for r in RUNS])
    rng = np.random.default_rng(0)
    chance = float(segment_distance(calib_xy[rng.choice(len(calib_xy), 2000)], segs).mean())
    out = {"chance_mean_m": round(chance, 3)}
    for name, plugin, grid in (("hmm", HmmFingerprints(), HMM_GRID), ("knn", KnnFingerprints(), KNN_GRID)):
        chosen, _ = b.choose(RUNS, plugin, grid)
        kw, size, buffer, fill = split(chosen)
        params = plugin.Params(**kw)
        model = b.train(RUNS, plugin, params, size, buffer, fill)
        res = plugin.localise(model, b.sessions["test_walk"], params)
        rows = res.files["estimates.csv"].splitlines()[1:]
        xy = np.array([[float(v or "nan") for v in r.split(",")[1:3]] for r in rows])
        d = segment_distance(xy[np.isfinite(xy).all(axis=1)], segs)
        st = error_stats(d)
        out[name] = {"mean": round(st["mean"], 3), "median": round(st["median"], 3), "p90": round(st["p90"], 3),
                     "params": chosen, "unexplained_fraction": res.summary["unexplained_fraction"],
                     "n": st["n"]}
        print(f"  test walk {name}: cross-track mean {st['mean']:.3f} m, median {st['median']:.3f} m, "
              f"p90 {st['p90']:.3f} m (chance {chance:.3f} m) with {chosen}", flush=True)
    return out


def fixed_sets(b: Bench) -> dict:
    """Leave one calibration run out for each HMM parameter set of ``FIXED`` (states 0.6/0.2 with
    fill, ``bin_s`` 1 s; the plugin's ``fit`` / ``infer`` on cached arrays): per-run mean and p90 (m)."""
    out = {}
    for name, kw in FIXED.items():
        params = HmmFingerprints.Params(**{"bin_s": 1.0, **kw})
        errors = {t: b.quick_errors([r for r in RUNS if r != t], t, HmmFingerprints(), params, 0.6, 0.2, True) for t in RUNS}
        out[name] = {"mean": round(float(np.mean([e.mean() for e in errors.values()])), 3),
                     "p90": round(float(np.mean([np.percentile(e, 90) for e in errors.values()])), 3),
                     "per_run": {t: round(float(e.mean()), 3) for t, e in errors.items()}}
        print(f"  {name}: mean {out[name]['mean']:.3f} m, p90 {out[name]['p90']:.3f} m, per run "
              + ", ".join(f"{t} {v:.3f}" for t, v in out[name]["per_run"].items()), flush=True)
    return out


def pooled_blocks(b: Bench, chosen: dict[str, dict], folds: int = 5) -> dict:
    """Time-blocked cross-validation over the pooled calibration runs: each run is cut into
    ``folds`` contiguous blocks; a block is localised by a model trained on every other block of
    every run (all four runs labelled with one state set). Error per observation (bin) against
    the ground truth at the bin's centre time."""
    from h4lo.fingerprint.data import ground_truth_at, steps
    out = {}
    for name, plugin in (("hmm", HmmFingerprints()), ("knn", KnnFingerprints())):
        kw, size, buffer, fill = split(chosen[name])
        params = plugin.Params(**kw)
        b.train(RUNS, plugin, params, size, buffer, fill)    # labels all four runs together
        data = [plugin.labelled_observations(b.sessions[r], params) for r in RUNS]
        aps = sorted(set().union(*[set(d[3]) for d in data]))
        states = read_states(b.sessions[RUNS[0]])
        obs = [bin_observations(d[0]["t"], d[0]["ap"], d[0]["tag"], d[0]["rssi"], aps, params.bin_s) for d in data]
        lab = [bin_states(o.row_bin, d[0]["state"].astype(np.int64), len(o)) for o, d in zip(obs, data)]
        blk = [np.minimum(np.arange(len(o)) * folds // len(o), folds - 1) for o in obs]
        errors = []
        for i, r in enumerate(RUNS):
            truth = ground_truth_at(b.sessions[r], obs[i].t)
            for f in range(folds):
                test = blk[i] == f
                rss_tr = np.concatenate([o.rss[(blk[j] != f) if j == i else slice(None)] for j, o in enumerate(obs)])
                st_tr = np.concatenate([lab[j][(blk[j] != f) if j == i else slice(None)] for j in range(len(obs))])
                rm = plugin.fit(rss_tr, st_tr, states, aps, params, ap_positions(b.sessions[RUNS[0]], aps))
                dt, new = steps(obs[i])
                new = new[test].copy()
                new[0] = True
                est = plugin.infer(obs[i].rss[test], dt[test], new, rm, params)
                e = np.linalg.norm(np.column_stack([est["x"], est["y"]]) - truth[test], axis=1)
                errors.append(e[est["explained"]])
        st = error_stats(np.concatenate(errors))
        out[name] = {k: round(st[k], 3) for k in ("n", "mean", "median", "p75", "p90", "rmse", "max")}
        out[name]["params"] = chosen[name]
        print(f"  pooled time blocks {name}: mean {st['mean']:.3f} m, median {st['median']:.3f} m, "
              f"p90 {st['p90']:.3f} m over {st['n']} observations", flush=True)
    return out


def speed(n_rows: int = 100_000, n_states: int = 500, n_aps: int = 12, bin_s: float = 1 / 3) -> dict:
    """Synthetic: a random walk over a grid of ``n_states`` cells, log-distance RSS from ``n_aps``
    access points with 8 % of readings missing; time binning + radio map + HMM localisation."""
    rng = np.random.default_rng(0)
    side = int(np.ceil(np.sqrt(n_states)))
    cells = np.array([(i, j) for i in range(side) for j in range(side)][:n_states], float) * 0.5
    n_bins = int(np.ceil(n_rows / (n_aps * 0.92)))
    pos = np.cumsum(rng.normal(0, 0.08, (n_bins, 2)), axis=0)
    lo, hi = cells.min(0), cells.max(0)
    span = hi - lo
    pos = lo + np.abs((pos - lo) % (2 * span) - span)       # reflect into the area
    aps = rng.uniform(lo, hi, (n_aps, 2))
    d = np.linalg.norm(pos[:, None] - aps[None], axis=2)
    rss = -40 - 20 * np.log10(np.maximum(d, 0.3)) + rng.normal(0, 4, d.shape)
    keep = rng.random(rss.shape) > 0.08
    b_idx, a_idx = np.nonzero(keep)
    b_idx, a_idx = b_idx[:n_rows], a_idx[:n_rows]
    t = b_idx * bin_s + rng.uniform(0, bin_s * 0.9, len(b_idx))
    order = np.argsort(t, kind="stable")
    t, b_idx, a_idx = t[order], b_idx[order], a_idx[order]
    rssi = np.clip(rss[b_idx, a_idx], -119, -1)
    ap_names = [f"ap{i}" for i in range(n_aps)]
    ap = np.array(ap_names)[a_idx]
    tag = np.full(len(t), "1")
    st, _ = make_states(cells, np.zeros(len(cells), int), grid_cutting(0.5))
    true_state = np.argmin(np.linalg.norm(pos[:, None] - st.centres[None], axis=2), axis=1)
    plugin = HmmFingerprints()
    params = plugin.Params(bin_s=bin_s, shrinkage=10.0, smooth_m=1.0)
    ap_pos = np.column_stack([aps, np.full(n_aps, 2.5)])
    started = time.perf_counter()
    obs = bin_observations(t, ap, tag, rssi, ap_names, bin_s)
    k_bin = np.floor(obs.t / bin_s).astype(int)
    state = true_state[np.clip(k_bin, 0, n_bins - 1)]
    rm = train_radio_map(obs.rss, state, st.centres, st.floor, st.adjacency, ap_names, params.std_floor,
                         params.shrinkage, ap_pos, params.smooth_m)
    trained = time.perf_counter()
    dt = np.r_[0.0, np.diff(obs.t)]
    new = np.r_[True, np.zeros(len(obs) - 1, bool)]
    est = plugin.infer(obs.rss, dt, new, rm, params)
    done = time.perf_counter()
    plugin.infer(obs.rss, dt, new, rm, plugin.Params(bin_s=bin_s, estimate="viterbi"))  # timed: Viterbi
    done_v = time.perf_counter()
    err = np.linalg.norm(np.column_stack([est["x"], est["y"]]) - pos[np.clip(k_bin, 0, n_bins - 1)], axis=1)
    out = {"rows": int(len(t)), "observations": int(len(obs)), "states": int(rm.n_states), "aps": n_aps,
           "train_s": round(trained - started, 3), "localise_s": round(done - trained, 3),
           "total_s": round(done - started, 3), "viterbi_extra_s": round(done_v - done, 3),
           "synthetic_mean_error_m": round(float(err.mean()), 3)}
    print(f"  speed: {out['rows']} rows, {out['observations']} observations, {out['states']} states: train "
          f"{out['train_s']:.2f} s + localise {out['localise_s']:.2f} s = {out['total_s']:.2f} s "
          f"(Viterbi adds {out['viterbi_extra_s']:.2f} s)", flush=True)
    return out


def grid_poses(b: Bench) -> dict:
    """calib3/calib4 labelled by h4lo's own ``grid`` poses from the raw scans, registered to the
    layout by control points (the authors' trajectory at the same times); the pose difference
    (RMS after the rigid fit) and the held-out HMM error with either labelling."""
    import shutil

    from h4lo.errors import H4loError
    from h4lo.frame import fit_points, set_frame
    from h4lo.geometry import inverse, transform_points
    from h4lo.params import params_dict
    from h4lo.plugins import load_plugin
    from h4lo.stage import no_progress
    try:
        plugin = load_plugin("poses", "grid")
    except H4loError as e:
        print(f"  grid poses: not run ({e})")
        return {"status": "not run", "reason": str(e)}
    out: dict = {}
    for r in ("calib3", "calib4"):
        authors = b.sessions[r].poses()
        shutil.copytree(b.sessions[r].path, b.work / f"{r}_grid")
        s = Session.open(b.work / f"{r}_grid")
        started = time.perf_counter()
        res = plugin.run(s, plugin.Params(), no_progress)
        s.write_derived("poses", res, {"plugin": "grid", "parameters": params_dict(plugin.Params())})
        grid = s.poses()
        m = (authors.t >= grid.t[0]) & (authors.t <= grid.t[-1])
        gx = np.column_stack([np.interp(authors.t[m], grid.t, grid.poses[:, k]) for k in (0, 1)])
        pose, rms = fit_points(gx, authors.xy[m])
        set_frame(s, pose, "ble-rss-robot layout", "control points (authors' trajectory)", {"rms_m": rms})
        # The anchors were given in the layout frame; the session frame is now the SLAM's.
        aps = s.access_points()
        back = inverse(pose)
        xy = transform_points(back, np.array([[v["x"], v["y"]] for v in aps.values()]))
        s.update_manifest(access_points={k: {**v, "x": float(p[0]), "y": float(p[1])} for (k, v), p in zip(aps.items(), xy)})
        b.sessions[f"{r}_grid"] = Session.open(s.path)
        out[r] = {"slam_seconds": round(time.perf_counter() - started, 1), "pose_rms_vs_authors_m": round(rms, 3),
                  "poses": len(grid)}
        print(f"  grid poses {r}: {len(grid)} poses in {out[r]['slam_seconds']:.0f} s, RMS difference to the "
              f"authors' poses after a rigid fit {rms:.3f} m", flush=True)
    hmm = HmmFingerprints()
    params = hmm.Params(bin_s=1.0)
    for train, test in (("calib3", "calib4"), ("calib4", "calib3")):
        a = b.evaluate([train], test, hmm, params, 0.6, 0.2, False)
        g = b.evaluate([f"{train}_grid"], test, hmm, params, 0.6, 0.2, False)
        out[f"{train}->{test}"] = {"authors_labels_mean": round(a["mean"], 3), "grid_labels_mean": round(g["mean"], 3),
                                   "authors_labels_p90": round(a["p90"], 3), "grid_labels_p90": round(g["p90"], 3)}
        print(f"  train {train}, test {test}: HMM mean {a['mean']:.3f} m with the authors' poses as labels, "
              f"{g['mean']:.3f} m with h4lo grid poses", flush=True)
    out["status"] = "ran"
    return out


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[1].parent / "shared" / "datasets" / "ble-rss-robot")
    ap.add_argument("--quick", action="store_true", help="nested leave-one-run-out only")
    ap.add_argument("--fixed", action="store_true", help="only the HMM at the fixed parameter sets FIXED")
    ap.add_argument("--cache", type=Path, help="keep the imported sessions in this folder between runs")
    args = ap.parse_args()
    dataset = args.dataset
    if args.fixed:
        with tempfile.TemporaryDirectory() as tmp:
            b = Bench(dataset, Path(tmp), args.cache or Path(tmp) / "sessions", RUNS)
            print("leave one calibration run out at fixed parameters (states 0.6/0.2 with fill, bin_s 1 s):", flush=True)
            print(json.dumps({"benchmark": "fingerprints", "fixed": fixed_sets(b)}))
        return
    started = time.perf_counter()
    walk = pooled = grid = fast = {}
    with tempfile.TemporaryDirectory() as tmp:
        b = Bench(dataset, Path(tmp), args.cache or Path(tmp) / "sessions",
                  RUNS if args.quick else RUNS + ["test_walk"])
        print("leave one calibration run out (nested parameter choice):", flush=True)
        loro = leave_one_run_out(b)
        if not args.quick:
            print("test walk:", flush=True)
            walk = test_walk(b, dataset)
            print("pooled time blocks (parameters as for the test walk):", flush=True)
            pooled = pooled_blocks(b, {k: walk[k]["params"] for k in ("hmm", "knn")})
            print("grid poses:", flush=True)
            grid = grid_poses(b)
    if not args.quick:
        fast = speed()
    hmm_mean = float(np.mean([loro[r]["hmm"]["mean"] for r in RUNS]))
    hmm_p90 = float(np.mean([loro[r]["hmm"]["p90"] for r in RUNS]))
    knn_mean = float(np.mean([loro[r]["knn"]["mean"] for r in RUNS]))
    floor = float(np.mean([loro[r]["coverage_floor_m"] for r in RUNS]))
    summary = {"benchmark": "fingerprints", "dataset": "ble-rss-robot",
               "loro_hmm_mean_m": round(hmm_mean, 3), "loro_hmm_p90_m": round(hmm_p90, 3),
               "loro_knn_mean_m": round(knn_mean, 3), "hmm_vs_knn_reduction": round(1 - hmm_mean / knn_mean, 3),
               "loro_coverage_floor_m": round(floor, 3),
               "targets": {"hmm_mean_below_0.8": hmm_mean < 0.8, "hmm_p90_below_1.8": hmm_p90 < 1.8,
                           "hmm_30pct_below_knn": hmm_mean <= 0.7 * knn_mean,
                           "speed_below_10s": fast["total_s"] < 10 if fast else None},
               "per_run": loro, "test_walk": walk, "pooled_time_blocks": pooled, "speed": fast, "grid_poses": grid,
               "quick": args.quick,
               "seconds": round(time.perf_counter() - started, 1)}
    print(f"leave-one-run-out average: HMM mean {hmm_mean:.3f} m, p90 {hmm_p90:.3f} m; kNN mean {knn_mean:.3f} m "
          f"({100 * (1 - hmm_mean / knn_mean):.0f} % lower); coverage floor {floor:.3f} m")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
