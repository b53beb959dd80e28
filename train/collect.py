"""Data collection in the simulator: planner samples for imitation and oracle-labelled SLI
situations, from episodes driven by the noisy expert or by a learned planner (DAgger).

Per control step of an episode:
- the observation is rendered by `SimObserver` (the runtime's builder);
- the expert's command is the imitation target (recorded every `bc_stride` steps);
- the driver's command (the expert's, or the learned planner's) is the planner's next command
  that the oracle labels the situation under (with probability `sli_prob`);
- the robot executes the driver's command, perturbed with probability `noise_prob` (so the data
  holds recoveries from mistakes), and beeps when the oracle said so, or, on steps the oracle
  does not label, when the `beep` rule (an `--interaction` value, e.g. "fd:1.0") says so;
- or, with `driver_beeps`, the driver's SLI decides every beep through the robot's beep path
  (`sli.train.episode`, as `sli-eval`), and the oracle only labels: the SLI's own situations,
  for training it again on them (DAgger for the interaction module).

Training episodes use seeds from `TRAIN_SEED_BASE` up, far from the evaluation seeds (0..).
Episodes run in worker processes; each episode depends on its seed only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sli.runtime.interaction import parse_interaction
from sli.sim.expert import ExpertPlanner
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.world import World
from sli.train.arrays import Columns, concat
from sli.train.episode import Episode, decide_beep
from sli.train.labels import SCENARIO_CODES, SOURCES
from sli.train.oracle import BEEP, OracleConfig, OracleLabeller
from sli.train.processes import Workers, map_ordered
from sli.train.simobs import SimObserver, encode_sensor_map

TRAIN_SEED_BASE = 1_000_000
# A driver maps (world, observation arrays) -> (v, ω, P(beep) or None); None drives with the
# expert.
Driver = Callable[
    [World, tuple[np.ndarray, np.ndarray, np.ndarray]], tuple[float, float, float | None]
]


@dataclass(frozen=True)
class CollectConfig:
    noise_prob: float = 0.3  # probability that a step executes a perturbed command
    noise_v: float = 0.2  # m/s std of the perturbation
    noise_w: float = 0.5  # rad/s std
    bc_stride: int = 2  # keep every k-th step as an imitation sample
    sli_prob: float = 0.35  # probability that a step is labelled by the oracle
    expert_prob: float = 0.0  # DAgger's beta: probability that the expert drives a step
    # How the robot beeps on the steps the oracle does not label: a rule keeps the pedestrians,
    # who do not see the robot, out of its way, as the SLI module will when the planner runs.
    beep: str = "none"
    # Probability that a whole episode is collected with the rule silent: pedestrians who do not
    # see the robot then walk into it unless the driver dodges, so the expert's labels show how.
    silent_prob: float = 0.0
    driver_beeps: bool = False  # the driver's SLI beeps (robot's path); the oracle only labels
    oracle: OracleConfig = field(default_factory=OracleConfig)
    params: SimParams = field(default_factory=SimParams)

    def __post_init__(self) -> None:
        if self.driver_beeps and self.expert_prob > 0:
            raise ValueError("driver_beeps needs every step driven by the driver (expert_prob 0)")


def run_collect_episode(
    scenario: str, seed: int, config: CollectConfig, driver: Driver | None = None
) -> tuple[Columns, Columns, str]:
    """(planner samples, SLI label rows, episode outcome) of one episode."""
    if config.driver_beeps and driver is None:
        raise ValueError("driver_beeps needs a driver with an SLI")
    world = make_world(scenario, seed, config.params)
    episode = Episode(world, "sli" if config.driver_beeps else "none")
    expert, observer = ExpertPlanner(), SimObserver()
    oracle = OracleLabeller(config.oracle)
    silent = np.random.default_rng([seed, 11]).random() < config.silent_prob
    beep_rule = parse_interaction("none" if silent else config.beep)
    rng = np.random.default_rng([seed, 7])
    bc: dict[str, list] = {k: [] for k in ("sensor_map", "ped_map", "goal", "action")}
    sli: dict[str, list] = {k: [] for k in ("ped_map", "sensor_map", "command", "label")}
    sli_source: list[int] = []
    sli_step: list[int] = []
    step = 0
    p = config.params
    while not episode.done:
        obs = observer.observe(world)
        target = expert.act(world)
        sensor = encode_sensor_map(obs.sensor_map[0, 0])
        ped = obs.ped_map[0].astype(np.float16)
        if step % config.bc_stride == 0:
            bc["sensor_map"].append(sensor)
            bc["ped_map"].append(ped)
            bc["goal"].append(obs.goal[0].copy())
            bc["action"].append(np.array(target, np.float32))
        beep_prob = None
        if driver is None or rng.random() < config.expert_prob:
            command = target
        else:
            v, omega, beep_prob = driver(world, (obs.sensor_map, obs.ped_map, obs.goal))
            command = (v, omega)
        beep = None if config.driver_beeps else decide_beep(beep_rule, world, None)
        if rng.random() < config.sli_prob:
            decision = oracle.label(world, command)
            if not config.driver_beeps:
                beep = decision.label == BEEP
            sli["ped_map"].append(ped)
            sli["sensor_map"].append(sensor)
            sli["command"].append(np.array(command, np.float32))
            sli["label"].append(decision.label)
            sli_source.append(SOURCES.index(decision.reason))
            sli_step.append(step)
        v, omega = command
        if rng.random() < config.noise_prob:
            v = float(np.clip(v + rng.normal(0, config.noise_v), p.v_min, p.v_max))
            omega = float(np.clip(omega + rng.normal(0, config.noise_w), -p.w_max, p.w_max))
        episode.step(v, omega, beep_prob, beep=beep)
        step += 1
    code = SCENARIO_CODES.index(scenario)
    bc_cols = _stack(bc)
    if bc_cols:
        n = len(bc_cols["action"])
        bc_cols |= {"scenario": np.full(n, code, np.int8), "seed": np.full(n, seed, np.int64)}
    sli_cols = _stack(sli)
    if sli_cols:
        n = len(sli_cols["label"])
        sli_cols["label"] = sli_cols["label"].astype(np.int8)
        sli_cols |= {
            "source": np.array(sli_source, np.int8),
            "scenario": np.full(n, code, np.int8),
            "seed": np.full(n, seed, np.int64),
            "step": np.array(sli_step, np.int32),
        }
    return bc_cols, sli_cols, world.outcome


def _stack(lists: dict[str, list]) -> Columns:
    if not next(iter(lists.values())):
        return {}
    return {k: np.stack(v) for k, v in lists.items()}


# ----- many episodes over worker processes or a Ray cluster -----


def _setup(config: CollectConfig, make_driver) -> tuple[CollectConfig, Driver | None]:
    return config, make_driver() if make_driver is not None else None


def _episode(state: tuple[CollectConfig, Driver | None], job: tuple[str, int]):
    return run_collect_episode(job[0], job[1], *state)


def collect(
    jobs: list[tuple[str, int]],
    config: CollectConfig,
    make_driver: Callable[[], Driver] | None = None,
    workers: int | Workers = 2,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[Columns, Columns, list[str]]:
    """Run every (scenario, seed) job; returns the concatenated planner samples, SLI rows and
    the outcomes, in job order."""
    results = []
    episodes = map_ordered(workers, _setup, (config, make_driver), _episode, jobs, chunk=1)
    for k, r in enumerate(episodes, start=1):
        results.append(r)
        if progress is not None:
            progress(k, len(jobs))
    return (
        concat([r[0] for r in results]),
        concat([r[1] for r in results]),
        [r[2] for r in results],
    )


def episode_jobs(scenarios: tuple[str, ...], episodes: int, base: int) -> list[tuple[str, int]]:
    """`episodes` per scenario, interleaved, seeds base, base + 1, ..."""
    return [(s, base + i) for i in range(episodes) for s in scenarios]
