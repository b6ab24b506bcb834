"""Write a simulated walk as a session folder (streams, manifest, ground truth)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.files import atomic_write
from h4lo.session import Session
from h4lo.simulate.simulated import SimulatedWalk, simulate_walk, validate_arguments
from h4lo.tables import format_csv_table

DEVICES = (
    {"id": "rplidar-a1", "type": "lidar", "model": "RPLIDAR A1 (simulated)", "firmware": "sim"},
    {"id": "bno055", "type": "imu", "model": "BNO055 (simulated, IMUPLUS fusion)", "firmware": "sim"},
    {"id": "wearable", "type": "ble-tag+accelerometer", "model": "wrist wearable (simulated)", "firmware": "sim"},
)
FLOOR_NAMES = ("ground", "first")


def simulate_session(out: Path, seed: int = 0, floors: int = 1, minutes: float = 2.0,
                     access_points: int = 8) -> Session:
    """Simulate a walk (see ``simulate_walk``) and write it as a new session at ``out``."""
    validate_arguments(seed, floors, minutes, access_points)
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):  # fail before the work, not after
        raise H4loError(f"{out}: already exists and is not empty; refusing to overwrite it")
    return write_session(out, simulate_walk(seed=seed, floors=floors, minutes=minutes, access_points=access_points))


def write_session(out: Path, sim: SimulatedWalk) -> Session:
    """Write ``sim`` as a new session at ``out`` (refuses a non-empty folder)."""
    b = sim.building
    floors = [{"index": i, "name": FLOOR_NAMES[i], "height": float(h)} for i, h in enumerate(b.floor_heights)]
    session = Session.create(
        Path(out), f"simulated-seed{sim.seed}-{sim.floors}floor", devices=[dict(d) for d in DEVICES],
        floors=floors, clock="simulated",
        notes=f"Synthetic walk from h4lo.simulate (seed {sim.seed}, {sim.minutes:g} min, {sim.floors} floor(s)).",
    )
    session.update_manifest(
        clocks={"wrist": {"offset_s": round(sim.wrist_clock_offset_s, 6), "drift_ppm": 0.0, "known": False}},
        access_points=sim.access_points,
        simulation={
            "seed": sim.seed, "floors": sim.floors, "minutes": sim.minutes,
            "access_points": len(sim.access_points),
            "wrist_clock_offset_s": round(sim.wrist_clock_offset_s, 6),
            "path_loss_p0_dbm": sim.radio.p0, "path_loss_exponent": round(sim.radio.exponent, 4),
            "wall_attenuation_db": sim.radio.wall_db, "floor_attenuation_db": sim.radio.floor_db,
            "body_attenuation_db": sim.radio.body_db, "rss_noise_db": sim.radio.noise_db,
            "walls_file": "streams/walls.csv",
        },
    )
    session.write_scans("lidar", sim.scans, device="rplidar-a1", rate_hz=10.0, clock="session", raw=[])
    session.write_table("imu", sim.imu, device="bno055", rate_hz=100.0, clock="session", raw=[],
                        units={"a": "m/s^2", "g": "rad/s", "q": "wxyz, yaw relative to power-on"})
    session.write_table("rss", sim.rss, device="wearable", rate_hz=5.0, clock="session", raw=[],
                        units={"rssi": "dBm"})
    session.write_table("wrist_acc", sim.wrist_acc, device="wearable", rate_hz=25.0, clock="wrist", raw=[],
                        units={"a": "m/s^2"})
    truth_frame = "simulated building"  # the walk's own frame, not the surveyor's poses' frame
    session.write_trajectory("ground_truth", sim.truth, rate_hz=100.0, clock="session", reference=True,
                             frame=truth_frame)
    session.write_table("actions", sim.actions, clock="session", reference=True, frame=truth_frame)
    atomic_write(session.path / "streams" / "layout.csv", format_csv_table(
        {"x": np.round(b.outline[:, 0], 4), "y": np.round(b.outline[:, 1], 4)}))
    atomic_write(session.path / "streams" / "walls.csv", format_csv_table(walls_table(sim)))
    return session


def walls_table(sim: SimulatedWalk) -> dict[str, np.ndarray]:
    """Every segment of the building: ``x0 y0 x1 y1 floor kind`` (kind: wall, furniture, door)."""
    parts = []
    for f in range(sim.building.n_floors):
        for kind, segs in (("wall", sim.building.walls[f]), ("furniture", sim.building.furniture[f]),
                           ("door", sim.building.doors[f])):
            parts.append((np.asarray(segs).reshape(-1, 4), f, kind))
    segs = np.vstack([p[0] for p in parts])
    return {
        "x0": np.round(segs[:, 0], 4), "y0": np.round(segs[:, 1], 4),
        "x1": np.round(segs[:, 2], 4), "y1": np.round(segs[:, 3], 4),
        "floor": np.concatenate([np.full(len(p[0]), p[1], dtype=np.int64) for p in parts]),
        "kind": np.concatenate([np.full(len(p[0]), p[2]) for p in parts]),
    }
