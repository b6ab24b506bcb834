"""Device clocks on the session clock: clock models, and a wearable's clock offset recovered from
accelerometer motion energy.

Arrays in, arrays out, except :func:`stream_clock`, which reads a session's accelerometer streams.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.errors import H4loError


@dataclass(frozen=True)
class ClockModel:
    """``t_session = t_device * (1 + drift_ppm * 1e-6) + offset_s``."""

    offset_s: float = 0.0
    drift_ppm: float = 0.0
    known: bool = True

    def to_session(self, t_device: np.ndarray) -> np.ndarray:
        """Device timestamps to session seconds."""
        t = np.asarray(t_device, dtype=np.float64)
        return t * (1.0 + self.drift_ppm * 1e-6) + self.offset_s

    def to_device(self, t_session: np.ndarray) -> np.ndarray:
        """Session seconds to device timestamps (inverse of :meth:`to_session`)."""
        t = np.asarray(t_session, dtype=np.float64)
        return (t - self.offset_s) / (1.0 + self.drift_ppm * 1e-6)

    @classmethod
    def from_manifest(cls, session_manifest: dict, clock: str | None) -> "ClockModel":
        """The clock named by a stream entry (``"session"`` or missing = identity)."""
        if clock in (None, "", "session"):
            return cls()
        clocks = session_manifest.get("clocks", {})
        if clock not in clocks:
            raise H4loError(f"session.toml: stream clock {clock!r} is not defined in [clocks]")
        c = clocks[clock]
        return cls(float(c.get("offset_s", 0.0)), float(c.get("drift_ppm", 0.0)),
                   bool(c.get("known", True)))

    @classmethod
    def fit(cls, t_device: np.ndarray, t_reference: np.ndarray) -> "ClockModel":
        """Least-squares offset and drift from paired timestamps (at least two pairs)."""
        td = np.asarray(t_device, dtype=np.float64)
        tr = np.asarray(t_reference, dtype=np.float64)
        if td.shape != tr.shape or td.size < 2:
            raise H4loError("clock fit: expected at least two paired timestamps of equal count")
        t0 = td.mean()
        slope, intercept = np.polyfit(td - t0, tr, 1)
        return cls(offset_s=float(intercept - slope * t0), drift_ppm=float((slope - 1.0) * 1e6))


def motion_energy(t: np.ndarray, acc: np.ndarray, rate_hz: float, t_grid: np.ndarray,
                  window_s: float = 0.5) -> np.ndarray:
    """Motion energy on ``t_grid``: |a| minus its median, squared, smoothed over ``window_s``."""
    mag = np.linalg.norm(np.asarray(acc, dtype=np.float64), axis=1)
    dev = np.interp(t_grid, t, mag - np.median(mag), left=0.0, right=0.0) ** 2
    n = max(1, int(round(window_s * rate_hz)))
    return np.convolve(dev, np.ones(n) / n, mode="same")


@dataclass(frozen=True)
class OffsetEstimate:
    """Result of :func:`estimate_clock_offset`: add ``offset_s`` to device times."""

    offset_s: float
    confidence: float        # 0..1: normalised correlation peak, discounted by its runner-up
    correlation: float       # normalised cross-correlation at the peak
    runner_up: float         # best normalised correlation further than 1 s from the peak


def estimate_clock_offset(t_ref: np.ndarray, acc_ref: np.ndarray, t_dev: np.ndarray,
                          acc_dev: np.ndarray, max_offset_s: float = 30.0,
                          rate_hz: float = 50.0) -> OffsetEstimate:
    """Offset of a wearable's clock against the reference (helmet IMU) clock.

    Both accelerometers see the same walking and standing; their motion energies are
    cross-correlated over lags up to ``max_offset_s`` (at most a third of the shorter stream).
    ``t_dev + offset_s`` is on the reference
    clock. Confidence is the peak's normalised correlation times (1 - runner-up / peak).
    """
    t_ref, t_dev = np.asarray(t_ref, float), np.asarray(t_dev, float)
    if t_ref.size < 10 or t_dev.size < 10:
        raise H4loError("clock offset: expected at least 10 accelerometer samples in each stream")
    dt = 1.0 / rate_hz
    # Lags longer than a third of the shorter stream leave too little overlap to compare.
    max_offset_s = min(max_offset_s, (min(np.ptp(t_ref), np.ptp(t_dev))) / 3.0)
    n_lag = int(np.ceil(max_offset_s * rate_hz))
    # Reference grid; the device signal is evaluated at grid - lag for every lag via one grid
    # that is longer by 2*max_offset.
    g = np.arange(t_ref[0], t_ref[-1], dt)
    e_ref = motion_energy(t_ref, acc_ref, rate_hz, g)
    g_dev = np.arange(g[0] - n_lag * dt, g[-1] + (n_lag + 1) * dt, dt)[: g.size + 2 * n_lag]
    # Device energy as a function of device time, assuming zero offset first.
    e_dev = motion_energy(t_dev, acc_dev, rate_hz, g_dev)
    e_ref = e_ref - e_ref.mean()
    # corr[k] pairs e_ref[i] with e_dev[i + k]; k = n_lag means zero lag.
    from scipy.signal import correlate
    num = correlate(e_dev, e_ref, mode="valid", method="fft")   # length 2*n_lag + 1
    c1 = np.r_[0.0, np.cumsum(e_dev)]
    c2 = np.r_[0.0, np.cumsum(e_dev ** 2)]
    s1 = c1[g.size:] - c1[:-g.size]
    s2 = c2[g.size:] - c2[:-g.size]
    var_dev = np.maximum(s2 - s1 ** 2 / g.size, 1e-300)
    corr = num / np.sqrt(var_dev * max(np.sum(e_ref ** 2), 1e-300))
    k = int(np.argmax(corr))
    # Sub-sample peak by a parabola through the peak and its neighbours.
    frac = 0.0
    if 0 < k < corr.size - 1:
        den = corr[k - 1] - 2 * corr[k] + corr[k + 1]
        frac = float(np.clip(0.5 * (corr[k - 1] - corr[k + 1]) / den, -0.5, 0.5)) if den < 0 else 0.0
    # e_dev at grid time g + (k - n_lag)*dt matches the reference at g, so the device clock
    # reads (k - n_lag)*dt more than the reference: offset = -(k - n_lag)*dt.
    far = np.abs(np.arange(corr.size) - k) > rate_hz
    runner = float(np.max(corr[far])) if far.any() else 0.0
    peak = float(corr[k])
    conf = max(0.0, peak) * max(0.0, 1.0 - max(runner, 0.0) / peak) if peak > 0 else 0.0
    return OffsetEstimate(offset_s=-(k + frac - n_lag) * dt, confidence=float(conf), correlation=peak,
                          runner_up=runner)


def stream_clock(session, stream: str, min_confidence: float = 0.2,
                 max_offset_s: float = 30.0) -> tuple[ClockModel, dict]:
    """The clock of ``stream`` on the session clock, and a report of how it was found.

    A clock marked ``known = false`` in the manifest is estimated, when the session has the
    helmet ``imu`` and an accelerometer table (``ax ay az``; another stream or ``stream`` itself)
    on the same clock, by :func:`estimate_clock_offset`; the estimate replaces the manifest's offset when its confidence
    reaches ``min_confidence``, else the manifest's offset is kept and the report says so."""
    entry = session.streams()[stream]
    name = entry.get("clock", "session")
    model = ClockModel.from_manifest(session.manifest, name)
    report = {"clock": name, "offset_s": model.offset_s, "drift_ppm": model.drift_ppm, "method": "manifest"}
    if model.known:
        return model, report
    # the other tables on this clock first, then the stream itself (it may be the accelerometer)
    acc = sorted((n for n, e in session.streams().items()
                  if n != "imu" and e.get("clock") == name and e.get("kind") == "table"), key=lambda n: n == stream)
    if not session.has_stream("imu") or not acc:
        report["method"] = "manifest (unknown clock, no accelerometer pair to estimate it)"
        return model, report
    imu = session.read_table("imu")
    found, dev = None, None
    for n in acc:  # the first with accelerometer columns; the rest (an RSS log may be large) not read
        dev = session.read_table(n)
        if all(k in dev for k in ("ax", "ay", "az")):
            found = n
            break
    if found is None or not all(k in imu for k in ("ax", "ay", "az")):
        report["method"] = "manifest (accelerometer columns ax ay az missing)"
        return model, report
    scale = 1.0 + model.drift_ppm * 1e-6
    est = estimate_clock_offset(imu["t"], np.column_stack([imu["ax"], imu["ay"], imu["az"]]),
                                dev["t"] * scale, np.column_stack([dev["ax"], dev["ay"], dev["az"]]),
                                max_offset_s=max_offset_s)
    report.update(estimated_offset_s=est.offset_s, confidence=est.confidence, from_stream=found)
    if est.confidence >= min_confidence:
        model = ClockModel(est.offset_s, model.drift_ppm, known=False)
        report.update(offset_s=est.offset_s, method="motion-energy cross-correlation")
    else:
        report["method"] = f"manifest (cross-correlation confidence {est.confidence:.2f} < {min_confidence})"
    return model, report
