"""A session's own ``h4lo.toml``: the edits made for it (rejected loops, state edits) as stage
parameters, read after the workspace's ``--config`` and before ``--set``."""
import json
import subprocess
import sys

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.frame import set_frame
from h4lo.pipeline import SESSION_CONFIG, run_pipeline, session_config, set_session_param
from h4lo.stage import no_progress


def run_states(session, config=None, sets=None, choices=None, dry_run=False):
    outcomes = run_pipeline(session, {"poses": "reference", **(choices or {})}, sets or {}, config or {}, None,
                            lambda _: no_progress, ("poses", "states"), dry_run=dry_run)
    return outcomes[1]


def used_params(session) -> dict:
    return session.read_provenance("states")["parameters"]


def test_the_session_config_sits_between_the_workspace_config_and_set(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    (s.path / SESSION_CONFIG).write_text("[states]\nsize = 1.2\n")
    run_states(s, config={"states": {"size": 0.8, "buffer": 0.1}})
    assert used_params(s)["size"] == 1.2 and used_params(s)["buffer"] == 0.1
    run_states(s, config={"states": {"size": 0.8}}, sets={"states": {"size": "0.9"}})
    assert used_params(s)["size"] == 0.9


def test_a_table_naming_another_plugin_applies_only_to_that_plugin(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    (s.path / SESSION_CONFIG).write_text('[states]\nplugin = "grid"\nsize = 1.5\n')
    assert run_states(s).plugin == "grid" and used_params(s)["size"] == 1.5  # the session chose grid
    assert run_states(s, choices={"states": "buffer"}).plugin == "buffer"
    assert used_params(s)["size"] == 0.6  # buffer's default: grid's table is not buffer's


def test_a_change_in_the_session_config_makes_the_stage_out_of_date(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    run_states(s)
    assert run_states(s, dry_run=True).status == "cached"
    set_session_param(s, "states", "exclude", [[0.0, 0.0, 0]], plugin="buffer")
    assert session_config(s) == {"states": {"plugin": "buffer", "exclude": [[0.0, 0.0, 0]]}}
    assert run_states(s, dry_run=True).status == "would run"
    set_session_param(s, "states", "exclude", None)
    assert run_states(s, dry_run=True).status == "cached"


def test_nested_parameters_are_written_as_tables(h4lo_session):
    set_session_param(h4lo_session, "poses", "backend.rejected_loops", [[1.0, 2.0]], plugin="kiss-icp")
    text = (h4lo_session.path / SESSION_CONFIG).read_text()
    assert "[poses.backend]" in text and session_config(h4lo_session)["poses"]["backend"]["rejected_loops"] == [[1.0, 2.0]]
    with pytest.raises(H4loError, match="unknown stage"):
        set_session_param(h4lo_session, "report", "x", 1)


@pytest.mark.parametrize("text, message", [
    ("[states\nsize = 1", "malformed TOML"),
    ("[paths]\nx = 1\n", r"unknown table \[paths\]"),
    ("[states]\nsise = 1.0\n", "sise"),
    ("[states]\nsize = -1.0\n", "size"),
])
def test_a_bad_session_config_is_one_line_naming_the_file(h4lo_session_with_poses, text, message):
    s = h4lo_session_with_poses
    (s.path / SESSION_CONFIG).write_text(text)
    with pytest.raises(H4loError, match=message) as err:
        run_states(s)
    assert str(s.path / SESSION_CONFIG) in str(err.value)
    run = subprocess.run([sys.executable, "-m", "h4lo.cli", "run", str(s.path), "--poses", "reference", "--dry-run"],
                         capture_output=True, text=True)
    assert run.returncode != 0 and "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1


def test_set_takes_a_list_of_lists(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    run = subprocess.run([sys.executable, "-m", "h4lo.cli", "run", str(s.path), "--poses", "reference",
                          "--set", "states.exclude=1,2,0;3,4,0", "--dry-run", "--json"],
                         capture_output=True, text=True, check=True)
    assert [o["status"] for o in json.loads(run.stdout)["stages"]][:2] == ["cached", "would run"]
    bad = subprocess.run([sys.executable, "-m", "h4lo.cli", "run", str(s.path), "--poses", "reference",
                          "--set", "states.exclude=1,2;3,4,0", "--dry-run"], capture_output=True, text=True)
    assert bad.returncode != 0 and "exclude edit to be 3 numbers" in bad.stderr and "Traceback" not in bad.stderr


def test_registering_a_session_re_runs_the_states_not_the_poses(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    run_states(s)
    set_frame(s, np.array([1.0, 2.0, 0.5]), "house", "transform")
    outcomes = run_pipeline(s, {"poses": "reference"}, {}, {}, None, lambda _: no_progress, ("poses", "states"),
                            dry_run=True)
    assert [o.status for o in outcomes] == ["cached", "would run"]
