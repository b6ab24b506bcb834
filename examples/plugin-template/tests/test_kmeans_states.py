"""The template plugin against the h4lo.testing contract and on its own terms."""

import json

import pytest

from h4lo.errors import H4loError
from h4lo.params import make_params
from h4lo.plugins import load_plugin
from h4lo.testing import check_states_plugin


def test_meets_the_states_contract(h4lo_session_with_poses, tmp_path):
    plugin = load_plugin("states", "kmeans")
    result = check_states_plugin(plugin, h4lo_session_with_poses, tmp_path, plugin.Params(k=8))
    states = json.loads(result.files["states.json"])["states"]
    assert len(states) == 8
    assert sum(s["n_samples"] for s in states) == len(h4lo_session_with_poses.read_table("rss")["t"])


def test_rejects_too_few_states():
    plugin = load_plugin("states", "kmeans")
    with pytest.raises(H4loError, match="expected k >= 2"):
        make_params(plugin, {"k": "1"}, "--set states")
