"""Session flags, config errors, and the access-control example of docs/telemetry.md applied to
real sessions on loopback."""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

import pytest
import zenoh
from zenoh_loopback import Collector, connected, loopback_endpoint, wait_for

from sli.runtime.telemetry import Telemetry
from sli.runtime.zenoh_session import (
    ZenohConfigError,
    ZenohOptions,
    add_zenoh_arguments,
    build_config,
    open_session,
    options_from_args,
)

DOCS = Path(__file__).resolve().parents[1] / "docs" / "telemetry.md"
OPERATOR_ZID = "a1b2c3d4e5f60718"
STRANGER_ZID = "5eeeeeeeeeeeeee5"


def parse(*argv: str) -> ZenohOptions:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    return options_from_args(parser.parse_args(argv))


def setting(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


def test_flags_parse_into_options():
    options = parse(
        "--zenoh-config", "robot.json5",
        "--listen", "tcp/0.0.0.0:7447",
        "--connect", "tcp/10.0.0.2:7447",
        "--connect", "tcp/10.0.0.3:7447",
        "--no-multicast",
    )  # fmt: skip
    assert options == ZenohOptions(
        config_file=Path("robot.json5"),
        listen=("tcp/0.0.0.0:7447",),
        connect=("tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447"),
        multicast=False,
    )
    assert parse() == ZenohOptions()


def test_defaults_peer_mode_and_multicast_untouched():
    config = build_config(ZenohOptions())
    assert setting(config, "mode") == "peer"
    assert setting(config, "scouting/multicast/enabled") is None  # zenoh's default (on)
    assert setting(config, "connect/endpoints") == []


def test_flags_override_the_file_but_its_mode_stays(tmp_path):
    file = tmp_path / "z.json5"
    file.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/10.9.9.9:7447"] },'
        '  listen: { endpoints: ["tcp/10.9.9.9:7448"] } }'
    )
    config = build_config(
        ZenohOptions(config_file=file, connect=("tcp/127.0.0.1:7447",), multicast=False)
    )
    assert setting(config, "mode") == "client"
    assert setting(config, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert setting(config, "listen/endpoints") == ["tcp/10.9.9.9:7448"]  # no --listen given
    assert setting(config, "scouting/multicast/enabled") is False


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{ mode: "peer",', r"line 1, column \d+: expected"),
        ('{ mode: "flying" }', r"line 1, column \d+: unknown variant `flying`"),
        ("{ listn: {} }", r"line 1, column \d+: unknown field `listn`"),
    ],
)
def test_bad_config_file_is_one_line(tmp_path, text, message):
    file = tmp_path / "bad.json5"
    file.write_text(text)
    with pytest.raises(ZenohConfigError) as caught:
        build_config(ZenohOptions(config_file=file))
    text = str(caught.value)
    assert "\n" not in text and ".rs:" not in text
    assert text.startswith(f"zenoh config {file}: ")
    assert re.search(message, text), text


def test_missing_config_file(tmp_path):
    with pytest.raises(ZenohConfigError, match=r"missing\.json5: No such file"):
        build_config(ZenohOptions(config_file=tmp_path / "missing.json5"))


def test_malformed_endpoint_flag():
    with pytest.raises(ZenohConfigError, match=r"^--connect: .*<protocol>/<address>"):
        build_config(ZenohOptions(connect=("localhost",)))


def test_session_that_cannot_open_is_one_line():
    # 192.0.2.1 (TEST-NET-1) is not an address of this host, so nothing can listen on it.
    with pytest.raises(ZenohConfigError, match=r"^cannot open zenoh session: ") as caught:
        open_session(ZenohOptions(listen=("tcp/192.0.2.1:7447",), multicast=False))
    assert "\n" not in str(caught.value)


# ---- access control -------------------------------------------------------------------------


def acl_example() -> str:
    """The JSON5 block that follows the `acl-example` marker in docs/telemetry.md."""
    text = DOCS.read_text()
    block = re.search(r"<!-- acl-example -->\s*```json5\n(.*?)```", text, re.DOTALL)
    assert block, "docs/telemetry.md lost its ACL example"
    return block.group(1)


def test_documented_acl_lets_only_the_operator_send_inputs(tmp_path):
    config_file = tmp_path / "robot.json5"
    config_file.write_text(acl_example())
    endpoint = loopback_endpoint()
    # The documented file as is; only the listen endpoint moves to a free loopback port.
    robot = open_session(ZenohOptions(config_file=config_file, listen=(endpoint,), multicast=False))
    try:
        with (
            Telemetry(robot, "tb2", accept_goals=True) as tel,
            connected(endpoint, zid=STRANGER_ZID) as stranger,
            connected(endpoint, zid=OPERATOR_ZID) as operator,
        ):
            states = Collector()
            _sub = stranger.declare_subscriber("sli/tb2/state", states)
            assert wait_for(lambda: tel.listening("state"))

            def put_all(session: zenoh.Session, x: float) -> None:
                for topic, payload in (
                    ("goal", {"x": x, "y": 0.0}),
                    ("estop", {"stop": True, "reason": f"from {x}"}),
                    ("pedestrians", {"tracks": [{"id": 1, "x": x, "y": 0, "vx": 0, "vy": 0}]}),
                ):
                    publisher = session.declare_publisher(f"sli/tb2/{topic}")
                    assert wait_for(lambda p=publisher: p.matching_status.matching)
                    publisher.put(json.dumps(payload))
                    publisher.undeclare()

            put_all(stranger, 13.0)
            time.sleep(0.5)
            assert tel.take_goal() is None
            assert tel.estop() == (False, "")
            assert tel.latest_tracks() is None

            put_all(operator, 7.0)
            assert wait_for(lambda: tel.latest_tracks() is not None)
            assert wait_for(lambda: tel.estop() == (True, "from 7.0"))
            assert tel.take_goal() == (7.0, 0.0, None)

            # Telemetry still flows to everyone, the stranger included.
            now = time.monotonic_ns()
            assert tel.publish_state(
                now, odom=None, command=(0.0, 0.0), beep=False, beep_prob=None,
                goal=None, safety="estop", reasons=["remote e-stop"],
            )  # fmt: skip
            assert wait_for(lambda: states.messages)
            assert states.messages[0]["safety"]["state"] == "estop"
    finally:
        robot.close()
