"""The runtime as a ROS 2 node over zenoh (`sli-runtime --ros2`, docs/ros2.md).

Publishes what `outputs` lists (`/scan`, `/odom`, `/tf`, `/cmd_vel` as commanded, the tracks,
the beep, the sensor map); subscribes to `/goal_pose` (honoured only with `accept_goals`) and
`/people` (tracks from an external tracker, used with `--pedestrians ros2`). Topics are
relative, so a namespace moves them all but `/tf`.

Like the telemetry, the loop-thread side never waits (`outputs.ReadingsPublisher`), publishers
DROP under congestion, and inputs arrive on zenoh's threads into a mailbox. A refused input
becomes an event that the loop reports (`pop_events`), at most `INPUT_EVENTS_HZ` per input
(`telemetry.EventBudget`).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any

import zenoh

from sli.drivers import ros2_types as t
from sli.drivers.base import Tracks
from sli.runtime.ros2 import inputs
from sli.runtime.ros2.options import Ros2Options
from sli.runtime.ros2.outputs import TOPICS, ReadingsPublisher
from sli.runtime.ros2.rmw_zenoh import Node, NodeName
from sli.runtime.telemetry import INPUT_EVENTS_HZ, EventBudget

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
        self.node = Node(session, NodeName(options.domain_id, options.namespace, options.node_name))
        try:
            publishers = {
                name: self.node.publisher(topic, typename)
                for name, (topic, typename) in TOPICS.items()
            }
            self.node.subscription(
                GOAL_TOPIC, t.POSE_STAMPED, self._on_goal, lambda key: self._foreign("goal", key)
            )
            self.node.subscription(
                PEOPLE_TOPIC, t.PEOPLE, self._on_people, lambda key: self._foreign("people", key)
            )
        except BaseException:
            self.node.close()
            raise
        self.outputs = ReadingsPublisher(publishers, options.outputs, time.time_ns() - clock())
        # Mailbox: latest goal wins; tracks are one reference swap; events wait for the loop.
        self._goals: deque[Goal] = deque(maxlen=1)
        self._tracks: Tracks | None = None
        self._events: deque[tuple[str, dict[str, Any]]] = deque(maxlen=64)
        self._rejections = {name: EventBudget(INPUT_EVENTS_HZ, 1) for name in ("goal", "people")}

    def publish(self, now_ns: int, **readings: Any) -> None:
        """The tick's readings, as `outputs.ReadingsPublisher.publish` takes them."""
        self.outputs.publish(now_ns, **readings)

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

    def _foreign(self, name: str, key: str) -> None:
        """A sample put on a key expression that covers the input's data key: refused."""
        shown = key if len(key) <= 80 else f"{key[:80]}..."
        self._reject(name, f"key expression {shown} is not the input's own key")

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
