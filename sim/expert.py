"""A privileged expert planner: the baseline planner of `sli-eval` and the teacher for imitation.

It sees the true state of the world (pedestrian positions and velocities, obstacles, the goal)
and, every control step, samples a grid of (v, ω) commands, rolls each out over a short horizon
through the robot's acceleration limits, predicts the pedestrians at constant velocity, and picks
the command with the best score:

    score = w_progress · (progress towards the goal until a predicted collision
                         + w_arrival · how early the goal is reached, if it is)
          + w_heading · how well the end pose faces the way to the goal
          − w_ped · closeness to pedestrians − w_obs · closeness to obstacles
          − w_collision · how early a predicted collision comes
          − w_turn_change · how far the yaw rate moves from the current one

Progress is measured on the shortest-path distance around the static obstacles (a grid
cost-to-go, computed once per episode and cached), so a box between the robot and its goal is
not a dead end. The cost of changing the yaw rate keeps the expert turning one way round when
both are about as good, so that a planner cloned from it does not learn their average (straight
on). `ExpertPlanner().act(world) -> (v, ω)` is all it offers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sli.sim.costmap import GRID_RESOLUTION, CostToGo
from sli.sim.geometry import norm
from sli.sim.params import SimParams
from sli.sim.world import World

FACING_SLACK = 1.5 * GRID_RESOLUTION  # m: what the cost-to-go grid may be off by over 0.5 m
_SLACK = 1e-6  # m, far more than the rounding of a rollout's sums of steps


@dataclass(frozen=True)
class ExpertConfig:
    horizon: float = 2.4  # s of rollout
    rollout_step: float = 0.2  # s between rollout points
    v_samples: int = 7  # linear speeds from v_min to v_max
    w_samples: int = 13  # yaw rates from -w_max to w_max
    ped_margin: float = 0.05  # m, predicted clearance below this counts as a collision
    # The planner sees obstacles on a 0.125 m grid: an expert that shaves them closer than a
    # cell teaches a margin that its clone cannot see (docs/experiments.md).
    obs_margin: float = 0.15  # m
    ped_comfort: float = 0.5  # m, clearance below this costs
    obs_comfort: float = 0.6  # m
    w_progress: float = 1.0
    w_arrival: float = 1.0  # bonus for reaching the goal, shrinking with the time it takes
    w_heading: float = 0.15
    w_ped: float = 1.0
    w_obs: float = 1.5
    w_collision: float = 4.0
    w_turn_change: float = 0.4  # cost of a yaw-rate change of 2·w_max from the current one
    ped_hard_time: float = 0.6  # s, a predicted pedestrian hit this soon is all but forbidden
    reaction_time: float = 0.5  # s added to the braking time when judging obstacle hits
    heading_lookahead: float = 0.5  # m ahead of a pose where facing the path is judged
    costmap_inflation: float = 0.05  # m beyond the robot radius that the cost-to-go avoids


@dataclass(frozen=True)
class _CommandGrid:
    """The sampled commands and the bounds of their rate-limited ramps: they depend only on the
    robot's limits and the config, so they are made once, not every step."""

    v: np.ndarray  # [V] linear speeds
    w: np.ndarray  # [W] yaw rates
    cand_v: np.ndarray  # [K = V·W] speed of each command, speed-major
    cand_w: np.ndarray  # [K] yaw rate of each command
    v_fall: np.ndarray  # [H] how far the speed can fall by each rollout point's mid-time
    v_rise: np.ndarray  # [H] and rise
    w_fall: np.ndarray  # [H] how far the yaw rate can shrink in magnitude
    w_grow: np.ndarray  # [H] and grow
    brake_window: np.ndarray  # [K] s: braking time from each speed plus the reaction time
    no_hits: np.ndarray  # [K] the first-hit index of rollouts that hit nothing: H

    @staticmethod
    def make(p: SimParams, c: ExpertConfig, mid: np.ndarray) -> _CommandGrid:
        v = np.linspace(p.v_min, p.v_max, c.v_samples)
        w = np.linspace(-p.w_max, p.w_max, c.w_samples)
        cand_v, cand_w = (a.ravel() for a in np.meshgrid(v, w, indexing="ij"))
        return _CommandGrid(
            v,
            w,
            cand_v,
            cand_w,
            v_fall=-p.decel_v * mid,
            v_rise=p.accel_v * mid,
            w_fall=p.decel_w * mid,
            w_grow=p.accel_w * mid,
            brake_window=cand_v / p.decel_v + c.reaction_time,
            no_hits=np.full(cand_v.size, len(mid)),
        )


