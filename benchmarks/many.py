"""Benchmark: many sessions at once (issue 20). ``h4lo run`` over N simulated sessions with
``--jobs 1``, ``--jobs 2`` and ``--dask local`` (2 workers) in one run, the outputs compared byte
for byte; and the peak memory of ``h4lo train`` over K small sessions.

    .venv/bin/python benchmarks/many.py [--sessions 8] [--minutes 1] [--modes 1,2,dask] [--poses grid]
    .venv/bin/python benchmarks/many.py --modes 2          # one mode, e.g. to pair two whole processes
    .venv/bin/python benchmarks/many.py --train 10,30,100  # train's peak memory over 10, 30, 100 sessions

The sessions are simulated once (``h4lo simulate --seed i``) into ``out/bench-many/``; every run
works on fresh copies of them (nothing cached). Each mode's time is the wall time of the whole
``h4lo run`` process, its CPU time that of the process and of every task (as the workers measured
it, ``cpu_seconds`` in the JSON document). Targets:
``--jobs 2`` ≥ 1.6× faster than ``--jobs 1`` on 4 one-minute sessions of this 2-core machine;
outputs identical in every mode; train's peak memory sub-linear in the number of sessions.
Prints the figures and ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from h4lo.batch.compare import derived_outputs, differences

REPO = Path(__file__).resolve().parents[1]
H4LO = str(Path(sys.executable).with_name("h4lo"))
MODES = {"1": ["--jobs", "1"], "2": ["--jobs", "2"], "dask": ["--dask", "local", "--jobs", "2"]}
TARGET_SPEEDUP = 1.6


def simulated(folder: Path, count: int, minutes: float) -> list[Path]:
    """``count`` simulated sessions of ``minutes`` in ``folder`` (seeds 0, 1, ...), made once."""
    paths = [folder / f"m{minutes:g}-s{i}" for i in range(count)]
    for seed, path in enumerate(paths):
        if not (path / "session.toml").is_file():
            shutil.rmtree(path, ignore_errors=True)
            subprocess.run([H4LO, "simulate", "--out", str(path), "--seed", str(seed), "--minutes", str(minutes)],
                           check=True, stdout=subprocess.DEVNULL)
    return paths


def fresh_copies(sessions: list[Path], folder: Path) -> list[Path]:
    """Copies of ``sessions`` in ``folder`` without their ``derived/`` (so every stage runs)."""
    copies = []
    for session in sessions:
        copy = folder / session.name
        shutil.copytree(session, copy, ignore=lambda d, names: ["derived"] if Path(d) == session else [])
        copies.append(copy)
    return copies


def timed(command: list[str]) -> tuple[float, float, bytes]:
    """Run ``command``: its wall seconds, CPU seconds (its own and its waited-for children's; not
    the workers of a batch, which the forkserver or dask reaps) and what it printed on stdout."""
    before, started = os.times(), time.perf_counter()
    done = subprocess.run(command, capture_output=True)
    wall, after = time.perf_counter() - started, os.times()
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}): {done.stderr.decode()[-500:]}")
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return wall, cpu, done.stdout


def run_mode(mode: str, sessions: list[Path], poses: str) -> tuple[dict[str, float], dict[str, dict[str, bytes]]]:
    """One mode over fresh copies of ``sessions`` (always at the same paths, which outputs name):
    its figures and every copy's outputs."""
    folder = REPO / "out" / "bench-many-work"
    shutil.rmtree(folder, ignore_errors=True)
    try:
        copies = fresh_copies(sessions, folder)
        wall, cpu, stdout = timed([H4LO, "run", *map(str, copies), "--poses", poses, "--json", *MODES[mode]])
        document = json.loads(stdout)  # one session: its own document, several: a batch's
        workers = sum(task["cpu_seconds"] for task in document.get("tasks", []))  # not reaped by h4lo run
        figures = {"wall_s": wall, "cpu_s": cpu + workers, "ok": document.get("ok", 1)}
        outputs = {copy.name: derived_outputs(copy) for copy in copies}
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return figures, outputs


