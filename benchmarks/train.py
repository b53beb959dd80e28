"""Training throughput: the rollout networks (planner, critic, SLI) for one worker's group of
environments in torch and in onnxruntime, PPO environment steps per second (the simulator and
observations alone, then whole PPO rollouts with the policy and SLI in the loop, in this process
and over worker processes), PPO's update, SL and BC samples per second, and the time of an
evaluation of the bundled model.

    .venv/bin/python benchmarks/train.py [--workers 2] [--envs 8] [--steps 256]
        [--arch compact] [--eval-episodes 500] [--no-sl]

Each figure comes as wall-clock steps/s and as CPU ms per env step (all processes of the
measurement together): on a shared machine the wall figure follows the share of the cores the
benchmark got, the CPU figure the cost of the work. Ratios are from the same run. The last line
is `ppo_env_steps_per_s=N`: rollouts over the workers, wall clock.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
from timing import wall_and_cpu_us

from sli.models import build_networks
from sli.sim.params import SimParams
from sli.train.critic import TimedCritic
from sli.train.envs import Env, EnvConfig, VecEnv
from sli.train.evaluate import evaluate
from sli.train.imitation import BCConfig, train_bc
from sli.train.model_planner import DEFAULT_MODEL, ModelPlannerFactory
from sli.train.ppo import PPOConfig, _rollout, _update
from sli.train.rollout import INPUTS, RolloutGraph
from sli.train.rollout_export import RolloutGraphs
from sli.train.sl import SLConfig, train_sli

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def machine() -> str:
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [ln.split(":", 1)[1].strip() for ln in cpuinfo.read_text().splitlines()
                 if ln.startswith("model name")]  # fmt: skip
        model = names[0] if names else model
    return f"{model}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}"


def cpu_seconds(pids: list[int]) -> float:
    """User + system CPU time of this process and of `pids` (Linux /proc)."""
    own = time.process_time()
    for pid in pids:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        own += (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime, stime
    return own


def simulator_only(config: EnvConfig, n: int, steps: int) -> tuple[float, float]:
    """(steps/s, CPU ms per step) of `n` environments stepped and observed in this process
    with a fixed command."""
    envs = [Env(config, i, n) for i in range(n)]
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        for env in envs:
            env.step(0.4, 0.0, 0.0)
            env.observe()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return n * steps / wall, 1e3 * cpu / (n * steps)


def rollouts(graph: RolloutGraph, envs: VecEnv, config: PPOConfig):
    """(steps/s, CPU ms per step) of one PPO rollout, after a short one that starts the
    workers' onnxruntime sessions, and the rollout's training batch."""
    _rollout(graph, envs, PPOConfig(n_envs=config.n_envs, n_steps=2))
    pids = envs.worker_pids
    start, cpu = time.perf_counter(), cpu_seconds(pids)
    batch, _ = _rollout(graph, envs, config)
    wall, cpu = time.perf_counter() - start, cpu_seconds(pids) - cpu
    steps = config.n_envs * config.n_steps
    return (steps / wall, 1e3 * cpu / steps), batch


def update(graphs: RolloutGraphs, batch: dict, config: PPOConfig) -> float:
    """Samples per second of PPO's update (actor and critic, `config.epochs` epochs) on
    `batch`, with torch's default threads."""
    step = graphs.step
    actor = torch.optim.Adam(step.planner.parameters(), lr=config.actor_lr)
    critic = torch.optim.Adam(step.critic.parameters(), lr=config.critic_lr)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    _update(step.planner, step.critic, actor, critic, batch, config, rng, critic_only=False)
    return len(batch["adv"]) * config.epochs / (time.perf_counter() - start)


def networks(graphs: RolloutGraphs, batch: int, repeats: int = 300) -> tuple[float, float]:
    """Median ms of one rollout step's networks for `batch` environments on one thread:
    (torch inference mode, onnxruntime), on the same random inputs."""
    rng = np.random.default_rng(0)
    spec = graphs.step.planner.spec
    inputs = (
        rng.random((batch, *spec.sensor_shape[1:]), np.float32),
        rng.random((batch, *spec.ped_shape[1:]), np.float32),
        rng.random((batch, spec.goal_dim), np.float32),
        rng.random(batch, np.float32),
        rng.standard_normal((batch, 2), np.float32),
    )
    session = graphs.current().session()
    feed = dict(zip(INPUTS, inputs, strict=True))
    tensors = [torch.from_numpy(a) for a in inputs]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.inference_mode():
            torch_us, _ = wall_and_cpu_us(lambda: graphs.step(*tensors), repeats, repeats // 10)
    finally:
        torch.set_num_threads(threads)
    ort_us, _ = wall_and_cpu_us(lambda: session.run(None, feed), repeats, repeats // 10)
    return float(np.median(torch_us)) / 1e3, float(np.median(ort_us)) / 1e3


def line(label: str, figures: tuple[float, float]) -> str:
    return f"  {label:44s} {figures[0]:7.0f} steps/s {figures[1]:6.2f} CPU ms/step"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=256)
    ap.add_argument("--eval-episodes", type=int, default=500)
    ap.add_argument("--no-sl", action="store_true", help="skip the SL and BC figures")
    ap.add_argument("--arch", default="compact")
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    args = ap.parse_args()
    print(f"machine: {machine()}, torch threads {torch.get_num_threads()}")
    planner, interaction = build_networks(args.arch, 0)
    graphs = RolloutGraphs(planner, TimedCritic.from_planner(planner), interaction)
    graph = graphs.current()
    config = PPOConfig(n_envs=args.envs, n_steps=args.steps)
    group = -(-args.envs // max(args.workers, 1))
    torch_ms, ort_ms = networks(graphs, group)
    sim = simulator_only(config.env, args.envs, max(args.steps // 4, 1))
    local_envs = VecEnv(config.env, args.envs, 0)
    local, batch = rollouts(graph, local_envs, config)
    envs = VecEnv(config.env, args.envs, args.workers)
    try:
        workers, _ = rollouts(graph, envs, config)
    finally:
        envs.close()
    update_rate = update(graphs, batch, config)
    print(
        f"rollout networks (planner, critic, SLI) for {group} environments, one thread: torch "
        f"{torch_ms:.2f} ms, onnxruntime {ort_ms:.2f} ms ({torch_ms / ort_ms:.2f}x)"
    )
    print(f"PPO env steps, {args.envs} envs, {args.steps} steps, {args.arch} policy:")
    print(line("simulator + observations, this process", sim))
    print(line("rollout with policy and SLI, this process", local))
    print(line(f"rollout with policy and SLI, {args.workers} workers", workers))
    print(
        f"  ratios: {args.workers} workers / this process {workers[0] / local[0]:.2f}; CPU per "
        f"step, rollout in this process / simulator alone {local[1] / sim[1]:.2f}"
    )
    print(
        f"PPO update, {len(batch['adv'])} samples x {config.epochs} epochs, "
        f"{torch.get_num_threads()} torch threads: {update_rate:.0f} samples/s"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")

    if not args.no_sl:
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
        rate = 2 * n / (time.perf_counter() - start)
        print(f"SL samples/s (batch 1024, {args.arch}): {rate:.0f}")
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
    print(f"ppo_env_steps_per_s={workers[0]:.0f}")


if __name__ == "__main__":
    main()
