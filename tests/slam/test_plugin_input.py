"""What the grid plugin reads from a session, at its boundary (issue 14, item 4): rows the format
allows but that carry no orientation, and parameters whose memory the machine cannot hold."""

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.errors import H4loError
from h4lo.params import make_params
from h4lo.session import Scans, Session
from h4lo.slam.memory import grid_bytes, largest_scan_area
from h4lo.slam.plugin import GridSlam
from h4lo.stage import no_progress


def room_session(tmp_path, n=30):
    """Scans of a 6 x 4 m room seen from a slowly moving sensor, and an IMU stream."""
    s = Session.create(tmp_path / "s", "s")
    a = np.linspace(-np.pi, np.pi, 180, endpoint=False)
    t = np.arange(n) * 0.1
    ranges = []
    for k in range(n):
        x = 1.0 + 0.02 * k
        dx, dy = np.cos(a), np.sin(a)
        with np.errstate(divide="ignore"):
            tx = np.where(dx > 0, (6 - x) / dx, np.where(dx < 0, -x / dx, np.inf))
            ty = np.where(dy > 0, (4 - 2.0) / dy, np.where(dy < 0, -2.0 / dy, np.inf))
        ranges.append(np.minimum(tx, ty))
    s.write_scans("lidar", Scans(t=t, offsets=np.arange(n + 1) * len(a), angle=np.tile(a, n),
                                 range=np.concatenate(ranges), quality=np.zeros(n * len(a))))
    ti = np.arange(0, n * 0.1, 0.01)
    s.write_table("imu", {"t": ti, "ax": np.zeros(len(ti)), "ay": np.zeros(len(ti)), "az": np.full(len(ti), 9.8),
                          "qw": np.ones(len(ti)), "qx": np.zeros(len(ti)), "qy": np.zeros(len(ti)), "qz": np.zeros(len(ti))})
    return s


def test_imu_rows_without_orientation_are_left_out(tmp_path):
    s = room_session(tmp_path)
    lines = s.stream_path("imu").read_text().splitlines(True)
    lines[5] = lines[5].split(",")[0] + "," * (len(lines[0].split(",")) - 1) + "\n"  # a row with only t
    lines[9] = lines[9].rsplit(",", 4)[0] + ",,,,\n"  # a row without its quaternion
    s.stream_path("imu").write_text("".join(lines))
    result = GridSlam().run(Session.open(s.path), GridSlam.Params(), no_progress)
    assert result.summary["imu_yaw"] and result.summary["poses"] == 30
    only_nan = s.stream_path("imu").read_text().splitlines(True)
    s.stream_path("imu").write_text(only_nan[0] + "".join(l.split(",")[0] + "," * 7 + "\n" for l in only_nan[1:]))
    result = GridSlam().run(Session.open(s.path), GridSlam.Params(), no_progress)
    assert not result.summary["imu_yaw"]


@pytest.mark.parametrize("name", ["submaps.resolution", "backend.map_resolution"])
def test_a_cell_size_whose_grid_cannot_fit_in_memory_is_refused_in_one_line(tmp_path, name):
    s = room_session(tmp_path)
    result = CliRunner().invoke(main, ["poses", str(s.path), "--set", f"poses.{name}=1e-9"])
    assert result.exit_code == 2 and result.output.startswith("error: ") and result.output.count("\n") == 1, result.output
    assert f"poses.{name}" in result.output and "memory" in result.output and "available" in result.output


def test_the_memory_bound_follows_the_data_and_the_cell_size(tmp_path):
    s = room_session(tmp_path)
    scans = s.read_scans()
    params = GridSlam.Params()
    area = largest_scan_area(scans, params.min_range, params.max_range)
    assert 20 < area <= 24  # the 6 x 4 m room, less what the 180 beams cut off its corners
    assert grid_bytes(area, params.submaps.resolution / 10) == pytest.approx(100 * grid_bytes(area, params.submaps.resolution))
    assert grid_bytes(area, params.submaps.resolution) < 1 << 20  # a room at 5 cm needs little
    assert largest_scan_area(scans, params.min_range, 1.0) < area  # readings beyond max_range are not mapped
    GridSlam().run(s, make_params(GridSlam, {"submaps.resolution": "0.02"}, "--set poses"), no_progress)  # fits: no refusal


def test_a_refused_run_names_what_it_needs(tmp_path):
    s = room_session(tmp_path)
    with pytest.raises(H4loError, match=r"--set poses.submaps.resolution=1e-09: .*needs at least .* memory"):
        GridSlam().run(s, make_params(GridSlam, {"submaps.resolution": "1e-9"}, "--set poses"), no_progress)
