"""The recorder: device workers writing raw/, live status, clean stop, streams decoded at the end.

Each device has a worker thread that (re)connects, configures the device, reads, stamps every
chunk with the monotonic clock (session clock = monotonic - t0) and appends it to ``raw/``.
Faults (stalls, disconnects, health errors, protocol errors, gateway problems) go to
``raw/events.csv`` as they happen. On stop the streams are decoded from raw/ with the same code
``h4lo replay`` and ``h4lo check --repair`` use, so the three always agree.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections import OrderedDict
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import serial

from h4lo.errors import H4loError
from h4lo.files import atomic_write, write_new
from h4lo.record import bno055, gateway, rplidar
from h4lo.record.listener import GatewayListener
from h4lo.record.preview import OccupancyPreview
from h4lo.record.replay import TAG_CONTROL, TAG_EXPRESS, TAG_NODES, rebuild_streams
from h4lo.record.writer import DiskFull, EventLog, Flusher, RawLog
from h4lo.session import Session

DEVICE_ERRORS = (serial.SerialException, OSError, rplidar.ProtocolError, bno055.BnoError)
EXPECTED = {"lidar": "an RPLIDAR A1 at 115200 baud", "imu": "a BNO055 in UART mode at 115200 baud"}


@dataclass
class RecorderConfig:
    """What to record and how (see docs/recorder.md for every option)."""

    out: Path
    lidar: str | None = None
    imu: str | None = None
    rss_listen: str | None = None
    rss_token: str | None = None
    serve: str | None = None
    name: str | None = None
    express: bool = False
    imu_rate_hz: float = 100.0  # 0 = as fast as the device answers (emulation)
    imu_offsets: Path | None = None
    stall_timeout_s: float = 1.0
    reconnect_interval_s: float = 0.5
    fsync_interval_s: float = 0.5
    reserve_mb: float = 64.0
    notes: str = "recorded by h4lo record"
    rss_max_line: int = 1024
    rss_max_rate: float = 200.0
    rss_max_total_rate: float = 2000.0
    rss_max_connections: int = 64
    rss_idle_timeout_s: float = 60.0
    status_max_aps: int = 200


class StreamStatus:
    """Live counters of one stream, for the terminal line and the status page."""

    def __init__(self, name: str):
        self.name = name
        self.state = "starting"
        self.samples = 0
        self.bytes = 0
        self.drops: dict[str, int] = {}
        self.fault: str | None = None
        self.fault_t: float | None = None
        self._window: list[tuple[float, int]] = []
        self.lock = threading.Lock()

    def add(self, samples: int, nbytes: int, now: float) -> None:
        with self.lock:
            self.samples += samples
            self.bytes += nbytes
            self._window.append((now, self.samples))
            while self._window and now - self._window[0][0] > 2.0:
                self._window.pop(0)

    def rate(self, now: float) -> float:
        """Samples per second over the last two seconds."""
        with self.lock:
            window = [w for w in self._window if now - w[0] <= 2.0]
            if len(window) < 2 or window[-1][0] - window[0][0] <= 0:
                return 0.0
            if now - window[-1][0] > 1.0:
                return 0.0
            return (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])

    def as_dict(self, now: float) -> dict:
        return {"state": self.state, "samples": self.samples, "bytes": self.bytes, "rate_hz": round(self.rate(now), 1),
                "drops": dict(self.drops), "fault": self.fault,
                "fault_age_s": None if self.fault_t is None else round(now - self.fault_t, 1)}


class Recorder:
    """Records the configured devices into a new session at ``config.out``."""

    def __init__(self, config: RecorderConfig):
        self.config = config
        if not (config.lidar or config.imu or config.rss_listen):
            raise H4loError("nothing to record: give --lidar, --imu and/or --rss-listen")
        self.listener = self._listener() if config.rss_listen else None  # bound before the session exists
        out = Path(config.out)
        self._session_lock = ExitStack()
        try:
            self.session = Session.create(out, config.name or out.name, devices=self._devices(), notes=config.notes)
            self._session_lock.enter_context(self.session.locked())  # held until stop()
        except BaseException:
            if self.listener is not None:
                self.listener.close()
            raise
        self.t0 = time.monotonic()
        self.t0_epoch = time.time()
        self.raw_dir = out / "raw"
        write_new(self.raw_dir / "recorder.json", json.dumps({"t0_epoch": self.t0_epoch, "t0_monotonic": self.t0, "clock": "monotonic"}) + "\n")
        self.stop_event = threading.Event()
        self.stop_reason = "stopped"
        self.silent: list[str] = []  # the serial devices that never answered, said at stop()
        self.events = EventLog(self.raw_dir / "events.csv")
        self.status: dict[str, StreamStatus] = {}
        self.logs: dict[str, RawLog] = {}
        self.threads: list[threading.Thread] = []
        self.latest_scan: tuple[np.ndarray, np.ndarray] | None = None
        self.preview = OccupancyPreview()
        self.rss_by_ap: OrderedDict[str, dict] = OrderedDict()  # the last status_max_aps heard
        self._rss_lock = threading.Lock()
        self._manifest_lock = threading.Lock()
        self.flusher = Flusher([self.events], out, config.fsync_interval_s, int(config.reserve_mb * (1 << 20)), self._disk_full)
        self._streams_entries()

    # -- set-up ---------------------------------------------------------------------------------
    def _listener(self) -> GatewayListener:
        c = self.config
        host, port = gateway.parse_listen(c.rss_listen)
        return GatewayListener(host, port, self._rss_line, self._rss_problem, c.rss_token, c.rss_max_line,
                               c.rss_max_rate, c.rss_max_total_rate, c.rss_max_connections, c.rss_idle_timeout_s)

    def _devices(self) -> list[dict]:
        devices = []
        if self.config.lidar:
            devices.append({"id": "lidar", "type": "lidar", "model": "RPLIDAR A1", "port": self.config.lidar})
        if self.config.imu:
            devices.append({"id": "imu", "type": "imu", "model": "BNO055", "port": self.config.imu})
        if self.config.rss_listen:
            devices.append({"id": "rss", "type": "rss-gateway", "model": "JSON lines", "port": self.config.rss_listen})
        return devices

    def nominal_rate(self, stream: str) -> float:
        """Samples per second a stream should deliver (for estimating what a gap cost)."""
        return {"lidar": 2000.0, "imu": self.config.imu_rate_hz or 100.0}.get(stream, 0.0)

    def now(self) -> float:
        """Session clock (s)."""
        return time.monotonic() - self.t0

    def _streams_entries(self) -> None:
        streams = {}
        for name, enabled, kind, decoder, rate in (
            ("lidar", self.config.lidar, "scans", "rplidar-a1", 2000.0),
            ("imu", self.config.imu, "table", "bno055", self.config.imu_rate_hz or None),
            ("rss", self.config.rss_listen, "table", "gateway-jsonl", None),
        ):
            if not enabled:
                continue
            log = RawLog(self.raw_dir, name)
            self.logs[name] = log
            self.flusher.logs.append(log)
            self.status[name] = StreamStatus(name)
            streams[name] = {"kind": kind, "file": f"streams/{name}{'.npz' if kind == 'scans' else '.csv'}",
                             "device": name, "clock": "session", "raw": log.files, "decoder": decoder, "rate_hz": rate}
        streams["drops"] = {"kind": "table", "file": "streams/drops.csv", "clock": "session",
                            "raw": ["raw/events.csv"], "decoder": "recorder-drops"}
        self.session.update_manifest(streams=streams)

    def event(self, stream: str, kind: str, count: int, detail: str, fault: bool = True) -> None:
        """Log a fault or loss to raw/events.csv and show it on the status page."""
        self.events.add(self.now(), stream, kind, count, detail)
        status = self.status.get(stream)
        if status is not None:
            with status.lock:
                status.drops[kind] = status.drops.get(kind, 0) + max(count, 1)
                if fault:
                    status.fault, status.fault_t = f"{kind}: {detail}", time.monotonic()

    def _disk_full(self, message: str) -> None:
        if not self.stop_event.is_set():
            self.stop_reason = f"disk full: {message}"
            self.stop_event.set()

    # -- running ---------------------------------------------------------------------------------
    def start(self) -> "Recorder":
        """Start every worker, the listener and the flusher."""
        self.flusher.start()
        if self.config.lidar:
            self._spawn("lidar", self._lidar_worker)
        if self.config.imu:
            self._spawn("imu", self._imu_worker)
        if self.listener is not None:
            self.listener.start()
            self.status["rss"].state = "listening"
            self._device_info("rss", port="{}:{}".format(*self.listener.address))
        return self

    def _spawn(self, name: str, target) -> None:
        def guarded():
            while not self.stop_event.is_set():
                try:
                    target()
                    return
                except DiskFull as exc:
                    self._disk_full(str(exc))
                except Exception as exc:  # a bug must not end the recording of the other devices
                    self.event(name, "internal_error", 0, f"{type(exc).__name__}: {exc}; restarting the worker")
                    self.stop_event.wait(self.config.reconnect_interval_s)
        thread = threading.Thread(target=guarded, name=name, daemon=True)
        thread.start()
        self.threads.append(thread)

    def stop(self) -> list[str]:
        """Stop the devices, fsync, decode raw/ into streams/; returns the rebuild messages.

        A serial device that never delivered a sample is a ``no_answer`` fault (see :attr:`silent`)."""
        self.stop_event.set()
        if self.listener is not None:
            self.listener.close()
        for thread in self.threads:
            thread.join(timeout=5)
        for name, port, why in self.unanswered():
            self.silent.append(f"{name} on {port} never answered: expected {EXPECTED[name]}; got {why}")
            self.event(name, "no_answer", 0, f"{port}: never answered (expected {EXPECTED[name]}; got {why})")
        self.flusher.stop()
        for log in self.logs.values():
            log.close()
        self.events.close()
        with self._session_lock:  # released after the streams are decoded
            return rebuild_streams(Session.open(self.session.path))

    def unanswered(self) -> list[tuple[str, str, str]]:
        """``(stream, port, why)`` of every serial device that has not delivered a sample yet."""
        return [(name, port, self.status[name].fault or "no reply")
                for name, port in (("lidar", self.config.lidar), ("imu", self.config.imu))
                if port and self.status[name].samples == 0]

    # -- the LiDAR -------------------------------------------------------------------------------
    def _open(self, stream: str, port_name: str, timeout: float):
        """Open a serial port, retrying until it appears; logs the gap of a reconnection."""
        status = self.status[stream]
        lost_at = None
        while not self.stop_event.is_set():
            try:
                port = serial.Serial(port_name, 115200, timeout=timeout, write_timeout=1.0)
                if lost_at is not None:
                    gap = self.now() - lost_at
                    missed = int(round(gap * self.nominal_rate(stream)))
                    self.event(stream, "reconnect", missed, f"{port_name} back after {gap:.1f} s (about {missed} samples missed)", fault=False)
                return port
            except (serial.SerialException, OSError) as exc:
                if lost_at is None:
                    lost_at = self.now()
                    status.state = "disconnected"
                    reason = os.strerror(exc.errno) if isinstance(exc.errno, int) else str(exc)
                    status.fault, status.fault_t = f"cannot open {port_name}: {reason}", time.monotonic()
            self.stop_event.wait(self.config.reconnect_interval_s)
        return None

    def _lidar_worker(self) -> None:
        status, log, segment = self.status["lidar"], self.logs["lidar"], 0
        while not self.stop_event.is_set():
            port = self._open("lidar", self.config.lidar, 0.1)
            if port is None:
                return
            try:
                segment += 1
                self._lidar_session(port, status, log, segment)
            except DEVICE_ERRORS as exc:
                if isinstance(exc, (serial.SerialException, OSError)) and not isinstance(exc, H4loError):
                    status.state = "disconnected"
                    self.event("lidar", "disconnect", 0, f"{self.config.lidar}: {str(exc)[:120]}")
                else:
                    self.event("lidar", "protocol", 0, str(exc))
                    self.stop_event.wait(self.config.reconnect_interval_s)
            finally:
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass

    def _lidar_session(self, port, status: StreamStatus, log: RawLog, segment: int) -> None:
        """Configure the A1 and stream until stop, a stall or an error (which propagates)."""
        tee = _Tee(port, lambda data, tag: log.append(data, self.now(), tag), TAG_CONTROL | segment << 4)
        device = rplidar.RPLidar(tee)
        device.stop()  # a device still streaming from an unclean exit: stop, drain (into raw/)
        device.motor(True)
        info = device.get_info()
        self._device_info("lidar", model=f"RPLIDAR A1 (model 0x{info.model:02x})", firmware=info.firmware, serial=info.serial)
        self._check_health(device)
        mode = device.start_scan(self.config.express)
        tag = (TAG_EXPRESS if mode == "express" else TAG_NODES) | segment << 4
        tee.tag = tag  # from here on everything the device sends is scan data (also what STOP drains)
        decoder = rplidar.StreamDecoder(mode)
        status.state = "streaming"
        last_data, got_any = time.monotonic(), False
        angles: list[np.ndarray] = []
        ranges: list[np.ndarray] = []
        while not self.stop_event.is_set():
            data = port.read(max(1, min(port.in_waiting, 65536)))
            now_mono = time.monotonic()
            if data:
                log.append(data, self.now(), tag)
                samples = decoder.feed(data)
                status.add(len(samples), len(data), now_mono)
                last_data, got_any = now_mono, True
                self._live_scan(samples, angles, ranges)
                continue
            silent = now_mono - last_data
            if silent > self.config.stall_timeout_s:
                rate = status.rate(now_mono) or 2000.0
                why = ("no data since SCAN (motor not spinning?)" if not got_any
                       else f"no data for {silent:.1f} s (device stalled or motor stopped)")
                self.event("lidar", "stall", int(silent * 2000.0 if not got_any else silent * rate), why + "; restarting")
                status.state = "restarting"
                device.stop()
                tee.tag = TAG_CONTROL | segment << 4
                if self._check_health(device):  # healthy: RESET anyway (restarts a stopped motor)
                    device.reset()
                return
        device.stop()
        device.motor(False)

    def _check_health(self, device: rplidar.RPLidar) -> bool:
        """GET_HEALTH; on a warning or error log it and RESET. False when a RESET was done."""
        health, code = device.get_health()
        if health == "good":
            return True
        self.event("lidar", "health", 0, f"GET_HEALTH {health}, error code 0x{code:04x}; resetting")
        device.reset()
        health, code = device.get_health()
        if health == "error":
            raise rplidar.ProtocolError(f"RPLIDAR: still in protection stop after RESET (code 0x{code:04x})")
        return False

    def _live_scan(self, samples: rplidar.Decoded, angles: list, ranges: list) -> None:
        """Assemble revolutions for the status page and the occupancy preview."""
        if not len(samples):
            return
        cuts = np.flatnonzero(samples.start)
        pieces = np.split(np.arange(len(samples)), cuts)
        for k, piece in enumerate(pieces):
            if k > 0 and angles:  # a start flag closed the revolution collected so far
                a = np.deg2rad((-np.concatenate(angles)) % 360.0)
                r = np.concatenate(ranges) / 1000.0
                self.latest_scan = (a, r)
                self.preview.add_scan(a, r, self.now())
                angles.clear()
                ranges.clear()
            if len(piece):
                angles.append(samples.angle_deg[piece])
                ranges.append(samples.dist_mm[piece])

    def _device_info(self, device_id: str, **info) -> None:
        with self._manifest_lock:
            devices = [dict(d, **info) if d.get("id") == device_id else d for d in self.session.manifest.get("devices", [])]
            self.session.update_manifest(devices=devices)

    # -- the IMU ---------------------------------------------------------------------------------
    def _imu_worker(self) -> None:
        status, log = self.status["imu"], self.logs["imu"]
        period = 1.0 / self.config.imu_rate_hz if self.config.imu_rate_hz > 0 else 0.0
        while not self.stop_event.is_set():
            port = self._open("imu", self.config.imu, 0.5)
            if port is None:
                return
            device = bno055.BNO055(port, on_bytes=lambda data, tag: log.append(data, self.now(), tag))
            failures = 0
            try:
                offsets = Path(self.config.imu_offsets).read_bytes() if self.config.imu_offsets and Path(self.config.imu_offsets).exists() else None
                device.begin(offsets)
                status.state = "streaming"
                next_t = time.monotonic()
                while not self.stop_event.is_set():
                    try:
                        device.sample()
                        failures = 0
                        status.add(1, bno055.DATA_LEN + 2, time.monotonic())
                    except bno055.BnoError as exc:
                        failures += 1
                        if isinstance(exc, bno055.BnoNoReply):  # other failures are in raw/ for the decoder
                            self.event("imu", "imu_error", 1, str(exc))
                        else:
                            status.fault, status.fault_t = str(exc), time.monotonic()
                        if failures >= 5:
                            raise
                    if period:
                        next_t += period
                        delay = next_t - time.monotonic()
                        if delay > 0:
                            self.stop_event.wait(delay)
                        else:
                            next_t = time.monotonic()
                self._save_offsets(device)
            except DEVICE_ERRORS as exc:
                if isinstance(exc, bno055.BnoError):
                    status.state = "restarting"
                    self.event("imu", "restart", 0, f"{exc}; reconnecting")
                    self.stop_event.wait(self.config.reconnect_interval_s)
                else:
                    status.state = "disconnected"
                    self.event("imu", "disconnect", 0, f"{self.config.imu}: {str(exc)[:120]}")
            finally:
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass

    def _save_offsets(self, device: bno055.BNO055) -> None:
        """Keep the calibration offsets reached during the walk (raw/bno055-offsets.bin, and --imu-offsets)."""
        try:
            data = device.offsets()
        except DEVICE_ERRORS:
            return
        write_new(self.raw_dir / "bno055-offsets.bin", data)
        if self.config.imu_offsets:
            atomic_write(Path(self.config.imu_offsets), data)

    # -- RSS ----------------------------------------------------------------------------------------
    def _rss_line(self, line: bytes, tag: int) -> None:
        now = self.now()
        self.logs["rss"].append(line, now, tag)
        parsed = gateway.parse_line(line)
        status = self.status["rss"]
        if isinstance(parsed, str):  # kept in raw/; the decoder accounts it in drops.csv
            with status.lock:
                status.drops["bad_line"] = status.drops.get("bad_line", 0) + 1
                status.fault, status.fault_t = f"bad_line: {parsed}", time.monotonic()
            return
        self.status["rss"].add(1, len(line), time.monotonic())
        ap, tag_id, rssi = parsed
        with self._rss_lock:
            entry = self.rss_by_ap.pop(ap, {"count": 0})
            self.rss_by_ap[ap] = dict(entry, count=entry["count"] + 1, rssi=rssi, tag=tag_id, t=round(now, 2))
            while len(self.rss_by_ap) > self.config.status_max_aps:
                self.rss_by_ap.popitem(last=False)

    def _rss_problem(self, kind: str, count: int, detail: str) -> None:
        self.event("rss", kind, count, detail)

    # -- status -------------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """Everything the status page and the terminal line show."""
        now = time.monotonic()
        scan = None
        if self.latest_scan is not None:
            a, r = self.latest_scan
            step = max(1, len(a) // 720)
            scan = {"angle": np.round(a[::step], 4).tolist(), "range": np.round(r[::step], 3).tolist()}
        return {
            "t": round(self.now(), 2),
            "session": str(self.session.path),
            "streams": {name: s.as_dict(now) for name, s in self.status.items()},
            "scan": scan,
            "rss": self._rss_snapshot(),
            "disk_free_bytes": self.flusher.free_bytes,
            "stopping": self.stop_event.is_set(),
            "stop_reason": self.stop_reason if self.stop_event.is_set() else None,
            "preview": self.preview.summary(),
        }

    def _rss_snapshot(self) -> dict[str, dict]:
        with self._rss_lock:
            return dict(self.rss_by_ap)

    def status_line(self) -> str:
        """One terminal line: rate and drops per stream, disk space."""
        snap, parts = self.snapshot(), []
        for name, s in snap["streams"].items():
            drops = sum(s["drops"].values())
            parts.append(f"{name} {s['rate_hz']:.0f}/s {s['state']}" + (f" drops {drops}" if drops else ""))
        return f"[{snap['t']:7.1f} s] " + " | ".join(parts) + f" | disk {snap['disk_free_bytes'] / 1e9:.1f} GB free"


class _Tee:
    """A serial port whose reads are also handed to ``on_read(data, tag)`` (so replies reach raw/).

    ``tag`` says what the bytes are (control replies, or scan data once scanning).
    """

    def __init__(self, port, on_read, tag: int):
        object.__setattr__(self, "_port", port)
        object.__setattr__(self, "_on_read", on_read)
        object.__setattr__(self, "tag", tag)

    def read(self, n: int = 1) -> bytes:
        data = self._port.read(n)
        if data:
            self._on_read(data, self.tag)
        return data

    def __getattr__(self, name):
        return getattr(self._port, name)

    def __setattr__(self, name, value):
        if name == "tag":
            object.__setattr__(self, name, value)
        else:
            setattr(self._port, name, value)
