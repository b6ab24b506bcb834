#!/usr/bin/env python
"""SLAM benchmark: relation error (Kümmerle et al.) of the poses plugins on the 2D laser datasets.

    benchmarks/slam.py DATASET_DIR... [--plugins grid,kiss-icp] [--variants full,6m]

Every ``*.clf`` / ``*.bag`` with a ``*.relations`` beside it (``mit-csail.orig.bag`` goes with
``mit-csail.relations``) is imported (carmen / rosbag importer) and run by each installed plugin
(``grid``, and ``kiss-icp`` when installed), in a fresh process per run so that peak memory is
per run. Variant ``full`` uses the plugin defaults; ``6m`` cuts ranges to 6 m and ignores odometry,
as the helmet's RPLIDAR would see the building (run once per relations file). A ``ble-rss-robot``
folder adds its calib3/calib4 runs, compared with the authors' poses (ATE after SE(2) alignment).
``--simulate MINUTES`` adds a simulated helmet survey of that length (seed 16, one floor, 10 Hz
RPLIDAR in a 13 m building, simulation not timed), compared with its ground truth: the long
survey where every place is revisited many times. Prints one line per run and a final JSON line.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

VARIANTS = {"full": {}, "6m": {"max_range": 6.0, "use_odometry": False}}


def find_jobs(dirs: list[Path], plugins: list[str], variants: list[str]) -> list[dict]:
    """One job per (source file, plugin, variant)."""
    jobs = []
    for folder in dirs:
        if (folder / "calibration" / "calib3_scan.txt").is_file():
            for run in ("calib3", "calib4"):
                for plugin in plugins:
                    jobs.append({"dataset": f"ble-robot-{run}", "source": str(folder), "importer": "ble-robot",
                                 "import_params": {"run": run}, "plugin": plugin, "variant": "full",
                                 "relations": None})
            continue
        seen_relations: set[str] = set()
        for source in sorted(list(folder.glob("*.clf")) + list(folder.glob("*.bag"))):
            relations = folder / (source.name.split(".")[0] + ".relations")
            if not relations.is_file():
                continue
            for variant in variants:
                if variant != "full" and str(relations) in seen_relations:
                    continue
                for plugin in plugins:
                    jobs.append({"dataset": source.name, "source": str(source),
                                 "importer": "carmen" if source.suffix == ".clf" else "rosbag",
                                 "import_params": {}, "plugin": plugin, "variant": variant,
                                 "relations": str(relations)})
            seen_relations.add(str(relations))
    return jobs


def run_job(job: dict) -> dict:
    """Import, run the plugin and measure (inside the child process)."""
    from h4lo.evaluate.slam import ate, read_relations, relation_errors
    from h4lo.geometry import read_tum
    from h4lo.params import make_params
    from h4lo.plugins import load_plugin
    from h4lo.stage import no_progress

    simulated = job["importer"] == "simulate"
    with tempfile.TemporaryDirectory(prefix="h4lo-bench-") as tmp:
        if simulated:  # the simulation is not timed
            from h4lo.simulate import simulate_session

            session = simulate_session(Path(tmp) / "s", **job["import_params"])
        t0, c0 = time.perf_counter(), time.process_time()
        if not simulated:
            importer = load_plugin("importers", job["importer"])
            session = importer.import_session(Path(job["source"]), Path(tmp) / "s",
                                              make_params(importer, job["import_params"], "import"))
        t_import = time.perf_counter() - t0
        plugin = load_plugin("poses", job["plugin"])
        params = make_params(plugin, {**job.get("set", {}), **VARIANTS[job["variant"]]}, "poses")
        t1, c1 = time.perf_counter(), time.process_time()
        result = plugin.run(session, params, no_progress)
        t_run, c_run = time.perf_counter() - t1, time.process_time() - c1
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        path = Path(tmp) / "trajectory.tum"
        path.write_text(result.files["trajectory.tum"])
        traj = read_tum(path)
        out = {**{k: job[k] for k in ("dataset", "plugin", "variant")}, "set": job.get("set", {}), "scans": len(traj),
               "import_s": round(t_import, 2), "run_s": round(t_run, 2), "run_cpu_s": round(c_run, 2),
               "scans_per_s": round(len(traj) / wall, 1), "scans_per_cpu_s": round(len(traj) / cpu, 1),
               "loop_closures": result.summary.get("loop_closures"),
               "peak_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
        if job["relations"]:
            res = relation_errors(traj, read_relations(Path(job["relations"])), 1e-3, job["relations"])
            out.update({k: round(res[k], 4) for k in ("trans_mean", "trans_std", "rot_mean_deg", "rot_std_deg",
                                                      "trans_median")})
        else:
            res = ate(traj, session.read_trajectory("ground_truth") if simulated else session.poses())
            out.update({"ate_rmse": round(res["rmse"], 4), "ate_median": round(res["median"], 4), "ate_n": res["n"]})
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="*", type=Path)
    parser.add_argument("--plugins", default="grid,kiss-icp", help="poses plugins to run (missing ones skipped)")
    parser.add_argument("--variants", default="full,6m")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel (timings then share the CPU)")
    parser.add_argument("--simulate", type=float, default=0.0, metavar="MINUTES",
                        help="add a simulated helmet survey of this many minutes")
    parser.add_argument("--only", default="", help="only datasets whose name contains this")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="extra grid parameter for every run (repeatable)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_job(json.loads(args.one))))
        return
    from h4lo.plugins import list_plugins

    installed = {p.name for p in list_plugins("poses")}
    plugins = [p for p in args.plugins.split(",") if p in installed]
    jobs = find_jobs(args.dirs, plugins, args.variants.split(","))
    if args.simulate > 0:
        jobs += [{"dataset": f"simulated-{args.simulate:g}min", "source": "", "importer": "simulate",
                  "import_params": {"seed": 16, "floors": 1, "minutes": args.simulate}, "plugin": plugin,
                  "variant": "full", "relations": None} for plugin in plugins]
    jobs = [j for j in jobs if args.only in j["dataset"]]
    extra = dict(item.split("=", 1) for item in args.set)
    for job in jobs:
        job["set"] = extra if job["plugin"] == "grid" else {}
    results = []
    with ThreadPoolExecutor(max(args.jobs, 1)) as pool:
        for res in pool.map(_child, jobs):
            results.append(res)
            _print(res)
    print(json.dumps({"benchmark": "slam", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      "jobs": args.jobs, "set": extra, "results": results}))


def _child(job: dict) -> dict:
    """Run one job in a fresh interpreter and return its figures (or the error's last line)."""
    proc = subprocess.run([sys.executable, __file__, "--one", json.dumps(job)], capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {**{k: job[k] for k in ("dataset", "plugin", "variant")}, "error": tail}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _print(res: dict) -> None:
    """One line of figures per run."""
    head = f"{res['dataset']:22} {res['plugin']:9} {res['variant']:5}"
    if "error" in res:
        print(f"{head} FAILED: {res['error']}", flush=True)
    elif "trans_mean" in res:
        print(f"{head} trans {res['trans_mean']:.4f} ± {res['trans_std']:.4f} m  rot {res['rot_mean_deg']:.3f} ± "
              f"{res['rot_std_deg']:.3f} deg  {res['scans_per_s']:6.1f} scans/s ({res['scans_per_cpu_s']:.1f}/cpu-s)  "
              f"loops {res['loop_closures']}  peak {res['peak_mb']:.0f} MB", flush=True)
    else:
        print(f"{head} ATE rmse {res['ate_rmse']:.3f} m (median {res['ate_median']:.3f}, {res['ate_n']} poses)  "
              f"{res['scans_per_s']:6.1f} scans/s ({res['scans_per_cpu_s']:.1f}/cpu-s)  peak {res['peak_mb']:.0f} MB",
              flush=True)


if __name__ == "__main__":
    main()
