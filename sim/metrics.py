"""Episode records and the paper's Table II aggregates.

Per episode: outcome (success, ped_collision, obs_collision, timeout; a collision is two bodies
overlapping at any fine step), time to the outcome, control steps, beeping steps, the closest
approach to a pedestrian (centre to centre) and the distance driven. Aggregates: the fraction of
episodes per outcome, Beep = beeping steps / all steps (over all episodes), and the mean time to
goal over the successful episodes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sli.sim.world import OBS_COLLISION, OUTCOMES, PED_COLLISION, SUCCESS, TIMEOUT, World

AGGREGATE_KEYS = (
    "episodes",
    "success",
    "ped_collision",
    "obs_collision",
    "timeout",
    "beep",
    "mean_time",
)


@dataclass(frozen=True)
class EpisodeRecord:
    scenario: str
    seed: int
    outcome: str
    time: float  # s from the start to the outcome
    steps: int  # control steps taken
    beep_steps: int  # control steps during which the robot beeped
    min_ped_distance: float | None  # m, centre to centre; None without pedestrians
    path_length: float  # m driven by the robot

    def to_json(self) -> dict:
        return asdict(self)


class EpisodeMeter:
    """Counts what a world's outcome does not hold: steps, beeping steps, distance driven."""

    def __init__(self, world: World):
        self.steps = 0
        self.beep_steps = 0
        self.path_length = 0.0
        self._last_xy = world.robot[:2].copy()

    def after_step(self, world: World, beeped: bool) -> None:
        self.steps += 1
        self.beep_steps += int(beeped)
        xy = world.robot[:2]
        self.path_length += float(np.linalg.norm(xy - self._last_xy))
        self._last_xy = xy.copy()

    def record(self, world: World) -> EpisodeRecord:
        """The record of the finished episode of `world`."""
        if world.outcome is None:
            raise ValueError("the episode has not finished")
        has_peds = len(world.ped_ids) > 0 and math.isfinite(world.min_ped_distance)
        return EpisodeRecord(
            scenario=world.scenario,
            seed=world.seed,
            outcome=world.outcome,
            time=round(world.outcome_time, 9),
            steps=self.steps,
            beep_steps=self.beep_steps,
            min_ped_distance=world.min_ped_distance if has_peds else None,
            path_length=self.path_length,
        )


def aggregate(records: list[EpisodeRecord]) -> dict:
    """Table II figures over `records`: rates are fractions in [0, 1]; mean_time is in seconds
    over the successful episodes (None when none succeeded)."""
    n = len(records)
    if n == 0:
        raise ValueError("no episodes to aggregate")
    count = {k: sum(r.outcome == k for r in records) for k in OUTCOMES}
    steps = sum(r.steps for r in records)
    times = [r.time for r in records if r.outcome == SUCCESS]
    return {
        "episodes": n,
        "success": count[SUCCESS] / n,
        "ped_collision": count[PED_COLLISION] / n,
        "obs_collision": count[OBS_COLLISION] / n,
        "timeout": count[TIMEOUT] / n,
        "beep": sum(r.beep_steps for r in records) / steps if steps else 0.0,
        "mean_time": math.fsum(times) / len(times) if times else None,
    }


def format_table(rows: list[tuple[str, str, str, dict]]) -> str:
    """Table II style text: one row per (scenario, planner, method label, aggregate)."""
    head = ("Scenario", "Planner", "Method", "Episodes", "Success", "PedColl", "ObsColl")
    head += ("Timeout", "Beep", "MeanTime")
    lines = [head]
    for scenario, planner, method, agg in rows:
        mean = "-" if agg["mean_time"] is None else f"{agg['mean_time']:.2f}s"
        beep = f"{agg['beep']:.3f}"
        lines.append(
            (
                scenario,
                planner,
                method,
                str(agg["episodes"]),
                *(f"{agg[k]:.3f}" for k in ("success", "ped_collision", "obs_collision")),
                f"{agg['timeout']:.3f}",
                beep,
                mean,
            )
        )
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    out = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in lines]
    out.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in out)
