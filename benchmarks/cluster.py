"""Evaluation on Ray against the local worker processes: wall time of the same episodes with 1
and 2 Ray workers (a private two-CPU instance, `--ray local`) and with 1 and 2 local workers,
the scaling from 1 to 2 Ray workers, and Ray's overhead per episode.

    .venv/bin/python benchmarks/cluster.py [--episodes 8] [--repeats 3]

Each configuration runs `--repeats` times after one warm-up run (which starts Ray's worker
processes; its time is printed as the first run); the local pool starts its processes in every
run, as `sli-eval` does. Figures on a shared machine are noisy: the script prints the load
average next to them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from sli.sim.params import SimParams
from sli.train.cluster import connect
from sli.train.evaluate import ExpertPolicy, evaluate
from sli.train.processes import Workers


def run(workers: Workers, episodes: int) -> tuple[float, list]:
    start = time.perf_counter()
    records = list(evaluate("circular", episodes, 0, SimParams(), ExpertPolicy, "fd:1.0", workers))
    return time.perf_counter() - start, records


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"cores {os.cpu_count()}, load average {os.getloadavg()[0]:.2f} (before)")
    # Ray starts its workers 15 steps nicer than the raylet by default; on a shared machine
    # that alone would slow them against the local pool's workers, so here they are equals.
    os.environ.setdefault("RAY_worker_niceness", "0")
    start = time.perf_counter()
    connect("local", 2)
    print(f"Ray local instance (2 CPUs) started in {time.perf_counter() - start:.1f} s")
    setups = {
        "local 1": Workers(1),
        "local 2": Workers(2),
        "ray 1": Workers(1, "local"),
        "ray 2": Workers(2, "local"),
    }
    times: dict[str, list[float]] = {}
    reference = None
    for name, workers in setups.items():
        cold, records = run(workers, args.episodes)
        reference = reference or records
        assert records == reference, f"{name} gave other records"
        times[name] = [run(workers, args.episodes)[0] for _ in range(args.repeats)]
        med = statistics.median(times[name])
        print(
            f"{name} worker(s): {args.episodes} episodes median {med:.2f} s, max "
            f"{max(times[name]):.2f} s (first run {cold:.2f} s)"
        )
    median = {k: statistics.median(v) for k, v in times.items()}
    scaling = median["ray 1"] / median["ray 2"]
    overhead = {w: (median[f"ray {w}"] - median[f"local {w}"]) / args.episodes for w in (1, 2)}
    print(f"Ray 1 -> 2 workers: {scaling:.2f}x faster (local pool: "
          f"{median['local 1'] / median['local 2']:.2f}x)")  # fmt: skip
    for w, o in overhead.items():
        print(f"Ray overhead against the local pool, {w} worker(s): {1000 * o:+.0f} ms per episode")
    print(f"load average {os.getloadavg()[0]:.2f} (after)")
    print(f"ray_scaling_1_to_2={scaling:.2f}")


if __name__ == "__main__":
    main()
