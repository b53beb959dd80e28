"""`sli-runtime --record FILE.mcap`: the loop's side of a recording.

The drivers' raw bytes reach the recorder through their taps; this adds what the loop saw and
did each tick: the readings (when new), the command, the beep decision and the safety state
(decimated like the `state` telemetry), every event, and the tracks it used with the legs they
came from, as JSON messages on `/sli/state`, `/sli/events` and `/sli/tracks`. In the ROS 2
profile (format 2, what `sli-runtime` writes) it also records, as ROS 2 messages: the commanded
`/cmd_vel`, `/sli/beep`, the goal on `/goal`, the tracks the policy saw on `/sli/people` and
`/sli/people_markers`, the sensor map on `/sli/sensor_map`, and the laser's mount on
`/tf_static` (docs/recording.md lists the topics).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sli.drivers import recording_ros2 as ros2
from sli.drivers import ros2_messages as msgs
from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan, Tracks
from sli.drivers.recording import ReadingsRecorder, Recorder
from sli.runtime.laser import LaserSettings
from sli.runtime.telemetry import RateLimiter
from sli.runtime.telemetry_payloads import tracks_fields

STATE_TOPIC = "/sli/state"
EVENTS_TOPIC = "/sli/events"
TRACKS_TOPIC = "/sli/tracks"
PEOPLE_HZ = 10.0
MAP_HZ = 2.0


class RunRecorder:
    def __init__(
        self,
        recorder: Recorder,
        state_hz: float = 30.0,
        laser: LaserSettings | None = None,
        pedestrian_radius: float = 0.3,
    ) -> None:
        self.recorder = recorder
        self._readings = ReadingsRecorder(recorder)
        self._state_period_ns = round(1e9 / state_hz)
        self._next_state_ns: int | None = None
        self._laser = laser or LaserSettings()
        self._radius = pedestrian_radius
        self._ros2 = bool(recorder.profile)
        self._people = RateLimiter(PEOPLE_HZ)
        self._maps = RateLimiter(MAP_HZ)
        self._tracks_ns: int | None = None
        self._goal: tuple[float, float, float | None] | None = None
        self._static_written = False
        self._tracks_stamp: int | None = None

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
        tracks: Tracks | None = None,
        sensor_map: np.ndarray | None = None,
        resolution: float = 0.125,
    ) -> None:
        self._readings.update(now_ns, scan=scan, odometry=odometry, safety=safety, devices=devices)
        if self._ros2:
            self._ros2_outputs(now_ns, goal, tracks, sensor_map, resolution)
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
        if self._ros2:
            self.recorder.write_ros2(ros2.TOPIC_CMD_VEL, now_ns, msgs.twist(*command))
            self.recorder.write_ros2(ros2.TOPIC_BEEP, now_ns, msgs.boolean(beep))

    def _ros2_outputs(
        self,
        now_ns: int,
        goal: tuple[float, float, float | None] | None,
        tracks: Tracks | None,
        sensor_map: np.ndarray | None,
        resolution: float,
    ) -> None:
        rec, epoch = self.recorder, self.recorder.epoch_ns(now_ns)
        if not self._static_written:
            self._static_written = True
            laser = self._laser
            rec.write_ros2(
                ros2.TOPIC_TF_STATIC, now_ns,
                ros2.static_transforms(epoch, laser.frame_id, laser.mount),
            )  # fmt: skip
        if goal is not None and goal != self._goal:
            self._goal = goal
            rec.write_ros2(ros2.TOPIC_GOAL, now_ns, ros2.goal_message(goal, epoch))
        if tracks is not None and tracks.stamp_ns != self._tracks_ns and self._people.due(now_ns):
            self._tracks_ns = tracks.stamp_ns
            stamp = rec.epoch_ns(tracks.stamp_ns)
            rec.write_ros2(ros2.TOPIC_PEOPLE, now_ns, msgs.people(tracks, stamp))
            markers = msgs.people_markers(tracks, stamp, self._radius)
            rec.write_ros2(ros2.TOPIC_PEOPLE_MARKERS, now_ns, markers)
        if sensor_map is not None and self._maps.due(now_ns):
            grid = msgs.occupancy_grid(sensor_map, resolution, epoch)  # copies the map
            rec.write_ros2(ros2.TOPIC_SENSOR_MAP, now_ns, grid, size=sensor_map.size)

    def tracks(
        self, now_ns: int, tracks: Tracks | None, legs: np.ndarray | None, source: str
    ) -> None:
        """The tracks the loop used, each time they change (a new stamp)."""
        if tracks is None or tracks.stamp_ns == self._tracks_stamp:
            return
        self._tracks_stamp = tracks.stamp_ns
        self.recorder.write_message(TRACKS_TOPIC, now_ns, tracks_fields(tracks, legs, source))

    def event(self, now_ns: int, kind: str, details: dict[str, Any]) -> None:
        self.recorder.write_message(EVENTS_TOPIC, now_ns, {"kind": kind, **details})
