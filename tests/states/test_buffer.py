"""The ``buffer`` states plugin on a simulated walk."""
import json

from h4lo.states.buffer import BufferStates
from h4lo.testing import check_states_plugin


def test_buffer_plugin_contract_and_sample_counts(h4lo_session_with_poses, tmp_path):
    res = check_states_plugin(BufferStates(), h4lo_session_with_poses, tmp_path)
    doc = json.loads(res.files["states.json"])
    assert doc["unlabelled"] < 0.5 * res.summary["samples"]
    assert sum(s["n_samples"] for s in doc["states"]) + doc["unlabelled"] == res.summary["samples"]
