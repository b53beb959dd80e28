"""`sli-runtime --record FILE.mcap`: the loop's side of a recording.

The drivers' raw bytes reach the recorder through their taps; this adds what the loop saw and
did each tick: the readings (when new), the command, the beep decision and the safety state
(decimated like the `state` telemetry) and every event, as JSON messages on `/sli/state` and
`/sli/events` (docs/recording.md lists the topics).
"""

from __future__ import annotations

from typing import Any

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan
from sli.drivers.recording import ReadingsRecorder, Recorder

STATE_TOPIC = "/sli/state"
EVENTS_TOPIC = "/sli/events"


class RunRecorder:
    def __init__(self, recorder: Recorder, state_hz: float = 30.0) -> None:
        self.recorder = recorder
        self._readings = ReadingsRecorder(recorder)
        self._state_period_ns = round(1e9 / state_hz)
        self._next_state_ns: int | None = None

    def tick(
        self,
        now_ns: int,
        *,
        scan: Scan | None,
        odometry: Odometry | None,
        safety: SafetyInputs,
        devices: list[DeviceStatus],
        command: tuple[float, float],
        stopped: bool,
        reasons: tuple[str, ...],
        beep: bool,
        beep_prob: float,
        goal: tuple[float, float, float | None] | None,
    ) -> None:
        self._readings.update(now_ns, scan=scan, odometry=odometry, safety=safety, devices=devices)
        if not beep and self._next_state_ns is not None and now_ns < self._next_state_ns:
            return
        self._next_state_ns = now_ns + self._state_period_ns
        state = {
            "command": {"v": command[0], "omega": command[1]},
            "stopped": stopped,
            "reasons": list(reasons),
            "beep": beep,
            "beep_prob": beep_prob if beep_prob == beep_prob else None,  # NaN is not JSON
            "goal": None if goal is None else list(goal),
        }
        self.recorder.write_message(STATE_TOPIC, now_ns, state)

    def event(self, now_ns: int, kind: str, details: dict[str, Any]) -> None:
        self.recorder.write_message(EVENTS_TOPIC, now_ns, {"kind": kind, **details})
