"""The robot interface: what every robot (simulated, Kobuki + Hokuyo, replay) gives the runtime.

Readings are immutable snapshots stamped with host `time.monotonic_ns()` (or the loop's virtual
clock when the runtime runs `--fast`); device timestamps are converted to host time by the driver
that reads them. Frames follow REP-103 (x forward, y left, yaw counter-clockwise); positions are
in the odometry frame, SI units throughout.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Scan:
    """One laser scan. `ranges` are metres: +inf where the beam saw nothing within range (free
    space up to `range_max`), NaN where the reading is invalid (too near, interference, other
    errors: unknown space). The observation builder reads them so (docs/observation.md)."""

    ranges: np.ndarray  # float32 [n]
    angles: np.ndarray  # float32 [n], rad, counter-clockwise, 0 = straight ahead
    stamp_ns: int
    range_min: float
    range_max: float


@dataclass(frozen=True)
class Odometry:
    x: float
    y: float
    yaw: float
    v: float  # m/s, measured
    omega: float  # rad/s, measured
    stamp_ns: int


@dataclass(frozen=True)
class SafetyInputs:
    """Contact and power state. Bit fields use the Kobuki's layout (PROTOCOLS.md)."""

    bumper: int = 0  # right 1, centre 2, left 4
    cliff: int = 0  # right 1, centre 2, left 4
    wheel_drop: int = 0  # right 1, left 2
    battery_v: float | None = None  # None where the robot does not report it
    stamp_ns: int = 0


@dataclass(frozen=True)
class Tracks:
    """Tracked pedestrians in the odometry frame at `stamp_ns`."""

    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # [n]
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # [n, 2]
    velocities: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # [n, 2]
    stamp_ns: int = 0


@dataclass(frozen=True)
class DeviceStatus:
    """Link health of one device, for telemetry and the supervisor."""

    name: str
    connected: bool
    detail: str = ""


class Episodes(ABC):
    """Scored episodes with their own goals (the simulated robot): what the loop asks of them."""

    @abstractmethod
    def episode_goal(self) -> tuple[float, float, float]:
        """The running episode's goal (x, y, yaw) in the odometry frame."""

    @abstractmethod
    def episode_outcome(self) -> str | None:
        """None while the episode runs, then how it ended (it stays until `reset`)."""

    @abstractmethod
    def reset(self, seed: int) -> None:
        """Start the episode of `seed`."""


class Robot(ABC):
    """A robot the runtime drives. Getters never block; they return the latest reading or None.
    What the loop may ask beyond readings and commands is declared here: `episodes()` and
    `finished()`."""

    @abstractmethod
    def start(self) -> None:
        """Open devices (may block for the start-up handshake); raise RobotError on failure."""

    @abstractmethod
    def poll(self, now_ns: int) -> None:
        """Called once at the start of every loop tick. Threaded drivers do nothing; the
        simulated and replay robots advance to `now_ns` here."""

    @abstractmethod
    def scan(self) -> Scan | None: ...

    @abstractmethod
    def odometry(self) -> Odometry | None: ...

    @abstractmethod
    def safety(self) -> SafetyInputs: ...

    @abstractmethod
    def tracks(self) -> Tracks | None:
        """Pedestrian tracks from the robot's own source, or None if it has none."""

    @abstractmethod
    def set_velocity(self, v: float, omega: float) -> None: ...

    @abstractmethod
    def beep(self) -> None:
        """Start one beep (the arbiter decides when and how often)."""

    def devices(self) -> list[DeviceStatus]:
        return []

    def episodes(self) -> Episodes | None:
        """The robot's scored episodes, or None where it has none (every robot but the
        simulated one)."""
        return None

    def finished(self) -> bool:
        """True once the robot has nothing more to give (a replay at its end): the loop stops."""
        return False

    @abstractmethod
    def close(self) -> None:
        """Command zero velocity and release the devices. Safe to call twice."""


class RobotError(RuntimeError):
    """A robot could not be started or has failed for good; the message is one line for users."""
