"""Run and evaluate episodes in the simulator: the engine of `sli-eval`, reusable for training.

A planner is any callable `(world) -> (v, ω, beep_prob | None)`: the privileged expert returns no
beep probability; a learned model returns its beep head's output. Whether the robot beeps is
decided as on the robot: the runtime's `BeepArbiter` (threshold with hysteresis for `sli`, the
FD/FDV rules of `sli.runtime.interaction` on the world's tracks, a minimum interval between beep
starts) on the world's clock, and each beep start sounds for `duration_s`, as the simulated robot
of `sli-runtime --robot sim` plays it. A control step counts as beeping when the robot sounds at
its start, which is when the pedestrians decide how to move. The world's tracks, which the planner
and the beep rules see, are the simulated tracker's report or (`pedestrians="laser"`) those of the
laser people tracker on the robot's simulated scans.

Episode i of an evaluation uses seed `base_seed + i`, and each episode depends on its seed only,
so results do not depend on the number of worker processes.

This module must not import torch: the expert path of `sli-eval` runs without it.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from sli.runtime.arbiter import BeepArbiter
from sli.runtime.interaction import Interaction, parse_interaction
from sli.sim.expert import ExpertConfig, ExpertPlanner
from sli.sim.metrics import EpisodeMeter, EpisodeRecord, aggregate
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.trace import EpisodeTrace
from sli.sim.world import World
from sli.spec import BEEP_DURATION_S, BEEP_HYSTERESIS, BEEP_INTERVAL_S, BEEP_THRESHOLD
from sli.train.processes import Workers, map_ordered

Planner = Callable[[World], tuple[float, float, float | None]]
MAX_BEEP_DURATION_S = 10.0  # a longer sound is a siren, not a beep


class ExpertPolicy:
    """The expert as a planner callable (picklable, so worker processes can build one)."""

    def __init__(self, config: ExpertConfig | None = None):
        self.expert = ExpertPlanner(config)

    def __call__(self, world: World) -> tuple[float, float, None]:
        v, omega = self.expert.act(world)
        return v, omega, None


@dataclass(frozen=True)
class BeepSettings:
    """The robot's beep path: `sli-runtime`'s --beep-threshold, --beep-hysteresis and
    --beep-interval, and how long one beep sounds."""

    threshold: float = BEEP_THRESHOLD
    hysteresis: float = BEEP_HYSTERESIS
    interval_s: float = BEEP_INTERVAL_S
    duration_s: float = BEEP_DURATION_S

    def __post_init__(self) -> None:
        if not all(math.isfinite(x) for x in (self.interval_s, self.duration_s)):
            raise ValueError("beep interval and duration must be finite")
        if not 0 < self.duration_s <= MAX_BEEP_DURATION_S:
            raise ValueError(f"beep duration must be in (0, {MAX_BEEP_DURATION_S:g}] s")
        BeepArbiter(self.threshold, self.hysteresis, self.interval_s)  # its own checks


class SimBeeper:
    """The robot's beep decision for one episode in the simulator."""

    def __init__(self, interaction: Interaction, settings: BeepSettings | None = None):
        s = settings or BeepSettings()
        self.arbiter = BeepArbiter(s.threshold, s.hysteresis, s.interval_s, interaction)
        self.duration_s = s.duration_s

    def step(self, world: World, beep_prob: float | None) -> bool:
        """Decide at the start of a control step; True when the robot sounds during it."""
        interaction = self.arbiter.interaction
        if interaction.kind == "sli" and beep_prob is None:
            raise ValueError("the sli interaction needs a planner that outputs a beep probability")
        if interaction.kind != "none":
            _, _, positions, velocities = world.tracks()
            now_ns = round(world.time * 1e9)
            rel_pos = positions - world.odom[:2]
            if self.arbiter.update(now_ns, beep_prob or 0.0, rel_pos, velocities):
                world.start_beep(self.duration_s)
        return world.beeping


def decide_beep(interaction: Interaction, world: World, beep_prob: float | None) -> bool:
    """Data collection's per-step rule: whether the robot beeps during this step."""
    if interaction.kind == "none":
        return False
    if interaction.kind == "sli":
        if beep_prob is None:
            raise ValueError("the sli interaction needs a planner that outputs a beep probability")
        if beep_prob < BEEP_THRESHOLD:  # no tracker query on the steps the model is silent
            return False
    _, _, positions, velocities = world.tracks()
    rel_pos = positions - world.odom[:2]
    if interaction.kind == "sli":
        return interaction.sli_may_beep(rel_pos)
    return interaction.rule_beep(rel_pos, velocities)


