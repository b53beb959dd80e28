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

from dataclasses import dataclass

import numpy as np

from sli.sim.costmap import GRID_RESOLUTION, CostToGo
from sli.sim.world import World

FACING_SLACK = 1.5 * GRID_RESOLUTION  # m: what the cost-to-go grid may be off by over 0.5 m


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


class ExpertPlanner:
    def __init__(self, config: ExpertConfig | None = None):
        self.config = config or ExpertConfig()
        c = self.config
        self._steps = max(1, round(c.horizon / c.rollout_step))
        self._times = c.rollout_step * np.arange(1, self._steps + 1)
        # Near-term closeness matters more than what a constant-velocity guess says later.
        weights = np.linspace(1.0, 0.3, self._steps)
        self._weights = weights / weights.sum()
        self._costmap: CostToGo | None = None
        self._costmap_key: tuple | None = None

    def act(self, world: World) -> tuple[float, float]:
        """The command (v, ω) for the robot of `world` now."""
        p, c = world.params, self.config
        vs = np.linspace(p.v_min, p.v_max, c.v_samples)
        ws = np.linspace(-p.w_max, p.w_max, c.w_samples)
        cand_v, cand_w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        x, y, yaw, v0, w0 = world.robot
        dt, times = c.rollout_step, self._times
        mid = times - dt / 2.0
        v_path = _ramp(v0, cand_v, p.accel_v, p.decel_v, mid)
        growing = (cand_w * w0 >= 0.0) & (np.abs(cand_w) > abs(w0))
        w_up = np.where(growing, p.accel_w, p.decel_w)
        w_path = w0 + np.clip((cand_w - w0)[:, None], -p.decel_w * mid, w_up[:, None] * mid)
        heading = yaw + np.cumsum(w_path * dt, axis=1)
        heading_mid = heading - w_path * dt / 2.0
        px = x + np.cumsum(v_path * np.cos(heading_mid) * dt, axis=1)
        py = y + np.cumsum(v_path * np.sin(heading_mid) * dt, axis=1)
        points = np.stack([px, py], axis=-1)  # [K, H, 2]

        ped_gap = self._pedestrian_gap(world, points, times)
        obs_gap = world.obstacles.clearance(points) - p.robot_radius
        hit_ped = _first(ped_gap < c.ped_margin, self._steps)
        hit_obs = _first(obs_gap < c.obs_margin, self._steps)
        safe_until = np.arange(self._steps)[None, :] < np.minimum(hit_ped, hit_obs)[:, None]

        cost_to_go = self._cost_function(world)
        d0 = float(cost_to_go(world.robot[:2]))
        d = cost_to_go(points)
        best = np.where(safe_until, d, d0).min(axis=1)
        progress = (d0 - best) / (p.v_max * c.horizon)
        # Every rollout that reaches the goal gains the same distance: the sooner, the better.
        arrives = safe_until & (d < p.goal_tolerance)
        reached = arrives.any(axis=1)
        progress += c.w_arrival * np.where(reached, 1.0 - _first(arrives, 0) / self._steps, 0.0)
        # How well the robot faces the way to the goal, at its best moment before any hit.
        look = c.heading_lookahead
        ahead = points + look * np.stack([np.cos(heading), np.sin(heading)], -1)
        facing = _facing(d - cost_to_go(ahead), look)
        now_ahead = world.robot[:2] + look * np.array([np.cos(yaw), np.sin(yaw)])
        facing_now = _facing(d0 - float(cost_to_go(now_ahead)), look)
        facing = np.maximum(np.where(safe_until, facing, -np.inf).max(axis=1), facing_now)
        heading_term = np.where(reached, 1.0, facing)
        ped_cost = _closeness(ped_gap, c.ped_comfort) @ self._weights
        obs_cost = _closeness(obs_gap, c.obs_comfort) @ self._weights
        # A predicted pedestrian hit is bad the sooner it comes, and very bad within
        # `ped_hard_time`; an obstacle hit is very bad if it comes before the robot could still
        # brake for it at a later decision, and harmless beyond.
        t_ped = np.append(times, np.inf)[hit_ped]
        t_obs = np.append(times, np.inf)[hit_obs]
        early_ped = 1.0 - hit_ped / self._steps
        ped_hit_cost = early_ped**2 + (t_ped <= c.ped_hard_time)
        brake_window = cand_v / p.decel_v + c.reaction_time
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

    def _cost_function(self, world: World):
        """Distance-to-goal function for this world: around obstacles if it has any."""
        goal = world.goal
        if world.obstacles.count == 0:
            return lambda pts: np.linalg.norm(np.asarray(pts) - goal[:2], axis=-1)
        key = (id(world.obstacles), goal.tobytes())
        if key != self._costmap_key:
            inflate = world.params.robot_radius + self.config.costmap_inflation
            self._costmap = CostToGo(world.obstacles, goal, inflate, world.robot[None, :2])
            self._costmap_key = key
        return self._costmap.value

    @staticmethod
    def _pedestrian_gap(world: World, points: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Clearance [K, H] between the robot's body along each rollout and the nearest
        pedestrian body predicted at constant velocity."""
        act = world.ped_active
        if not act.any():
            return np.full(points.shape[:2], np.inf)
        pos, vel = world.ped_pos[act], world.ped_vel[act]
        future = pos[:, None] + vel[:, None] * times[None, :, None]  # [N, H, 2]
        # Pedestrians along the first axis: reducing over it is an elementwise minimum.
        dx = points[None, :, :, 0] - future[:, None, :, 0]
        dy = points[None, :, :, 1] - future[:, None, :, 1]
        nearest = np.sqrt((dx * dx + dy * dy).min(axis=0))
        return nearest - (world.params.robot_radius + world.params.ped_radius)


def _ramp(start: float, targets: np.ndarray, up: float, down: float, t: np.ndarray) -> np.ndarray:
    """Values [K, H] at times t of ramps from `start` to each target under rate limits."""
    return start + np.clip((targets - start)[:, None], -down * t, up * t)


def _first(flags: np.ndarray, none: int) -> np.ndarray:
    """Index of the first True per row of `flags` [K, H], or `none` where there is none."""
    return np.where(flags.any(axis=1), np.argmax(flags, axis=1), none)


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
