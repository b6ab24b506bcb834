"""``h4lo record``, ``h4lo replay`` and ``h4lo import-rss``."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import click

from h4lo.errors import H4loError
from h4lo.files import write_new
from h4lo.record import gateway
from h4lo.record.replay import IMPORT_FORMATS, decode_rss, epoch_origin, other_decoders, replay_session
from h4lo.session import Session, refuse_existing


ANSWER_WAIT_S = 5.0  # a serial device silent this long after the start is named on the terminal


@click.command()
@click.option("--lidar", metavar="PORT", help="RPLIDAR A1 serial port (e.g. /dev/ttyUSB0).")
@click.option("--imu", metavar="PORT", help="BNO055 UART serial port.")
@click.option("--rss-listen", metavar="HOST:PORT", help="Listen for gateway JSON lines (TCP and UDP).")
@click.option("--rss-token", metavar="TOKEN", help="Shared token gateways must send (needed beyond loopback).")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="New session folder.")
@click.option("--serve", metavar="HOST:PORT", help="Serve the live status page (e.g. 127.0.0.1:8080).")
@click.option("--serve-remote", is_flag=True, help="Allow --serve on an address other than loopback.")
@click.option("--name", help="Session name (default: the folder name).")
@click.option("--express", is_flag=True, help="Use EXPRESS_SCAN instead of SCAN.")
@click.option("--imu-rate", type=float, default=100.0, show_default=True, help="IMU samples per second (0 = as fast as it answers).")
@click.option("--imu-offsets", type=click.Path(path_type=Path), help="BNO055 calibration offsets file: restored at start, saved at stop.")
@click.option("--stall-timeout", type=float, default=1.0, show_default=True, help="Seconds without LiDAR data before restarting it.")
@click.option("--reserve-mb", type=float, default=64.0, show_default=True, help="Stop cleanly when free disk space falls below this.")
@click.option("--duration", type=float, default=0.0, help="Stop after this many seconds (0 = until Ctrl-C / SIGTERM).")
@click.option("--quiet", is_flag=True, help="No status line on the terminal.")
@click.option("--emulate", is_flag=True, help="Record the built-in emulated helmet (an RPLIDAR A1, a BNO055 and an "
              "RSS gateway walking a simulated building in real time) instead of --lidar/--imu.")
def record(lidar, imu, rss_listen, rss_token, out, serve, serve_remote, name, express, imu_rate, imu_offsets,
           stall_timeout, reserve_mb, duration, quiet, emulate) -> None:
    """Record a session from the helmet's devices (or, with --emulate, from the emulated helmet)
    until Ctrl-C, SIGTERM or --duration."""
    from h4lo.record.recorder import EXPECTED, Recorder, RecorderConfig
    from h4lo.record.status_page import StatusServer

    if emulate and (lidar or imu):
        raise H4loError("--emulate records the built-in emulated devices; leave out --lidar and --imu")
    if rss_listen:
        host, _ = gateway.parse_listen(rss_listen)
        if not gateway.is_loopback(host) and not rss_token:
            raise H4loError(f"--rss-listen {rss_listen}: binding beyond loopback needs --rss-token")
    if serve:
        host, _ = gateway.parse_listen(serve)
        if not gateway.is_loopback(host) and not serve_remote:
            raise H4loError(f"--serve {serve}: the status page binds to 127.0.0.1 unless --serve-remote is given")
    for value, option in ((imu_rate, "--imu-rate"), (reserve_mb, "--reserve-mb"), (duration, "--duration")):
        if value < 0:
            raise H4loError(f"{option} {value}: expected a number >= 0")
    if stall_timeout <= 0:
        raise H4loError(f"--stall-timeout {stall_timeout}: expected a number of seconds > 0")
    helmet = None
    if emulate:
        refuse_existing(out)  # before the walk is simulated
        helmet = emulated_helmet(duration)
        click.get_current_context().call_on_close(helmet.close)
        lidar, imu, rss_listen = str(helmet.lidar.link), str(helmet.imu.link), rss_listen or "127.0.0.1:0"
        click.echo(helmet.describe(), err=True)
    config = RecorderConfig(out=out, lidar=lidar, imu=imu, rss_listen=rss_listen, rss_token=rss_token, serve=serve,
                            name=name, express=express, imu_rate_hz=imu_rate, imu_offsets=imu_offsets,
                            stall_timeout_s=stall_timeout, reserve_mb=reserve_mb,
                            notes="recorded by h4lo record" + (f" from the emulated helmet ({helmet.about()})" if helmet else ""))
    server = StatusServer(serve, serve_remote) if serve else None  # ports are bound before the session exists
    try:
        recorder = Recorder(config)
    except BaseException:
        if server is not None:
            server.close()
        raise
    if helmet is not None:
        helmet.start(recorder.t0)  # the walk begins with the recording, on its clock
    recorder.start()
    if helmet is not None:
        helmet.connect(recorder.listener.address)
    if server is not None:
        server.start(recorder)

    def on_signal(signum, frame):
        recorder.stop_event.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if server is not None:
        click.echo(f"status page: {server.url}", err=True)
    started = time.monotonic()
    tty = sys.stderr.isatty()
    warned = False
    while not recorder.stop_event.wait(1.0):
        if not quiet:
            click.echo(("\r" if tty else "") + recorder.status_line(), err=True, nl=not tty)
        if not warned and time.monotonic() - started >= ANSWER_WAIT_S:
            warned = True
            for name, port, why in recorder.unanswered():
                click.echo(f"{chr(10) if tty else ''}warning: {name} on {port} has not answered yet (expected "
                           f"{EXPECTED[name]}; got {why}); still trying", err=True)
        if duration and time.monotonic() - started >= duration:
            break
    if tty and not quiet:
        click.echo("", err=True)
    try:
        messages = recorder.stop()
    except OSError as exc:
        raise H4loError(f"{out}: raw/ is complete but streams/ could not be written ({exc.strerror}); "
                        f"run 'h4lo check --repair {out}' when there is space") from None
    finally:
        if server is not None:
            server.close()
    for line in messages:
        click.echo(line)
    click.echo(f"{out}: recording {recorder.stop_reason}")
    for line in recorder.silent:  # a wrong port or a device without power: its stream is empty
        click.echo(f"error: {line}; its stream is empty (fault 'no_answer' in {out}/streams/drops.csv)", err=True)
    if recorder.stop_reason.startswith("disk full") or recorder.silent:
        sys.exit(1)


def emulated_helmet(duration: float):
    """The emulated helmet of ``--emulate``, on a simulated walk as long as the recording."""
    from h4lo.record.helmet import EmulatedHelmet, walk_minutes
    from h4lo.simulate import simulate_walk

    return EmulatedHelmet(simulate_walk(seed=0, floors=1, minutes=walk_minutes(duration)))


@click.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--json", "json_mode", is_flag=True, help="Print a JSON object.")
def replay(session: Path, json_mode: bool) -> None:
    """Decode raw/ again and check it matches streams/ exactly (exit 1 if not)."""
    opened = Session.open(session)
    problems = replay_session(opened)
    unchecked = other_decoders(opened)
    if json_mode:
        click.echo(json.dumps({"session": str(session), "identical": not problems, "differences": problems,
                               "not_checked": unchecked}))
    else:
        for line in problems:
            click.echo(line)
        for name, decoder in unchecked.items():
            click.echo(f"{name}: not checked (decoder {decoder!r} is not the recorder's)")
        click.echo(f"{session}: streams/ {'match' if not problems else 'differ from'} raw/")
    if problems:
        sys.exit(1)


@click.command("import-rss")
@click.argument("session", type=click.Path(path_type=Path))
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--format", "fmt", type=click.Choice(["csv", "ble-robot"]), required=True, help="Gateway log format.")
def import_rss(session: Path, file: Path, fmt: str) -> None:
    """Add a gateway log to SESSION's RSS (raw/ gets a copy; nothing recorded is overwritten)."""
    for line in import_rss_log(Session.open(session), file, fmt):
        click.echo(line)


