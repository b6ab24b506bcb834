"""Named rooms (``h4lo room``): polygons per floor in the manifest; states take their names."""
import json
import subprocess
import sys

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.pipeline import run_pipeline
from h4lo.rooms import delete_room, parse_polygon, room_names, rooms, set_room
from h4lo.session import Session
from h4lo.stage import no_progress

SQUARE = [[0, 0], [4, 0], [4, 4], [0, 4]]


def test_a_point_takes_the_name_of_its_room_on_its_floor_and_the_first_listed_wins():
    listed = [{"name": "hall", "floor": 0, "polygon": SQUARE},
              {"name": "office", "floor": 0, "polygon": [[2, 2], [6, 2], [6, 6], [2, 6]]},
              {"name": "upstairs", "floor": 1, "polygon": SQUARE}]
    xy = np.array([[1, 1], [3, 3], [5, 5], [1, 1], [9, 9]])
    assert room_names(listed, xy, np.array([0, 0, 0, 1, 0])) == ["hall", "hall", "office", "upstairs", ""]


def test_a_room_is_added_replaced_and_deleted(h4lo_session):
    s = h4lo_session
    set_room(s, "Kitchen", 0, SQUARE)
    set_room(Session.open(s.path), " Kitchen ", 0, [[0, 0], [2, 0], [2, 2]])
    listed = rooms(Session.open(s.path))
    assert len(listed) == 1 and listed[0]["polygon"] == [[0, 0], [2, 0], [2, 2]]
    delete_room(Session.open(s.path), "Kitchen")
    assert rooms(Session.open(s.path)) == []
    with pytest.raises(H4loError, match="no room 'Kitchen'"):
        delete_room(Session.open(s.path), "Kitchen")


@pytest.mark.parametrize("name, floor, polygon, message", [
    ("", 0, SQUARE, "non-empty name"),
    ("a", 5, SQUARE, "no floor 5"),
    ("a", 0, [[0, 0], [1, 1]], "at least 3"),
    ("a", 0, [[0, 0], [1, float("nan")], [2, 2]], "at least 3"),
    ("a", 0, "0,0;1,1;2,2", "at least 3"),
])
def test_a_bad_room_is_refused(h4lo_session, name, floor, polygon, message):
    with pytest.raises(H4loError, match=message):
        set_room(h4lo_session, name, floor, polygon)
    assert rooms(Session.open(h4lo_session.path)) == []


def test_parse_polygon_reads_the_command_line_form():
    assert parse_polygon("0,0; 1,0;1,1;") == [[0, 0], [1, 0], [1, 1]]
    with pytest.raises(H4loError, match="expected x,y;x,y;x,y"):
        parse_polygon("0,0;a,b;1,1")


def test_states_take_the_room_names_and_a_new_room_re_runs_the_states(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    run = lambda: run_pipeline(Session.open(s.path), {"poses": "reference"}, {}, {}, None, lambda _: no_progress,
                               ("poses", "states"))
    run()
    states = json.loads((s.derived_dir("states") / "states.json").read_text())["states"]
    assert "room" in states[0] and all(x["room"] == "" for x in states)
    centre = np.array([states[0]["x"], states[0]["y"]])
    set_room(Session.open(s.path), "Lab", 0, (centre + [[-1, -1], [1, -1], [1, 1], [-1, 1]]).tolist())
    assert run()[1].status == "ran"  # the rooms are an input of the states stage
    states = json.loads((s.derived_dir("states") / "states.json").read_text())["states"]
    named = [x for x in states if x["room"] == "Lab"]
    assert named and all(max(abs(x["x"] - centre[0]), abs(x["y"] - centre[1])) < 1 for x in named)
    assert all(x["room"] == "" for x in states if max(abs(x["x"] - centre[0]), abs(x["y"] - centre[1])) > 1)


def test_the_room_command_gives_one_line_on_bad_input(h4lo_session):
    run = subprocess.run([sys.executable, "-m", "h4lo.cli", "room", str(h4lo_session.path), "Hall",
                          "--polygon", "0,0;1,1"], capture_output=True, text=True)
    assert run.returncode != 0 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines() == [run.stderr.strip()] and "at least 3" in run.stderr
