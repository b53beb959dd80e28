"""The oracle beep labeller: does beeping now change what happens next?

The paper labels situations by hand; this labeller decides by counterfactual rollouts in the
simulator instead. From one world state and the planner's next command (v, ω):

- rollout A beeps for the whole horizon, rollout B does not beep at all;
- both first execute (v, ω), then let the rollout planner drive for the rest of the
  `horizon_steps`. Both copies start from the same snapshot (same random generators), so the
  beep is the only difference between them.

A keeps beeping because a pedestrian who does not see the robot resumes their course the moment
the beep stops: a shorter beep only postpones the collision within the horizon, both rollouts
collide, and a state where beeping is what saves the robot is labelled "no beep"
(docs/experiments.md has what each choice gave in the loop).

Label "beep" when the beep prevents a collision or a freeze:

- collision: B collides with a pedestrian within the horizon and A does not; or
- freeze: neither collides, B gains less than `freeze_progress` m towards the goal over the
  horizon (the robot is blocked or held back: two thirds of what v_max would cover), and A
  gains at least `freeze_gain` m more than B (the beep clears the way).

Otherwise "no beep" (a beep that changes nothing, or that cannot save the situation, is noise to
people). A state where no pedestrian is within `beep_radius` is labelled "no beep" without
rollouts. The robot decides each control step whether it beeps during that step, and the
pedestrians re-plan at the step's start, pushed away only if they are within `beep_radius`
then: a beep decided now moves nobody. Rollout A's beep stands for the beeps of the steps that
follow, each of which gets its own label when somebody is in range.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from sli.sim.expert import ExpertConfig, ExpertPlanner
from sli.sim.world import PED_COLLISION, SUCCESS, World
from sli.train.episode import Episode

NO_BEEP, BEEP = 0, 1
# Why a label was given (stored with each sample, reported as class balance by reason).
REASON_FAR = "far"  # nobody within the beep radius: rollouts skipped
REASON_NO_EFFECT = "no_effect"  # the beep changed nothing that matters
REASON_COLLISION = "prevents_collision"
REASON_FREEZE = "prevents_freeze"
REASONS = (REASON_FAR, REASON_NO_EFFECT, REASON_COLLISION, REASON_FREEZE)

Driver = Callable[[World], tuple[float, float]]


@dataclass(frozen=True)
class OracleConfig:
    horizon_steps: int = 25  # control steps looked ahead (2.5 s at 10 Hz)
    freeze_progress: float = 1.0  # m towards the goal over the horizon below which B is held up
    freeze_gain: float = 0.1  # m of extra progress the beep must buy to count as unfreezing
    # The rollouts' planner: the privileged expert on a coarser command grid (cheaper per step).
    rollout_v_samples: int = 4
    rollout_w_samples: int = 7
    # None: rollout B never beeps (does a beep help at all?). k: B stays quiet for k steps and
    # then beeps like A (does the beep have to start now, or can it wait k steps?).
    wait_steps: int | None = None

    def __post_init__(self) -> None:
        if self.wait_steps is not None and not 0 < self.wait_steps < self.horizon_steps:
            raise ValueError(f"wait_steps must be in 1..{self.horizon_steps - 1} or None")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Rollout:
    collided: bool
    progress: float  # m the robot got closer to its goal


@dataclass(frozen=True)
class OracleLabel:
    label: int  # NO_BEEP or BEEP
    reason: str
    with_beep: Rollout | None
    without_beep: Rollout | None


class OracleLabeller:
    def __init__(self, config: OracleConfig | None = None, driver: Driver | None = None):
        self.config = config or OracleConfig()
        c = self.config
        expert = ExpertPlanner(
            ExpertConfig(v_samples=c.rollout_v_samples, w_samples=c.rollout_w_samples)
        )
        self.driver: Driver = driver or expert.act

    def label(self, world: World, command: tuple[float, float]) -> OracleLabel:
        """The label of `world`'s current state under the planner's next `command`; `world` is
        not changed."""
        act = world.ped_active
        if act.any():
            d = np.linalg.norm(world.ped_pos[act] - world.robot[:2], axis=1).min()
        else:
            d = math.inf
        if d >= world.params.beep_radius:  # as `ervo_push`: pushed only when strictly closer
            return OracleLabel(NO_BEEP, REASON_FAR, None, None)
        beep = self._rollout(world, command, quiet_steps=0)
        quiet = self._rollout(world, command, self.config.wait_steps)
        c = self.config
        if quiet.collided and not beep.collided:
            return OracleLabel(BEEP, REASON_COLLISION, beep, quiet)
        frozen = quiet.progress < c.freeze_progress
        unfrozen = beep.progress >= quiet.progress + c.freeze_gain
        if not (quiet.collided or beep.collided) and frozen and unfrozen:
            return OracleLabel(BEEP, REASON_FREEZE, beep, quiet)
        return OracleLabel(NO_BEEP, REASON_NO_EFFECT, beep, quiet)

    def _rollout(
        self, world: World, command: tuple[float, float], quiet_steps: int | None
    ) -> Rollout:
        """The horizon without a beep for `quiet_steps` steps (None: all), beeping after."""
        episode = Episode(world.copy())
        sim = episode.world
        start = _goal_distance(sim)
        collided = sim.outcome == PED_COLLISION
        for k in range(self.config.horizon_steps):
            if sim.done:
                break
            v, omega = command if k == 0 else self.driver(sim)
            episode.step(v, omega, beep=quiet_steps is not None and k >= quiet_steps)
        if sim.outcome == PED_COLLISION and world.outcome is None:
            collided = True
        end = 0.0 if sim.outcome == SUCCESS else _goal_distance(sim)
        return Rollout(collided, start - end)


def _goal_distance(world: World) -> float:
    return float(np.hypot(*(world.robot[:2] - world.goal[:2])))
