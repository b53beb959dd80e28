"""Motion arithmetic that the simulator and the runtime must do alike: one step of an
acceleration-limited command."""

from __future__ import annotations


def ramp(current: float, target: float, up: float, down: float, dt: float) -> float:
    """One step of `dt` s from `current` towards `target` under rate limits: a magnitude that
    grows (same sign) moves by at most `up`·dt, everything else (slowing down, reversing through
    zero) by at most `down`·dt. Plain floats: it runs at every fine step of the simulator."""
    growing = current * target >= 0.0 and abs(target) > abs(current)
    limit = (up if growing else down) * dt
    return current + min(max(target - current, -limit), limit)
