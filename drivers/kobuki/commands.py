"""Body velocity (v, ω) ↔ Kobuki base-control (speed, radius), as the reference driver does it."""

from __future__ import annotations

import math

from sli.drivers.kobuki.codec import BaseControl
from sli.spec import WHEELBASE

_EPS = 1e-4
_INT16_MIN, _INT16_MAX = -32768, 32767


def _int16(x: float) -> int:
    """Clamp to int16 first, then truncate towards zero (large v with small ω overflows)."""
    return int(min(max(x, _INT16_MIN), _INT16_MAX))


def base_control(v: float, omega: float, wheelbase: float = WHEELBASE) -> BaseControl:
    """(v m/s, ω rad/s) → base control. `speed` is the outer wheel's speed on an arc."""
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise ValueError(f"velocity must be finite, got v={v} omega={omega}")
    if abs(omega) < _EPS:
        return BaseControl(_int16(1000.0 * v), 0)
    radius = 1000.0 * v / omega
    if abs(v) < _EPS or abs(radius) <= 1.0:
        return BaseControl(_int16(1000.0 * wheelbase * omega / 2.0), 1)
    half_base_mm = 500.0 * wheelbase
    speed = (radius + half_base_mm) * omega if radius > 0 else (radius - half_base_mm) * omega
    return BaseControl(_int16(speed), _int16(radius))


def body_velocity(cmd: BaseControl, wheelbase: float = WHEELBASE) -> tuple[float, float]:
    """Inverse of `base_control` (up to rounding): what the base does with a command."""
    if cmd.radius == 0:
        return cmd.speed / 1000.0, 0.0
    if cmd.radius == 1:
        return 0.0, 2.0 * cmd.speed / (1000.0 * wheelbase)
    half_base_mm = 500.0 * wheelbase
    r = float(cmd.radius)
    omega = cmd.speed / (r + half_base_mm) if r > 0 else cmd.speed / (r - half_base_mm)
    return r * omega / 1000.0, omega
