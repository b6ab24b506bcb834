"""The registry with broken plugins installed beside good ones."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from h4lo.errors import H4loError
from h4lo.params import make_params
from h4lo.plugins import check_plugins, list_plugins, load_plugin


@pytest.fixture
def broken_dist(tmp_path, monkeypatch):
    """Install (as metadata on sys.path) a distribution with three broken states plugins."""
    site = tmp_path / "site"
    info = site / "h4lo_broken-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: h4lo-broken\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [h4lo.states]
        missing-module = h4lo_broken_missing:Plugin
        wrong-api = h4lo_broken:WrongApi
        raises = h4lo_broken:Raises
        """))
    (site / "h4lo_broken.py").write_text(textwrap.dedent("""\
        from dataclasses import dataclass

        @dataclass
        class P:
            k: int = 1

        class WrongApi:
            name = "wrong-api"
            api_version = 99
            Params = P
            def run(self, session, params, progress): ...

        class Raises:
            def __init__(self):
                raise RuntimeError("cannot start\\nsecond line")
        """))
    monkeypatch.syspath_prepend(str(site))
    return site


def test_list_does_not_import_plugins(broken_dist):
    names = {(p.group, p.name) for p in list_plugins()}
    assert {("states", "missing-module"), ("states", "wrong-api"), ("states", "raises")} <= names
    assert ("poses", "reference") in names
    assert "h4lo_broken" not in sys.modules


def test_check_reports_each_broken_plugin_on_one_line(broken_dist):
    good, bad = check_plugins()
    problems = {b.info.name: b.problem for b in bad}
    assert "No module named 'h4lo_broken_missing'" in problems["missing-module"]
    assert "api_version 99" in problems["wrong-api"]
    assert "RuntimeError: cannot start" in problems["raises"]
    assert all("\n" not in p for p in problems.values())
    assert ("poses", "reference") in {(g.group, g.name) for g in good}
    assert load_plugin("poses", "reference").name == "reference"


def test_cli_plugins_check_exit_status_and_output(broken_dist):
    env = {**os.environ, "PYTHONPATH": str(broken_dist)}
    h4lo = [sys.executable, "-m", "h4lo.cli"]
    listed = subprocess.run([*h4lo, "plugins", "list", "--json"], env=env, capture_output=True, text=True)
    assert listed.returncode == 0 and "wrong-api" in listed.stdout
    checked = subprocess.run([*h4lo, "plugins", "check", "--json"], env=env, capture_output=True, text=True)
    assert checked.returncode == 1
    report = json.loads(checked.stdout)
    assert len([b for b in report["broken"] if "h4lo-broken" in b]) == 3
    assert "Traceback" not in checked.stderr


def test_unknown_plugin_names_the_installed_ones():
    with pytest.raises(H4loError, match=r"unknown poses plugin 'nope'; installed: .*reference"):
        load_plugin("poses", "nope")


@pytest.mark.parametrize("values, message", [
    ({"rate_hz": "fast"}, r"--set poses.rate_hz: expected a float, got 'fast'"),
    ({"colour": "red"}, r"--set poses.colour: unknown parameter of 'reference'; known: .*rate_hz"),
    ({"rate_hz": "-1"}, r"--set poses: expected rate_hz >= 0"),
    ({"seed": "1.5"}, r"--set poses.seed: expected an int"),
])
def test_bad_parameters_give_one_line(values, message):
    with pytest.raises(H4loError, match=message):
        make_params(load_plugin("poses", "reference"), values, "--set poses")


def test_parameters_are_coerced():
    params = make_params(load_plugin("poses", "reference"), {"rate_hz": "2.5", "seed": "3"}, "--set poses")
    assert params.rate_hz == 2.5 and params.seed == 3


def test_source_digest_follows_the_package_sources(tmp_path, monkeypatch):
    """A benchmark's cache of imported sessions keys on it: a change to any source of the package
    that defines a plugin changes it, the same sources give the same digest."""
    import importlib

    from h4lo.plugins import source_digest

    package = tmp_path / "digested"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "reader.py").write_text("class Reader:\n    pass\n")
    (package / "helpers.py").write_text("SCALE = 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reader = importlib.import_module("digested.reader")
    first = source_digest(reader.Reader())
    assert source_digest(reader.Reader) == first == source_digest(reader)
    (package / "helpers.py").write_text("SCALE = 2.0\n")
    assert source_digest(reader.Reader()) != first
