"""Rule-based interaction policies of the paper (Eq. 1 and Eq. 2) and the `--interaction` parser.

The rules see pedestrians relative to the robot: `rel_pos` = pedestrian − robot position and
`vel` = pedestrian velocity, both in one common frame (rotation does not change the rules).
The learned SLI policy is the `beep` output of the ONNX model; these rules are its baselines.

`sli` is the model's decision alone. `sli:D` adds a hand rule on top of it: the model's beep
counts only while a tracked pedestrian is within D of the robot (the tracks that the pedestrian
map is drawn from give that distance exactly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SLI_REACH = math.inf  # m: plain `sli` has no distance rule on top of the model


def fd_beep(rel_pos: np.ndarray, distance: float) -> bool:
    """FD(d), Eq. 1: beep when the nearest pedestrian is closer than `distance`
    (centre to centre)."""
    if len(rel_pos) == 0:
        return False
    return bool(np.min(np.hypot(rel_pos[:, 0], rel_pos[:, 1])) < distance)


def fdv_beep(rel_pos: np.ndarray, vel: np.ndarray, distance: float, speed: float) -> bool:
    """FDV(d, v), Eq. 2 read as DESIGN.md does: beep when some pedestrian is closer than `distance`,
    faster than `speed`, and moving towards the robot, i.e. (robot − ped) · v_ped > 0."""
    if len(rel_pos) == 0:
        return False
    near = np.hypot(rel_pos[:, 0], rel_pos[:, 1]) < distance
    fast = np.hypot(vel[:, 0], vel[:, 1]) > speed
    towards = np.einsum("ij,ij->i", -rel_pos, vel) > 0.0
    return bool(np.any(near & fast & towards))


@dataclass(frozen=True)
class Interaction:
    """A parsed `--interaction` value: kind is "none", "sli", "fd" or "fdv". `distance` is
    FD's and FDV's d, and SLI's reach."""

    kind: str
    distance: float = 0.0
    speed: float = 0.0

    def rule_beep(self, rel_pos: np.ndarray, vel: np.ndarray) -> bool:
        """The rule's decision for "fd"/"fdv"; False for "none". "sli" is decided by the model."""
        if self.kind == "fd":
            return fd_beep(rel_pos, self.distance)
        if self.kind == "fdv":
            return fdv_beep(rel_pos, vel, self.distance, self.speed)
        if self.kind == "none":
            return False
        raise ValueError("the sli interaction is decided by the model, not by a rule")

    def sli_may_beep(self, rel_pos: np.ndarray) -> bool:
        """Whether the model's beep can count: always without a reach, else while a
        pedestrian is within it."""
        return math.isinf(self.distance) or fd_beep(rel_pos, self.distance)

    def label(self) -> str:
        """The paper's name for this method (Table II)."""
        if self.kind == "fd":
            return f"FD({self.distance:g})"
        if self.kind == "fdv":
            return f"FDV({self.distance:g}, {self.speed:g})"
        if self.kind == "sli" and self.distance != SLI_REACH:
            return f"SLI(reach {self.distance:g})"
        return {"none": "Base", "sli": "SLI"}[self.kind]


def parse_interaction(text: str) -> Interaction:
    """Parse `none`, `sli`, `sli:D`, `fd:D` or `fdv:D,V`; raise ValueError with a one-line
    reason."""
    name, _, args = text.strip().partition(":")
    name = name.lower()
    if name == "none":
        if args:
            raise ValueError(f"interaction 'none' takes no parameters: {text!r}")
        return Interaction("none")
    if name == "sli" and not args:
        return Interaction("sli", distance=SLI_REACH)
    try:
        values = [float(a) for a in args.split(",")] if args else []
    except ValueError:
        raise ValueError(f"interaction parameters must be numbers: {text!r}") from None
    if not all(np.isfinite(values)) or any(x < 0 for x in values):
        raise ValueError(f"interaction parameters must be finite and non-negative: {text!r}")
    if name in ("fd", "sli") and len(values) == 1:
        return Interaction(name, distance=values[0])
    if name == "fdv" and len(values) == 2:
        return Interaction("fdv", distance=values[0], speed=values[1])
    raise ValueError(f"unknown interaction {text!r}: expected none, sli, sli:D, fd:D or fdv:D,V")
