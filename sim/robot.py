"""Differential-drive (unicycle) robot with the Kobuki's velocity and acceleration limits.

The robot state is a float64 array [x, y, yaw, v, ω]. A commanded (v, ω) is clamped to the
velocity bounds and reached through the acceleration limits (speeding up and slowing down have
their own limits, as on the Kobuki's velocity smoother); the pose follows exact circular arcs over
each fine step. Plain Python floats: for ten fine steps they beat numpy's per-call overhead.
"""

from __future__ import annotations

import math

import numpy as np

from sli.sim.params import SimParams
from sli.spec import ramp, wrap_angle


def clamp_command(params: SimParams, v: float, omega: float) -> tuple[float, float]:
    """The command the base accepts: finite, inside [v_min, v_max] × [-w_max, w_max]."""
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise ValueError(f"robot command must be finite, got ({v!r}, {omega!r})")
    return (
        min(max(float(v), params.v_min), params.v_max),
        min(max(float(omega), -params.w_max), params.w_max),
    )


def integrate(
    state: np.ndarray, command: tuple[float, float], steps: int, params: SimParams
) -> np.ndarray:
    """Advance `state` [x, y, yaw, v, ω] in place by `steps` fine steps under `command`;
    return the visited states [steps, 5] (after each step)."""
    dt = params.fine_step
    accel_v, decel_v = params.accel_v, params.decel_v
    accel_w, decel_w = params.accel_w, params.decel_w
    x, y, yaw, v, w = state.tolist()
    cv, cw = command
    # The heading's sine and cosine carry over from one step's end to the next step's start.
    sin_yaw, cos_yaw = math.sin(yaw), math.cos(yaw)
    out = []
    for _ in range(steps):
        v = ramp(v, cv, accel_v, decel_v, dt)
        w = ramp(w, cw, accel_w, decel_w, dt)
        if abs(w) < 1e-9:
            x += v * cos_yaw * dt
            y += v * sin_yaw * dt
        else:
            yaw += w * dt
            sin_next, cos_next = math.sin(yaw), math.cos(yaw)
            x += v / w * (sin_next - sin_yaw)
            y -= v / w * (cos_next - cos_yaw)
            sin_yaw, cos_yaw = sin_next, cos_next
        out.append((x, y, yaw, v, w))
    if steps:
        state[:] = out[-1]
    state[2] = wrap_angle(state[2])
    return np.array(out, dtype=np.float64).reshape(steps, 5)
