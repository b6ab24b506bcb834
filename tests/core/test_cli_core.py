"""What the core commands tell a newcomer: parameters with their help, and where to find them all."""

from click.testing import CliRunner

from h4lo.cli import main
from h4lo.cli_core import importer_command


def help_of(*command):
    out = CliRunner().invoke(main, [*command, "--help"])
    assert out.exit_code == 0, out.output
    return " ".join(out.output.split())  # unwrapped


def test_every_set_option_says_where_the_parameters_are_listed():
    for command in (("run",), ("poses",), ("train",), ("localise",)):
        assert "h4lo plugins list --params" in help_of(*command), command


def test_importer_options_show_each_parameters_help_and_default():
    text = help_of("import", "rosbag")
    assert "--scan-topic TEXT sensor_msgs/LaserScan topic (default: the busiest)" in text
    assert "--no-odometry do not import odometry even when the bag has it" in text
    assert "[default: ()]" not in text and "--no-no-odometry" not in text
    assert "--run TEXT the run to import: calib1..calib4, test_walk or test_robot [default: calib1]" in help_of(
        "import", "ble-robot")


def test_an_importer_flag_is_passed_on_only_when_given():
    command = importer_command("rosbag")
    given = command.make_context("rosbag", ["a.bag", "--out", "s", "--no-odometry"]).params
    assert given["no_odometry"] is True and given["scan_topic"] is None
    assert command.make_context("rosbag", ["a.bag", "--out", "s"]).params["no_odometry"] is None
