"""Per-scan cost of the laser people perception (segmentation, features, classifier, pairing,
tracking) on one core: simulated 1081-beam UTM-30LX scans of a 10 m × 10 m room with 8 and with
40 walking people (two legs each), the robot driving, one scan every 25 ms of world time.

Prints the median and p99 per scan for both crowds and the ratio 40 / 8, in wall-clock time
and in the thread's CPU time (which leaves out the time other processes take the core: on a
busy machine the wall-clock p99 measures the scheduler, the CPU time the code).
Last line: perception_ms=<median, 8 people> perception_p99_ms=<p99, 8 people> (wall clock),
then the same in CPU time: perception_cpu_ms= perception_cpu_p99_ms=

    .venv/bin/python benchmarks/perception.py [--scans 2000]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform

import numpy as np
from timing import wall_and_cpu_us

from sli.perception.classifier import load_classifier
from sli.perception.detector import LegDetector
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


def measure(people: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and CPU milliseconds per scan, the first tenth (the tracks start) untimed."""
    data = iter(scans(people, count))
    # The classifier made for simulated legs, so that the tracker gets as many people as the
    # scans hold; the one for real lasers is a model of the same size.
    perception = PeoplePerception(LegDetector(load_classifier("sim")))
    warmup = count // 10
    wall, cpu = wall_and_cpu_us(lambda: perception.update(*next(data)), count - warmup, warmup)
    tracks = len(perception.tracker.report().ids)
    print(f"{people} people: {tracks} confirmed tracks at the end, {perception.stats.legs} legs")
    return wall / 1e3, cpu / 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scans", type=int, default=2000)
    args = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    print(
        f"{platform.machine()}, {os.cpu_count()} CPUs, pinned to one, load average "
        f"{os.getloadavg()[0]:.2f}; python {platform.python_version()}, numpy {np.__version__}"
    )
    figures = {}
    for people in (8, 40):
        wall, cpu = measure(people, args.scans)
        for clock, ms in (("wall", wall), ("cpu", cpu)):
            figures[people, clock] = (float(np.median(ms)), float(np.percentile(ms, 99)))
            median, p99 = figures[people, clock]
            print(f"{people} people, 1081 beams, {clock}: median {median:.3f} ms, p99 {p99:.3f} ms")
    for clock in ("wall", "cpu"):
        ratio = figures[40, clock][0] / figures[8, clock][0]
        print(f"ratio 40 / 8 people ({clock}, median): {ratio:.2f}")
    (wall_median, wall_p99), (cpu_median, cpu_p99) = figures[8, "wall"], figures[8, "cpu"]
    print(
        f"perception_ms={wall_median:.3f} perception_p99_ms={wall_p99:.3f} "
        f"perception_cpu_ms={cpu_median:.3f} perception_cpu_p99_ms={cpu_p99:.3f}"
    )


if __name__ == "__main__":
    main()
