"""Benchmark of the kiss-icp poses plugin on the Freiburg 2D SLAM benchmark logs (slam-2d).

For each bag: KISS-ICP alone (backend.close_loops = false) and with h4lo's loop closure back end; the
relation metric of Kümmerle et al. 2009 (mean ± std translational error in m, absolute rotational
error in deg) and the odometry's scans per second. Prints the figures, then one JSON line.

    .venv/bin/python plugins/h4lo-kiss-icp/benchmarks/slam2d.py [--datasets DIR] [--only NAME]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from h4lo.geometry import Trajectory, read_tum, relative
from h4lo.params import make_params
from h4lo.plugins import load_plugin
from h4lo.stage import StageResult, no_progress
from h4lo.session import Scans, Session

DATASETS = ("mit-csail", "aces")
REPO = Path(__file__).resolve().parents[3]


def bag_session(bag: Path, out: Path) -> Session:
    """A session with the bag's /scan as ``lidar`` and /odom as ``odometry`` (session clock = bag stamps)."""
    try:
        from h4lo.importers.rosbag import RosbagImporter  # the project's importer, when it exists
    except ImportError:
        return _private_bag_session(bag, out)
    plugin = RosbagImporter()
    return plugin.import_session(bag, out, plugin.Params())


def _private_bag_session(bag: Path, out: Path) -> Session:
    from rosbags.highlevel import AnyReader

    t, ranges, angles, odom = [], [], [], []
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages(connections=[c for c in reader.connections if c.topic in ("/scan", "/odom")]):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if conn.topic == "/scan":
                r = np.array(msg.ranges, dtype=np.float32)
                r[~np.isfinite(r) | (r >= msg.range_max) | (r < msg.range_min)] = 0
                t.append(stamp)
                ranges.append(r)
                angles.append(msg.angle_min + msg.angle_increment * np.arange(len(r), dtype=np.float32))
            else:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                odom.append([stamp, p.x, p.y, np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))])
    session = Session.create(out, bag.stem, notes=f"converted from {bag.name} by the kiss-icp benchmark")
    offsets = np.concatenate([[0], np.cumsum([len(r) for r in ranges])])
    all_r = np.concatenate(ranges)
    session.write_scans("lidar", Scans(np.array(t), offsets, np.concatenate(angles), all_r, np.zeros(len(all_r), np.uint8)))
    odom = np.array(odom)
    _, first = np.unique(odom[:, 0], return_index=True)
    session.write_trajectory("odometry", Trajectory(odom[first, 0], odom[first, 1:]))
    return session


def relation_errors(traj: Trajectory, relations: Path) -> dict:
    """Kümmerle et al.'s metric: mean ± std of translational (m) and absolute rotational (deg) errors."""
    rel = np.loadtxt(relations, ndmin=2)
    idx = [np.clip(np.searchsorted(traj.t, rel[:, c]), 1, len(traj.t) - 1) for c in (0, 1)]
    idx = [np.where(np.abs(traj.t[i - 1] - rel[:, c]) < np.abs(traj.t[i] - rel[:, c]), i - 1, i) for c, i in enumerate(idx)]
    gap = max(float(np.max(np.abs(traj.t[i] - rel[:, c]))) for c, i in enumerate(idx))
    err = relative(rel[:, [2, 3, 7]], relative(traj.poses[idx[0]], traj.poses[idx[1]]))
    trans, rot = np.hypot(err[:, 0], err[:, 1]), np.degrees(np.abs(err[:, 2]))
    return {"n": len(rel), "trans_mean": float(trans.mean()), "trans_std": float(trans.std()),
            "rot_mean": float(rot.mean()), "rot_std": float(rot.std()), "max_stamp_gap": gap}


def run(session: Session, values: dict) -> tuple[StageResult, float]:
    plugin = load_plugin("poses", "kiss-icp")
    params = make_params(plugin, values, "benchmark")
    started = time.perf_counter()
    result = plugin.run(session, params, no_progress)
    return result, time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", type=Path, default=REPO.parent / "shared" / "datasets" / "slam-2d")
    parser.add_argument("--only", choices=DATASETS)
    parser.add_argument("--set", action="append", default=[], help="NAME=VALUE plugin parameter")
    parser.add_argument("--keep", type=Path, help="folder to keep the trajectories (TUM) in")
    args = parser.parse_args()
    values = dict(item.split("=", 1) for item in args.set)
    figures = {}
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in [args.only] if args.only else DATASETS:
            session = bag_session(args.datasets / f"{name}.orig.bag", Path(tmp) / name)
            row = {}
            for label, lc in (("kiss_icp_alone", "false"), ("with_loop_closure", "true")):
                result, seconds = run(session, {**values, "backend.close_loops": lc})
                out = (args.keep or Path(tmp)) / f"{name}-{label}.tum"
                out.write_text(result.files["trajectory.tum"])
                errors = relation_errors(read_tum(out), args.datasets / f"{name}.relations")
                row[label] = {**errors, "seconds": round(seconds, 2), **result.summary}
                print(f"{name:10s} {label:18s} trans {errors['trans_mean']:.3f} ± {errors['trans_std']:.3f} m  "
                      f"rot {errors['rot_mean']:.2f} ± {errors['rot_std']:.2f} deg  "
                      f"odometry {result.summary['odometry_scans_per_second']:.0f} scans/s "
                      f"({result.summary['odometry_scans_per_cpu_second']:.0f} per CPU s)  "
                      f"loops {result.summary['loop_closures']}  total {seconds:.1f} s", flush=True)
            figures[name] = row
    print(json.dumps({"benchmark": "kiss-icp", "params": values, "load_average": os.getloadavg()[0],
                      "results": figures}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
