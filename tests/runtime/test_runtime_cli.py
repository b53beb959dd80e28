"""`sli-runtime` end to end: the simulated robot, the bundled model through onnxruntime, zenoh
telemetry to a session in another process over loopback, refusals, signals and failures."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import zenoh
from zenoh_loopback import connected, loopback_endpoint, wait_for

from sli.drivers.sim_robot import SimRobot
from sli.runtime import cli

RUNTIME = (sys.executable, "-m", "sli.runtime.cli")


def run_runtime(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*RUNTIME, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def test_fast_episodes_write_stats_without_torch(tmp_path):
    stats = tmp_path / "stats.json"
    result = run_runtime(
        "--robot", "sim", "--fast", "--episodes", "2", "--seed", "3", "--no-telemetry",
        "--quiet", "--stats-json", str(stats),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = json.loads(stats.read_text())
    assert [e["seed"] for e in report["episodes"]] == [3, 4]
    for episode in report["episodes"]:
        assert episode["outcome"] in {"success", "ped_collision", "obs_collision", "timeout"}
        assert 0 < episode["time_s"] <= 20.0 + 1.0  # 200 control steps of 0.1 s
    assert report["ticks"] > 60
    assert set(report["stages"]) == {"read", "observe", "infer", "arbitrate", "act", "publish"}
    assert report["torch_imported"] is False
    assert report["overruns"] == 0  # simulated time never runs late


@pytest.mark.parametrize(
    "args,message",
    [
        (["--model", "/nonexistent/model.onnx"], "model not found"),
        (["--goal", "1,nan"], "finite"),
        (["--goal", "1"], "x,y"),
        (["--interaction", "loud"], "--interaction"),
        (["--interaction", "sli:-1"], "--interaction: interaction parameters must be finite"),
        (["--rate", "0"], "--rate"),
        (["--beep-interval", "-1"], "--beep-interval"),
        (["--beep-interval", "nan"], "--beep-interval"),
        (["--beep-hysteresis", "0.7"], "--beep-threshold/--beep-hysteresis: hysteresis"),
        (["--robot", "kobuki", "--fast"], "--fast"),
        (["--robot", "kobuki", "--pedestrians", "sim"], "--pedestrians sim"),
        (["--leg-classifier", "sim"], "--leg-classifier needs --pedestrians laser"),
        (
            ["--pedestrians", "laser", "--leg-classifier", "/nonexistent.onnx"],
            "--leg-classifier: /nonexistent.onnx: cannot read it",
        ),
        (["--zenoh-config", "/nonexistent.json5"], "zenoh config"),
        (["--scan-timeout", "-1"], "--scan-timeout"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message):
    result = run_runtime("--duration", "1", "--quiet", *args, timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sli-runtime: "), result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stderr


def test_garbage_model_is_refused(tmp_path):
    model = tmp_path / "model.onnx"
    model.write_bytes(b"not an onnx model")
    result = run_runtime("--model", str(model), "--no-telemetry", "--duration", "1", timeout=60)
    assert result.returncode == 2
    assert "not a usable ONNX model" in result.stderr and "Traceback" not in result.stderr


class _Listener:
    """A session in this process that records the runtime's events and states."""

    def __init__(self, session: zenoh.Session, robot_id: str) -> None:
        self.events: list[dict] = []
        self.states: list[dict] = []
        self._subs = [
            session.declare_subscriber(
                f"sli/{robot_id}/events", lambda s: self.events.append(_json(s))
            ),
            session.declare_subscriber(
                f"sli/{robot_id}/state", lambda s: self.states.append(_json(s))
            ),
        ]

    def kinds(self) -> list[str]:
        return [e["kind"] for e in self.events]


def _json(sample: zenoh.Sample) -> dict:
    return json.loads(bytes(sample.payload.to_bytes()))


