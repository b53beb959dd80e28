"""The MCAP recorder: layout, Foxglove schemas, thread safety, crash safety."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from locations import DATA
from mcap.reader import make_reader

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan
from sli.drivers.recording import ReadingsRecorder, Recorder, RecordingWriter
from sli.drivers.recording_format import (
    RAW_ENCODING,
    RecordingError,
    odometry_from_json,
    scan_from_json,
)
from sli.drivers.recording_reader import RecordingReader, summarize

FIXTURE = DATA / "emulated_turtlebot.mcap"


def _scan(stamp_ns: int, seed: int = 0) -> Scan:
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.05, 29.0, 1081).astype(np.float32)
    ranges[rng.random(1081) < 0.1] = np.nan
    angles = np.linspace(-2.356194, 2.356194, 1081).astype(np.float32)
    return Scan(ranges, angles, stamp_ns, 0.023, 30.0)


def _messages(path: Path) -> list:
    with RecordingReader(path) as reader:
        return list(reader.messages())


def test_readings_round_trip_with_foxglove_schemas(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    scan = _scan(5_000_000_000)
    odom = Odometry(1.5, -0.25, 0.75, 0.3, -0.1, 5_010_000_000)
    with Recorder(path, fsync=False) as rec:
        rec.write_scan(scan)
        rec.write_odometry(odom)
        rec.write_safety(SafetyInputs(bumper=2, battery_v=15.5, stamp_ns=5_020_000_000))
        rec.write_devices(5_030_000_000, [DeviceStatus("kobuki", True, "ok")], {"frames": 3})
        rec.write_message("/telemetry/state", 5_040_000_000, {"v": 0.2, "beep": False})

    with path.open("rb") as f:  # a finished file: the summary lists every channel and schema
        summary = make_reader(f).get_summary()
    assert summary is not None
    schemas = {s.name: s for s in summary.schemas.values()}
    assert {"foxglove.LaserScan", "foxglove.FrameTransform", "sli.Odometry"} <= set(schemas)
    assert schemas["foxglove.LaserScan"].encoding == "jsonschema"
    laser = json.loads(schemas["foxglove.LaserScan"].data)
    assert {"timestamp", "frame_id", "pose", "start_angle", "end_angle", "ranges"} <= set(
        laser["properties"]
    )
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == {"/scan", "/odom", "/tf", "/safety", "/devices", "/telemetry/state"}
    assert all(c.message_encoding == "json" for c in topics.values())

    by_topic = {m.channel.topic: m for m in _messages(path)}
    msg = json.loads(by_topic["/scan"].data)
    assert msg["timestamp"] == {"sec": 5, "nsec": 0}
    assert msg["ranges"].count(None) == int(np.isnan(scan.ranges).sum())
    back = scan_from_json(msg)
    assert np.array_equal(np.isnan(back.ranges), np.isnan(scan.ranges))
    ok = ~np.isnan(scan.ranges)
    assert np.allclose(back.ranges[ok], scan.ranges[ok], atol=1e-5)
    assert np.allclose(back.angles, scan.angles, atol=1e-6)
    assert back.stamp_ns == scan.stamp_ns and back.range_max == 30.0
    assert odometry_from_json(json.loads(by_topic["/odom"].data)) == odom
    tf = json.loads(by_topic["/tf"].data)
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("odom", "base_link")
    assert tf["rotation"]["z"] == pytest.approx(np.sin(0.375))
    assert json.loads(by_topic["/telemetry/state"].data) == {"v": 0.2, "beep": False}
    assert by_topic["/telemetry/state"].channel.schema == "sli.telemetry.state"


def test_raw_taps_from_many_threads_keep_every_byte_in_order(tmp_path: Path) -> None:
    path = tmp_path / "raw.mcap"
    rec = Recorder(path, fsync=False)
    taps = {name: rec.raw_tap(name) for name in ("kobuki", "hokuyo")}
    per_thread = 2000

    def feed(device: str, direction: str) -> None:
        tap = taps[device]
        for i in range(per_thread):
            tap(direction, time.monotonic_ns(), f"{device}{direction}{i:05d}".encode())

    threads = [threading.Thread(target=feed, args=(d, x)) for d in taps for x in ("rx", "tx")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    rec.close()
    assert rec.stats().dropped == 0
    seen: dict[str, list[bytes]] = {}
    for m in _messages(path):
        assert m.channel.encoding == RAW_ENCODING and m.channel.schema == ""
        seen.setdefault(m.channel.topic, []).append(m.data)
        meta = m.channel.metadata
        assert meta["protocol"] == {"kobuki": "kobuki", "hokuyo": "scip2"}[meta["device"]]
    assert sorted(seen) == ["/hokuyo/raw/rx", "/hokuyo/raw/tx", "/kobuki/raw/rx", "/kobuki/raw/tx"]
    for topic, chunks in seen.items():
        _, device, _, direction = topic.split("/")
        assert chunks == [f"{device}{direction}{i:05d}".encode() for i in range(per_thread)]


def test_tap_refuses_unknown_device_and_direction(tmp_path: Path) -> None:
    with Recorder(tmp_path / "t.mcap", fsync=False) as rec:
        with pytest.raises(ValueError, match="protocol"):
            rec.raw_tap("lidar2")
        assert rec.raw_tap("lidar2", protocol="scip2") is not None
        with pytest.raises(ValueError, match="rx or tx"):
            rec.raw_tap("kobuki")("up", 1, b"x")
        with pytest.raises(ValueError):
            rec.write_message("/x", 1, {"bad": float("nan")})  # JSON has no NaN


def test_open_file_is_readable_within_the_flush_interval(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    rec = Recorder(path, flush_interval_s=0.2)
    try:
        tap = rec.raw_tap("kobuki")
        for i in range(50):
            tap("rx", 1_000 + i, bytes([i]) * 81)
        time.sleep(0.6)
        live = summarize(path)  # read while the recorder still holds the file
        assert not live.finished and live.truncated
        assert live.topics["/kobuki/raw/rx"].messages == 50
    finally:
        rec.close()
    assert summarize(path).finished


def test_recordings_are_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "once.mcap"
    Recorder(path, fsync=False).close()
    with pytest.raises(RecordingError, match="exists"):
        Recorder(path)
    with pytest.raises(RecordingError, match="cannot create"):
        Recorder(tmp_path / "no-such-dir" / "x.mcap")


def test_a_stalled_disk_drops_and_counts_instead_of_growing(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "q.mcap", fsync=False, max_queued_bytes=10_000)
    gate = threading.Event()
    rec._submit(1, lambda _w: gate.wait(5))  # hold the writer thread like a stuck disk
    time.sleep(0.1)
    tap = rec.raw_tap("hokuyo")
    for i in range(100):
        tap("rx", i, b"x" * 1000)
    assert rec.stats().dropped >= 90
    gate.set()
    rec.close()
    assert summarize(tmp_path / "q.mcap").topics["/hokuyo/raw/rx"].messages <= 10


def test_readings_recorder_writes_only_what_changed(tmp_path: Path) -> None:
    path = tmp_path / "changes.mcap"
    with Recorder(path, fsync=False) as rec:
        readings = ReadingsRecorder(rec, period_s=1.0)
        scan = _scan(1_000)
        safe = SafetyInputs(battery_v=15.7, stamp_ns=1_000)
        dev = [DeviceStatus("hokuyo", True, "streaming")]
        for tick in range(100):  # 100 ticks at 100 Hz over one unchanged scan
            now = 2_000 + tick * 10_000_000
            odom = Odometry(0.01 * (tick // 2), 0, 0, 0, 0, 1_000 + (tick // 2))
            readings.update(now, scan=scan, odometry=odom, safety=safe, devices=dev)
        readings.update(1_100_000_000, safety=SafetyInputs(bumper=1, battery_v=15.7, stamp_ns=5))
    topics = summarize(path).topics
    assert topics["/scan"].messages == 1
    assert topics["/odom"].messages == 50  # a new stamp every other tick
    assert topics["/safety"].messages == 2  # the first, then the bumper
    assert topics["/devices"].messages == 1  # once a second


def test_truncated_copies_replay_a_growing_prefix() -> None:
    data = FIXTURE.read_bytes()
    whole = _messages(FIXTURE)
    counts = []
    for cut in (len(data) // 8, len(data) // 3, len(data) // 2, len(data) - 100, len(data) - 20):
        copy = FIXTURE.parent / f".cut-{cut}.mcap"
        try:
            copy.write_bytes(data[:cut])
            with RecordingReader(copy) as reader:
                part = list(reader.messages())
                assert reader.truncated and not reader.finished
        finally:
            copy.unlink()
        assert [(m.channel.topic, m.log_time_ns, m.data) for m in part] == [
            (m.channel.topic, m.log_time_ns, m.data) for m in whole[: len(part)]
        ]
        counts.append(len(part))
    assert counts == sorted(counts) and counts[0] > 0 and counts[-1] == len(whole)


def test_not_a_recording_is_refused(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"PK\x03\x04 not mcap at all")
    with pytest.raises(RecordingError, match="not an MCAP"):
        RecordingReader(junk)
    with pytest.raises(RecordingError, match="cannot read"):
        RecordingReader(tmp_path / "missing.mcap")


_WRITER = textwrap.dedent(
    """
    import sys, time
    from sli.drivers.recording import Recorder
    rec = Recorder(sys.argv[1], flush_interval_s=0.2)
    tap = rec.raw_tap("kobuki")
    i = 0
    while True:
        tap("rx", time.monotonic_ns(), i.to_bytes(4, "little") * 20)
        i += 1
        if i == 200:
            print("running", flush=True)
        time.sleep(0.002)
    """
)


def test_a_killed_writer_leaves_a_file_that_replays_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "running"
        time.sleep(1.0)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(5)
    assert proc.returncode == -signal.SIGKILL
    with RecordingReader(path) as reader:
        data = [m.data for m in reader.messages()]
        assert reader.truncated and not reader.finished
    assert len(data) >= 200  # at least what was written 1 s before the kill, flushed at 0.2 s
    assert data == [i.to_bytes(4, "little") * 20 for i in range(len(data))]


def test_writer_refuses_negative_times(tmp_path: Path) -> None:
    writer = RecordingWriter(tmp_path / "neg.mcap", fsync=False)
    with pytest.raises(ValueError, match="before the epoch"):
        writer.write_raw("kobuki", "rx", -1, b"x", "kobuki")
    writer.close()
    assert os.path.getsize(tmp_path / "neg.mcap") > 0
