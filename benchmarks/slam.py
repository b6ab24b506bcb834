#!/usr/bin/env python
"""SLAM benchmark: relation error (Kümmerle et al.) and ATE of the poses plugins, with the defaults
and with the parameter set chosen without each dataset (leave one dataset out).

    benchmarks/slam.py DATASET_DIR... [--plugins grid,kiss-icp] [--variants full,6m]
                       [--simulate-seeds 21,22] [--cache DIR] [--loo CANDIDATES.json] [--jobs 2]

Every ``*.clf`` / ``*.bag`` with a ``*.relations`` beside it (``mit-csail.orig.bag`` goes with
``mit-csail.relations``) is imported (carmen / rosbag importer; with ``--cache`` once, into that
folder, keyed by the file, the import parameters and a hash of the importer's sources, so a
session imported by other code is never reused) and run by each installed plugin in a fresh process per run, so that peak memory is per
run. Relations are compared on the robot's poses (the LiDAR's pose composed with the inverse of
its ``mount`` when the importer found one). Besides the mean over all relations, every run prints
the mean of each time-gap class (< 5 s, 5–60 s, 60–600 s, > 600 s between the two poses): on
Freiburg hospital the first two are its local relations (about 6 s apart) and the last two its
revisits; a session with odometry also gets the same figures of its odometry alone (interpolated at
the scans' times: what the plugin adds over it). Variant ``6m`` cuts ranges to 6 m and ignores
odometry (the helmet's RPLIDAR view). A ``ble-rss-robot`` folder adds calib3/calib4 (ATE against
the authors' poses); ``--simulate-seeds`` adds simulated two-minute helmet walks of those seeds
(ATE against their truth; the tests use seeds 0–5). ``--simulate MINUTES`` adds the long survey (seed 16).

``--loo FILE`` holds candidate parameter sets per plugin (``{"grid": [{}, {"local.unknown": 0.1},
...]}``, ``{}`` = the defaults). Every candidate runs on every dataset; for each dataset the
candidate with the smallest geometric mean of its error ratios to the defaults on the datasets of
*the other* buildings is chosen (MIT CSAIL's ``.clf`` and ``.bag`` are one building, the BLE runs
one flat), and that dataset's figure with it is its left-out figure. Prints one line per
run, the leave-one-out table, and a final JSON line.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

VARIANTS = {"full": {}, "6m": {"max_range": 6.0, "use_odometry": False}}
GAPS = ((0.0, 5.0), (5.0, 60.0), (60.0, 600.0), (600.0, np.inf))


def gap_name(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}s" if np.isfinite(hi) else f">{lo:g}s"


def gap_classes(gap: np.ndarray) -> dict[str, np.ndarray]:
    """The relations (masks) of each non-empty time-gap class, by the classes' names."""
    return {gap_name(lo, hi): m for lo, hi in GAPS if (m := (gap >= lo) & (gap < hi)).any()}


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
            stem = source.name.split(".")[0]  # fr-clinic_robotlaser.orig.bag goes with fr-clinic.relations
            relations = next((folder / f"{name}.relations" for name in (stem, stem.split("_")[0])
                              if (folder / f"{name}.relations").is_file()), None)
            if relations is None:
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


def _session(job: dict, tmp: Path, cache: Path | None):
    """The job's session: imported (or simulated) into ``tmp``, or taken from / put into ``cache``;
    returns it and the seconds the import took (0 when cached or simulated)."""
    import h4lo.simulate
    from h4lo.params import make_params
    from h4lo.plugins import load_plugin, source_digest
    from h4lo.session import Session

    importer = None if job["importer"] == "simulate" else load_plugin("importers", job["importer"])
    key = f"{Path(job['source']).name or 'sim'}-{job['importer']}-{source_digest(h4lo.simulate if importer is None else importer)}-" + \
        "-".join(f"{k}{v}" for k, v in sorted(job["import_params"].items()))
    if cache is not None and (cache / key / "session.toml").is_file():
        return Session.open(cache / key), 0.0
    out = tmp / "s"
    t0 = time.perf_counter()
    if importer is None:
        session, took = h4lo.simulate.simulate_session(out, **job["import_params"]), 0.0  # the simulation is not timed
    else:
        session = importer.import_session(Path(job["source"]), out,
                                          make_params(importer, job["import_params"], "import"))
        took = time.perf_counter() - t0
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        part = cache / f".{key}.{time.time_ns()}"
        shutil.copytree(out, part)
        try:
            part.rename(cache / key)
        except OSError:  # another run cached it first
            shutil.rmtree(part)
    return session, took


