"""Run and evaluate episodes in the simulator: the engine of `sli-eval`, reusable for training.

A planner is any callable `(world) -> (v, ω, beep_prob | None)`: the privileged expert returns no
beep probability; a learned model returns its beep head's output. Each episode steps through
`sli.train.episode.Episode`, which decides the beeps as the robot does. The world's tracks, which
the planner and the beep rules see, are the simulated tracker's report or (`pedestrians="laser"`)
those of the laser people tracker on the robot's simulated scans.

Episode i of an evaluation uses seed `base_seed + i`, and each episode depends on its seed only,
so results do not depend on the number of worker processes.

This module must not import torch: the expert path of `sli-eval` runs without it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path

from sli.runtime.interaction import Interaction, parse_interaction
from sli.sim.expert import ExpertConfig, ExpertPlanner
from sli.sim.metrics import EpisodeRecord, aggregate
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.trace import EpisodeTrace
from sli.sim.world import World
from sli.train.episode import BeepSettings, Episode
from sli.train.processes import Workers, map_ordered

Planner = Callable[[World], tuple[float, float, float | None]]


class ExpertPolicy:
    """The expert as a planner callable (picklable, so worker processes can build one)."""

    def __init__(self, config: ExpertConfig | None = None):
        self.expert = ExpertPlanner(config)

    def __call__(self, world: World) -> tuple[float, float, None]:
        v, omega = self.expert.act(world)
        return v, omega, None


def run_world(
    world: World,
    planner: Planner,
    interaction: Interaction | str,
    trace: EpisodeTrace | None = None,
    beep: BeepSettings | None = None,
) -> EpisodeRecord:
    """Drive `world` with `planner` until its episode ends; optionally record a trace."""
    episode = Episode(world, interaction, beep)
    while not episode.done:
        v, omega, beep_prob = planner(world)
        beeping = episode.step(v, omega, beep_prob)
        if trace is not None:
            trace.record(world, beeping)
    return episode.record()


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
