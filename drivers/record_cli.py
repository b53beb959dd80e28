"""`sli-record`: record the robot's devices alone, import public logs, inspect recordings.

    sli-record [--kobuki-port PATH] [--hokuyo-port PATH] [--devices LIST] [--duration S] OUT.mcap
    sli-record import-bag IN.bag|ROS2_BAG OUT.mcap [--topic /scan]
    sli-record import-carmen IN.log[.gz] OUT.mcap
    sli-record info FILE.mcap

Recording runs the real drivers (nothing drives the base: it is held at zero) with their raw
taps on a Recorder in format 2 (the ROS 2 profile: `ros2 bag` and Foxglove read it, log times on
the UNIX epoch), and writes their readings as they change; SIGINT/SIGTERM (or --duration)
finish the file. Exit codes: 0 done, 2 bad arguments or input (one line on stderr, no output
file left behind), 1 the recording failed while running (what was flushed stays readable).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
import time
from pathlib import Path

from sli.drivers import recording_ros2
from sli.drivers.recording import ReadingsRecorder, Recorder
from sli.drivers.recording_format import RecordingError
from sli.options.numbers import real
from sli.options.parser import OneLineParser, add_duration_option

PROG = "sli-record"
DEVICES = ("kobuki", "hokuyo")
SUBCOMMANDS = ("import-bag", "import-carmen", "info")
POLL_S = 0.005  # readings are polled at 200 Hz: every Kobuki frame (50 Hz) and scan (40 Hz)
MAX_START_TIMEOUT_S = 60.0  # a device that has not answered in a minute will not


class UsageError(Exception):
    """Bad input: one line on stderr, exit code 2."""


def _record_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG,
        description="Record the Kobuki and Hokuyo (raw bytes and decoded readings) into an "
        "MCAP file until SIGINT/SIGTERM or --duration. Other commands: "
        "'sli-record import-bag IN.bag OUT.mcap', 'sli-record import-carmen IN.log OUT.mcap', "
        "'sli-record info FILE.mcap' (each with --help).",
    )
    p.add_argument("--kobuki-port", default="/dev/kobuki", metavar="PATH")
    p.add_argument("--hokuyo-port", default="/dev/hokuyo", metavar="PATH")
    p.add_argument(
        "--devices",
        default=",".join(DEVICES),
        metavar="LIST",
        help="which devices to record, comma-separated (default: kobuki,hokuyo)",
    )
    add_duration_option(p)
    p.add_argument(
        "--start-timeout",
        type=real(0, MAX_START_TIMEOUT_S, above=True, unit="s"),
        default=5.0,
        metavar="S",
        help="give up if a device has not answered within S seconds (default: 5, at most 60)",
    )
    p.add_argument("--quiet", action="store_true", help="no summary line at the end")
    p.add_argument("output", type=Path, metavar="OUT.mcap")
    return p


def _subcommand_parser(name: str) -> argparse.ArgumentParser:
    p = OneLineParser(prog=f"{PROG} {name}")
    if name == "import-bag":
        p.description = (
            "Import the sensor_msgs/LaserScan messages of a ROS 1 bag or a ROS 2 bag (its "
            "folder, or its .mcap / .db3 file)."
        )
        p.add_argument("input", type=Path, metavar="IN.bag|ROS2_BAG")
        p.add_argument("output", type=Path, metavar="OUT.mcap")
        p.add_argument("--topic", help="the LaserScan topic (default: the bag's only one)")
    elif name == "import-carmen":
        p.description = "Import the FLASER scans and their odometry of a CARMEN log."
        p.add_argument("input", type=Path, metavar="IN.log[.gz]")
        p.add_argument("output", type=Path, metavar="OUT.mcap")
    else:
        p.description = "Print a recording's topics, message counts and time span."
        p.add_argument("input", type=Path, metavar="FILE.mcap")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv and argv[0] in SUBCOMMANDS:
            args = _subcommand_parser(argv[0]).parse_args(argv[1:])
            return _run_subcommand(argv[0], args)
        return _record(_record_parser().parse_args(argv))
    except UsageError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2


# ------------------------------------------------------------------------------ recording


def _check_output(out: Path) -> None:
    if out.suffix != ".mcap":
        raise UsageError(f"output {out} must end in .mcap")
    if not out.parent.is_dir():
        raise UsageError(f"output directory {out.parent} does not exist")
    if out.exists() or out.is_symlink():
        raise UsageError(f"{out} exists; not overwriting a recording")


def _record(args: argparse.Namespace) -> int:
    devices = [d.strip() for d in args.devices.split(",") if d.strip()]
    unknown = sorted(set(devices) - set(DEVICES))
    if unknown or not devices:
        raise UsageError(f"--devices takes kobuki and/or hokuyo, got {args.devices!r}")
    _check_output(args.output)

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    meta = {"source": PROG, "devices": ",".join(devices)}
    if "kobuki" in devices:
        meta["kobuki_port"] = args.kobuki_port
    if "hokuyo" in devices:
        meta["hokuyo_port"] = args.hokuyo_port
    try:
        recorder = Recorder(args.output, metadata=meta, profile=recording_ros2.PROFILE)
    except RecordingError as e:
        raise UsageError(str(e)) from None
    session = DeviceSession(
        recorder,
        args.kobuki_port if "kobuki" in devices else None,
        args.hokuyo_port if "hokuyo" in devices else None,
    )
    try:
        session.start(args.start_timeout)
    except UsageError:
        session.close()
        with contextlib.suppress(RecordingError):
            recorder.close()
        args.output.unlink(missing_ok=True)  # a recording that never started is no recording
        raise
    started = time.monotonic()
    try:
        while not stop.wait(POLL_S):
            session.record_readings()
            if args.duration is not None and time.monotonic() - started >= args.duration:
                break
    finally:
        session.close()
    seconds = time.monotonic() - started
    stats = recorder.stats()
    try:
        recorder.close()
    except RecordingError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 1
    if not args.quiet:
        dropped = f", {stats.dropped} dropped" if stats.dropped else ""
        print(
            f"{PROG}: {args.output}: {stats.messages} messages, {seconds:.1f} s{dropped}",
            file=sys.stderr,
        )
    return 0


class DeviceSession:
    """The real drivers on their ports with their raw taps on `recorder`, and their readings
    written as they change (`record_readings`, called at a steady rate)."""

    def __init__(self, recorder: Recorder, kobuki_port: str | None, hokuyo_port: str | None):
        from sli.drivers.hokuyo.device import HokuyoDevice
        from sli.drivers.kobuki.driver import KobukiDriver

        self._readings = ReadingsRecorder(recorder)
        self.kobuki = (
            KobukiDriver(kobuki_port, raw_tap=recorder.raw_tap("kobuki")) if kobuki_port else None
        )
        self.hokuyo = (
            HokuyoDevice(hokuyo_port, raw_tap=recorder.raw_tap("hokuyo")) if hokuyo_port else None
        )

    def start(self, timeout_s: float) -> None:
        """Raise UsageError (one line) if a device does not answer within `timeout_s`."""
        from sli.drivers.kobuki.driver import KobukiError

        if self.hokuyo is not None:
            self.hokuyo.start()  # returns at once; set up runs while the Kobuki handshakes
        if self.kobuki is not None:
            try:
                self.kobuki.start(timeout_s)
            except KobukiError as e:
                raise UsageError(str(e)) from None
        if self.hokuyo is not None and not self.hokuyo.wait_streaming(timeout_s):
            status = self.hokuyo.status()
            why = f": {status.detail}" if status.detail else ""
            raise UsageError(f"no scans from the Hokuyo on {self.hokuyo.port}{why}")

    def record_readings(self) -> None:
        devices, counters = [], {}
        scan = odom = safety = None
        if self.kobuki is not None:
            odom, safety = self.kobuki.odometry(), self.kobuki.safety()
            devices.append(self.kobuki.device_status())
            link = self.kobuki.link()
            counters["kobuki"] = {**link.errors, "frames": link.frames, "connects": link.connects}
        if self.hokuyo is not None:
            scan = self.hokuyo.latest_scan()
            devices.append(self.hokuyo.device_status())
            status = self.hokuyo.status()
            counters["hokuyo"] = {**status.errors, "scans": status.scans}
        self._readings.update(
            time.monotonic_ns(),
            scan=scan,
            odometry=odom,
            safety=safety,
            devices=devices,
            counters=counters,
        )

    @property
    def scans_recorded(self) -> int:
        return self._readings.scans

    def close(self) -> None:
        for driver in (self.kobuki, self.hokuyo):
            if driver is not None:
                driver.close()


# ------------------------------------------------------------------------------ subcommands


def _run_subcommand(name: str, args: argparse.Namespace) -> int:
    from sli.drivers.importers import ImportFailed, import_carmen, import_ros_bag

    if name == "info":
        return _info(args.input)
    _check_output(args.output)
    try:
        if name == "import-bag":
            report = import_ros_bag(args.input, args.output, args.topic)
        else:
            report = import_carmen(args.input, args.output)
    except ImportFailed as e:
        raise UsageError(str(e)) from None
    print(f"{PROG}: {report.line()}", file=sys.stderr)
    return 0


def _info(path: Path) -> int:
    from sli.drivers.recording_reader import summarize

    try:
        summary = summarize(path)
    except RecordingError as e:
        raise UsageError(str(e)) from None
    state = "finished" if summary.finished else "cut short (replays up to the cut)"
    print(f"{summary.path}: {state}, {summary.duration_s:.3f} s")
    source = summary.metadata.get("sli.recording", {}).get("source")
    if source:
        print(f"source: {source}")
    width = max((len(t) for t in summary.topics), default=5)
    for topic, t in sorted(summary.topics.items()):
        kind = t.schema or t.encoding
        print(f"  {topic:<{width}}  {t.messages:>8} messages  {t.bytes:>11} bytes  {kind}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
