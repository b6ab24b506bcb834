"""Importer ``foot-imu``: a foot-mounted IMU recording as a session.

``h4lo import foot-imu FILE --out DIR`` reads

- the hallway walks (``SensorConnectData_NN_LLIO.mat``: ``imu_data``, ``timestamps``, ``strideIndex``,
  ``GCP_wcf``) and the PyShoe Vicon trials (``*.mat``: ``imu``, ``ts``, ``gt``, ``zv_*_opt``) of
  ``../shared/datasets/foot-imu`` (MIT), and
- x-io CSV files (``Time (s),Gyroscope X (deg/s),...,Accelerometer X (g),...``),

and writes ``foot_imu`` (``t ax ay az gx gy gz`` in m/s² and rad/s, timestamps exactly as in the
file), the ground truth where the file has it (``ground_truth``, reference), and the file's own
extras (hallway: ``strides`` and the authors' reconstruction ``authors_trajectory``; Vicon: the
tuned zero-velocity flags ``zv_reference``). The units are checked against the data.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.importers.base import SessionImporter
from h4lo.params import param
from h4lo.geometry import Trajectory
from h4lo.session import Session

from .units import ACC_SCALE, GYRO_SCALE, to_si

ZV_DETECTORS = ("shoe", "ared", "amvd", "mbgtd", "vicon")
XIO_UNITS = {"g": "g", "m/s2": "m/s2", "m/s^2": "m/s2", "m/s²": "m/s2", "deg/s": "deg/s",
             "°/s": "deg/s", "rad/s": "rad/s"}


@dataclass
class FootImuParams:
    """Parameters of the ``foot-imu`` importer."""

    acc_unit: str = param("auto", "auto (the file's header, SI for .mat), m/s2 or g; always checked")
    gyro_unit: str = param("auto", "auto, rad/s or deg/s; always checked")

    def __post_init__(self):
        if self.acc_unit not in ("auto", *ACC_SCALE):
            raise ValueError(f"expected acc_unit auto, m/s2 or g, got {self.acc_unit!r}")
        if self.gyro_unit not in ("auto", *GYRO_SCALE):
            raise ValueError(f"expected gyro_unit auto, rad/s or deg/s, got {self.gyro_unit!r}")


@dataclass
class Recording:
    """What a foot-IMU file holds, decoded (IMU in the file's units)."""

    kind: str                      # hallway, vicon or xio
    t: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    acc_unit: str
    gyro_unit: str
    extras: dict
    notes: str = ""


def _headings(xy: np.ndarray) -> np.ndarray:
    """Direction of travel at each point (towards the next point; the last repeats)."""
    d = np.diff(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
    return np.concatenate([yaw, yaw[-1:]]) if len(yaw) else np.zeros(len(xy))


def read_mat(path: Path) -> Recording:
    """Decode a hallway walk or a Vicon trial (.mat)."""
    from scipy.io import loadmat

    try:
        m = loadmat(path)
    except Exception as exc:  # scipy raises many types on damaged files; all mean "not readable"
        reason = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise H4loError(f"{path}: not a readable MATLAB file ({reason})") from None
    fields = sorted(k for k in m if not k.startswith("__"))
    if "imu_data" in m and "timestamps" in m:
        kind, imu, t = "hallway", m["imu_data"], m["timestamps"]
    elif "imu" in m and "ts" in m:
        kind, imu, t = "vicon", m["imu"], m["ts"]
    else:
        raise H4loError(f"{path}: expected fields imu_data + timestamps (hallway walk) or imu + ts "
                        f"(Vicon trial); the file has {', '.join(fields) or 'none'}")
    imu = np.asarray(imu, float)
    t = np.asarray(t, float).ravel()
    if imu.ndim != 2 or imu.shape[1] != 6 or len(imu) != len(t):
        raise H4loError(f"{path}: expected an N x 6 IMU array with N timestamps, got {imu.shape} "
                        f"and {len(t)} timestamps")
    extras: dict = {}
    if kind == "hallway" and "strideIndex" in m and "GCP_wcf" in m:
        idx = np.asarray(m["strideIndex"]).ravel().astype(np.int64)
        gcp = np.asarray(m["GCP_wcf"], float)
        if len(idx) != len(gcp) or idx.min() < 0 or idx.max() >= len(t):
            raise H4loError(f"{path}: strideIndex ({len(idx)}) and GCP_wcf ({len(gcp)}) do not match "
                            f"the {len(t)} samples")
        extras["strides"] = idx
        extras["gcp"] = gcp
        if "traj_wcf" in m and len(m["traj_wcf"]) == len(t):
            extras["authors"] = np.asarray(m["traj_wcf"], float)[idx]
    if kind == "vicon" and "gt" in m:
        gt = np.asarray(m["gt"], float)
        if gt.shape != (len(t), 3):
            raise H4loError(f"{path}: gt has shape {gt.shape}, expected ({len(t)}, 3)")
        extras["gt"] = gt
        extras["zv"] = {d: np.asarray(m[f"zv_{d}_opt"]).ravel().astype(np.int64)
                        for d in ZV_DETECTORS if f"zv_{d}_opt" in m and m[f"zv_{d}_opt"].size == len(t)}
        extras["zv_thresholds"] = {d: float(np.asarray(m[f"G_{d}_opt"]).ravel()[0])
                                   for d in ZV_DETECTORS if f"G_{d}_opt" in m}
    return Recording(kind, t, imu[:, :3], imu[:, 3:], "m/s2", "rad/s", extras)


def read_xio(path: Path) -> Recording:
    """Decode an x-io CSV (time s, gyroscope, accelerometer with units in the header), read up to
    the first damaged line."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise H4loError(f"{path}: cannot read ({exc})") from None
    lines = text.splitlines(keepends=True)
    if not lines:
        raise H4loError(f"{path}: empty file, expected an x-io CSV header")
    header = next(csv.reader([lines[0]]))
    cols: dict[str, int] = {}
    units: dict[str, str] = {}
    for i, name in enumerate(header):
        match = re.fullmatch(r"\s*(Time|Gyroscope|Accelerometer)\s*([XYZ]?)\s*\(([^)]*)\)\s*", name)
        if match:
            sensor, axis, unit = match.groups()
            cols[sensor[0].lower() + axis.lower()] = i
            units[sensor] = unit.strip()
    need = ["t", "gx", "gy", "gz", "ax", "ay", "az"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise H4loError(f"{path}:1: expected an x-io header with Time (s), Gyroscope X/Y/Z and "
                        f"Accelerometer X/Y/Z columns; header is {header}")
    for sensor in ("Gyroscope", "Accelerometer"):
        if units[sensor] not in XIO_UNITS:
            raise H4loError(f"{path}:1: unknown {sensor.lower()} unit {units[sensor]!r}")
    rows, damaged = [], 0
    for number, line in enumerate(lines[1:], start=2):
        parts = line.rstrip("\r\n").split(",")
        try:
            if not line.endswith("\n") or len(parts) != len(header):
                raise ValueError
            rows.append([float(parts[cols[c]]) for c in need])
        except ValueError:
            damaged = number
            break
    if not rows:
        raise H4loError(f"{path}:2: no IMU rows (expected {len(header)} numbers per line)")
    data = np.array(rows)
    notes = f"; read up to the damaged line {damaged}" if damaged else ""
    return Recording("xio", data[:, 0], data[:, 4:7], data[:, 1:4], XIO_UNITS[units["Accelerometer"]],
                     XIO_UNITS[units["Gyroscope"]], {}, notes)


def read_recording(path: Path) -> Recording:
    """Decode any supported foot-IMU file, by its content."""
    path = Path(path)
    if not path.is_file():
        raise H4loError(f"{path}: no such file")
    with path.open("rb") as fh:
        head = fh.read(128)
    if head.startswith(b"MATLAB"):
        return read_mat(path)
    if head.lstrip().startswith(b"Time"):
        return read_xio(path)
    raise H4loError(f"{path}: expected a MATLAB .mat walk/trial or an x-io CSV (header 'Time (s),...')")


class FootImuImporter(SessionImporter, name="foot-imu", source_name="foot-IMU"):
    """Import a foot-mounted IMU file (hallway walk, Vicon trial or x-io CSV)."""

    Params = FootImuParams

    def write(self, source: Path, out: Path, params: FootImuParams) -> Session:
        """The session ``out`` from the foot-IMU file ``source``."""
        rec = read_recording(source)
        acc_unit = rec.acc_unit if params.acc_unit == "auto" else params.acc_unit
        gyro_unit = rec.gyro_unit if params.gyro_unit == "auto" else params.gyro_unit
        acc, gyro = to_si(rec.acc, rec.gyro, acc_unit, gyro_unit, str(source))
        dt = np.diff(rec.t)
        if np.any(dt < 0):
            bad = int(np.argmax(dt < 0)) + 1
            raise H4loError(f"{source}: sample {bad + 1} goes back in time ({rec.t[bad]!r} after {rec.t[bad - 1]!r})")
        rate = float(1.0 / np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
        notes = (f"foot-mounted IMU, {rec.kind} recording {source.name}; {len(rec.t)} samples at "
                 f"{rate:.0f} Hz, converted from {acc_unit} and {gyro_unit}; "
                 f"{int(np.sum(dt == 0))} repeated timestamps kept, {int(np.sum(dt > 0.1))} gaps over 0.1 s"
                 f"{rec.notes}")
        model = "x-io" if rec.kind == "xio" else "MicroStrain 3DM-GX5-25"
        session = Session.create(out, f"foot-imu-{source.stem}", notes=notes, clock="dataset",
                                 devices=[{"id": "foot-imu", "type": "imu", "model": model, "mount": "foot"}])
        entry = dict(clock="session", raw=[session.keep_raw(source)], decoder="foot-imu")
        session.write_table("foot_imu", {"t": rec.t, "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2],
                                         "gx": gyro[:, 0], "gy": gyro[:, 1], "gz": gyro[:, 2]},
                            device="foot-imu", rate_hz=round(rate, 3), units="m/s2, rad/s", **entry)
        ex = rec.extras
        if "gcp" in ex:
            ts = rec.t[ex["strides"]]
            gcp = ex["gcp"]
            session.write_trajectory("ground_truth", Trajectory(ts, np.column_stack([gcp, _headings(gcp)])),
                                     reference=True, note="GCP_wcf: footprint per stride", **entry)
            session.write_table("strides", {"t": ts, "index": ex["strides"], "x": gcp[:, 0], "y": gcp[:, 1]}, **entry)
            if "authors" in ex:
                a = ex["authors"]
                session.write_trajectory("authors_trajectory", Trajectory(ts, np.column_stack([a, _headings(a)])),
                                         note="traj_wcf at the strides: the dataset authors' reconstruction", **entry)
        if "gt" in ex:
            gt = ex["gt"] * np.array([1.0, -1.0, 1.0])
            session.write_trajectory("ground_truth", Trajectory(rec.t, np.column_stack([gt[:, :2], _headings(gt[:, :2])]), gt[:, 2]),
                                     reference=True, note="Vicon gt per sample, y negated (the file's x-y are mirrored)", **entry)
            if ex["zv"]:
                session.write_table("zv_reference", {"t": rec.t, **ex["zv"]},
                                    thresholds=ex["zv_thresholds"], note="zv_*_opt: per-trial tuned detectors", **entry)
        return session
