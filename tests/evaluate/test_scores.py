"""Multi-floor scores, checkpoints and their bad input."""
import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.evaluate.checkpoints import read_checkpoints
from h4lo.evaluate.scores import estimates_at, localisation_scores, room_index, score_checkpoints


def test_scores_by_their_definitions():
    true = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [5.0, 5.0]])
    est = true + np.array([[3.0, 4.0], [0.0, 1.0], [0.0, 0.0], [np.nan, 0.0]])
    ef, tf = np.array([1, 1, 2, 1]), np.array([1, 2, 2, 1])
    room = {"name": "shop", "floor": 1, "polygon": [[-1, -1], [4, -1], [4, 6], [-1, 6]]}
    s = localisation_scores(est, ef, true, tf, [room])
    h = np.array([5.0, 1.0, 0.0])
    score = h + 15.0 * np.array([0, 1, 0])
    assert s["n"] == 3 and s["missing"] == 1
    assert s["mean"] == pytest.approx(h.mean()) and s["rmse"] == pytest.approx(np.sqrt(np.mean(h ** 2)))
    assert s["ce95"] == pytest.approx(np.percentile(h, 95))
    assert s["score_mean"] == pytest.approx(score.mean()) and s["score_p75"] == pytest.approx(np.percentile(score, 75))
    assert s["floor_hit_rate"] == pytest.approx(2 / 3)
    assert s["n_in_rooms"] == 1 and s["room_hit_rate"] == 1.0     # (0, 0) and its estimate (3, 4) are in the shop
    moved = localisation_scores(est + [[2.0, 0.0]], ef, true, tf, [room])
    assert moved["room_hit_rate"] == 0.0                                  # (5, 4) is not
    assert set(s["per_floor"]) == {"1", "2"} and s["per_floor"]["2"]["floor_hit_rate"] == 0.5


def test_room_index_respects_floors():
    rooms = [{"name": "a", "floor": 0, "polygon": [[0, 0], [2, 0], [2, 2], [0, 2]]},
             {"name": "b", "floor": 1, "polygon": [[0, 0], [2, 0], [2, 2], [0, 2]]}]
    assert room_index(np.array([[1.0, 1.0], [1.0, 1.0], [3.0, 1.0]]), np.array([0, 1, 1]), rooms).tolist() == [0, 1, -1]


def test_estimates_at_interpolates_and_holds():
    t = np.array([0.0, 2.0, 4.0, 6.0])
    xy = np.array([[0.0, 0.0], [2.0, 0.0], [np.nan, np.nan], [6.0, 2.0]])
    at, fl = estimates_at(t, xy, np.array([0, 0, 5, 1]), np.array([-1.0, 1.0, 4.0, 5.9, 9.0]))
    np.testing.assert_allclose(at, [[0, 0], [1, 0], [4, 1], [5.9, 1.95], [6, 2]])
    assert fl.tolist() == [0, 0, 0, 1, 1]    # the unexplained row (floor 5) is skipped


def test_checkpoints_file(tmp_path):
    p = tmp_path / "checkpoints.csv"
    p.write_text("t,x,y,floor\n1.0,0,0,0\n3.0,2,0,0\n")
    cp = read_checkpoints(p)
    est = {"t": np.array([0.0, 4.0]), "x": np.array([0.0, 4.0]), "y": np.zeros(2), "floor": np.array([0, 1])}
    s = score_checkpoints(est, cp)
    assert s["mean"] == pytest.approx(1.0) and s["floor_hit_rate"] == 0.5 and s["score_mean"] == pytest.approx(8.5)
    for text, where in (("t,x,y\n1,2,3\n", "floor"), ("t,x,y,floor\n1,2,3,0.5\n", ":2:"), ("t,x,y,floor\n1,,3,0\n", ":2:")):
        p.write_text(text)
        with pytest.raises(H4loError, match=where):
            read_checkpoints(p)
