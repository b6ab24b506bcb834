"""The building frame: known transform, control points, occupancy-map matching."""
import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.errors import H4loError
from h4lo.frame import fit_points, match_maps, read_map_points, require_one_frame
from h4lo.session import Session


def rotate(pts, pose):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return pts @ np.array([[c, -s], [s, c]]).T + pose[:2]


def wall_points(ble_dataset, step=0.05):
    """Points every ``step`` m along the dataset's wall polygon (an L-shaped flat with rooms)."""
    xy = np.loadtxt(ble_dataset / "layout.csv", delimiter=",", skiprows=1)
    out = []
    for a, b in zip(xy[:-1], xy[1:]):
        n = max(2, int(np.linalg.norm(b - a) / step))
        out.append(a + np.linspace(0, 1, n, endpoint=False)[:, None] * (b - a))
    return np.concatenate(out)


def test_control_points_recover_a_rigid_transform():
    rng = np.random.default_rng(2)
    src = rng.uniform(0, 10, (5, 2))
    pose = np.array([3.0, -1.5, np.deg2rad(33.0)])
    est, rms = fit_points(src, rotate(src, pose) + rng.normal(0, 0.01, (5, 2)))
    np.testing.assert_allclose(est, pose, atol=0.03)
    assert rms < 0.03
    with pytest.raises(H4loError, match="two distinct points"):
        fit_points(src[:1], src[:1])


def test_map_matching_recovers_rotation_and_translation(ble_dataset):
    ref = wall_points(ble_dataset)
    pose = np.array([1.2, -0.7, np.deg2rad(-63.0)])
    # The session saw the same walls in its own frame: p_session = pose^-1 (p_ref).
    c, s = np.cos(-pose[2]), np.sin(-pose[2])
    pts = (ref - pose[:2]) @ np.array([[c, -s], [s, c]]).T
    m = match_maps(pts[::2], ref, res=0.05)
    np.testing.assert_allclose(m.pose[:2], pose[:2], atol=0.08)
    assert abs(np.rad2deg(m.pose[2] - pose[2])) < 0.5 and m.score > 1.5 * m.runner_up


def test_frame_command_transform_points_and_map(imported, tmp_path, ble_dataset):
    import shutil
    shutil.copytree(imported("calib4"), tmp_path / "a")
    cli = CliRunner()
    out = cli.invoke(main, ["frame", str(tmp_path / "a"), "--transform", "1,2,90", "--reference", "house"])
    assert out.exit_code == 0, out.output
    f = Session.open(tmp_path / "a").manifest["frame"]
    assert (f["x"], f["y"], f["yaw_deg"], f["reference"]) == (1.0, 2.0, 90.0, "house")
    (tmp_path / "cp.csv").write_text("x,y,bx,by\n0,0,1,2\n1,0,1,3\n")
    out = cli.invoke(main, ["frame", str(tmp_path / "a"), "--points", str(tmp_path / "cp.csv"), "--json"])
    assert out.exit_code == 0 and '"yaw_deg": 90.0' in out.output, out.output
    out = cli.invoke(main, ["frame", str(tmp_path / "a"), "--transform", "1,2"])
    assert out.exit_code == 2 and "expected x,y,deg" in out.output
    out = cli.invoke(main, ["frame", str(tmp_path / "a"), "--to", str(tmp_path / "a")])
    assert out.exit_code == 2 and "no occupancy map" in out.output
    with pytest.raises(H4loError, match="no occupancy map"):
        read_map_points(tmp_path / "nothing")


