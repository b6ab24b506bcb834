"""The ``grid`` states plugin: cells of a hand-drawn path, and a simulated walk."""
import json

import numpy as np

from h4lo.states.discretise import make_states
from h4lo.states.grid import GridStates, grid_cutting
from h4lo.testing import check_states_plugin


def test_grid_plugin_contract_and_sample_counts(h4lo_session_with_poses, tmp_path):
    res = check_states_plugin(GridStates(), h4lo_session_with_poses, tmp_path)
    doc = json.loads(res.files["states.json"])
    assert sum(s["n_samples"] for s in doc["states"]) + doc["unlabelled"] == res.summary["samples"]
    assert all(s["size"] == GridStates.Params().size for s in doc["states"])


def test_grid_cells_and_8_neighbour_adjacency(l_path):
    st, _ = make_states(l_path(), np.zeros(51, int), grid_cutting(1.0))
    # Cells visited: x cells 0..3 on row 0, then column 3 rows 0..2 (y = 2.0 lies in row 2).
    assert len(st) == 6
    assert {tuple(c) for c in st.centres.tolist()} == {(0.5, 0.5), (1.5, 0.5), (2.5, 0.5), (3.5, 0.5),
                                                          (3.5, 1.5), (3.5, 2.5)}
    assert len(st.adjacency) == 6  # chain of 5 plus the diagonal (2.5,0.5)-(3.5,1.5)
