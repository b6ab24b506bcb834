"""The ``grid`` states plugin on a simulated walk."""
import json

from h4lo.states.grid import GridStates
from h4lo.testing import check_states_plugin


def test_grid_plugin_contract_and_sample_counts(h4lo_session_with_poses, tmp_path):
    res = check_states_plugin(GridStates(), h4lo_session_with_poses, tmp_path)
    doc = json.loads(res.files["states.json"])
    assert sum(s["n_samples"] for s in doc["states"]) + doc["unlabelled"] == res.summary["samples"]
    assert all(s["size"] == GridStates.Params().size for s in doc["states"])
