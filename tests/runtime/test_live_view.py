"""`sli-runtime --foxglove`: the live view seen from a plain WebSocket client speaking Foxglove's
protocol, its messages decoded with rosbags' own Jazzy store; bound to loopback by default."""

from __future__ import annotations

import json
import signal
import socket
import struct
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from locations import ROOT
from rosbags.typesys import Stores, get_typestore
from websockets.sync.client import connect

from sli.drivers.base import Odometry, Scan
from sli.runtime import live_view
from sli.runtime.live_view import LiveView
from sli.runtime.ros2.options import OutputSettings

STORE = get_typestore(Stores.ROS2_JAZZY)
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # the opcode of a binary message frame
Y2020 = 1_577_836_800
TOPICS_SHOWN = ("/scan", "/odom", "/tf", "/cmd_vel", "/sli/people", "/sli/people_markers",
                "/sli/beep", "/sli/sensor_map")  # fmt: skip


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def advertised(ws) -> dict[str, dict]:
    """topic -> channel, from the server's first messages."""
    while True:
        message = json.loads(ws.recv(timeout=30))
        if message["op"] == "advertise":
            return {channel["topic"]: channel for channel in message["channels"]}


def receive(ws, subscriptions: dict[int, str], wanted: int) -> dict[str, list[bytes]]:
    """Message payloads by topic until every subscribed topic has `wanted` of them."""
    payloads: dict[str, list[bytes]] = {topic: [] for topic in subscriptions.values()}
    deadline = time.monotonic() + 60
    while any(len(p) < wanted for p in payloads.values()):
        assert time.monotonic() < deadline, {t: len(p) for t, p in payloads.items()}
        frame = ws.recv(timeout=30)
        if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
            subscription, _log_time = struct.unpack_from("<IQ", frame, 1)
            payloads[subscriptions[subscription]].append(frame[13:])
    return payloads


def test_foxglove_sees_scan_tf_and_map_of_the_running_robot():
    port = free_port()
    runtime = subprocess.Popen(
        [sys.executable, "-m", "sli.runtime.cli", "--robot", "sim", "--scenario", "circular",
         "--no-telemetry", "--duration", "60", "--foxglove", "--foxglove-port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert runtime.stdout is not None
        assert runtime.stdout.readline().strip() == f"Foxglove live view: ws://127.0.0.1:{port}"
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as ws:
            channels = advertised(ws)
            assert set(channels) == set(TOPICS_SHOWN)
            scan_channel = channels["/scan"]
            assert (scan_channel["encoding"], scan_channel["schemaEncoding"]) == ("cdr", "ros2msg")
            assert scan_channel["schemaName"] == "sensor_msgs/msg/LaserScan"
            subscriptions = {1: "/scan", 2: "/tf", 3: "/sli/sensor_map"}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": channels[topic]["id"]} for i, topic in subscriptions.items()
            ]}))  # fmt: skip
            payloads = receive(ws, subscriptions, wanted=2)
    finally:
        runtime.send_signal(signal.SIGINT)
        _out, err = runtime.communicate(timeout=60)
    assert runtime.returncode == 0, err
    scan = STORE.deserialize_cdr(payloads["/scan"][-1], "sensor_msgs/msg/LaserScan")
    assert scan.header.frame_id == "laser" and scan.header.stamp.sec > Y2020
    ranges = np.asarray(scan.ranges)
    assert np.isposinf(ranges).any()  # no return in the open: +inf, which Foxglove does not draw
    assert np.isfinite(ranges).any()
    tf = STORE.deserialize_cdr(payloads["/tf"][-1], "tf2_msgs/msg/TFMessage")
    assert [x.child_frame_id for x in tf.transforms] == ["base_footprint", "base_link", "laser"]
    grid = STORE.deserialize_cdr(payloads["/sli/sensor_map"][-1], "nav_msgs/msg/OccupancyGrid")
    assert (grid.info.width, grid.info.height, grid.header.frame_id) == (48, 48, "base_link")


def _listening_addresses(port: int) -> set[str]:
    """Local IPv4 addresses of the sockets listening on `port` (Linux /proc/net/tcp)."""
    addresses = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(":")
        if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
            addresses.add(socket.inet_ntoa(struct.pack("<I", int(address, 16))))
    return addresses


def test_listens_on_loopback_only_and_encodes_nothing_unwatched():
    port = free_port()
    with LiveView(OutputSettings(), port=port) as view:  # the default host
        assert _listening_addresses(port) == {"127.0.0.1"}
        calls = []
        view.outputs._put = lambda sink, msg: calls.append(sink.typename)  # type: ignore[method-assign]
        now = time.monotonic_ns()
        angles = np.linspace(-2.0, 2.0, 5, dtype=np.float32)
        scan = Scan(np.ones(5, np.float32), angles, now, 0.02, 30.0)
        view.publish(now, scan=scan, odom=Odometry(0.0, 0.0, 0.0, 0.0, 0.0, now), tracks=None,
                     command=(0.0, 0.0), beep=True, sensor_map=np.ones((48, 48), np.float32),
                     resolution=0.125)  # fmt: skip
        assert calls == []


def test_a_port_in_use_is_one_line_exit_2():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run(
            [sys.executable, "-m", "sli.runtime.cli", "--robot", "sim", "--no-telemetry",
             "--duration", "1", "--foxglove", "--foxglove-port", str(port)],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert f"Foxglove live view on 127.0.0.1:{port}" in result.stderr


def test_the_named_requirement_is_the_extra():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["optional-dependencies"][live_view.EXTRA] == [live_view.REQUIREMENT]


def test_without_foxglove_sdk_the_flag_names_the_extra():
    # `sys.modules[name] = None` is how Python itself marks a module as not importable
    code = (
        "import sys; sys.modules['foxglove'] = None; from sli.runtime.cli import main; "
        "sys.exit(main(['--robot', 'sim', '--no-telemetry', '--duration', '1', '--foxglove']))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "sli-runtime: --foxglove needs foxglove-sdk, the `live` extra: "
        "pip install 'foxglove-sdk>=0.30'"
    )


def test_another_address_than_loopback_is_warned_about():
    host, port = "0.0.0.0", free_port()
    runtime = subprocess.run(
        [sys.executable, "-m", "sli.runtime.cli", "--robot", "sim", "--fast", "--duration", "1",
         "--no-telemetry", "--quiet", "--foxglove", "--foxglove-host", host,
         "--foxglove-port", str(port)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert runtime.returncode == 0, runtime.stderr
    assert f"the Foxglove live view on {host} has no access control" in runtime.stderr
