"""Pipeline caching, parameter layering and the run command's bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.pipeline import load_config, parse_sets, run_pipeline
from h4lo.stage import no_progress

H4LO = [sys.executable, "-m", "h4lo.cli"]


def stages(outcomes):
    return [(o.stage, o.status) for o in outcomes]


def run(session, sets=(), config=None):
    choices = {"poses": "reference", "states": "kmeans"}
    return run_pipeline(session, choices, parse_sets(list(sets)), config or {}, None, lambda s: no_progress,
                        stages=("poses", "states"))


def test_second_run_skips_and_changed_parameters_rerun_only_what_they_affect(walked):
    assert stages(run(walked)) == [("poses", "ran"), ("states", "ran")]
    assert stages(run(walked)) == [("poses", "cached"), ("states", "cached")]
    assert stages(run(walked, ["states.k=5"])) == [("poses", "cached"), ("states", "ran")]
    assert json.loads((walked.derived_dir("states") / "states.json").read_text())["states"].__len__() == 5
    assert stages(run(walked, ["states.k=5", "poses.rate_hz=5"])) == [("poses", "ran"), ("states", "ran")]
    assert stages(run(walked, ["states.k=5", "poses.rate_hz=5"])) == [("poses", "cached"), ("states", "cached")]


def test_changed_stream_reruns_everything(walked):
    run(walked)
    with open(walked.stream_path("rss"), "a") as f:
        f.write("60.0,a,w,-71.0\n")
    assert stages(run(walked)) == [("poses", "ran"), ("states", "ran")]


def test_config_then_set(walked, tmp_path):
    config_path = tmp_path / "h4lo.toml"
    config_path.write_text("[states]\nk = 4\n")
    run(walked, config=load_config(config_path))
    assert len(json.loads((walked.derived_dir("states") / "states.json").read_text())["states"]) == 4
    run(walked, ["states.k=6"], config=load_config(config_path))
    record = walked.read_provenance("states")
    assert record["parameters"]["k"] == 6 and record["plugin"] == "kmeans"


def test_bad_config_table(tmp_path):
    path = tmp_path / "h4lo.toml"
    path.write_text("[mapping]\nx = 1\n")
    with pytest.raises(H4loError, match=r"h4lo.toml: unknown table \[mapping\]"):
        load_config(path)


@pytest.mark.parametrize("item, message", [
    ("poses.resolution", "expected stage.param=value"),
    ("nowhere.x=1", "unknown stage 'nowhere'"),
])
def test_bad_set_options(item, message):
    with pytest.raises(H4loError, match=message):
        parse_sets([item])


@pytest.mark.parametrize("args, message", [
    (["--poses", "nope"], "unknown poses plugin 'nope'"),
    (["--poses", "reference", "--set", "poses.rate_hz=abc"], "--set poses.rate_hz: expected a float"),
    (["--poses", "reference", "--set", "poses.speed=1"], "--set poses.speed: unknown parameter"),
])
def test_run_command_bad_input_is_one_line_and_exit_2(walked, args, message):
    done = subprocess.run([*H4LO, "run", str(walked.path), *args], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.startswith("error: ") and message in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_run_command_json_reports_stages(walked):
    done = subprocess.run([*H4LO, "run", str(walked.path), "--poses", "reference", "--states", "kmeans",
                           "--set", "states.k=4", "--json"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert [(s["stage"], s["status"]) for s in result["stages"]][:2] == [("poses", "ran"), ("states", "ran")]


def test_check_command_on_bad_manifest(tmp_path):
    (tmp_path / "session.toml").write_text("format_version = 2\nname = 'x'\n")
    done = subprocess.run([*H4LO, "check", str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 1 and "unknown format_version 2" in done.stdout
    done = subprocess.run([*H4LO, "run", str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr and "unknown format_version 2" in done.stderr


def test_check_reports_missing_truncated_and_unsorted(walked):
    walked.write_table("imu", {"t": np.array([0.0, 1.0, 0.5])})
    walked.stream_path("rss").write_text(walked.stream_path("rss").read_text()[:-3])
    walked.stream_path("ground_truth").unlink()
    done = subprocess.run([*H4LO, "check", str(walked.path), "--json"], capture_output=True, text=True)
    problems = json.loads(done.stdout)["problems"]
    assert done.returncode == 1
    assert any("rss.csv: truncated" in p for p in problems)
    assert any("imu.csv:4: column 't' is not sorted" in p for p in problems)
    assert any("ground_truth" in p and "missing" in p for p in problems)


def test_imported_dataset_poses_are_kept_unless_a_plugin_is_chosen(walked):
    from h4lo.geometry import format_tum
    from h4lo.pipeline import choose_plugin
    from h4lo.stage import StageResult
    from h4lo.session import Scans

    truth = walked.read_trajectory("ground_truth")
    walked.write_derived("poses", StageResult({"trajectory.tum": format_tum(truth)}),
                         {"plugin": "dataset-import", "imported_by": "hand-made"})
    walked.write_scans("lidar", Scans(t=[0.0], offsets=[0, 2], angle=[0.0, 1.0], range=[1.0, 2.0], quality=[9, 9]))
    assert choose_plugin(walked, "poses", None, {}) is None
    assert choose_plugin(walked, "poses", "reference", {}) == "reference"
    outcomes = run_pipeline(walked, {"states": "kmeans"}, {}, {}, None, lambda s: no_progress, stages=("poses", "states"))
    assert stages(outcomes) == [("poses", "kept"), ("states", "ran")]


def test_train_and_localise_go_through_the_cached_stage_runner(h4lo_session_with_poses, tmp_path):
    from h4lo.pipeline import localise, train

    s, model_dir = h4lo_session_with_poses, tmp_path / "model"
    labelled, model = train([s], "buffer", "knn", {}, model_dir)
    assert [o.status for o in labelled] == ["ran"] and model.status == "ran"
    states = s.read_provenance("states")
    assert states["distribution"] == "h4lo" and states["key"] and states["sessions"] == [str(s.path)]
    record = json.loads((model_dir / "provenance.json").read_text())
    assert record["stage"] == "model" and record["states_plugin"] == "buffer" and record["key"]
    assert record["summary"] == model.summary and (model_dir / "states.json").is_file()
    labelled, model = train([s], "buffer", "knn", {}, model_dir)
    assert labelled[0].status == model.status == "cached"
    labelled, model = train([s], "buffer", "knn", {"states": {"size": "0.8"}}, model_dir)
    assert labelled[0].status == model.status == "ran"  # other states: labelled and trained again
    assert localise(model_dir, s, {}).status == "ran"
    assert localise(model_dir, s, {}).status == "cached"
    again = localise(model_dir, s, {"fingerprints": {"k": "1"}})
    assert again.status == "ran" and s.read_provenance("localisation")["parameters"]["k"] == 1
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(H4loError, match="is not a model; refusing to overwrite it"):
        train([s], "buffer", "knn", {}, tmp_path / "other")


def test_the_whole_manifest_and_every_file_under_streams_are_the_first_stage_input(walked):
    run(walked)
    walked.update_manifest(notes="walked twice")  # read by no stage
    assert stages(run(walked)) == [("poses", "cached"), ("states", "cached")]
    walked.update_manifest(floors=[{"index": 0, "name": "ground floor", "height": 0.0}])
    assert stages(run(walked)) == [("poses", "ran"), ("states", "ran")]
    (walked.path / "streams" / "walls.geojson").write_text('{"type": "FeatureCollection", "features": []}\n')
    assert stages(run(walked)) == [("poses", "ran"), ("states", "ran")]
    assert stages(run(walked)) == [("poses", "cached"), ("states", "cached")]
    # what the states read and the poses do not (the rooms, the frame) enters the key at the states
    walked.update_manifest(rooms=[{"name": "hall", "floor": 0, "polygon": [[0, 0], [10, 0], [10, 10]]}])
    assert stages(run(walked)) == [("poses", "cached"), ("states", "ran")]


def test_the_report_is_drawn_again_only_when_what_it_shows_changed(h4lo_session_with_poses):
    from h4lo.pipeline import run_report

    session = h4lo_session_with_poses
    assert run_report(session).status == "written"
    page = session.derived_dir("report") / "report.html"
    drawn = page.stat().st_mtime_ns
    assert run_report(session).status == "cached" and page.stat().st_mtime_ns == drawn
    session.update_manifest(notes="a note the report shows")
    assert run_report(session).status == "written" and "a note the report shows" in page.read_text()
    assert run_report(session, force=True).status == "written"
