#!/usr/bin/env python
"""Do a dataset's relations agree with its own scans? (what no front end that follows its scans can beat)

    benchmarks/relations.py DATASET_DIR... [--cache DIR] [--only NAME] [--max-gap 600] [--max-range 15]

Every ``*.clf`` / ``*.bag`` with relations (as ``benchmarks/slam.py`` finds and imports them) is
read. For each relation below ``--max-gap`` s the later scan is laid on the earlier one
(:class:`h4lo.evaluate.slam.ScanFit`, points within ``--max-range`` m) at three relative poses of
the LiDAR: the truth's, the odometry's and the scans' own best (Nelder-Mead from the other two).
A relation whose truth fits the scans worse than the odometry's pose contradicts them: a front end
that matched these two scans perfectly would end nearer the odometry than the truth. Prints per
time-gap class the odometry's error, the two scans' own (best pose against the truth), their mean
fits and the share of relations (and of the odometry's error) whose truth fits worse than the
odometry; ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from slam import _session, find_jobs, gap_classes  # noqa: E402  (the SLAM benchmark's datasets and classes)

from h4lo.evaluate.slam import ScanFit, match_times, read_relations  # noqa: E402
from h4lo.geometry import compose, interpolate_poses, inverse, relative, wrap_angle  # noqa: E402
from h4lo.slam.plugin import scan_points, sensor_mount  # noqa: E402


def relation_rows(session, relations: np.ndarray, max_range: float) -> np.ndarray:
    """Per relation: odometry's and the scans' errors against the truth (m, deg) and the fits
    (m²) at the odometry's, the scans' best and the truth's relative pose."""
    scans = session.read_scans("lidar")
    points = scan_points(scans, 0.1, max_range)
    mount = sensor_mount(session, "lidar")
    odo = session.read_trajectory("odometry")
    at_scans, _ = interpolate_poses(odo.t, odo.poses, scans.t, np.inf)
    lidar_odo = compose(at_scans, mount)
    i, _ = match_times(scans.t, relations[:, 0], 1e-3)
    j, _ = match_times(scans.t, relations[:, 1], 1e-3)
    rows, fit, fit_of = [], None, -1
    for a, b, rel in zip(i, j, relations):
        truth_robot = rel[[2, 3, 7]]
        truth = compose(compose(inverse(mount), truth_robot), mount)  # the LiDAR's relative pose
        guess = relative(lidar_odo[a], lidar_odo[b])
        if fit_of != a:
            fit, fit_of = ScanFit(points[a]), a
        best, best_fit = fit.best(points[b], [guess, truth])
        errors = []
        for pose in (guess, best):
            e = relative(truth_robot, compose(compose(mount, pose), inverse(mount)))
            errors += [np.hypot(e[0], e[1]), abs(np.degrees(wrap_angle(e[2])))]
        rows.append([*errors, fit.fit(points[b], guess), best_fit, fit.fit(points[b], truth)])
    return np.array(rows).reshape(-1, 7)


def summary(rows: np.ndarray, gap: np.ndarray) -> dict[str, dict]:
    """The figures of each time-gap class."""
    out = {}
    for name, m in gap_classes(gap).items():
        r = rows[m]
        worse = r[:, 6] > r[:, 4]
        out[name] = {"n": int(m.sum()), "odometry_m": round(float(r[:, 0].mean()), 4),
                     "scans_m": round(float(r[:, 2].mean()), 4), "scans_deg": round(float(r[:, 3].mean()), 3),
                     "fit_odometry": round(float(r[:, 4].mean()), 4), "fit_best": round(float(r[:, 5].mean()), 4),
                     "fit_truth": round(float(r[:, 6].mean()), 4), "truth_fits_worse": round(float(worse.mean()), 3),
                     "odometry_error_there": round(float(r[worse, 0].sum() / max(r[:, 0].sum(), 1e-12)), 3)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", type=Path)
    parser.add_argument("--cache", type=Path, help="imported sessions (shared with benchmarks/slam.py)")
    parser.add_argument("--only", default="", help="only datasets whose name contains this")
    parser.add_argument("--max-gap", type=float, default=600.0, help="relations up to this many seconds")
    parser.add_argument("--max-range", type=float, default=15.0, help="points up to this range (m)")
    args = parser.parse_args()
    jobs = [j for j in find_jobs(args.dirs, ["grid"], ["full"]) if j["relations"] and args.only in j["dataset"]]
    if not jobs:
        sys.exit("relations: no dataset with relations found")
    results = []
    for job in jobs:
        with tempfile.TemporaryDirectory(prefix="h4lo-relations-") as tmp:
            session, _ = _session(job, Path(tmp), args.cache)
            if not session.has_stream("odometry"):
                print(f"{job['dataset']:30} no odometry: skipped", flush=True)
                continue
            relations = read_relations(Path(job["relations"]))
            relations = relations[relations[:, 1] - relations[:, 0] < args.max_gap]
            t0 = time.process_time()
            classes = summary(relation_rows(session, relations, args.max_range), relations[:, 1] - relations[:, 0])
        for name, c in classes.items():
            print(f"{job['dataset']:30} {name:8} n={c['n']:5}  odometry {c['odometry_m']:.4f} m  scans {c['scans_m']:.4f} m "
                  f"{c['scans_deg']:.3f} deg  fit at odometry / best / truth {c['fit_odometry']:.4f} / {c['fit_best']:.4f} / "
                  f"{c['fit_truth']:.4f}  truth fits worse {c['truth_fits_worse']:.2f} (odometry's error there "
                  f"{c['odometry_error_there']:.2f})", flush=True)
        results.append({"dataset": job["dataset"], "classes": classes, "cpu_s": round(time.process_time() - t0, 1)})
    print(json.dumps({"benchmark": "relations", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      "max_gap": args.max_gap, "max_range": args.max_range, "results": results}))


if __name__ == "__main__":
    main()
