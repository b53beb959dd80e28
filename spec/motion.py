"""The two pieces of motion arithmetic that the simulator, the drivers and the runtime must do
alike: wrapping an angle, and one step of an acceleration-limited command."""

from __future__ import annotations

import math


def wrap_angle(angle: float) -> float:
    """`angle` (rad) wrapped to [−π, π); an angle already inside comes back unchanged (wrapping
    it would round it: odometry that wraps at every sample would drift by those roundings)."""
    if -math.pi <= angle < math.pi:
        return angle
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def ramp(current: float, target: float, up: float, down: float, dt: float) -> float:
    """One step of `dt` s from `current` towards `target` under rate limits: a magnitude that
    grows (same sign) moves by at most `up`·dt, everything else (slowing down, reversing through
    zero) by at most `down`·dt. Plain floats: it runs at every fine step of the simulator."""
    growing = current * target >= 0.0 and abs(target) > abs(current)
    limit = (up if growing else down) * dt
    return current + min(max(target - current, -limit), limit)
