"""`sli-runtime --robot kobuki` as a subprocess against the digital twin, for end-to-end tests.

The twin (simulator + Kobuki and Hokuyo emulators on ptys) lives in the test process, so tests
inject faults while the loop runs and read, with host timestamps, every base-control command
the emulated base received. The runtime's telemetry is read over a real zenoh session on
loopback. Both processes stamp with CLOCK_MONOTONIC, so their times compare directly.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh
from zenoh_loopback import connected, loopback_endpoint

from sli.drivers.emulated import DigitalTwin
from sli.drivers.kobuki.codec import BaseControl
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.sim.geometry import Obstacles
from sli.sim.scenarios import custom_world

RUNTIME = (sys.executable, "-m", "sli.runtime.cli")
ROBOT_ID = "twin"
# Posts to the side of a straight 15 m run: the laser sees something, nothing is in the way.
POSTS = Obstacles(circles=[(2.0, 2.0, 0.3), (5.0, -2.5, 0.4), (8.0, 2.5, 0.3), (11.0, -2.0, 0.5)])


def open_field_twin(tmp_path: Path) -> DigitalTwin:
    """The robot at the origin facing +x, open ground ahead, no pedestrians."""
    world = custom_world(robot_pose=(0.0, 0.0, 0.0), goal=(15.0, 0.0), obstacles=POSTS)
    return DigitalTwin(world, kobuki_link=tmp_path / "kobuki", hokuyo_link=tmp_path / "hokuyo")


def wait_for(predicate: Callable[[], object], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.005)


def settled_base_control(base: KobukiEmulator, quiet_s: float = 0.1) -> BaseControl:
    """The last base control `base` received, once nothing has come for `quiet_s`: what a
    closed port wrote last may still be in the pty when its writer is gone."""

    def quiet() -> bool:
        received = base.received.copy()
        return not received or time.monotonic_ns() - received[-1][0] > quiet_s * 1e9

    wait_for(quiet, 3.0, "the base's line to go quiet")
    return base.commands(BaseControl)[-1]


@dataclass
class Run:
    """One runtime process against one twin, with its telemetry."""

    twin: DigitalTwin
    proc: subprocess.Popen
    events: list[dict]
    states: list[dict]
    # sli.tracks/1 messages, each with the twin's pedestrians and robot pose when it arrived
    tracked: list[tuple[dict, np.ndarray, tuple[float, float, float]]]

    # ----- what the base received -----

    def base_commands(self) -> list[tuple[int, BaseControl]]:
        """(receipt stamp ns, command) of every base-control frame, oldest first."""
        received = self.twin.kobuki.received.copy()  # one C call: atomic under the GIL
        return [(t, c) for t, c in received if isinstance(c, BaseControl)]

    def first_command_after(self, t_ns: int, moving: bool) -> int | None:
        """Stamp of the first base control after `t_ns` that moves (or is zero)."""
        for t, cmd in self.base_commands():
            if t > t_ns and (cmd.speed != 0) == moving:
                return t
        return None

    def driving(self) -> bool:
        """The base was commanded to move in the last 100 ms."""
        recent = [c for t, c in self.base_commands() if time.monotonic_ns() - t < 100_000_000]
        return bool(recent) and all(c.speed != 0 for c in recent)

    def wait_driving(self, timeout: float = 10.0) -> None:
        wait_for(self.driving, timeout, "the base to be driven")

    def latency_to(self, t_ns: int, moving: bool, timeout: float) -> float:
        """Seconds from `t_ns` to the first command after it that moves (or stops)."""
        what = "a moving command" if moving else "a zero command"
        wait_for(lambda: self.first_command_after(t_ns, moving) is not None, timeout, what)
        stamp = self.first_command_after(t_ns, moving)
        assert stamp is not None
        return (stamp - t_ns) / 1e9

    # ----- telemetry -----

    def stop_events(self, kind: str, reason: str) -> list[dict]:
        return [e for e in list(self.events) if e["kind"] == kind and e.get("reason") == reason]

    # ----- the end -----

    def terminate(self) -> tuple[int, str]:
        """SIGTERM; returns (exit code, stderr)."""
        self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=20)
        return self.proc.returncode, err


@contextmanager
def runtime_on_twin(
    twin: DigitalTwin, *extra: str, goal: str = "15,0", pedestrians: str | None = "none"
) -> Iterator[Run]:
    """Start the twin, then `sli-runtime --robot kobuki` on its ports with telemetry to this
    process (`pedestrians` None: without the flag, the robot's default); the process is killed
    at the end if the test did not terminate it."""
    flags = [] if pedestrians is None else ["--pedestrians", pedestrians]
    endpoint = loopback_endpoint()
    with ExitStack() as stack:
        stack.enter_context(twin)
        kobuki_port, hokuyo_port = twin.ports
        proc = subprocess.Popen(
            [*RUNTIME, "--robot", "kobuki", "--kobuki-port", kobuki_port,
             "--hokuyo-port", hokuyo_port, *flags, "--goal", goal,
             "--robot-id", ROBOT_ID, "--no-multicast", "--listen", endpoint, "--quiet", *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        stack.callback(_kill, proc)
        session = stack.enter_context(connected(endpoint))
        run = Run(twin, proc, [], [], [])
        for topic, sink in (("events", run.events), ("state", run.states)):
            sub = session.declare_subscriber(f"sli/{ROBOT_ID}/{topic}", _appender(sink))
            stack.callback(sub.undeclare)

        def tracked(sample: zenoh.Sample) -> None:
            message = json.loads(bytes(sample.payload.to_bytes()))
            run.tracked.append((message, twin.pedestrians(), twin.pose()))

        sub = session.declare_subscriber(f"sli/{ROBOT_ID}/pedestrians/tracked", tracked)
        stack.callback(sub.undeclare)
        # Telemetry is only sent once the runtime sees a matching subscriber: wait for that,
        # so that no event of the test is lost.
        wait_for(lambda: len(run.states) >= 3, 20, "the runtime's first state messages")
        time.sleep(0.2)
        yield run


def _appender(sink: list[dict]) -> Callable[[zenoh.Sample], None]:
    return lambda sample: sink.append(json.loads(bytes(sample.payload.to_bytes())))


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.communicate(timeout=10)


def report(name: str, seconds: float) -> None:
    """Measured figures go to the test log (pytest -s, or the captured output on failure)."""
    print(f"{name}: {seconds * 1000:.1f} ms")
