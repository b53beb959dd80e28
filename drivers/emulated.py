"""A digital twin of the TurtleBot: the crowd simulator behind both device emulators.

The simulated world runs in real time (host `time.monotonic_ns()`). The Kobuki emulator's motion
model drives the simulated robot: every feedback period it hands the world the base-control
command it holds, the world advances to now, and the emulator's encoders and gyro integrate the
motion the simulated robot really made (its acceleration limits, its pose). The world's bumper
bits go back into the Kobuki's feedback. The Hokuyo emulator's ranges come from the simulator's
laser at each scan's time (step 0): the robot pose is interpolated between the world's fine
steps, and obstacles and pedestrians are taken as they were then; beams without a return are
+inf, as the simulated robot reports them, and reach the driver as +inf (the UTM-30LX's
"no object" code on the wire).

So `sli-runtime --robot kobuki` runs against the twin through the real drivers, serial code path
and all, and the emulators' fault injection (garbage, bad checksums, stalls, unplug/replug)
applies while the robot drives:

    python -m sli.drivers.emulated --kobuki-link /tmp/kobuki --hokuyo-link /tmp/hokuyo \
        --scenario random --seed 0
    sli-runtime --robot kobuki --kobuki-port /tmp/kobuki --hokuyo-port /tmp/hokuyo \
        --pedestrians none --goal 2,0
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sli.drivers.hokuyo.emulator import HokuyoEmulator
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.options.numbers import MAX_DURATION_S, SEED_MAX, integer, real
from sli.options.parser import OneLineParser
from sli.sim.laser import Laser
from sli.sim.params import SCENARIOS, SimParams
from sli.sim.scenarios import make_world
from sli.sim.world import World
from sli.spec import wrap_angle

LASER_MODEL = "UTM-30LX"  # the TurtleBot's laser; the simulator models its 1081 beams
HISTORY_S = 1.0  # how far back a scan's time may reach (scans are ~25 ms old when sent)


@dataclass(frozen=True)
class _Moment:
    """The world at one fine step, as the laser sees it."""

    t_ns: int  # host time
    pose: np.ndarray  # [3] x, y, yaw
    discs: np.ndarray  # [k, 3] pedestrian circles (legs or bodies)


class DigitalTwin:
    """The simulated `world` behind a Kobuki and a Hokuyo emulator on pseudo-terminals.

    `kobuki_link` / `hokuyo_link` are the device paths (symlinks to the ptys, as udev makes
    /dev/kobuki and /dev/hokuyo); without them the drivers open the pty slaves and unplugging
    is not available. The emulators are `self.kobuki` and `self.hokuyo`, for fault injection
    and for reading what the base was commanded.
    """

    def __init__(
        self,
        world: World,
        *,
        kobuki_link: str | os.PathLike[str] | None = None,
        hokuyo_link: str | os.PathLike[str] | None = None,
        seed: int = 0,
    ) -> None:
        self.world = world
        self._fine_ns = round(world.params.fine_step * 1e9)
        self._laser = Laser(world.params)
        self._laser_rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._origin_ns = 0
        self._history: deque[_Moment] = deque(
            maxlen=max(2, round(HISTORY_S / world.params.fine_step))
        )
        self.kobuki = KobukiEmulator(kobuki_link, motion=self._move, seed=seed)
        self.hokuyo = HokuyoEmulator(LASER_MODEL, link=hokuyo_link, ranges=self._ranges)
        geometry = self.hokuyo.geometry
        expected = geometry.angles(geometry.amin, geometry.n_steps)
        if self._laser.angles.shape != expected.shape or not np.allclose(
            self._laser.angles, expected, atol=1e-6
        ):
            raise ValueError(
                f"the simulated laser ({self._laser.n} beams over "
                f"{math.degrees(world.params.laser_fov):g} deg) is not a {LASER_MODEL}"
            )

    @classmethod
    def from_scenario(
        cls,
        scenario: str = "random",
        seed: int = 0,
        params: SimParams | None = None,
        *,
        kobuki_link: str | os.PathLike[str] | None = None,
        hokuyo_link: str | os.PathLike[str] | None = None,
    ) -> DigitalTwin:
        """The twin of one simulator episode (ValueError for a bad scenario or seed)."""
        world = make_world(scenario, seed, params)
        return cls(world, kobuki_link=kobuki_link, hokuyo_link=hokuyo_link, seed=seed)

    # ----- lifecycle -----

    def start(self) -> DigitalTwin:
        with self._lock:
            self._origin_ns = time.monotonic_ns() - self.world.t * self._fine_ns
            self._remember()
        self.hokuyo.start()
        try:
            self.kobuki.start()
        except BaseException:
            self.hokuyo.close()
            raise
        return self

    def close(self) -> None:
        self.kobuki.close()
        self.hokuyo.close()

    def __enter__(self) -> DigitalTwin:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def ports(self) -> tuple[str, str]:
        """(Kobuki port, Hokuyo port) to give the drivers."""
        return self.kobuki.port, self.hokuyo.port

    def pose(self) -> tuple[float, float, float]:
        """The simulated robot's true pose (world frame)."""
        with self._lock:
            x, y, yaw = (float(a) for a in self.world.robot[:3])
        return x, y, yaw

    def pedestrians(self) -> np.ndarray:
        """Positions [n, 2] of the pedestrians in the world now (world frame)."""
        with self._lock:
            return self.world.ped_pos[self.world.ped_active].copy()

    # ----- the emulators' callbacks (each on its emulator's thread) -----

    def _move(self, v: float, omega: float, dt: float) -> tuple[float, float]:
        """Kobuki motion model: the world drives with the base's command up to now; returns
        the mean (v, ω) of what the simulated robot did during the emulator's `dt`."""
        with self._lock:
            before = self.world.robot[:3].copy()
            self.world.set_command(v, omega)
            self._advance_to(time.monotonic_ns())
            after = self.world.robot[:3]
            bumper = self.world.bumper
        # Called inside the emulator's lock: its inputs are set directly, not via set_inputs.
        if self.kobuki.inputs.bumper != bumper:
            self.kobuki.inputs = replace(self.kobuki.inputs, bumper=bumper)
        if dt <= 0.0:
            return 0.0, 0.0
        dyaw = wrap_angle(after[2] - before[2])
        mid = before[2] + 0.5 * dyaw
        ds = (after[0] - before[0]) * math.cos(mid) + (after[1] - before[1]) * math.sin(mid)
        return ds / dt, dyaw / dt

    def _ranges(self, step0_ns: int) -> np.ndarray:
        """Hokuyo range source: the simulated laser from where the robot was at `step0_ns`, in
        the robot's convention (`World.robot_scan`: a beam without a return is +inf, which the
        emulated UTM-30LX sends as its "no object" code, so the driver reads +inf where the
        simulated robot reports it)."""
        with self._lock:
            self._advance_to(min(step0_ns, time.monotonic_ns()))  # never ahead of real time
            pose, discs = self._at(step0_ns)
            circles = np.concatenate([self.world.obstacles.circles, discs])
            segments = self.world.obstacles.segments
        ranges = self._laser.scan(pose, circles, segments, self._laser_rng, no_return=np.inf)
        return ranges.astype(np.float64)

    # ----- world time (callers hold the lock) -----

    def _advance_to(self, now_ns: int) -> None:
        """Whole fine steps up to host time `now_ns`, remembering each for the laser."""
        target = (now_ns - self._origin_ns) // self._fine_ns
        for _ in range(int(target - self.world.t)):
            self.world.advance(1)
            self._remember()

    def _remember(self) -> None:
        w = self.world
        t_ns = self._origin_ns + w.t * self._fine_ns
        self._history.append(_Moment(t_ns, w.robot[:3].copy(), w.pedestrian_discs()))

    def _at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot pose (interpolated) and pedestrian discs at host time `t_ns`."""
        history = self._history
        i = bisect_right([m.t_ns for m in history], t_ns)
        if i == 0:
            return history[0].pose, history[0].discs
        before = history[i - 1]
        if i == len(history):
            return before.pose, before.discs
        after = history[i]
        f = (t_ns - before.t_ns) / (after.t_ns - before.t_ns)
        pose = before.pose + f * (after.pose - before.pose)
        pose[2] = before.pose[2] + f * wrap_angle(after.pose[2] - before.pose[2])
        return pose, before.discs


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(
        prog="python -m sli.drivers.emulated",
        description="Run a simulated world behind an emulated Kobuki and an emulated Hokuyo "
        "UTM-30LX on pseudo-terminals until interrupted.",
    )
    ap.add_argument("--kobuki-link", type=Path, help="symlink for the Kobuki pty (/tmp/kobuki)")
    ap.add_argument("--hokuyo-link", type=Path, help="symlink for the Hokuyo pty (/tmp/hokuyo)")
    ap.add_argument("--scenario", choices=SCENARIOS, default="random")
    ap.add_argument(
        "--seed", type=integer(0, SEED_MAX), default=0, help="the simulator episode (default: 0)"
    )
    seconds = real(0, MAX_DURATION_S, above=True, unit="s")
    ap.add_argument("--duration", type=seconds, metavar="S", help="stop after S seconds")
    ap.add_argument("--status", type=seconds, metavar="S", help="print the true pose every S s")
    args = ap.parse_args(argv)
    for link in (args.kobuki_link, args.hokuyo_link):
        if link is not None and os.path.lexists(link) and not link.is_symlink():
            print(f"error: {link} exists and is not a symlink", file=sys.stderr)
            return 2
    if args.kobuki_link is not None and args.kobuki_link == args.hokuyo_link:
        print("error: the Kobuki and Hokuyo links must differ", file=sys.stderr)
        return 2
    try:
        twin = DigitalTwin.from_scenario(
            args.scenario, args.seed, kobuki_link=args.kobuki_link, hokuyo_link=args.hokuyo_link
        )
        twin.start()
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    kobuki, hokuyo = twin.ports
    print(f"kobuki: {kobuki}", flush=True)
    print(f"hokuyo: {hokuyo}", flush=True)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while True:
            timeout = args.status
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                timeout = left if timeout is None else min(timeout, left)
            if done.wait(timeout):
                break
            if args.status:
                x, y, yaw = twin.pose()
                v, omega = twin.kobuki.commanded_velocity()
                print(
                    f"t={twin.world.time:.1f} s pose ({x:.2f}, {y:.2f}, {yaw:.2f}) "
                    f"command ({v:.2f} m/s, {omega:.2f} rad/s)",
                    flush=True,
                )
    finally:
        twin.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
