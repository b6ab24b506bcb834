"""The emulated helmet of ``h4lo record --emulate``: a simulated walk through a building played in
real time by an emulated RPLIDAR A1 and BNO055 behind pty pairs and an RSS gateway over TCP.

The recorder talks to them exactly as to the hardware (real ``serial.Serial`` ports, a real
socket), so what it records is what the hardware path records. Every device keeps its own rate on
the wall clock from one origin: the A1 2,000 samples/s (5.5 revolutions/s), the BNO055 the sample
of the moment whenever it is read, the gateway each advertisement at its time in the walk.
"""

from __future__ import annotations

import json
import shutil
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from h4lo.record.emulate import ImuEmulator, LidarEmulator, walk_feed

LOOP_MINUTES = 10.0  # the walk of a recording without --duration, started over when it ends
START_MARGIN_S = 5.0  # the walk outlasts --duration by this (the recorder's set-up)


def walk_minutes(seconds: float) -> float:
    """How long a walk (min) an emulated recording of ``seconds`` (0 = until stopped) needs."""
    return (seconds + START_MARGIN_S) / 60.0 if seconds else LOOP_MINUTES


class GatewayEmulator:
    """An RSS gateway: the walk's samples as JSON lines over one TCP connection, each at its time
    after ``origin`` (the walk starts over after ``period`` seconds)."""

    def __init__(self, rss: dict, period: float):
        order = np.argsort(rss["t"], kind="stable")
        self.t = np.asarray(rss["t"], float)[order]
        self.lines = [json.dumps({"ap": str(a), "tag": str(g), "rssi": float(r)}).encode() + b"\n"
                      for a, g, r in zip(rss["ap"][order], rss["tag"][order], rss["rssi"][order])]
        self.period = max(float(period), float(self.t[-1]) + 1.0) if len(self.t) else float(period)
        self.sent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._socket: socket.socket | None = None

    def start(self, address: tuple[str, int], origin: float) -> "GatewayEmulator":
        """Connect to the recorder's listener and send until :meth:`close`."""
        self._socket = socket.create_connection(address[:2], timeout=5)
        self._thread = threading.Thread(target=self._run, args=(origin,), daemon=True, name="GatewayEmulator")
        self._thread.start()
        return self

    def _run(self, origin: float) -> None:
        k, lap = 0, 0
        while not self._stop.is_set() and len(self.lines):
            now = time.monotonic() - origin - lap * self.period
            due = int(np.searchsorted(self.t, now, side="right"))
            if due > k:
                try:
                    self._socket.sendall(b"".join(self.lines[k:due]))
                except OSError:
                    return  # the recorder stopped listening
                self.sent += due - k
                k = due
            if k == len(self.lines) and now >= self.period:
                k, lap = 0, lap + 1
            self._stop.wait(0.05)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self._socket is not None:
            self._socket.close()


class EmulatedHelmet:
    """An RPLIDAR A1, a BNO055 and an RSS gateway carried along a simulated walk
    (``h4lo.simulate.simulate_walk(...)``), which starts over when it ends."""

    def __init__(self, walk):
        self.walk = walk
        self.seconds = float(walk.truth.t[-1])
        feed = walk_feed(walk)
        self.folder = Path(tempfile.mkdtemp(prefix="h4lo-emulated-helmet-"))
        self.origin = 0.0  # time.monotonic() of the walk's start, set by start()
        self.lidar = LidarEmulator(self.folder / "rplidar-a1", feed)
        self.imu = ImuEmulator(self.folder / "bno055", feed)
        self.gateway = GatewayEmulator(walk.rss, self.seconds)

    def start(self, origin: float | None = None) -> "EmulatedHelmet":
        """Start the walk at ``origin`` (a ``time.monotonic()``; default now, give the recorder's
        session start to put the walk on the session clock): the serial devices answer from here on."""
        self.origin = self.lidar.origin = self.imu.origin = time.monotonic() if origin is None else origin
        self.lidar.start()
        self.imu.start()
        return self

    def connect(self, address: tuple[str, int]) -> None:
        """Let the gateway send to the recorder's RSS listener at ``address``."""
        self.gateway.start(address, self.origin)

    def about(self) -> str:
        """What is emulated: the walk and its building."""
        return (f"a {self.seconds:.0f} s walk through the simulated building of seed {self.walk.seed}, "
                f"{len(self.walk.access_points)} access points")

    def describe(self) -> str:
        """One line saying what is emulated and where."""
        return (f"emulated helmet: {self.about()}; RPLIDAR A1 on {self.lidar.link}, BNO055 on {self.imu.link}, "
                f"an RSS gateway over TCP")

    def close(self) -> None:
        """Stop every device and remove the pty links."""
        self.gateway.close()
        self.lidar.close()
        self.imu.close()
        shutil.rmtree(self.folder, ignore_errors=True)
