"""Bad numbers in the zenoh flags of `sli-runtime` and `sli-telemetry`, and in `sli-telemetry`'s
own options: one line and exit code 2 when parsed."""

from __future__ import annotations

import pytest
from refusals import parse_refused

from sli.runtime import cli, telemetry_cli

PARSERS = {"sli-runtime": cli.build_parser, "sli-telemetry": telemetry_cli.build_parser}
COMMAND = {"sli-runtime": [], "sli-telemetry": ["status"]}


@pytest.mark.parametrize("prog", PARSERS)
@pytest.mark.parametrize(
    "args",
    [
        ["--connect", "tcp/127.0.0.1:99999"],  # zenoh retried it for ever, without a word
        ["--connect", "tcp/127.0.0.1:0"],
        ["--connect", "tcp/127.0.0.1"],
        ["--connect", "udp/127.0.0.1:-1"],
        ["--listen", "tcp/127.0.0.1:65536"],
        ["--listen", "tls/0.0.0.0:http"],
    ],
)
def test_an_endpoint_without_a_valid_port_is_refused(capsys, prog, args):
    argv = [*args, *COMMAND[prog]]
    parse_refused(PARSERS[prog]().parse_args, argv, capsys, prog, args[0], "port")


@pytest.mark.parametrize(
    "endpoint", ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tls/robot.local:7447#iface=lo"]
)
def test_endpoints_with_a_port_are_taken_as_written(endpoint):
    args = cli.build_parser().parse_args(["--connect", endpoint, "--listen", "tcp/0.0.0.0:0"])
    assert args.connect == [endpoint] and args.listen == ["tcp/0.0.0.0:0"]


@pytest.mark.parametrize(
    "args",
    [
        ["--timeout", "nan"],
        ["--timeout", "1e9"],
        ["--timeout", "0"],
        ["--count", "0"],
        ["--count", "9" * 23],
    ],
)
def test_telemetry_refuses_a_bad_number(capsys, args):
    parser = telemetry_cli.build_parser()
    parse_refused(parser.parse_args, [*args, "status"], capsys, "sli-telemetry", args[0])
