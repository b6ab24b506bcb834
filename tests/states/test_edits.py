"""A surveyor's edits of the states (split, merge, exclude), on arrays and through a session's own
h4lo.toml, which the states stage reads on every run."""
import json
import subprocess
import sys

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.params import build
from h4lo.pipeline import run_pipeline, session_config
from h4lo.stage import no_progress
from h4lo.states.discretise import StateSet, adjacency, assign
from h4lo.session_edits import add_state_edit, clear_state_edits, state_edits
from h4lo.states.edits import StateEditParams, apply_state_edits, merge_and_exclude, state_at


def corridor() -> tuple[StateSet, np.ndarray, np.ndarray, np.ndarray]:
    """Three 1 m states along x (centres 0.5, 1.5, 2.5) and a path through them, 10 points each."""
    xy = np.column_stack([np.linspace(0.05, 2.95, 30), np.full(30, 0.5)])
    floor = np.zeros(30, np.int64)
    st = StateSet(np.array([[0.5, 0.5], [1.5, 0.5], [2.5, 0.5]]), np.zeros(3, np.int64), 1.0,
                  np.empty((0, 2), np.int64), n_path=3)
    path = assign(xy, floor, st, 0.5)
    st.adjacency = adjacency(st, path, 1.0)
    return st, path, xy, floor


def test_a_split_state_becomes_two_on_either_side_of_its_line():
    st, path, xy, floor = corridor()
    out = apply_state_edits(st, path, xy, floor, 0.5, 1.0, StateEditParams(split=[[1.5, 0.5, 0, 90.0]]))
    assert len(out.states) == 4
    # the halves sit at the means of the state's path points on each side of the line x = 1.5
    on = xy[path == 1]
    np.testing.assert_allclose(out.states.centres[1], on[on[:, 0] < 1.5].mean(axis=0))
    np.testing.assert_allclose(out.states.centres[3], on[on[:, 0] > 1.5].mean(axis=0))
    # the path now walks through both halves, and they are adjacent to each other
    assert {1, 3} <= set(out.path_states.tolist())
    assert [1, 3] in out.states.adjacency.tolist()
    assert list(out.states.kind) == ["path"] * 4 and out.unmatched == 0


def test_a_merge_joins_the_second_state_into_the_first_and_renumbers():
    st, path, xy, floor = corridor()
    out = apply_state_edits(st, path, xy, floor, 0.5, 1.0, StateEditParams(merge=[[0.5, 0.5, 1.5, 0.5, 0]]))
    assert len(out.states) == 2
    assert out.final_id.tolist() == [0, 0, 1]
    assert out.states.centres[0, 0] == pytest.approx(1.0, abs=0.05)  # pose-weighted mean of both
    assert np.count_nonzero(out.path_states == 0) == 20


def test_an_excluded_state_is_gone_and_its_points_are_unlabelled():
    st, path, xy, floor = corridor()
    out = apply_state_edits(st, path, xy, floor, 0.5, 1.0, StateEditParams(exclude=[[2.6, 0.4, 0]]))
    assert len(out.states) == 2 and out.final_id.tolist() == [0, 1, -1]
    assert np.all(out.path_states[path == 2] == -1)


def test_edits_that_find_no_state_are_counted_not_applied():
    st, path, xy, floor = corridor()
    edits = StateEditParams(exclude=[[9.0, 9.0, 0], [0.5, 0.5, 1]],  # nowhere, wrong floor
                            merge=[[0.5, 0.5, 0.6, 0.5, 0]])          # a state with itself
    out = apply_state_edits(st, path, xy, floor, 0.5, 1.0, edits)
    assert len(out.states) == 3 and out.unmatched == 3


def test_a_merge_then_exclude_of_the_merged_state_drops_both():
    st, path, xy, floor = corridor()
    res = merge_and_exclude(st.centres, st.floor, path, 0.5, [[0.5, 0.5, 1.5, 0.5, 0]], [[1.0, 0.5, 0]])
    assert res.final_id.tolist() == [-1, -1, 0] and res.unmatched == 0


def test_state_at_prefers_the_nearest_and_respects_reach():
    st, *_ = corridor()
    assert state_at(st.centres, st.floor, 1.9, 0.5, 0, 0.5) == 1
    assert state_at(st.centres, st.floor, 2.1, 0.5, 0, 0.5) == 2
    assert state_at(st.centres, st.floor, 3.2, 0.5, 0, 0.5) == -1


@pytest.mark.parametrize("edits, message", [
    ({"split": [[1.0, 2.0, 0.0]]}, "split edit to be 4 numbers"),
    ({"merge": [[1, 2, 3, 4, float("nan")]]}, "merge edit to be 5 numbers"),
    ({"exclude": [[1, 2]]}, "exclude edit to be 3 numbers"),
])
def test_malformed_edits_are_refused_by_the_parameters(edits, message):
    with pytest.raises(H4loError, match=message):
        build(StateEditParams, edits, "test")


def test_edits_kept_in_the_session_config_reach_the_states_stage(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    run = lambda: run_pipeline(s, {"poses": "reference"}, {}, {}, None, lambda _: no_progress, ("poses", "states"))
    run()
    before = json.loads((s.derived_dir("states") / "states.json").read_text())["states"]
    victim = before[len(before) // 2]
    add_state_edit(s, "exclude", [victim["x"], victim["y"]], victim["floor"])
    assert state_edits(s)["exclude"] == [[victim["x"], victim["y"], float(victim["floor"])]]
    assert session_config(s)["states"]["plugin"] == "buffer"
    outcomes = run()
    assert outcomes[1].status == "ran" and outcomes[1].summary["edits_unmatched"] == 0
    after = json.loads((s.derived_dir("states") / "states.json").read_text())["states"]
    assert len(after) == len(before) - 1
    assert not any(a["x"] == victim["x"] and a["y"] == victim["y"] for a in after)
    labels = np.loadtxt(s.derived_dir("states") / "labels.csv", delimiter=",", skiprows=1, usecols=7)
    assert labels.max() == len(after) - 1
    assert run()[1].status == "cached"  # the same edits: nothing to do
    clear_state_edits(s)
    assert state_edits(s) == {"split": [], "merge": [], "exclude": []}
    assert run()[1].status == "ran"
    assert len(json.loads((s.derived_dir("states") / "states.json").read_text())["states"]) == len(before)


def test_the_state_command_gives_one_line_on_bad_input(h4lo_session):
    cmd = [sys.executable, "-m", "h4lo.cli", "state", str(h4lo_session.path)]
    bad = subprocess.run(cmd + ["merge", "1,2,3"], capture_output=True, text=True)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().splitlines() == [bad.stderr.strip()] and "4 comma-separated numbers" in bad.stderr
    ok = subprocess.run(cmd + ["split", "1,2,45", "--floor", "0", "--json"], capture_output=True, text=True, check=True)
    assert json.loads(ok.stdout)["split"] == [[1.0, 2.0, 0.0, 45.0]]
