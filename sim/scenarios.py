"""The paper's scenarios, seeded and reproducible: `make_world(name, seed, params) -> World`.

- random: a square arena with `random_obstacles` boxes/circles, the robot and `n_pedestrians`
  placed at random free points (nothing overlaps anything, with `spawn_clearance` to spare),
  random goals; pedestrians that arrive pick a new random goal (`random_arrival`).
- circular: the robot and the pedestrians on a circle of random radius, spaced so no bodies
  overlap, each heading to the opposite point; on arrival they stop or walk back
  (`circular_arrival`). No obstacles.
- replay: pedestrians follow a window of real trajectories (ETH/UCY file), non-reactive; the
  robot crosses their area between two points clear of them at the start.

One seed drives everything: `SeedSequence(seed)` spawns the generators of the layout, of the
dynamics (goal re-picks) and of the sensors, so the same seed gives the same episode bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from sli.sim.geometry import Obstacles, arena_walls, norm
from sli.sim.params import SCENARIOS, SimParams
from sli.sim.replay import load_trajectories
from sli.sim.world import ReplaySource, ScenarioSetup, World

_TRIES = (
    2000  # rejection-sampling attempts per placed body before the layout is declared impossible
)


def make_world(scenario: str, seed: int, params: SimParams | None = None) -> World:
    """A fresh world for episode `seed` of `scenario`; ValueError for a bad name, seed or
    parameters, or a layout that cannot be placed."""
    params = (params or SimParams()).validate()
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}: expected one of {', '.join(SCENARIOS)}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"episode seed must be a non-negative integer, got {seed!r}")
    layout_seq, world_seq, sensor_seq = np.random.SeedSequence(int(seed)).spawn(3)
    rng = np.random.default_rng(layout_seq)
    builder = {"random": _random, "circular": _circular, "replay": _replay}[scenario]
    setup = builder(params, rng)
    return World(
        params,
        setup,
        int(seed),
        np.random.default_rng(world_seq),
        np.random.default_rng(sensor_seq),
    )


def custom_world(
    robot_pose,
    goal,
    ped_pos=(),
    ped_goals=None,
    ped_speeds=None,
    obstacles: Obstacles | None = None,
    params: SimParams | None = None,
    seed: int = 0,
) -> World:
    """A hand-made situation (tests, labelling): the robot at `robot_pose` (x, y, yaw) heading
    for `goal` (x, y[, yaw]), pedestrians at `ped_pos` walking to `ped_goals` (default: stay)
    at `ped_speeds` (default: the fastest preferred speed) and stopping there."""
    params = (params or SimParams()).validate()
    ped_pos = np.asarray(ped_pos, dtype=np.float64).reshape(-1, 2)
    n = len(ped_pos)
    ped_goals = ped_pos if ped_goals is None else np.asarray(ped_goals, dtype=np.float64)
    speeds = np.full(n, params.ped_pref_speed_max) if ped_speeds is None else ped_speeds
    goal = np.asarray(goal, dtype=np.float64)
    if len(goal) == 2:
        goal = np.append(goal, math.atan2(goal[1] - robot_pose[1], goal[0] - robot_pose[0]))
    setup = ScenarioSetup(
        name="custom",
        robot_pose=np.asarray(robot_pose, dtype=np.float64),
        goal=goal,
        obstacles=obstacles or Obstacles(),
        ped_ids=np.arange(n),
        ped_pos=ped_pos,
        ped_goals=ped_goals.reshape(n, 2),
        ped_speeds=np.asarray(speeds, dtype=np.float64).reshape(n),
        arrival=None,
    )
    world_seq, sensor_seq = np.random.SeedSequence(seed).spawn(2)
    return World(
        params, setup, seed, np.random.default_rng(world_seq), np.random.default_rng(sensor_seq)
    )


def _sample(rng: np.random.Generator, what: str, accept, draw) -> np.ndarray:
    for _ in range(_TRIES):
        candidate = draw()
        if accept(candidate):
            return candidate
    raise ValueError(
        f"could not place {what} after {_TRIES} tries: the scenario parameters leave no room "
        "(larger arena, fewer or smaller bodies, or smaller gaps)"
    )


def _speeds(params: SimParams, rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(params.ped_pref_speed_min, params.ped_pref_speed_max, n)


def _start_yaw(params: SimParams, rng: np.random.Generator, start, goal) -> float:
    bearing = math.atan2(goal[1] - start[1], goal[0] - start[0])
    return bearing + rng.uniform(-params.robot_yaw_jitter, params.robot_yaw_jitter)


# ----- random -----


def _random_obstacles(params: SimParams, rng: np.random.Generator, half: float) -> Obstacles:
    circles, boxes, placed = [], [], []  # placed: (x, y, bounding radius)
    for k in range(params.random_obstacles):
        if rng.random() < 0.5:
            r = rng.uniform(params.obstacle_circle_radius_min, params.obstacle_circle_radius_max)
            shape, bound = [r], r
        else:
            hx, hy = rng.uniform(params.obstacle_box_side_min, params.obstacle_box_side_max, 2) / 2
            shape, bound = [hx, hy, rng.uniform(0.0, math.pi)], math.hypot(hx, hy)
        if bound >= half:
            raise ValueError("random_arena_size is too small for the obstacle sizes")

        def free(c, bound=bound):
            return all(
                math.hypot(c[0] - x, c[1] - y) >= bound + b + params.obstacle_gap
                for x, y, b in placed
            )

        c = _sample(
            rng, f"obstacle {k + 1}", free, lambda b=bound: rng.uniform(b - half, half - b, 2)
        )
        placed.append((c[0], c[1], bound))
        (circles if len(shape) == 1 else boxes).append([c[0], c[1], *shape])
    walls = arena_walls(half) if params.random_walls else np.zeros((0, 4))
    return Obstacles(circles=np.array(circles), boxes=np.array(boxes), walls=walls)


class RandomGoals:
    """Arrival policy of the random scenario: a new uniformly random free goal, at least half an
    arena side away."""

    def __init__(self, params: SimParams, half: float, obstacles: Obstacles):
        self.half = half - params.ped_radius
        self.clearance = params.ped_radius + params.spawn_clearance
        self.min_dist = half
        self.obstacles = obstacles

    def free(self, point: np.ndarray) -> bool:
        return bool(self.obstacles.clearance(point) >= self.clearance)

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(-self.half, self.half, 2)

    def __call__(self, i: int, pos: np.ndarray, goal: np.ndarray, rng: np.random.Generator):
        for _ in range(100):
            candidate = self.draw(rng)
            if self.free(candidate) and math.dist(candidate, pos) >= self.min_dist:
                return candidate
        return None


def _random(params: SimParams, rng: np.random.Generator) -> ScenarioSetup:
    half = params.random_arena_size / 2.0
    obstacles = _random_obstacles(params, rng, half)
    rr, pr, gap = params.robot_radius, params.ped_radius, params.spawn_clearance
    inner = half - rr - gap

    def robot_free(p):
        return obstacles.clearance(p) >= rr + gap + 0.2

    start = _sample(rng, "the robot", robot_free, lambda: rng.uniform(-inner, inner, 2))

    def goal_ok(p):
        d = math.dist(p, start)
        return robot_free(p) and params.robot_goal_dist_min <= d <= params.robot_goal_dist_max

    goal = _sample(rng, "the robot's goal", goal_ok, lambda: rng.uniform(-inner, inner, 2))
    goals = RandomGoals(params, half, obstacles)
    peds: list[np.ndarray] = []

    def ped_free(p):
        if not goals.free(p) or math.dist(p, start) < rr + pr + params.robot_ped_spawn_gap:
            return False
        return all(math.dist(p, q) >= 2 * pr + gap for q in peds)

    for k in range(params.n_pedestrians):
        peds.append(_sample(rng, f"pedestrian {k + 1}", ped_free, lambda: goals.draw(rng)))
    ped_goals = []
    for k, start_k in enumerate(peds):

        def goal_far(p, s=start_k):
            return goals.free(p) and math.dist(p, s) >= goals.min_dist

        ped_goals.append(
            _sample(rng, f"pedestrian {k + 1}'s goal", goal_far, lambda: goals.draw(rng))
        )
    n = params.n_pedestrians
    yaw = _start_yaw(params, rng, start, goal)
    bearing = math.atan2(goal[1] - start[1], goal[0] - start[0])
    return ScenarioSetup(
        name="random",
        robot_pose=np.array([start[0], start[1], yaw]),
        goal=np.array([goal[0], goal[1], bearing]),
        obstacles=obstacles,
        ped_ids=np.arange(n),
        ped_pos=np.array(peds).reshape(n, 2),
        ped_goals=np.array(ped_goals).reshape(n, 2),
        ped_speeds=_speeds(params, rng, n),
        arrival=goals if params.random_arrival == "repick" else None,
    )


# ----- circular -----


class BackAndForth:
    """Arrival policy of the circular scenario with "repick": walk back to the other end."""

    def __init__(self, starts: np.ndarray, goals: np.ndarray):
        self.starts, self.goals = starts, goals

    def __call__(self, i: int, pos: np.ndarray, goal: np.ndarray, rng: np.random.Generator):
        at_far_end = np.array_equal(goal, self.goals[i])
        return (self.starts if at_far_end else self.goals)[i].copy()


def _circular(params: SimParams, rng: np.random.Generator) -> ScenarioSetup:
    radius = rng.uniform(params.circle_radius_min, params.circle_radius_max)
    n = params.n_pedestrians
    sizes = [params.robot_radius] + [params.ped_radius] * n
    angles: list[float] = []
    for k, size in enumerate(sizes):

        def spaced(a, size=size):
            return all(
                2 * radius * abs(math.sin((a - b) / 2)) >= size + s + params.spawn_clearance
                for b, s in zip(angles, sizes, strict=False)
            )

        what = "the robot" if k == 0 else f"pedestrian {k}"
        angles.append(
            float(
                _sample(rng, f"{what} on the circle", spaced, lambda: rng.uniform(0, 2 * math.pi))
            )
        )
    a = np.array(angles)
    points = radius * np.stack([np.cos(a), np.sin(a)], axis=1)
    start, goal = points[0], -points[0]
    starts, goals = points[1:], -points[1:]
    yaw = _start_yaw(params, rng, start, goal)
    return ScenarioSetup(
        name="circular",
        robot_pose=np.array([start[0], start[1], yaw]),
        goal=np.array([goal[0], goal[1], math.atan2(goal[1] - start[1], goal[0] - start[0])]),
        obstacles=Obstacles(),
        ped_ids=np.arange(n),
        ped_pos=starts.copy(),
        ped_goals=goals.copy(),
        ped_speeds=_speeds(params, rng, n),
        arrival=BackAndForth(starts, goals) if params.circular_arrival == "repick" else None,
    )


# ----- replay -----


def _replay(params: SimParams, rng: np.random.Generator) -> ScenarioSetup:
    if not params.replay_trajectories:
        raise ValueError("the replay scenario needs a trajectory file (--trajectories FILE)")
    traj = load_trajectories(params.replay_trajectories, params.replay_step_s)
    window = math.ceil((params.episode_duration + params.ped_period) / traj.step_s) + 1
    if len(traj.positions) <= window:
        raise ValueError(
            f"trajectory file {traj.path}, line {traj.last_line} (its last): the file covers "
            f"{traj.duration:.1f} s, shorter than one episode ({params.episode_duration:.1f} s)"
        )
    rr, pr = params.robot_radius, params.ped_radius
    clear = rr + pr + params.robot_ped_spawn_gap
    for _ in range(200):
        f0 = int(rng.integers(0, len(traj.positions) - window))
        span = traj.positions[f0 : f0 + window]
        columns = np.flatnonzero(np.any(~np.isnan(span[..., 0]), axis=0))
        if len(columns) == 0:
            continue
        seen = span[:, columns].reshape(-1, 2)
        seen = seen[~np.isnan(seen[:, 0])]
        low, high = seen.min(axis=0) - 1.0, seen.max(axis=0) + 1.0
        at_start = traj.positions[f0, columns]
        at_start = at_start[~np.isnan(at_start[:, 0])]

        def clear_of_peds(p, at_start=at_start):
            return len(at_start) == 0 or np.min(norm(*(at_start - p).T)) >= clear

        for _ in range(100):
            start = rng.uniform(low, high)
            goal = rng.uniform(low, high)
            d = math.dist(start, goal)
            ok = params.robot_goal_dist_min <= d <= params.robot_goal_dist_max
            if ok and clear_of_peds(start) and clear_of_peds(goal):
                break
        else:
            continue
        last = np.array([span[~np.isnan(span[:, c, 0]), c][-1] for c in columns])
        yaw = _start_yaw(params, rng, start, goal)
        return ScenarioSetup(
            name="replay",
            robot_pose=np.array([start[0], start[1], yaw]),
            goal=np.array([goal[0], goal[1], math.atan2(goal[1] - start[1], goal[0] - start[0])]),
            obstacles=Obstacles(),
            ped_ids=traj.ids[columns],
            ped_pos=np.zeros((len(columns), 2)),
            ped_goals=last,
            ped_speeds=np.zeros(len(columns)),
            arrival=None,
            replay=ReplaySource(traj, columns, f0 * traj.step_s),
        )
    raise ValueError(
        f"trajectory file {traj.path}: found no episode window with pedestrians and room for the "
        "robot's start and goal"
    )
