"""The buffer algorithm on a hand-drawn path, the grid alternative and filling a layout."""
import json

import numpy as np

from h4lo.states.buffer import buffer_cutting
from h4lo.states.discretise import make_states
from h4lo.states.grid import grid_cutting



def l_path(back: bool = False) -> np.ndarray:
    """Along x from (0, 0) to (3, 0) in 0.1 m steps, then up to (3, 2); optionally back again."""
    x = np.column_stack([np.round(np.arange(0, 31) * 0.1, 10), np.zeros(31)])
    y = np.column_stack([np.full(20, 3.0), np.round(np.arange(1, 21) * 0.1, 10)])
    path = np.vstack([x, y])
    return np.vstack([path, path[::-1]]) if back else path


def test_buffer_states_on_hand_drawn_path():
    # size 0.6, buffer 0.15: a pose more than 0.45 m (Chebyshev) from every centre starts a state.
    st, path_states = make_states(l_path(), np.zeros(51, int), buffer_cutting(0.6, 0.15))
    expected = [(0, 0), (0.5, 0), (1, 0), (1.5, 0), (2, 0), (2.5, 0), (3, 0),
                (3, 0.5), (3, 1), (3, 1.5), (3, 2)]
    np.testing.assert_allclose(st.centres, expected, atol=1e-9)
    # Consecutive states chain 0-1-...-10, plus (2.5, 0) and (3, 0.5) whose buffers touch (0.5 <= 0.9).
    chain = {(i, i + 1) for i in range(10)}
    assert {tuple(e) for e in st.adjacency.tolist()} == chain | {(5, 7)}
    assert path_states[0] == 0 and path_states[-1] == 10 and np.all(path_states >= 0)


def test_walking_back_adds_no_states_and_floors_are_separate():
    st, _ = make_states(l_path(back=True), np.zeros(102, int), buffer_cutting(0.6, 0.15))
    assert len(st) == 11
    two = np.vstack([l_path(), l_path()])
    st2, _ = make_states(two, np.r_[np.zeros(51, int), np.ones(51, int)], buffer_cutting(0.6, 0.15))
    assert len(st2) == 22 and set(st2.floor.tolist()) == {0, 1}
    cross = [e for e in st2.adjacency.tolist() if st2.floor[e[0]] != st2.floor[e[1]]]
    assert cross == [[10, 11]]  # only where the walk changed floor


def test_grid_cells_and_8_neighbour_adjacency():
    st, _ = make_states(l_path(), np.zeros(51, int), grid_cutting(1.0))
    # Cells visited: x cells 0..3 on row 0, then column 3 rows 0..2 (y = 2.0 lies in row 2).
    assert len(st) == 6
    assert {tuple(c) for c in st.centres.tolist()} == {(0.5, 0.5), (1.5, 0.5), (2.5, 0.5), (3.5, 0.5),
                                                          (3.5, 1.5), (3.5, 2.5)}
    assert len(st.adjacency) == 6  # chain of 5 plus the diagonal (2.5,0.5)-(3.5,1.5)


def test_fill_covers_the_layout_where_the_path_never_went():
    from scipy.sparse.csgraph import connected_components

    from h4lo.fingerprint.model import neighbour_matrix
    from h4lo.states.files import states_json

    room = np.array([[-0.5, -0.5], [3.5, -0.5], [3.5, 2.5], [-0.5, 2.5]])
    st, path_states = make_states(l_path(), np.zeros(51, int), buffer_cutting(0.6, 0.15),
                                  fill_polygon=room)
    assert st.n_path == 11 and len(st) > 11
    fill = st.centres[11:]
    assert np.all((fill > -0.5) & (fill < [3.5, 2.5]))
    gap = np.max(np.abs(fill[:, None] - st.centres[None, :11]), axis=2).min(axis=1)
    assert np.all(gap > 0.45)                      # never inside a path state's buffer
    assert path_states.max() == 10                 # the path keeps its own states
    n, _ = connected_components(neighbour_matrix(len(st), st.adjacency))
    assert n == 1                                  # fill states hang together with the path's
    kinds = [s["kind"] for s in json.loads(states_json(st, np.zeros(len(st)), np.zeros(len(st)), 0))["states"]]
    assert kinds == ["path"] * 11 + ["fill"] * (len(st) - 11)
