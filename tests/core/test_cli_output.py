"""How commands print their figures."""

from h4lo.cli_core import _outcome_line
from h4lo.cli_output import figure
from h4lo.pipeline import StageOutcome


def test_figures_are_rounded_to_what_matters():
    assert figure(3.7843443040521962) == "3.78"
    assert figure(0.012345) == "0.0123"
    assert figure(1805.0) == "1805" and figure(1234.56) == "1235" and figure(-8.418189) == "-8.42"
    assert figure(12) == "12" and figure(True) == "True" and figure("ground_truth") == "ground_truth"
    assert figure(0.0) == "0" and figure(float("nan")) == "nan"


def test_the_run_summary_line_prints_rounded_figures():
    outcome = StageOutcome("fingerprints", "hmm", "ran", 1.04, {"states": 83, "mean": 3.7843443040521962,
                                                                "median": 3.5066180899115382, "truth": "ground_truth"})
    line = _outcome_line(outcome)
    assert "states=83, mean=3.78, median=3.51, truth=ground_truth" in line and "3.784" not in line
