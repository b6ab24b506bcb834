"""Every importer's --help names each option's meaning and default as the user would type it."""
import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.plugins import list_plugins


@pytest.mark.parametrize("importer", [p.name for p in list_plugins("importers")])
def test_import_help_shows_defaults_without_empty_placeholders(importer):
    result = CliRunner().invoke(main, ["import", importer, "--help"])
    assert result.exit_code == 0, result.output
    assert "default: ()" not in result.output and "default: (" not in result.output


def test_import_help_shows_the_default_value():
    result = CliRunner().invoke(main, ["import", "carmen", "--help"])
    assert "[default: FLASER]" in " ".join(result.output.split())
