"""The planning network of the paper: maps + relative goal -> Gaussian policy over (v, ω), value.

Trunk (DESIGN.md, "Networks"): concat(sensor_map, ped_map) -> three Conv3x3/ReLU/MaxPool2 blocks
(48 -> 6) -> FC -> concat goal -> FC -> FC. The mean head squashes into the spec's action
bounds with a sigmoid, so every mean the network can produce is a valid command; the log-std is
one state-independent parameter per action dimension, as usual for continuous PPO.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.distributions import Normal

from sli.models.blocks import conv_stack, conv_stack_output_size
from sli.models.configs import DictConfig
from sli.spec import SPEC_V1, ObsSpec

ACTION_DIM = 2  # (v, ω)
SENSOR_CHANNELS = 1
PED_CHANNELS = 3


@dataclass(frozen=True)
class PlanningConfig(DictConfig):
    """Widths of the planner. `fc_widths` are: after the convs, after concat(goal), last."""

    conv_channels: tuple[int, int, int] = (64, 128, 256)
    fc_widths: tuple[int, int, int] = (512, 512, 512)
    log_std_init: float = -0.5

    def __post_init__(self) -> None:
        if len(self.conv_channels) != 3 or len(self.fc_widths) != 3:
            raise ValueError("conv_channels and fc_widths must have three entries each")
        if min(*self.conv_channels, *self.fc_widths) < 1:
            raise ValueError("all widths must be positive")

    @classmethod
    def paper(cls) -> PlanningConfig:
        return cls()

    @classmethod
    def compact(cls) -> PlanningConfig:
        return cls(conv_channels=(16, 32, 32), fc_widths=(128, 128, 128))


class PlanningNet(nn.Module):
    """The planner. All methods take batched tensors: sensor_map [B,1,H,W], ped_map [B,3,H,W],
    goal [B,goal_dim]; actions are in physical units (m/s, rad/s)."""

    def __init__(self, config: PlanningConfig | None = None, spec: ObsSpec = SPEC_V1) -> None:
        super().__init__()
        self.config = config or PlanningConfig.paper()
        self.spec = spec
        cfg = self.config
        self.convs = conv_stack(SENSOR_CHANNELS + PED_CHANNELS, cfg.conv_channels)
        flat = conv_stack_output_size(spec.map_size, cfg.conv_channels)
        w1, w2, w3 = cfg.fc_widths
        self.fc1 = nn.Linear(flat, w1)
        self.fc2 = nn.Linear(w1 + spec.goal_dim, w2)
        self.fc3 = nn.Linear(w2, w3)
        self.mean_head = nn.Linear(w3, ACTION_DIM)
        self.value_head = nn.Linear(w3, 1)
        self.log_std = nn.Parameter(torch.full((ACTION_DIM,), cfg.log_std_init))
        # Buffers so the bounds travel with the module (and into the exported graph as constants).
        self.register_buffer("action_low", torch.tensor([spec.v_min, spec.w_min]), persistent=False)
        self.register_buffer(
            "action_high", torch.tensor([spec.v_max, spec.w_max]), persistent=False
        )

    def features(self, sensor_map: Tensor, ped_map: Tensor, goal: Tensor) -> Tensor:
        """The shared trunk: [B, fc_widths[2]]."""
        x = self.convs(torch.cat((sensor_map, ped_map), dim=1)).flatten(1)
        x = torch.relu(self.fc1(x))
        x = torch.relu(self.fc2(torch.cat((x, goal), dim=1)))
        return self.fc3(x)

    def _mean_from(self, h: Tensor) -> Tensor:
        low, high = self.action_low, self.action_high
        return low + (high - low) * torch.sigmoid(self.mean_head(h))

    def action_mean(self, sensor_map: Tensor, ped_map: Tensor, goal: Tensor) -> Tensor:
        """The deterministic action [B, 2], within the action bounds (what the robot executes)."""
        return self._mean_from(self.features(sensor_map, ped_map, goal))

    def forward(self, sensor_map: Tensor, ped_map: Tensor, goal: Tensor) -> tuple[Tensor, Tensor]:
        """(mean [B, 2], value [B])."""
        h = self.features(sensor_map, ped_map, goal)
        return self._mean_from(h), self.value_head(h).squeeze(-1)

    def distribution(
        self, sensor_map: Tensor, ped_map: Tensor, goal: Tensor
    ) -> tuple[Normal, Tensor]:
        """(diagonal Gaussian over actions, value [B]) for rollouts."""
        mean, value = self(sensor_map, ped_map, goal)
        return Normal(mean, self.log_std.exp().expand_as(mean)), value

    def evaluate_actions(
        self, sensor_map: Tensor, ped_map: Tensor, goal: Tensor, actions: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """(log_prob [B], entropy [B], value [B]) of given actions [B, 2], for the PPO loss."""
        dist, value = self.distribution(sensor_map, ped_map, goal)
        return dist.log_prob(actions).sum(-1), dist.entropy().sum(-1), value
