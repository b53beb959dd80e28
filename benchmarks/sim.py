"""Simulator speed: control steps per second on one core, and a 500-episode `sli-eval`.

One core (the process is pinned to one CPU), random scenario (8 pedestrians, 4 obstacles), laser
scan and tracker report every control step, the robot driven by a cheap go-to-goal controller so
the figure is the simulator's own cost. Then the CPU time of one PPO environment step with its
observation (`Env.step` + `Env.observe`, random and circular, random commands), in total and by
part, then the wall time of `sli-eval --episodes 500 --workers 2` (random, expert, no
interaction). The expert planner's own cost per call is `benchmarks/expert.py`'s.
Last line, exactly: steps_per_s=<median over trials>.

    .venv/bin/python benchmarks/sim.py [--trials 7] [--steps 1000] [--env-steps 100]
        [--eval-episodes 500]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time

import numpy as np
from timing import MethodCpuTimer, pin_to_one_core

from sli.runtime.observation import ObservationBuilder
from sli.sim.scenarios import make_world
from sli.sim.world import World
from sli.train.envs import Env, EnvConfig

# One PPO environment step: Env.step (the world's control step, the beep decision, the reward),
# then Env.observe, whose parts follow; the tracker also runs inside Env.step for the beep rule.
ENV_PARTS = {
    "env step": (Env, "step"),
    "observe": (Env, "observe"),
    "laser scan": (World, "robot_scan"),
    "tracks": (World, "tracks"),
    "sensor map": (ObservationBuilder, "_render_sensor_map"),
    "ped map": (ObservationBuilder, "_render_ped_map"),
    "goal vector": (ObservationBuilder, "_render_goal"),
}


def go_to_goal(world) -> tuple[float, float]:
    x, y, yaw = world.robot[:3]
    bearing = math.atan2(world.goal[1] - y, world.goal[0] - x) - yaw
    bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
    return 0.6 * max(0.0, math.cos(bearing)), 1.5 * bearing


def sim_trial(steps: int, seed: int) -> tuple[float, np.ndarray]:
    """Steps per second over `steps` control steps, and each step's duration (s)."""
    world = make_world("random", seed)
    durations = np.empty(steps)
    for k in range(steps):
        if world.done:
            seed += 1
            world = make_world("random", seed)
        t0 = time.perf_counter()
        world.step(*go_to_goal(world))
        world.scan()
        world.tracks()
        durations[k] = time.perf_counter() - t0
    return steps / durations.sum(), durations


def env_step_cost(steps: int, n_envs: int = 8) -> dict[str, float]:
    """CPU ms per environment step of `n_envs` PPO environments (scenarios round robin, every
    other one silent) under random commands, by part of ENV_PARTS."""
    envs = [Env(EnvConfig(), i, n_envs) for i in range(n_envs)]
    rng = np.random.default_rng(0)
    commands = rng.uniform((0.0, -0.9, 0.0), (0.6, 0.9, 1.0), (steps, n_envs, 3))
    with MethodCpuTimer(ENV_PARTS) as timer:
        for step in commands.tolist():
            for env, (v, omega, beep_prob) in zip(envs, step, strict=True):
                env.step(v, omega, beep_prob)
                env.observe()
    return {label: ns / 1e6 / (steps * n_envs) for label, ns in timer.ns.items()}


def eval_time(episodes: int) -> float:
    cmd = [sys.executable, "-m", "sli.train.eval_cli", "--planner", "expert"]
    cmd += ["--scenario", "random", "--episodes", str(episodes), "--workers", "2"]
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.monotonic() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=7)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--env-steps", type=int, default=100, help="steps of 8 environments per trial")
    p.add_argument("--eval-episodes", type=int, default=500, help="0 skips the sli-eval timing")
    args = p.parse_args()
    print(pin_to_one_core())
    sim_trial(100, 999)  # warm-up
    rates, all_durations = [], []
    for trial in range(args.trials):
        rate, durations = sim_trial(args.steps, 100 * trial)
        rates.append(rate)
        all_durations.append(durations)
    d = np.concatenate(all_durations) * 1e6
    print(
        f"sim step (world.step + scan + tracks): median {np.median(d):.0f} us, "
        f"p99 {np.percentile(d, 99):.0f} us over {len(d)} steps"
    )
    print(f"steps/s per trial: {', '.join(f'{r:.0f}' for r in rates)}")
    env_step_cost(5)  # warm-up
    costs = [env_step_cost(args.env_steps) for _ in range(args.trials)]
    median = {label: float(np.median([c[label] for c in costs])) for label in ENV_PARTS}
    total = [c["env step"] + c["observe"] for c in costs]
    print(
        f"PPO env step + observation: median {np.median(total):.3f} CPU ms per env step "
        f"(trials {min(total):.3f}..{max(total):.3f}, {args.trials} x {8 * args.env_steps} steps)"
    )
    print("  " + ", ".join(f"{label} {ms:.3f}" for label, ms in median.items()))
    if args.eval_episodes:
        if hasattr(os, "sched_setaffinity"):  # the evaluation gets all CPUs back
            os.sched_setaffinity(0, range(os.cpu_count() or 1))
        seconds = eval_time(args.eval_episodes)
        print(f"sli-eval {args.eval_episodes} episodes, 2 workers: {seconds:.1f} s")
    print(f"steps_per_s={np.median(rates):.0f}")


if __name__ == "__main__":
    main()
