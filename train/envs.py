"""Vectorised simulator environments for PPO, stepped in worker processes or Ray actors.

Each environment is a scenario world rendered through `SimObserver`; each step takes one
(v, ω, beep probability) and returns the reward and, when the episode ended, its summary.
The world steps through `sli.train.episode.Episode`, which decides the beeps as the robot does
(the runtime's beep arbiter, each beep sounding for its duration). Finished episodes restart at
once with the environment's next seed, so every step leaves an observation to act on.

Environments are split into consecutive groups over `workers` workers (one per core),
placed by `sli.train.processes`: local processes or Ray actors. A
rollout runs where its group lives, the policy and the SLI module in the loop there
(`sli.train.rollout`): the learner sends the networks and the action noise once and gets the
whole rollout back, so no observation crosses a process boundary per step.

Reward (the authors' reference, per control step):
  +500 on arrival, −500 on a collision (pedestrian or obstacle), −50·(0.7 − d) while the gap d
  between the robot's and the nearest pedestrian's bodies is under 0.7 m, −5 per step, and
  +200 × the progress towards the goal (m) during the step. Ours on top: −50·(0.25 − d) while
  the robot's body is within d < 0.25 m of an obstacle, and −250 when the episode runs out of
  steps (a failed task, as the evaluation counts it, that hurt nobody: half a collision).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sli.runtime.interaction import SLI_REACH, Interaction
from sli.runtime.observation import Observation
from sli.sim.expert import ExpertPlanner
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.world import OBS_COLLISION, PED_COLLISION, SUCCESS, TIMEOUT, World
from sli.train.episode import BeepSettings, Episode
from sli.train.processes import Workers, start_group
from sli.train.simobs import SimObserver


@dataclass(frozen=True)
class RewardConfig:
    arrival: float = 500.0
    collision: float = -500.0
    near_weight: float = 50.0
    near_distance: float = 0.7  # m, body-to-body gap
    obs_near_weight: float = 50.0
    obs_near_distance: float = 0.25  # m, robot body to obstacle surface
    step: float = -5.0
    progress: float = 200.0  # per metre
    timeout: float = -250.0


@dataclass(frozen=True)
class EnvConfig:
    scenarios: tuple[str, ...] = ("random", "circular")
    params: SimParams = field(default_factory=SimParams)
    reward: RewardConfig = field(default_factory=RewardConfig)
    seed_base: int = 1_700_000  # training seeds, away from evaluation seeds and collection seeds
    # First seed PPO may not reach: the pipeline's oracle label episodes start there.
    seed_end: int = 1_900_000
    sli_reach: float = SLI_REACH  # m: the SLI's beep counts only with somebody this close
    beep: BeepSettings = field(default_factory=BeepSettings)
    # Every k-th environment never beeps (0: none): there the planner must dodge on its own.
    silent_every: int = 2

    def __post_init__(self) -> None:
        if self.seed_end <= self.seed_base:
            raise ValueError(f"seed_end {self.seed_end} must be above seed_base {self.seed_base}")


class Env:
    """One environment; `index` picks its scenario (round robin) and its seed sequence."""

    def __init__(self, config: EnvConfig, index: int, stride: int, start: int = 0):
        self.config, self.index, self.stride = config, index, stride
        self.episode = start
        self.observer = SimObserver()
        silent = config.silent_every > 0 and index % config.silent_every == 0
        self.interaction = Interaction("none") if silent else Interaction("sli", config.sli_reach)
        self._expert = ExpertPlanner()
        self._reset()

    def _reset(self) -> None:
        c = self.config
        scenario = c.scenarios[(self.index + self.episode) % len(c.scenarios)]
        seed = c.seed_base + self.index + self.stride * self.episode
        if seed >= c.seed_end:  # past the range, the episodes would repeat another stage's worlds
            raise RuntimeError(f"PPO used up its episode seeds {c.seed_base}..{c.seed_end - 1}")
        self.runner = Episode(make_world(scenario, seed, c.params), self.interaction, c.beep)
        self.goal_distance = self._goal_distance()
        self.episode_return = 0.0

    @property
    def world(self) -> World:
        return self.runner.world

    def _goal_distance(self) -> float:
        return float(np.hypot(*(self.world.robot[:2] - self.world.goal[:2])))

    @property
    def time_left(self) -> float:
        """The share of the episode's control steps still to come."""
        return 1.0 - self.runner.meter.steps / self.config.params.max_steps

    def observe(self) -> Observation:
        """The observation of the current world (the observer's arrays: copy to keep it)."""
        return self.observer.observe(self.world)

    def expert_command(self) -> tuple[float, float]:
        """What the privileged expert would command now: the imitation target of PPO's expert
        term (`PPOConfig.expert_coef`)."""
        return self._expert.act(self.world)

    def step(self, v: float, omega: float, beep_prob: float) -> tuple[float, dict | None]:
        """Reward of the step, and the finished episode's summary if it ended (then reset)."""
        w, r = self.world, self.config.reward
        self.runner.step(v, omega, beep_prob)
        distance = self._goal_distance()
        reward = r.step + r.progress * (self.goal_distance - distance)
        self.goal_distance = distance
        act = w.ped_active
        if act.any():
            gap = np.linalg.norm(w.ped_pos[act] - w.robot[:2], axis=1).min()
            gap -= w.params.robot_radius + w.params.ped_radius
            if gap < r.near_distance:
                reward -= r.near_weight * (r.near_distance - gap)
        obs_gap = float(w.obstacles.clearance(w.robot[:2])) - w.params.robot_radius
        if obs_gap < r.obs_near_distance:
            reward -= r.obs_near_weight * (r.obs_near_distance - obs_gap)
        if w.outcome == SUCCESS:
            reward += r.arrival
        elif w.outcome in (PED_COLLISION, OBS_COLLISION):
            reward += r.collision
        elif w.outcome == TIMEOUT:
            reward += r.timeout
        self.episode_return += reward
        if not w.done:
            return reward, None
        info = {
            "outcome": w.outcome,
            "return": self.episode_return,
            "steps": self.runner.meter.steps,
            "beeps": self.runner.meter.beep_steps,
            "scenario": w.scenario,
        }
        self.episode += 1
        self._reset()
        return reward, info