def write_map(folder, pts, res=0.05):
    """A ROS map_server map (P5 PGM + YAML) with ``pts`` occupied."""
    folder.mkdir(parents=True, exist_ok=True)
    origin = pts.min(axis=0) - 1.0
    w, h = (np.ceil((pts.max(axis=0) + 1.0 - origin) / res)).astype(int)
    img = np.full((h, w), 254, np.uint8)
    ij = np.floor((pts - origin) / res).astype(int)
    img[h - 1 - ij[:, 1], ij[:, 0]] = 0
    (folder / "map.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + img.tobytes())
    (folder / "map.yaml").write_text(f"image: map.pgm\nresolution: {res}\norigin: [{origin[0]}, {origin[1]}, 0.0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")


def test_frame_to_reference_session_by_map_matching(ble_dataset, tmp_path):
    ref_pts = wall_points(ble_dataset)
    pose = np.array([-2.0, 0.5, np.deg2rad(120.0)])
    c, s = np.cos(-pose[2]), np.sin(-pose[2])
    pts = (ref_pts - pose[:2]) @ np.array([[c, -s], [s, c]]).T
    ref = Session.create(tmp_path / "ref", "ref")
    ref.update_manifest(frame={"x": 10.0, "y": 0.0, "yaw_deg": 0.0, "reference": "house"})
    new = Session.create(tmp_path / "new", "new")
    write_map(ref.derived_dir("poses"), ref_pts)
    write_map(new.derived_dir("poses"), pts)
    np.testing.assert_allclose(read_map_points(ref.derived_dir("poses"))[0].mean(0), ref_pts.mean(0), atol=0.05)
    out = CliRunner().invoke(main, ["frame", str(new.path), "--to", str(ref.path), "--json"])
    assert out.exit_code == 0, out.output
    f = Session.open(new.path).manifest["frame"]
    assert f["reference"] == "house" and f["method"] == "map matching"
    # Composed with the reference's own frame (+10 m in x).
    np.testing.assert_allclose([f["x"], f["y"]], [pose[0] + 10.0, pose[1]], atol=0.1)
    assert abs(f["yaw_deg"] - 120.0) < 0.5


def test_a_frame_found_on_other_poses_is_reported_stale(h4lo_session_with_poses):
    """``h4lo frame`` records which poses it registered; new poses make ``[frame]`` stale, and
    ``h4lo poses`` and ``h4lo check`` say so until the session is registered again."""
    path = str(h4lo_session_with_poses.path)
    cli = CliRunner()
    assert cli.invoke(main, ["frame", path, "--transform", "1,2,30", "--reference", "house"]).exit_code == 0
    assert cli.invoke(main, ["check", path]).exit_code == 0
    same = cli.invoke(main, ["poses", path, "--plugin", "reference"])
    assert same.exit_code == 0 and "h4lo frame" not in same.output  # the same poses again: still fits
    moved = cli.invoke(main, ["poses", path, "--plugin", "reference", "--set", "poses.noise_m=0.2"])
    assert moved.exit_code == 0 and "run 'h4lo frame' again" in moved.output, moved.output
    check = cli.invoke(main, ["check", path])
    assert check.exit_code == 1 and "[frame] was found on other poses" in check.output
    assert cli.invoke(main, ["frame", path, "--transform", "1,2,30", "--reference", "house"]).exit_code == 0
    assert cli.invoke(main, ["check", path]).exit_code == 0


def room_walls(step=0.05):
    """The walls of a 6 m x 4 m room with an inner wall (no symmetry), as points."""
    corners = np.array([[0, 0], [6, 0], [6, 4], [0, 4], [0, 0]], float)
    lines = [np.linspace(a, b, int(np.linalg.norm(b - a) / step)) for a, b in zip(corners, corners[1:])]
    lines.append(np.linspace([2.0, 0.0], [2.0, 2.5], int(2.5 / step)))
    return np.vstack(lines)


def test_sessions_framed_to_a_session_before_it_was_registered_are_named_with_the_fix(tmp_path):
    """B and C framed --to A while A is unregistered keep A's own frame; when A is registered later,
    training them together names B and C and the command that fixes each."""
    pts = room_walls()
    paths = {}
    for name in ("walkA", "walkB", "walkC"):
        session = Session.create(tmp_path / name, name)
        write_map(session.derived_dir("poses"), pts)
        paths[name] = str(session.path)
    cli = CliRunner()
    out = cli.invoke(main, ["frame", paths["walkB"], "--to", paths["walkA"]])
    assert out.exit_code == 0 and "note: " in out.output and "'own:walkA'" in out.output, out.output
    assert cli.invoke(main, ["frame", paths["walkC"], "--to", paths["walkA"]]).exit_code == 0
    out = cli.invoke(main, ["frame", paths["walkA"], "--transform", "1,2,90", "--reference", "Building 7"])
    assert out.exit_code == 0 and "note" not in out.output
    out = cli.invoke(main, ["train", paths["walkA"], paths["walkB"], paths["walkC"], "--out", str(tmp_path / "m")])
    assert out.exit_code == 2 and len(out.output.strip().splitlines()) == 1, out.output
    for name in ("walkB", "walkC"):
        assert (f"{paths[name]} was framed to walkA before walkA was registered to 'Building 7'" in out.output
                and f"run 'h4lo frame {paths[name]} --to {paths['walkA']}'" in out.output), out.output
    unregistered = Session.create(tmp_path / "walkD", "walkD")
    with pytest.raises(H4loError, match=f"{unregistered.path} is not registered: run 'h4lo frame {unregistered.path} --to "):
        require_one_frame([Session.open(paths["walkA"]), unregistered])
