"""floor_changes.csv and floors.json: written from a track, read back validated."""
from __future__ import annotations

import pytest

from h4lo.errors import H4loError
from h4lo.floors.detect import Climb, assign_floors
from h4lo.floors.files import floor_files, read_floor_changes, read_floors


def _track():
    found = [Climb(10.0, 18.0, 3.05, False), Climb(40.0, 45.0, 6.0, True), Climb(80.0, 88.0, -2.95, False)]
    return assign_floors(found, 0, {0: 0.0}, 2.5)


def test_round_trip(tmp_path):
    track = _track()
    for name, text in floor_files(track, {0: "ground", 1: "first"}).items():
        (tmp_path / name).write_text(text)
    changes = read_floor_changes(tmp_path / "floor_changes.csv")
    assert [(c.kind, c.from_floor, c.to_floor) for c in changes] == [("stairs", 0, 1), ("lift", 1, 3), ("stairs", 3, 2)]
    assert changes[1].rise == pytest.approx(6.0) and changes[0].t_end == pytest.approx(18.0)
    floors = read_floors(tmp_path / "floors.json")
    assert [(f["index"], f["name"]) for f in floors] == [(0, "ground"), (1, "first"), (2, "floor 2"), (3, "floor 3")]
    assert [f["height"] for f in floors] == pytest.approx([0.0, 3.05, 6.1, 9.05], abs=0.06)


def test_no_change_is_an_empty_table(tmp_path):
    track = assign_floors([], 0, {0: 0.0}, 2.5)
    for name, text in floor_files(track).items():
        (tmp_path / name).write_text(text)
    assert read_floor_changes(tmp_path / "floor_changes.csv") == []
    assert read_floors(tmp_path / "floors.json") == [{"index": 0, "name": "ground", "height": 0.0}]


@pytest.mark.parametrize("row, expected", [
    ("1.0,2.0,escalator,0,1,3.0,0,imu", "kind 'escalator'"),
    ("3.0,2.0,stairs,0,1,3.0,0,imu", "t <= t_end"),
    ("1.0,2.0,stairs,0,1.5,3.0,0,imu", "whole numbers"),
])
def test_bad_rows_name_their_line(tmp_path, row, expected):
    path = tmp_path / "floor_changes.csv"
    path.write_text("t,t_end,kind,from_floor,to_floor,rise,ambiguous,decided_by\n1.0,2.0,stairs,0,1,3.0,0,imu\n" + row + "\n")
    with pytest.raises(H4loError, match=f"floor_changes.csv:3: .*{expected}"):
        read_floor_changes(path)


def test_bad_floors_json(tmp_path):
    path = tmp_path / "floors.json"
    path.write_text('{"floors": [{"index": 0.5, "height": 0}]}')
    with pytest.raises(H4loError, match=r"floors\[0\] expected a whole index"):
        read_floors(path)
