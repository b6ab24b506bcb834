"""The workbench's ASGI app (Starlette): pages, the session data the page draws, and the actions.

Every action calls the library function the matching CLI command calls (``h4lo frame``, ``h4lo
floor``, ``h4lo room``, ``h4lo state``, ``h4lo loops``, ``h4lo checkpoint``, ``h4lo run``), so
the session folder stays the one truth and ``h4lo run`` reproduces what was done here.
"""
from __future__ import annotations

import asyncio
import contextlib
import json
import math
import secrets
from pathlib import Path
from typing import Any, Callable

import numpy as np
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from h4lo.errors import BusyError, H4loError
from h4lo.serve import views
from h4lo.serve.jobs import Jobs, run_session_stages
from h4lo.serve.security import Guard, confine
from h4lo.session import MANIFEST, Session

STATIC = Path(__file__).with_name("static")
MAX_JSON_BYTES = 1 << 20
PLAN_TYPES = {"image/png": "png", "image/jpeg": "jpeg", "application/pdf": "pdf",
              "application/geo+json": "geojson", "application/json": "geojson"}


class Workbench:
    """The state behind the routes: the workspace folder, its h4lo.toml, the jobs."""

    def __init__(self, workspace: Path):
        from h4lo.pipeline import load_config

        self.root = Path(workspace).resolve()
        if not self.root.is_dir():
            raise H4loError(f"{workspace}: not a folder (expected a workspace of sessions)")
        self.config_path = self.root / "h4lo.toml"
        self.config = load_config(self.config_path if self.config_path.is_file() else None)
        self.jobs = Jobs()

    def session_path(self, sid: str) -> Path:
        """The folder of the session ``sid`` (a workspace-relative path), confined to the workspace."""
        path = self.root if sid == "." else confine(self.root, sid)
        if not (path / MANIFEST).is_file():
            raise H4loError(f"{sid!r}: not a session of this workspace")
        return path

    def session(self, sid: str) -> Session:
        """The session ``sid``, opened (its manifest validated)."""
        return Session.open(self.session_path(sid))