@dataclass
class Rollout:
    """`steps` steps of consecutive environments: arrays [T, n, ...] (values and the share of
    each episode left [T + 1, n], the last one for the step after), episodes that ended as
    (step, env index, summary), and each environment's episode counter afterwards."""

    sensor: np.ndarray
    ped: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    expert: np.ndarray  # the expert's command in each state, NaN where not asked for
    logp: np.ndarray
    value: np.ndarray
    time_left: np.ndarray
    reward: np.ndarray
    done: np.ndarray
    finished: list[tuple[int, int, dict]] = field(default_factory=list)
    episodes: list[int] = field(default_factory=list)

    @classmethod
    def empty(cls, steps: int, first: tuple[np.ndarray, ...]) -> Rollout:
        """Buffers for `steps` steps of the environments whose observations `first` holds."""
        n = len(first[0])

        def buffer(*shape: int) -> np.ndarray:
            return np.empty(shape, np.float32)

        return cls(
            sensor=buffer(steps, *first[0].shape),
            ped=buffer(steps, *first[1].shape),
            goal=buffer(steps, *first[2].shape),
            action=buffer(steps, n, 2),
            expert=np.full((steps, n, 2), np.nan, np.float32),
            logp=buffer(steps, n),
            value=buffer(steps + 1, n),
            time_left=buffer(steps + 1, n),
            reward=buffer(steps, n),
            done=buffer(steps, n),
        )

    @classmethod
    def join(cls, parts: list[Rollout]) -> Rollout:
        """The rollouts of consecutive groups as one (environments in index order)."""
        if len(parts) == 1:
            return parts[0]
        names = (
            "sensor", "ped", "goal", "action", "expert", "logp", "value", "time_left", "reward",
            "done",
        )  # fmt: skip
        arrays = {k: np.concatenate([getattr(p, k) for p in parts], axis=1) for k in names}
        finished = sorted((f for p in parts for f in p.finished), key=lambda f: f[:2])
        return cls(**arrays, finished=finished, episodes=[e for p in parts for e in p.episodes])


class EnvGroup:
    """Consecutive environments of one process, and the observations they act on next (kept
    between rollouts: rendering one again would draw its laser noise again)."""

    def __init__(self, config: EnvConfig, indices: list[int], stride: int, starts: list[int]):
        self.envs = [Env(config, i, stride, s) for i, s in zip(indices, starts, strict=True)]
        self.next_obs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._session: tuple[str, Any] | None = None  # (graph digest, onnxruntime session)

    def rollout(self, graph: Any, noise: np.ndarray, expert: bool) -> Rollout:
        # onnxruntime loads only in the processes that roll out (see sli.train.processes).
        from sli.train.rollout import collect

        return collect(self, graph, noise, expert)

    def session_for(self, graph: Any) -> Any:
        """The onnxruntime session of `graph` (a `RolloutGraph`), made again only when the
        weights changed."""
        if self._session is None or self._session[0] != graph.digest:
            self._session = (graph.digest, graph.session())
        return self._session[1]


class VecEnv:
    """`n` environments over `workers` worker processes or Ray actors (0: in this process)."""

    def __init__(
        self, config: EnvConfig, n: int, workers: int | Workers = 2, starts: list[int] | None = None
    ):
        self.n = n
        self.starts = list(starts or [0] * n)
        self.episodes = list(self.starts)
        count = max(Workers.of(workers).count, 1)
        blocks = np.array_split(np.arange(n), count)
        self.groups = [[int(i) for i in b] for b in blocks if len(b)]
        args = [(config, g, n, [self.starts[i] for i in g]) for g in self.groups]
        self._workers = start_group(workers, EnvGroup, args)

    def rollout(self, graph: Any, noise: np.ndarray, expert: bool = False) -> Rollout:
        """`len(noise)` steps of every environment, driven by `graph` (a `RolloutGraph`: the
        planner samples its actions from `noise` [T, n, 2], standard normal, the critic values
        the states and the SLI decides the beeps); with `expert`, the expert's command in every
        state too."""
        noise = np.asarray(noise, np.float32)
        calls = [
            (graph, np.ascontiguousarray(noise[:, g[0] : g[-1] + 1]), expert) for g in self.groups
        ]
        rollout = Rollout.join(self._workers.call("rollout", calls))
        self.episodes = list(rollout.episodes)
        return rollout

    @property
    def worker_pids(self) -> list[int]:
        """The local worker processes (none in this process or on Ray)."""
        return self._workers.pids

    def close(self) -> None:
        self._workers.close()
