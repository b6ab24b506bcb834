"""The ``buffer`` states plugin: the H4LO buffer algorithm on a hand-drawn path, and on a simulated walk."""
import json

import numpy as np

from h4lo.states.buffer import BufferStates, buffer_cutting
from h4lo.states.discretise import make_states
from h4lo.testing import check_states_plugin


def test_buffer_plugin_contract_and_sample_counts(h4lo_session_with_poses, tmp_path):
    res = check_states_plugin(BufferStates(), h4lo_session_with_poses, tmp_path)
    doc = json.loads(res.files["states.json"])
    assert doc["unlabelled"] < 0.5 * res.summary["samples"]
    assert sum(s["n_samples"] for s in doc["states"]) + doc["unlabelled"] == res.summary["samples"]


def test_buffer_states_on_hand_drawn_path(l_path):
    # size 0.6, buffer 0.15: a pose more than 0.45 m (Chebyshev) from every centre starts a state.
    st, path_states = make_states(l_path(), np.zeros(51, int), buffer_cutting(0.6, 0.15))
    expected = [(0, 0), (0.5, 0), (1, 0), (1.5, 0), (2, 0), (2.5, 0), (3, 0),
                (3, 0.5), (3, 1), (3, 1.5), (3, 2)]
    np.testing.assert_allclose(st.centres, expected, atol=1e-9)
    # Consecutive states chain 0-1-...-10, plus (2.5, 0) and (3, 0.5) whose buffers touch (0.5 <= 0.9).
    chain = {(i, i + 1) for i in range(10)}
    assert {tuple(e) for e in st.adjacency.tolist()} == chain | {(5, 7)}
    assert path_states[0] == 0 and path_states[-1] == 10 and np.all(path_states >= 0)


def test_walking_back_adds_no_states_and_floors_are_separate(l_path):
    st, _ = make_states(l_path(back=True), np.zeros(102, int), buffer_cutting(0.6, 0.15))
    assert len(st) == 11
    two = np.vstack([l_path(), l_path()])
    st2, _ = make_states(two, np.r_[np.zeros(51, int), np.ones(51, int)], buffer_cutting(0.6, 0.15))
    assert len(st2) == 22 and set(st2.floor.tolist()) == {0, 1}
    cross = [e for e in st2.adjacency.tolist() if st2.floor[e[0]] != st2.floor[e[1]]]
    assert cross == [[10, 11]]  # only where the walk changed floor
