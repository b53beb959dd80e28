"""Vectorised simulator environments for PPO, stepped in worker processes.

Each environment is a scenario world rendered through `SimObserver`; the learner sends one
(v, ω, beep probability) per environment and receives the next observations, rewards and
episode ends. Whether the robot beeps is decided as on the robot (`SimBeeper`: the runtime's
beep arbiter, each beep sounding for its duration).
Finished episodes restart at once with the environment's next seed, so every step returns an
observation to act on. Environments are split over `workers` processes (one per core).

Reward (the authors' reference, per control step):
  +500 on arrival, −500 on a collision (pedestrian or obstacle), −50·(0.7 − d) while the gap d
  between the robot's and the nearest pedestrian's bodies is under 0.7 m, −5 per step, and
  +200 × the progress towards the goal (m) during the step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sli.runtime.interaction import SLI_REACH, Interaction
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.world import OBS_COLLISION, PED_COLLISION, SUCCESS
from sli.train.evaluate import BeepSettings, SimBeeper
from sli.train.processes import worker_context
from sli.train.simobs import SimObserver


@dataclass(frozen=True)
class RewardConfig:
    arrival: float = 500.0
    collision: float = -500.0
    near_weight: float = 50.0
    near_distance: float = 0.7  # m, body-to-body gap
    step: float = -5.0
    progress: float = 200.0  # per metre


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
    silent_every: int = 4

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
        self._reset()

    def _reset(self) -> None:
        c = self.config
        scenario = c.scenarios[(self.index + self.episode) % len(c.scenarios)]
        seed = c.seed_base + self.index + self.stride * self.episode
        if seed >= c.seed_end:  # past the range, the episodes would repeat another stage's worlds
            raise RuntimeError(f"PPO used up its episode seeds {c.seed_base}..{c.seed_end - 1}")
        self.world = make_world(scenario, seed, c.params)
        self.beeper = SimBeeper(self.interaction, c.beep)
        self.goal_distance = self._goal_distance()
        self.episode_return = 0.0
        self.beeps = 0
        self.steps = 0

    def _goal_distance(self) -> float:
        return float(np.hypot(*(self.world.robot[:2] - self.world.goal[:2])))

    def observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        o = self.observer.observe(self.world)
        return o.sensor_map[0].copy(), o.ped_map[0].copy(), o.goal[0].copy()

    def step(self, v: float, omega: float, beep_prob: float) -> tuple[float, dict | None]:
        """Reward of the step, and the finished episode's summary if it ended (then reset)."""
        w, r = self.world, self.config.reward
        beep = self.beeper.step(w, beep_prob)
        w.step(v, omega)
        distance = self._goal_distance()
        reward = r.step + r.progress * (self.goal_distance - distance)
        self.goal_distance = distance
        act = w.ped_active
        if act.any():
            gap = np.linalg.norm(w.ped_pos[act] - w.robot[:2], axis=1).min()
            gap -= w.params.robot_radius + w.params.ped_radius
            if gap < r.near_distance:
                reward -= r.near_weight * (r.near_distance - gap)
        if w.outcome == SUCCESS:
            reward += r.arrival
        elif w.outcome in (PED_COLLISION, OBS_COLLISION):
            reward += r.collision
        self.episode_return += reward
        self.beeps += int(beep)
        self.steps += 1
        if not w.done:
            return reward, None
        info = {
            "outcome": w.outcome,
            "return": self.episode_return,
            "steps": self.steps,
            "beeps": self.beeps,
            "scenario": w.scenario,
        }
        self.episode += 1
        self._reset()
        return reward, info


def _batch(envs: list[Env]) -> tuple[np.ndarray, ...]:
    obs = [e.observe() for e in envs]
    return tuple(np.stack(parts) for parts in zip(*obs, strict=True))


def _worker(conn, config: EnvConfig, indices: list[int], stride: int, starts: list[int]) -> None:
    envs = [Env(config, i, stride, s) for i, s in zip(indices, starts, strict=True)]
    while True:
        message = conn.recv()
        if message[0] == "close":
            conn.close()
            return
        if message[0] == "observe":
            conn.send(_batch(envs))
            continue
        _, actions, beep_probs = message
        results = [
            e.step(float(a[0]), float(a[1]), float(b))
            for e, a, b in zip(envs, actions, beep_probs, strict=True)
        ]
        rewards = np.array([r for r, _ in results], np.float32)
        infos = [info for _, info in results]
        conn.send((_batch(envs), rewards, infos, [e.episode for e in envs]))


class VecEnv:
    """`n` environments over `workers` spawned processes (workers=0: in this process)."""

    def __init__(
        self, config: EnvConfig, n: int, workers: int = 2, starts: list[int] | None = None
    ):
        self.n = n
        self.starts = list(starts or [0] * n)
        self.episodes = list(self.starts)
        groups = [list(range(w, n, max(workers, 1))) for w in range(max(workers, 1))]
        self.groups = [g for g in groups if g]
        self._local: list[Env] | None = None
        self._conns, self._procs = [], []
        if workers == 0:
            self._local = [Env(config, i, n, self.starts[i]) for i in range(n)]
            return
        context = worker_context()
        for group in self.groups:
            parent, child = context.Pipe()
            args = (child, config, group, n, [self.starts[i] for i in group])
            proc = context.Process(target=_worker, args=args, daemon=True)
            proc.start()
            self._conns.append(parent)
            self._procs.append(proc)

    def observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._local is not None:
            return _batch(self._local)
        for c in self._conns:
            c.send(("observe",))
        return self._merge([c.recv() for c in self._conns])

    def step(self, actions: np.ndarray, beep_probs: np.ndarray):
        """(observations, rewards [n], infos [n] (dict for a finished episode, else None))."""
        if self._local is not None:
            results = [
                e.step(float(a[0]), float(a[1]), float(b))
                for e, a, b in zip(self._local, actions, beep_probs, strict=True)
            ]
            self.episodes = [e.episode for e in self._local]
            return (
                _batch(self._local),
                np.array([r for r, _ in results], np.float32),
                [i for _, i in results],
            )
        for c, g in zip(self._conns, self.groups, strict=True):
            c.send(("step", actions[g], beep_probs[g]))
        replies = [c.recv() for c in self._conns]
        obs = self._merge([r[0] for r in replies])
        rewards = np.zeros(self.n, np.float32)
        infos: list = [None] * self.n
        for (_, rew, inf, eps), g in zip(replies, self.groups, strict=True):
            rewards[g] = rew
            for k, i in enumerate(g):
                infos[i] = inf[k]
                self.episodes[i] = eps[k]
        return obs, rewards, infos

    def _merge(self, parts: list[tuple[np.ndarray, ...]]) -> tuple[np.ndarray, ...]:
        out = []
        for k in range(3):
            first = parts[0][k]
            merged = np.empty((self.n, *first.shape[1:]), first.dtype)
            for part, g in zip(parts, self.groups, strict=True):
                merged[g] = part[k]
            out.append(merged)
        return tuple(out)

    def close(self) -> None:
        for c in self._conns:
            c.send(("close",))
        for p in self._procs:
            p.join(timeout=5)
        self._conns, self._procs = [], []
