"""A Kobuki base on a pseudo-terminal: the driver's real serial path without hardware.

The emulator streams feedback every 20 ms, answers request extra and get controller gain,
integrates received base-control commands into encoder ticks and gyro angle (ideal diff drive
within the hardware maxima, or a caller's `motion` model such as the simulator), and takes
scripted bumper / cliff / wheel-drop / battery values. Faults: garbage bytes, bad checksums,
truncated frames, stalls, and unplug/replug. A device path that vanishes and comes back is a
symlink to the pty slave (as udev's /dev/kobuki), removed on unplug and made again, to a new
pty, on replug.

    python -m sli.drivers.kobuki.emulator --link /tmp/kobuki
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

from sli.drivers.kobuki.codec import (
    METRES_PER_TICK,
    BaseControl,
    BasicSensor,
    CliffAdc,
    ControllerInfo,
    Current,
    DockingIR,
    Extra,
    Feedback,
    FirmwareVersion,
    GetControllerGain,
    GpInput,
    HardwareVersion,
    Inertial,
    RawGyro,
    RequestExtra,
    SetControllerGain,
    SubPayload,
    UniqueId,
)
from sli.drivers.kobuki.commands import body_velocity
from sli.drivers.kobuki.parser import FrameParser, command_parser
from sli.drivers.pty_device import PtyDevice, PtyEmulator
from sli.options.numbers import MAX_DURATION_S, real
from sli.options.parser import OneLineParser
from sli.spec import WHEELBASE

MAX_V = 0.7  # m/s, hardware maxima
MAX_OMEGA = math.pi  # rad/s (180 deg/s)

Motion = Callable[[float, float, float], tuple[float, float]]
"""(commanded v, commanded ω, dt) → (v, ω) the base really moved with during dt."""


@dataclass
class Inputs:
    """Scripted sensor state reported in every basic-sensor record."""

    bumper: int = 0
    cliff: int = 0
    wheel_drop: int = 0
    battery_v: float = 15.7
    charger: int = 0
    buttons: int = 0


class KobukiEmulator(PtyEmulator):
    """Emulated base. `port` is the path to give the driver (the link when one is used)."""

    def __init__(
        self,
        link: str | os.PathLike[str] | None = None,
        *,
        firmware: tuple[int, int, int] = (1, 2, 0),
        hardware: tuple[int, int, int] = (1, 0, 4),
        legacy_hardware_version: bool = False,
        unique_id: tuple[int, int, int] = (0x1D3E1A2B, 0x33415252, 0x20313836),
        period_s: float = 0.02,
        encoders: tuple[int, int] = (65500, 10),
        motion: Motion | None = None,
        seed: int = 0,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self._clock = clock
        self.firmware = FirmwareVersion.of(*firmware)
        self.hardware = (
            HardwareVersion(0x010004, 104)
            if legacy_hardware_version
            else HardwareVersion.of(*hardware)
        )
        self.unique_id = UniqueId(*unique_id)
        self.period_s = period_s
        self.motion = motion
        self.inputs = Inputs()
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._pty = PtyDevice(self, self._lock, link, name="kobuki-emulator", clock=clock)
        self._parser: FrameParser = command_parser()
        self._pending_extras: list[SubPayload] = []
        self._faults: deque[str] = deque()
        self._garbage: deque[bytes] = deque()
        self._stalled_until_ns = 0
        self._next_tick_ns: int | None = None  # the first poll sends the first frame
        self._last_tick_ns = 0
        # motion state
        self._ticks = [float(encoders[0]), float(encoders[1])]
        self.x = self.y = self.yaw = 0.0
        self._omega = 0.0
        self._gyro_zero = 0.0  # the heading the gyro reports as 0 (the heading at power-on)
        self._clock_ms = 0.0
        self._gyro_frame = 0
        self.base_control = BaseControl(0, 0)
        self.gains = ControllerInfo(0, 100_000, 100, 2_000)
        # observations for tests and demos
        self.received: deque[tuple[int, SubPayload]] = deque(maxlen=4096)
        self.frames_sent = 0

    # ---------------------------------------------------------------- script and faults

    def set_inputs(self, **values: float | int) -> None:
        """Change scripted inputs, e.g. `set_inputs(bumper=2, battery_v=13.0)`."""
        with self._lock:
            self.inputs = replace(self.inputs, **values)  # type: ignore[arg-type]

    def inject_garbage(self, data: bytes) -> None:
        """Write `data` between two frames."""
        with self._lock:
            self._garbage.append(bytes(data))

    def corrupt_next(self, count: int = 1, kind: str = "checksum") -> None:
        """The next `count` frames go out with a wrong checksum ("checksum") or cut short
        ("truncate")."""
        if kind not in ("checksum", "truncate"):
            raise ValueError(f"unknown corruption {kind!r}")
        with self._lock:
            self._faults.extend([kind] * count)

    def stall(self, seconds: float) -> None:
        """Stop streaming for `seconds` (commands are still read)."""
        with self._lock:
            self._stalled_until_ns = self._clock() + int(seconds * 1e9)

    def unplug(self) -> None:
        """The device disappears: the pty closes and the link vanishes (done when this
        returns)."""
        if self._pty.link is None:
            raise RuntimeError("unplug needs a link path (the pty name would change on replug)")
        self._pty.unplug()

    def replug(self) -> None:
        """The device comes back on a fresh pty behind the same link (the same base: its
        counters ran on meanwhile)."""
        self._pty.replug(self._new_connection)

    def _new_connection(self) -> None:
        self._parser = command_parser()

    def power_cycle(self) -> None:
        """Switch the base off and on: it stops, and its counters and gyro start again from 0."""
        with self._lock:
            self.base_control = BaseControl(0, 0)
            self._ticks = [0.0, 0.0]
            self._gyro_zero = self.yaw
            self._clock_ms = 0.0

    def commands(self, kind: type[SubPayload] | None = None) -> list[SubPayload]:
        """Commands received so far (of one type if given), oldest first."""
        with self._lock:
            return [c for _, c in self.received if kind is None or isinstance(c, kind)]

    def commanded_velocity(self) -> tuple[float, float]:
        return body_velocity(self.base_control)

    # ---------------------------------------------------------------- the device model
    # (`PtyDevice` calls these with the lock held)

    def receive(self, data: bytes) -> bytes:
        """Command bytes from the host; answers go out with the next feedback frame."""
        self._on_bytes(data)
        return b""

    def poll(self, plugged: bool = True) -> bytes:
        """Injected garbage, and the feedback frame that is due. An unplugged or stalled base
        goes on driving with its last command."""
        now = self._clock()
        if self._next_tick_ns is None:
            self._next_tick_ns = self._last_tick_ns = now
        out = b"".join(self._garbage) if plugged else b""
        self._garbage.clear()
        if now >= self._next_tick_ns:
            self._advance((now - self._last_tick_ns) / 1e9)
            self._last_tick_ns = now
            self._next_tick_ns = max(self._next_tick_ns + int(self.period_s * 1e9), now)
            if plugged and now >= self._stalled_until_ns:
                out += self._feedback_frame()
        return out

    def next_due_ns(self) -> int | None:
        return self._next_tick_ns

    def _on_bytes(self, data: bytes) -> None:
        stamp = self._clock()
        for frame in self._parser.feed(data, stamp):
            for cmd in frame.commands:
                self.received.append((stamp, cmd))
                if isinstance(cmd, BaseControl):
                    self.base_control = cmd
                elif isinstance(cmd, RequestExtra):
                    self._pending_extras += self._extras(cmd.flags)
                elif isinstance(cmd, GetControllerGain):
                    self._pending_extras.append(self.gains)
                elif isinstance(cmd, SetControllerGain):
                    self.gains = ControllerInfo(cmd.type, cmd.p, cmd.i, cmd.d)

    def _extras(self, flags: int) -> list[SubPayload]:
        out: list[SubPayload] = []
        if flags & Extra.HARDWARE_VERSION:
            out.append(self.hardware)
        if flags & Extra.FIRMWARE_VERSION:
            out.append(self.firmware)
        if flags & Extra.UNIQUE_ID:
            out.append(self.unique_id)
        return out

    def _advance(self, dt: float) -> None:
        v, omega = body_velocity(self.base_control)
        v = max(-MAX_V, min(MAX_V, v))
        omega = max(-MAX_OMEGA, min(MAX_OMEGA, omega))
        if self.motion is not None:
            v, omega = self.motion(v, omega, dt)
        if self.inputs.wheel_drop:
            v, omega = 0.0, 0.0  # the motors cut out with a wheel off the ground
        half = 0.5 * WHEELBASE * omega
        self._ticks[0] += (v - half) * dt / METRES_PER_TICK
        self._ticks[1] += (v + half) * dt / METRES_PER_TICK
        mid = self.yaw + 0.5 * omega * dt
        self.x += v * dt * math.cos(mid)
        self.y += v * dt * math.sin(mid)
        self.yaw = math.atan2(math.sin(self.yaw + omega * dt), math.cos(self.yaw + omega * dt))
        self._omega = omega
        self._clock_ms += dt * 1000.0

    def _feedback(self) -> Feedback:
        inp = self.inputs
        # Rates beyond the fields' int16 range saturate, as the real gyro does: the twin's mean
        # rate over a short emulator period can spike when its world steps within the period.
        rate_cdeg = _int16(math.degrees(self._omega) * 100.0)
        gyro_z = _int16(math.degrees(self._omega) / 0.00875)
        self._gyro_frame = (self._gyro_frame + 1) & 0xFF
        fields: dict[str, SubPayload] = {}
        for extra in self._pending_extras:
            fields[extra.NAME] = extra
        self._pending_extras = []
        pwm = [max(-100, min(100, round(100 * (self.base_control.speed / 1000.0) / MAX_V)))] * 2
        return Feedback(
            basic_sensor=BasicSensor(
                timestamp_ms=int(self._clock_ms) & 0xFFFF,
                bumper=inp.bumper,
                wheel_drop=inp.wheel_drop,
                cliff=inp.cliff,
                left_encoder=round(self._ticks[0]) & 0xFFFF,
                right_encoder=round(self._ticks[1]) & 0xFFFF,
                left_pwm=pwm[0],
                right_pwm=pwm[1],
                buttons=inp.buttons,
                charger=inp.charger,
                battery=max(0, min(255, round(inp.battery_v * 10))),
                overcurrent=0,
            ),
            docking_ir=DockingIR(0, 0, 0),
            inertial=Inertial(round(math.degrees(self._gyro_angle()) * 100.0), rate_cdeg),
            cliff_adc=CliffAdc(*(300 if inp.cliff & bit else 1700 for bit in (1, 2, 4))),
            current=Current(0, 0),
            raw_gyro=RawGyro(self._gyro_frame, ((0, 0, gyro_z), (0, 0, gyro_z))),
            gp_input=GpInput(0, (4095, 4095, 4095, 4095), (0, 0, 0)),
            **fields,  # type: ignore[arg-type]
        )

    def _gyro_angle(self) -> float:
        a = self.yaw - self._gyro_zero
        return math.atan2(math.sin(a), math.cos(a))

    def _feedback_frame(self) -> bytes:
        frame = self._feedback().encode()
        fault = self._faults.popleft() if self._faults else None
        if fault == "checksum":
            frame = frame[:-1] + bytes((frame[-1] ^ 0x5A,))
        elif fault == "truncate":
            frame = frame[: self._rng.randrange(3, len(frame) - 1)]
        self.frames_sent += 1
        return frame


def _int16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def _version(text: str) -> tuple[int, int, int]:
    try:
        major, minor, patch = (int(p) for p in text.split("."))
    except ValueError:
        raise argparse.ArgumentTypeError(f"version must look like 1.2.0, got {text!r}") from None
    return major, minor, patch


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(
        prog="python -m sli.drivers.kobuki.emulator",
        description="Emulate a Kobuki base on a pseudo-terminal until interrupted.",
    )
    ap.add_argument("--link", help="symlink to create for the pty slave (e.g. /tmp/kobuki)")
    ap.add_argument("--firmware", type=_version, default=(1, 2, 0))
    ap.add_argument("--hardware", type=_version, default=(1, 0, 4))
    ap.add_argument(
        "--duration",
        type=real(0, MAX_DURATION_S, above=True, unit="s"),
        help="seconds to run (default: until signalled)",
    )
    args = ap.parse_args(argv)
    if args.link and os.path.lexists(args.link) and not os.path.islink(args.link):
        print(f"error: {args.link} exists and is not a symlink", file=sys.stderr)
        return 2
    try:
        emu = KobukiEmulator(args.link, firmware=args.firmware, hardware=args.hardware).start()
    except OSError as e:
        print(f"error: cannot create the emulated port: {e}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    print(f"kobuki emulator on {emu.port} ({emu.slave_name})", flush=True)
    done.wait(args.duration)
    emu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
