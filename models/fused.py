"""The inference graph that `sli-export` writes: both networks, one call per tick.

Inputs and outputs follow spec v1 (sli.spec.INPUT_NAMES / OUTPUT_NAMES): the planner's
deterministic action feeds the interaction head, exactly as the runtime uses them.
"""

from __future__ import annotations

from torch import Tensor, nn

from sli.models.interaction import InteractionNet
from sli.models.planning import PlanningNet


class FusedPolicy(nn.Module):
    def __init__(self, planner: PlanningNet, interaction: InteractionNet) -> None:
        super().__init__()
        if planner.spec != interaction.spec:
            raise ValueError("planner and interaction networks were built for different specs")
        self.planner = planner
        self.interaction = interaction

    def forward(self, sensor_map: Tensor, ped_map: Tensor, goal: Tensor) -> tuple[Tensor, Tensor]:
        """(action [B, 2] in physical units, beep [B, 1] = P(beep))."""
        action = self.planner.action_mean(sensor_map, ped_map, goal)
        return action, self.interaction.beep_probability(ped_map, action)
