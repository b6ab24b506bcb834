"""Everything a user can name is documented in docs/: every entry-point group with its method, every
command, every importer and every parameter of the plugins this repository ships (as datasette's
test_docs.py does for its hooks, commands and settings)."""
import re
import tomllib

import pytest

from h4lo.cli import COMMANDS, EVAL_COMMANDS
from h4lo.cli_core import parameters_markdown, plugins
from h4lo.plugins import list_plugins
from h4lo.stage import GROUP_PROTOCOLS, required_methods


@pytest.fixture(scope="module")
def docs(repo_root) -> str:
    return "\n".join(p.read_text() for p in sorted((repo_root / "docs").rglob("*.md")))


@pytest.mark.parametrize("group", sorted(GROUP_PROTOCOLS))
def test_every_entry_point_group_and_its_methods_are_documented(repo_root, group):
    rows = [line for line in (repo_root / "docs" / "plugins.md").read_text().splitlines()
            if line.startswith(f"| `h4lo.{group}` |")]
    assert rows, f"docs/plugins.md: no row for the group h4lo.{group}"
    missing = [m for m in required_methods(group) if f"`{m}(" not in rows[0]]
    assert not missing, f"docs/plugins.md: the h4lo.{group} row does not name {missing}"


COMMAND_NAMES = ([f"h4lo {name}" for name in COMMANDS if name != "eval"]
                 + [f"h4lo eval {name}" for name in EVAL_COMMANDS]
                 + [f"h4lo plugins {name}" for name in plugins.commands])


@pytest.mark.parametrize("command", COMMAND_NAMES)
def test_every_command_is_documented(docs, command):
    assert re.search(rf"(`|^){re.escape(command)}( |`|$)", docs, flags=re.M), f"no `{command} ...` in docs/"


@pytest.mark.parametrize("importer", [p.name for p in list_plugins("importers")])
def test_every_importer_is_documented(docs, importer):
    assert re.search(rf"(`|^)h4lo import {re.escape(importer)} ", docs, flags=re.M), f"no `h4lo import {importer} ...` in docs/"


def repository_distributions(repo_root) -> set[str]:
    """The names of the distributions this repository holds (h4lo, its plugins, the example)."""
    files = [repo_root / "pyproject.toml", *repo_root.glob("plugins/*/pyproject.toml"),
             *repo_root.glob("examples/*/pyproject.toml")]
    return {tomllib.loads(f.read_text())["project"]["name"] for f in files}


def test_every_parameter_of_every_plugin_is_documented(repo_root):
    ours = [p for p in list_plugins() if p.distribution in repository_distributions(repo_root)]
    assert (repo_root / "docs" / "parameters.md").read_text() == parameters_markdown(ours), (
        "docs/parameters.md is out of date: run `.venv/bin/h4lo plugins list --markdown > docs/parameters.md` "
        "(with only this repository's plugins installed, as `make setup` does)")
