"""Loop closures of a session's pose graph (``h4lo loops``): listed with score and residual, a
rejection kept in the poses parameters of the session's own h4lo.toml."""
import json
import subprocess
import sys

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.geometry import Trajectory, format_tum
from h4lo.loops import list_loops
from h4lo.pipeline import session_config
from h4lo.session_edits import rejected_loops, set_rejected
from h4lo.stage import StageResult


def with_graph(session, plugin="grid", graph=None):
    """The session with a poses stage of ``plugin`` whose graph.json has two loops: one the
    optimised poses agree with, one they disagree with by (0.3, 0.4) m and 10 degrees."""
    nodes = [{"id": k, "t": 100.0 + k, "x": float(k), "y": 0.0, "yaw": 0.0} for k in range(6)]
    edges = [{"from": k, "to": k + 1, "kind": "odometry", "dx": 1.0, "dy": 0.0, "dyaw": 0.0} for k in range(5)]
    edges += [{"from": 0, "to": 4, "kind": "loop", "dx": 4.0, "dy": 0.0, "dyaw": 0.0, "score": 0.71},
              {"from": 1, "to": 5, "kind": "pruned_loop", "dx": 3.7, "dy": -0.4, "dyaw": float(np.radians(-10)),
               "score": 0.52}]
    traj = Trajectory(np.arange(6) + 100.0, np.column_stack([np.arange(6.0), np.zeros(6), np.zeros(6)]))
    doc = graph if graph is not None else {"nodes": nodes, "edges": edges}
    session.write_derived("poses", StageResult({"trajectory.tum": format_tum(traj), "graph.json": json.dumps(doc)}),
                          {"plugin": plugin, "version": "test"})
    return session


def test_every_loop_is_listed_with_its_score_and_residual(h4lo_session):
    loops = list_loops(with_graph(h4lo_session))
    assert [(lp.index, lp.t_from, lp.t_to, lp.kind, lp.score) for lp in loops] == [
        (0, 100.0, 104.0, "loop", 0.71), (1, 101.0, 105.0, "pruned_loop", 0.52)]
    assert loops[0].residual_m == pytest.approx(0.0) and loops[0].residual_deg == pytest.approx(0.0)
    assert loops[1].residual_m == pytest.approx(0.5) and loops[1].residual_deg == pytest.approx(10.0)
    assert (loops[1].x_from, loops[1].x_to) == (1.0, 5.0)


def test_a_rejection_is_kept_under_the_plugins_own_parameter_and_restored(h4lo_session):
    s = with_graph(h4lo_session)
    assert set_rejected(s, 101.0, 105.0, rejected=True) == [[101.0, 105.0]]
    assert set_rejected(s, 100.0, 104.0005, rejected=True) == [[101.0, 105.0], [100.0, 104.0005]]
    assert set_rejected(s, 101.0, 105.0, rejected=True) == [[100.0, 104.0005], [101.0, 105.0]]  # not twice
    assert session_config(s)["poses"] == {"plugin": "grid", "backend": {"rejected_loops": [[100.0, 104.0005], [101.0, 105.0]]}}
    assert rejected_loops(s) == [[100.0, 104.0005], [101.0, 105.0]]
    set_rejected(s, 100.0, 104.0, rejected=False)
    assert rejected_loops(s) == [[101.0, 105.0]]
    set_rejected(s, 101.0, 105.0, rejected=False)
    assert rejected_loops(s) == [] and "rejected_loops" not in session_config(s)["poses"].get("backend", {})


def test_kiss_icp_keeps_it_under_its_own_parameter(h4lo_session):
    s = with_graph(h4lo_session, plugin="kiss-icp")
    set_rejected(s, 100.0, 104.0, rejected=True)
    assert session_config(s)["poses"] == {"plugin": "kiss-icp", "backend": {"rejected_loops": [[100.0, 104.0]]}}


def test_only_a_loop_of_the_graph_can_be_rejected(h4lo_session):
    s = with_graph(h4lo_session)
    with pytest.raises(H4loError, match="no loop closure between the scans at 100.0 s and 103.0 s"):
        set_rejected(s, 100.0, 103.0, rejected=True)


def test_a_plugin_without_rejected_loops_says_so(h4lo_session):
    s = with_graph(h4lo_session, plugin="reference")
    with pytest.raises(H4loError, match="'reference' has no rejected_loops parameter"):
        set_rejected(s, 100.0, 104.0, rejected=True)


@pytest.mark.parametrize("graph, message", [
    ({"nodes": [{"id": 0}]}, "missing key"),
    ({"nodes": [{"t": 1}], "edges": []}, "malformed pose graph"),
    ({"nodes": [], "edges": [{"from": 0, "to": 9, "kind": "loop"}]}, "edge 0-9 names a missing node"),
])
def test_a_damaged_graph_is_named(h4lo_session, graph, message):
    with pytest.raises(H4loError, match=message) as err:
        list_loops(with_graph(h4lo_session, graph=graph))
    assert "graph.json" in str(err.value)


def test_the_loops_command_lists_and_gives_one_line_on_bad_input(h4lo_session):
    s = with_graph(h4lo_session)
    cmd = [sys.executable, "-m", "h4lo.cli", "loops", str(s.path)]
    listed = json.loads(subprocess.run(cmd + ["--json"], capture_output=True, text=True, check=True).stdout)
    assert [row["kind"] for row in listed] == ["loop", "pruned_loop"]
    for bad, message in ((["--reject", "100"], "expected 2 comma-separated numbers"),
                         (["--reject", "100,103"], "no loop closure")):
        run = subprocess.run(cmd + bad, capture_output=True, text=True)
        assert run.returncode != 0 and "Traceback" not in run.stderr and message in run.stderr
        assert len(run.stderr.strip().splitlines()) == 1