def run_job(job: dict) -> dict:
    """Import, run the plugin and measure (inside the child process)."""
    from h4lo.evaluate.slam import ate, read_relations, relation_errors
    from h4lo.geometry import Trajectory, compose, interpolate_poses, inverse, read_tum
    from h4lo.params import make_params
    from h4lo.plugins import load_plugin
    from h4lo.slam.plugin import sensor_mount
    from h4lo.stage import no_progress

    with tempfile.TemporaryDirectory(prefix="h4lo-bench-") as tmp:
        cache = Path(job["cache"]) if job.get("cache") else None
        c0 = time.process_time()
        session, t_import = _session(job, Path(tmp), cache)
        c_import = time.process_time() - c0 if t_import else 0.0
        plugin = load_plugin("poses", job["plugin"])
        params = make_params(plugin, {**job.get("set", {}), **VARIANTS[job["variant"]]}, "poses")
        t1, c1 = time.perf_counter(), time.process_time()
        result = plugin.run(session, params, no_progress)
        t_run, c_run = time.perf_counter() - t1, time.process_time() - c1
        wall, cpu = t_import + t_run, c_import + c_run  # a cached session counts as a free import
        path = Path(tmp) / "trajectory.tum"
        path.write_text(result.files["trajectory.tum"])
        traj = read_tum(path)
        out = {**{k: job[k] for k in ("dataset", "plugin", "variant")}, "set": job.get("set", {}), "scans": len(traj),
               "import_s": round(t_import, 2), "run_s": round(t_run, 2), "run_cpu_s": round(c_run, 2),
               "scans_per_s": round(len(traj) / wall, 1), "scans_per_cpu_s": round(len(traj) / max(cpu, 1e-9), 1),
               "loop_closures": result.summary.get("loop_closures"), "segments": result.summary.get("segments", 1),
               "peak_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
        if job["relations"]:
            mount = sensor_mount(session, "lidar")  # relations are the robot's motion, not the LiDAR's
            robot = Trajectory(traj.t, compose(traj.poses, inverse(mount)))
            relations = read_relations(Path(job["relations"]))
            res = relation_errors(robot, relations, 1e-3, job["relations"])
            out.update({k: round(res[k], 4) for k in ("trans_mean", "trans_std", "rot_mean_deg", "rot_std_deg",
                                                      "trans_median")})
            classes = gap_classes(relations[:, 1] - relations[:, 0])
            out["gaps"] = {name: [int(m.sum()), round(float(res["trans"][m].mean()), 4),
                                  round(float(res["rot_deg"][m].mean()), 3)] for name, m in classes.items()}
            out["error"] = out["trans_mean"]
            if session.has_stream("odometry"):  # what the plugin adds over the robot's own odometry
                odo = session.read_trajectory("odometry")
                at_scans, valid = interpolate_poses(odo.t, odo.poses, traj.t, np.inf)
                if valid.all():
                    odo_res = relation_errors(Trajectory(traj.t, at_scans), relations, 1e-3, job["relations"])
                    out["odometry_trans_mean"] = round(odo_res["trans_mean"], 4)
                    out["odometry_gaps"] = {name: round(float(odo_res["trans"][m].mean()), 4)
                                            for name, m in classes.items()}
        else:
            simulated = job["importer"] == "simulate"
            res = ate(traj, session.read_trajectory("ground_truth") if simulated else session.poses())
            out.update({"ate_rmse": round(res["rmse"], 4), "ate_median": round(res["median"], 4), "ate_n": res["n"]})
            out["error"] = out["ate_rmse"]
        return out


def building(dataset: str) -> str:
    """The building a dataset was recorded in: MIT CSAIL's ``.clf`` and ``.bag`` are one run, the
    BLE robot's calibration runs one flat; leaving a dataset out leaves its building out."""
    return dataset.split(".")[0].split("_")[0].removesuffix("-calib3").removesuffix("-calib4")


def leave_one_out(results: list[dict], candidates: list[dict]) -> list[dict]:
    """Per dataset: its error with the defaults (candidate 0) and with the candidate chosen on the
    datasets of the other buildings (smallest geometric mean of error ratios to the defaults)."""
    table: dict[str, dict[int, float]] = {}
    for res in results:
        if "error" in res and res.get("candidate") is not None:
            table.setdefault(res["dataset"], {})[res["candidate"]] = res["error"]
    datasets = [d for d, row in table.items() if len(row) == len(candidates)]
    rows = []
    for left in datasets:
        others = [d for d in datasets if building(d) != building(left)]
        score = [np.exp(np.mean([np.log(table[d][c] / table[d][0]) for d in others])) if others else 1.0
                 for c in range(len(candidates))]
        chosen = int(np.argmin(score))
        rows.append({"dataset": left, "default": table[left][0], "chosen": candidates[chosen],
                     "left_out": table[left][chosen], "others_ratio": round(float(score[chosen]), 3)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="*", type=Path)
    parser.add_argument("--plugins", default="grid,kiss-icp", help="poses plugins to run (missing ones skipped)")
    parser.add_argument("--variants", default="full,6m")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel (timings then share the CPU)")
    parser.add_argument("--simulate", type=float, default=0.0, metavar="MINUTES",
                        help="add a simulated helmet survey of this many minutes (seed 16)")
    parser.add_argument("--simulate-seeds", default="", help="add two-minute simulated walks of these seeds")
    parser.add_argument("--cache", type=Path, help="keep imported sessions in this folder")
    parser.add_argument("--loo", type=Path, help="JSON candidate parameter sets per plugin (leave one dataset out)")
    parser.add_argument("--only", default="", help="only datasets whose name contains this")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="extra parameter of the plugins for every run (repeatable)")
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
    for seed in filter(None, args.simulate_seeds.split(",")):
        jobs += [{"dataset": f"simulated-seed{seed}", "source": "", "importer": "simulate",
                  "import_params": {"seed": int(seed), "floors": 1, "minutes": 2.0}, "plugin": plugin,
                  "variant": "full", "relations": None} for plugin in plugins]
    jobs = [j for j in jobs if args.only in j["dataset"]]
    extra = dict(item.split("=", 1) for item in args.set)
    candidates = json.loads(args.loo.read_text()) if args.loo else {}
    runs = []
    for job in jobs:
        job["cache"] = str(args.cache) if args.cache else ""
        sets = candidates.get(job["plugin"], [{}]) if job["variant"] == "full" else [{}]
        for c, cand in enumerate(sets):
            runs.append({**job, "set": {**extra, **cand}, "candidate": c if args.loo else None})
    results = []
    with ThreadPoolExecutor(max(args.jobs, 1)) as pool:
        for res in pool.map(_child, runs):
            results.append(res)
            _print(res)
    loo = {}
    for plugin, cands in candidates.items():
        rows = leave_one_out([r for r in results if r.get("plugin") == plugin and r.get("variant") == "full"], cands)
        loo[plugin] = rows
        for row in rows:
            print(f"LOO {plugin:9} {row['dataset']:30} defaults {row['default']:.4f}  left out {row['left_out']:.4f} "
                  f"with {json.dumps(row['chosen'])} (others' ratio {row['others_ratio']})", flush=True)
    print(json.dumps({"benchmark": "slam", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      "jobs": args.jobs, "set": extra, "results": results, "leave_one_out": loo}))


def _child(job: dict) -> dict:
    """Run one job in a fresh interpreter and return its figures (or the error's last line)."""
    proc = subprocess.run([sys.executable, __file__, "--one", json.dumps(job)], capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {**{k: job[k] for k in ("dataset", "plugin", "variant")}, "failed": tail}
    return {**json.loads(proc.stdout.strip().splitlines()[-1]), "candidate": job.get("candidate")}


def _print(res: dict) -> None:
    """One line of figures per run."""
    head = f"{res['dataset']:30} {res['plugin']:9} {res['variant']:5}"
    if "failed" in res:
        print(f"{head} FAILED: {res['failed']}", flush=True)
        return
    sets = f"  {json.dumps(res['set'])}" if res.get("set") else ""
    speed = (f"{res['scans_per_s']:6.1f} scans/s ({res['scans_per_cpu_s']:.1f}/cpu-s)  loops {res['loop_closures']}  "
             f"segments {res['segments']}  peak {res['peak_mb']:.0f} MB")
    if "trans_mean" in res:
        gaps = "  ".join(f"{name} {v[1]:.3f} (n={v[0]})" for name, v in res["gaps"].items())
        print(f"{head} trans {res['trans_mean']:.4f} ± {res['trans_std']:.4f} m  rot {res['rot_mean_deg']:.3f} deg  "
              f"[{gaps}]  {speed}{sets}", flush=True)
        if "odometry_gaps" in res:
            odo = "  ".join(f"{name} {v:.3f}" for name, v in res["odometry_gaps"].items())
            print(f"{'':30} {'odometry':9} {'':5} trans {res['odometry_trans_mean']:.4f} m  [{odo}]", flush=True)
    else:
        print(f"{head} ATE rmse {res['ate_rmse']:.3f} m (median {res['ate_median']:.3f}, {res['ate_n']} poses)  "
              f"{speed}{sets}", flush=True)


if __name__ == "__main__":
    main()
