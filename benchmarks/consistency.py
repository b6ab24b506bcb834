#!/usr/bin/env python
"""How consistently does a trajectory lay a session's own scans? (the BLE robot runs: the authors' poses against h4lo's)

    benchmarks/consistency.py BLE_RSS_ROBOT_DIR [--cache DIR] [--plugins grid,kiss-icp] [--gap 20]

The ATE of calib3 / calib4 is measured against the authors' LiDAR SLAM poses. This asks the scans
which of two trajectories they support, with nothing of either SLAM's maps: (1) *steps*, each scan
laid on the one before at the trajectory's relative pose (:class:`h4lo.evaluate.slam.ScanFit`:
mean squared distance to the nearest point, cut at 0.3 m), and the share of steps where the authors'
relative pose fits worse than the plugin's; (2) *map*, every scan's points laid by the trajectory
against the points of all scans more than ``--gap`` scans away from it (the same cut distance):
a trajectory that bends the map lays the revisits apart. Printed per run for the whole run and for
stretches of 60 scans; ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from slam import _session, find_jobs  # noqa: E402  (the SLAM benchmark's runs and cache)

from h4lo.evaluate.slam import ScanFit  # noqa: E402
from h4lo.geometry import compose, interpolate_poses, relative, transform_points  # noqa: E402
from h4lo.slam.plugin import scan_points, sensor_mount  # noqa: E402

CUT = 0.3  # m
STRETCH = 60  # scans


def lidar_poses(traj, t: np.ndarray, mount: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The LiDAR's poses at the scans' times ``t`` (robot poses through the mount) and which exist."""
    poses, ok = interpolate_poses(traj.t, traj.poses, t, 1.0)
    ok &= np.isfinite(poses).all(axis=1)
    return compose(np.where(ok[:, None], poses, 0.0), mount), ok


def step_fits(points: list[np.ndarray], poses: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Per scan k ≥ 1: the fit of scan k on scan k-1 at the trajectory's relative pose (NaN where
    either pose is missing)."""
    out = np.full(len(points), np.nan)
    for k in range(1, len(points)):
        if ok[k] and ok[k - 1] and len(points[k - 1]) and len(points[k]):
            out[k] = ScanFit(points[k - 1], cut=CUT).fit(points[k], relative(poses[k - 1], poses[k]))
    return out


def map_fits(points: list[np.ndarray], poses: np.ndarray, ok: np.ndarray, gap: int) -> np.ndarray:
    """Per scan: the mean squared cut distance of its points, laid at its pose, to the nearest point
    of any scan more than ``gap`` scans away (NaN without a pose)."""
    world = [transform_points(poses[k], p) if ok[k] else np.zeros((0, 2)) for k, p in enumerate(points)]
    owner = np.concatenate([np.full(len(w), k) for k, w in enumerate(world)])
    tree = cKDTree(np.concatenate(world))
    out = np.full(len(points), np.nan)
    for k, w in enumerate(world):
        if len(w) == 0:
            continue
        d, i = tree.query(w, k=64, distance_upper_bound=CUT)
        far = (np.abs(owner[np.minimum(i, len(owner) - 1)] - k) > gap) & np.isfinite(d)
        out[k] = float(np.mean(np.min(np.where(far, d, CUT), axis=1) ** 2))
    return out


def run_figures(session, plugin_name: str, work: Path, gap: int) -> dict:
    """The authors' poses and the plugin's on one run: step and map fits, whole and per stretch."""
    from h4lo.params import params_dict
    from h4lo.plugins import load_plugin
    from h4lo.session import Session
    from h4lo.stage import no_progress

    authors = session.poses()
    copy = work / plugin_name
    shutil.copytree(session.path, copy)
    s = Session.open(copy)
    plugin = load_plugin("poses", plugin_name)
    s.write_derived("poses", plugin.run(s, plugin.Params(), no_progress), {"plugin": plugin_name,
                                                                           "parameters": params_dict(plugin.Params())})
    scans = session.read_scans("lidar")
    points = scan_points(scans, 0.1, 15.0)
    mount = sensor_mount(session, "lidar")
    a, a_ok = lidar_poses(authors, scans.t, mount)
    p, p_ok = lidar_poses(s.poses(), scans.t, mount)
    both = a_ok & p_ok
    steps_a, steps_p = step_fits(points, a, both), step_fits(points, p, both)
    map_a, map_p = map_fits(points, a, both, gap), map_fits(points, p, both, gap)
    has = np.isfinite(steps_a) & np.isfinite(steps_p)
    stretches = []
    for lo in range(0, len(points), STRETCH):
        m = np.zeros(len(points), bool)
        m[lo:lo + STRETCH] = True
        if (m & both).sum() >= STRETCH // 2:
            stretches.append({"scans": f"{lo}-{min(lo + STRETCH, len(points)) - 1}",
                              "map_authors": round(float(np.nanmean(map_a[m & both])), 5),
                              "map_plugin": round(float(np.nanmean(map_p[m & both])), 5)})
    return {"scans": int(both.sum()), "step_authors": round(float(np.mean(steps_a[has])), 5),
            "step_plugin": round(float(np.mean(steps_p[has])), 5),
            "authors_step_worse": round(float(np.mean(steps_a[has] > steps_p[has])), 3),
            "map_authors": round(float(np.nanmean(map_a[both])), 5), "map_plugin": round(float(np.nanmean(map_p[both])), 5),
            "stretches": stretches}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path, help="the ble-rss-robot folder")
    parser.add_argument("--cache", type=Path, help="imported sessions (shared with benchmarks/slam.py)")
    parser.add_argument("--plugins", default="grid", help="poses plugins, comma-separated")
    parser.add_argument("--gap", type=int, default=20, help="map fit: against scans more than this many scans away")
    args = parser.parse_args()
    jobs = find_jobs([args.dataset], args.plugins.split(","), ["full"])
    if not jobs:
        sys.exit(f"consistency: {args.dataset}: not the ble-rss-robot dataset (no calibration/calib3_scan.txt)")
    results = []
    for job in jobs:
        with tempfile.TemporaryDirectory(prefix="h4lo-consistency-") as tmp:
            session, _ = _session(job, Path(tmp), args.cache)
            r = run_figures(session, job["plugin"], Path(tmp), args.gap)
        print(f"{job['dataset']:16} {job['plugin']:9} {r['scans']} scans  steps: authors {r['step_authors']:.4f} / "
              f"plugin {r['step_plugin']:.4f} m² (authors worse on {r['authors_step_worse']:.0%})  map: authors "
              f"{r['map_authors']:.5f} / plugin {r['map_plugin']:.5f} m²", flush=True)
        for st in r["stretches"]:
            print(f"    scans {st['scans']:9}  map: authors {st['map_authors']:.5f} / plugin {st['map_plugin']:.5f} m²")
        results.append({"dataset": job["dataset"], "plugin": job["plugin"], **r})
    print(json.dumps({"benchmark": "consistency", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      "gap": args.gap, "results": results}))


if __name__ == "__main__":
    main()
