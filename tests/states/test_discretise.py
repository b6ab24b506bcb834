"""States from a path: filling the layout where the path never went, and the kinds in states.json."""
import json

import numpy as np

from h4lo.states.buffer import buffer_cutting
from h4lo.states.discretise import make_states


def test_fill_covers_the_layout_where_the_path_never_went(l_path):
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
