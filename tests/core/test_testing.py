"""The contract checks of ``h4lo.testing`` catch what the documented formats demand."""

import json

import pytest

from h4lo.states.buffer import BufferStates
from h4lo.testing import check_states_plugin


class Altered(BufferStates, name="altered"):
    """The buffer plugin with its states.json altered by ``change(document)``."""

    def __init__(self, change):
        self.change = change

    def run_many(self, sessions, params, progress):
        for result in super().run_many(sessions, params, progress):
            document = json.loads(result.files["states.json"])
            self.change(document)
            result.files["states.json"] = json.dumps(document)
            yield result


def drop_n_poses(document):
    for state in document["states"]:
        del state["n_poses"]


def miscount(document):
    document["states"][0]["n_samples"] += 1


def test_the_buffer_plugin_meets_the_contract(h4lo_session_with_poses, tmp_path):
    check_states_plugin(Altered(lambda document: None), h4lo_session_with_poses, tmp_path)


@pytest.mark.parametrize("change, message", [(drop_n_poses, r"states\[0\] lacks \['n_poses'\]"),
                                             (lambda d: d.pop("unlabelled"), r"lacks \['unlabelled'\]"),
                                             (miscount, "n_samples must count")])
def test_a_states_json_without_what_is_documented_fails(h4lo_session_with_poses, tmp_path, change, message):
    with pytest.raises(AssertionError, match=message):
        check_states_plugin(Altered(change), h4lo_session_with_poses, tmp_path)
