"""The simulated robot: the crowd simulator behind the `Robot` interface (`--robot sim`).

Contract:
- `SimRobot(scenario="random", seed=0, params=None, pedestrians=True, beep_duration=0.5)` builds
  the episode of `seed` (ValueError for a bad scenario, seed or parameters).
- `poll(now_ns)`: the first call sets the time origin; each later call advances the world by the
  real elapsed time, in whole fine steps (`params.fine_step`; the remainder carries over).
  Readings are stamped `origin + world time`, so they are never newer than `now_ns`.
- `scan()`: the simulated UTM-30LX (1081 beams, +inf = no return within range, as training
  sees it), refreshed at the laser period.
- `odometry()`: pose and velocity in the odometry frame (the world frame unless the odometry
  noise parameters make it drift).
- `tracks()`: the simulated tracker's report in the odometry frame (None with
  `pedestrians=False`: a robot without its own pedestrian source).
- `safety()`: Kobuki bumper bits while the robot body touches a pedestrian or an obstacle
  (front half only, like the real bumpers); no cliffs or wheel drops; a healthy 16.0 V battery.
- `set_velocity(v, ω)`: the command, clamped to the Kobuki's bounds and reached through its
  acceleration limits. `beep()`: the robot beeps for `beep_duration` s (ERVO: pedestrians within
  1 m step away).
- Episodes: `episodes()` is the robot itself (`sli.drivers.base.Episodes`): `episode_goal()` ->
  (x, y, yaw) in the odometry frame, `episode_outcome()` -> None while running, else "success",
  "ped_collision", "obs_collision" or "timeout" (it then stays; the world keeps running until
  `reset(seed)` starts the next episode, time origin continuing).
Readings are None before the first poll. No threads: everything happens inside `poll`.
"""

from __future__ import annotations

import numpy as np

from sli.drivers.base import DeviceStatus, Episodes, Odometry, Robot, SafetyInputs, Scan, Tracks
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.world import World
from sli.spec import BEEP_DURATION_S

BATTERY_V = 16.0  # a charged Kobuki battery pack


class SimRobot(Robot, Episodes):
    def __init__(
        self,
        scenario: str = "random",
        seed: int = 0,
        params: SimParams | None = None,
        pedestrians: bool = True,
        beep_duration: float = BEEP_DURATION_S,
    ):
        if not beep_duration > 0:
            raise ValueError(f"beep_duration must be > 0, got {beep_duration!r}")
        self.scenario = scenario
        self.params = (params or SimParams()).validate()
        self.pedestrians = pedestrians
        self.beep_duration = float(beep_duration)
        self._fine_ns = round(self.params.fine_step * 1e9)
        self._laser_steps = max(1, round(self.params.laser_period / self.params.fine_step))
        self.world: World = make_world(scenario, seed, self.params)
        self.beeps = 0
        self._origin_ns: int | None = None
        self._last_ns: int | None = None
        self._carry_ns = 0
        self._scan: Scan | None = None
        self._scan_t = -1

    # ----- lifecycle -----

    def start(self) -> None:
        """Nothing to open: the world was built with the robot."""

    def close(self) -> None:
        self.world.set_command(0.0, 0.0)

    def devices(self) -> list[DeviceStatus]:
        w = self.world
        detail = f"{w.scenario} seed {w.seed}, t={w.time:.2f} s"
        return [DeviceStatus("sim", True, detail)]

    # ----- time -----

    def poll(self, now_ns: int) -> None:
        if self._origin_ns is None:
            self._origin_ns = self._last_ns = int(now_ns)
            return
        elapsed = int(now_ns) - self._last_ns
        if elapsed <= 0:
            return
        self._last_ns = int(now_ns)
        self._carry_ns += elapsed
        steps, self._carry_ns = divmod(self._carry_ns, self._fine_ns)
        if steps:
            self.world.advance(steps)

    def _stamp(self, world_time_s: float) -> int:
        return self._origin_ns + round(world_time_s * 1e9)

    # ----- readings -----

    def scan(self) -> Scan | None:
        if self._origin_ns is None:
            return None
        w = self.world
        if self._scan is None or w.t - self._scan_t >= self._laser_steps:
            self._scan = Scan(
                ranges=w.robot_scan(),
                angles=w.laser_angles,
                stamp_ns=self._stamp(w.time),
                range_min=self.params.laser_range_min,
                range_max=self.params.laser_range_max,
            )
            self._scan_t = w.t
        return self._scan

    def odometry(self) -> Odometry | None:
        if self._origin_ns is None:
            return None
        w = self.world
        x, y, yaw = (float(a) for a in w.odom)
        v, omega = float(w.robot[3]), float(w.robot[4])
        return Odometry(x, y, yaw, v, omega, self._stamp(w.time))

    def tracks(self) -> Tracks | None:
        if self._origin_ns is None or not self.pedestrians:
            return None
        stamp, ids, pos, vel = self.world.tracks()
        return Tracks(
            ids=ids.astype(np.int64),
            positions=pos.astype(np.float32).reshape(-1, 2),
            velocities=vel.astype(np.float32).reshape(-1, 2),
            stamp_ns=self._stamp(stamp),
        )

    def safety(self) -> SafetyInputs:
        stamp = 0 if self._origin_ns is None else self._stamp(self.world.time)
        return SafetyInputs(bumper=self.world.bumper, battery_v=BATTERY_V, stamp_ns=stamp)

    # ----- commands -----

    def set_velocity(self, v: float, omega: float) -> None:
        self.world.set_command(v, omega)

    def beep(self) -> None:
        self.world.start_beep(self.beep_duration)
        self.beeps += 1

    # ----- episodes -----

    def episodes(self) -> Episodes:
        return self

    def episode_goal(self) -> tuple[float, float, float]:
        x, y, yaw = (float(a) for a in self.world.goal_in_odom)
        return x, y, yaw

    def episode_outcome(self) -> str | None:
        return self.world.outcome

    def reset(self, seed: int) -> None:
        """Start the episode of `seed`; readings keep their time base (the origin moves to the
        last poll)."""
        self.world = make_world(self.scenario, seed, self.params)
        if self._last_ns is not None:
            self._origin_ns = self._last_ns
        self._carry_ns = 0
        self._scan = None
        self._scan_t = -1
