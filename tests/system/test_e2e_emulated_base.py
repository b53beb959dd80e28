"""Base faults, and garbage on both links, while `sli-runtime --robot kobuki` drives the twin.

- Kobuki unplug: the loop keeps running, commands zero within 100 ms (seen in its published
  state: the unplugged base keeps its last command) and reports `device_disconnected:kobuki`;
  after replug the driver redoes the handshake and the robot drives again within 2 s, its
  odometry carried on.
- Garbage bytes, bad checksums and truncated frames on both links: no reconnect of the base, and
  the robot keeps (or is back to) driving.
"""

from __future__ import annotations

import math
import random
import time

from e2e_emulated import open_field_twin, report, runtime_on_twin, settled_base_control, wait_for

from sli.drivers.kobuki.codec import BaseControl, RequestExtra

DRIVE_AGAIN_WITHIN_S = 2.0


def _requests_after(run, t_ns: int) -> list[int]:
    return [
        t for t, c in run.twin.kobuki.received.copy() if t > t_ns and isinstance(c, RequestExtra)
    ]


def _zero_state_after(run, t_ns: int) -> int | None:
    """Loop stamp of the first published state after `t_ns` whose command is zero."""
    for state in list(run.states):
        if state["stamp_ns"] > t_ns and state["command"]["v"] == 0.0:
            return state["stamp_ns"]
    return None


def _longest_stop(run, t_ns: int) -> float:
    """Seconds of the longest run of zero commands after `t_ns`."""
    longest, since = 0, None
    for t, cmd in run.base_commands():
        if t <= t_ns:
            continue
        if cmd.speed == 0 and since is None:
            since = t
        elif cmd.speed != 0 and since is not None:
            longest, since = max(longest, t - since), None
    return longest / 1e9


def test_base_unplug_garbage_and_bad_checksums_while_driving(tmp_path):
    twin = open_field_twin(tmp_path)
    base, laser = twin.kobuki, twin.hokuyo
    with runtime_on_twin(twin, "--duration", "50") as run:
        run.wait_driving(timeout=20)

        # --- the base vanishes for 1 s
        unplug_at = time.monotonic_ns()
        base.unplug()
        reason = "device_disconnected:kobuki"
        wait_for(lambda: run.stop_events("stop_started", reason), 2, "device_disconnected")
        # nothing reaches an unplugged base; the loop's own command (its state) drops to zero
        wait_for(lambda: _zero_state_after(run, unplug_at), 1, "a zero command in the state")
        zero = (_zero_state_after(run, unplug_at) - unplug_at) / 1e9
        report("base unplug: the loop commands zero", zero)
        assert zero <= 0.1
        states_before = len(run.states)
        time.sleep(1.0)
        assert run.proc.poll() is None, "the runtime must keep running without its base"
        assert len(run.states) > states_before + 10, "the loop stopped publishing"
        assert run.states[-1]["safety"]["state"] == "stopped"
        assert reason in run.states[-1]["safety"]["reasons"]
        replug_at = time.monotonic_ns()
        base.replug()
        wait_for(lambda: _requests_after(run, replug_at), 3, "the handshake after replug")
        report("base replug: handshake", (_requests_after(run, replug_at)[0] - replug_at) / 1e9)
        again = run.latency_to(replug_at, moving=True, timeout=5.0)
        report("base replug: driving again", again)
        assert again <= DRIVE_AGAIN_WITHIN_S
        wait_for(lambda: run.stop_events("stop_cleared", reason), 2, "the stop to clear")
        assert unplug_at < replug_at
        # the same base came back: odometry kept the motion made while it was away
        wait_for(lambda: len(run.states) > 5, 1, "states")
        time.sleep(0.2)
        state = run.states[-1]
        x, y, _ = twin.pose()
        assert math.hypot(state["pose"]["x"] - x, state["pose"]["y"] - y) < 0.05

        # --- garbage and corrupted frames on both links
        run.wait_driving(timeout=5)
        faults_at = time.monotonic_ns()
        rng = random.Random(7)
        for _ in range(5):
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
            base.inject_garbage(junk + b"\xaa\x55\x4d" + junk[:10])  # a false header too
            laser.inject_garbage(junk.replace(b"\n", b"") + b"\n")
            time.sleep(0.05)
        base.corrupt_next(2, "checksum")
        time.sleep(0.1)
        base.corrupt_next(1, "truncate")
        laser.corrupt_scans(1)
        last_fault = time.monotonic_ns()
        time.sleep(0.5)
        assert not _requests_after(run, faults_at), "garbage must not cost the base its link"
        disconnects = run.stop_events("stop_started", reason)
        assert not [e for e in disconnects if e["stamp_ns"] > faults_at]
        wait_for(run.driving, DRIVE_AGAIN_WITHIN_S, "the robot to drive on after the garbage")
        report("garbage: longest stop", _longest_stop(run, faults_at))
        assert run.first_command_after(last_fault, moving=True) is not None

        code, err = run.terminate()
        assert code == 0, err
        assert settled_base_control(twin.kobuki) == BaseControl(0, 0)
