"""Inputs that verification pushes through torch, onnxruntime and the ONNX reference evaluator.

Structured cases come first (what a robot actually sees: empty surroundings, a pedestrian right
in front walking at the robot, a goal behind, walls, unknown space), then random observations
drawn in the value ranges of spec v1. Everything is built from the spec's numbers.
"""

from __future__ import annotations

import math

import numpy as np

from sli.spec import INPUT_NAMES, SPEC_V1, ObsSpec

Batch = dict[str, np.ndarray]  # input name -> [N, ...] float32


def cell_centres(spec: ObsSpec = SPEC_V1) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame (x, y) of every cell centre, each [H, W]: row 0 ahead, column 0 left."""
    offsets = spec.half_extent - (np.arange(spec.map_size) + 0.5) * spec.resolution
    return np.meshgrid(offsets, offsets, indexing="ij")  # x varies by row, y by column


def empty_sensor_map(spec: ObsSpec = SPEC_V1) -> np.ndarray:
    """[1, H, W]: free space everywhere but the robot's own footprint."""
    x, y = cell_centres(spec)
    grid = np.full((spec.map_size, spec.map_size), spec.free, np.float32)
    grid[np.hypot(x, y) <= spec.robot_radius] = spec.footprint
    return grid[None]


def add_pedestrian(
    ped_map: np.ndarray, pos: tuple[float, float], vel: tuple[float, float], spec: ObsSpec = SPEC_V1
) -> None:
    """Draw one pedestrian (robot frame, m and m/s) into a [3, H, W] map in place."""
    x, y = cell_centres(spec)
    disk = np.hypot(x - pos[0], y - pos[1]) <= spec.pedestrian_radius
    ped_map[0][disk] = 1.0
    ped_map[1][disk] = vel[0]
    ped_map[2][disk] = vel[1]


def structured_probes(spec: ObsSpec = SPEC_V1) -> Batch:
    n = spec.map_size
    free = empty_sensor_map(spec)
    no_peds = np.zeros((3, n, n), np.float32)
    x, _ = cell_centres(spec)

    wall_ahead = free.copy()
    wall_ahead[0][(x > 1.0) & (x < 1.2)] = spec.occupied
    unknown_behind = free.copy()
    unknown_behind[0][x < -0.5] = spec.unknown

    ped_front = no_peds.copy()
    add_pedestrian(ped_front, (1.0, 0.0), (-1.0, 0.0), spec)
    ped_crossing = no_peds.copy()
    add_pedestrian(ped_crossing, (1.5, 1.0), (0.0, -1.2), spec)
    crowd = no_peds.copy()
    for px, py, vx, vy in ((0.8, 0.4, -0.8, 0.0), (1.2, -0.6, -0.5, 0.5), (-1.0, 0.9, 1.0, 0.0)):
        add_pedestrian(crowd, (px, py), (vx, vy), spec)

    goal_ahead = (3.0, 0.0, 0.0, 0.3, 0.0)
    goal_behind = (-3.0, 0.0, math.pi, 0.2, 0.0)
    goal_left = (0.0, 2.0, math.pi / 2, 0.0, 0.5)
    cases = [
        (free, no_peds, goal_ahead),
        (free, no_peds, goal_behind),
        (free, no_peds, (0.0, 0.0, 0.0, 0.0, 0.0)),
        (free, ped_front, goal_ahead),
        (free, ped_front, goal_behind),
        (free, ped_crossing, goal_left),
        (wall_ahead, no_peds, goal_ahead),
        (wall_ahead, crowd, goal_ahead),
        (unknown_behind, crowd, goal_behind),
        (np.full_like(free, spec.unknown), no_peds, goal_ahead),
        (np.zeros_like(free), no_peds, goal_ahead),
    ]
    return _stack(cases)


def random_probes(count: int, seed: int = 0, spec: ObsSpec = SPEC_V1) -> Batch:
    rng = np.random.default_rng(seed)
    n = spec.map_size
    cells = np.array([spec.free, spec.occupied, spec.unknown], np.float32)
    cases = []
    for _ in range(count):
        sensor = rng.choice(cells, size=(1, n, n), p=(0.7, 0.15, 0.15)).astype(np.float32)
        peds = np.zeros((3, n, n), np.float32)
        for _ in range(rng.integers(0, 6)):
            pos = tuple(rng.uniform(-spec.half_extent, spec.half_extent, 2))
            add_pedestrian(peds, pos, tuple(rng.uniform(-1.5, 1.5, 2)), spec)
        goal = (
            *rng.uniform(-8.0, 8.0, 2),
            rng.uniform(-math.pi, math.pi),
            rng.uniform(spec.v_min, spec.v_max),
            rng.uniform(spec.w_min, spec.w_max),
        )
        cases.append((sensor, peds, goal))
    return _stack(cases)


def verification_probes(count: int = 256, seed: int = 0, spec: ObsSpec = SPEC_V1) -> Batch:
    """`count` inputs in all: the structured cases, then random ones."""
    structured = structured_probes(spec)
    rest = max(count - len(structured[INPUT_NAMES[0]]), 0)
    return concat(structured, random_probes(rest, seed, spec))


def concat(*batches: Batch) -> Batch:
    return {k: np.concatenate([b[k] for b in batches]) for k in INPUT_NAMES}


def _stack(cases: list[tuple[np.ndarray, np.ndarray, tuple[float, ...]]]) -> Batch:
    sensor, peds, goal = zip(*cases, strict=True)
    arrays = (np.stack(sensor), np.stack(peds), np.asarray(goal, np.float32))
    return {name: a.astype(np.float32) for name, a in zip(INPUT_NAMES, arrays, strict=True)}
