"""PPO fine-tuning of the planner with the SLI interaction module in the loop.

The planner starts from the imitation checkpoint. Every step, the interaction module (frozen)
sees the pedestrian map and the command the planner is about to execute and decides whether the
robot beeps; the simulated pedestrians react to the beep (ERVO), so the planner learns to drive
with a robot that beeps (the paper's set-up). Rewards are scaled by `reward_scale` for the value
regression only (the optimum does not change). A timeout ends an episode like any outcome (the
paper's 200-step episodes), as a failure with a cost of its own.

The critic is a network of its own (`sli.train.critic`): a second planner, started from the
imitation weights, that also sees the share of the episode left (the actor's value head is not
used). A linear value head on the actor's features could not fit the returns, and training the
actor's trunk for the value would reshape the features the imitation policy drives with. The
first `value_warmup` iterations train the critic only, so the policy is not pulled around by an
untrained critic. The state (weights, optimisers, counters) is saved every iteration in
`ppo_state.pt`; a rerun resumes from it.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.distributions import Normal

from sli.models import load_checkpoint, make_provenance, save_checkpoint
from sli.train.critic import TimedCritic
from sli.train.curves import write_curves
from sli.train.envs import EnvConfig, VecEnv
from sli.train.imitation import imitation_error
from sli.train.processes import Workers
from sli.train.progress import log
from sli.train.rollout import RolloutGraph
from sli.train.rollout_export import RolloutGraphs

CSV_FIELDS = (
    "iteration",
    "env_steps",
    "episodes",
    "mean_return",
    "success_rate",
    "ped_collision_rate",
    "obs_collision_rate",
    "timeout_rate",
    "beep_rate",
    "policy_loss",
    "value_loss",
    "approx_kl",
    "expert_loss",
    "env_steps_per_s",
    "wall_s",
)


CRITIC_INPUTS = "maps, goal, time left"  # what the saved critic state was trained on


@dataclass(frozen=True)
class PPOConfig:
    iterations: int = 147
    n_envs: int = 8
    n_steps: int = 256  # per environment and iteration: 2048 transitions (the paper's buffer)
    epochs: int = 4
    minibatch: int = 256
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    actor_lr: float = 1e-4
    critic_lr: float = 3e-4
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    # Weight of the expert term in the actor's loss: the squared error of the planner's mean
    # action against the privileged expert's command in the same rollout state (in units of
    # each action's range, as behaviour cloning). 0: plain PPO, and no expert is asked.
    expert_coef: float = 0.0
    reward_scale: float = 0.01
    value_warmup: int = 10  # iterations that train the critic only
    init_std: tuple[float, float] = (0.05, 0.12)  # exploration std of (v, ω) at the start
    env: EnvConfig = field(default_factory=EnvConfig)

    @classmethod
    def smoke(cls) -> PPOConfig:
        return cls(iterations=2, n_envs=4, n_steps=32, epochs=1, minibatch=64, value_warmup=1)


def _state_bytes(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def train_ppo(
    init_checkpoint: Path,
    out: Path,
    config: PPOConfig,
    seed: int,
    workers: int | Workers,
    command: str,
) -> dict:
    """Fine-tune; writes out/ckpt/ppo.pt, out/ppo_log.csv, out/curves.png. Returns figures."""
    ckpt = load_checkpoint(init_checkpoint)
    planner, interaction = ckpt.planner, ckpt.interaction
    interaction.eval().requires_grad_(False)
    with torch.no_grad():
        planner.log_std.copy_(torch.log(torch.tensor(config.init_std)))
    critic = TimedCritic.from_planner(planner)
    actor_params = [p for n, p in planner.named_parameters() if not n.startswith("value_head.")]
    actor_opt = torch.optim.Adam(actor_params, lr=config.actor_lr)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr)
    state_path, csv_path = out / "ckpt/ppo_state.pt", out / "ppo_log.csv"
    iteration, env_steps, episodes, starts = 0, 0, 0, [0] * config.n_envs
    rng = np.random.default_rng(seed + 17)
    if state_path.exists():
        state = torch.load(state_path, weights_only=True)
        if state.get("critic_inputs") != CRITIC_INPUTS:
            raise SystemExit(f"{state_path}: its critic did not see the time left; delete it")
        planner.load_state_dict(state["planner"])
        critic.load_state_dict(state["critic"])
        actor_opt.load_state_dict(state["actor_opt"])
        critic_opt.load_state_dict(state["critic_opt"])
        iteration, env_steps, episodes = state["iteration"], state["env_steps"], state["episodes"]
        starts = [int(s) for s in state["starts"]]
        rng = np.random.default_rng([seed + 17, iteration])
        log(f"ppo: resuming at iteration {iteration} ({env_steps} env steps)")
    torch.manual_seed(seed + iteration)
    envs = VecEnv(config.env, config.n_envs, workers, starts)
    graphs = RolloutGraphs(planner, critic, interaction)
    rows = _read_rows(csv_path, iteration)
    try:
        while iteration < config.iterations:
            start = time.monotonic()
            batch, finished = _rollout(graphs.current(), envs, config)
            rollout_s = time.monotonic() - start
            critic_only = iteration < config.value_warmup
            losses = _update(
                planner, critic, actor_opt, critic_opt, batch, config, rng, critic_only
            )
            iteration += 1
            env_steps += config.n_envs * config.n_steps
            episodes += len(finished)
            row = _row(
                iteration, env_steps, episodes, finished, batch, losses, config, rollout_s, start
            )
            rows.append(row)
            _write_rows(csv_path, rows)
            torch.save(
                {
                    "planner": planner.state_dict(),
                    "critic": critic.state_dict(),
                    "critic_inputs": CRITIC_INPUTS,
                    "actor_opt": actor_opt.state_dict(),
                    "critic_opt": critic_opt.state_dict(),
                    "iteration": iteration,
                    "env_steps": env_steps,
                    "episodes": episodes,
                    "starts": torch.tensor(envs.episodes),
                },
                state_path.with_suffix(".tmp"),
            )
            os.replace(state_path.with_suffix(".tmp"), state_path)
            log(
                f"ppo {iteration}/{config.iterations} steps {env_steps} "
                f"return {row['mean_return']} "
                f"success {row['success_rate']} beep {row['beep_rate']} "
                f"({row['env_steps_per_s']} env steps/s)"
            )
    finally:
        envs.close()
    write_curves(csv_path, out / "curves.png")
    metrics = {"ppo_iterations": float(iteration), "ppo_env_steps": float(env_steps)}
    save_checkpoint(
        out / "ckpt/ppo.pt", planner, interaction, make_provenance(command, seed, metrics)
    )
    last = rows[-10:]
    return {
        "iterations": iteration,
        "env_steps": env_steps,
        "episodes": episodes,
        "env_steps_per_s": float(np.mean([float(r["env_steps_per_s"]) for r in rows]))
        if rows
        else 0.0,
        "last_success_rate": _mean_field(last, "success_rate"),
        "first_success_rate": _mean_field(rows[:10], "success_rate"),
    }


def _beep_rate(finished: list[dict]) -> str:
    """Beeping steps / all steps of the episodes that ended in the iteration."""
    steps = sum(f["steps"] for f in finished)
    return f"{sum(f['beeps'] for f in finished) / steps:.4f}" if steps else "nan"


def _mean_field(rows: list[dict], key: str) -> float | None:
    values = [float(r[key]) for r in rows if r[key] not in ("", "nan")]
    return float(np.mean(values)) if values else None


def _rollout(graph: RolloutGraph, envs: VecEnv, config: PPOConfig):
    n, T = config.n_envs, config.n_steps
    # One standard normal [n, 2] per step, drawn as Normal.sample() would draw it each step.
    noise = torch.stack([torch.randn(n, 2) for _ in range(T)]).numpy()
    r = envs.rollout(graph, noise, expert=config.expert_coef > 0)
    advantages = np.zeros((T, n), np.float32)
    last = np.zeros(n, np.float32)
    scaled = r.reward * config.reward_scale
    for t in reversed(range(T)):
        keep = 1.0 - r.done[t]
        delta = scaled[t] + config.gamma * r.value[t + 1] * keep - r.value[t]
        last = delta + config.gamma * config.gae_lambda * keep * last
        advantages[t] = last
    returns = advantages + r.value[:T]
    flat = lambda a: torch.from_numpy(a.reshape(T * n, *a.shape[2:]))  # noqa: E731
    batch = {
        "sensor": flat(r.sensor),
        "ped": flat(r.ped),
        "goal": flat(r.goal),
        "action": flat(r.action),
        "expert": flat(r.expert),
        "logp": flat(r.logp),
        "time_left": flat(r.time_left[:T]),
        "adv": flat(advantages),
        "ret": flat(returns),
    }
    return batch, [info for _, _, info in r.finished]


def _update(
    planner, critic, actor_opt, critic_opt, batch, config: PPOConfig, rng, critic_only: bool
):
    planner.train()
    critic.train()
    n = len(batch["adv"])
    adv = batch["adv"]
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    stats = {"policy_loss": [], "value_loss": [], "approx_kl": [], "expert_loss": []}
    for _ in range(config.epochs):
        for index in np.array_split(rng.permutation(n), max(1, n // config.minibatch)):
            idx = torch.from_numpy(index)
            obs = (batch["sensor"][idx], batch["ped"][idx], batch["goal"][idx])
            value = critic(*obs, batch["time_left"][idx])
            value_loss = ((value - batch["ret"][idx]) ** 2).mean()
            critic_opt.zero_grad()
            (config.value_coef * value_loss).backward()
            torch.nn.utils.clip_grad_norm_(critic.parameters(), 0.5)
            critic_opt.step()
            mean = planner.action_mean(*obs)
            dist = Normal(mean, planner.log_std.exp().expand_as(mean))
            logp, entropy = dist.log_prob(batch["action"][idx]).sum(-1), dist.entropy().sum(-1)
            ratio = torch.exp(logp - batch["logp"][idx])
            a = adv[idx]
            policy_loss = -torch.min(
                ratio * a, ratio.clamp(1 - config.clip, 1 + config.clip) * a
            ).mean()
            actor_loss = policy_loss - config.entropy_coef * entropy.mean()
            if config.expert_coef > 0:
                expert_loss = imitation_error(planner, mean, batch["expert"][idx])
                actor_loss = actor_loss + config.expert_coef * expert_loss
                stats["expert_loss"].append(expert_loss.item())
            if not critic_only:
                actor_opt.zero_grad()
                actor_loss.backward()
                torch.nn.utils.clip_grad_norm_(planner.parameters(), 0.5)
                actor_opt.step()
            stats["policy_loss"].append(policy_loss.item())
            stats["value_loss"].append(value_loss.item())
            stats["approx_kl"].append((batch["logp"][idx] - logp).mean().item())
    planner.eval()
    critic.eval()
    return {k: float(np.mean(v)) if v else math.nan for k, v in stats.items()}


def _row(iteration, env_steps, episodes, finished, batch, losses, config, rollout_s, start) -> dict:
    def rate(outcome: str) -> str:
        if not finished:
            return "nan"
        return f"{sum(f['outcome'] == outcome for f in finished) / len(finished):.4f}"

    mean_return = np.mean([f["return"] for f in finished]) if finished else math.nan
    return {
        "iteration": iteration,
        "env_steps": env_steps,
        "episodes": episodes,
        "mean_return": f"{mean_return:.2f}",
        "success_rate": rate("success"),
        "ped_collision_rate": rate("ped_collision"),
        "obs_collision_rate": rate("obs_collision"),
        "timeout_rate": rate("timeout"),
        "beep_rate": _beep_rate(finished),
        "policy_loss": f"{losses['policy_loss']:.5f}",
        "value_loss": f"{losses['value_loss']:.5f}",
        "approx_kl": f"{losses['approx_kl']:.5f}",
        "expert_loss": f"{losses['expert_loss']:.5f}",
        "env_steps_per_s": f"{config.n_envs * config.n_steps / rollout_s:.1f}",
        "wall_s": f"{time.monotonic() - start:.1f}",
    }


def _read_rows(path: Path, upto: int) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if int(r["iteration"]) <= upto]


def _write_rows(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)
