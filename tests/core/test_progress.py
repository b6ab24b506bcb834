"""Progress bars appear on a terminal and never in --json mode."""

from terminal import run_on_terminal


def test_terminal_shows_a_bar_and_json_mode_does_not(walked):
    args = ["run", str(walked.path), "--poses", "reference", "--states", "kmeans"]
    code, text = run_on_terminal(args)
    assert code == 0, text
    assert "poses" in text and "100%" in text
    code, text = run_on_terminal([*args, "--set", "states.k=3", "--json"])
    assert code == 0 and "100%" not in text and text.lstrip().startswith("{")
