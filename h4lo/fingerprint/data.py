"""Session side of the fingerprint plugins: labelled observations from the states stage, RSS rows
on the session clock, ground truth in the building frame, access point positions and receiver
channels."""
from __future__ import annotations

import numpy as np

from h4lo.errors import H4loError
from h4lo.fingerprint.model import TAG_HEIGHT, Observations, bin_observations
from h4lo.frame import frame_id, to_building
from h4lo.geometry import interpolate_poses
from h4lo.jsonfiles import read_json
from h4lo.states.files import States
from h4lo.states.files import read_labels as read_labels_file
from h4lo.states.files import read_states as read_states_file


# ----------------------------------------------------------------------------- inputs
def read_states(session) -> States:
    """The session's ``derived/states/states.json`` (at least one state; ``frame`` filled in from
    the session when the document does not say)."""
    path = session.derived_dir("states") / "states.json"
    if not path.is_file():
        raise H4loError(f"{session.path}: no states yet (run 'h4lo run {session.path}' or "
                        f"'h4lo train', which label the RSS first)")
    states = read_states_file(path)
    if len(states) == 0:
        raise H4loError(f"{path}: no states")
    if states.frame is None:
        states.frame = frame_id(session)
    return states


def read_labels(session) -> dict:
    """The session's ``derived/states/labels.csv`` (validated)."""
    path = session.derived_dir("states") / "labels.csv"
    if not path.is_file():
        raise H4loError(f"{session.path}: no labels yet (derived/states/labels.csv)")
    return read_labels_file(path)


def ground_truth_at(session, t: np.ndarray, max_gap: float = 1.0) -> np.ndarray | None:
    """True positions ``(N, 2)`` in the session's building frame (NaN where not covered) from the
    session's ``ground_truth`` stream, or None when it has none.

    The stream's ``frame`` entry says which frame it is in: absent, the session's own (pose) frame;
    equal to the session's frame, as it is; another frame (e.g. a simulator's building), the truth
    is laid onto the session's poses by a least-squares SE(2) fit, as a trajectory evaluation does.
    """
    if not session.has_stream("ground_truth"):
        return None
    from h4lo.geometry import compose, fit_se2

    gt = session.read_trajectory("ground_truth")
    gt_frame = session.streams()["ground_truth"].get("frame")
    if gt_frame is None:
        poses = to_building(session, gt.poses)
    elif gt_frame == frame_id(session):
        poses = gt.poses
    else:
        est = session.poses()
        est_xy = to_building(session, est.poses)[:, :2]
        gt_at_est, ok = interpolate_poses(gt.t, gt.poses, est.t, max_gap)
        if ok.sum() < 3:
            raise H4loError(f"{session.path}: ground truth and poses overlap at {int(ok.sum())} times; cannot align them")
        fit = fit_se2(gt_at_est[ok, :2], est_xy[ok])
        poses = compose(np.broadcast_to(fit, gt.poses.shape), gt.poses)
    at, _ = interpolate_poses(gt.t, poses, t, max_gap)
    return at[:, :2]


RX_SEP = "/rx"   # a channel key "<ap>/rx<receiver>": one access point heard by one of its receivers


def receiver_channels(rows: dict, split_rx: bool) -> dict:
    """``rows`` with ``ap`` replaced by ``<ap>/rx<rx>`` when ``split_rx`` and the rows have an
    ``rx`` column: every receiver of an access point becomes its own channel of the radio map
    (receivers of one anchor differ by several dB, so merging them adds noise)."""
    if not split_rx or "rx" not in rows:
        return rows
    ap = np.asarray(rows["ap"]).astype(str)
    rx = np.asarray(rows["rx"]).astype(str)
    return {**rows, "ap": np.char.add(np.char.add(ap, RX_SEP), rx)}


def labels_with_stream_columns(session, labels: dict) -> dict:
    """The labels with the ``rx`` (receiver) and ``scan`` (Wi-Fi scan) columns of the session's
    RSS stream, when it has them (labels.csv holds the stream's rows in the same order)."""
    rss = session.read_table("rss")
    extra = [c for c in ("rx", "scan") if c in rss and c not in labels]
    if not extra:
        return labels
    if len(rss["t"]) != len(labels["t"]) or not np.array_equal(np.asarray(rss["ap"]).astype(str),
                                                               np.asarray(labels["ap"]).astype(str)):
        raise H4loError(f"{session.derived_dir('states') / 'labels.csv'}: its rows are not those of "
                        f"{session.stream_path('rss')}; label the session again")
    return {**labels, **{c: rss[c] for c in extra}}


def observations(rows: dict, aps: list[str], bin_s: float) -> Observations:
    """Observations of RSS rows: by ``scan`` when the rows have one, else by ``bin_s`` bins."""
    return bin_observations(rows["t"], rows["ap"], rows["tag"], rows["rssi"], aps, bin_s, rows.get("scan"))


