"""One PPO rollout of a group of environments, the planner and the SLI module in the loop.

It runs in the process that holds the environments, one batched inference per step for the
whole group, in torch inference mode on one thread: at these batch sizes a second thread costs
more in hand-offs than it saves, and on a busy machine its spinning burns about ten times the
CPU of the work (measured, benchmarks/train.py).
Observations are rendered straight into the rollout's arrays, the only copy they get.

Actions are `mean + std · noise` with the noise drawn by the learner: the very numbers that
`Normal(mean, std).sample()` would give there from the same generator, so the result does not
depend on how the environments are split over processes.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np
import torch
from torch.distributions import Normal

from sli.train.envs import EnvGroup, Rollout


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def collect(group: EnvGroup, planner, critic, interaction, noise: torch.Tensor) -> Rollout:
    """`len(noise)` steps of `group`; `noise` [T, len(group.envs), 2], standard normal. The
    values come from `critic` (a `TimedCritic`)."""
    with _one_thread(), torch.inference_mode():
        return _collect(group, planner, critic, interaction, noise)


def _collect(group: EnvGroup, planner, critic, interaction, noise: torch.Tensor) -> Rollout:
    envs = group.envs
    steps = len(noise)
    if group.next_obs is None:
        first = [e.observe() for e in envs]
        group.next_obs = tuple(
            np.concatenate([getattr(o, k) for o in first])
            for k in ("sensor_map", "ped_map", "goal")
        )
    r = Rollout.empty(steps, group.next_obs)
    r.sensor[0], r.ped[0], r.goal[0] = group.next_obs
    low, high = planner.action_low, planner.action_high
    std = planner.log_std.exp()
    for t in range(steps):
        sensor, ped, goal = (torch.from_numpy(a[t]) for a in (r.sensor, r.ped, r.goal))
        r.time_left[t] = [env.time_left for env in envs]
        mean = planner.action_mean(sensor, ped, goal)
        value = critic(sensor, ped, goal, torch.from_numpy(r.time_left[t]))
        scale = std.expand_as(mean)
        action = noise[t] * scale + mean  # torch.normal(mean, scale): noise · scale + mean
        r.logp[t] = Normal(mean, scale, validate_args=False).log_prob(action).sum(-1).numpy()
        r.value[t] = value.numpy()
        r.action[t] = action.numpy()
        executed = torch.max(torch.min(action, high), low)
        beep = interaction.beep_probability(ped, executed)[:, 0].numpy()
        commands = executed.numpy()
        after = (r.sensor[t + 1], r.ped[t + 1], r.goal[t + 1]) if t + 1 < steps else group.next_obs
        for k, env in enumerate(envs):
            reward, info = env.step(float(commands[k, 0]), float(commands[k, 1]), float(beep[k]))
            r.reward[t, k] = reward
            r.done[t, k] = info is not None
            if info is not None:
                r.finished.append((t, env.index, info))
            obs = env.observe()
            after[0][k], after[1][k], after[2][k] = obs.sensor_map[0], obs.ped_map[0], obs.goal[0]
    r.time_left[steps] = [env.time_left for env in envs]
    last = (torch.from_numpy(a) for a in (*group.next_obs, r.time_left[steps]))
    r.value[steps] = critic(*last).numpy()
    r.episodes = [e.episode for e in envs]
    return r
