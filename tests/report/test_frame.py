"""The report in one frame, and the localisation of a session without ground truth.

A registered session (``h4lo frame``) keeps its poses, pose graph and occupancy map in its own
frame and its states, labels, estimates, plans and access points in the building frame; the report
must lay them on one another. A localised session without ground truth shows its estimated track
and the errors at the surveyor's checkpoints.
"""
from __future__ import annotations

import html
import io
import re

import numpy as np
import pytest
from PIL import Image

from h4lo.frame import set_frame
from h4lo.geometry import read_tum, transform_points
from h4lo.mapfiles import UNKNOWN
from h4lo.plans import attach_plan, set_extent
from h4lo.report.build import build_report
from h4lo.report.context import ReportContext
from h4lo.session import Session
from h4lo.states.buffer import BufferStates
from h4lo.tables import format_csv_table, read_csv_table

FRAME = np.array([40.0, -7.0, np.radians(120.0)])  # far from the session's own frame


@pytest.fixture
def registered(session_copy):
    """The synthetic session registered to a building and its states made again by the real stage."""
    session = Session.open(session_copy)
    set_frame(session, FRAME, "test building", "transform")
    session = Session.open(session_copy)
    plugin = BufferStates()
    result = next(iter(plugin.run_many([session], plugin.Params())))
    session.write_derived("states", result, {"plugin": "buffer", "version": "test"})
    return Session.open(session_copy)


def test_path_map_states_and_graph_share_the_building_frame(registered):
    ctx = ReportContext(registered.path)
    own = read_tum(registered.derived_dir("poses") / "trajectory.tum")
    path = ctx.trajectory().xy
    np.testing.assert_allclose(path, transform_points(FRAME, own.xy), atol=1e-9)
    # every state lies on the path it was cut from
    states = ctx.states()
    gaps = np.min(np.max(np.abs(states.centres[:, None, :] - path[None, ::5, :]), axis=2), axis=1)
    assert gaps.max() <= states.size.max()
    # the path runs over the map's known cells (the map was built along it)
    occ = ctx.occupancy_map(0)
    h = occ.image.shape[0]
    col = np.floor((path[:, 0] - occ.origin[0]) / occ.resolution).astype(int)
    row = h - 1 - np.floor((path[:, 1] - occ.origin[1]) / occ.resolution).astype(int)
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < occ.image.shape[1])
    assert inside.mean() > 0.99
    assert np.mean(occ.image[row[inside], col[inside]] != UNKNOWN) > 0.99
    # the pose graph's nodes lie on the path too
    graph = ctx.graph()["node"]
    node_xy = np.column_stack([graph["x"], graph["y"]])
    assert np.min(np.hypot(*(node_xy[:, None, :] - path[None, :, :]).transpose(2, 0, 1)), axis=1).max() < 0.5


def test_the_plan_is_drawn_under_the_map(registered, tmp_path):
    img = Image.new("RGB", (300, 200), "white")
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    attach_plan(registered, 0, buf.getvalue(), "plan.png")
    set_extent(Session.open(registered.path), 0, [0.0, -40.0, 60.0, 0.0])
    ctx = ReportContext(registered.path)
    plan = ctx.plan(0)
    assert plan.image.shape[:2] == (200, 300) and plan.extent == [0.0, -40.0, 60.0, 0.0]
    page = build_report(registered.path, tmp_path / "r.html", only=["map"]).read_text()
    assert 'class="missing"' not in page and 'class="error"' not in page


def without_truth(session: Session) -> dict[str, np.ndarray]:
    """Drop the truth from the session's localisation; returns the estimates left."""
    d = session.derived_dir("localisation")
    est = read_csv_table(d / "estimates.csv", required=("t", "x", "y", "floor", "state", "p"))
    kept = {k: np.asarray(est[k]) for k in ("t", "x", "y", "floor", "state", "p")}
    (d / "estimates.csv").write_text(format_csv_table(kept))
    (d / "evaluation.json").unlink()
    return kept


def test_a_localised_session_without_truth_shows_its_track_and_checkpoint_errors(session_copy, tmp_path):
    session = Session.open(session_copy)
    est = without_truth(session)
    rng = np.random.default_rng(4)
    picks = np.sort(rng.choice(len(est["t"]), 3, replace=False))
    t = est["t"][picks] + 0.01
    marks = np.column_stack([est["x"][picks], est["y"][picks]]) + rng.normal(0, 1.0, (3, 2))
    far = est["t"][-1] + 100.0  # no estimate near in time: not scored
    (session_copy / "checkpoints.csv").write_text(format_csv_table(
        {"t": np.r_[t, far], "x": np.r_[marks[:, 0], 0.0], "y": np.r_[marks[:, 1], 0.0], "floor": np.zeros(4)}))
    page = build_report(session_copy, tmp_path / "r.html", only=["localisation"]).read_text()
    assert "missing: ground truth" not in page and 'class="error"' not in page
    assert "checkpoints: 3 of 4 scored, floor right at 3" in page
    assert 'alt="estimated track, floor 0' in page
    expected = np.hypot(*(marks - np.column_stack([est["x"][picks], est["y"][picks]])).T)
    shown = [float(v) for v in re.findall(r"<td>([0-9.]+)</td></tr>", page.split("checkpoints:", 1)[1])]
    np.testing.assert_allclose(sorted(shown), sorted(expected), atol=0.006)
    assert "no estimate within reach in time" in page


def test_a_localised_session_with_neither_truth_nor_checkpoints_says_what_is_missing(session_copy, tmp_path):
    without_truth(Session.open(session_copy))
    page = build_report(session_copy, tmp_path / "r.html", only=["localisation"]).read_text()
    assert "missing: ground truth" in page and "h4lo checkpoint" in page
    assert 'alt="estimated track, floor 0' in page


def test_a_damaged_checkpoints_file_is_named_in_the_report(session_copy, tmp_path):
    without_truth(Session.open(session_copy))
    (session_copy / "checkpoints.csv").write_text("t,x,y,floor\n1,2,oops,0\n")
    page = build_report(session_copy, tmp_path / "r.html", only=["localisation"]).read_text()
    problem = re.search(r'<p class="error">could not read: ([^<]*)</p>', page)
    assert problem and "checkpoints.csv:2: column 'y'" in html.unescape(problem.group(1))
    assert 'alt="estimated track, floor 0' in page  # the track is still drawn
