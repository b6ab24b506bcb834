"""The workbench in real headless Chromium against a real uvicorn server on 127.0.0.1.

One server and one browser for the module: open the workspace and a session; upload a plan,
set its scale, click three point pairs and save ([frame] equals `h4lo frame --points` on the same
points); name a room and find it in the states; reject a loop and see the graph re-optimised.
Screenshots go to test-artifacts/workbench/.
"""
from __future__ import annotations

import json
import socket
import shutil
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import uvicorn
from click.testing import CliRunner
from PIL import Image
from playwright.sync_api import sync_playwright

from h4lo.cli import main
from h4lo.frame import read_map_points
from h4lo.geometry import transform_points
from h4lo.pipeline import run_pipeline
from h4lo.serve.app import create_app
from h4lo.serve.security import allowed_hosts
from h4lo.session import Session
from h4lo.simulate import simulate_session
from h4lo.stage import no_progress

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from browser import CHROMIUM, launch_chromium  # noqa: E402

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "workbench"
TRUE_FRAME = (np.radians(30.0), 0.04)  # the plan: the map turned by 30 deg, drawn at 4 cm per pixel


def wait_for(page, expression: str, timeout: float = 30.0) -> None:
    """Poll a JS expression until it is truthy (the page's CSP forbids wait_for_function's eval)."""
    end = time.monotonic() + timeout
    while not page.evaluate(f"() => Boolean({expression})"):
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {expression}")
        time.sleep(0.1)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def workbench(tmp_path_factory):
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is required for the browser test")
    root = tmp_path_factory.mktemp("workspace")
    session = simulate_session(root / "walk", seed=3, minutes=0.75)
    run_pipeline(session, {}, {}, {}, None, lambda s: no_progress, ("poses", "states"))  # what the page draws
    port = free_port()
    app = create_app(root, hosts=allowed_hosts("127.0.0.1", port))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = launch_chromium(pw)
        page = browser.new_page(viewport={"width": 1400, "height": 850})
        problems: list[str] = []
        outside: list[str] = []
        page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        page.on("request", lambda r: outside.append(r.url)
                if not r.url.startswith((f"http://127.0.0.1:{port}/", "data:", "blob:")) else None)
        yield {"page": page, "base": f"http://127.0.0.1:{port}", "root": root, "session": session.path, "app": app,
               "problems": problems, "outside": outside}
        browser.close()
    server.should_exit = True
    thread.join(timeout=10)


def open_session(wb):
    page = wb["page"]
    page.goto(f"{wb['base']}/s/walk")
    page.wait_for_selector("body[data-ready='1']", timeout=30000)
    return page


def test_workspace_and_session_pages_open(workbench):
    page = workbench["page"]
    page.goto(workbench["base"] + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=30000)
    assert "up to date" in page.inner_text("#sessions")
    page.screenshot(path=str(ARTIFACTS / "workspace.png"))
    page.click("a.session-link")
    page.wait_for_selector("body[data-ready='1']", timeout=30000)
    wait_for(page, "document.querySelector('canvas.posed-image') && window.h4lo.mapImage._img.complete")
    assert page.locator("path.path-line").count() == 1
    assert page.locator("path.state").count() > 10
    page.click("button[data-tab=streams]")
    assert "lidar" in page.inner_text("#streams")
    page.screenshot(path=str(ARTIFACTS / "session.png"))
    assert workbench["problems"] == [] and workbench["outside"] == []


def plan_png(session: Path, path: Path) -> tuple[np.ndarray, float, np.ndarray]:
    """A plan drawn from the session's own map turned by 30 degrees at 4 cm per pixel with its
    lower-left corner at the building origin, and two scale marks; returns the true frame, the
    marks' distance (m) and their pixel centres."""
    yaw, m_per_px = TRUE_FRAME
    pts, _ = read_map_points(Session.open(session).derived_dir("poses"))
    turned = transform_points(np.array([0.0, 0.0, yaw]), pts)
    shift = 1.0 - turned.min(axis=0)
    frame = np.array([shift[0], shift[1], yaw])
    b = transform_points(frame, pts)
    w, h = (np.ceil((b.max(axis=0) + 1.0) / m_per_px)).astype(int)
    img = np.full((h, w), 255, np.uint8)
    u, v = (b[:, 0] / m_per_px).astype(int), (h - 1 - b[:, 1] / m_per_px).astype(int)
    img[v, u] = 40
    marks = np.array([[10, h - 11], [w - 11, h - 11]])
    for mu, mv in marks:
        img[mv - 2:mv + 3, mu - 2:mu + 3] = 0
    Image.fromarray(img).save(path)
    return frame, float((marks[1, 0] - marks[0, 0]) * m_per_px), marks


def screen(page, which: str, x: float, y: float) -> dict:
    return page.evaluate(f"(() => {{ const p = window.h4lo.{which}.latLngToContainerPoint(L.latLng({y}, {x}));"
                         f" const r = window.h4lo.{which}.getContainer().getBoundingClientRect();"
                         f" return {{x: p.x + r.left, y: p.y + r.top}}; }})()")


