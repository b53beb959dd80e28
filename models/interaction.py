"""The interaction network (SLI): pedestrian map + the planner's next command -> P(beep).

Three Conv3x3/ReLU/MaxPool2 blocks on the 3-channel pedestrian map plus a constant fourth
channel, each cell's distance from the robot; flattened features concatenated with (v, ω), one
hidden FC layer and a 2-way output (index 0 = no beep, 1 = beep) whose softmax is the decision.

The paper feeds the merged vector into "a fully-connected layer" that outputs the two logits; a
hidden layer in between lets the command interact with the pedestrian features instead of only
shifting the logits. The distance channel is ours: a beep moves only pedestrians within the beep
radius, and after three poolings the features locate a pedestrian only to 1 m cells, so the
first convolution is given each cell's distance to tell "within reach" from "just outside".
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from sli.models.blocks import conv_stack, conv_stack_output_size
from sli.models.configs import DictConfig
from sli.models.planning import ACTION_DIM, PED_CHANNELS
from sli.spec import SPEC_V1, ObsSpec

BEEP_CLASS = 1


@dataclass(frozen=True)
class InteractionConfig(DictConfig):
    conv_channels: tuple[int, int, int] = (32, 64, 64)
    fc_width: int = 256

    def __post_init__(self) -> None:
        if len(self.conv_channels) != 3:
            raise ValueError("conv_channels must have three entries")
        if min(*self.conv_channels, self.fc_width) < 1:
            raise ValueError("all widths must be positive")

    @classmethod
    def paper(cls) -> InteractionConfig:
        return cls()

    @classmethod
    def compact(cls) -> InteractionConfig:
        return cls(conv_channels=(8, 16, 16), fc_width=64)


class InteractionNet(nn.Module):
    """Batched: ped_map [B,3,H,W], action [B,2] (v, ω in physical units)."""

    def __init__(self, config: InteractionConfig | None = None, spec: ObsSpec = SPEC_V1) -> None:
        super().__init__()
        self.config = config or InteractionConfig.paper()
        self.spec = spec
        cfg = self.config
        self.convs = conv_stack(PED_CHANNELS + 1, cfg.conv_channels)
        self.register_buffer("distance", _distance_channel(spec), persistent=False)
        flat = conv_stack_output_size(spec.map_size, cfg.conv_channels)
        self.fc = nn.Linear(flat + ACTION_DIM, cfg.fc_width)
        self.out = nn.Linear(cfg.fc_width, 2)

    def forward(self, ped_map: Tensor, action: Tensor) -> Tensor:
        """Logits [B, 2]; train with cross-entropy against 0 (no beep) / 1 (beep)."""
        distance = self.distance.expand(ped_map.shape[0], -1, -1, -1)
        x = self.convs(torch.cat((ped_map, distance), dim=1)).flatten(1)
        x = torch.relu(self.fc(torch.cat((x, action), dim=1)))
        return self.out(x)

    def beep_probability(self, ped_map: Tensor, action: Tensor) -> Tensor:
        """P(beep) [B, 1]."""
        return torch.softmax(self(ped_map, action), dim=1)[:, BEEP_CLASS : BEEP_CLASS + 1]


def _distance_channel(spec: ObsSpec) -> Tensor:
    """[1, 1, H, W]: each cell centre's distance from the robot, in units of the map's half
    extent (0 at the centre, 1 at the middle of an edge)."""
    offsets = (torch.arange(spec.map_size, dtype=torch.float32) + 0.5) * spec.resolution
    offsets = offsets - spec.half_extent
    distance = torch.hypot(offsets[:, None], offsets[None, :]) / spec.half_extent
    return distance[None, None]
