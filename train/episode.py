"""One simulator episode, a control step at a time: the world, the robot's beep decision, the
episode's counts. Every control-step loop in the simulator steps through it: `sli-eval`
(`sli.train.evaluate`), PPO's environments, data collection and the oracle's rollouts.

Whether the robot beeps is decided as on the robot: the runtime's `BeepArbiter` (threshold with
hysteresis for `sli`, the FD/FDV rules of `sli.runtime.interaction` on the world's tracks, a
minimum interval between beep starts) on the world's clock, and each beep start sounds for
`duration_s`, as the simulated robot of `sli-runtime --robot sim` plays it. A control step counts
as beeping when the robot sounds at its start, which is when the pedestrians decide how to move.
Data collection and the oracle decide some beeps themselves (a label, a counterfactual); such a
beep sounds for that one control step.

This module must not import torch: the expert path of `sli-eval` runs without it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sli.runtime.arbiter import BeepArbiter
from sli.runtime.interaction import Interaction, parse_interaction
from sli.sim.metrics import EpisodeMeter, EpisodeRecord
from sli.sim.world import World
from sli.spec import BEEP_DURATION_S, BEEP_HYSTERESIS, BEEP_INTERVAL_S, BEEP_THRESHOLD

MAX_BEEP_DURATION_S = 10.0  # a longer sound is a siren, not a beep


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
    """Data collection's per-step rule, without the arbiter: whether the robot beeps during
    this step."""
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


class Episode:
    """`world` stepped by control steps, the robot beeping as `interaction` and `beep` say."""

    def __init__(
        self,
        world: World,
        interaction: Interaction | str = "none",
        beep: BeepSettings | None = None,
    ):
        if isinstance(interaction, str):
            interaction = parse_interaction(interaction)
        self.world = world
        self.beeper = SimBeeper(interaction, beep)
        self.meter = EpisodeMeter(world)  # steps, beeping steps, distance driven

    def step(
        self, v: float, omega: float, beep_prob: float | None = None, *, beep: bool | None = None
    ) -> bool:
        """One control step under the command (v, ω); True when the robot sounded during it.
        The robot's beep decision gets `beep_prob` (None: the planner has no beep head);
        `beep` True or False overrides it and beeps (or not) for this step only."""
        w = self.world
        if beep is None:
            beeping = self.beeper.step(w, beep_prob)
        else:
            if beep:
                w.start_beep(w.params.control_period)
            beeping = w.beeping
        w.step(v, omega)
        self.meter.after_step(w, beeping)
        return beeping

    @property
    def done(self) -> bool:
        return self.world.done

    def record(self) -> EpisodeRecord:
        """The finished episode's record (ValueError while it runs)."""
        return self.meter.record(self.world)
