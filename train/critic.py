"""PPO's critic: what a state is worth, given how much of the episode is left.

An episode that runs out of control steps has failed, and its reward says so
(`RewardConfig.timeout`). The planner does not see the clock, but the value of a state does
depend on it: the same scene is worth an arrival early on and a timeout two steps before the
limit. So the critic gets the share of the episode's steps still left as one input more,
appended to the goal vector. It is a planner network of its own (trunk and value head), started
from the planner's weights with the new input's weights at zero, so it begins as the planner's
own value estimate of the state.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor, nn

from sli.models import PlanningConfig, PlanningNet
from sli.spec import SPEC_V1, ObsSpec


class TimedCritic(nn.Module):
    def __init__(self, config: PlanningConfig, spec: ObsSpec = SPEC_V1) -> None:
        super().__init__()
        self.net = PlanningNet(config, dataclasses.replace(spec, goal_dim=spec.goal_dim + 1))

    @classmethod
    def from_planner(cls, planner: PlanningNet) -> TimedCritic:
        critic = cls(planner.config, planner.spec)
        state = planner.state_dict()
        fc2 = state["fc2.weight"]
        state["fc2.weight"] = torch.cat((fc2, fc2.new_zeros(fc2.shape[0], 1)), dim=1)
        critic.net.load_state_dict(state)
        return critic

    def forward(self, sensor_map: Tensor, ped_map: Tensor, goal: Tensor, time_left: Tensor):
        """Value [B] of the states; `time_left` [B], the share of the episode's steps left."""
        inputs = torch.cat((goal, time_left[:, None]), dim=1)
        return self.net.value_head(self.net.features(sensor_map, ped_map, inputs)).squeeze(-1)
