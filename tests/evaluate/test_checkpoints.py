"""Checkpoints (``h4lo checkpoint``): where the surveyor marked being, and the localisation error there."""
import json
import subprocess
import sys

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.evaluate.checkpoints import (
    add_checkpoint, checkpoint_errors, delete_checkpoint, read_checkpoints, session_checkpoint_errors,
)
from h4lo.stage import StageResult
from h4lo.tables import format_csv_table


def marks(t, x, y, floor):
    return {"t": np.array(t, float), "x": np.array(x, float), "y": np.array(y, float),
            "floor": np.array(floor, np.int64)}


def test_each_checkpoint_is_scored_by_the_estimate_nearest_in_time():
    est_t = np.array([0.0, 1.0, 2.0, 3.0])
    est_xy = np.array([[0, 0], [1, 0], [2, 0], [3, 0]], float)
    est_floor = np.array([0, 0, 1, 1])
    scored = checkpoint_errors(est_t[::-1], est_xy[::-1], est_floor[::-1],  # any order
                               marks([1.4, 2.6, 9.0, -0.2], [1, 3, 0, 0], [1, 0, 0, 2], [0, 0, 0, 0]))
    rows = scored["checkpoints"]
    assert [r["est_x"] for r in rows] == [1.0, 3.0, None, 0.0]
    assert rows[0]["error"] == pytest.approx(1.0) and rows[1]["error"] == pytest.approx(0.0)
    assert rows[2]["error"] is None  # 6 s from the last estimate: beyond MAX_DT_S
    assert rows[3]["dt"] == pytest.approx(0.2)
    assert scored["n"] == 3 and scored["floor_hits"] == 2  # the one at 2.6 s was estimated on floor 1
    assert scored["mean"] == pytest.approx(1.0) and "cdf" not in scored


def test_no_estimates_score_nothing():
    scored = checkpoint_errors(np.zeros(0), np.zeros((0, 2)), np.zeros(0), marks([1.0], [0], [0], [0]))
    assert scored["n"] == 0 and scored["checkpoints"][0]["error"] is None


def test_a_checkpoint_is_added_moved_and_deleted(tmp_path):
    path = tmp_path / "checkpoints.csv"
    assert len(read_checkpoints(path)["t"]) == 0
    add_checkpoint(path, 20.0, 1.0, 2.0, 0)
    add_checkpoint(path, 10.0, 3.0, 4.0, 1)
    add_checkpoint(path, 20.0005, 5.0, 6.0, 0)  # the same time: moved
    table = read_checkpoints(path)
    assert table["t"].tolist() == [10.0, 20.0005] and table["x"].tolist() == [3.0, 5.0]
    assert table["floor"].tolist() == [1, 0]
    delete_checkpoint(path, 10.0)
    assert read_checkpoints(path)["t"].tolist() == [20.0005]
    with pytest.raises(H4loError, match="no checkpoint at t = 99"):
        delete_checkpoint(path, 99.0)
    with pytest.raises(H4loError, match="finite t, x and y"):
        add_checkpoint(path, float("nan"), 0.0, 0.0, 0)


@pytest.mark.parametrize("text, message", [
    ("t,x,floor\n1,2,0\n", r"missing column\(s\) y"),
    ("t,x,y,floor\n1,2,three,0\n", "checkpoints.csv:2"),
    ("t,x,y,floor\n1,2,nan,0\n", "column 'y' must hold numbers"),
])
def test_a_damaged_checkpoints_file_is_named(tmp_path, text, message):
    (tmp_path / "checkpoints.csv").write_text(text)
    with pytest.raises(H4loError, match=message) as err:
        read_checkpoints(tmp_path / "checkpoints.csv")
    assert "checkpoints.csv" in str(err.value)


def test_a_session_scores_its_checkpoints_against_its_localisation(h4lo_session):
    s = h4lo_session
    assert session_checkpoint_errors(s)["stage"] is None
    t = np.arange(0.0, 10.0, 0.5)
    est = {"t": t, "x": t, "y": np.zeros(len(t)), "floor": np.zeros(len(t)), "state": np.zeros(len(t)),
           "p": np.full(len(t), 0.9)}
    s.write_derived("localisation", StageResult({"estimates.csv": format_csv_table(est)}), {"plugin": "test"})
    cli = [sys.executable, "-m", "h4lo.cli", "checkpoint", str(s.path), "--json"]
    out = json.loads(subprocess.run(cli + ["--add", "4.0,4.0,3.0"], capture_output=True, text=True, check=True).stdout)
    assert out["stage"] == "localisation" and out["checkpoints"][0]["error"] == pytest.approx(3.0)
    bad = subprocess.run(cli + ["--add", "4.0,x,3.0"], capture_output=True, text=True)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
