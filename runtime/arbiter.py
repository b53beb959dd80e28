"""When the robot beeps: the model's beep probability (SLI) or a paper baseline rule (FD, FDV),
turned into rate-limited beep starts.

SLI: the model's request switches on when the probability reaches `threshold` and off when it
falls below `threshold − hysteresis`, so a probability hovering at the threshold does not
chatter; the beep state is that request while a pedestrian is within SLI's reach
(`sli.runtime.interaction`).
Rules: the state is the rule's decision. In either mode a beep starts when the state is on and
the previous beep started at least `min_interval_s` ago: a sustained "beep" request repeats at
that interval, and no two beeps are ever closer.

The defaults are the contract's (`sli.spec.beep`): the interval is shorter than one beep, so a
sustained request beeps without gaps at any loop rate, as the policy was trained (it decides
every control step whether the robot beeps during that step; docs/experiments.md).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from sli.options.numbers import real
from sli.runtime.interaction import Interaction, parse_interaction
from sli.spec import BEEP_HYSTERESIS, BEEP_INTERVAL_S, BEEP_THRESHOLD

SLI = parse_interaction("sli")
MAX_INTERVAL_S = 60.0  # a robot that may beep less than once a minute does not warn anybody


def add_beep_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """--beep-threshold, --beep-hysteresis and --beep-interval: the arbiter's settings, the same
    options on the robot (`sli-runtime`) and in the simulator's evaluation (`sli-eval`)."""
    parser.add_argument(
        "--beep-threshold",
        type=real(0, 1),
        default=BEEP_THRESHOLD,
        help="beep probability at which a beep is requested (default %(default)s)",
    )
    parser.add_argument(
        "--beep-hysteresis",
        type=real(0, 1),
        default=BEEP_HYSTERESIS,
        help="the request ends this far below the threshold (default %(default)s)",
    )
    parser.add_argument(
        "--beep-interval",
        type=real(0, MAX_INTERVAL_S, unit="s"),
        default=BEEP_INTERVAL_S,
        metavar="S",
        help="least time between beep starts (default %(default)s s)",
    )


class BeepArbiter:
    def __init__(
        self,
        threshold: float = BEEP_THRESHOLD,
        hysteresis: float = BEEP_HYSTERESIS,
        min_interval_s: float = BEEP_INTERVAL_S,
        interaction: Interaction = SLI,
    ) -> None:
        if not 0.0 <= threshold <= 1.0:  # also refuses nan: a probability never crosses it
            raise ValueError(f"threshold must be a probability in [0, 1], got {threshold:g}")
        if not 0.0 <= hysteresis <= threshold:
            raise ValueError("hysteresis must be between 0 and the threshold")
        if not 0.0 <= min_interval_s <= MAX_INTERVAL_S:  # also refuses nan and inf
            raise ValueError(f"min_interval_s must be in [0, {MAX_INTERVAL_S:g}] s")
        self.threshold = threshold
        self.hysteresis = hysteresis
        self.min_interval_ns = round(min_interval_s * 1e9)
        self.interaction = interaction
        self.active = False  # the beep state (what the robot wants), not the sound itself
        self._wants = False  # SLI: the probability's hysteresis state, before the reach rule
        self.beeps = 0
        self._last_beep_ns: int | None = None

    def update(
        self,
        now_ns: int,
        beep_prob: float = 0.0,
        rel_pos: np.ndarray | None = None,
        vel: np.ndarray | None = None,
    ) -> bool:
        """True when a beep should start now. SLI reads `beep_prob` (a non-finite probability
        counts as 0) and the pedestrians' positions relative to the robot (`rel_pos`, [n, 2];
        none given: nobody within reach); the rules read those positions and the pedestrians'
        velocities (`vel`, [n, 2]), in any one frame."""
        rel = np.zeros((0, 2)) if rel_pos is None else np.asarray(rel_pos).reshape(-1, 2)
        if self.interaction.kind == "sli":
            p = beep_prob if math.isfinite(beep_prob) else 0.0
            if p >= self.threshold:
                self._wants = True
            elif p < self.threshold - self.hysteresis:
                self._wants = False
            self.active = self._wants and self.interaction.sli_may_beep(rel)
        else:
            vel = np.zeros_like(rel) if vel is None else np.asarray(vel).reshape(-1, 2)
            self.active = self.interaction.rule_beep(rel, vel)
        if not self.active:
            return False
        if self._last_beep_ns is not None and now_ns - self._last_beep_ns < self.min_interval_ns:
            return False
        self._last_beep_ns = now_ns
        self.beeps += 1
        return True
