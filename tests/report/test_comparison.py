"""Comparing experiments: named localisation outputs side by side, each row's method, one map per
distinct state set."""

import re

from h4lo.pipeline import localise, train
from h4lo.report.build import build_comparison, build_report
from h4lo.report.context import ReportContext


def test_named_localisations_are_compared_with_their_methods_and_distinct_state_maps(h4lo_session_with_poses, tmp_path):
    s = h4lo_session_with_poses
    for states, fp in (("buffer", "hmm"), ("buffer", "knn"), ("grid", "knn")):
        name = f"{states}-{fp}"
        train([s], states, fp, {}, tmp_path / name)
        localise(tmp_path / name, s, {}, output=name)
    folders = [s.path / "derived" / f"localisation-{name}" for name in ("buffer-hmm", "buffer-knn", "grid-knn")]
    ctx = ReportContext(folders[0])
    assert ctx.kind == "localisation" and ctx.name.endswith("(localisation-buffer-hmm)")
    assert ctx.localisation()[0] == "localisation" and len(ctx.states()) > 0
    page = build_comparison(folders, tmp_path / "cmp.html", names=["HMM", "kNN", "kNN on grid"]).read_text()
    for name, method in (("HMM", "buffer → hmm"), ("kNN", "buffer → knn"), ("kNN on grid", "grid → knn")):
        assert f"<td>{name}</td><td>localisation</td><td>{method}</td>" in page
    # HMM and kNN share their states: one map names both; the grid states get their own
    assert re.findall(r"<p>states of ([^<]+)</p>", page) == [
        "HMM (buffer → hmm), kNN (buffer → knn)", "kNN on grid (grid → knn)"]
    assert page.count('alt="states of') == 2
    single = build_report(folders[2]).read_text()  # one named output's own report
    assert (s.path / "derived" / "report" / "localisation-grid-knn.html").is_file() and 'class="error"' not in single
    assert "Localisation error" in single and not (s.path / "derived" / "report" / "report.html").exists()
