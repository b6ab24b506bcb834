#!/usr/bin/env python
"""Pose-graph solvers side by side: h4lo's own sparse Gauss-Newton (``optimise_graph``) and GTSAM's
Levenberg-Marquardt on the same graphs, with the same noise and the same Huber loss on loops.

    benchmarks/posegraph.py GRAPH.json... [--repeat 3]

Each ``graph.json`` (written by the ``grid`` or ``kiss-icp`` plugin) gives the front end's motion
(its odometry edges, composed into the initial poses) and the kept loops. Both solvers start from
the front-end poses with node 0 held; the figures are the median seconds of ``--repeat`` solves,
the final cost (sum of squared whitened residuals, Huber-weighted loops) and the largest difference
between the two solutions. Prints one line per graph and a final JSON line.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from h4lo.geometry import compose, relative, wrap_angle
from h4lo.slam.backend import BackendParams, optimise_graph


def load_graph(path: Path, params: BackendParams) -> dict:
    """Initial poses, edges, their measurements, square-root information and Huber thresholds."""
    doc = json.loads(Path(path).read_text())
    n = len(doc["nodes"])
    odo = [e for e in doc["edges"] if e["kind"] == "odometry"]
    loops = [e for e in doc["edges"] if e["kind"] == "loop"]
    steps = np.array([[e["dx"], e["dy"], e["dyaw"]] for e in sorted(odo, key=lambda e: e["from"])])
    x0 = np.zeros((n, 3))
    for k, d in enumerate(steps):
        x0[k + 1] = compose(x0[k], d)
    edges = odo + loops
    odo_w = [1 / params.odometry_sigma_xy] * 2 + [1 / np.radians(params.odometry_sigma_yaw_deg)]
    loop_w = [1 / params.loop_sigma_xy] * 2 + [1 / np.radians(params.loop_sigma_yaw_deg)]
    return {
        "x0": x0,
        "ei": np.array([e["from"] for e in edges]), "ej": np.array([e["to"] for e in edges]),
        "z": np.array([[e["dx"], e["dy"], e["dyaw"]] for e in edges]),
        "sqrt_info": np.array([odo_w] * len(odo) + [loop_w] * len(loops)),
        "huber": np.r_[np.full(len(odo), np.inf), np.full(len(loops), params.huber)],
        "loops": len(loops),
    }


def cost(x: np.ndarray, g: dict) -> float:
    """Sum of the Huber-weighted squared whitened residuals (2 x GTSAM's error)."""
    res = relative(x[g["ei"]], x[g["ej"]]) - g["z"]
    res[:, 2] = wrap_angle(res[:, 2])
    r = np.linalg.norm(res * g["sqrt_info"], axis=1)
    k = g["huber"]
    inlier = r <= k
    return float(np.sum(r[inlier] ** 2) + np.sum(2 * k[~inlier] * r[~inlier] - k[~inlier] ** 2))


def solve_gtsam(g: dict, iterations: int) -> np.ndarray:
    """The same graph by GTSAM: BetweenFactorPose2 (Huber on loops), a tight prior on node 0, LM."""
    import gtsam

    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for k, p in enumerate(g["x0"]):
        values.insert(k, gtsam.Pose2(*p))
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*g["x0"][0]), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    for i, j, z, w, k in zip(g["ei"], g["ej"], g["z"], g["sqrt_info"], g["huber"]):
        noise = gtsam.noiseModel.Diagonal.Sigmas(1.0 / w)
        if np.isfinite(k):
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), noise)
        graph.add(gtsam.BetweenFactorPose2(int(i), int(j), gtsam.Pose2(*z), noise))
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(iterations)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
    return np.array([[result.atPose2(k).x(), result.atPose2(k).y(), result.atPose2(k).theta()]
                     for k in range(len(g["x0"]))])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("graphs", nargs="+", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=50)
    args = parser.parse_args()
    params = BackendParams()
    rows = []
    for path in args.graphs:
        g = load_graph(path, params)
        times = {"own": [], "gtsam": []}
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            own = optimise_graph(g["x0"], g["ei"], g["ej"], g["z"], g["sqrt_info"], g["huber"], args.iterations)
            times["own"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ref = solve_gtsam(g, args.iterations)
            times["gtsam"].append(time.perf_counter() - t0)
        gap = np.hypot(*(own[:, :2] - ref[:, :2]).T)
        row = {"graph": str(path), "nodes": len(g["x0"]), "loops": g["loops"],
               "own_s": round(float(np.median(times["own"])), 3), "gtsam_s": round(float(np.median(times["gtsam"])), 3),
               "own_cost": round(cost(own, g), 3), "gtsam_cost": round(cost(ref, g), 3),
               "max_xy_gap_m": round(float(gap.max()), 5),
               "max_yaw_gap_deg": round(float(np.degrees(np.abs(wrap_angle(own[:, 2] - ref[:, 2])).max())), 4)}
        rows.append(row)
        print(f"{path.name:40} {row['nodes']:6} nodes {row['loops']:4} loops  own {row['own_s']:.3f} s  "
              f"gtsam {row['gtsam_s']:.3f} s  cost {row['own_cost']:.3f} / {row['gtsam_cost']:.3f}  "
              f"gap {row['max_xy_gap_m']:.5f} m {row['max_yaw_gap_deg']:.4f} deg", flush=True)
    print(json.dumps({"benchmark": "posegraph", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      "results": rows}))


if __name__ == "__main__":
    main()
