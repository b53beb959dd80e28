"""Time ObservationBuilder.build() on a Hokuyo UTM-30LX-sized scan (1081 beams over 270°) with
10 pedestrians, and compare its sensor map with a straightforward per-beam ray march.

    .venv/bin/python benchmarks/observation.py [--ticks N]

Prints median and p99 per tick; the target is <= 0.3 ms per build(). The ray march below is
also the slow reference that tests/test_observation_real.py checks the builder against.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from timing import wall_and_cpu_us

from sli.runtime.observation import ObservationBuilder
from sli.spec import SPEC_V1, ObsSpec


def ray_march_sensor_map(
    ranges: np.ndarray,
    angles: np.ndarray,
    range_min: float = 0.0,
    range_max: float = math.inf,
    spec: ObsSpec = SPEC_V1,
) -> np.ndarray:
    """Sensor map [S, S] by walking every beam in steps of 1/8 cell: the cells a beam passes
    before its hit are free, the hit's cell is occupied, a no-return beam is free up to
    range_max, invalid beams (NaN, below range_min) add nothing."""
    size, res, half = spec.map_size, spec.resolution, spec.half_extent
    grid = np.full((size, size), spec.unknown, np.float32)
    corner = half * math.sqrt(2.0)
    hits = []
    for r, a in zip(ranges.astype(np.float64), angles.astype(np.float64), strict=True):
        if not r >= range_min:  # NaN or too close
            continue
        is_hit = r < range_max
        length = min(r if is_hit else range_max, corner)
        d = np.arange(0.0, length, res / 8.0)
        rows = np.floor((half - d * math.cos(a)) / res).astype(int)
        cols = np.floor((half - d * math.sin(a)) / res).astype(int)
        ok = (rows >= 0) & (rows < size) & (cols >= 0) & (cols < size)
        grid[rows[ok], cols[ok]] = spec.free
        if is_hit:
            row = math.floor((half - r * math.cos(a)) / res)
            col = math.floor((half - r * math.sin(a)) / res)
            if 0 <= row < size and 0 <= col < size:
                hits.append((row, col))
    for row, col in hits:
        grid[row, col] = spec.occupied
    x = half - (np.arange(size) + 0.5) * res
    grid[np.hypot(x[:, None], x[None, :]) <= spec.robot_radius] = spec.footprint
    return grid


def room_scan(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """1081 beams over 270° inside an 8 m x 5 m room with a pillar, 2% dropouts (NaN) and
    no-returns (inf) through an open door."""
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081).astype(np.float32)
    c, s = np.cos(angles.astype(np.float64)), np.sin(angles.astype(np.float64))
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, 5.0 / c, np.where(c < 0, -3.0 / c, np.inf))
        ty = np.where(s > 0, 2.0 / s, np.where(s < 0, -3.0 / s, np.inf))
    ranges = np.minimum(tx, ty)
    # a 0.3 m pillar at (1.5, 0.8)
    b = 1.5 * c + 0.8 * s
    disc = b * b - (1.5**2 + 0.8**2 - 0.3**2)
    pillar = np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    ranges = np.minimum(ranges, np.where(pillar > 0, pillar, np.inf))
    ranges += rng.normal(0.0, 0.01, ranges.shape)
    ranges[(angles > 0.3) & (angles < 0.45)] = np.inf  # the door
    ranges[rng.random(ranges.shape) < 0.02] = np.nan
    return ranges.astype(np.float32), angles


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--reference-ticks", type=int, default=20)
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    ranges, angles = room_scan(rng)
    peds = rng.uniform(-2.5, 2.5, (10, 2))
    ped_vel = rng.uniform(-1.2, 1.2, (10, 2))
    builder = ObservationBuilder(angles=angles)
    pose, goal = (0.4, -0.2, 0.3), (6.0, 1.0, None)
    scan_args = {"range_min": 0.1, "range_max": 30.0}

    def build() -> None:
        builder.build(ranges, angles, pose, peds, ped_vel, goal, 0.3, 0.1, **scan_args)

    def sensor_only() -> None:
        builder.build(ranges, angles, pose, None, None, goal, 0.3, 0.1, **scan_args)

    def reference() -> None:
        ray_march_sensor_map(ranges, angles, **scan_args)

    build()  # warm-up
    full, full_cpu = wall_and_cpu_us(build, args.ticks)
    sensor, sensor_cpu = wall_and_cpu_us(sensor_only, args.ticks)
    ref, ref_cpu = wall_and_cpu_us(reference, args.reference_ticks)
    reference_map = ray_march_sensor_map(ranges, angles, **scan_args)
    diff = int(np.count_nonzero(builder.sensor_map[0, 0] != reference_map))

    def line(name: str, wall: np.ndarray, cpu: np.ndarray) -> str:
        return (
            f"{name:<32} wall median {np.median(wall):8.1f} us  p99 {np.percentile(wall, 99):8.1f}"
            f" us | cpu median {np.median(cpu):8.1f} us  p99 {np.percentile(cpu, 99):8.1f} us"
        )

    print(f"scan: {len(angles)} beams over 270 deg, 10 pedestrians, {args.ticks} ticks")
    print(line("build() sensor+ped+goal", full, full_cpu))
    print(line("build() without pedestrians", sensor, sensor_cpu))
    print(line("per-beam ray march (sensor map)", ref, ref_cpu))
    print(f"cells that differ from the ray march: {diff} of {builder.sensor_map.size}")
    ratio = np.median(ref) / np.median(sensor)
    median_ms, p99_ms = np.median(full) / 1e3, np.percentile(full, 99) / 1e3
    cpu_p99_ms = np.percentile(full_cpu, 99) / 1e3
    print(
        f"build_median_ms={median_ms:.4f} build_p99_ms={p99_ms:.4f}"
        f" build_cpu_p99_ms={cpu_p99_ms:.4f} ray_march_ratio={ratio:.1f}"
    )


if __name__ == "__main__":
    main()
