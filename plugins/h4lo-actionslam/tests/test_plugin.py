import json
import shutil

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.params import make_params
from h4lo.plugins import load_plugin
from h4lo.session import Session
from h4lo.tables import format_csv_table
from h4lo.testing import check_poses_plugin
from h4lo_actionslam.plugin import ActionSlam, Zupt


def test_both_plugins_load_through_their_entry_points():
    assert isinstance(load_plugin("poses", "actionslam"), ActionSlam)
    assert isinstance(load_plugin("poses", "zupt"), Zupt)


@pytest.mark.parametrize("plugin", [Zupt(), ActionSlam()])
def test_contract_on_a_real_hallway_walk(plugin, hallway_session, tmp_path):
    result = check_poses_plugin(plugin, hallway_session, tmp_path)
    assert {"trajectory.tum", "zupt.tum", "steps.csv"} <= set(result.files)
    header = result.files["steps.csv"].splitlines()[0]
    assert header == "t,x,y,z,yaw,floor,action"
    assert result.summary["steps"] >= 24  # 25 strides in this walk
    if plugin.name == "actionslam":
        assert json.loads(result.files["landmarks.json"]) == {"landmarks": []}  # no action in this walk
        assert result.summary["actions"] == {"still": 0, "sit": 0, "stair_low": 0, "stair_high": 0}


def test_zupt_stride_positions_follow_the_ground_truth(hallway_session, tmp_path):
    from h4lo.geometry import read_tum

    result = Zupt().run(hallway_session, Zupt.Params(), lambda d, t: None)
    (tmp_path / "z.tum").write_text(result.files["trajectory.tum"])
    est, gt = read_tum(tmp_path / "z.tum"), hallway_session.read_trajectory("ground_truth")
    # the stride ends (ground truth times) against the step nearest in time
    idx = np.argmin(np.abs(est.t[None, :] - gt.t[:, None]), axis=1)
    p, g = est.xy[idx] - est.xy[idx[0]], gt.xy - gt.xy[0]
    a = np.angle(np.mean(np.exp(1j * (np.arctan2(g[1:4, 1], g[1:4, 0]) - np.arctan2(p[1:4, 1], p[1:4, 0])))))
    rot = p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    err = np.linalg.norm(rot - g, axis=1)
    distance = np.linalg.norm(np.diff(g, axis=0), axis=1).sum()
    assert err.mean() < 1.5 and err[-1] < 0.05 * distance


def _copy_with_imu(session, tmp_path, change):
    dst = tmp_path / "copy"
    shutil.copytree(session.path, dst)
    s = Session.open(dst)
    table = dict(s.read_table("foot_imu"))
    change(table)
    (dst / "streams" / "foot_imu.csv").write_text(format_csv_table(table))
    return s


def test_a_gap_in_the_imu_stream_is_an_error(hallway_session, tmp_path):
    def cut(table):
        keep = np.ones(len(table["t"]), bool)
        keep[2000:2100] = False  # half a second missing
        for k in table:
            table[k] = table[k][keep]
    s = _copy_with_imu(hallway_session, tmp_path, cut)
    with pytest.raises(H4loError, match=r"gap of 0\.50\d s"):
        Zupt().run(s, Zupt.Params(), lambda d, t: None)


def test_a_stream_in_deg_s_is_reported_not_integrated(hallway_session, tmp_path):
    def to_deg(table):
        for k in ("gx", "gy", "gz"):
            table[k] = np.degrees(table[k])
    s = _copy_with_imu(hallway_session, tmp_path, to_deg)
    with pytest.raises(H4loError, match="look like deg/s"):
        ActionSlam().run(s, ActionSlam.Params(), lambda d, t: None)


def test_a_stream_in_g_is_reported(hallway_session, tmp_path):
    def to_g(table):
        for k in ("ax", "ay", "az"):
            table[k] = table[k] / 9.8
    s = _copy_with_imu(hallway_session, tmp_path, to_g)
    with pytest.raises(H4loError, match="look like g"):
        Zupt().run(s, Zupt.Params(), lambda d, t: None)


def test_missing_columns_are_named(hallway_session, tmp_path):
    s = _copy_with_imu(hallway_session, tmp_path, lambda table: table.pop("gz"))
    with pytest.raises(H4loError, match="missing column"):
        Zupt().run(s, Zupt.Params(), lambda d, t: None)


def test_parameters_are_validated():
    plugin = ActionSlam()
    params = make_params(plugin, {"filter.particles": "500", "filter.output": "mean", "ins.hde.directions": "0"},
                         "--set poses")
    assert params.filter.particles == 500 and params.ins.hde.directions == 0
    for bad in ({"filter.output": "median"}, {"detector.statistic": "amvd"}, {"filter.min_particles": "0"},
                {"filter.kld_epsilon": "1.5"}, {"actions.stair_var_m2": "-1"}, {"filter.min_particles": "2000"}):
        with pytest.raises(H4loError, match="expected"):
            make_params(plugin, bad, "--set poses")
    with pytest.raises(H4loError, match="did you mean filter.particles"):  # the flat names of before
        make_params(plugin, {"particles": "500"}, "--set poses")


def test_output_frame_parameters_place_the_start(hallway_session):
    result = Zupt().run(hallway_session, Zupt.Params(x0=5.0, y0=-2.0, yaw0_deg=90.0), lambda d, t: None)
    first = result.files["trajectory.tum"].splitlines()[1].split()
    assert float(first[1]) == pytest.approx(5.0) and float(first[2]) == pytest.approx(-2.0)


def test_xio_closed_loop_ends_where_it_began(datasets_dir, tmp_path):
    from h4lo_actionslam.importer import FootImuImporter

    src = datasets_dir / "foot-imu" / "xio" / "short_walk.csv"
    session = FootImuImporter().import_session(src, tmp_path / "s", FootImuImporter.Params())
    result = Zupt().run(session, Zupt.Params(), lambda d, t: None)
    assert result.summary["repeated_samples_dropped"] > 0
    rows = [line.split(",") for line in result.files["steps.csv"].splitlines()[1:]]
    xy = np.array([[float(r[1]), float(r[2])] for r in rows])
    assert result.summary["distance_m"] > 15
    assert np.linalg.norm(xy[-1] - xy[0]) < 0.01 * result.summary["distance_m"]


def test_a_recording_that_starts_mid_walk_starts_at_its_first_stance(hallway_session, tmp_path):
    full = Zupt().run(hallway_session, Zupt.Params(), lambda d, t: None)

    def drop_start(table):
        keep = table["t"] > table["t"][0] + 2.3  # cut into the first stride, the foot is moving
        for k in table:
            table[k] = table[k][keep]
    s = _copy_with_imu(hallway_session, tmp_path, drop_start)
    cut = Zupt().run(s, Zupt.Params(), lambda d, t: None)
    length = lambda r: float(r.summary["distance_m"])  # noqa: E731
    assert abs(length(cut) - length(full)) < 2.0  # loses about one stride, nothing worse