def test_plan_scale_and_three_point_pairs_give_the_cli_frame(workbench, tmp_path):
    page = open_session(workbench)
    session = workbench["session"]
    frame, distance, marks = plan_png(session, tmp_path / "plan.png")
    page.click("button[data-tab=plan]")
    page.set_input_files("#plan-file", str(tmp_path / "plan.png"))
    page.click("#upload-plan")
    wait_for(page, "window.h4lo.data.floors[0].plan_extent !== null")
    extent = page.evaluate("window.h4lo.data.floors[0].plan_extent")
    height_px = Image.open(tmp_path / "plan.png").size[1]
    s0 = (extent[2] - extent[0]) / Image.open(tmp_path / "plan.png").size[0]
    page.fill("#scale-distance", f"{distance:.4f}")
    page.click("#set-scale")
    page.evaluate(f"window.h4lo.map.fitBounds([L.latLng({extent[1]}, {extent[0]}), L.latLng({extent[3]}, {extent[2]})], {{animate: false}})")
    for mu, mv in marks:  # the marks' centres on the plan as it is placed now
        p = screen(page, "map", extent[0] + (mu + 0.5) * s0, extent[1] + (height_px - mv - 0.5) * s0)
        page.mouse.click(p["x"], p["y"])
    wait_for(page, f"window.h4lo.data.floors[0].plan_extent[2] !== {extent[2]!r}")
    scaled = page.evaluate("window.h4lo.data.floors[0].plan_extent")
    assert scaled[2] / Image.open(tmp_path / "plan.png").size[0] == pytest.approx(TRUE_FRAME[1], rel=0.02)

    page.click("button[data-tab=register]")
    pts, _ = read_map_points(Session.open(session).derived_dir("poses"))
    picks = pts[[int(np.argmin(pts[:, 0])), int(np.argmax(pts[:, 0])), int(np.argmax(pts[:, 1]))]]
    for p in picks:
        page.evaluate(f"window.h4lo.smap.setView(L.latLng({p[1]}, {p[0]}), 5, {{animate: false}})")
        a = screen(page, "smap", *p)
        page.mouse.click(a["x"], a["y"])
        q = transform_points(frame, p[None])[0]
        page.evaluate(f"window.h4lo.map.setView(L.latLng({q[1]}, {q[0]}), 5, {{animate: false}})")
        b = screen(page, "map", *q)
        page.mouse.click(b["x"], b["y"])
    page.wait_for_selector("#rms")
    pairs = page.evaluate("window.h4lo.reg.pairs")
    assert len(pairs) == 3
    fitted = page.inner_text("#rms")
    # drag the map over the plan: the RMS of the three pairs follows the mouse, before it is let go
    page.check("#drag")
    box = page.locator("#map").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 60, cy - 40, steps=5)
    pose = np.array(page.evaluate("window.h4lo.candidate"))
    p = np.array(pairs)
    live = np.sqrt(np.mean(np.sum((transform_points(pose, p[:, :2]) - p[:, 2:]) ** 2, axis=1)))
    assert page.inner_text("#rms") == f"RMS {live:.3f} m" != fitted
    page.mouse.up()
    page.click("#refit")  # back to the least-squares fit of the pairs
    wait_for(page, f"document.getElementById('rms').textContent === {fitted!r}")
    page.uncheck("#drag")
    page.evaluate("window.h4lo.map.fitBounds(window.h4lo.overlays.getLayers()[0].getLayers()[0].getBounds(), {animate: false})")
    page.screenshot(path=str(ARTIFACTS / "register.png"))
    page.click("#save-frame")
    wait_for(page, "window.h4lo.data.frame && window.h4lo.data.frame.method === 'control points'")
    saved = Session.open(session).manifest["frame"]

    copy = tmp_path / "copy"
    shutil.copytree(session, copy)
    (tmp_path / "points.csv").write_text("x,y,bx,by\n" + "".join(",".join(f"{v!r}" for v in p) + "\n" for p in pairs))
    out = CliRunner().invoke(main, ["frame", str(copy), "--points", str(tmp_path / "points.csv"), "--json"])
    assert out.exit_code == 0, out.output
    cli = json.loads(out.stdout)
    assert abs(saved["x"] - cli["x"]) < 0.01 and abs(saved["y"] - cli["y"]) < 0.01
    assert abs(saved["yaw_deg"] - cli["yaw_deg"]) < 0.01
    # the clicks found the plan's true placement of the map (to a few pixels)
    assert abs(saved["x"] - frame[0]) < 0.15 and abs(saved["y"] - frame[1]) < 0.15
    assert abs(saved["yaw_deg"] - np.degrees(frame[2])) < 1.0
    page.screenshot(path=str(ARTIFACTS / "registered.png"))
    assert workbench["problems"] == [] and workbench["outside"] == []


