"""The sensor map on real laser scans: a SICK in the Intel Research Lab (CARMEN log) and a
URG-04LX (ROS bag), checked for properties that a wrong map breaks, and against the slow
per-beam ray march of benchmarks/observation.py."""

from __future__ import annotations

import gzip
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from locations import ROOT
from rosbags.highlevel import AnyReader

from sli.runtime.observation import ObservationBuilder
from sli.spec import SPEC_V1

FREE, OCC, UNK = SPEC_V1.free, SPEC_V1.occupied, SPEC_V1.unknown
RES, HALF, SIZE = SPEC_V1.resolution, SPEC_V1.half_extent, SPEC_V1.map_size
CARMEN_NO_RETURN = 81.0
CENTRES = HALF - (np.arange(SIZE) + 0.5) * RES
FOOTPRINT = (
    np.hypot(CENTRES[:, None], CENTRES[None, :]) <= SPEC_V1.robot_radius
)  # the SICK reports ≈81.83 m when nothing returned


def load_reference():
    """The benchmark's ray march, loaded as the script runs: its folder on the import path."""
    benchmarks = ROOT / "benchmarks"
    spec = importlib.util.spec_from_file_location("bench_obs", benchmarks / "observation.py")
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(benchmarks))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(benchmarks))
    return module.ray_march_sensor_map


ray_march_sensor_map = load_reference()


def carmen_scans(path: Path, every: int) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """FLASER lines: `FLASER n r1..rn ...`, beams 1° apart from −90°."""
    scans = []
    with gzip.open(path, "rt") as log:
        lines = (line.split() for line in log if line.startswith("FLASER "))
        for i, fields in enumerate(lines):
            if i % every:
                continue
            n = int(fields[1])
            ranges = np.array(fields[2 : 2 + n], np.float32)
            angles = np.radians(-90.0 + np.arange(n) * 180.0 / n).astype(np.float32)
            scans.append((ranges, angles, 0.0, CARMEN_NO_RETURN))
    return scans


def bag_scans(path: Path, every: int) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    scans = []
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic == "/scan"]
        for i, (connection, _, raw) in enumerate(reader.messages(connections=connections)):
            if i % every:
                continue
            msg = reader.deserialize(raw, connection.msgtype)
            ranges = np.asarray(msg.ranges, np.float32)
            angles = msg.angle_min + np.arange(len(ranges)) * msg.angle_increment
            scans.append((ranges, angles.astype(np.float32), msg.range_min, msg.range_max))
    return scans


@pytest.fixture(scope="module")
def intel(real_data):
    scans = carmen_scans(real_data / "laser" / "intel-corrected.log.gz", every=10)
    assert len(scans) == 91 and all(len(s[0]) == 180 for s in scans)
    return scans


@pytest.fixture(scope="module")
def olin(real_data):
    scans = bag_scans(real_data / "laser" / "olin-urg04lx-lidar.bag", every=5)
    assert len(scans) == 36 and all(len(s[0]) == 512 for s in scans)
    return scans


def sensor_map(builder, scan):
    ranges, angles, range_min, range_max = scan
    obs = builder.build(
        ranges, angles, (0.0, 0.0, 0.0), None, None, None, 0.0, 0.0,
        range_min=range_min, range_max=range_max,
    )  # fmt: skip
    return obs.sensor_map[0, 0].copy()


def cell_of(x, y):
    return np.floor((HALF - x) / RES).astype(int), np.floor((HALF - y) / RES).astype(int)


def in_map(rows, cols):
    return (rows >= 0) & (rows < SIZE) & (cols >= 0) & (cols < SIZE)


def check_scan(grid, scan):
    ranges, angles, range_min, range_max = scan
    a = angles.astype(np.float64)
    hit = (ranges >= range_min) & (ranges < range_max)
    r = ranges[hit].astype(np.float64)
    # every hit inside the map (and off the robot's own footprint) lands on an occupied cell
    rows, cols = cell_of(r * np.cos(a[hit]), r * np.sin(a[hit]))
    ok = in_map(rows, cols)
    ok[ok] &= ~FOOTPRINT[rows[ok], cols[ok]]
    assert ok.sum() > 20  # the scans do see walls nearby
    assert np.all(grid[rows[ok], cols[ok]] == OCC)
    # the cells a beam crosses on its way to the hit (outside the footprint, more than one cell
    # diagonal before it) are free, or occupied by another beam's hit: never unknown
    samples = 0
    for distance, angle in zip(r, a[hit], strict=True):
        d = np.arange(SPEC_V1.robot_radius + RES, distance - math.sqrt(2) * RES, RES / 4)
        rows, cols = cell_of(d * math.cos(angle), d * math.sin(angle))
        ok = in_map(rows, cols)
        values = grid[rows[ok], cols[ok]]
        samples += len(values)
        assert np.all((values == FREE) | (values == OCC)), (distance, angle)
    assert samples > 500
    # cells wholly behind the 180° field of view are unknown
    assert np.all(grid[25:] == UNK)


def check_against_ray_march(grid, scan):
    reference = ray_march_sensor_map(*scan)
    counts = {v: (int((grid == v).sum()), int((reference == v).sum())) for v in (FREE, OCC, UNK)}
    assert counts[OCC][0] == counts[OCC][1], counts  # the same hits, placed the same way
    assert abs(counts[FREE][0] - counts[FREE][1]) <= 0.03 * counts[FREE][1] + 3, counts
    assert np.count_nonzero(grid != reference) <= 20, counts


def test_intel_lab_scans(intel):
    builder = ObservationBuilder(angles=intel[0][1])
    no_returns = 0
    for scan in intel:
        grid = sensor_map(builder, scan)
        check_scan(grid, scan)
        check_against_ray_march(grid, scan)
        no_returns += int(np.count_nonzero(scan[0] >= CARMEN_NO_RETURN))
    assert no_returns > 0  # the log does contain no-return beams


def test_urg04lx_bag_scans(olin):
    builder = ObservationBuilder()
    invalid = 0
    for scan in olin:
        grid = sensor_map(builder, scan)
        check_scan(grid, scan)
        check_against_ray_march(grid, scan)
        invalid += int(np.count_nonzero(np.isnan(scan[0])))
    assert invalid > 0  # the recording has NaN beams: they must not break the map


def test_urg04lx_no_return_beams_clear_to_the_map_edge(olin):
    # +inf is the URG's "nothing within 5.6 m": a cell its beam crosses at 2.5 m is free.
    builder = ObservationBuilder()
    checked = 0
    for scan in olin:
        ranges, angles = scan[0], scan[1].astype(np.float64)
        grid = sensor_map(builder, scan)
        for angle in angles[np.isposinf(ranges)]:
            row, col = cell_of(2.5 * math.cos(angle), 2.5 * math.sin(angle))
            assert grid[row, col] in (FREE, OCC)
            checked += 1
    assert checked > 100


def test_alternating_scanners_match_fresh_builders(intel, olin):
    # one builder that switches scan geometry every tick must not reuse a stale lookup
    shared = ObservationBuilder()
    for a, b in zip(intel[:5], olin[:5], strict=True):
        for scan in (a, b):
            assert np.array_equal(sensor_map(shared, scan), sensor_map(ObservationBuilder(), scan))
