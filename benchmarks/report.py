"""Benchmark: render the report of a 16-minute session (budget: < 15 s, < 5 MB).

    .venv/bin/python benchmarks/report.py [--session DIR] [--poses reference|grid] [--repeat 3]

Without ``--session`` it simulates a 16-minute walk (``h4lo simulate``, seed 16) into
``out/bench-report-16min`` once and runs the real stages on it (``h4lo run``, reference poses by
default), then reuses it.
Prints the time of every section, the median of ``--repeat`` full renders and the file size, and
ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from h4lo.params import make_params
from h4lo.plugins import list_plugins, load_plugin
from h4lo.report.build import build_report
from h4lo.report.context import ReportContext

REPO = Path(__file__).resolve().parents[1]
BUDGET_S = 15.0
BUDGET_BYTES = 5_000_000


def prepare(path: Path, minutes: float, poses: str) -> None:
    """Simulate the session and run the stages, unless that was done before."""
    h4lo = str(Path(sys.executable).with_name("h4lo"))
    if not (path / "session.toml").is_file():
        subprocess.run([h4lo, "simulate", "--out", str(path), "--seed", "16", "--minutes", str(minutes)],
                       check=True)
    if not (path / "derived/fingerprints/provenance.json").is_file():
        started = time.perf_counter()
        subprocess.run([h4lo, "run", str(path), "--poses", poses, "--json"], check=True,
                       stdout=subprocess.DEVNULL)
        print(f"stages run in {time.perf_counter() - started:.0f} s (once)")


def section_times(path: Path) -> dict[str, float]:
    """Seconds per section plugin, each on a fresh context (so artefact reading is included)."""
    times = {}
    for info in list_plugins("report_sections"):
        plugin = load_plugin("report_sections", info.name)
        ctx = ReportContext(path)
        ctx.params = make_params(plugin, {}, info.name)
        started = time.perf_counter()
        plugin.render(ctx)
        times[info.name] = time.perf_counter() - started
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session", type=Path, default=REPO / "out" / "bench-report-16min")
    parser.add_argument("--minutes", type=float, default=16.0)
    parser.add_argument("--poses", default="reference",
                        help="poses plugin for a new session (grid SLAM takes over 20 CPU-minutes on 16 minutes)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    prepare(args.session, args.minutes, args.poses)
    ctx = ReportContext(args.session)
    traj = ctx.trajectory()
    duration = float(traj.t[-1] - traj.t[0])
    print(f"session {args.session}: {duration / 60:.1f} min, {len(traj)} poses, "
          f"{len(ctx.states())} states, {len(ctx.labels()['t'])} RSS samples")
    for name, seconds in sorted(section_times(args.session).items(), key=lambda kv: -kv[1]):
        print(f"  section {name:<13} {seconds:6.2f} s")
    out = args.session.parent / "bench-report.html"
    runs, cpu = [], []
    for _ in range(args.repeat):
        started, started_cpu = time.perf_counter(), time.process_time()
        build_report(args.session, out)
        runs.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
    median = statistics.median(runs)
    load = os.getloadavg()[0]
    size = out.stat().st_size
    print(f"full report: median {median:.2f} s of {args.repeat} ({', '.join(f'{r:.2f}' for r in runs)}), "
          f"budget {BUDGET_S:g} s -> {median / BUDGET_S:.2f} of budget")
    print(f"CPU time of this process: median {statistics.median(cpu):.2f} s "
          f"(machine load average {load:.1f} on {os.cpu_count()} cores)")
    print(f"file size: {size / 1e6:.2f} MB, budget {BUDGET_BYTES / 1e6:g} MB -> {size / BUDGET_BYTES:.2f} of budget")
    print(json.dumps({
        "benchmark": "report", "session_minutes": round(duration / 60, 2), "poses": len(traj),
        "render_s_median": round(median, 3), "render_s_runs": [round(r, 3) for r in runs],
        "cpu_s_median": round(statistics.median(cpu), 3), "load_average": round(load, 2),
        "bytes": size, "within_time_budget": median < BUDGET_S, "within_size_budget": size < BUDGET_BYTES,
    }))


if __name__ == "__main__":
    main()
