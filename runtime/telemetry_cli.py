"""`sli-telemetry`: watch a running robot over zenoh.

    sli-telemetry [--robot-id ID] [zenoh flags] [--count N] [--timeout S] COMMAND

COMMAND is `state`, `stats` or `events` (one JSON line per message), `status` (ask the robot's
status queryable once and print the reply) or `watch` (a one-screen view, redrawn in place).
`--count N` stops after N messages (N redraws for `watch`); `--timeout S` stops after S seconds,
and for `status` is how long to wait for an answer (default 3 s).

Exit codes: 0 done (or interrupted), 1 nothing (or too little) arrived in time, 2 bad usage or
zenoh configuration.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import queue
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

import zenoh

from sli.options.numbers import integer, real
from sli.options.parser import OneLineParser
from sli.runtime.telemetry import check_robot_id, topic_key
from sli.runtime.telemetry_payloads import HEADER_KEYS
from sli.runtime.zenoh_session import (
    ZenohConfigError,
    add_zenoh_arguments,
    open_session,
    options_from_args,
)

PROG = "sli-telemetry"
STREAMS = ("state", "stats", "events")
DEFAULT_ROBOT_ID = "sim"
DEFAULT_STATUS_TIMEOUT = 3.0
MAX_TIMEOUT_S = 86400.0
STATUS_RETRY_S = 0.1
WATCH_REFRESH_S = 0.25
WATCH_EVENTS = 8
_INBOX_SIZE = 1024  # samples waiting for the printer; beyond that, the oldest news is dropped


class UsageError(Exception):
    """Bad input from the user: one line on stderr, exit code 2."""


def _robot_id(text: str) -> str:
    try:
        return check_robot_id(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog=PROG, description="Print live telemetry of an sli-runtime robot over zenoh."
    )
    parser.add_argument(
        "--robot-id",
        type=_robot_id,
        default=DEFAULT_ROBOT_ID,
        help=f"robot to watch: keys sli/<ID>/... (default {DEFAULT_ROBOT_ID})",
    )
    parser.add_argument(
        "--count", type=integer(1, 10**9), metavar="N", help="stop after N messages"
    )
    parser.add_argument(
        "--timeout",
        type=real(0, MAX_TIMEOUT_S, above=True, unit="s"),
        metavar="S",
        help="stop after S seconds (at most a day)",
    )
    add_zenoh_arguments(parser)
    parser.add_argument("command", choices=(*STREAMS, "status", "watch"))
    return parser


# ---- streams ----------------------------------------------------------------------------------


def _inbox() -> tuple[queue.Queue[Any], Callable[[Any], None]]:
    """A bounded queue and the zenoh callback that fills it without ever waiting."""
    inbox: queue.Queue[Any] = queue.Queue(_INBOX_SIZE)

    def put(item: Any) -> None:
        # The printer is behind: dropping the newest samples keeps what is shown in order.
        with contextlib.suppress(queue.Full):
            inbox.put_nowait(item)

    return inbox, put


def _deadline(timeout: float | None) -> float:
    return math.inf if timeout is None else time.monotonic() + timeout


def stream(
    session: zenoh.Session, key: str, count: int | None, timeout: float | None, out: TextIO
) -> int:
    inbox, put = _inbox()
    subscriber = session.declare_subscriber(key, lambda sample: put(_text(sample)))
    deadline = _deadline(timeout)
    received = 0
    try:
        while count is None or received < count:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            try:
                line = inbox.get(timeout=min(remaining, 1.0))
            except queue.Empty:
                continue
            out.write(line + "\n")
            out.flush()
            received += 1
    finally:
        subscriber.undeclare()
    if count is not None and received < count:
        print(
            f"{PROG}: {received} of {count} messages on {key} within {timeout:g} s", file=sys.stderr
        )
        return 1
    return 0


def _text(sample: zenoh.Sample) -> str:
    """A sample's payload as one line (the robot's JSON already is one)."""
    return " ".join(sample.payload.to_bytes().decode("utf-8", "replace").splitlines())


# ---- status -----------------------------------------------------------------------------------


def status(session: zenoh.Session, key: str, timeout: float, out: TextIO) -> int:
    # A query that no known queryable matches ends at once; ask again until the timeout, so a
    # robot that is still starting (or whose declaration is still on its way) gets its chance.
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        for reply in session.get(key, timeout=remaining):
            if reply.ok is None:
                error = reply.err.payload.to_string()
                print(f"{PROG}: {key} answered with an error: {error}", file=sys.stderr)
                return 1
            try:
                message = json.loads(reply.ok.payload.to_bytes())
            except ValueError:
                print(f"{PROG}: {key} answered with something that is not JSON", file=sys.stderr)
                return 1
            out.write(json.dumps(message, indent=2) + "\n")
            out.flush()
            return 0
        time.sleep(min(STATUS_RETRY_S, max(0.0, deadline - time.monotonic())))
    print(
        f"{PROG}: nobody answered on {key} within {timeout:g} s "
        "(is sli-runtime running with this --robot-id, and are the endpoints right?)",
        file=sys.stderr,
    )
    return 1


# ---- watch ------------------------------------------------------------------------------------


@dataclass
class WatchView:
    """What `watch` knows about the robot; `render` turns it into screen lines."""

    robot_id: str
    alive: bool | None = None  # None: no liveliness news yet
    state: dict[str, Any] | None = None
    state_arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=64))
    stats: dict[str, Any] | None = None
    events: deque[dict[str, Any]] = field(default_factory=lambda: deque(maxlen=WATCH_EVENTS))

    def take(self, topic: str, message: dict[str, Any], arrival: float) -> None:
        if topic == "state":
            self.state = message
            self.state_arrivals.append(arrival)
        elif topic == "stats":
            self.stats = message
        elif topic == "events":
            self.events.append(message)

    def render(self, now: float) -> list[str]:
        alive = {None: "alive: ?", True: "ALIVE", False: "GONE (liveliness lost)"}[self.alive]
        lines = [f"sli/{self.robot_id}  {alive}  {_state_rate(self.state_arrivals, now)}"]
        lines += _state_lines(self.state)
        lines += _stats_lines(self.stats)
        lines.append("events:")
        lines += [f"  {_event_line(event)}" for event in self.events] or ["  (none yet)"]
        return lines


def _state_rate(arrivals: Sequence[float], now: float) -> str:
    if not arrivals:
        return "no state yet"
    recent = [t for t in arrivals if now - t <= 1.0]
    return f"state {len(recent)} Hz, last {now - arrivals[-1]:.2f} s ago"


def _number(value: Any, spec: str) -> str:
    """A number formatted for the screen, or "-" where the robot sent null (or nothing)."""
    return (
        "-"
        if not isinstance(value, (int, float)) or isinstance(value, bool)
        else format(value, spec)
    )


def _state_lines(state: Mapping[str, Any] | None) -> list[str]:
    if state is None:
        return ["state:    (waiting)"]
    pose = state.get("pose") or {}
    velocity = state.get("velocity") or {}
    command = state.get("command") or {}
    goal = state.get("goal")
    safety = state.get("safety") or {}
    yaw = pose.get("yaw")
    yaw_deg = math.degrees(yaw) if isinstance(yaw, (int, float)) else None
    x, y = _number(pose.get("x"), "7.3f"), _number(pose.get("y"), "7.3f")
    v, w = _number(velocity.get("v"), "5.2f"), _number(velocity.get("omega"), "5.2f")
    cmd_v, cmd_w = _number(command.get("v"), "5.2f"), _number(command.get("omega"), "5.2f")
    goal_text = "none"
    if goal:
        distance = _number(state.get("distance_to_goal"), ".2f")
        goal_text = (
            f"({_number(goal.get('x'), '.2f')}, {_number(goal.get('y'), '.2f')})"
            f"  distance {distance} m"
        )
    reasons = ", ".join(safety.get("reasons") or [])
    return [
        f"pose:     x {x} m  y {y} m  yaw {_number(yaw_deg, '6.1f')}°",
        f"velocity: v {v} m/s  ω {w} rad/s   command v {cmd_v}  ω {cmd_w}",
        f"beep:     {'BEEP' if state.get('beep') else 'no'}"
        f"  p {_number(state.get('beep_prob'), '.2f')}",
        f"goal:     {goal_text}",
        f"safety:   {safety.get('state', '-')}" + (f"  ({reasons})" if reasons else ""),
    ]


def _timing(name: str, figures: Mapping[str, Any]) -> str:
    median, p99 = figures.get("median_ms"), figures.get("p99_ms")
    return f"{name} {_number(median, '.2f')}/{_number(p99, '.2f')}"


def _stats_lines(stats: Mapping[str, Any] | None) -> list[str]:
    if stats is None:
        return ["loop:     (no stats yet)"]
    scalars, timings = [], []
    for key, value in stats.items():
        if key in HEADER_KEYS:
            continue
        if isinstance(value, Mapping) and all(isinstance(v, Mapping) for v in value.values()):
            timings += [_timing(name, figures) for name, figures in value.items()]
        elif isinstance(value, Mapping):
            timings.append(_timing(key, value))
        else:
            scalars.append(f"{key} {value:.4g}" if isinstance(value, float) else f"{key} {value}")
    lines = [f"loop:     {'  '.join(scalars)}"]
    if timings:
        lines.append(f"ms (median/p99): {'  '.join(timings)}")
    return lines


def _event_line(event: Mapping[str, Any]) -> str:
    stamp = event.get("time")
    clock = (
        time.strftime("%H:%M:%S", time.localtime(stamp))
        if isinstance(stamp, (int, float))
        else "--:--:--"
    )
    details = " ".join(
        f"{key}={json.dumps(value, separators=(',', ':'))}"
        for key, value in event.items()
        if key not in HEADER_KEYS and key != "kind"
    )
    return f"{clock} {event.get('kind', '?')} {details}".rstrip()


def watch(
    session: zenoh.Session, robot_id: str, count: int | None, timeout: float | None, out: TextIO
) -> int:
    inbox, put = _inbox()
    entities = [
        session.declare_subscriber(
            topic_key(robot_id, topic),
            lambda sample, topic=topic: put((topic, sample.payload.to_bytes(), time.monotonic())),
        )
        for topic in STREAMS
    ]
    entities.append(
        session.liveliness().declare_subscriber(
            topic_key(robot_id, "alive"),
            lambda sample: put(("alive", sample.kind == zenoh.SampleKind.PUT, time.monotonic())),
            history=True,
        )
    )
    view = WatchView(robot_id)
    deadline = _deadline(timeout)
    frames = 0
    next_frame = time.monotonic()
    try:
        while (count is None or frames < count) and time.monotonic() < deadline:
            wait = max(0.0, min(next_frame, deadline) - time.monotonic())
            try:
                topic, value, arrival = inbox.get(timeout=wait)
                if topic == "alive":
                    view.alive = value
                else:
                    _take_json(view, topic, value, arrival)
            except queue.Empty:
                pass
            if time.monotonic() >= next_frame:
                out.write("\x1b[H\x1b[2J" + "\n".join(view.render(time.monotonic())) + "\n")
                out.flush()
                frames += 1
                next_frame += WATCH_REFRESH_S
    finally:
        for entity in entities:
            entity.undeclare()
    return 0


def _take_json(view: WatchView, topic: str, payload: bytes, arrival: float) -> None:
    try:
        message = json.loads(payload)
    except ValueError:
        return  # not ours: someone else publishing on the key
    if isinstance(message, dict):
        view.take(topic, message, arrival)


# ---- entry point ------------------------------------------------------------------------------


def run(args: argparse.Namespace, out: TextIO) -> int:
    try:
        session = open_session(options_from_args(args))
    except ZenohConfigError as err:
        raise UsageError(str(err)) from None
    try:
        if args.command in STREAMS:
            key = topic_key(args.robot_id, args.command)
            return stream(session, key, args.count, args.timeout, out)
        if args.command == "status":
            key = topic_key(args.robot_id, "status")
            return status(session, key, args.timeout or DEFAULT_STATUS_TIMEOUT, out)
        return watch(session, args.robot_id, args.count, args.timeout, out)
    finally:
        session.close()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args, sys.stdout)
    except UsageError as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:
        # The reader (e.g. `| head -1`) left: stop quietly, and keep Python's own flush at
        # exit from failing on the closed pipe.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