def _start_runtime(endpoint: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*RUNTIME, "--robot", "sim", "--quiet", "--robot-id", "t1", "--listen", endpoint,
         "--no-multicast", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip


def _finish(proc: subprocess.Popen) -> tuple[int, str]:
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    return proc.returncode, err


def test_sigterm_sends_zero_velocity_and_exits_0():
    endpoint = loopback_endpoint()
    proc = _start_runtime(endpoint)
    try:
        with connected(endpoint) as session:
            listener = _Listener(session, "t1")
            assert wait_for(lambda: len(listener.states) >= 10, timeout=30), "no state messages"
            # the simulated robot drives towards its goal: the command is not zero
            assert wait_for(lambda: listener.states[-1]["command"]["v"] > 0.0, timeout=10)
            code, err = _finish(proc)
            assert code == 0, err
            assert wait_for(lambda: "shutdown" in listener.kinds(), timeout=5)
        shutdown = next(e for e in listener.events if e["kind"] == "shutdown")
        assert shutdown["reason"] == "SIGTERM"
        assert shutdown["command"] == [0.0, 0.0]
    finally:
        proc.kill()


def test_estop_and_goals_over_zenoh():
    endpoint = loopback_endpoint()
    proc = _start_runtime(endpoint, "--accept-goals", "--max-goal-distance", "10")
    try:
        with connected(endpoint) as session:
            listener = _Listener(session, "t1")
            assert wait_for(lambda: len(listener.states) >= 5, timeout=30)

            session.put("sli/t1/goal", json.dumps({"x": 100.0, "y": 0.0}))
            assert wait_for(lambda: "goal_rejected" in listener.kinds(), timeout=5)
            rejected = next(e for e in listener.events if e["kind"] == "goal_rejected")
            assert "farther than" in rejected["reason"]
            goal_before = listener.states[-1]["goal"]
            assert goal_before is not None and goal_before["x"] != 100.0

            session.put("sli/t1/estop", json.dumps({"stop": True, "reason": "test"}))

            def stopped_by_estop() -> bool:
                state = listener.states[-1]
                return "estop" in state["safety"]["reasons"] and state["command"]["v"] == 0.0

            assert wait_for(stopped_by_estop, timeout=5)
            started = [e for e in listener.events if e["kind"] == "stop_started"]
            assert any(e["reason"] == "estop" for e in started)

            session.put("sli/t1/estop", json.dumps({"stop": False}))
            assert wait_for(lambda: "estop" not in listener.states[-1]["safety"]["reasons"], 5)
            code, err = _finish(proc)
            assert code == 0, err
    finally:
        proc.kill()


class _FailingRobot(SimRobot):
    """A simulated robot whose laser driver dies after a few ticks."""

    def __init__(self) -> None:
        super().__init__(scenario="random", seed=0)
        self.commands: list[tuple[float, float]] = []
        self.polls = 0

    def poll(self, now_ns: int) -> None:
        self.polls += 1
        if self.polls > 30:
            raise OSError("laser driver crashed")
        super().poll(now_ns)

    def set_velocity(self, v: float, omega: float) -> None:
        self.commands.append((v, omega))
        super().set_velocity(v, omega)


def test_exception_in_loop_stops_robot_then_exits_nonzero(monkeypatch, capsys):
    robot = _FailingRobot()
    monkeypatch.setattr(cli, "make_robot", lambda args, recorder=None: robot)
    code = cli.main(["--robot", "sim", "--fast", "--no-telemetry", "--quiet"])
    assert code == 1
    assert robot.commands[-1] == (0.0, 0.0)
    assert any(v > 0 for v, _ in robot.commands), "the robot never drove before the failure"
    err = capsys.readouterr().err
    assert "loop failed: OSError: laser driver crashed" in err and "Traceback" not in err


def test_realtime_loop_runs_or_counts_every_deadline(tmp_path):
    """60 Hz on real time for 2 s: every deadline of the clock is either run or counted as an
    overrun, however busy the machine (its jitter is benchmarks/loop.py's to measure)."""
    stats = tmp_path / "stats.json"
    start = time.monotonic()
    result = run_runtime(
        "--robot", "sim", "--duration", "2", "--no-telemetry", "--quiet",
        "--stats-json", str(stats),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = json.loads(stats.read_text())
    assert time.monotonic() - start >= 2.0
    # every deadline is either run or counted as an overrun
    assert report["ticks"] + report["overruns"] == pytest.approx(120, abs=2)
    assert report["ticks"] > 0


def test_bad_robot_id_is_a_usage_error():
    result = run_runtime("--robot-id", "a/b*", "--duration", "1", timeout=60)
    assert result.returncode == 2
    assert "--robot-id" in result.stderr and "Traceback" not in result.stderr


def test_replay_scenario_runs_real_trajectories(real_data, tmp_path):
    stats = tmp_path / "stats.json"
    result = run_runtime(
        "--robot", "sim", "--scenario", "replay", "--fast", "--episodes", "1", "--no-telemetry",
        "--quiet", "--trajectories", str(real_data / "pedestrians" / "biwi_eth.txt"),
        "--stats-json", str(stats),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert len(json.loads(stats.read_text())["episodes"]) == 1
    result = run_runtime("--robot", "sim", "--scenario", "replay", "--fast", "--no-telemetry")
    assert result.returncode == 2 and "--trajectories" in result.stderr