def ground_truth_floor_at(session, t: np.ndarray) -> np.ndarray:
    """The floor index of the session's ground truth at times ``t`` (the floor of the nearest
    truth pose in time; its height gives the floor), or -1 everywhere without ground truth."""
    if not session.has_stream("ground_truth"):
        return np.full(len(t), -1, np.int64)
    gt = session.read_trajectory("ground_truth")
    if len(gt) == 0:
        return np.full(len(t), -1, np.int64)
    if len(gt) == 1:
        return session.floor_of(np.full(len(t), gt.z[0]))
    i = np.clip(np.searchsorted(gt.t, t), 1, len(gt) - 1)
    i = np.where(np.abs(gt.t[i] - t) < np.abs(t - gt.t[i - 1]), i, i - 1)
    return session.floor_of(gt.z[i])


def ap_positions(session, aps: list[str]) -> np.ndarray | None:
    """``(A, 4)`` positions of the access points (or receiver channels ``<ap>/rx<n>``) from
    ``[access_points]``: x, y (building frame, where the states and maps are laid: taken as
    they are), height above its floor and floor index (its ``floor``, else the highest floor at or
    below its ``z``), or None when any is not known or the poses are not in the building frame
    (:func:`poses_in_building_frame`)."""
    aps = [a.split(RX_SEP)[0] for a in aps]
    known = session.access_points()
    if not aps or any(a not in known for a in aps) or not poses_in_building_frame(session):
        return None
    xy = np.array([[known[a]["x"], known[a]["y"]] for a in aps], float)
    floors = session.floors()
    height = {int(f.get("index", i)): float(f.get("height", 0.0)) for i, f in enumerate(floors)}
    z = np.array([float(known[a].get("z", TAG_HEIGHT)) for a in aps])
    floor = np.array([int(known[a]["floor"]) if "floor" in known[a] else floor_below(z_a, height)
                      for a, z_a in zip(aps, z)])
    return np.column_stack([xy, z - np.array([height.get(f, 0.0) for f in floor]), floor])


def poses_in_building_frame(session) -> bool:
    """Whether the states lie in the frame of ``[access_points]``: the session is registered
    (``h4lo frame``), or its poses are a reference trajectory's (the ``reference`` poses plugin),
    which is given in the building's frame. A SLAM's poses start at its own origin."""
    if not frame_id(session).startswith("own:"):
        return True
    provenance = session.derived_dir("poses") / "provenance.json"
    return provenance.is_file() and read_json(provenance).get("plugin") == "reference"


def floor_below(z: float, height: dict[int, float]) -> int:
    """The index of the highest floor at or below ``z`` (m; the lowest floor when none is)."""
    below = [f for f, h in height.items() if h <= z + 1e-6]
    return max(below, key=height.get) if below else min(height, key=height.get)


def steps(obs: Observations) -> tuple[np.ndarray, np.ndarray]:
    """Time step before every observation and whether it starts a new sequence (new tag)."""
    dt = np.r_[0.0, np.diff(obs.t)]
    new = np.r_[True, obs.tag[1:] != obs.tag[:-1]] if len(obs) else np.zeros(0, bool)
    return np.where(new, 0.0, dt), new


def bin_states(row_bin: np.ndarray, row_state: np.ndarray, n_bins: int) -> np.ndarray:
    """The most frequent labelled state of each bin's rows (-1 when none is labelled)."""
    ok = (row_state >= 0) & (row_bin >= 0)
    out = np.full(n_bins, -1, np.int64)
    if not ok.any():
        return out
    pairs, counts = np.unique(np.column_stack([row_bin[ok], row_state[ok]]), axis=0, return_counts=True)
    order = np.lexsort((counts, pairs[:, 0]))
    last = np.r_[pairs[order][1:, 0] != pairs[order][:-1, 0], True]
    best = pairs[order][last]
    out[best[:, 0]] = best[:, 1]
    return out


def wearer_acceleration(session) -> tuple[np.ndarray, np.ndarray] | None:
    """The wearable's accelerometer ``(t, acc (N, 3))`` on the session clock: a table stream with
    ``ax ay az`` from the RSS stream's device, other than the helmet's ``imu``, its clock aligned
    as the RSS's is (:func:`h4lo.clocks.stream_clock`); None when the session has none."""
    from h4lo.clocks import stream_clock

    streams = session.streams()
    device = streams.get("rss", {}).get("device")
    if device is None:
        return None
    for name, entry in streams.items():
        if name in ("rss", "imu") or entry.get("kind") != "table" or entry.get("device") != device:
            continue   # the helmet's IMU is the surveyor's, not the wearer's
        table = session.read_table(name)
        if all(k in table for k in ("ax", "ay", "az")) and len(table["t"]):
            clock, _ = stream_clock(session, name)
            return clock.to_session(table["t"]), np.column_stack([table["ax"], table["ay"], table["az"]])
    return None