def import_rss_log(session: Session, file: Path, fmt: str) -> list[str]:
    """Copy ``file`` to raw/rss-import-N and rebuild the rss stream from every RSS raw file.

    Every row of ``file`` is checked first: a bad one refuses the import with nothing written."""
    file = Path(file)
    if not file.is_file():
        raise H4loError(f"{file}: no such gateway log")
    suffix = next(s for s, f in IMPORT_FORMATS.items() if f == fmt)
    with session.locked():
        epoch0, notes = epoch_origin(session)
        reader = gateway.read_csv_log if fmt == "csv" else gateway.read_ble_robot_log
        rows = len(reader(file, epoch0).columns["t"])  # validate before touching the session
        data = file.read_bytes()
        raw_dir = session.resolve("raw")
        raw_dir.mkdir(exist_ok=True)
        imported = sorted(raw_dir.glob("rss-import-*"))
        for existing in imported:
            if existing.is_file() and existing.read_bytes() == data:
                raise H4loError(f"{file}: already imported into {session.path} as raw/{existing.name}")
        n = 1 + max([int(p.stem.split("-")[-1]) for p in imported if p.stem.split("-")[-1].isdigit()] or [0])
        target = session.resolve(f"raw/rss-import-{n}{suffix}")
        write_new(target, data)
        name, entry = "rss", session.streams().get("rss")
        if entry is not None and entry.get("decoder") != "gateway-jsonl":
            name, entry = "rss_gateway", session.streams().get("rss_gateway")
        entry = dict(entry or {"kind": "table", "file": f"streams/{name}.csv", "clock": "session", "raw": [],
                               "decoder": "gateway-jsonl"})
        entry["raw"] = list(entry.get("raw", [])) + [f"raw/{target.name}"]
        decoded = decode_rss(session, entry["raw"], epoch0)
        entry.pop("kind")
        session.write_table(name, decoded.content, overwrite=True, **entry)
    return notes + decoded.notes + [f"{file}: {rows} RSS samples copied to raw/{target.name}",
                                    f"{name}: now {len(decoded.content['t'])} rows from {len(entry['raw'])} raw file(s)"]
