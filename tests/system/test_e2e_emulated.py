"""`sli-runtime --robot kobuki` end to end on the digital twin: the real drivers on ptys, the
policy drives the simulated robot, telemetry flows, SIGTERM leaves the base at zero."""

from __future__ import annotations

import json
import math

from e2e_emulated import open_field_twin, runtime_on_twin, settled_base_control, wait_for

from sli.drivers.kobuki.codec import BaseControl, RequestExtra


def test_runtime_drives_the_twin_reports_and_stops_on_sigterm(tmp_path):
    twin = open_field_twin(tmp_path)
    stats = tmp_path / "stats.json"
    with runtime_on_twin(twin, "--duration", "40", "--stats-json", str(stats), goal="2,0") as run:
        run.wait_driving(timeout=20)
        # the handshake asked for versions and id before the first base control
        assert isinstance(twin.kobuki.commands()[0], RequestExtra)
        # the simulated robot moves under the policy's commands
        wait_for(lambda: math.hypot(*twin.pose()[:2]) > 0.3, 5, "the robot to move 0.3 m")

        # telemetry: the published odometry is the twin's pose (odometry frame = world here)
        wait_for(lambda: len(run.states) >= 10, 5, "state messages")
        state = run.states[-1]
        x, y, yaw = twin.pose()
        assert math.hypot(state["pose"]["x"] - x, state["pose"]["y"] - y) < 0.05
        assert abs(math.remainder(state["pose"]["yaw"] - yaw, math.tau)) < 0.05
        assert state["goal"]["x"] == 2.0 and state["goal"]["y"] == 0.0
        assert any(s["command"]["v"] > 0.05 for s in run.states)
        assert not any(r.startswith("device_disconnected") for r in state["safety"]["reasons"])

        assert run.driving(), "the base should still be driven before SIGTERM"
        code, err = run.terminate()
        assert code == 0, err
        assert "Traceback" not in err
        assert settled_base_control(twin.kobuki) == BaseControl(0, 0)
        # the simulated robot really stops: it decelerates, then stands still
        wait_for(lambda: twin.world.robot[3] == 0.0, 3, "the simulated robot to stand still")

    report = json.loads(stats.read_text())
    assert report["torch_imported"] is False
    assert report["ticks"] > 20  # the loop ran (how many depends on the machine's load)
    assert not any(r.startswith("device_disconnected") for r in report["stop_reasons"])
