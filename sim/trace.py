"""What one episode looked like, step by step, for rendering (not needed for metrics)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sli.sim.geometry import Obstacles
from sli.sim.world import World


@dataclass
class EpisodeTrace:
    scenario: str
    seed: int
    control_period: float
    robot_radius: float
    ped_radius: float
    beep_radius: float
    obstacles: Obstacles
    goal: np.ndarray  # [3]
    robot: list[np.ndarray] = field(default_factory=list)  # per step: [x, y, yaw]
    beeps: list[bool] = field(default_factory=list)  # per step: beeping during the step
    ped_pos: list[np.ndarray] = field(default_factory=list)  # per step: [n, 2]
    ped_active: list[np.ndarray] = field(default_factory=list)  # per step: [n]
    ped_goal: list[np.ndarray] = field(default_factory=list)  # per step: [n, 2]
    outcome: str | None = None

    @classmethod
    def start(cls, world: World) -> EpisodeTrace:
        """A trace holding the world's initial state (a step with no beep)."""
        p = world.params
        trace = cls(
            scenario=world.scenario,
            seed=world.seed,
            control_period=p.control_period,
            robot_radius=p.robot_radius,
            ped_radius=p.ped_radius,
            beep_radius=p.beep_radius,
            obstacles=world.obstacles,
            goal=world.goal.copy(),
        )
        trace.record(world, beep=False)
        return trace

    def record(self, world: World, beep: bool) -> None:
        """Append the world's state after a step; `beep` says whether the robot beeped in it."""
        self.robot.append(world.robot[:3].copy())
        self.beeps.append(bool(beep))
        self.ped_pos.append(world.ped_pos.copy())
        self.ped_active.append(world.ped_active.copy())
        self.ped_goal.append(world.ped_goal.copy())
        self.outcome = world.outcome

    def __len__(self) -> int:
        return len(self.robot)
