"""What the runtime shows as ROS 2 messages, once per tick, to any set of sinks: the ROS 2 node's
rmw_zenoh publishers (`bridge`) and the Foxglove live view's channels (`sli.runtime.live_view`).

`/scan`, `/odom`, `/tf` (odom → base_footprint → base_link → laser, the mount pose),
`/cmd_vel` as commanded, `/sli/people` and `/sli/people_markers` (the tracks the policy sees),
`/sli/beep` and `/sli/sensor_map`. On the loop thread nothing waits: each topic goes out at most
at its rate, and nothing is encoded for a topic nobody listens to.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from sli.drivers import ros2_messages as m
from sli.drivers import ros2_types as t
from sli.drivers.base import Odometry, Scan, Tracks
from sli.runtime.ros2.options import OutputSettings
from sli.runtime.telemetry import RateLimiter

# name -> (topic, relative to a ROS 2 namespace unless absolute; ROS 2 type)
TOPICS: dict[str, tuple[str, str]] = {
    "scan": ("scan", t.LASER_SCAN),
    "odom": ("odom", t.ODOMETRY),
    "tf": ("/tf", t.TF_MESSAGE),
    "cmd_vel": ("cmd_vel", t.TWIST),
    "people": ("sli/people", t.PEOPLE),
    "markers": ("sli/people_markers", t.MARKER_ARRAY),
    "beep": ("sli/beep", t.BOOL),
    "map": ("sli/sensor_map", t.OCCUPANCY_GRID),
}


class Sink(Protocol):
    """One topic's way out: CDR bytes, and whether anyone listens."""

    typename: str
    matched: bool

    def put(self, cdr: bytes, source_ns: int | None = None) -> bool: ...


class ReadingsPublisher:
    """`sinks` holds one `Sink` per name of `TOPICS`; stamps are the loop's times plus
    `epoch_offset_ns` (UNIX-epoch times)."""

    def __init__(
        self, sinks: Mapping[str, Sink], settings: OutputSettings, epoch_offset_ns: int
    ) -> None:
        self.sinks = sinks
        self.settings = settings
        self._epoch_offset_ns = epoch_offset_ns
        s = settings
        self._limits = {
            "scan": RateLimiter(s.scan_hz),
            "odom": RateLimiter(s.odom_hz),
            "cmd_vel": RateLimiter(s.cmd_vel_hz),
            "people": RateLimiter(s.people_hz),
            "beep": RateLimiter(s.beep_idle_hz),
            "map": RateLimiter(s.map_hz),
        }
        self._last_scan_ns: int | None = None
        self._last_odom_ns: int | None = None
        self._was_beeping = False
        self.publish_errors = 0

    def epoch_ns(self, stamp_ns: int) -> int:
        return stamp_ns + self._epoch_offset_ns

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
        sinks, s = self.sinks, self.settings
        if scan is not None and scan.stamp_ns != self._last_scan_ns and self._due("scan", now_ns):
            self._last_scan_ns = scan.stamp_ns
            msg = m.laser_scan(scan, self.epoch_ns(scan.stamp_ns), s.laser.frame_id)
            self._put(sinks["scan"], msg)
        if odom is not None and odom.stamp_ns != self._last_odom_ns:
            self._publish_odometry(now_ns, odom)
        if self._due("cmd_vel", now_ns):
            self._put(sinks["cmd_vel"], m.twist(*command))
        if tracks is not None and self._due("people", now_ns, "markers"):
            epoch = self.epoch_ns(tracks.stamp_ns)
            self._put(sinks["people"], m.people(tracks, epoch))
            self._put(sinks["markers"], m.people_markers(tracks, epoch, s.pedestrian_radius))
        # Every beeping tick, the tick after, and at a low rate in between.
        if sinks["beep"].matched and (beep or self._was_beeping or self._due("beep", now_ns)):
            self._put(sinks["beep"], m.boolean(beep))
        self._was_beeping = beep
        if self._due("map", now_ns):
            msg = m.occupancy_grid(sensor_map, resolution, self.epoch_ns(now_ns))
            self._put(sinks["map"], msg)

    def _publish_odometry(self, now_ns: int, odom: Odometry) -> None:
        if not self._due("odom", now_ns, "tf"):
            return
        self._last_odom_ns = odom.stamp_ns
        epoch, laser = self.epoch_ns(odom.stamp_ns), self.settings.laser
        self._put(self.sinks["odom"], m.odometry(odom, epoch))
        chain = [
            *m.odometry_transforms(odom, epoch),
            m.mount_transform(epoch, laser.frame_id, laser.mount),
        ]
        self._put(self.sinks["tf"], m.tf_message(chain))

    def _due(self, name: str, now_ns: int, also: str = "") -> bool:
        """`name`'s rate admits a message and someone listens to it (or to `also`, which goes
        out with it)."""
        listened = self.sinks[name].matched or (also and self.sinks[also].matched)
        return bool(listened) and self._limits[name].due(now_ns)

    def _put(self, sink: Sink, msg: Any) -> None:
        if not sink.put(t.serialize(msg, sink.typename)):
            self.publish_errors += 1