def create_app(workspace: Path, *, token: str | None = None, require_token: bool = False,
               hosts: set[str] | None = None) -> Any:
    """The app over ``workspace``, wrapped in the :class:`Guard`. Without ``token`` a random page
    token is made (loopback use: it only protects state-changing requests)."""
    bench = Workbench(workspace)
    page_token = token or secrets.token_urlsafe(24)
    shell = (STATIC / "app.html").read_text().replace("{{TOKEN}}", page_token)

    async def page(request: Request) -> Response:
        return HTMLResponse(shell, headers={"cache-control": "no-store"})

    async def workspace_api(request: Request) -> Response:
        from h4lo.serve.workspace import find_targets, model_row, session_row

        sessions, models = await asyncio.to_thread(find_targets, bench.root)
        rows = await asyncio.to_thread(lambda: [session_row(bench.root, s, bench.config, bench.config_path)
                                                for s in sessions])
        return JSONResponse({"workspace": str(bench.root), "sessions": rows,
                             "models": [model_row(bench.root, m) for m in models]})

    def session_json(view: Callable[[Session], Any]) -> Callable[[Request], Any]:
        """A route answering ``view(session)`` as JSON, computed in a worker thread."""
        async def route(request: Request) -> Response:
            s = bench.session(request.path_params["sid"])
            return JSONResponse(await asyncio.to_thread(view, s))

        return route

    async def map_image(request: Request) -> Response:
        s = bench.session(request.path_params["sid"])
        data = await asyncio.to_thread(views.map_png, s, int(request.path_params["floor"]))
        return Response(data, media_type="image/png", headers={"cache-control": "private, max-age=3600"})

    async def plan_file(request: Request) -> Response:
        from h4lo.plans import floor_entry

        s = bench.session(request.path_params["sid"])
        entry = floor_entry(s, int(request.path_params["floor"]))
        key = "geojson" if request.path_params["kind"] == "geojson" else "plan"
        if not entry.get(key):
            raise H4loError(f"floor {entry.get('index')}: no {key}")
        path = confine(s.path, entry[key])
        media = {".png": "image/png", ".jpg": "image/jpeg", ".geojson": "application/geo+json"}.get(path.suffix)
        if media is None or not path.is_file():
            raise H4loError(f"{entry[key]}: not a stored plan")
        return FileResponse(path, media_type=media, headers={"cache-control": "no-cache"})

    async def state_api(request: Request) -> Response:
        s = bench.session(request.path_params["sid"])
        return JSONResponse(await asyncio.to_thread(views.state_detail, s, int(request.path_params["state"])))

    async def coverage_api(request: Request) -> Response:
        s = bench.session(request.path_params["sid"])
        return JSONResponse(await asyncio.to_thread(views.coverage, s, request.query_params.get("ap")))

    async def report_file(request: Request) -> Response:
        s = bench.session(request.path_params["sid"])
        path = s.derived_dir("report") / "report.html"
        if not path.is_file():
            raise H4loError(f"{path}: no report yet (run the pipeline)")
        return FileResponse(path, media_type="text/html")

    # -- actions ---------------------------------------------------------------------------
    async def floor_api(request: Request) -> Response:
        from h4lo.plans import set_floor

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        height = body.get("height")
        entry = set_floor(s, _int(body, "index"), name=body.get("name"),
                          height=None if height in (None, "") else _number(height, "height"))
        return JSONResponse(entry)

    async def plan_upload(request: Request) -> Response:
        from h4lo.plans import MAX_PLAN_BYTES, attach_plan, plan_kind

        s = bench.session(request.path_params["sid"])
        floor = int(request.path_params["floor"])
        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if ctype not in PLAN_TYPES:
            raise H4loError(f"upload: content type {ctype!r}; expected one of {', '.join(sorted(PLAN_TYPES))}")
        data = await _body(request, MAX_PLAN_BYTES)
        name = f"upload ({ctype}, {len(data)} bytes)"
        if plan_kind(data, name) != PLAN_TYPES[ctype]:
            raise H4loError(f"{name}: the content is not what its type says")
        return JSONResponse(await asyncio.to_thread(attach_plan, s, floor, data, name))

    async def plan_scale(request: Request) -> Response:
        from h4lo.plans import set_extent, set_scale

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        floor = int(request.path_params["floor"])
        if "extent" in body:
            return JSONResponse(set_extent(s, floor, _numbers(body, "extent", 4)))
        p1, p2 = _numbers(body, "p1", 2), _numbers(body, "p2", 2)
        return JSONResponse(set_scale(s, floor, tuple(p1), tuple(p2), _number(body.get("distance"), "distance")))

    async def fit_api(request: Request) -> Response:
        from h4lo.frame import fit_points

        body = await _json(request)
        pts = _pairs(body)
        pose, rms = fit_points(pts[:, :2], pts[:, 2:])
        residuals = _residuals(pose, pts)
        return JSONResponse({"x": float(pose[0]), "y": float(pose[1]), "yaw_deg": math.degrees(pose[2]),
                             "rms_m": rms, "residuals_m": residuals})

    async def frame_api(request: Request) -> Response:
        from h4lo.frame import register

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        reference = str(body.get("reference") or "")
        if "pairs" in body:
            pts = _pairs(body)
            out = register(s, points=(pts[:, :2], pts[:, 2:]), reference=reference)
        else:
            x, y, deg = _numbers(body, "transform", 3)
            out = register(s, transform=np.array([x, y, math.radians(deg)]), reference=reference)
        return JSONResponse(out)

    async def match_api(request: Request) -> Response:
        from h4lo.frame import match_to

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        other = bench.session(str(body.get("to", "")))
        pose, name, detail = await asyncio.to_thread(match_to, s, other)
        return JSONResponse({"x": float(pose[0]), "y": float(pose[1]), "yaw_deg": math.degrees(pose[2]),
                             "reference": name, **detail})

    async def room_api(request: Request) -> Response:
        from h4lo.rooms import delete_room, set_room

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        if body.get("delete"):
            delete_room(s, str(body.get("name", "")))
            return JSONResponse({"deleted": body.get("name")})
        return JSONResponse(set_room(s, str(body.get("name", "")), _int(body, "floor"), body.get("polygon")))

    async def state_edit_api(request: Request) -> Response:
        from h4lo.session_edits import add_state_edit, clear_state_edits, state_edits

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        action = body.get("action")
        if action == "clear":
            clear_state_edits(s)
            return JSONResponse(state_edits(s))
        n = {"split": 3, "merge": 4, "exclude": 2}.get(action)
        if n is None:
            raise H4loError(f"state edit {action!r}: expected split, merge, exclude or clear")
        return JSONResponse(add_state_edit(s, action, _numbers(body, "values", n), _int(body, "floor")))

    async def loop_api(request: Request) -> Response:
        from h4lo.session_edits import set_rejected

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        pairs = set_rejected(s, _number(body.get("t_from"), "t_from"), _number(body.get("t_to"), "t_to"),
                             bool(body.get("rejected", True)))
        return JSONResponse({"rejected_loops": pairs})

    async def checkpoint_api(request: Request) -> Response:
        from h4lo.evaluate import checkpoints as cp

        s, body = bench.session(request.path_params["sid"]), await _json(request)
        path = s.path / cp.CHECKPOINTS
        if body.get("delete"):
            cp.delete_checkpoint(path, _number(body.get("t"), "t"))
        else:
            cp.add_checkpoint(path, _number(body.get("t"), "t"), _number(body.get("x"), "x"),
                              _number(body.get("y"), "y"), _int(body, "floor"))
        return JSONResponse(cp.session_checkpoint_errors(s))

    async def run_api(request: Request) -> Response:
        from h4lo.pipeline import STAGES

        sid = request.path_params["sid"]
        s, body = bench.session(sid), await _json(request)
        last = body.get("stage") or STAGES[-1]
        if last not in STAGES:
            raise H4loError(f"run: unknown stage {last!r}; expected one of {', '.join(STAGES)}")
        stages = STAGES[: STAGES.index(last) + 1]
        job = bench.jobs.start(sid, f"run up to {last}", lambda j: run_session_stages(
            s.path, bench.config, bench.config_path if bench.config_path.is_file() else None, stages, j),
            key=str(s.path.resolve()))
        return JSONResponse({"job": job.id})

    async def job_events(request: Request) -> Response:
        job = bench.jobs.jobs.get(int(request.path_params["job"]))
        if job is None:
            raise H4loError(f"no job {request.path_params['job']}")

        async def stream():
            sent = 0
            while True:
                events = job.events[sent:]
                for event in events:
                    yield f"data: {json.dumps(event)}\n\n"
                sent += len(events)
                if job.done and sent >= len(job.events):
                    return
                if await request.is_disconnected():
                    return
                await asyncio.sleep(0.2)

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"cache-control": "no-store", "x-accel-buffering": "no"})

    async def user_error(request: Request, exc: H4loError) -> Response:
        return JSONResponse({"error": str(exc)}, status_code=409 if isinstance(exc, BusyError) else 400)

    def edits(handler: Callable[[Request], Any]) -> Callable[[Request], Any]:
        """``handler`` run holding its session against workbench runs (refused while one writes it)."""
        async def held(request: Request) -> Response:
            with bench.jobs.editing(str(bench.session_path(request.path_params["sid"]).resolve())):
                return await handler(request)
        return held

    sid = "{sid:path}"
    routes = [
        Route("/", page), Route(f"/s/{sid}", page),
        Route("/api/workspace", workspace_api),
        Route(f"/api/session/{sid}/view", session_json(views.session_view)),
        Route(f"/api/session/{sid}/streams", session_json(views.streams_health)),
        Route(f"/api/session/{sid}/loops", session_json(views.loops_view)),
        Route(f"/api/session/{sid}/localisation", session_json(views.localisation_view)),
        Route(f"/api/session/{sid}/map/{{floor:int}}.png", map_image),
        Route(f"/api/session/{sid}/planfile/{{floor:int}}/{{kind}}", plan_file),
        Route(f"/api/session/{sid}/state/{{state:int}}", state_api),
        Route(f"/api/session/{sid}/coverage", coverage_api),
        Route(f"/api/session/{sid}/report", report_file),
        Route(f"/api/session/{sid}/floor", edits(floor_api), methods=["POST"]),
        Route(f"/api/session/{sid}/plan/{{floor:int}}", edits(plan_upload), methods=["PUT"]),
        Route(f"/api/session/{sid}/plan/{{floor:int}}/scale", edits(plan_scale), methods=["POST"]),
        Route("/api/fit", fit_api, methods=["POST"]),
        Route(f"/api/session/{sid}/frame", edits(frame_api), methods=["POST"]),
        Route(f"/api/session/{sid}/match", match_api, methods=["POST"]),
        Route(f"/api/session/{sid}/room", edits(room_api), methods=["POST"]),
        Route(f"/api/session/{sid}/state-edit", edits(state_edit_api), methods=["POST"]),
        Route(f"/api/session/{sid}/loop", edits(loop_api), methods=["POST"]),
        Route(f"/api/session/{sid}/checkpoint", edits(checkpoint_api), methods=["POST"]),
        Route(f"/api/session/{sid}/run", run_api, methods=["POST"]),
        Route("/api/jobs/{job:int}/events", job_events),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    @contextlib.asynccontextmanager
    async def lifespan(app):
        yield
        await asyncio.to_thread(bench.jobs.shutdown)

    app = Starlette(routes=routes, exception_handlers={H4loError: user_error}, lifespan=lifespan)
    app.state.bench = bench
    return Guard(app, page_token=page_token, require_token=require_token, hosts=hosts)


# -- request bodies -------------------------------------------------------------------------
async def _body(request: Request, limit: int) -> bytes:
    """The request body, refused once it exceeds ``limit`` bytes (checked while reading)."""
    declared = request.headers.get("content-length")
    if declared is not None and (not declared.isdigit() or int(declared) > limit):
        raise H4loError(f"upload: {declared} bytes; at most {limit} are accepted")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise H4loError(f"upload: more than {limit} bytes; refused")
        chunks.append(chunk)
    return b"".join(chunks)


async def _json(request: Request) -> dict:
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        raise H4loError("request: expected a JSON body (content-type application/json)")
    try:
        body = json.loads(await _body(request, MAX_JSON_BYTES) or b"{}")
    except (ValueError, UnicodeDecodeError) as exc:
        raise H4loError(f"request: malformed JSON ({exc})") from None
    if not isinstance(body, dict):
        raise H4loError("request: expected a JSON object")
    return body


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise H4loError(f"{name}: expected a number, got {value!r}")
    try:
        out = float(value)
    except ValueError:
        raise H4loError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(out):
        raise H4loError(f"{name}: expected a finite number, got {value!r}")
    return out


def _int(body: dict, name: str) -> int:
    value = body.get(name, 0)
    if isinstance(value, bool) or not isinstance(value, int):
        raise H4loError(f"{name}: expected an integer, got {value!r}")
    return value


def _numbers(body: dict, name: str, n: int) -> list[float]:
    values = body.get(name)
    if not isinstance(values, list) or len(values) != n:
        raise H4loError(f"{name}: expected a list of {n} numbers, got {values!r}")
    return [_number(v, name) for v in values]


def _pairs(body: dict) -> np.ndarray:
    pairs = body.get("pairs")
    if not isinstance(pairs, list) or len(pairs) < 2 or len(pairs) > 1000:
        raise H4loError("pairs: expected 2 to 1000 [x, y, bx, by] point pairs")
    return np.array([_numbers({"pair": p}, "pair", 4) for p in pairs])


def _residuals(pose: np.ndarray, pts: np.ndarray) -> list[float]:
    from h4lo.geometry import transform_points

    return np.round(np.hypot(*(pts[:, 2:] - transform_points(pose, pts[:, :2])).T), 4).tolist()
