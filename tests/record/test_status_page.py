"""The live status page in real headless Chromium: loads, updates, and shows a device fault."""

import json
import socket
import urllib.error
import urllib.request

import pytest
from playwright.sync_api import TimeoutError as PageTimeout
from playwright.sync_api import sync_playwright

from h4lo.record.emulate import ImuEmulator, LidarEmulator
from h4lo.record.recorder import Recorder, RecorderConfig
from h4lo.record.status_page import StatusServer

from browser import launch_chromium  # tests/browser.py (pytest's pythonpath)


@pytest.fixture
def live(tmp_path, short_feed):
    lidar = LidarEmulator(tmp_path / "lidar", short_feed).start()
    imu = ImuEmulator(tmp_path / "imu", short_feed).start()
    recorder = Recorder(RecorderConfig(out=tmp_path / "s", lidar=str(lidar.link), imu=str(imu.link),
                                       rss_listen="127.0.0.1:0", reconnect_interval_s=0.2)).start()
    server = StatusServer("127.0.0.1:0").start(recorder)
    yield recorder, server, lidar
    server.close()
    recorder.stop()
    lidar.close()
    imu.close()


def wait(page, condition, timeout_ms=30000):
    """Wait for a JavaScript condition; on timeout say which one and what the page showed."""
    try:
        page.wait_for_function(condition, timeout=timeout_ms)
    except PageTimeout:
        raise AssertionError(f"page never satisfied {condition!r}; banner: {page.inner_text('#banner')!r}") from None


def test_status_page_loads_updates_and_shows_a_device_fault(live):
    recorder, server, lidar = live
    with socket.create_connection(recorder.listener.address) as tcp:
        tcp.sendall(b'{"ap": "hall-3", "tag": "helmet", "rssi": -63}\n{"ap": "lab-1", "tag": "helmet", "rssi": -71.5}\n')
    with sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            page = browser.new_page()
            errors = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(server.url)
            wait(page, "Number(document.body.dataset.updates || 0) >= 1")
            wait(page, "document.getElementById('banner').className === 'ok'")
            assert "all devices OK" in page.inner_text("#banner")
            first = int(page.evaluate("document.body.dataset.updates"))
            wait(page, f"Number(document.body.dataset.updates) >= {first + 3}")
            lidar_row = page.locator("#streams tr[data-stream=lidar]").inner_text()
            assert "streaming" in lidar_row and "/s" in lidar_row
            assert int(lidar_row.split("\t")[2].rstrip("/s")) > 500  # the live rate, about 2000/s
            wait(page, "Number(document.getElementById('scan').dataset.points || 0) > 100")
            rss = page.inner_text("#rss")
            assert "hall-3" in rss and "-63 dBm" in rss and "lab-1" in rss and "-71.5 dBm" in rss
            assert "GB" in page.inner_text("#disk")
            wait(page, "document.getElementById('occupancy').naturalWidth > 16")
            lidar.inject("unplug", seconds=60)  # the page must say so
            wait(page, "document.getElementById('banner').className === 'fault'")
            banner = page.inner_text("#banner")
            assert "DEVICE FAULT" in banner and "lidar" in banner
            assert "disconnected" in page.locator("#streams tr[data-stream=lidar]").inner_text()
            assert errors == []
        finally:
            browser.close()


def test_status_page_is_read_only(live):
    _, server, _ = live
    status = json.loads(urllib.request.urlopen(server.url + "api/status").read())
    assert set(status["streams"]) == {"lidar", "imu", "rss"}
    with pytest.raises(urllib.error.HTTPError) as info:
        urllib.request.urlopen(urllib.request.Request(server.url + "api/status", data=b"x", method="POST"))
    assert info.value.code == 405
    with pytest.raises(urllib.error.HTTPError) as info:
        urllib.request.urlopen(server.url + "../session.toml")
    assert info.value.code == 404
    png = urllib.request.urlopen(server.url + "api/occupancy.png").read()
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    page = urllib.request.urlopen(server.url).read().decode()
    assert "http" not in page.replace(server.url, "")  # no CDN or other outside resource
