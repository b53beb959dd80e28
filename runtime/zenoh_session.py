"""Open zenoh sessions from the command-line flags that `sli-runtime` and `sli-telemetry` share.

Flags: `--zenoh-config FILE` (a zenoh JSON5 config), `--listen ENDPOINT` and `--connect ENDPOINT`
(repeatable; given, they replace the file's list of the same kind), `--no-multicast` (multicast
scouting off, for explicit-endpoint deployments and tests). The mode is `peer` unless the file
says otherwise. Every failure becomes a `ZenohConfigError` with a one-line message, which the
CLIs turn into exit code 2.
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass
from pathlib import Path

import zenoh

DEFAULT_MODE = "peer"


class ZenohConfigError(ValueError):
    """A zenoh configuration or session could not be set up; the message is one line."""


@dataclass(frozen=True)
class ZenohOptions:
    config_file: Path | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast: bool = True


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the shared zenoh flags to a CLI's parser (read them back with `options_from_args`)."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--zenoh-config", type=Path, metavar="FILE", help="zenoh JSON5 configuration file"
    )
    group.add_argument(
        "--listen",
        action="append",
        type=listen_endpoint,
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    group.add_argument(
        "--connect",
        action="append",
        type=connect_endpoint,
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable)",
    )
    group.add_argument(
        "--no-multicast",
        action="store_true",
        help="turn multicast scouting off (peers are then found only through the endpoints)",
    )


# Locators `<protocol>/<host>:<port>[?metadata][#config]` whose port zenoh needs.
_PORTED = ("tcp", "udp", "tls", "quic", "ws")


def _endpoint(text: str, lowest_port: int) -> str:
    protocol, _, address = text.partition("/")
    if protocol not in _PORTED:
        return text  # zenoh checks the rest (unixsock-stream/PATH, serial/...) when it opens
    host_port = re.split(r"[?#]", address, maxsplit=1)[0]
    _, colon, port = host_port.rpartition(":")
    if not colon or not port.isdigit() or not lowest_port <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(
            f"{text}: expected {protocol}/HOST:PORT with a port in {lowest_port}..65535"
        )
    return text


def listen_endpoint(text: str) -> str:
    """An argparse type: a listen endpoint; port 0 lets the system choose."""
    return _endpoint(text, 0)


def connect_endpoint(text: str) -> str:
    """An argparse type: an endpoint to connect to, with a real port."""
    return _endpoint(text, 1)


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    return ZenohOptions(
        config_file=args.zenoh_config,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        multicast=not args.no_multicast,
    )


def build_config(options: ZenohOptions) -> zenoh.Config:
    """The zenoh Config for `options`; raises ZenohConfigError with a one-line reason."""
    if options.config_file is None:
        config = zenoh.Config()
    else:
        try:
            config = zenoh.Config.from_file(str(options.config_file))
        except zenoh.ZError as err:
            raise ZenohConfigError(f"zenoh config {options.config_file}: {one_line(err)}") from None
    if json.loads(config.get_json("mode")) is None:
        _insert(config, "mode", DEFAULT_MODE, "mode")
    if options.listen:
        _insert(config, "listen/endpoints", list(options.listen), "--listen")
    if options.connect:
        _insert(config, "connect/endpoints", list(options.connect), "--connect")
    if not options.multicast:
        _insert(config, "scouting/multicast/enabled", False, "--no-multicast")
    return config


def open_session(options: ZenohOptions) -> zenoh.Session:
    """Open a session (its owner closes it); raises ZenohConfigError with a one-line reason."""
    config = build_config(options)
    try:
        return zenoh.open(config)
    except zenoh.ZError as err:
        raise ZenohConfigError(f"cannot open zenoh session: {one_line(err)}") from None


def _insert(config: zenoh.Config, key: str, value: object, flag: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as err:
        raise ZenohConfigError(f"{flag}: {one_line(err)}") from None


# zenoh's messages carry Rust source locations, serde debug wrappers and parser diagrams.
_SOURCE_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")
_SERDE_MESSAGE = re.compile(
    r'Message \{ msg: "(?P<msg>.*?)", location: '
    r"(?:Some\(Location \{ line: (?P<line>\d+), column: (?P<col>\d+) \}\)|None) \}"
)
_PARSER_POSITION = re.compile(r"^\s*-->\s*(?P<line>\d+):(?P<col>\d+)", re.MULTILINE)
_PARSER_REASON = re.compile(r"^\s*=\s*(?P<msg>.+)$", re.MULTILINE)


def one_line(err: BaseException) -> str:
    """A zenoh error as one readable line."""
    text = _SOURCE_LOCATION.sub("", str(err)).strip()
    serde = _SERDE_MESSAGE.search(text)
    if serde is not None:
        message, line, col = serde["msg"], serde["line"], serde["col"]
    elif (reason := _PARSER_REASON.search(text)) is not None:
        position = _PARSER_POSITION.search(text)
        message = reason["msg"]
        line, col = (position["line"], position["col"]) if position else (None, None)
    else:
        return " ".join(text.split()) or type(err).__name__
    return f"line {line}, column {col}: {message}" if line else message
