"""The report of a simulated session after the real stages (``h4lo run``)."""

import re
import subprocess
import sys
from pathlib import Path

from h4lo.report.build import build_report

H4LO = str(Path(sys.executable).with_name("h4lo"))


def test_run_writes_a_complete_report(simulated_session):
    page = (simulated_session / "derived/report/report.html").read_text()
    sections = re.findall(r"<h2>([^<]+)</h2>", page)
    assert sections[:1] == ["Summary"]
    for title in ("Map, trajectory and states", "States and their adjacency", "Radio map",
                  "Coverage", "Localisation error", "Streams and drops"):
        assert title in sections
    assert 'class="error"' not in page
    # the reference poses plugin lays the scans into the occupancy map: nothing is missing
    assert re.findall(r'class="missing">missing: <code>([^<]+)</code>', page) == []
    assert "self-evaluation" in page and re.search(r"<div class=\"value\">\d+\.\d\d m</div>", page)
    assert "stars are the known access point positions" not in page  # no [frame] registered


def test_report_of_a_trained_model_dir(simulated_session, tmp_path):
    model = tmp_path / "model"
    train = subprocess.run([H4LO, "train", str(simulated_session), "--out", str(model)],
                           capture_output=True, text=True, timeout=300)
    assert train.returncode == 0, train.stderr
    page = build_report(model).read_text()
    assert re.findall(r"<h2>([^<]+)</h2>", page) == [
        "Summary", "Map, trajectory and states", "States and their adjacency", "Radio map", "Coverage"]
    assert 'class="missing"' not in page and 'class="error"' not in page
    assert "TRAINED ON" in page.upper() and "1 session" in page
    assert "mean RSS per state" in page


def test_report_of_the_real_ble_robot_dataset(datasets_dir, tmp_path):
    """Kolakowski's BLE-RSS robot run calib3 (real RSS, the authors' LiDAR poses), imported and
    run through the real stages: registered to the layout frame, so the building outline and
    the six anchors are drawn."""
    session = tmp_path / "calib3"
    for args in (["import", "ble-robot", str(datasets_dir / "ble-rss-robot"), "--out", str(session),
                  "--run", "calib3"], ["run", str(session)]):
        run = subprocess.run([H4LO, *args], capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
    page = (session / "derived/report/report.html").read_text()
    assert 'class="error"' not in page
    assert "(the building's outline is drawn instead)" in page and ">building outline<" in page
    assert "stars are the known access point positions" in page
    assert "ble-robot-calib3" in page and "6 access points" in page
