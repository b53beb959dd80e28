"""Session flags, config errors, and the access-control example of docs/telemetry.md applied to
real sessions on loopback."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from locations import ROOT
from zenoh_loopback import Collector, connected, handled, loopback_endpoint, wait_for

from sli.runtime.telemetry import Telemetry
from sli.runtime.zenoh_session import (
    ZenohConfigError,
    ZenohOptions,
    add_zenoh_arguments,
    build_config,
    open_session,
    options_from_args,
)

DOCS = ROOT / "docs" / "telemetry.md"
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


def doc_block(marker: str) -> str:
    """The JSON5 block that follows `<!-- marker -->` in docs/telemetry.md."""
    found = re.search(rf"<!-- {marker} -->\s*```json5\n(.*?)```", DOCS.read_text(), re.DOTALL)
    assert found, f"docs/telemetry.md lost its {marker} block"
    return found.group(1)


def put_inputs(session: zenoh.Session, x: float) -> None:
    for topic, payload in (
        ("goal", {"x": x, "y": 0.0}),
        ("estop", {"stop": True, "reason": f"from {x}"}),
        ("pedestrians", {"tracks": [{"id": 1, "x": x, "y": 0, "vx": 0, "vy": 0}]}),
    ):
        publisher = session.declare_publisher(f"sli/tb2/{topic}")
        assert wait_for(lambda p=publisher: p.matching_status.matching)
        publisher.put(json.dumps(payload))
        publisher.undeclare()


# Key expressions that cover an input key: zenoh delivers a put on any of them to the input's
# subscriber, so neither the ACL nor the runtime may treat them as the input.
COVERING_KEYS = ("sli/tb2/go$*", "sli/tb2/est$*", "sli/tb2/*", "sli/**", "**")


def put_covering(session: zenoh.Session, payload: dict) -> None:
    """`payload` on every covering key expression, sent where zenoh would route it."""
    for key in COVERING_KEYS:
        publisher = session.declare_publisher(key)
        wait_for(lambda p=publisher: p.matching_status.matching, timeout=1.0)
        publisher.put(json.dumps(payload))
        publisher.undeclare()


def assert_only_the_operator_moves_the_robot(
    robot: zenoh.Session, operator: zenoh.Session, stranger: zenoh.Session
) -> None:
    with Telemetry(robot, "tb2", accept_goals=True) as tel:
        states = Collector()
        _sub = stranger.declare_subscriber("sli/tb2/state", states)
        assert wait_for(lambda: tel.listening("state"))
        # What reaches the robot's session at all, before the runtime's own key check.
        reached = Collector()
        _raw = robot.declare_subscriber("sli/tb2/goal", reached)

        put_inputs(stranger, 13.0)
        put_covering(stranger, {"x": 13.0, "y": 0.0})
        put_covering(stranger, {"stop": True, "reason": "stranger"})
        assert handled(stranger, "tb2")
        assert reached.messages == []  # the ACL itself dropped them
        assert tel.take_goal() is None
        assert tel.estop() == (False, "")
        assert tel.latest_tracks() is None

        put_inputs(operator, 7.0)
        assert wait_for(lambda: tel.latest_tracks() is not None)
        assert wait_for(lambda: tel.estop() == (True, "from 7.0"))
        assert tel.take_goal() == (7.0, 0.0, None)

        # A covering put releases nothing and sets no goal, the operator's included.
        for sender in (stranger, operator):
            put_covering(sender, {"stop": False, "reason": "released"})
            put_covering(sender, {"x": 13.0, "y": 0.0})
        assert handled(stranger, "tb2") and handled(operator, "tb2")
        assert tel.estop() == (True, "from 7.0")
        assert tel.take_goal() is None

        # Telemetry still flows to everyone, the stranger included.
        now = time.monotonic_ns()
        assert tel.publish_state(
            now, odom=None, command=(0.0, 0.0), beep=False, beep_prob=None,
            goal=None, safety="estop", reasons=["remote e-stop"],
        )  # fmt: skip

        # (the covering puts reached the stranger's own subscriber as well)
        def published() -> list[dict]:
            return [m for m in states.messages if m.get("schema") == "sli.state/1"]

        assert wait_for(published)
        assert published()[0]["safety"]["state"] == "estop"


def test_documented_acl_lets_only_the_operator_zid_send_inputs(tmp_path):
    config_file = tmp_path / "robot.json5"
    config_file.write_text(doc_block("acl-example"))
    endpoint = loopback_endpoint()
    # The documented file as is; only the listen endpoint moves to a free loopback port.
    robot = open_session(ZenohOptions(config_file=config_file, listen=(endpoint,), multicast=False))
    try:
        with (
            connected(endpoint, zid=STRANGER_ZID) as stranger,
            connected(endpoint, zid=OPERATOR_ZID) as operator,
        ):
            assert_only_the_operator_moves_the_robot(robot, operator, stranger)
    finally:
        robot.close()


def make_test_ca(directory: Path) -> None:
    """A CA and certificates for robot, operator and stranger (CN <who>.lab.example), valid for
    localhost / 127.0.0.1, made with the openssl command line."""

    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=directory, check=True, capture_output=True)

    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes")
    openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
            "-subj", "/CN=sli test CA")  # fmt: skip
    (directory / "leaf.ext").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    for who in ("robot", "operator", "stranger"):
        openssl("req", *ec, "-keyout", f"{who}.key", "-out", f"{who}.csr",
                "-subj", f"/CN={who}.lab.example")  # fmt: skip
        openssl("x509", "-req", "-in", f"{who}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                "-CAcreateserial", "-out", f"{who}.pem", "-days", "2",
                "-extfile", "leaf.ext")  # fmt: skip


def test_documented_mtls_acl_lets_only_the_operator_certificate_send_inputs(tmp_path):
    make_test_ca(tmp_path)
    moved = {"/etc/sli/tls/": f"{tmp_path}/"}

    def config(marker: str, name: str, **replace: str) -> Path:
        text = doc_block(marker)
        for old, new in (moved | replace).items():
            text = text.replace(old, new)
        path = tmp_path / name
        path.write_text(text)
        return path

    endpoint = loopback_endpoint().replace("tcp/127.0.0.1", "tls/localhost")
    robot_file = config("acl-mtls-example", "robot.json5")
    operator_file = config("laptop-mtls-example", "operator.json5")
    stranger_file = config("laptop-mtls-example", "stranger.json5", **{"operator.": "stranger."})
    robot = open_session(ZenohOptions(config_file=robot_file, listen=(endpoint,), multicast=False))
    sessions = [robot]
    try:
        for file in (operator_file, stranger_file):
            sessions.append(
                open_session(ZenohOptions(config_file=file, connect=(endpoint,), multicast=False))
            )
        assert wait_for(lambda: len(robot.info.peers_zid()) == 2), "a TLS peer did not connect"
        assert_only_the_operator_moves_the_robot(robot, sessions[1], sessions[2])
    finally:
        for session in reversed(sessions):
            session.close()
