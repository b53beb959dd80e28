"""`sli-telemetry` as a separate process, subscribed over loopback to a Telemetry publisher that
runs in the test process."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from zenoh_loopback import CLI, cli_flags, listening, loopback_endpoint, wait_for

from sli.drivers.base import Odometry
from sli.runtime.telemetry import Telemetry

ROBOT = "cli1"


@pytest.fixture
def robot():
    """(telemetry publisher, endpoint the CLI connects to)."""
    endpoint = loopback_endpoint()
    with listening(endpoint) as session:
        telemetry = Telemetry(
            session, ROBOT, stats_hz=10.0, status=lambda: {"model": {"name": "compact"}}
        )
        yield telemetry, endpoint
        telemetry.close()


def tick(telemetry: Telemetry) -> None:
    """One 'loop tick' worth of telemetry."""
    now = time.monotonic_ns()
    telemetry.publish_state(
        now,
        odom=Odometry(1.0, -2.0, 0.25, 0.3, 0.0, now),
        command=(0.3, 0.0),
        beep=False,
        beep_prob=0.2,
        goal=(4.0, 2.0, None),
        safety="run",
    )
    telemetry.publish_stats(now, {"rate_hz": 60.0, "overruns": 0, "tick": {"median_ms": 1.5}})


class CliProcess:
    """sli-telemetry in a subprocess, its output read as it comes."""

    def __init__(self, endpoint: str, *args: str) -> None:
        self.proc = subprocess.Popen(
            [*CLI, "--robot-id", ROBOT, *cli_flags(endpoint), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.out: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.out.append(line)

    def run_while(self, action, timeout: float = 20.0) -> tuple[int, str, str]:
        """Call `action` at ~60 Hz until the process exits; (exit code, stdout, stderr)."""
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None:
            if time.monotonic() > deadline:
                self.proc.kill()
                pytest.fail(f"sli-telemetry did not finish; output so far: {''.join(self.out)}")
            action()
            time.sleep(1 / 60)
        return self.finish()

    def finish(self) -> tuple[int, str, str]:
        _, err = self.proc.communicate(timeout=10)
        self._reader.join(timeout=10)
        return self.proc.returncode, "".join(self.out), err


def lines(stdout: str) -> list[dict]:
    return [json.loads(line) for line in stdout.splitlines()]


def test_state_lines_from_a_separate_process(robot):
    telemetry, endpoint = robot
    code, out, err = CliProcess(endpoint, "--count", "5", "state").run_while(
        lambda: tick(telemetry)
    )
    assert code == 0, err
    states = lines(out)
    assert len(states) == 5
    assert {s["schema"] for s in states} == {"sli.state/1"}
    assert all(s["robot"] == ROBOT and s["pose"]["y"] == -2.0 for s in states)
    seqs = [s["seq"] for s in states]
    assert seqs == sorted(seqs) and len(set(seqs)) == 5


def test_stats_lines(robot):
    telemetry, endpoint = robot
    code, out, err = CliProcess(endpoint, "--count", "2", "stats").run_while(
        lambda: tick(telemetry)
    )
    assert code == 0, err
    stats = lines(out)
    assert [s["schema"] for s in stats] == ["sli.stats/1"] * 2
    assert stats[0]["rate_hz"] == 60.0 and stats[0]["tick"] == {"median_ms": 1.5}


def test_event_lines(robot):
    telemetry, endpoint = robot
    beeps = iter(range(1000))
    code, out, err = CliProcess(endpoint, "--count", "3", "events").run_while(
        lambda: telemetry.event("beep", prob=round(0.5 + next(beeps) / 1e4, 4))
    )
    assert code == 0, err
    events = lines(out)
    assert [e["kind"] for e in events] == ["beep"] * 3
    probs = [e["prob"] for e in events]
    assert probs == sorted(probs) and np.all(np.array(probs) >= 0.5)


def test_status_reply_printed(robot):
    telemetry, endpoint = robot
    cli = CliProcess(endpoint, "--timeout", "5", "status")
    code, out, err = cli.run_while(lambda: tick(telemetry))
    assert code == 0, err
    status = json.loads(out)
    assert status["schema"] == "sli.status/1" and status["robot"] == ROBOT
    assert status["runtime"] == {"model": {"name": "compact"}}
    assert status["last_stats"]["rate_hz"] == 60.0
    assert status["uptime_s"] > 0


def test_status_waits_for_a_robot_that_comes_up_late():
    endpoint = loopback_endpoint()
    cli = CliProcess(endpoint, "--timeout", "8", "status")
    time.sleep(1.0)  # the CLI is up, asking, and dialling an endpoint where nobody listens yet
    with listening(endpoint) as session, Telemetry(session, ROBOT):
        code, out, err = cli.run_while(lambda: None)
    assert code == 0, err
    assert json.loads(out)["robot"] == ROBOT


def test_status_without_answer_exits_1_with_one_line():
    code, out, err = CliProcess(loopback_endpoint(), "--timeout", "0.5", "status").finish()
    assert code == 1 and out == ""
    assert err.count("\n") == 1 and "nobody answered on sli/cli1/status within 0.5 s" in err


def test_too_few_messages_in_time_exits_1():
    code, _out, err = CliProcess(
        loopback_endpoint(), "--count", "2", "--timeout", "0.5", "state"
    ).finish()
    assert code == 1
    assert "0 of 2 messages on sli/cli1/state within 0.5 s" in err


def test_bad_zenoh_config_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "peer", scouting: { multicast: { enabled: "sometimes" } } }')
    code, out, err = CliProcess("tcp/127.0.0.1:1", "--zenoh-config", str(bad), "state").finish()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"sli-telemetry: zenoh config {bad}: line 1, column ")


def test_bad_robot_id_is_a_usage_error():
    proc = subprocess.run(
        [*CLI, "--robot-id", "sli/**", "state"], capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 2 and "robot id 'sli/**'" in proc.stderr


def test_watch_shows_state_stats_events_and_liveliness_loss(robot):
    telemetry, endpoint = robot
    cli = CliProcess(endpoint, "watch")

    def screen() -> str:
        frames = "".join(cli.out).split("\x1b[H\x1b[2J")
        return frames[-1] if frames else ""

    def ticking(predicate, timeout=15.0) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline or cli.proc.poll() is not None:
                return False
            tick(telemetry)
            time.sleep(1 / 60)
        return True

    assert ticking(lambda: "ALIVE" in screen() and "rate_hz 60" in screen()), "".join(cli.out)
    telemetry.event("safety", state="stop", previous="run", reasons=["bumper"])
    assert ticking(lambda: 'safety state="stop"' in screen()), screen()
    shown = screen()
    assert "sli/cli1  ALIVE" in shown
    assert "x   1.000 m  y  -2.000 m" in shown
    assert "goal:     (4.00, 2.00)  distance 5.00 m" in shown
    assert "safety:   run" in shown
    assert "tick 1.50/-" in shown
    telemetry.close()  # the token goes: watch must notice
    assert wait_for(lambda: "GONE" in screen(), timeout=10.0), screen()
    cli.proc.send_signal(signal.SIGINT)
    code, _out, err = cli.finish()
    assert code == 0 and "Traceback" not in err
