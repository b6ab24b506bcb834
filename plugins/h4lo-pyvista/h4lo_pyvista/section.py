"""The ``view3d`` report section: trajectory, occupancy maps and states of every floor in 3D."""

from __future__ import annotations

import html
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.params import Params as BaseParams
from h4lo.params import param
from h4lo.report import ReportContext, Section, SectionPlugin
from h4lo_pyvista.scene import FloorMap, Scene


def scene_of(ctx: ReportContext) -> Scene:
    """Collect the trajectory, the maps at their floor heights and the states from a report context."""
    traj = ctx.trajectory()
    heights = {int(f.get("index", i)): float(f.get("height", 0.0))
               for i, f in enumerate(ctx.manifest.get("floors", []))}
    maps = []
    for floor in ctx.floors():
        occ = ctx.optional(ctx.occupancy_map, floor)
        if occ is not None:
            maps.append(FloorMap(occ.image, occ.resolution, occ.origin, heights.get(floor, 0.0)))
    states = ctx.optional(ctx.states)
    rows = np.zeros((0, 5))
    if states is not None and len(states):
        z = np.array([heights.get(int(f), 0.0) for f in states.floor])
        rows = np.column_stack([states.x, states.y, z, states.size, states.n_samples])
    return Scene(np.column_stack([traj.xy, traj.z]), traj.t, rows, maps)


class View3DSection(SectionPlugin, name="view3d", title="3D view of the floors", order=12):
    """An off-screen pyvista/VTK view of multi-floor sessions (single-floor ones unless ``always``)."""

    @dataclass
    class Params(BaseParams):
        always: bool = param(False, "also render single-floor sessions")
        width: int = param(1400, "image width (px)", ge=200, le=4000)
        height: int = param(900, "image height (px)", ge=200, le=4000)
        timeout_s: float = param(120.0, "the renderer process is stopped after this long (s)", gt=0)

    def render(self, ctx: ReportContext) -> Section | None:
        if ctx.kind == "model":
            return None  # a model dir has no walk to show
        scene = scene_of(ctx)
        floors = np.unique(ctx.trajectory_floors(ctx.trajectory()))  # the stairs between are no floors
        if len(floors) < 2 and len(scene.maps) < 2 and not ctx.params.always:
            return None
        png = render_png(scene, (ctx.params.width, ctx.params.height), ctx.params.timeout_s)
        walked = ", ".join(html.escape(ctx.floor_name(int(f))) for f in floors)
        note = (f"<p>{_count(len(floors), 'floor')} walked ({walked}), {_count(len(scene.maps), 'occupancy map')}, "
                f"{_count(len(scene.states), 'state')}; path coloured by time, start green, end red.</p>")
        return self.section(note + ctx.png_bytes(png, "3D view of the floors"))


def _count(n: int, thing: str) -> str:
    return f"{n} {thing}{'' if n == 1 else 's'}"


def render_png(scene: Scene, size: tuple[int, int], timeout_s: float) -> bytes:
    """Render in a child process (a VTK crash then costs only this view); PNG bytes."""
    with tempfile.TemporaryDirectory(prefix="h4lo-view3d-") as tmp:
        scene_path, out = Path(tmp) / "scene.npz", Path(tmp) / "view.png"
        scene.save(scene_path)
        command = [sys.executable, "-m", "h4lo_pyvista.render", str(scene_path), str(out),
                   str(size[0]), str(size[1])]
        try:
            run = subprocess.run(command,
                                 capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise H4loError(f"3D view: the VTK renderer took longer than {timeout_s:g} s") from None
        if run.returncode != 0 or not out.is_file():
            last = (run.stderr.strip().splitlines() or ["no message"])[-1]
            raise H4loError(f"3D view: the VTK renderer failed (exit {run.returncode}: {last})")
        return out.read_bytes()
