"""Wheel odometry from Kobuki encoder ticks, with the gyro heading preferred over the wheels'."""

from __future__ import annotations

import math

from sli.drivers.base import Odometry
from sli.drivers.kobuki.codec import METRES_PER_TICK
from sli.spec import WHEELBASE

MAX_WHEEL_SPEED = 0.7  # m/s, hardware maximum


def tick_delta(current: int, last: int) -> int:
    """Signed 16-bit difference of two wrapping encoder counts."""
    d = (current - last) & 0xFFFF
    return d - 0x10000 if d >= 0x8000 else d


def wrap_angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class KobukiOdometry:
    """Integrates (left, right, gyro) samples into a pose in the odometry frame (REP-103).

    The first sample is the baseline. With a gyro angle, yaw = angle − angle at start (the
    reference driver's choice: the wheels slip, the gyro does not). Velocities use the base's
    own millisecond clock where given: host stamps jitter.

    After a lost link: `resume()` for the same base, whose counters and gyro ran on while the
    host was away (the motion in between is kept, unless the next sample shows the base was
    switched off and on: its millisecond clock restarted, or a wheel moved further than it can);
    `rebaseline()` for another base. Either way the pose goes on instead of jumping.
    """

    def __init__(
        self, metres_per_tick: float = METRES_PER_TICK, wheelbase: float = WHEELBASE
    ) -> None:
        self._k = metres_per_tick
        self._b = wheelbase
        self.x = self.y = self.yaw = 0.0
        self._last: tuple[int, int] | None = None
        self._last_ms: int | None = None
        self._last_ns = 0
        self._gyro_offset: float | None = None
        self._resuming = False
        self.latest: Odometry | None = None

    def rebaseline(self) -> None:
        self._last = None
        self._last_ms = None
        self._gyro_offset = None
        self._resuming = False

    def resume(self) -> None:
        self._resuming = True

    def _continues(self, left: int, right: int, stamp_ns: int, device_ms: int | None) -> bool:
        """Does the sample after a gap continue the last one? (the base was not reset)"""
        assert self._last is not None
        gap = (stamp_ns - self._last_ns) * 1e-9
        ticks = max(abs(tick_delta(left, self._last[0])), abs(tick_delta(right, self._last[1])))
        if ticks * self._k > MAX_WHEEL_SPEED * gap + 0.05:
            return False
        if device_ms is not None and self._last_ms is not None and gap < 30.0:
            elapsed = ((device_ms - self._last_ms) & 0xFFFF) / 1000.0
            return abs(elapsed - gap) <= 0.1 + 0.05 * gap
        return True

    def update(
        self,
        left: int,
        right: int,
        stamp_ns: int,
        gyro_angle: float | None = None,
        device_ms: int | None = None,
    ) -> Odometry:
        """Add one sample (raw u16 encoder counts, gyro angle in rad) and return the pose."""
        if self._resuming and self._last is not None:
            self._resuming = False
            if not self._continues(left, right, stamp_ns, device_ms):
                self.rebaseline()
        if self._last is None:
            self._last = (left, right)
            self._last_ms, self._last_ns = device_ms, stamp_ns
            if gyro_angle is not None:
                self._gyro_offset = gyro_angle - self.yaw
            self.latest = Odometry(self.x, self.y, self.yaw, 0.0, 0.0, stamp_ns)
            return self.latest
        dl = tick_delta(left, self._last[0]) * self._k
        dr = tick_delta(right, self._last[1]) * self._k
        ds = 0.5 * (dl + dr)
        if gyro_angle is not None and self._gyro_offset is None:
            self._gyro_offset = gyro_angle - self.yaw
        if gyro_angle is not None and self._gyro_offset is not None:
            dyaw = wrap_angle(gyro_angle - self._gyro_offset - self.yaw)
        else:
            dyaw = (dr - dl) / self._b
        mid = self.yaw + 0.5 * dyaw
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.yaw = wrap_angle(self.yaw + dyaw)
        if device_ms is not None and self._last_ms is not None:
            dt = ((device_ms - self._last_ms) & 0xFFFF) / 1000.0
        else:
            dt = (stamp_ns - self._last_ns) * 1e-9
        v, omega = (ds / dt, dyaw / dt) if dt > 0 else (0.0, 0.0)
        self._last = (left, right)
        self._last_ms, self._last_ns = device_ms, stamp_ns
        self.latest = Odometry(self.x, self.y, self.yaw, v, omega, stamp_ns)
        return self.latest
