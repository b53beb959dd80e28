"""Per-scan cost of the laser people perception (segmentation, features, classifier, pairing,
tracking) on one core: simulated 1081-beam UTM-30LX scans of a 10 m × 10 m room with 8 and with
40 walking people (two legs each), the robot driving, one scan every 25 ms of world time.

Prints the median and p99 per scan for both crowds and the ratio 40 / 8, in wall-clock time
and in the thread's CPU time (which leaves out the time other processes take the core: on a
busy machine the wall-clock p99 measures the scheduler, the CPU time the code).
Last line: perception_ms=<median, 8 people> perception_p99_ms=<p99, 8 people> (wall clock),
then the same in CPU time: perception_cpu_ms= perception_cpu_p99_ms=

`--against REV` also runs the perception package of a git revision, in turns with the working
tree on the same scans in this process (one timed update each, the order alternating), and prints
its figures and the working tree's ratio to them: on a busy machine two separate runs differ
more than the code does.

    .venv/bin/python benchmarks/perception.py [--scans 2000] [--against REV]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
from timing import pin_to_one_core

from sli.perception import classifier, pipeline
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


def revision(rev: str, into: Path):
    """The perception package of git revision `rev`, unpacked into `into` as a package of another
    name (its own imports renamed) so that it runs beside the working tree's."""
    repo = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        ["git", "-C", str(repo), "archive", rev, "perception"], capture_output=True
    )
    if result.returncode != 0:
        print(
            f"benchmarks/perception.py: --against {rev}: not a revision with perception/",
            file=sys.stderr,
        )
        sys.exit(2)
    archive = result.stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        # This repository's own files; the "data" filter where this Python has it (3.11.4 on)
        tar.extractall(into, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    name = "perception_" + "".join(ch if ch.isalnum() else "_" for ch in rev)
    package = (into / "perception").rename(into / name)
    for source in package.glob("*.py"):
        source.write_text(source.read_text().replace("sli.perception", name))
    sys.path.insert(0, str(into))
    return importlib.import_module(name + ".pipeline"), importlib.import_module(
        name + ".classifier"
    )


def measure(people: int, count: int, chains: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Wall-clock and CPU milliseconds per scan of each chain (name: (pipeline module, classifier
    module)), in turns on the same scans; the first tenth (the tracks start) untimed."""
    data = scans(people, count)
    # The classifier made for simulated legs, so that the tracker gets as many people as the
    # scans hold; the one for real lasers is a model of the same size.
    runs = {
        name: chain.PeoplePerception(chain.LegDetector(scorer.load_classifier("sim")))
        for name, (chain, scorer) in chains.items()
    }
    warmup = count // 10
    times = {name: (np.empty(count - warmup), np.empty(count - warmup)) for name in runs}
    for i, scan in enumerate(data):
        for name in list(runs)[:: 1 if i % 2 else -1]:
            start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
            runs[name].update(*scan)
            cpu, wall = time.thread_time_ns() - start_cpu, time.perf_counter_ns() - start
            if i >= warmup:
                times[name][0][i - warmup], times[name][1][i - warmup] = wall / 1e6, cpu / 1e6
    for name, perception in runs.items():
        tracks = len(perception.tracker.report().ids)
        print(
            f"{name}, {people} people: {tracks} confirmed tracks at the end, "
            f"{perception.stats.legs} legs"
        )
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scans", type=int, default=2000)
    p.add_argument("--against", metavar="REV", help="also time this git revision, in turns")
    args = p.parse_args()
    print(pin_to_one_core())
    chains = {"working tree": (pipeline, classifier)}
    with tempfile.TemporaryDirectory() as tmp:
        if args.against:
            chains[args.against] = revision(args.against, Path(tmp))
        figures = {}
        for people in (8, 40):
            times = measure(people, args.scans, chains)
            for name, (wall, cpu) in times.items():
                for clock, ms in (("wall", wall), ("cpu", cpu)):
                    figures[name, people, clock] = (
                        float(np.median(ms)),
                        float(np.percentile(ms, 99)),
                    )
                    median, p99 = figures[name, people, clock]
                    print(
                        f"{name}, {people} people, 1081 beams, {clock}: median {median:.3f} ms, "
                        f"p99 {p99:.3f} ms"
                    )
    if args.against:
        for people in (8, 40):
            for clock in ("wall", "cpu"):
                new, old = (
                    figures["working tree", people, clock],
                    figures[args.against, people, clock],
                )
                print(
                    f"working tree / {args.against}, {people} people, {clock}: median "
                    f"{new[0] / old[0]:.3f}, p99 {new[1] / old[1]:.3f}"
                )
    figures = {key[1:]: value for key, value in figures.items() if key[0] == "working tree"}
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
