"""Building reports: complete sessions, missing stages, corrupt artefacts, model dirs, comparisons."""

import json
import re
import shutil

import pytest

from h4lo.errors import H4loError
from h4lo.report.build import build_comparison, build_report, default_out

ALL_SECTIONS = ["Map, trajectory and states", "Pose graph", "States and their adjacency",
                "Radio map", "Coverage", "Localisation error", "Streams and drops"]


def headings(page: str) -> list[str]:
    return re.findall(r"<section id=\"s\d+-[^\"]*\"><h2>([^<]+)</h2>", page)


def states_json(page: str) -> dict:
    return json.loads(re.search(r'<script id="h4lo-states" type="application/json">(.*?)</script>',
                                page, re.S).group(1))


@pytest.fixture(scope="module")
def full_report(synthetic_session, tmp_path_factory):
    out = build_report(synthetic_session, tmp_path_factory.mktemp("out") / "r.html")
    return out.read_text()


def test_complete_session_has_every_section_in_order_and_no_gaps(full_report):
    assert headings(full_report) == ALL_SECTIONS
    assert 'class="missing"' not in full_report and 'class="error"' not in full_report
    assert "synthetic walk" in full_report and "RPLIDAR A1" in full_report
    assert re.search(r"MEDIAN ERROR|median error", full_report)


def test_report_is_self_contained(full_report):
    assert not re.search(r"(src|href)=\"(https?:)?//", full_report)
    assert "xlink:href=\"http" not in full_report
    assert full_report.count("data:image/png;base64,") >= 5
    assert full_report.count("<svg") >= 3  # the interactive state maps


def test_state_details_carry_counts_and_radio_map_means(full_report, synthetic_session):
    details = states_json(full_report)
    doc = json.loads((synthetic_session / "derived/states/states.json").read_text())
    assert len(details) == len(doc["states"])
    first = doc["states"][0]
    assert details[str(first["id"])]["n_samples"] == first["n_samples"]
    radio = (synthetic_session / "derived/fingerprints/radio_map.csv").read_text().splitlines()
    state, ap, mean = radio[1].split(",")[:3]
    assert details[str(int(float(state)))]["rss"][ap] == pytest.approx(float(mean), abs=0.05)
    # every state drawn in the map has an SVG group the page script can find
    ids = set(re.findall(r'<g id="h4lo-\d+-fig-state-(\d+)"', full_report))
    assert ids == set(details)


def test_default_out_is_inside_the_session(session_copy):
    path = build_report(session_copy, only=["streams"])
    assert path == session_copy / "derived/report/report.html" == default_out(session_copy)
    assert headings(path.read_text()) == ["Streams and drops"]


def test_missing_stages_are_named_and_the_rest_renders(session_copy):
    for stage in ("fingerprints", "localisation", "states"):
        shutil.rmtree(session_copy / "derived" / stage)
    page = build_report(session_copy, session_copy / "r.html").read_text()
    assert headings(page) == ALL_SECTIONS
    assert "missing: <code>derived/localisation/estimates.csv</code>" in page
    assert "missing: <code>derived/states/labels.csv</code>" in page  # radio map
    assert "missing: <code>derived/states/states.json</code>" in page
    assert page.count("data:image/png;base64,") >= 2  # pose graph and streams still drawn
    assert states_json(page) == {}


def test_streams_only_session(session_copy):
    shutil.rmtree(session_copy / "derived")
    page = build_report(session_copy, session_copy / "r.html").read_text()
    assert "missing: <code>derived/poses/trajectory.tum</code>" in page
    assert "Streams and drops" in headings(page) and "lost" in page


def test_corrupt_artefact_is_named_and_others_still_render(session_copy):
    path = session_copy / "derived/states/states.json"
    path.write_text(path.read_text()[:200])
    page = build_report(session_copy, session_copy / "r.html",
                        only=["map", "radio_map", "coverage"]).read_text()
    assert headings(page) == ["Map, trajectory and states", "Radio map", "Coverage"]
    # the coverage section needs the states; the map is drawn without them, with a note
    assert len(re.findall(r'class="error">could not read: [^<]*states\.json:1: expected JSON', page)) == 2
    assert "Gaussian-process regression" in page  # the radio map needs labels only


def test_corrupt_map_image_is_named(session_copy):
    (session_copy / "derived/poses/map.pgm").write_bytes(b"P5\n310 210\n255\n" + bytes(100))
    page = build_report(session_copy, session_copy / "r.html", only=["map"]).read_text()
    assert re.search(r"could not read: [^<]*map\.pgm: byte \d+: expected 65100 pixels", page)


def test_section_parameters_apply_and_are_validated(synthetic_session, tmp_path):
    page = build_report(synthetic_session, tmp_path / "r.html",
                        {"coverage": {"min_samples": "100000"}}, only=["coverage"]).read_text()
    n = len(states_json(page))
    assert f"{n} of {n} states have fewer than 100000 RSS samples" in page
    with pytest.raises(H4loError, match=r"--set coverage.min_samples: expected an int"):
        build_report(synthetic_session, tmp_path / "r.html", {"coverage": {"min_samples": "many"}})
    with pytest.raises(H4loError, match=r"expected min_samples > 0"):
        build_report(synthetic_session, tmp_path / "r.html", {"coverage": {"min_samples": "0"}})
    with pytest.raises(H4loError, match=r"--set nosuch: no report section"):
        build_report(synthetic_session, tmp_path / "r.html", {"nosuch": {"x": "1"}})
    with pytest.raises(H4loError, match=r"--only mapp: no report section .* installed: .*map"):
        build_report(synthetic_session, tmp_path / "r.html", only=["mapp"])