def run_world(
    world: World,
    planner: Planner,
    interaction: Interaction | str,
    trace: EpisodeTrace | None = None,
    beep: BeepSettings | None = None,
) -> EpisodeRecord:
    """Drive `world` with `planner` until its episode ends; optionally record a trace."""
    if isinstance(interaction, str):
        interaction = parse_interaction(interaction)
    beeper = SimBeeper(interaction, beep)
    meter = EpisodeMeter(world)
    while not world.done:
        v, omega, beep_prob = planner(world)
        beeping = beeper.step(world, beep_prob)
        world.step(v, omega)
        meter.after_step(world, beeping)
        if trace is not None:
            trace.record(world, beeping)
    return meter.record(world)


def episode_world(scenario_name: str, seed: int, params: SimParams, pedestrians: str) -> World:
    """The world of one episode; its tracks come from the simulated tracker (`pedestrians`
    "sim") or from the laser people tracker on the robot's scans ("laser")."""
    world = make_world(scenario_name, seed, params)
    if pedestrians == "laser":
        from sli.drivers.laser_pedestrians import WorldLaserTracks

        world.track_source = WorldLaserTracks(seed)
    elif pedestrians != "sim":
        raise ValueError(f"pedestrians must be sim or laser, got {pedestrians!r}")
    return world


def run_episode(
    scenario_name: str,
    seed: int,
    params: SimParams,
    planner: Planner,
    interaction: Interaction | str,
    beep: BeepSettings | None = None,
    pedestrians: str = "sim",
) -> EpisodeRecord:
    """One full episode of `scenario_name` with `seed`."""
    world = episode_world(scenario_name, seed, params, pedestrians)
    return run_world(world, planner, interaction, beep=beep)


def trace_episode(
    scenario_name: str,
    seed: int,
    params: SimParams,
    planner: Planner,
    interaction: Interaction | str,
    beep: BeepSettings | None = None,
    pedestrians: str = "sim",
) -> tuple[EpisodeRecord, EpisodeTrace]:
    """Like `run_episode`, also returning the step-by-step trace for rendering."""
    world = episode_world(scenario_name, seed, params, pedestrians)
    trace = EpisodeTrace.start(world)
    return run_world(world, planner, interaction, trace, beep), trace


# ----- many episodes, optionally in worker processes or on a Ray cluster -----


def _setup(scenario: str, params: SimParams, make_planner, interaction, beep, peds) -> dict:
    return dict(
        scenario=scenario,
        params=params,
        planner=make_planner(),
        inter=interaction,
        beep=beep,
        peds=peds,
    )


def _run_seed(w: dict, seed: int) -> EpisodeRecord:
    args = (w["scenario"], seed, w["params"], w["planner"], w["inter"], w["beep"], w["peds"])
    return run_episode(*args)


def evaluate(
    scenario_name: str,
    episodes: int,
    base_seed: int,
    params: SimParams,
    make_planner: Callable[[], Planner],
    interaction: Interaction | str,
    workers: int | Workers = 1,
    beep: BeepSettings | None = None,
    pedestrians: str = "sim",
) -> Iterator[EpisodeRecord]:
    """Records of episodes `base_seed + i`, i < `episodes`, in order. `make_planner` builds one
    planner per worker (it must be picklable for more than one worker)."""
    if isinstance(interaction, str):
        interaction = parse_interaction(interaction)
    seeds = range(base_seed, base_seed + episodes)
    init = (scenario_name, params, make_planner, interaction, beep or BeepSettings(), pedestrians)
    yield from map_ordered(workers, _setup, init, _run_seed, seeds)


def results_json(records: list[EpisodeRecord], config: dict) -> dict:
    """The `sli-eval --json` document: aggregate, one record per episode, and the set-up."""
    return {
        "aggregate": aggregate(records),
        "episodes": [{"index": i, **r.to_json()} for i, r in enumerate(records)],
        "config": config,
    }


def write_json(path: str | os.PathLike, document: dict) -> None:
    """Write `document` as JSON through a temporary file, so a failure leaves no partial file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        raise ValueError(f"cannot write {path}: {exc.strerror}") from None
    finally:
        tmp.unlink(missing_ok=True)
