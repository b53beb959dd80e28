"""The simulated world: one robot, pedestrians and static obstacles, stepped on a fine time grid.

Time advances in whole fine steps (`params.fine_step`, 10 ms by default). Pedestrians decide a new
velocity every `ped_period` (ORCA towards their goal plus the ERVO push while the robot beeps, or
the next stretch of a replayed trajectory) and walk straight in between; the robot integrates its
command through its acceleration limits at every fine step. Collisions, arrival at the goal and
the closest approach to a pedestrian are checked at every fine step; the first event decides the
episode's outcome, which then stays fixed (the bodies are not stopped: there is no contact
physics, so a simulated robot that keeps driving overlaps what it hit).

All changing state lives in numpy arrays and two random generators (`rng_world` for the dynamics,
`rng_sensor` for sensor noise, so reading a sensor never changes what happens next); `copy()`
and `get_state()`/`set_state()` snapshot it for counterfactual rollouts.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sli.sim import tracker
from sli.sim.crowd import OrcaSolver, ervo_push, preferred_velocities
from sli.sim.geometry import Obstacles, norm
from sli.sim.laser import Laser
from sli.sim.params import SimParams
from sli.sim.replay import Trajectories
from sli.sim.robot import clamp_command, integrate
from sli.spec import wrap_angle

# Episode outcomes.
SUCCESS = "success"
PED_COLLISION = "ped_collision"
OBS_COLLISION = "obs_collision"
TIMEOUT = "timeout"
OUTCOMES = (SUCCESS, PED_COLLISION, OBS_COLLISION, TIMEOUT)
# When two events happen in the same fine step, a collision wins over reaching the goal.
_PRIORITY = {PED_COLLISION: 0, OBS_COLLISION: 1, SUCCESS: 2}

# Kobuki bumper bits by the bearing of the contact in the robot frame (front half only).
BUMPER_RIGHT, BUMPER_CENTRE, BUMPER_LEFT = 1, 2, 4
_BUMPER_SIDE = math.radians(30.0)
_LEG_SIDES = np.array([[1.0], [-1.0]])  # left, right of the walking direction

# (pedestrian index, its position, its current goal, generator) -> next goal, or None to stop.
ArrivalPolicy = Callable[[int, np.ndarray, np.ndarray, np.random.Generator], np.ndarray | None]


@dataclass(frozen=True, eq=False)
class ReplaySource:
    """Replayed pedestrians: `columns` of `trajectories`, episode time 0 = file time `t0`."""

    trajectories: Trajectories
    columns: np.ndarray
    t0: float


@dataclass(frozen=True, eq=False)
class ScenarioSetup:
    """What a scenario builder decides; the world starts from it."""

    name: str
    robot_pose: np.ndarray  # [3] x, y, yaw
    goal: np.ndarray  # [3] x, y, yaw
    obstacles: Obstacles
    ped_ids: np.ndarray  # [n] int64
    ped_pos: np.ndarray  # [n, 2]
    ped_goals: np.ndarray  # [n, 2] (replay: unused, the trajectories' last points)
    ped_speeds: np.ndarray  # [n] preferred speeds, m/s
    arrival: ArrivalPolicy | None  # None: pedestrians stop at their goal
    replay: ReplaySource | None = None


# Names of the attributes that change while stepping (what a snapshot holds).
_STATE = [
    "t",
    "robot",
    "command",
    "odom",
    "ped_pos",
    "ped_vel",
    "ped_goal",
    "ped_moving",
    "ped_active",
    "ped_heading",
    "ped_walked",
    "ped_base",
    "walked_base",
    "decided_at",
    "beep_until",
    "next_decision",
    "outcome",
    "outcome_time",
    "min_ped_distance",
    "bumper",
    "history",
    "rng_world",
    "rng_sensor",
]


class World:
    def __init__(
        self,
        params: SimParams,
        setup: ScenarioSetup,
        seed: int,
        rng_world: np.random.Generator,
        rng_sensor: np.random.Generator,
    ):
        self.params = params.validate()
        self.scenario = setup.name
        self.seed = seed
        self.obstacles = setup.obstacles
        self.goal = np.array(setup.goal, dtype=np.float64)
        self.goal.setflags(write=False)
        self.ped_ids = np.asarray(setup.ped_ids, dtype=np.int64)
        self.ped_speeds = np.asarray(setup.ped_speeds, dtype=np.float64)
        self._arrival = setup.arrival
        self._replay = setup.replay
        self._laser = Laser(params)
        n = len(self.ped_ids)
        self._follows_replay = setup.replay is not None and params.replay_mode == "reactive"
        max_speed = params.replay_max_speed if self._follows_replay else None
        reactive = n > 0 and (setup.replay is None or self._follows_replay)
        self._solver = (
            OrcaSolver(params, n, setup.obstacles, params.ped_sees_robot, max_speed)
            if reactive
            else None
        )
        self._time_limit = params.max_steps * params.fine_per_control
        # Where pedestrians not in the scene stand for ORCA: far apart, out of every neighbourhood.
        self._far_away = np.column_stack([1e6 + 100.0 * np.arange(n), np.zeros(n)])

        self.t = 0
        self.robot = np.array([*setup.robot_pose, 0.0, 0.0], dtype=np.float64)
        self.command = np.zeros(2)
        self.odom = self.robot[:3].copy()
        self.ped_pos = np.array(setup.ped_pos, dtype=np.float64).reshape(n, 2)
        self.ped_vel = np.zeros((n, 2))
        self.ped_goal = np.array(setup.ped_goals, dtype=np.float64).reshape(n, 2)
        self.ped_moving = np.ones(n, bool)
        self.ped_active = np.ones(n, bool)
        d = self.ped_goal - self.ped_pos
        self.ped_heading = np.arctan2(d[:, 1], d[:, 0])
        self.ped_walked = np.zeros(n)
        self.beep_until = 0
        self.next_decision = 0
        self.outcome: str | None = None
        self.outcome_time = math.nan
        self.min_ped_distance = math.inf
        self.bumper = 0
        self.history = tracker.History(params, n)
        self.rng_world = rng_world
        self.rng_sensor = rng_sensor
        # Replaces the simulated tracker's report when set (a laser people tracker under test).
        self.track_source: Callable[[World], tuple] | None = None
        if self._replay is not None:
            self._sample_replay()
        self.history.push(0.0, self.ped_pos, self.ped_vel, self.ped_active)
        self._mark_decision()

    # ----- time and commands -----

    @property
    def time(self) -> float:
        """Seconds since the episode started."""
        return self.t * self.params.fine_step

    @property
    def beeping(self) -> bool:
        return self.t < self.beep_until

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def set_command(self, v: float, omega: float) -> None:
        """The (v, ω) the base should reach (clamped to its bounds, reached under its limits)."""
        self.command[:] = clamp_command(self.params, v, omega)

    def start_beep(self, duration: float) -> None:
        """The robot beeps for `duration` seconds from now (extending a beep in progress)."""
        steps = round(duration / self.params.fine_step)
        self.beep_until = max(self.beep_until, self.t + steps)

    def step(self, v: float, omega: float, beep: bool = False) -> None:
        """One control step: command (v, ω), beeping during the step if `beep`."""
        self.set_command(v, omega)
        if beep:
            self.start_beep(self.params.control_period)
        self.advance(self.params.fine_per_control)

    def advance(self, fine_steps: int) -> None:
        """Advance by `fine_steps` fine steps under the current command."""
        per_ped = self.params.fine_per_ped
        remaining = int(fine_steps)
        while remaining > 0:
            if self.t >= self.next_decision:
                self._decide_pedestrians()
                self.next_decision = self.t + per_ped
            chunk = min(remaining, self.next_decision - self.t)
            self._integrate(chunk)
            remaining -= chunk
        if self.outcome is None and self.t >= self._time_limit:
            self.outcome = TIMEOUT
            self.outcome_time = self._time_limit * self.params.fine_step

    # ----- pedestrians -----

    def _decide_pedestrians(self) -> None:
        p = self.params
        if len(self.ped_ids) == 0:
            return
        if self._replay is not None and not self._follows_replay:
            self._sample_replay()
        else:
            if self._replay is None:
                self._update_goals()
                pref = preferred_velocities(
                    self.ped_pos, self.ped_goal, self.ped_speeds, self.ped_moving, p.ped_period
                )
            else:
                pref = self._recorded_course()
            robot_xy = self.robot[:2]
            yaw, v = self.robot[2], self.robot[3]
            robot_vel = np.array([v * math.cos(yaw), v * math.sin(yaw)])
            everyone = bool(self.ped_active.all())
            act = self.ped_active[:, None]
            pos = self.ped_pos if everyone else np.where(act, self.ped_pos, self._far_away)
            vel = self._solver.velocities(pos, self.ped_vel, pref, robot_xy, robot_vel)
            if self.beeping:
                vel += ervo_push(self.ped_pos, robot_xy, p.beep_radius, p.beep_push)
            self.ped_vel = vel if everyone else np.where(act, vel, 0.0)
        speed = norm(self.ped_vel[:, 0], self.ped_vel[:, 1])
        walking = speed > 0.05
        self.ped_heading = np.where(
            walking, np.arctan2(self.ped_vel[:, 1], self.ped_vel[:, 0]), self.ped_heading
        )
        self.history.push(self.time, self.ped_pos, self.ped_vel, self.ped_active)
        self._mark_decision()

    def _mark_decision(self) -> None:
        """Pedestrians walk from here at constant velocity until the next decision; positions
        are computed from this base so that splitting time differently gives the same bits."""
        self.ped_base = self.ped_pos.copy()
        self.walked_base = self.ped_walked.copy()
        self.decided_at = self.t

    def _sample_replay(self) -> None:
        """Replayed pedestrians: where the file puts them now, and the velocity that takes them
        to where it puts them one pedestrian period later."""
        src, period = self._replay, self.params.ped_period
        now = src.t0 + self.time
        pos, present = src.trajectories.at(now, src.columns)
        ahead, present_ahead = src.trajectories.at(now + period, src.columns)
        self.ped_pos = pos
        self.ped_vel = np.where((present & present_ahead)[:, None], (ahead - pos) / period, 0.0)
        self.ped_active = present

    def _recorded_course(self) -> np.ndarray:
        """Reactive replay: pedestrians present in the file now are in the scene (one entering
        appears where the file puts it); each would like to walk at its recorded velocity plus
        what closes its gap to the recorded position within `replay_return_time`."""
        src, p = self._replay, self.params
        now = src.t0 + self.time
        recorded, present = src.trajectories.at(now, src.columns)
        ahead, present_ahead = src.trajectories.at(now + p.ped_period, src.columns)
        entering = present & ~self.ped_active
        self.ped_pos[entering] = recorded[entering]
        self.ped_active = present
        course = (present & present_ahead)[:, None]
        pref = (ahead - recorded) / p.ped_period + (recorded - self.ped_pos) / p.replay_return_time
        return np.where(course, pref, 0.0)

    def _update_goals(self) -> None:
        d = self.ped_goal - self.ped_pos
        arrived = self.ped_moving & (norm(d[:, 0], d[:, 1]) < self.params.ped_goal_tolerance)
        for i in np.flatnonzero(arrived):
            new_goal = None
            if self._arrival is not None:
                new_goal = self._arrival(int(i), self.ped_pos[i], self.ped_goal[i], self.rng_world)
            if new_goal is None:
                self.ped_moving[i] = False
            else:
                self.ped_goal[i] = new_goal

    # ----- integration and events -----

    def _integrate(self, m: int) -> None:
        p = self.params
        dt = p.fine_step
        traj = integrate(self.robot, (float(self.command[0]), float(self.command[1])), m, p)
        since = self.t - self.decided_at
        elapsed = dt * np.arange(since + 1, since + m + 1)  # since the last decision
        ped_d = np.full(m, np.inf)
        n_active = 0
        if len(self.ped_ids):
            act = self.ped_active
            n_active = int(np.count_nonzero(act))
            everyone = n_active == len(act)
            base, vel = self.ped_base, self.ped_vel
            if not everyone:
                base, vel = base[act], vel[act]
            path = base[None] + vel[None] * elapsed[:, None, None]
            if n_active:
                dist = norm(path[..., 0] - traj[:, 0, None], path[..., 1] - traj[:, 1, None])
                ped_d = dist.min(axis=1)
                self.ped_pos[act] = path[-1]
            speed = norm(self.ped_vel[:, 0], self.ped_vel[:, 1])
            walked = self.walked_base + speed * elapsed[-1]
            self.ped_walked = walked if everyone else np.where(act, walked, self.ped_walked)
        obs_clear = self.obstacles.clearance(traj[:, :2])
        goal_d = norm(traj[:, 0] - self.goal[0], traj[:, 1] - self.goal[1])
        hit_ped = ped_d < p.robot_radius + p.ped_radius
        hit_obs = obs_clear < p.robot_radius
        if self.outcome is None:
            at_goal = goal_d < p.goal_tolerance
            first = {
                name: int(np.argmax(flags))
                for name, flags in ((PED_COLLISION, hit_ped), (OBS_COLLISION, hit_obs))
                if flags.any()
            }
            if at_goal.any():
                first[SUCCESS] = int(np.argmax(at_goal))
            if first:
                name = min(first, key=lambda k: (first[k], _PRIORITY[k]))
                self.outcome = name
                self.outcome_time = (self.t + first[name] + 1) * dt
        if n_active:
            self.min_ped_distance = min(self.min_ped_distance, float(ped_d.min()))
        self._update_odometry(traj)
        self.t += m
        self.bumper = self._bumper(bool(hit_ped[-1]), bool(hit_obs[-1]))

    def _update_odometry(self, traj: np.ndarray) -> None:
        p = self.params
        if p.odom_noise_v == 0.0 and p.odom_noise_w == 0.0:
            self.odom[:] = self.robot[:3]
            return
        dt, m = p.fine_step, len(traj)
        ds = traj[:, 3] * dt * (1.0 + p.odom_noise_v * self.rng_sensor.standard_normal(m))
        dth = traj[:, 4] * dt * (1.0 + p.odom_noise_w * self.rng_sensor.standard_normal(m))
        yaw = self.odom[2] + np.cumsum(dth)
        mid = yaw - dth / 2.0
        self.odom[0] += float(np.sum(ds * np.cos(mid)))
        self.odom[1] += float(np.sum(ds * np.sin(mid)))
        self.odom[2] = wrap_angle(float(yaw[-1]))

    def _bumper(self, touching_ped: bool, touching_obs: bool) -> int:
        if not (touching_ped or touching_obs):
            return 0
        p = self.params
        x, y, yaw = self.robot[:3]
        directions = []
        if touching_ped:
            d = self.ped_pos[self.ped_active] - (x, y)
            near = norm(d[:, 0], d[:, 1]) < p.robot_radius + p.ped_radius
            directions.append(d[near])
        if touching_obs:
            directions.append(self.obstacles.contact_directions(self.robot[:2], p.robot_radius))
        bits = 0
        for dx, dy in np.concatenate(directions):
            bearing = wrap_angle(math.atan2(dy, dx) - yaw)
            if abs(bearing) <= _BUMPER_SIDE:
                bits |= BUMPER_CENTRE
            elif _BUMPER_SIDE < bearing <= math.pi / 2:
                bits |= BUMPER_LEFT
            elif -math.pi / 2 <= bearing < -_BUMPER_SIDE:
                bits |= BUMPER_RIGHT
        return bits

    # ----- sensors -----

    @property
    def laser_angles(self) -> np.ndarray:
        return self._laser.angles

    def pedestrian_discs(self) -> np.ndarray:
        """What the laser sees of the pedestrians present: [k, 3] circles (x, y, r), two swinging
        legs each, or one body disc each (`laser_ped_model`)."""
        p = self.params
        act = self.ped_active
        pos, heading = self.ped_pos[act], self.ped_heading[act]
        if p.laser_ped_model == "discs":
            return np.column_stack([pos, np.full(len(pos), p.ped_radius)])
        fx, fy = np.cos(heading), np.sin(heading)
        swing = p.leg_swing * np.sin(2.0 * np.pi * self.ped_walked[act] / p.leg_stride)
        # Both sides at once: the left legs (side +1), then the right legs (side −1).
        along = _LEG_SIDES * swing
        across = _LEG_SIDES * (p.leg_spacing / 2.0)
        legs = np.empty((2, len(pos), 3))
        legs[..., 0] = pos[:, 0] + along * fx - across * fy
        legs[..., 1] = pos[:, 1] + along * fy + across * fx
        legs[..., 2] = p.leg_radius
        return legs.reshape(-1, 3)

    def scan(self, no_return: float = np.nan, rng: np.random.Generator | None = None) -> np.ndarray:
        """Laser ranges float32 [laser_beams] from the robot's pose now (`no_return` where a
        beam has no return within range, NaN where it is too near), with noise from `rng`
        (default: the world's sensor generator)."""
        circles = np.concatenate([self.obstacles.circles, self.pedestrian_discs()])
        segments = self.obstacles.segments
        rng = self.rng_sensor if rng is None else rng
        return self._laser.scan(self.robot[:3], circles, segments, rng, no_return)

    def robot_scan(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """The scan as the robot reports it (sli.drivers.base.Scan): a beam with no return
        within range is +inf, free space up to the range limit, not NaN (invalid)."""
        return self.scan(no_return=np.inf, rng=rng)

    def tracks(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Tracker report (stamp s, ids [n], positions [n, 2], velocities [n, 2]) in the
        odometry frame."""
        if self.track_source is not None:
            return self.track_source(self)
        stamp, ids, pos, vel = tracker.observe(
            self.params, self.history, self.time, self.ped_ids, self.robot[:2], self.rng_sensor
        )
        return stamp, ids, *self.world_to_odom(pos, vel)

    def world_to_odom(self, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and vectors from the world frame into the (drifting) odometry frame."""
        if self._odom_is_world():
            return pos, vel
        dyaw = self.odom[2] - self.robot[2]
        c, s = math.cos(dyaw), math.sin(dyaw)
        rot = np.array([[c, -s], [s, c]])
        return (pos - self.robot[:2]) @ rot.T + self.odom[:2], vel @ rot.T

    def _odom_is_world(self) -> bool:
        """Whether the odometry frame is still the world frame (no drift, or none yet)."""
        (ox, oy, oyaw), (x, y, yaw) = self.odom.tolist(), self.robot[:3].tolist()
        return oyaw - yaw == 0.0 and ox == x and oy == y

    @property
    def goal_in_odom(self) -> np.ndarray:
        """The goal (x, y, yaw) in the odometry frame (the world frame until odometry drifts)."""
        xy, _ = self.world_to_odom(self.goal[None, :2], np.zeros((1, 2)))
        yaw = wrap_angle(self.goal[2] + self.odom[2] - self.robot[2])
        return np.array([xy[0, 0], xy[0, 1], yaw])

    # ----- snapshots -----

    def get_state(self) -> dict:
        """A deep copy of everything that changes while stepping."""
        return {name: _copy_value(getattr(self, name)) for name in _STATE}

    def set_state(self, state: dict) -> None:
        """Restore a `get_state()` snapshot (of this world or of a copy of it)."""
        for name in _STATE:
            setattr(self, name, _copy_value(state[name]))

    def copy(self) -> World:
        """An independent world in the same state; static parts (obstacles, the ORCA solver,
        replayed trajectories) are shared, they never change."""
        other = copy.copy(self)
        other.set_state(self.get_state())
        other.track_source = copy.deepcopy(self.track_source)  # trackers keep state
        return other


def _copy_value(value):
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, tracker.History):
        return value.copy()
    if isinstance(value, np.random.Generator):
        return copy.deepcopy(value)
    return value