def run_modes(args: argparse.Namespace) -> dict:
    """The modes side by side on the same sessions, in turn, ``--repeat`` times."""
    sessions = simulated(REPO / "out" / "bench-many", args.sessions, args.minutes)
    modes = args.modes.split(",")
    runs: dict[str, list[dict[str, float]]] = {m: [] for m in modes}
    reference, mismatches = None, {}
    for _ in range(args.repeat):
        for mode in modes:
            figures, outputs = run_mode(mode, sessions, args.poses)
            runs[mode].append(figures)
            if reference is None:
                reference = outputs
            differ = [f"{s}/{name}" for s in outputs for name in differences(reference[s], outputs[s])]
            mismatches[mode] = sorted(set(mismatches.get(mode, [])) | set(differ))
            print(f"--jobs/--dask {mode:>4}: {figures['wall_s']:6.1f} s wall, {figures['cpu_s']:6.1f} s CPU, "
                  f"{figures['ok']}/{len(sessions)} ok, {len(differ)} files differ from the first run", flush=True)
    median = {m: sorted(r["wall_s"] for r in runs[m])[len(runs[m]) // 2] for m in modes}
    result = {"benchmark": "many", "sessions": len(sessions), "minutes": args.minutes, "poses": args.poses,
              "wall_s_median": {m: round(v, 2) for m, v in median.items()},
              "wall_s_runs": {m: [round(r["wall_s"], 2) for r in runs[m]] for m in modes},
              "cpu_s_median": {m: round(sorted(r["cpu_s"] for r in runs[m])[len(runs[m]) // 2], 2) for m in modes},
              "identical_outputs": not any(mismatches.values()), "load_average": round(os.getloadavg()[0], 2),
              "cores": len(os.sched_getaffinity(0))}
    if "1" in median:
        for mode in (m for m in modes if m != "1"):
            ratio = median["1"] / median[mode]
            result[f"speedup_{mode}_vs_1"] = round(ratio, 2)
            print(f"speed-up of {mode} over --jobs 1: {ratio:.2f}× (target {TARGET_SPEEDUP}× for --jobs 2)")
    for mode, names in mismatches.items():
        if names:
            print(f"{mode}: outputs differ from the first run in {', '.join(names[:5])}")
    print(f"machine: {result['cores']} cores, load average {result['load_average']}")
    return result


def train_memory(args: argparse.Namespace) -> dict:
    """Peak memory of ``h4lo train`` over copies of small sessions (reference poses; the distinct
    walks' buildings 100 m apart in one frame), for each count."""
    counts = [int(c) for c in args.train.split(",")]
    distinct = simulated(REPO / "out" / "bench-many", min(args.sessions, max(counts)), args.train_minutes)
    for i, session in enumerate(distinct):  # a campus: the simulated buildings side by side in one frame
        if not (session / "derived" / "poses" / "provenance.json").is_file():
            subprocess.run([H4LO, "poses", str(session), "--plugin", "reference"], check=True, stdout=subprocess.DEVNULL)
            subprocess.run([H4LO, "frame", str(session), "--transform", f"{100 * i},0,0", "--reference", "campus"],
                           check=True, stdout=subprocess.DEVNULL)
    peaks = {}
    for count in counts:
        with tempfile.TemporaryDirectory(prefix="h4lo-train-", dir=REPO / "out") as folder:
            sessions = []
            for i in range(count):  # the distinct walks over and over, each copy a session of its own
                copy = Path(folder) / f"s{i:03d}"
                shutil.copytree(distinct[i % len(distinct)], copy)
                sessions.append(str(copy))
            started = time.perf_counter()
            with open(Path(folder) / "stderr", "w+b") as stderr:
                process = subprocess.Popen([H4LO, "train", *sessions, "--out", str(Path(folder) / "model"), "--json"],
                                           stdout=subprocess.DEVNULL, stderr=stderr)
                _, status, usage = os.wait4(process.pid, 0)
                if status != 0:
                    stderr.seek(0)
                    raise SystemExit(f"h4lo train over {count} sessions failed: {stderr.read().decode()[-500:]}")
            peaks[count] = usage.ru_maxrss / 1024.0  # kB on Linux
            print(f"train over {count:4d} sessions: peak {peaks[count]:7.1f} MB, "
                  f"{time.perf_counter() - started:6.1f} s", flush=True)
    small, large = counts[0], counts[-1]
    growth = peaks[large] / peaks[small]
    print(f"peak memory grows {growth:.2f}× for {large / small:g}× the sessions "
          f"({'sub-linear' if growth < large / small else 'not sub-linear'})")
    return {"benchmark": "many-train-memory", "session_minutes": args.train_minutes,
            "peak_mb": {str(c): round(p, 1) for c, p in peaks.items()}, "growth": round(growth, 2),
            "sessions_growth": large / small, "sub_linear": growth < large / small}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--minutes", type=float, default=1.0)
    parser.add_argument("--modes", default="1,2,dask", help="comma-separated: 1 (--jobs 1), 2, dask (--dask local)")
    parser.add_argument("--repeat", type=int, default=1, help="rounds of every mode in turn")
    parser.add_argument("--poses", default="grid", help="poses plugin (grid: the LiDAR SLAM of a real survey)")
    parser.add_argument("--train", default="", help="session counts for train's peak memory, e.g. 10,30,100")
    parser.add_argument("--train-minutes", type=float, default=0.25)
    args = parser.parse_args()
    (REPO / "out").mkdir(exist_ok=True)
    print(json.dumps(train_memory(args) if args.train else run_modes(args)))


if __name__ == "__main__":
    main()