def test_a_named_room_reaches_the_states(workbench):
    page = open_session(workbench)
    path = page.evaluate("window.h4lo.data.path")  # the building frame the page draws in
    i = len(path["x"]) // 2
    s = {"x": path["x"][i], "y": path["y"][i]}
    page.click("button[data-tab=rooms]")
    page.fill("#room-name", "Kitchen")
    page.click("#draw-room")
    page.evaluate(f"window.h4lo.map.setView(L.latLng({s['y']}, {s['x']}), 5, {{animate: false}})")
    for dx, dy in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)):
        p = screen(page, "map", s["x"] + dx, s["y"] + dy)
        page.mouse.click(p["x"], p["y"])
    page.click("#finish-room")
    wait_for(page, "window.h4lo.data.rooms.length === 1")
    page.click("#run-states")
    page.wait_for_selector("#job-done", timeout=120000)
    named = [x for x in json.loads((workbench["session"] / "derived/states/states.json").read_text())["states"]
             if x.get("room") == "Kitchen"]
    assert named and all(abs(x["x"] - s["x"]) <= 0.5 and abs(x["y"] - s["y"]) <= 0.5 for x in named)
    wait_for(page, "window.h4lo.data.states.states.some(s => s.room === 'Kitchen')")
    page.screenshot(path=str(ARTIFACTS / "room.png"))
    assert workbench["problems"] == [] and workbench["outside"] == []


def test_rejecting_a_loop_re_optimises_and_h4lo_run_reproduces_it(workbench):
    page = open_session(workbench)
    before = json.loads((workbench["session"] / "derived/poses/graph.json").read_text())
    t = {n["id"]: n["t"] for n in before["nodes"]}
    loops = [(t[e["from"]], t[e["to"]]) for e in before["edges"] if e["kind"] == "loop"]
    assert loops
    page.click("button[data-tab=loops]")
    page.locator("#loops tr[data-loop='0'] button.reject").click()
    page.wait_for_selector("#job-done", timeout=240000)
    after = json.loads((workbench["session"] / "derived/poses/graph.json").read_text())
    ta, tb = loops[0]
    t2 = {n["id"]: n["t"] for n in after["nodes"]}
    assert not [e for e in after["edges"] if e["kind"] != "odometry" and t2[e["from"]] == ta and abs(t2[e["to"]] - tb) <= 2]
    assert after["nodes"] != before["nodes"]  # the graph was solved again
    page.screenshot(path=str(ARTIFACTS / "loops.png"))
    dry = CliRunner().invoke(main, ["run", str(workbench["session"]), "--dry-run", "--json"])
    assert dry.exit_code == 0, dry.output
    assert json.loads(dry.stdout)["stages"][0]["status"] == "cached"  # h4lo run gives the same poses
    assert workbench["problems"] == [] and workbench["outside"] == []


def request(wb, method: str, path: str, body: bytes = b"{}", headers: dict | None = None) -> int:
    req = urllib.request.Request(wb["base"] + path, data=body, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def test_state_changing_requests_need_the_token_and_the_origin(workbench):
    page = open_session(workbench)
    token = page.evaluate("document.querySelector('meta[name=h4lo-token]').content")
    body = json.dumps({"index": 0, "name": "Ground"}).encode()
    url = "/api/session/walk/floor"
    json_type = {"content-type": "application/json"}
    assert request(workbench, "POST", url, body, json_type) == 401
    assert request(workbench, "POST", url, body, {**json_type, "x-h4lo-token": "x" * len(token)}) == 401
    assert request(workbench, "POST", url, body, {**json_type, "x-h4lo-token": token,
                                                  "origin": "http://evil.example"}) == 403
    good = {**json_type, "x-h4lo-token": token, "origin": workbench["base"]}
    assert request(workbench, "POST", url, body, good) == 200
    assert request(workbench, "GET", "/api/session/..%2F..%2Fetc/view", None) == 400
    fake = b"%PDF-1.4 not really"
    assert request(workbench, "PUT", "/api/session/walk/plan/0", fake, {**good, "content-type": "image/png"}) == 400
    assert request(workbench, "PUT", "/api/session/walk/plan/0", fake, {**good, "content-type": "application/pdf"}) == 400
    assert request(workbench, "GET", "/api/workspace", None, {"host": "evil.example"}) == 403


def test_an_edit_while_a_workbench_run_writes_the_session_is_refused(workbench):
    page = open_session(workbench)
    token = page.evaluate("document.querySelector('meta[name=h4lo-token]').content")
    good = {"content-type": "application/json", "x-h4lo-token": token, "origin": workbench["base"]}
    body = json.dumps({"index": 0, "name": "Ground"}).encode()
    jobs = workbench["app"].app.state.bench.jobs
    running, release = threading.Event(), threading.Event()

    def work(job):
        running.set()
        release.wait(30)
        return {}

    job = jobs.start("walk", "a run", work, key=str(workbench["session"].resolve()))
    assert running.wait(30)
    try:
        assert request(workbench, "POST", "/api/session/walk/floor", body, good) == 409
    finally:
        release.set()
    with job.changed:
        job.changed.wait_for(lambda: job.done, timeout=30)
    assert request(workbench, "POST", "/api/session/walk/floor", body, good) == 200
