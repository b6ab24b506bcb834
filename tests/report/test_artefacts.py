"""Readers of the report's inputs: valid files read back, damaged ones name the file."""

import numpy as np
import pytest

from h4lo import mapfiles
from h4lo.errors import H4loError
from h4lo.report import artefacts


def write_map(folder, image: np.ndarray, yaml_extra: str = "") -> None:
    h, w = image.shape
    (folder / "map.pgm").write_bytes(f"P5\n# made by a test\n{w} {h}\n255\n".encode() + image.tobytes())
    (folder / "map.yaml").write_text(
        "image: map.pgm\nresolution: 0.05\norigin: [-1.0, 2.0, 0.0]\n" + yaml_extra
    )


def test_map_reads_back_with_its_extent(tmp_path):
    image = np.arange(12, dtype=np.uint8).reshape(3, 4)
    write_map(tmp_path, image)
    occ = mapfiles.read_map(tmp_path / "map.yaml")
    assert np.array_equal(occ.image, image)
    assert occ.extent == pytest.approx((-1.0, -0.8, 2.0, 2.15))


def test_negated_map_is_inverted(tmp_path):
    write_map(tmp_path, np.zeros((2, 2), np.uint8), "negate: 1\n")
    assert mapfiles.read_map(tmp_path / "map.yaml").image.max() == 255


@pytest.mark.parametrize(
    "data, expected",
    [
        (b"P2\n2 2\n255\n0 0 0 0", "expected a binary PGM"),
        (b"P5\n4 4\n255\n" + bytes(10), "expected 16 pixels, got 10"),
        (b"P5\n2 2\n65535\n" + bytes(8), "expected an 8-bit PGM"),
        (b"P5\n2", "header ends early"),
    ],
)
def test_damaged_pgm_names_file_and_problem(tmp_path, data, expected):
    path = tmp_path / "map.pgm"
    path.write_bytes(data)
    with pytest.raises(H4loError, match=expected) as info:
        mapfiles.read_pgm(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_map_yaml_without_resolution_is_named(tmp_path):
    (tmp_path / "map.yaml").write_text("image: map.pgm\norigin: [0, 0, 0]\n")
    with pytest.raises(H4loError, match=r"map.yaml: missing key 'resolution'"):
        mapfiles.read_map(tmp_path / "map.yaml")


def test_map_yaml_bad_origin_names_line(tmp_path):
    (tmp_path / "map.yaml").write_text("image: map.pgm\nresolution: 0.1\norigin: [0, 0]\n")
    with pytest.raises(H4loError, match=r"map.yaml:3: origin expected \[x, y, yaw\]"):
        mapfiles.read_map(tmp_path / "map.yaml")


def test_time_column_ignores_a_cut_last_line(tmp_path):
    path = tmp_path / "imu.csv"
    path.write_text("t,ax\n1.5,0\n2.5,0\n3.")
    assert artefacts.read_time_column(path).tolist() == [1.5, 2.5]
    path.write_text("t,ax\n1.5,0\nnoon,0\n")
    with pytest.raises(H4loError, match=r"imu.csv: row 2: time expected a number, got 'noon'"):
        artefacts.read_time_column(path)


def test_damaged_scans_file_is_named(tmp_path):
    path = tmp_path / "lidar.npz"
    path.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(H4loError, match=r"lidar.npz: cannot read scans"):
        artefacts.read_scan_times(path)
