"""The 3D view on a real two-floor simulated session, rendered off-screen by VTK."""

import base64
import io
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from h4lo.plugins import load_plugin
from h4lo.report import ReportContext
from h4lo.report.build import build_report
from h4lo.simulate import simulate_session
from h4lo_pyvista.scene import Scene
from h4lo_pyvista.section import scene_of

H4LO = str(Path(sys.executable).with_name("h4lo"))


@pytest.fixture(scope="module")
def two_floors(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("view3d") / "walk"
    simulate_session(path, seed=2, floors=2, minutes=1.0)
    run = subprocess.run([H4LO, "run", str(path), "--poses", "reference", "--report",
                          str(path.parent / "unused.html")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    return path


def view_of(page: str) -> np.ndarray:
    match = re.search(r'alt="3D view of the floors" src="data:image/png;base64,([^"]+)"', page)
    assert match, "no 3D view in the report"
    return matplotlib.image.imread(io.BytesIO(base64.b64decode(match.group(1))), format="png")


def test_plugin_is_registered_and_valid():
    plugin = load_plugin("report_sections", "view3d")
    assert plugin.api_version == 1 and plugin.Params().always is False
    with pytest.raises(ValueError, match="expected width >= 200"):
        plugin.Params(width=10)


def test_scene_collects_both_floors(two_floors):
    scene = scene_of(ReportContext(two_floors))
    heights = sorted({f["height"] for f in ReportContext(two_floors).manifest["floors"]})
    assert scene.path[:, 2].min() == pytest.approx(heights[0], abs=0.05)
    assert scene.path[:, 2].max() > (heights[0] + heights[1]) / 2  # the walk climbs the stairs
    assert set(np.round(scene.states[:, 2], 3)) <= set(np.round(heights, 3))
    assert len(scene.states) > 10


def test_scene_round_trips(tmp_path, two_floors):
    scene = scene_of(ReportContext(two_floors))
    scene.save(tmp_path / "s.npz")
    back = Scene.load(tmp_path / "s.npz")
    assert np.array_equal(back.path, scene.path) and np.array_equal(back.states, scene.states)


def test_report_has_a_rendered_3d_view(two_floors, tmp_path):
    page = build_report(two_floors, tmp_path / "r.html", {"view3d": {"width": "800", "height": "500"}},
                        only=["view3d"]).read_text()
    image = view_of(page)
    assert image.shape[:2] == (500, 800)
    rgb = image[..., :3]
    assert (rgb < 0.95).any(axis=2).mean() > 0.02  # something drawn on the white background
    assert len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50  # colour maps
    assert "3D view: the VTK renderer failed" not in page
    # the stairs' heights are no floors of their own
    assert "2 floors walked (floor 0 (ground), floor 1 (first))" in page and "floor height" not in page


def test_single_floor_has_no_3d_view_unless_asked(tmp_path):
    path = tmp_path / "flat"
    simulate_session(path, seed=3, floors=1, minutes=0.5)
    run = subprocess.run([H4LO, "poses", str(path), "--plugin", "reference"], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    ctx = ReportContext(path)
    plugin = load_plugin("report_sections", "view3d")
    ctx.params = plugin.Params()
    assert plugin.render(ctx) is None


def test_a_crashing_renderer_costs_only_the_view(two_floors, tmp_path, monkeypatch):
    # forcing an OpenGL window class that cannot work here makes VTK end the process
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkNoSuchRenderWindow")
    page = build_report(two_floors, tmp_path / "r.html", only=["view3d", "coverage"]).read_text()
    assert re.search(r'class="error">could not read: 3D view: the VTK renderer failed \(exit -?\d+', page)
    assert "<h2>Coverage</h2>" in page and "<svg" in page  # the rest still renders
