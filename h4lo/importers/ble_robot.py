"""Importer ``ble-robot``: one run of the BLE-RSS robot dataset (Kolakowski, Sensors 21, 6270,
2021; CC BY 4.0) as a session.

``h4lo import ble-robot DATASET_DIR --run calib1 --out DIR`` writes:

- ``rss`` from the raw anchor reports (``*_ble.txt``): every BLE packet of both receivers, ``t``
  = the report's epoch time in seconds, ``ap`` = the anchor's layout id (1-6, as in
  ``anchors.csv``), ``tag``, ``rx`` (receiver 1 or 2), ``seq`` (the packet's BLE timestamp), ``packet`` (its
  index in the anchor's report; one report can carry several packets with equal ``seq``) and
  ``rssi`` (dBm; 0 = "not heard" is dropped and counted);
- ``odometry`` (``motion = "commanded"``) from the robot's motion commands, integrated at 0.31 m/s and 1.25 rad/s per
  0.15 motor setting (fitted to the authors' poses of calib1 and calib2, the runs without scans,
  by the turn and the distance over every 2 s; the median speeds during the commands, 0.285 m/s
  and 0.96 rad/s, under-count the turns by a fifth);
- ``lidar`` from ``*_scan.txt`` where present (calib3, calib4; angles counter-clockwise, one
  revolution per record, stamped at its end: ``t`` = the stamp, ``point_dt`` <= 0 along the turn;
  points repeating a neighbour's angle and the bursts of records whose points all lie at one angle
  are dropped and counted in the notes), device ``sweep`` with ``mount`` = :data:`LIDAR_MOUNT`
  (3.8 cm ahead of the point the robot turns about: a turn on the spot moves it);
- the authors' LiDAR SLAM poses as the poses stage (``derived/poses/trajectory.tum``) and the
  tag's trajectory as ``ground_truth``, both in the layout frame
  ``p = R(179°)·p_slam + (0.4608, 6.3429)``; the tag sits at (-0.14, 0.01) m in the robot frame
  (the ``ble-tag`` device's ``lever_arm``);
- ``layout`` (the wall polygon), the anchors as access points, ``[frame] reference = layout``.

Timestamps stay on the dataset's epoch clock. ``test_walk`` / ``test_robot`` runs have RSS only
(and ``raw/path_reference.csv``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.files import atomic_write
from h4lo.geometry import Trajectory
from h4lo import provenance
from h4lo.importers.base import SessionImporter
from h4lo.params import Params, param
from h4lo.session import Scans, Session

ANCHOR_IDS = {"3": "1", "4": "2", "5": "3", "8": "4", "10": "5", "11": "6"}
LAYOUT_YAW = np.deg2rad(179.0)
LAYOUT_T = np.array([0.4608, 6.3429])
TAG_LEVER = (-0.14, 0.01)
SPEED_PER_SETTING = 0.31 / 0.15      # m/s per motor setting unit (fitted on calib1 + calib2)
TURN_PER_SETTING = 1.25 / 0.15       # rad/s per motor setting unit (fitted on calib1 + calib2)
LIDAR_MOUNT = (0.038, 0.0, 0.0)      # the Sweep on the robot (m, m, rad), fitted on calib1 + calib2 (see lidar_mount)


@dataclass
class BleRobotParams(Params):
    """Parameters of the ``ble-robot`` importer."""

    run: str = param("calib1", "the run to import: calib1..calib4, test_walk or test_robot")

    def check(self) -> None:
        if not re.fullmatch(r"calib[1-9]|test_walk|test_robot", self.run):
            raise ValueError(f"expected run = calib1..calib4, test_walk or test_robot, got {self.run!r}")


def run_files(source: Path, run: str) -> dict[str, Path]:
    """The dataset files of a run (``ble`` always; ``motion``, ``scan``, ``df`` when present)."""
    folder = source / ("calibration" if run.startswith("calib") else "tests")
    files = {kind: folder / f"{run}_{kind}.{'csv' if kind == 'df' else 'txt'}"
             for kind in ("ble", "motion", "scan", "df")}
    if not files["ble"].is_file():
        raise H4loError(f"{files['ble']}: no such file; is {source} the ble-rss-robot dataset with run {run!r}?")
    return {k: p for k, p in files.items() if p.is_file()}


def parse_ble(path: Path) -> tuple[dict, dict]:
    """RSS rows of a raw anchor file, read up to the first damaged line.

    Returns the columns ``t t_report ap tag rx seq packet rssi`` (``t`` = the packet's reception
    time, see :func:`packet_times`; sorted by it) and counts (``packets``, ``not_heard``,
    ``damaged_line``: 1-based line number or 0, ``anchor_drift_ppm``)."""
    t, ap, tag, rx, seq, packet, rssi = [], [], [], [], [], [], []
    not_heard, damaged = 0, 0
    with open(path, "rb") as fh:
        for number, raw in enumerate(fh, start=1):
            parts = raw.split()
            if not parts:
                continue
            try:
                if len(parts) < 7 or not raw.endswith(b"\n"):
                    raise ValueError("short line")
                n_ble, n_uwb = int(parts[5]), int(parts[6])
                if len(parts) != 7 + 8 * n_ble + 4 * n_uwb:
                    raise ValueError("field count")
                anchor = ANCHOR_IDS.get(parts[1].decode())
                if anchor is None:
                    raise ValueError(f"unknown anchor {parts[1]!r}")
                when = int(parts[0]) / 1000.0
                blocks = np.array(parts[7:7 + 8 * n_ble], dtype=np.int64).reshape(n_ble, 8)
            except (ValueError, UnicodeDecodeError):
                damaged = number
                break
            heard = blocks[:, 3] != 0
            not_heard += int(np.sum(~heard))
            b = blocks[heard]
            t.extend([when] * len(b))
            ap.extend([anchor] * len(b))
            rx.extend(b[:, 0].tolist())
            tag.extend(b[:, 1].tolist())
            seq.extend(b[:, 2].tolist())
            packet.extend(np.flatnonzero(heard).tolist())
            rssi.extend(b[:, 3].tolist())
    t_report = np.asarray(t, float)
    ap_arr = np.asarray(ap, str)
    seq_arr = np.asarray(seq, np.int64)
    t_packet = t_report.copy()
    drifts = {}
    for a in np.unique(ap_arr):
        sel = ap_arr == a
        t_packet[sel], drifts[str(a)] = packet_times(t_report[sel], seq_arr[sel])
    order = np.lexsort((np.arange(len(t_packet)), t_packet))
    cols = {"t": np.round(t_packet[order], 4), "t_report": t_report[order], "ap": ap_arr[order],
            "tag": np.asarray(tag, np.int64).astype(str)[order], "rx": np.asarray(rx, np.int64).astype(str)[order],
            "seq": seq_arr[order], "packet": np.asarray(packet, np.int64)[order], "rssi": np.asarray(rssi, float)[order]}
    return cols, {"packets": int(len(order)), "not_heard": not_heard, "damaged_line": damaged,
                  "anchor_drift_ppm": {k: round(v, 1) for k, v in drifts.items()}}


def packet_times(t_report: np.ndarray, seq: np.ndarray) -> tuple[np.ndarray, float]:
    """Reception time of each packet of ONE anchor, from its report time and BLE timestamp.

    ``seq`` is the anchor's millisecond clock at reception, 16 bits, byte-swapped in the file.
    ``report - clock`` (mod 2^16) is the anchor's clock offset plus the packet's wait for the
    next report (0 to about 1 s). The offset (and a drift, by a least-squares line over time) is
    removed; the wait's lower envelope (0.5th percentile) is taken as zero. Returns the packet
    times (s) and the drift in ppm."""
    if len(t_report) < 10:
        return np.asarray(t_report, float), 0.0
    clock = ((seq & 0xFF) << 8) | (seq >> 8)
    m = (np.round(t_report * 1000).astype(np.int64) - clock) % 65536
    c = np.median(m)
    rel = ((m - c + 32768) % 65536) - 32768
    dt = t_report - t_report[0]
    slope, intercept = np.polyfit(dt, rel, 1)
    wait = rel - (slope * dt + intercept)
    wait = np.clip(wait - np.percentile(wait, 0.5), 0.0, None)
    return t_report - wait / 1000.0, float(slope * 1000.0)


def parse_motion(path: Path) -> Trajectory:
    """Integrate the motion commands (``epoch,command,setting``) into an odometry trajectory
    (one pose per command, in the robot's starting frame)."""
    t, cmd, setting = read_commands(path)
    v = np.select([cmd == "forward", cmd == "reverse"], [1.0, -1.0], 0.0) * setting * SPEED_PER_SETTING
    w = np.select([cmd == "left", cmd == "right"], [1.0, -1.0], 0.0) * setting * TURN_PER_SETTING
    dt = np.diff(t, append=t[-1]) if len(t) else np.zeros(0)
    yaw = np.r_[0.0, np.cumsum(w * dt)[:-1]] if len(t) else np.zeros(0)
    # Forward motion happens with constant heading (turns are on the spot), so position is exact.
    x = np.r_[0.0, np.cumsum(v * dt * np.cos(yaw))[:-1]] if len(t) else np.zeros(0)
    y = np.r_[0.0, np.cumsum(v * dt * np.sin(yaw))[:-1]] if len(t) else np.zeros(0)
    keep = np.r_[True, np.diff(t) > 0] if len(t) else np.zeros(0, bool)
    return Trajectory(t[keep], np.column_stack([x, y, np.angle(np.exp(1j * yaw))])[keep])


def read_commands(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The motion commands of a ``*_motion.txt`` file: times (s), commands, settings."""
    t, cmd, setting = [], [], []
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        parts = line.strip().split(",")
        if not line.strip():
            continue
        if len(parts) != 3 or parts[1] not in ("forward", "reverse", "left", "right", "stop"):
            raise H4loError(f"{path}:{number}: expected epoch,forward|reverse|left|right|stop,setting")
        try:
            t.append(float(parts[0]))
            setting.append(float(parts[2]))
        except ValueError:
            raise H4loError(f"{path}:{number}: expected numbers for time and setting") from None
        cmd.append(parts[1])
    return np.asarray(t), np.asarray(cmd), np.asarray(setting)


def lidar_mount(runs: list[tuple[Trajectory, Path]], settle: float = 0.7, min_turn: float = np.radians(15.0)
                ) -> np.ndarray:
    """The LiDAR's position (m, robot frame) from the authors' LiDAR poses and the motion commands
    of ``runs`` ((poses, ``*_motion.txt``) pairs) over the robot's turns on the spot (from a
    ``left``/``right`` command to ``settle`` s after the ``stop`` that follows it, or the next
    command if sooner, turning at least ``min_turn``): a turn from heading h0 to h1 about the
    robot's centre moves a LiDAR mounted at m by (R(h1) - R(h0)) m; least squares over every
    turn. calib1 + calib2 (169 turns): (0.0376, 0.0037) ± 0.0034 m, hence :data:`LIDAR_MOUNT`."""
    rows, rhs = [], []
    for poses, motion in runs:
        t, cmd, _ = read_commands(motion)
        turn = np.flatnonzero(np.isin(cmd[:-1], ("left", "right")) & (cmd[1:] == "stop"))
        start = t[turn]
        end = np.minimum(t[turn + 1] + settle, np.append(t, np.inf)[turn + 2])
        inside = (start >= poses.t[0]) & (end <= poses.t[-1])
        start, end = start[inside], end[inside]
        heading = np.unwrap(poses.poses[:, 2])
        h0, h1 = np.interp(start, poses.t, heading), np.interp(end, poses.t, heading)
        big = np.abs(h1 - h0) >= min_turn
        dc, ds = (np.cos(h1) - np.cos(h0))[big], (np.sin(h1) - np.sin(h0))[big]
        rows.append(np.stack([np.column_stack([dc, -ds]), np.column_stack([ds, dc])], axis=1).reshape(-1, 2))
        moved = [np.interp(end, poses.t, poses.poses[:, k]) - np.interp(start, poses.t, poses.poses[:, k])
                 for k in (0, 1)]
        rhs.append(np.column_stack(moved)[big].reshape(-1))
    if not sum(len(r) for r in rows):
        raise H4loError("no turn on the spot within the poses' time span")
    return np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]


def parse_scans(path: Path) -> tuple[Scans, int, int]:
    """Scans of a ``*_scan.txt`` file: an epoch line, then numpy-printed angles (milli-degrees)
    and distances (cm). Read up to the first incomplete scan; points that repeat a neighbour's
    angle and then records that are not a revolution are dropped (see :func:`_revolutions`).
    Returns the scans, the number of records dropped and the number of points dropped."""
    text = Path(path).read_text()
    stamps, arrays = [], []
    for body, number in re.findall(r"\[([^\]]*)\]|(\d+\.\d+)", text):
        if body:
            arrays.append(np.array(body.split(), dtype=float))
        else:
            stamps.append(float(number))
    n = min(len(stamps), len(arrays) // 2)
    ang = [arrays[2 * i] for i in range(n)]
    dist = [arrays[2 * i + 1] for i in range(n)]
    n = next((i for i in range(n) if len(ang[i]) != len(dist[i])), n)
    single = [_single_angles(a) for a in ang[:n]]
    repeated = sum(int((~m).sum()) for m in single)
    ang, dist = [a[m] for a, m in zip(ang, single)], [d[m] for d, m in zip(dist, single)]
    keep = _revolutions(ang)
    stamps, ang, dist = [stamps[i] for i in keep], [ang[i] for i in keep], [dist[i] for i in keep]
    dropped, n = n - len(keep), len(keep)
    counts = np.array([len(a) for a in ang], np.int64)
    offsets = np.r_[0, np.cumsum(counts)]
    angle = np.deg2rad(np.concatenate(ang) / 1000.0) if n else np.zeros(0)
    rng = np.concatenate(dist) / 100.0 if n else np.zeros(0)
    stamp = np.asarray(stamps, float)
    if np.any(np.argsort(stamp, kind="stable") != np.arange(n)):
        raise H4loError(f"{path}: scan timestamps are not in order")
    period = float(np.median(np.diff(stamp))) if n > 1 else 0.0
    return Scans(stamp, offsets, angle, rng, np.zeros(len(rng), np.uint8),
                 point_dt=_sweep_point_dt(period, offsets, angle)), dropped, repeated


def _single_angles(angles: np.ndarray) -> np.ndarray:
    """Mask of the points whose angle differs from both neighbours'. A revolving head never
    measures twice at one angle; the Sweep's file holds runs of up to 90 points at exactly 0 or
    360 deg beside (and as whole records in) the bursts below (calib3 record 411: 86 of its 508
    points), which, matched as a line, turned the pose 28 deg too far."""
    same = np.diff(angles) == 0
    return ~(np.r_[same, False] | np.r_[False, same])


def _revolutions(angles: list[np.ndarray]) -> list[int]:
    """Indices of the records whose angles turn through at least half a revolution (milli-degrees
    as in the file). The Sweep's file holds bursts of about 7 records, 0.01-0.1 s apart, whose
    points all lie at one or two angles (calib3: 13 bursts, 91 records; calib4: 9, 64): matched,
    such a line of points jumps the pose by up to 20 deg and 0.5 m and back, and the constant-velocity
    guess of the next scans follows it. The first record may start mid-turn and is kept."""
    return [i for i, a in enumerate(angles) if len(a) and np.mod(a - a[0], 360_000.0).max() >= 180_000.0]


def _sweep_point_dt(period: float, offsets: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """When each point was measured relative to its record's stamp (s, <= 0). A record holds one
    revolution (calib3: 619 of 621 records run up counter-clockwise from their first angle without
    wrapping, 359° in the median) and is stamped when it ends, the time the authors' poses use:
    a point was measured (360° - the angle turned since the first point) / 360° of the median
    record interval (0.515 s) before it. Motion-compensated that way, grid's ATE against the
    authors' poses is 0.51 / 0.61 m (calib3 / calib4); taking the stamp as the revolution's start
    gives 1.74 / 0.47 m, the stamp minus one interval as the start 0.75 / 1.26 m."""
    if len(angle) == 0 or period <= 0:
        return np.zeros(len(angle), np.float32)
    first = np.repeat(angle[offsets[:-1]], np.diff(offsets))
    turned = np.mod(angle - first, 2 * np.pi)
    return ((turned / (2 * np.pi) - 1.0) * period).astype(np.float32)


def parse_authors_poses(path: Path) -> Trajectory:
    """The authors' LiDAR SLAM poses (``ts`` ns, ``x``, ``y``, ``heading``) in the layout frame."""
    from h4lo.tables import read_csv_table

    df = read_csv_table(path, required=("ts", "x", "y", "heading"))
    t = df["ts"] / 1e9
    c, s = np.cos(LAYOUT_YAW), np.sin(LAYOUT_YAW)
    x = c * df["x"] - s * df["y"] + LAYOUT_T[0]
    y = s * df["x"] + c * df["y"] + LAYOUT_T[1]
    keep = np.r_[True, np.diff(t) > 0]
    return Trajectory(t[keep], np.column_stack([x, y, np.angle(np.exp(1j * (df["heading"] + LAYOUT_YAW)))])[keep],
                      np.zeros(int(keep.sum())))


class BleRobotImporter(SessionImporter, name="ble-robot", source_kind="folder", source_name="ble-rss-robot dataset"):
    """Import one run of the BLE-RSS robot dataset (../shared/datasets/ble-rss-robot)."""

    Params = BleRobotParams

    def write(self, source: Path, out: Path, params: BleRobotParams) -> Session:
        """The session ``out`` from run ``params.run`` of the dataset at ``source``."""
        from h4lo.lever_arm import apply_lever_arm
        from h4lo.stage import StageResult
        from h4lo.tables import format_csv_table, read_csv_table

        files = run_files(source, params.run)
        anchors = read_csv_table(source / "anchors.csv", required=("id", "x", "y", "z"))
        rss, counts = parse_ble(files["ble"])
        if counts["packets"] == 0:
            raise H4loError(f"{files['ble']}: no BLE packets with an RSS value")
        notes = (f"BLE-RSS robot dataset (Kolakowski, Sensors 21, 6270, 2021; CC BY 4.0), run {params.run}; "
                 f"{counts['packets']} packets, {counts['not_heard']} 'not heard' entries dropped")
        if counts["damaged_line"]:
            notes += f"; {files['ble'].name} read up to its damaged line {counts['damaged_line']}"
        scans, dropped, repeated = parse_scans(files["scan"]) if "scan" in files else (None, 0, 0)
        if dropped or repeated:
            notes += (f"; {repeated} scan points repeating a neighbour's angle and {dropped} scan records "
                      "that are not a revolution dropped")
        devices = [{"id": "anchors", "type": "ble-gateway", "model": "6 anchors x 2 receivers"},
                   {"id": "tag", "type": "ble-tag", "lever_arm": list(TAG_LEVER)},
                   {"id": "robot", "type": "robot", "model": "wheeled robot with Scanse Sweep LiDAR"}]
        if scans is not None:
            devices.append({"id": "sweep", "type": "lidar", "model": "Scanse Sweep", "mount": list(LIDAR_MOUNT)})
        session = Session.create(out, f"ble-robot-{params.run}", notes=notes, clock="epoch", devices=devices)
        extra = [source / "anchors.csv", source / "layout.csv", source / "LICENSE.md"]
        if not params.run.startswith("calib"):
            extra.append(source / "tests" / "path_reference.csv")
        for p in list(files.values()) + [p for p in extra if p.is_file()]:
            session.keep_raw(p)
        aps = {str(int(i)): {"x": float(x), "y": float(y), "z": float(z), "floor": 0}
               for i, x, y, z in zip(anchors["id"], anchors["x"], anchors["y"], anchors["z"])}
        session.update_manifest(access_points=aps,
                                frame={"x": 0.0, "y": 0.0, "yaw_deg": 0.0, "reference": "ble-rss-robot layout",
                                       "method": "dataset layout frame"})
        session.write_table("rss", rss, device="anchors", rate_hz=3.0, clock="session",
                            raw=[f"raw/{files['ble'].name}"], decoder="ble-robot", units="dBm")
        layout = read_csv_table(source / "layout.csv", required=("x", "y"))
        atomic_write(session.resolve("streams/layout.csv"), format_csv_table({"x": layout["x"], "y": layout["y"]}))
        if "motion" in files:
            session.write_trajectory("odometry", parse_motion(files["motion"]), device="robot", motion="commanded",
                                     clock="session", raw=[f"raw/{files['motion'].name}"], decoder="ble-robot")
        if scans is not None:
            session.write_scans("lidar", scans, device="sweep", rate_hz=2.0,
                                clock="session", raw=[f"raw/{files['scan'].name}"], decoder="ble-robot")
        if "df" in files and params.run.startswith("calib"):
            traj = parse_authors_poses(files["df"])
            tag_xy = apply_lever_arm(traj.poses, TAG_LEVER)
            gt = Trajectory(traj.t, np.column_stack([tag_xy, traj.poses[:, 2]]), np.zeros(len(traj)))
            session.write_trajectory("ground_truth", gt, reference=True, clock="session",
                                     raw=[f"raw/{files['df'].name}"], decoder="ble-robot")
            from h4lo.geometry import format_tum
            session.write_derived("poses", StageResult(files={"trajectory.tum": format_tum(traj)},
                                                       summary={"poses": len(traj), "source": "authors' LiDAR SLAM"}),
                                  provenance.imported(self.name, params, dataset="ble-rss-robot", file=files["df"].name,
                                                      transform="p = R(179 deg) p_slam + (0.4608, 6.3429)"))
        return session
