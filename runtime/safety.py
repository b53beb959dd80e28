"""The safety supervisor: the last stage before the wheels.

Every tick the loop hands it the policy's (v, ω) and the robot's readings, and sends the robot
only the SafeCommand it returns. While nothing is wrong the command is clamped to the action
bounds and rate-limited (acceleration limits on the commanded output, with the tick's dt). Any
stop condition makes the command an immediate zero, with no deceleration ramp, and names the
reasons; docs/safety.md lists every reason string. Stop reasons and warnings that begin or end
are queued as SafetyEvents for telemetry.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan, Tracks
from sli.spec import SPEC_V1, V_ACCEL, V_DECEL, W_ACCEL, W_DECEL, ramp

CONTACTS = ("bumper", "cliff", "wheel_drop")
# The longest a reading may be stale before the robot stops: at the top speed of 0.6 m/s a
# robot that sees nothing for 1 s has driven 0.6 m blind, more than its own diameter.
MAX_STALE_S = 1.0


@dataclass(frozen=True)
class SafetyConfig:
    v_min: float = SPEC_V1.v_min  # m/s
    v_max: float = SPEC_V1.v_max
    w_min: float = SPEC_V1.w_min  # rad/s
    w_max: float = SPEC_V1.w_max
    v_accel: float = V_ACCEL  # m/s², while |v| grows
    v_decel: float = V_DECEL  # m/s², while |v| shrinks
    w_accel: float = W_ACCEL  # rad/s², while |ω| grows
    w_decel: float = W_DECEL  # rad/s², while |ω| shrinks
    max_dt_s: float = 0.1  # a longer gap between ticks ramps as if it were this long
    scan_timeout_s: float = 0.2
    odometry_timeout_s: float = 0.1
    tracks_timeout_s: float = 0.5
    tracks_required: bool = False  # True when a pedestrian source is configured
    contact_clear_hold_s: float = 1.0  # bumper/cliff/wheel drop: clear this long to release
    battery_stop_v: float = 13.2
    battery_warn_v: float = 14.0

    def __post_init__(self) -> None:
        if not (self.v_min <= self.v_max and self.w_min <= self.w_max):
            raise ValueError("action bounds must satisfy min <= max")
        limits = (self.v_accel, self.v_decel, self.w_accel, self.w_decel, self.max_dt_s)
        if not all(x > 0 for x in limits):
            raise ValueError("acceleration limits and max_dt_s must be positive")
        timeouts = (self.scan_timeout_s, self.odometry_timeout_s, self.tracks_timeout_s)
        if not all(0 < x <= MAX_STALE_S for x in timeouts):
            raise ValueError(f"timeouts must be in (0, {MAX_STALE_S:g}] s")
        if not self.contact_clear_hold_s >= 0:
            raise ValueError("the contact clear hold must be non-negative")
        if self.battery_stop_v > self.battery_warn_v:
            raise ValueError("battery_stop_v must not exceed battery_warn_v")


@dataclass(frozen=True)
class SafeCommand:
    v: float
    omega: float
    stopped: bool
    reasons: tuple[str, ...]  # stop reasons, empty when not stopped
    warnings: tuple[str, ...] = ()  # conditions that do not stop the robot (battery_low)


@dataclass(frozen=True)
class SafetyEvent:
    stamp_ns: int
    reason: str
    started: bool  # True: the condition began; False: it cleared
    kind: str  # "stop" or "warning"


class SafetySupervisor:
    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self._v = 0.0  # the last command sent, the base of the acceleration limits
        self._omega = 0.0
        self._last_ns: int | None = None
        self._estop_source: str | None = None
        self._latched = dict.fromkeys(CONTACTS, False)
        self._clear_since: dict[str, int | None] = dict.fromkeys(CONTACTS)
        self._battery_stop = False
        self._reasons: tuple[str, ...] = ()
        self._warnings: tuple[str, ...] = ()
        self._events: list[SafetyEvent] = []

    # -- inputs outside the tick ----------------------------------------------------------

    def trigger_estop(self, source: str = "") -> None:
        """Latch the emergency stop (from a button, a zenoh message, the operator...)."""
        self._estop_source = source or "unspecified"

    def release_estop(self) -> None:
        """The explicit clear that an e-stop waits for."""
        self._estop_source = None

    # -- the tick -----------------------------------------------------------------------------

    def update(
        self,
        now_ns: int,
        v: float,
        omega: float,
        *,
        scan: Scan | None,
        odometry: Odometry | None,
        tracks: Tracks | None,
        safety: SafetyInputs,
        devices: Sequence[DeviceStatus] = (),
        goal_reached: bool = False,
        has_goal: bool = True,
    ) -> SafeCommand:
        """The command to send for the policy's (v, ω) given this tick's readings."""
        cfg = self.config
        reasons: list[str] = []
        if self._estop_source is not None:
            reasons.append("estop")
        contacts = (safety.bumper, safety.cliff, safety.wheel_drop)
        for name, bits in zip(CONTACTS, contacts, strict=True):
            if self._contact_latched(name, bits, now_ns):
                reasons.append(name)
        battery = safety.battery_v
        if battery is not None and math.isfinite(battery):
            # Latched until the battery is back above the warning level: a sagging battery
            # recovers a little as soon as the motors stop, which must not restart them.
            if battery <= cfg.battery_stop_v:
                self._battery_stop = True
            elif battery > cfg.battery_warn_v:
                self._battery_stop = False
        if self._battery_stop:
            reasons.append("battery_critical")
        if _stale(scan, now_ns, cfg.scan_timeout_s):
            reasons.append("scan_stale")
        if _stale(odometry, now_ns, cfg.odometry_timeout_s):
            reasons.append("odometry_stale")
        if cfg.tracks_required and _stale(tracks, now_ns, cfg.tracks_timeout_s):
            reasons.append("tracks_stale")
        reasons.extend(f"device_disconnected:{d.name}" for d in devices if not d.connected)
        if not (math.isfinite(v) and math.isfinite(omega)):
            reasons.append("action_nonfinite")
        if not has_goal:
            reasons.append("no_goal")
        elif goal_reached:
            reasons.append("goal_reached")

        warnings = ()
        if battery is not None and math.isfinite(battery) and battery <= cfg.battery_warn_v:
            warnings = ("battery_low",)
        self._record(now_ns, tuple(reasons), warnings)

        dt = (
            0.0
            if self._last_ns is None
            else min(max(now_ns - self._last_ns, 0) / 1e9, cfg.max_dt_s)
        )
        self._last_ns = now_ns
        if reasons:
            self._v = self._omega = 0.0
            return SafeCommand(0.0, 0.0, True, self._reasons, warnings)
        v = ramp(self._v, min(max(v, cfg.v_min), cfg.v_max), cfg.v_accel, cfg.v_decel, dt)
        omega = ramp(
            self._omega, min(max(omega, cfg.w_min), cfg.w_max), cfg.w_accel, cfg.w_decel, dt
        )
        self._v, self._omega = v, omega
        return SafeCommand(v, omega, False, (), warnings)

    def pop_events(self) -> list[SafetyEvent]:
        """Stop reasons and warnings that began or cleared since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    def state(self) -> dict:
        """For status queries: what stops the robot now and what is latched."""
        return {
            "stopped": bool(self._reasons),
            "reasons": list(self._reasons),
            "warnings": list(self._warnings),
            "estop": self._estop_source,
            "latched": [name for name in CONTACTS if self._latched[name]]
            + (["battery_critical"] if self._battery_stop else []),
        }

    # -- internals ----------------------------------------------------------------------------

    def _contact_latched(self, name: str, bits: int, now_ns: int) -> bool:
        """Latched from the first contact until it has read clear for contact_clear_hold_s."""
        if bits:
            self._latched[name] = True
            self._clear_since[name] = None
        elif self._latched[name]:
            since = self._clear_since[name]
            if since is None:
                self._clear_since[name] = since = now_ns
            if now_ns - since >= self.config.contact_clear_hold_s * 1e9:
                self._latched[name] = False
                self._clear_since[name] = None
        return self._latched[name]

    def _record(self, now_ns: int, reasons: tuple[str, ...], warnings: tuple[str, ...]) -> None:
        for kind, old, new in (
            ("stop", self._reasons, reasons),
            ("warning", self._warnings, warnings),
        ):
            if old == new:
                continue
            self._events.extend(SafetyEvent(now_ns, r, False, kind) for r in old if r not in new)
            self._events.extend(SafetyEvent(now_ns, r, True, kind) for r in new if r not in old)
        self._reasons, self._warnings = reasons, warnings


def _stale(reading: Scan | Odometry | Tracks | None, now_ns: int, timeout_s: float) -> bool:
    """Missing, or older than the timeout (a stamp from the future counts as fresh)."""
    return reading is None or now_ns - reading.stamp_ns > timeout_s * 1e9
