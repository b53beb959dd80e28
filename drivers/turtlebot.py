"""The real TurtleBot 2: a Kobuki base and a Hokuyo laser behind the `Robot` interface.

Both drivers run their own I/O threads; this class only wires them to the runtime. `start()`
opens both devices at once (the laser sets itself up while the base does its handshake) and
fails with one line when the base does not answer as a Kobuki with firmware 1.x, or when the
laser does not stream within `laser_timeout_s`. After a successful start both links survive
unplugging: the drivers retry on their own and `devices()` says which one is down, which the
safety supervisor turns into a stop.

Pedestrians come from an external tracker (zenoh), so `tracks()` is None.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from sli.drivers.base import DeviceStatus, Odometry, Robot, RobotError, SafetyInputs, Scan, Tracks
from sli.drivers.hokuyo import HokuyoDevice
from sli.drivers.kobuki import KobukiConfig, KobukiDriver

DeviceTap = Callable[[str, str, int, bytes], None]
"""(device "kobuki" | "hokuyo", direction "rx" | "tx", host stamp ns, bytes): every byte read
from or written to either port, for recorders."""


class TurtleBot(Robot):
    def __init__(
        self,
        kobuki_port: str = "/dev/kobuki",
        hokuyo_port: str = "/dev/hokuyo",
        raw_tap: DeviceTap | None = None,
        *,
        kobuki_config: KobukiConfig | None = None,
        laser_timeout_s: float = 5.0,
        laser_cluster: int = 1,
    ) -> None:
        if not laser_timeout_s > 0:
            raise ValueError(f"laser_timeout_s must be > 0, got {laser_timeout_s!r}")
        self.laser_timeout_s = laser_timeout_s
        self.base = KobukiDriver(kobuki_port, kobuki_config, _tap_for(raw_tap, "kobuki"))
        self.laser = HokuyoDevice(
            hokuyo_port, cluster=laser_cluster, raw_tap=_tap_for(raw_tap, "hokuyo")
        )
        self._closed = False

    # ----- lifecycle -----

    def start(self) -> None:
        """Blocks until the base has done its handshake and the laser streams (RobotError
        otherwise, with both devices released)."""
        self.laser.start()
        try:
            self.base.start()
        except RobotError:  # the base driver has released its port already
            self._closed = True
            self.laser.close()
            raise
        if not self.laser.wait_streaming(self.laser_timeout_s):
            status = self.laser.status()
            why = _one_line(status.detail) or status.state
            self.close()
            raise RobotError(
                f"Hokuyo on {self.laser.port}: no scan within {self.laser_timeout_s:g} s ({why})"
            )

    def poll(self, now_ns: int) -> None:
        """Nothing to do: the drivers' threads keep the readings fresh."""

    def close(self) -> None:
        """Zero velocity to the base, then release both devices. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self.base.set_velocity(0.0, 0.0)
        self.base.close()  # the I/O thread writes a final stop frame before it lets go
        self.laser.close()

    # ----- readings -----

    def scan(self) -> Scan | None:
        return self.laser.latest_scan()

    def odometry(self) -> Odometry | None:
        return self.base.odometry()

    def safety(self) -> SafetyInputs:
        return self.base.safety()

    def tracks(self) -> Tracks | None:
        return None

    def devices(self) -> list[DeviceStatus]:
        return [self.base.device_status(), self.laser.device_status()]

    # ----- commands -----

    def set_velocity(self, v: float, omega: float) -> None:
        self.base.set_velocity(v, omega)

    def beep(self) -> None:
        self.base.beep()


def _tap_for(tap: DeviceTap | None, device: str) -> Callable[[str, int, bytes], None] | None:
    return None if tap is None else functools.partial(tap, device)


def _one_line(text: str) -> str:
    return " ".join(text.split())
