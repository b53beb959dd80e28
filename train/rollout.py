"""One PPO rollout of a group of environments, the planner and the SLI module in the loop.

It runs in the process that holds the environments: one onnxruntime call per step for the whole
group (a `RolloutGraph`, exported by `sli.train.rollout_export`), on one thread; at these batch
sizes a second thread costs more in hand-offs than it saves. Observations are rendered straight
into the rollout's arrays, the only copy they get.

Actions are `mean + std · noise` with the noise drawn by the learner: the very numbers that
`Normal(mean, std).sample()` would give there from the same generator, so the result does not
depend on how the environments are split over processes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import onnxruntime as ort

from sli.train.envs import EnvGroup, Rollout

INPUTS = ("sensor_map", "ped_map", "goal", "time_left", "noise")
OUTPUTS = ("action", "command", "logp", "value", "beep")


@dataclass(frozen=True)
class RolloutGraph:
    """A serialised rollout graph and a digest of it: what a rollout worker receives, and how it
    tells whether the session it holds is still the current one."""

    model: bytes
    digest: str

    def session(self) -> ort.InferenceSession:
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        return ort.InferenceSession(self.model, options, providers=["CPUExecutionProvider"])


def collect(group: EnvGroup, graph: RolloutGraph, noise: np.ndarray, expert: bool) -> Rollout:
    """`len(noise)` steps of `group`; `noise` [T, len(group.envs), 2], standard normal, float32;
    with `expert`, the expert's command in every state as well."""
    session = group.session_for(graph)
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
    for t in range(steps):
        r.time_left[t] = [env.time_left for env in envs]
        if expert:
            r.expert[t] = [env.expert_command() for env in envs]
        feed = _feed(r.sensor[t], r.ped[t], r.goal[t], r.time_left[t], noise[t])
        r.action[t], commands, r.logp[t], r.value[t], beep = session.run(None, feed)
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
    no_noise = np.zeros((len(envs), 2), np.float32)
    feed = _feed(*group.next_obs, r.time_left[steps], no_noise)
    (r.value[steps],) = session.run(["value"], feed)
    r.episodes = [e.episode for e in envs]
    return r


def _feed(*arrays: np.ndarray) -> dict[str, np.ndarray]:
    return dict(zip(INPUTS, arrays, strict=True))
