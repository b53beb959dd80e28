"""CPU time of one `ExpertPlanner.act` call on one core, in the states of whole episodes.

The states come from episodes of the random and circular scenarios driven by the expert itself,
half of them beeping every step (seeds 0..episodes-1 of each); every state is then planned again
in episode order, so the cost-to-go grid is built once per episode as in training. Timed are the
default 7 × 13 command grid (behaviour cloning, DAgger, PPO's expert term) and the oracle
labeller's 4 × 7 (its counterfactual rollouts), in the thread's CPU time.
Prints the median, p99 and mean per call (the mean carries the grid builds) for each.
Last line: expert_ms=<median, 7 × 13> expert_oracle_ms=<median, 4 × 7>

    .venv/bin/python benchmarks/expert.py [--episodes 6] [--passes 3]
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import pin_to_one_core, wall_and_cpu_us

from sli.sim.expert import ExpertConfig, ExpertPlanner
from sli.sim.scenarios import make_world
from sli.sim.world import World
from sli.train.oracle import OracleConfig

GRIDS = {
    "7 x 13 (default)": ExpertConfig(),
    "4 x 7 (oracle)": ExpertConfig(
        v_samples=OracleConfig().rollout_v_samples, w_samples=OracleConfig().rollout_w_samples
    ),
}


def episode_states(episodes: int) -> list[World]:
    """Copies of every state of the expert's own episodes, in order."""
    states = []
    for scenario in ("random", "circular"):
        for seed in range(episodes):
            world, expert = make_world(scenario, seed), ExpertPlanner()
            while not world.done:
                states.append(world.copy())
                world.step(*expert.act(world), beep=seed % 2 == 1)
    return states


def cpu_ms_per_call(config: ExpertConfig, states: list[World], passes: int) -> np.ndarray:
    cpu = []
    for _ in range(passes):
        act, calls = ExpertPlanner(config).act, iter(states)
        _, us = wall_and_cpu_us(lambda act=act, calls=calls: act(next(calls)), len(states))
        cpu.append(us / 1e3)
    return np.concatenate(cpu)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=6, help="seeds per scenario")
    p.add_argument("--passes", type=int, default=3, help="timed passes over all states")
    args = p.parse_args()
    print(pin_to_one_core())
    states = episode_states(args.episodes)
    print(f"{len(states)} states of {2 * args.episodes} episodes, {args.passes} passes")
    medians = {}
    for label, config in GRIDS.items():
        ms = cpu_ms_per_call(config, states, args.passes)
        medians[label] = float(np.median(ms))
        print(
            f"{label}: median {medians[label]:.3f} ms, p99 {np.percentile(ms, 99):.3f} ms, "
            f"mean {ms.mean():.3f} ms per call (CPU)"
        )
    default, oracle = medians.values()
    print(f"expert_ms={default:.3f} expert_oracle_ms={oracle:.3f}")


if __name__ == "__main__":
    main()
