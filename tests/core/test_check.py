"""``h4lo check`` on what the other commands leave in a session."""

import subprocess
import sys

from h4lo.check import check_session
from h4lo.report.build import build_report

H4LO = [sys.executable, "-m", "h4lo.cli"]


def test_check_is_ok_after_a_report_written_into_the_session(walked):
    """A plain ``h4lo run`` writes its report to derived/report/, which is not a stage folder."""
    report = build_report(walked.path)
    assert report == walked.path / "derived" / "report" / "report.html"
    assert check_session(walked.path) == []
    done = subprocess.run([*H4LO, "check", str(walked.path)], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip().endswith(": ok"), done.stdout
