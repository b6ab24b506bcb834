"""Benchmark: the workbench's session page of a 16-minute session is interactive ≤ 2 s after load.

    .venv/bin/python benchmarks/workbench.py [--workspace DIR] [--poses grid|reference] [--loads 7]

Without ``--workspace`` it simulates a 16-minute walk (``h4lo simulate``, seed 16) into
``out/bench-workbench/walk16`` once and runs the real stages on it (``h4lo run``, grid SLAM by
default, so the page has an occupancy map and loop closures), then reuses it. It starts
``h4lo serve`` on the workspace (its own process) and opens the session page in headless Chromium
``--loads`` times, each in a fresh browser context (nothing cached). A load is interactive when the
page marks ``h4lo-ready``: its data fetched and every layer drawn, the occupancy map included.
Prints each load's figures, the server's time per part of the page's data (the parts marked lazy
are fetched when their layer or panel is first shown), the median against the budget, and ends
with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from browser import launch_chromium  # noqa: E402  (the system's Chromium, never a download)

BUDGET_S = 2.0
SESSION = "walk16"


def prepare(session: Path, minutes: float, poses: str) -> None:
    """Simulate the session and run the stages, unless that was done before."""
    h4lo = str(Path(sys.executable).with_name("h4lo"))
    if not (session / "session.toml").is_file():
        subprocess.run([h4lo, "simulate", "--out", str(session), "--seed", "16", "--minutes", str(minutes)], check=True)
    if not (session / "derived/fingerprints/provenance.json").is_file():
        started = time.perf_counter()
        subprocess.run([h4lo, "run", str(session), "--poses", poses, "--json"], check=True, stdout=subprocess.DEVNULL)
        print(f"stages run in {time.perf_counter() - started:.0f} s (once)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(workspace: Path, port: int) -> subprocess.Popen:
    """``h4lo serve`` on loopback, once it answers."""
    server = subprocess.Popen([str(Path(sys.executable).with_name("h4lo")), "serve", str(workspace),
                               "--listen", f"127.0.0.1:{port}"], stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2):
                return server
        except OSError:
            time.sleep(0.2)
    server.kill()
    raise SystemExit("h4lo serve did not answer within 60 s")


def server_parts(session_path: Path) -> dict[str, float]:
    """Seconds the server spends on each part of the page's data (in this process)."""
    from h4lo.serve import views
    from h4lo.session import Session

    s = Session.open(session_path)
    parts = {"view": lambda: views.session_view(s), "map png": lambda: views.map_png(s, 0),
             "loops (lazy)": lambda: views.loops_view(s), "localisation (lazy)": lambda: views.localisation_view(s),
             "streams (lazy)": lambda: views.streams_health(s)}
    out = {}
    for name, make in parts.items():
        started = time.perf_counter()
        make()
        out[name] = time.perf_counter() - started
    return out


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_load(browser, url: str, server_pid: int) -> dict[str, float]:
    """Open the page in a fresh context: the ready mark and the page's own requests (s), the
    server's CPU time for the load and the page's main-thread task time (Chrome's own count)."""
    context = browser.new_context(viewport={"width": 1400, "height": 850})
    page = context.new_page()
    cdp = context.new_cdp_session(page)
    cdp.send("Performance.enable")
    before = cpu_seconds(server_pid)
    try:
        page.goto(url)
        page.wait_for_selector("body[data-ready]", timeout=120000)
        if page.evaluate("document.body.dataset.ready") != "1":
            raise SystemExit(f"the page failed: {page.inner_text('#status')}")
        timing = page.evaluate("""() => {
            const ready = performance.getEntriesByName("h4lo-ready")[0].startTime;
            const res = performance.getEntriesByType("resource").map((r) => [r.name, r.startTime, r.responseEnd]);
            return {ready, res};
        }""")
        tasks = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}["TaskDuration"]
    finally:
        context.close()
    out = {"ready": timing["ready"] / 1000.0, "server_cpu": cpu_seconds(server_pid) - before, "page_tasks": tasks}
    for name, start, end in timing["res"]:
        key = "view" if name.endswith("/view") else "map" if "/map/" in name else None
        if key:
            out[key] = (end - start) / 1000.0
    return out


def main() -> None:
    from playwright.sync_api import sync_playwright

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workspace", type=Path, default=REPO / "out" / "bench-workbench")
    parser.add_argument("--session", default=SESSION, help="the session's folder inside the workspace")
    parser.add_argument("--minutes", type=float, default=16.0)
    parser.add_argument("--poses", default="grid", help="poses plugin for a new session")
    parser.add_argument("--loads", type=int, default=7)
    args = parser.parse_args()
    session_path = args.workspace / args.session
    prepare(session_path, args.minutes, args.poses)

    from h4lo.serve.views import loops_view, session_view
    from h4lo.session import Session

    view = session_view(Session.open(session_path))
    size = len(json.dumps(view))
    loops = len(loops_view(Session.open(session_path))["loops"]) if view["has_graph"] else 0
    print(f"session {session_path}: {view['path']['n'] if view['path'] else 0} poses ({len(view['path']['x'])} drawn), "
          f"{len(view['states']['states']) if view['states'] else 0} states, {loops} loop closures; "
          f"the page's first data {size / 1e6:.2f} MB")
    for name, seconds in server_parts(session_path).items():
        print(f"  server: {name:<20} {seconds:6.3f} s")

    port = free_port()
    server = start_server(args.workspace, port)
    loads = []
    try:
        with sync_playwright() as pw:
            browser = launch_chromium(pw)
            url = f"http://127.0.0.1:{port}/s/{args.session}"
            one_load(browser, url, server.pid)  # the server's first request imports its modules
            for k in range(args.loads):
                loads.append(one_load(browser, url, server.pid))
                x = loads[-1]
                print(f"  load {k + 1}: interactive {x['ready']:.3f} s (view data {x.get('view', 0):.3f} s, map image "
                      f"{x.get('map', 0):.3f} s; CPU: server {x['server_cpu']:.2f} s, page main thread {x['page_tasks']:.2f} s)")
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    ready = [x["ready"] for x in loads]
    median = statistics.median(ready)
    load = os.getloadavg()[0]
    server_cpu = statistics.median(x["server_cpu"] for x in loads)
    page_tasks = statistics.median(x["page_tasks"] for x in loads)
    print(f"interactive: median {median:.3f} s of {len(ready)} loads (min {min(ready):.3f}, max {max(ready):.3f}), "
          f"budget {BUDGET_S:g} s -> {median / BUDGET_S:.2f} of budget (load average {load:.1f} on {os.cpu_count()} cores)")
    print(f"CPU per load (does not depend on the load): server {server_cpu:.2f} s, page main thread {page_tasks:.2f} s")
    print(json.dumps({
        "benchmark": "workbench", "session_minutes": args.minutes, "poses": view["path"]["n"] if view["path"] else 0,
        "page_data_bytes": size, "interactive_s_median": round(median, 3), "interactive_s_runs": [round(r, 3) for r in ready],
        "view_s_median": round(statistics.median(x.get("view", 0.0) for x in loads), 3),
        "map_s_median": round(statistics.median(x.get("map", 0.0) for x in loads), 3),
        "server_cpu_s_median": round(server_cpu, 3), "page_task_s_median": round(page_tasks, 3),
        "load_average": round(load, 2), "within_budget": median <= BUDGET_S,
    }))


if __name__ == "__main__":
    main()
