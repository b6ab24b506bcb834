"""ROS1 and ROS2 bags into sessions through the ``rosbags`` package (no ROS needed).

Imports ``sensor_msgs/LaserScan`` as stream ``lidar``, ``nav_msgs/Odometry`` as ``odometry`` and
``sensor_msgs/Imu`` as ``imu``. Topics are found by message type (the one with most messages) or
given by the parameters. Times are the messages' header stamps (epoch seconds for recorded data),
kept exactly. NaN, infinite and out-of-[range_min, range_max] readings become "no return" (0);
messages whose stamp does not increase are dropped; counts go to the session notes. When
``/tf_static`` places the scans' frame on the odometry's robot frame, the LiDAR device gets
``mount = [x, y, yaw]`` (its pose on the robot; the odometry stays the robot's).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.geometry import Trajectory, compose, quaternion_to_yaw
from h4lo.importers.base import SessionImporter
from h4lo.params import Params, param
from h4lo.session import Scans, Session, nominal_rate

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
IMU_TYPE = "sensor_msgs/msg/Imu"
TF_TYPE = "tf2_msgs/msg/TFMessage"


@dataclass
class RosbagParams(Params):
    """Parameters of the ``rosbag`` importer ("" = choose the topic automatically)."""

    scan_topic: str = param("", "sensor_msgs/LaserScan topic (default: the busiest)")
    odom_topic: str = param("", "nav_msgs/Odometry topic (default: the busiest)")
    imu_topic: str = param("", "sensor_msgs/Imu topic (default: the busiest)")
    no_odometry: bool = param(False, "do not import odometry even when the bag has it")

    def check(self) -> None:
        for name in ("scan_topic", "odom_topic", "imu_topic"):
            value = getattr(self, name)
            if value and not value.startswith("/"):
                raise ValueError(f"expected {name} to be a topic name starting with '/', got {value!r}")


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _choose(connections, msgtype: str, wanted: str, what: str, path: Path):
    """The connections of the wanted topic, or of the busiest topic of ``msgtype``."""
    topics: dict[str, list] = {}
    for c in connections:
        topics.setdefault(c.topic, []).append(c)
    if wanted:
        if wanted not in topics:
            raise H4loError(f"{path}: no topic {wanted} (topics: {', '.join(sorted(topics))})")
        if topics[wanted][0].msgtype != msgtype:
            raise H4loError(f"{path}: topic {wanted} is {topics[wanted][0].msgtype}, expected {msgtype}")
        return topics[wanted]
    typed = {t: cs for t, cs in topics.items() if cs[0].msgtype == msgtype}
    if not typed:
        return None
    return max(typed.values(), key=lambda cs: sum(c.msgcount for c in cs))


class RosbagImporter(SessionImporter, name="rosbag", source_kind="file or folder", source_name="ROS bag"):
    """Import a ROS1 ``.bag`` file or a ROS2 bag folder."""

    Params = RosbagParams

    def write(self, source: Path, out: Path, params: RosbagParams) -> Session:
        """The session ``out`` from the bag ``source``; the bag is copied under ``raw/``."""
        from rosbags.highlevel import AnyReader, AnyReaderError

        try:
            with AnyReader([source]) as reader:
                data = self._read(reader, source, params)
        except H4loError:
            raise
        except AnyReaderError as exc:
            raise H4loError(f"{source}: not a readable ROS bag ({exc})") from None
        except Exception as exc:  # rosbags meets damaged chunks and metadata with many kinds of error
            raise H4loError(f"{source}: not a readable ROS bag ({type(exc).__name__}: {exc})") from None
        scans, odom, imu, counts, mount = data
        notes = f"ROS bag {source.name}: {len(scans)} scans from {counts['scan_topic']}"
        for key, text in (("dropped_scans", "scans with non-increasing stamps dropped"),
                          ("dropped_odom", "odometry messages with non-increasing stamps dropped"),
                          ("no_return", "readings without a valid return")):
            if counts.get(key):
                notes += f"; {counts[key]} {text}"
        laser = {"id": "laser", "type": "lidar", "model": f"ROS {counts['scan_topic']}"}
        if mount is not None:
            laser["mount"] = mount
        session = Session.create(out, source.stem, notes=notes, clock="epoch", devices=[laser])
        raw = [session.keep_raw(source)]
        session.write_scans("lidar", scans, device="laser", rate_hz=nominal_rate(scans.t), clock="session", raw=raw, decoder="rosbag")
        if odom is not None:
            session.write_trajectory("odometry", odom, device="robot", clock="session", raw=raw, decoder="rosbag")
        if imu is not None:
            session.write_table("imu", imu, device="imu", clock="session", raw=raw, decoder="rosbag")
        return session

    def _read(self, reader, source: Path, params: RosbagParams):
        scan_conns = _choose(reader.connections, SCAN_TYPE, params.scan_topic, "scan", source)
        if scan_conns is None:
            topics = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})) or "none"
            raise H4loError(f"{source}: no sensor_msgs/LaserScan topic (topics: {topics})")
        odom_conns = None if params.no_odometry else _choose(reader.connections, ODOM_TYPE, params.odom_topic, "odometry", source)
        imu_conns = _choose(reader.connections, IMU_TYPE, params.imu_topic, "imu", source)
        static = [c for c in reader.connections if c.topic == "/tf_static" and c.msgtype == TF_TYPE]
        frames = {"scan": "", "robot": ""}
        tf: dict[str, tuple[str, tuple[float, float, float]]] = {}
        counts = {"scan_topic": scan_conns[0].topic, "dropped_scans": 0, "dropped_odom": 0, "no_return": 0}
        t, angles, ranges = [], [], []
        odom_t, odom = [], []
        imu_rows = []
        wanted = list(scan_conns) + list(odom_conns or []) + list(imu_conns or []) + static
        for conn, _, rawdata in reader.messages(connections=wanted):
            msg = reader.deserialize(rawdata, conn.msgtype)
            if conn.msgtype == TF_TYPE:
                for tr in msg.transforms:
                    v, q = tr.transform.translation, tr.transform.rotation
                    yaw = float(quaternion_to_yaw(np.array([q.x, q.y, q.z, q.w])))
                    tf[tr.child_frame_id.strip("/")] = (tr.header.frame_id.strip("/"), (v.x, v.y, yaw))
                continue
            stamp = _stamp(msg)
            if conn.msgtype == SCAN_TYPE:
                frames["scan"] = frames["scan"] or msg.header.frame_id.strip("/")
                if t and stamp <= t[-1]:
                    counts["dropped_scans"] += 1
                    continue
                r = np.asarray(msg.ranges, dtype=np.float64)
                a = msg.angle_min + msg.angle_increment * np.arange(len(r))
                bad = ~np.isfinite(r) | (r < msg.range_min) | (r >= msg.range_max) | (r <= 0)
                counts["no_return"] += int(bad.sum())
                t.append(stamp)
                angles.append(a)
                ranges.append(np.where(bad, 0.0, r))
            elif conn.msgtype == ODOM_TYPE:
                frames["robot"] = frames["robot"] or msg.child_frame_id.strip("/")
                if odom_t and stamp <= odom_t[-1]:
                    counts["dropped_odom"] += 1
                    continue
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                odom_t.append(stamp)
                odom.append((p.x, p.y, float(quaternion_to_yaw(np.array([q.x, q.y, q.z, q.w])))))
            else:
                if imu_rows and stamp <= imu_rows[-1][0]:
                    continue
                la, av, q = msg.linear_acceleration, msg.angular_velocity, msg.orientation
                imu_rows.append((stamp, la.x, la.y, la.z, av.x, av.y, av.z, q.w, q.x, q.y, q.z))
        if not t:
            raise H4loError(f"{source}: topic {counts['scan_topic']} has no messages")
        sizes = np.array([len(r) for r in ranges])
        scans = Scans(t=np.array(t), offsets=np.concatenate([[0], np.cumsum(sizes)]),
                      angle=np.concatenate(angles), range=np.concatenate(ranges),
                      quality=np.zeros(int(sizes.sum()), np.uint8))
        traj = Trajectory(np.array(odom_t), np.array(odom, float)) if len(odom) >= 2 else None
        imu = None
        if len(imu_rows) >= 2:
            arr = np.array(imu_rows, float)
            imu = {name: arr[:, k] for k, name in enumerate(("t", "ax", "ay", "az", "gx", "gy", "gz", "qw", "qx", "qy", "qz"))}
        return scans, traj, imu, counts, _mount(tf, frames["scan"], frames["robot"])


def _mount(tf: dict[str, tuple[str, tuple[float, float, float]]], scan_frame: str,
           robot_frame: str) -> list[float] | None:
    """Pose [x, y, yaw] of ``scan_frame`` in ``robot_frame`` along the static transforms, or None
    when they do not connect the two (or there is no odometry)."""
    if not scan_frame or not robot_frame:
        return None
    pose, frame = np.zeros(3), scan_frame
    for _ in range(len(tf) + 1):
        if frame == robot_frame:
            return [round(float(v), 9) for v in pose]
        if frame not in tf:
            return None
        frame, step = tf[frame]
        pose = compose(np.array(step), pose)
    return None
