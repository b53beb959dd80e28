"""Training throughput: PPO environment steps per second (vectorised envs over worker
processes, with and without the policy and SLI in the loop), SL and BC samples per second, and
the time of a 500-episode evaluation of the bundled model.

    .venv/bin/python benchmarks/train.py [--workers 2] [--envs 8] [--steps 256]
        [--eval-episodes 500] [--arch compact]

Figures on a shared machine are noisy: the script prints the load average next to them.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch

from sli.models import build_networks
from sli.sim.params import SimParams
from sli.train.envs import EnvConfig, VecEnv
from sli.train.evaluate import evaluate
from sli.train.imitation import BCConfig, train_bc
from sli.train.model_planner import DEFAULT_MODEL, ModelPlannerFactory
from sli.train.ppo import PPOConfig, _rollout
from sli.train.sl import SLConfig, train_sli


def env_steps_per_s(envs: VecEnv, n: int, steps: int) -> float:
    envs.observe()
    actions = np.tile(np.array([[0.4, 0.0]], np.float32), (n, 1))
    beeps = np.zeros(n, bool)
    start = time.perf_counter()
    for _ in range(steps):
        envs.step(actions, beeps)
    return n * steps / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=256)
    ap.add_argument("--eval-episodes", type=int, default=500)
    ap.add_argument("--arch", default="compact")
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    args = ap.parse_args()
    print(
        f"cores {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}, torch threads "
        f"{torch.get_num_threads()}"
    )
    planner, interaction = build_networks(args.arch, 0)
    envs = VecEnv(EnvConfig(), args.envs, args.workers)
    try:
        raw = env_steps_per_s(envs, args.envs, args.steps // 4)
        config = PPOConfig(n_envs=args.envs, n_steps=args.steps)
        obs = envs.observe()
        start = time.perf_counter()
        low, high = planner.action_low, planner.action_high
        _rollout(planner, interaction, envs, obs, config, low, high)
        with_policy = args.envs * args.steps / (time.perf_counter() - start)
    finally:
        envs.close()
    print(
        f"PPO env steps/s, {args.envs} envs over {args.workers} workers: simulator + "
        f"observations {raw:.0f}; with the policy and SLI in the loop {with_policy:.0f}"
    )

    rng = np.random.default_rng(0)
    n = 4096
    ped = np.zeros((n, 3, 48, 48), np.float16)
    ped[:, 0, 20:25, 20:25] = 1
    labels = {
        "ped_map": ped,
        "command": rng.random((n, 2), np.float32),
        "label": (rng.random(n) < 0.1).astype(np.int8),
    }
    start = time.perf_counter()
    train_sli(interaction, labels, SLConfig(epochs=2), seed=0)
    print(f"SL samples/s (batch 1024, {args.arch}): {2 * n / (time.perf_counter() - start):.0f}")
    data = {
        "sensor_map": np.full((n, 48, 48), 100, np.uint8),
        "ped_map": ped,
        "goal": rng.random((n, 5), np.float32),
        "action": rng.random((n, 2), np.float32),
    }
    start = time.perf_counter()
    train_bc(planner, data, BCConfig(epochs=1), seed=0)
    print(f"BC samples/s (batch 256, {args.arch}): {n / (time.perf_counter() - start):.0f}")

    if args.eval_episodes > 0:
        start = time.perf_counter()
        records = list(
            evaluate(
                "circular",
                args.eval_episodes,
                0,
                SimParams(),
                ModelPlannerFactory(args.model),
                "sli",
                workers=args.workers,
            )
        )
        elapsed = time.perf_counter() - start
        steps = sum(r.steps for r in records)
        print(
            f"evaluation: {args.eval_episodes} circular episodes (SLI, {args.model.name}) in "
            f"{elapsed:.1f} s with {args.workers} workers ({steps / elapsed:.0f} steps/s)"
        )


if __name__ == "__main__":
    main()
