"""The runtime as a ROS 2 node over zenoh (`sli-runtime --ros2`, docs/ros2.md).

Publishes `/scan`, `/odom`, `/tf`, `/cmd_vel` (as commanded), `/sli/people` and
`/sli/people_markers` (the tracks the policy sees), `/sli/beep` and `/sli/sensor_map`;
subscribes to `/goal_pose` (honoured only with `accept_goals`) and `/people` (tracks from an
external tracker, used with `--pedestrians ros2`). Topics are relative, so a namespace moves
them all but `/tf`.

Like the telemetry, the loop-thread side never waits: rate limits come first, nothing is
encoded for a topic nobody subscribes to, publishers DROP under congestion, and inputs arrive
on zenoh's threads into a mailbox. A refused input becomes an event that the loop reports
(`pop_events`), at most `INPUT_EVENTS_HZ` per input (`telemetry.EventBudget`).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from sli.drivers import ros2_messages as m
from sli.drivers import ros2_types as t
from sli.drivers.base import Odometry, Scan, Tracks
from sli.runtime.ros2 import inputs
from sli.runtime.ros2.options import Ros2Options
from sli.runtime.ros2.rmw_zenoh import Node, NodeName, Publisher
from sli.runtime.telemetry import INPUT_EVENTS_HZ, EventBudget, RateLimiter

Goal = tuple[float, float, float]
GOAL_TOPIC = "goal_pose"
PEOPLE_TOPIC = "people"


class Ros2Bridge:
    """`clock` is the loop's clock: message stamps are its times moved onto the UNIX epoch."""

    def __init__(
        self,
        session: zenoh.Session,
        options: Ros2Options,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.options = options
        self._clock = clock
        self._epoch_offset_ns = time.time_ns() - clock()
        self.node = Node(session, NodeName(options.domain_id, options.namespace, options.node_name))
        try:
            self._publishers = {
                "scan": self.node.publisher("scan", t.LASER_SCAN),
                "odom": self.node.publisher("odom", t.ODOMETRY),
                "tf": self.node.publisher("/tf", t.TF_MESSAGE),
                "cmd_vel": self.node.publisher("cmd_vel", t.TWIST),
                "people": self.node.publisher("sli/people", t.PEOPLE),
                "markers": self.node.publisher("sli/people_markers", t.MARKER_ARRAY),
                "beep": self.node.publisher("sli/beep", t.BOOL),
                "map": self.node.publisher("sli/sensor_map", t.OCCUPANCY_GRID),
            }
            self.node.subscription(GOAL_TOPIC, t.POSE_STAMPED, self._on_goal)
            self.node.subscription(PEOPLE_TOPIC, t.PEOPLE, self._on_people)
        except BaseException:
            self.node.close()
            raise
        o = options
        self._limits = {
            "scan": RateLimiter(o.scan_hz),
            "odom": RateLimiter(o.odom_hz),
            "cmd_vel": RateLimiter(o.cmd_vel_hz),
            "people": RateLimiter(o.people_hz),
            "beep": RateLimiter(o.beep_idle_hz),
            "map": RateLimiter(o.map_hz),
        }
        self._last_scan_ns: int | None = None
        self._last_odom_ns: int | None = None
        self._was_beeping = False
        # Mailbox: latest goal wins; tracks are one reference swap; events wait for the loop.
        self._goals: deque[Goal] = deque(maxlen=1)
        self._tracks: Tracks | None = None
        self._events: deque[tuple[str, dict[str, Any]]] = deque(maxlen=64)
        self._rejections = {name: EventBudget(INPUT_EVENTS_HZ, 1) for name in ("goal", "people")}
        self.publish_errors = 0

    def epoch_ns(self, stamp_ns: int) -> int:
        return stamp_ns + self._epoch_offset_ns

    # ---- publishing (loop thread) ---------------------------------------------------------

    def publish(
        self,
        now_ns: int,
        *,
        scan: Scan | None,
        odom: Odometry | None,
        tracks: Tracks | None,
        command: tuple[float, float],
        beep: bool,
        sensor_map: np.ndarray,
        resolution: float,
    ) -> None:
        """Call every tick; each topic goes out at most at its rate and only when listened to."""
        pubs, o = self._publishers, self.options
        if scan is not None and scan.stamp_ns != self._last_scan_ns and self._due("scan", now_ns):
            self._last_scan_ns = scan.stamp_ns
            msg = m.laser_scan(scan, self.epoch_ns(scan.stamp_ns), o.laser.frame_id)
            self._put(pubs["scan"], msg)
        if odom is not None and odom.stamp_ns != self._last_odom_ns:
            self._publish_odometry(now_ns, odom)
        if self._due("cmd_vel", now_ns):
            self._put(pubs["cmd_vel"], m.twist(*command))
        if tracks is not None and self._due("people", now_ns, "markers"):
            epoch = self.epoch_ns(tracks.stamp_ns)
            self._put(pubs["people"], m.people(tracks, epoch))
            self._put(pubs["markers"], m.people_markers(tracks, epoch, o.pedestrian_radius))
        # Every beeping tick, the tick after, and at a low rate in between.
        if pubs["beep"].matched and (beep or self._was_beeping or self._due("beep", now_ns)):
            self._put(pubs["beep"], m.boolean(beep))
        self._was_beeping = beep
        if self._due("map", now_ns):
            msg = m.occupancy_grid(sensor_map, resolution, self.epoch_ns(now_ns))
            self._put(pubs["map"], msg)

    def _publish_odometry(self, now_ns: int, odom: Odometry) -> None:
        if not self._due("odom", now_ns, "tf"):
            return
        self._last_odom_ns = odom.stamp_ns
        epoch, laser = self.epoch_ns(odom.stamp_ns), self.options.laser
        self._put(self._publishers["odom"], m.odometry(odom, epoch))
        chain = [
            *m.odometry_transforms(odom, epoch),
            m.mount_transform(epoch, laser.frame_id, laser.mount),
        ]
        self._put(self._publishers["tf"], m.tf_message(chain))

    def _due(self, name: str, now_ns: int, also: str = "") -> bool:
        """`name`'s rate admits a message and someone listens to it (or to `also`, which goes
        out with it)."""
        listened = self._publishers[name].matched or (also and self._publishers[also].matched)
        return bool(listened) and self._limits[name].due(now_ns)

    def _put(self, publisher: Publisher, msg: Any) -> None:
        if not publisher.put(t.serialize(msg, publisher.typename)):
            self.publish_errors += 1

    # ---- mailbox (loop thread) ------------------------------------------------------------

    def take_goal(self) -> Goal | None:
        """The newest accepted-for-form goal from `/goal_pose` since the last call, or None."""
        try:
            return self._goals.popleft()
        except IndexError:
            return None

    def latest_tracks(self) -> Tracks | None:
        return self._tracks

    def pop_events(self) -> list[tuple[str, dict[str, Any]]]:
        """(kind, details) of the inputs refused since the last call, for the loop to report."""
        events = []
        while self._events:
            events.append(self._events.popleft())
        return events

    # ---- inputs (zenoh threads) -----------------------------------------------------------

    def _on_goal(self, sample: zenoh.Sample) -> None:
        if not self.options.accept_goals:
            self._reject("goal", "goals are off (accept_goals in the configuration)")
            return
        try:
            self._goals.append(inputs.parse_goal_pose(_payload(sample)))
        except inputs.InputError as err:
            self._reject("goal", str(err))

    def _on_people(self, sample: zenoh.Sample) -> None:
        arrival_ns = self._clock()
        try:
            self._tracks = inputs.parse_people(_payload(sample), arrival_ns)
        except inputs.InputError as err:
            self._reject("people", str(err))

    def _reject(self, name: str, reason: str) -> None:
        suppressed = self._rejections[name].admit(time.monotonic_ns())
        if suppressed is None:
            return
        kind = "goal_rejected" if name == "goal" else "input_rejected"
        topic = GOAL_TOPIC if name == "goal" else PEOPLE_TOPIC
        details = {"input": topic, "reason": reason, "source": "ros2", "suppressed": suppressed}
        self._events.append((kind, details))

    def close(self) -> None:
        self.node.close()

    def __enter__(self) -> Ros2Bridge:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _payload(sample: zenoh.Sample) -> bytes:
    if sample.kind != zenoh.SampleKind.PUT:
        raise inputs.InputError("a delete carries no message")
    return sample.payload.to_bytes()