def test_model_dir_report(synthetic_session, tmp_path):
    model = tmp_path / "model"
    shutil.copytree(synthetic_session / "derived/fingerprints", model)
    shutil.copy(synthetic_session / "derived/states/states.json", model)
    page = build_report(model).read_text()
    assert (model / "report.html").is_file()
    assert "h4lo report: model" in page
    assert "Coverage" in headings(page) and "Localisation error" in headings(page)
    assert "held-out self-evaluation" in page
    assert len(states_json(page)) > 0


def test_a_trained_model_keeps_the_floors_names_and_maps_for_its_report(session_copy, tmp_path):
    from h4lo.pipeline import train
    from h4lo.report import ReportContext
    from h4lo.session import Session

    session = Session.open(session_copy)
    session.update_manifest(floors=[{"index": 0, "name": "ground", "height": 0.0}])
    train([session], "buffer", "knn", {}, tmp_path / "model")
    ctx = ReportContext(tmp_path / "model")
    assert ctx.floor_name(0) == "floor 0 (ground)"
    walls = ctx.occupancy_map(0)  # drawn under the model's radio maps
    assert walls.image.shape == ReportContext(session_copy).occupancy_map(0).image.shape
    page = build_report(tmp_path / "model", only=["map", "radio_map"]).read_text()
    assert "RSS heat maps, floor 0 (ground)" in page and 'class="missing"' not in page


def test_radio_map_promises_no_stars_a_recorded_session_cannot_have(session_copy):
    from h4lo.session import Session

    Session.open(session_copy).update_manifest(frame={"x": 0.0, "y": 0.0, "yaw_deg": 0.0, "reference": "B7"})
    page = build_report(session_copy, session_copy / "r.html", only=["radio_map"]).read_text()
    assert "stars are the known access point positions" not in page
    assert "positions are not known" in page and "[access_points]" in page


def test_not_a_session_is_a_one_line_error(tmp_path):
    with pytest.raises(H4loError, match=r"neither a session .* a model dir .* nor a session's derived/localisation"):
        build_report(tmp_path)
    with pytest.raises(H4loError, match=r"not a folder"):
        build_report(tmp_path / "nope")


def test_comparison_side_by_side(synthetic_session, session_copy, tmp_path):
    shutil.rmtree(session_copy / "derived/localisation")
    shutil.rmtree(session_copy / "derived/fingerprints")
    out = build_comparison([synthetic_session, session_copy], tmp_path / "cmp.html",
                           names=["h4lo poses", "reference labels"])
    page = out.read_text()
    assert headings(page) == ["Error statistics per experiment", "Error CDFs", "States side by side"]
    assert "<td>h4lo poses</td>" in page and "<td>reference labels</td>" in page
    assert "reference labels: missing: derived/localisation/estimates.csv" in page
    # one CDF and one map: both experiments have the same states on the same walk
    assert page.count("data:image/png;base64,") == 2
    assert "<p>states of h4lo poses (synthetic → synthetic), reference labels (synthetic → ?)</p>" in page
    with pytest.raises(H4loError, match="at least two"):
        build_comparison([synthetic_session], tmp_path / "x.html")


def test_actionslam_landmarks_are_drawn_only_when_present(session_copy):
    page = build_report(session_copy, session_copy / "r.html", only=["landmarks"]).read_text()
    assert headings(page) == []  # a LiDAR run: the section does not apply
    marks = [{"id": k, "type": t, "x": 2.0 * k, "y": 1.0, "z": 0.0, "floor": 0, "a": 0.5, "b": 0.2,
              "alpha": 0.3, "n_obs": 4} for k, t in enumerate(["door", "door", "stairs"])]
    (session_copy / "derived/poses/landmarks.json").write_text(json.dumps({"landmarks": marks}))
    (session_copy / "derived/poses/steps.csv").write_text(
        "t,x,y,z,yaw,floor,action\n0,0,0,0,0,0,step\n1,1,0.5,0,0,0,door\n")
    page = build_report(session_copy, session_copy / "r.html", only=["landmarks"]).read_text()
    assert headings(page) == ["ActionSLAM landmarks"]
    assert "<p>3 landmarks.</p>" in page and page.count("data:image/png;base64,") == 1
    marks[1]["a"] = "wide"
    (session_copy / "derived/poses/landmarks.json").write_text(json.dumps({"landmarks": marks}))
    page = build_report(session_copy, session_copy / "r.html", only=["landmarks"]).read_text()
    assert re.search(r"could not read: [^<]*landmarks\.json: landmarks\[1\]\.a expected a number", page)


def test_sections_follow_the_plugin_contract_and_never_write_into_the_session(synthetic_session, tmp_path):
    from h4lo.plugins import list_plugins, load_plugin
    from h4lo.testing import check_plugin_shape, tree_digest

    for info in list_plugins("report_sections"):
        check_plugin_shape(load_plugin("report_sections", info.name), "report_sections")
    before = tree_digest(synthetic_session)
    build_report(synthetic_session, tmp_path / "r.html", only=["map", "streams", "coverage"])
    assert tree_digest(synthetic_session) == before


def test_states_with_a_non_finite_centre_are_named(session_copy):
    path = session_copy / "derived/states/states.json"
    doc = json.loads(path.read_text())
    doc["states"][3]["x"] = float("nan")
    path.write_text(json.dumps(doc))
    page = build_report(session_copy, session_copy / "r.html", only=["coverage"]).read_text()
    assert re.search(r"could not read: [^<]*states\.json: states\[3\] expected finite x, y and size", page)
    assert states_json(page) == {}  # the page script gets valid JSON
