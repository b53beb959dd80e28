"""Per-scan cost of the laser people perception (segmentation, features, classifier, pairing,
tracking) on one core: simulated 1081-beam UTM-30LX scans of a 10 m × 10 m room with 8 and with
40 walking people (two legs each), the robot driving, one scan every 25 ms of world time.

Prints the median and p99 per scan for both crowds and the ratio 40 / 8.
Last line, exactly: perception_ms=<median, 8 people> perception_p99_ms=<p99, 8 people>

    .venv/bin/python benchmarks/perception.py [--scans 2000]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from sli.perception.pipeline import PeoplePerception
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world


def scans(people: int, count: int) -> list[tuple[np.ndarray, np.ndarray, float, tuple]]:
    params = dataclasses.replace(SimParams(), n_pedestrians=people, random_arena_size=10.0)
    world = make_world("random", 1, params)
    out = []
    for _ in range(count):
        world.set_command(0.3, 0.2)
        world.advance(round(params.laser_period / params.fine_step))
        pose = tuple(float(a) for a in world.odom)
        out.append((world.robot_scan(), world.laser_angles, world.time, pose))
    return out


def measure(people: int, count: int) -> np.ndarray:
    data = scans(people, count)
    perception = PeoplePerception()
    ms = np.empty(count)
    for k, (ranges, angles, t, pose) in enumerate(data):
        start = time.perf_counter_ns()
        perception.update(ranges, angles, t, pose)
        ms[k] = (time.perf_counter_ns() - start) / 1e6
    tracks = len(perception.tracker.report().ids)
    print(f"{people} people: {tracks} confirmed tracks at the end, {perception.stats.legs} legs")
    return ms[count // 10 :]  # the first scans warm caches and start the tracks


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scans", type=int, default=2000)
    args = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    figures = {}
    for people in (8, 40):
        ms = measure(people, args.scans)
        figures[people] = (float(np.median(ms)), float(np.percentile(ms, 99)))
        print(f"{people} people, 1081 beams: median {figures[people][0]:.3f} ms, "
              f"p99 {figures[people][1]:.3f} ms per scan")  # fmt: skip
    print(f"ratio 40 / 8 people (median): {figures[40][0] / figures[8][0]:.2f}")
    print(f"perception_ms={figures[8][0]:.3f} perception_p99_ms={figures[8][1]:.3f}")


if __name__ == "__main__":
    main()
