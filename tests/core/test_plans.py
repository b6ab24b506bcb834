"""Floors and their plans (``h4lo floor``): names, heights, plan images, PDFs and GeoJSON, the scale."""
import io
import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from h4lo.errors import H4loError
from h4lo.plans import (
    MAX_PLAN_BYTES, attach_plan, plan_kind, read_floor_plan, scaled_extent, set_extent, set_floor, set_scale,
)
from h4lo.manifest import validate_manifest
from h4lo.session import Session


def image_bytes(size=(200, 100), fmt="PNG", colour="white") -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", size, colour).save(buf, format=fmt)
    return buf.getvalue()


def test_a_floor_is_renamed_and_a_new_one_needs_its_height(h4lo_session):
    s = h4lo_session
    assert set_floor(s, 0, name="Ground")["name"] == "Ground"
    with pytest.raises(H4loError, match="floor 3 is new; give its height"):
        set_floor(s, 3, name="Attic")
    set_floor(s, 3, name="Attic", height=9.0)
    reopened = Session.open(s.path)
    assert [(f["index"], f["name"]) for f in reopened.floors()] == [(0, "Ground"), (3, "Attic")]
    with pytest.raises(H4loError, match="non-empty name"):
        set_floor(reopened, 0, name="  ")


def test_a_plan_image_is_stored_in_the_session_and_a_new_one_keeps_the_scale(h4lo_session):
    s = h4lo_session
    entry = attach_plan(s, 0, image_bytes((200, 100)), "a.png")
    assert entry["plan"] == "plans/floor-0.png" and (s.path / entry["plan"]).is_file()
    assert entry["plan_extent"] == [0.0, 0.0, 10.0, 5.0]  # 5 cm per pixel until scaled
    set_extent(Session.open(s.path), 0, [2.0, 1.0, 22.0, 11.0])  # 10 cm per pixel
    entry = attach_plan(Session.open(s.path), 0, image_bytes((400, 300), "JPEG"), "b.jpg")
    assert entry["plan"] == "plans/floor-0.jpg" and not (s.path / "plans/floor-0.png").exists()
    assert entry["plan_extent"] == pytest.approx([2.0, 1.0, 42.0, 31.0])
    assert not (s.path / "raw" / "plans").exists()


def test_the_first_page_of_a_pdf_becomes_the_plan(h4lo_session):
    buf = io.BytesIO()
    first, second = Image.new("RGB", (144, 72), "white"), Image.new("RGB", (50, 50), "black")
    first.save(buf, format="PDF", save_all=True, append_images=[second], resolution=72)
    entry = attach_plan(h4lo_session, 0, buf.getvalue(), "plan.pdf")
    assert entry["plan"] == "plans/floor-0.png"
    with Image.open(h4lo_session.path / entry["plan"]) as img:  # 2 x 1 inches at 150 dpi
        assert img.size == (300, 150) and np.asarray(img.convert("L")).min() > 200


def test_a_geojson_plan_is_checked_and_its_lines_drawn(h4lo_session):
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 3], [0, 0]]]}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [1, 1]}}]}
    attach_plan(h4lo_session, 0, json.dumps(doc).encode(), "walls.geojson")
    plan = read_floor_plan(Session.open(h4lo_session.path), 0)
    assert plan.image is None and len(plan.lines) == 1 and plan.lines[0].shape == (4, 2)
    doc["features"][0]["geometry"]["coordinates"][0][1] = [4, "x"]
    with pytest.raises(H4loError, match="coordinates must be numbers"):
        attach_plan(h4lo_session, 0, json.dumps(doc).encode(), "walls.geojson")


@pytest.mark.parametrize("data, message", [
    (b"GIF89a....", "expected a PNG, JPEG or PDF floor plan or a GeoJSON"),
    (b"\x89PNG\r\n\x1a\n" + b"\0" * 40, "damaged PNG"),
    (b"%PDF-1.4 nothing more", "damaged PDF"),
    (b"{ not json", "not JSON"),
    (b'{"type": "Nonsense"}', "expected a GeoJSON object"),
])
def test_a_bad_plan_file_is_refused_with_its_name(h4lo_session, data, message):
    with pytest.raises(H4loError, match=message) as err:
        attach_plan(h4lo_session, 0, data, "upload.bin")
    assert str(err.value).startswith("upload.bin: ")
    assert not (h4lo_session.path / "plans").exists() or not any((h4lo_session.path / "plans").iterdir())


def test_a_plan_too_large_is_refused_before_it_is_read(h4lo_session):
    with pytest.raises(H4loError, match=f"at most {MAX_PLAN_BYTES} bytes"):
        attach_plan(h4lo_session, 0, b"\x89PNG\r\n\x1a\n" + bytes(MAX_PLAN_BYTES), "big.png")


def test_plan_kind_reads_the_bytes_not_the_name():
    assert plan_kind(image_bytes(fmt="JPEG"), "x.png") == "jpeg"
    assert plan_kind(b'  {"type": "Point"}', "x.pdf") == "geojson"


def test_the_scale_from_two_points_and_their_distance(h4lo_session):
    s = h4lo_session
    attach_plan(s, 0, image_bytes((200, 100)), "a.png")  # 10 m x 5 m as placed
    entry = set_scale(Session.open(s.path), 0, (1.0, 1.0), (4.0, 5.0), 10.0)  # 5 m apart as placed
    assert entry["plan_extent"] == pytest.approx([0.0, 0.0, 20.0, 10.0])
    assert scaled_extent([1, 2, 3, 4], (0, 0), (0, 1), 3.0) == pytest.approx([1, 2, 7, 8])
    with pytest.raises(H4loError, match="two distinct points"):
        scaled_extent([0, 0, 1, 1], (1, 1), (1, 1), 2.0)
    with pytest.raises(H4loError, match="x1 > x0"):
        set_extent(Session.open(s.path), 0, [5, 0, 1, 1])


def test_the_manifest_refuses_plans_outside_the_session_and_malformed_rooms():
    base = {"format_version": 1, "name": "x", "floors": [{"index": 0, "height": 0.0}]}
    validate_manifest(base, "m")
    with pytest.raises(H4loError, match=r"floors\[0\] 'plan'.*outside the session"):
        validate_manifest({**base, "floors": [{"index": 0, "height": 0.0, "plan": "../../etc/passwd"}]}, "m")
    with pytest.raises(H4loError, match="plan_extent"):
        validate_manifest({**base, "floors": [{"index": 0, "height": 0.0, "plan_extent": [0, 0, -1, 1]}]}, "m")
    with pytest.raises(H4loError, match=r"rooms\[0\]"):
        validate_manifest({**base, "rooms": [{"name": "a", "floor": 0, "polygon": [[0, 0], [1, 0]]}]}, "m")


def test_the_floor_command_gives_one_line_on_bad_input(h4lo_session, tmp_path):
    bad = tmp_path / "plan.txt"
    bad.write_text("hello")
    run = subprocess.run([sys.executable, "-m", "h4lo.cli", "floor", str(h4lo_session.path), "0", "--plan", str(bad)],
                         capture_output=True, text=True)
    assert run.returncode != 0 and "Traceback" not in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1 and str(bad) in run.stderr
    run = subprocess.run([sys.executable, "-m", "h4lo.cli", "floor", str(h4lo_session.path), "0", "--scale", "1,2,3"],
                         capture_output=True, text=True)
    assert run.returncode != 0 and "expected 5 comma-separated numbers" in run.stderr
