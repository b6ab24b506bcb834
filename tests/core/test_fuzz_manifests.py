"""Fuzzing session manifests: whatever session.toml says, the commands that read or repair a
session answer with one line or a result, never a traceback, and write nothing outside it."""

import json
import os
import shutil

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings, strategies as st

from h4lo.cli import main
from h4lo.geometry import Trajectory
from h4lo.record import gateway
from h4lo.record.writer import EventLog, RawLog
from h4lo.session import Scans, Session
from h4lo.testing import tree_digest

PATHS = st.sampled_from(["streams/rss.csv", "streams/lidar.npz", "streams/odometry.tum", "streams/link.csv",
                         "../mine/victim.txt", "MINE", "streams/../../mine/victim.txt", "", ".", "streams",
                         "raw/rss.bin", "raw/events.csv", "raw/link.bin", "session.toml", "raw/rss-import-1.csv"])
SCALARS = st.one_of(st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                    st.text(max_size=6), PATHS)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                      st.dictionaries(st.text(max_size=4), inner, max_size=3)),
                      max_leaves=6)


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    """A small recorder-like session: RSS raw log and stream, events, scans, odometry."""
    s = Session.create(tmp_path_factory.mktemp("template") / "s", "s")
    log = RawLog(s.path / "raw", "rss")
    for i in range(3):
        log.append(json.dumps({"ap": f"a{i}", "tag": "t", "rssi": -50}).encode() + b"\n", float(i), gateway.TAG_TCP)
    log.close()
    EventLog(s.path / "raw" / "events.csv").close()
    s.write_table("rss", {"t": np.arange(3.0), "ap": np.array(["a0", "a1", "a2"]), "tag": np.array(["t"] * 3),
                          "rssi": np.full(3, -50.0)}, raw=log.files, decoder="gateway-jsonl")
    s.write_scans("lidar", Scans(t=np.arange(2.0), offsets=np.array([0, 2, 4]), angle=np.zeros(4), range=np.ones(4),
                                 quality=np.zeros(4)))
    s.write_trajectory("odometry", Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0]]))
    s.write_table("drops", {"t": np.zeros(0)}, raw=["raw/events.csv"], decoder="recorder-drops")
    return s


@st.composite
def manifests(draw, base: dict) -> dict:
    """The template's manifest with some entries (top-level, stream fields) replaced at random."""
    manifest = json.loads(json.dumps(base))
    for key in draw(st.lists(st.sampled_from(["format_version", "name", "created", "notes", "devices", "floors",
                                              "clocks", "access_points", "frame", "streams", "clock"]), max_size=3)):
        manifest[key] = draw(VALUES)
    streams = manifest.get("streams")
    if isinstance(streams, dict):
        for name in list(streams)[: draw(st.integers(0, len(streams)))]:
            if isinstance(streams[name], dict):
                for field in draw(st.lists(st.sampled_from(["kind", "file", "raw", "decoder", "clock", "rate_hz"]), max_size=3)):
                    streams[name][field] = draw(st.one_of(PATHS, st.lists(PATHS, max_size=3), VALUES))
    return manifest


def resolve_mine(value, mine):
    if isinstance(value, dict):
        return {k: resolve_mine(v, mine) for k, v in value.items()}
    if isinstance(value, list):
        return [resolve_mine(v, mine) for v in value]
    return str(mine / "victim.txt") if value == "MINE" else value


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_manifests_never_traceback_or_write_outside(tmp_path_factory, template, data):
    root = tmp_path_factory.mktemp("fuzz")
    mine = root / "mine"
    mine.mkdir()
    (mine / "victim.txt").write_text("the user's own file\n")
    session = root / "s"
    shutil.copytree(template.path, session)
    os.symlink(mine / "victim.txt", session / "streams" / "link.csv")
    os.symlink(mine / "victim.txt", session / "raw" / "link.bin")
    manifest = resolve_mine(data.draw(manifests(template.manifest)), mine)
    try:
        text = tomli_w.dumps(manifest)
    except (TypeError, ValueError):
        text = data.draw(st.text(max_size=200))
    (session / "session.toml").write_text(text)
    log = root / "gw.csv"
    log.write_text("t,ap,tag,rssi\n1700000000,a,t,-50\n")
    before = tree_digest(mine), sorted(p.name for p in root.iterdir())
    for command in (["check", str(session)], ["check", "--repair", str(session)], ["replay", str(session)],
                    ["import-rss", str(session), str(log), "--format", "csv"]):
        result = CliRunner().invoke(main, command)
        assert result.exception is None or isinstance(result.exception, SystemExit), (command, text, result.output)
        assert result.exit_code in (0, 1, 2) and "Traceback" not in result.output
        if result.exit_code == 2:
            assert result.output.startswith("error: ") and result.output.count("\n") == 1, result.output
    assert (tree_digest(mine), sorted(p.name for p in root.iterdir())) == before
    assert (mine / "victim.txt").read_text() == "the user's own file\n"
