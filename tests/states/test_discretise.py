"""States from a path: filling the layout where the path never went, connectors between floors,
and the kinds in states.json."""
import json

import numpy as np
import pytest

from h4lo.errors import H4loError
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


def _stairs_walk(blip: bool):
    """Floor 0 along y = 0 to x = 6, stairs to x = 8 (floor 1 from x = 7), floor 1 back to x = 0;
    with ``blip`` one pose at x = 3 on floor 0 is put on floor 1 (a wrong floor, not a way up)."""
    xy = np.column_stack([np.r_[np.linspace(0, 6, 61), np.linspace(6.1, 8, 20), np.linspace(7.9, 0, 80)],
                          np.zeros(161)])
    floor = np.r_[np.zeros(71, int), np.ones(90, int)]
    connector = np.full(161, "", dtype=object)
    connector[61:81] = "stairs"
    if blip:
        floor[30] = 1
    return xy, floor, connector


def test_floors_are_joined_only_through_connector_states():
    xy, floor, connector = _stairs_walk(blip=True)
    st, _ = make_states(xy, floor, buffer_cutting(0.6, 0.15), connector=connector)
    cross = st.adjacency[st.floor[st.adjacency[:, 0]] != st.floor[st.adjacency[:, 1]]]
    assert len(cross) >= 1
    assert (st.connector[cross] == "stairs").all()           # both ends on the stairs
    assert st.centres[cross][:, :, 0].min() > 5.5             # none at the blip (x = 3)
    assert set(st.kinds()[st.connector != ""]) == {"stairs"}
    stairs_x = st.centres[st.connector != "", 0]
    assert stairs_x.min() > 5.6 and stairs_x.max() < 8.4    # connectors only where the stairs are
    # without the floor changes known the blip links the floors in the middle of a corridor
    plain, _ = make_states(xy, floor, buffer_cutting(0.6, 0.15))
    plain_cross = plain.adjacency[plain.floor[plain.adjacency[:, 0]] != plain.floor[plain.adjacency[:, 1]]]
    assert plain.centres[plain_cross][:, :, 0].min() < 3.5


def test_connector_kinds_survive_states_json(tmp_path):
    from h4lo.states.files import read_states, states_json

    xy, floor, connector = _stairs_walk(blip=False)
    connector[61:81] = "lift"
    st, _ = make_states(xy, floor, buffer_cutting(0.6, 0.15), connector=connector)
    path = tmp_path / "states.json"
    path.write_text(states_json(st, np.zeros(len(st)), np.zeros(len(st)), 0))
    states = read_states(path)
    assert states.connectors.sum() == (st.connector != "").sum() > 0
    assert set(np.array(states.kind)[states.connectors]) == {"lift"}
    doc = json.loads(path.read_text())
    doc["states"][0]["kind"] = "escalator"
    path.write_text(json.dumps(doc))
    with pytest.raises(H4loError, match=r"states\[0\] kind 'escalator'"):
        read_states(path)