class ExpertPlanner:
    def __init__(self, config: ExpertConfig | None = None):
        self.config = config or ExpertConfig()
        c = self.config
        self._steps = max(1, round(c.horizon / c.rollout_step))
        self._times = c.rollout_step * np.arange(1, self._steps + 1)
        self._mid = self._times - c.rollout_step / 2.0
        self._hit_times = np.append(self._times, np.inf)  # indexed by a first hit, H for none
        self._step_index = np.arange(self._steps)
        # Near-term closeness matters more than what a constant-velocity guess says later.
        weights = np.linspace(1.0, 0.3, self._steps)
        self._weights = weights / weights.sum()
        self._costmap: CostToGo | None = None
        self._costmap_key: tuple | None = None
        self._grid: _CommandGrid | None = None
        self._grid_key: tuple | None = None

    def act(self, world: World) -> tuple[float, float]:
        """The command (v, ω) for the robot of `world` now."""
        p, c = world.params, self.config
        g = self._command_grid(p)
        cand_v, cand_w = g.cand_v, g.cand_w
        x, y, yaw, v0, w0 = world.robot
        dt, steps, look = c.rollout_step, self._steps, c.heading_lookahead
        # The speed ramp depends on the sampled speed only and the turn on the yaw rate only:
        # each is made per sample, [V, H] and [W, H], and the paths [V, W, H] combine them.
        v_path = v0 + np.clip((g.v - v0)[:, None], g.v_fall, g.v_rise)
        growing = (g.w * w0 >= 0.0) & (np.abs(g.w) > abs(w0))
        w_rise = np.where(growing[:, None], g.w_grow, g.w_fall)
        w_path = w0 + np.clip((g.w - w0)[:, None], -g.w_fall, w_rise)
        turned = w_path * dt
        heading = yaw + np.cumsum(turned, axis=1)
        heading_mid = heading - turned / 2.0
        # The cost-to-go is looked up once: row 0 holds the rollout points, row 1 the points
        # `look` ahead of them, and the last column the robot now and the point ahead of it.
        qx, qy = np.empty((2, cand_v.size * steps + 1)), np.empty((2, cand_v.size * steps + 1))
        paths = (len(g.v), len(g.w), steps)
        for q, start, trig in ((qx, x, np.cos), (qy, y, np.sin)):
            rollout = q[0, :-1].reshape(paths)
            np.cumsum(v_path[:, None] * trig(heading_mid) * dt, axis=2, out=rollout)
            rollout += start
            np.add(rollout, look * trig(heading), out=q[1, :-1].reshape(paths))
            q[:, -1] = start, start + look * trig(yaw)
        px, py = qx[0, :-1].reshape(-1, steps), qy[0, :-1].reshape(-1, steps)  # [K, H]

        ped_gap = self._pedestrian_gap(world, px, py)
        hit_ped = _first_below(ped_gap, c.ped_margin)
        if world.obstacles.count:
            obs_gap = world.obstacles.clearance(np.stack([px, py], axis=-1)) - p.robot_radius
            hit_obs = _first_below(obs_gap, c.obs_margin)
            obs_cost = _closeness(obs_gap, c.obs_comfort) @ self._weights
        else:  # what an infinite clearance comes to: no hit, no cost
            hit_obs, obs_cost = g.no_hits, 0.0
        safe_until = self._step_index < np.minimum(hit_ped, hit_obs)[:, None]

        cost = self._cost_function(world)(qx, qy)
        facing_all = _facing(cost[0] - cost[1], look)
        d0, facing_now = cost[0, -1], facing_all[-1]
        d = cost[0, :-1].reshape(-1, steps)
        best = np.where(safe_until, d, d0).min(axis=1)
        progress = (d0 - best) / (p.v_max * c.horizon)
        # Every rollout that reaches the goal gains the same distance: the sooner, the better.
        arrives = safe_until & (d < p.goal_tolerance)
        reached = arrives.any(axis=1)
        arrival = 1.0 - np.argmax(arrives, axis=1) / steps
        progress += c.w_arrival * np.where(reached, arrival, 0.0)
        # How well the robot faces the way to the goal, at its best moment before any hit.
        facing = facing_all[:-1].reshape(-1, steps)
        facing = np.maximum(np.where(safe_until, facing, -np.inf).max(axis=1), facing_now)
        heading_term = np.where(reached, 1.0, facing)
        ped_cost = _closeness(ped_gap, c.ped_comfort) @ self._weights
        # A predicted pedestrian hit is bad the sooner it comes, and very bad within
        # `ped_hard_time`; an obstacle hit is very bad if it comes before the robot could still
        # brake for it at a later decision, and harmless beyond.
        t_ped = self._hit_times[hit_ped]
        t_obs = self._hit_times[hit_obs]
        early_ped = 1.0 - hit_ped / steps
        ped_hit_cost = early_ped**2 + (t_ped <= c.ped_hard_time)
        brake_window = g.brake_window
        obs_hit_cost = np.where(t_obs <= brake_window, 2.0 - t_obs / brake_window, 0.0)
        score = (
            c.w_progress * progress
            + c.w_heading * heading_term
            - c.w_ped * ped_cost
            - c.w_obs * obs_cost
            - c.w_collision * (ped_hit_cost + obs_hit_cost)
            - c.w_turn_change * np.abs(cand_w - w0) / (2.0 * p.w_max)
        )
        k = int(np.argmax(score))
        return float(cand_v[k]), float(cand_w[k])

    def __call__(self, world: World) -> tuple[float, float]:
        return self.act(world)

    def _command_grid(self, p: SimParams) -> _CommandGrid:
        key = (p.v_min, p.v_max, p.w_max, p.accel_v, p.decel_v, p.accel_w, p.decel_w)
        if key != self._grid_key:
            self._grid = _CommandGrid.make(p, self.config, self._mid)
            self._grid_key = key
        return self._grid

    def _cost_function(self, world: World) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """Distance-to-goal function of (x, y) for this world: around obstacles if it has any."""
        goal = world.goal
        if world.obstacles.count == 0:
            gx, gy = goal[0], goal[1]
            return lambda x, y: norm(x - gx, y - gy)
        key = (id(world.obstacles), goal.tobytes())
        if key != self._costmap_key:
            inflate = world.params.robot_radius + self.config.costmap_inflation
            self._costmap = CostToGo(world.obstacles, goal, inflate, world.robot[None, :2])
            self._costmap_key = key
        return self._costmap.value

    def _pedestrian_gap(self, world: World, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Clearance [K, H] between the robot's body along each rollout (points px, py) and the
        nearest pedestrian body predicted at constant velocity.

        A pedestrian who stays farther than the comfort distance from all the robot can reach
        by each rollout time is left out: where it would be the nearest, the clearance is
        beyond comfort either way, which costs nothing and is no hit."""
        p, c, times = world.params, self.config, self._times
        act = world.ped_active
        pos, vel = world.ped_pos[act], world.ped_vel[act]
        fx = pos[:, 0, None] + vel[:, 0, None] * times  # [N, H]
        fy = pos[:, 1, None] + vel[:, 1, None] * times
        x, y, _, v0, _ = world.robot
        speed = max(abs(v0), abs(p.v_min), abs(p.v_max))
        bodies = p.robot_radius + p.ped_radius
        # The slack covers the rounding of the rollouts' sums.
        within = speed * times + (bodies + max(c.ped_comfort, c.ped_margin) + _SLACK)
        far = (norm(fx - x, fy - y) >= within).all(axis=1)  # a NaN position is not far
        if far.all():
            return np.full(px.shape, np.inf)
        near = ~far
        # Pedestrians along the first axis: reducing over it is an elementwise minimum.
        dx = px - fx[near, None]  # [N, K, H]
        dy = py - fy[near, None]
        dx *= dx
        dy *= dy
        dx += dy
        return np.sqrt(dx.min(axis=0)) - bodies


def _first_below(values: np.ndarray, limit: float) -> np.ndarray:
    """Index of the first entry below `limit` per row of `values` [K, H], or H where none is."""
    below = np.ones((values.shape[0], values.shape[1] + 1), bool)  # a last column for none
    np.less(values, limit, out=below[:, :-1])
    return np.argmax(below, axis=1)


def _facing(drop: np.ndarray | float, lookahead: float) -> np.ndarray:
    """How well a pose faces the way to the goal, from the fall of the cost-to-go over
    `lookahead` m straight ahead of it: 1 along the path, -1 against it (or into an obstacle).
    Along a free path the cost-to-go falls by at most the distance moved, plus the grid's
    interpolation error; a larger fall means the point ahead lies across an obstacle, which
    says nothing about the way round it, so it counts as 0."""
    across = drop > lookahead + FACING_SLACK
    return np.where(across, 0.0, np.clip(drop / lookahead, -1.0, 1.0))


def _closeness(gap: np.ndarray, comfort: float) -> np.ndarray:
    """0 at `comfort` or farther, rising to 1 at contact (and beyond when overlapping)."""
    return np.maximum(comfort - gap, 0.0) / comfort
