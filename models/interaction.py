"""The interaction network (SLI): pedestrian map + the planner's next command -> P(beep).

Three Conv3x3/ReLU/MaxPool2 blocks on the 3-channel pedestrian map, flattened features
concatenated with (v, ω), one hidden FC layer and a 2-way output (index 0 = no beep,
1 = beep) whose softmax is the decision. The paper feeds the merged vector into "a
fully-connected layer" that outputs the two logits; a hidden layer in between lets the command
interact with the pedestrian features instead of only shifting the logits.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from sli.models.blocks import conv_stack, conv_stack_output_size
from sli.models.configs import DictConfig
from sli.models.planning import ACTION_DIM, PED_CHANNELS
from sli.runtime.spec import SPEC_V1, ObsSpec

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
        self.convs = conv_stack(PED_CHANNELS, cfg.conv_channels)
        flat = conv_stack_output_size(spec.map_size, cfg.conv_channels)
        self.fc = nn.Linear(flat + ACTION_DIM, cfg.fc_width)
        self.out = nn.Linear(cfg.fc_width, 2)

    def forward(self, ped_map: Tensor, action: Tensor) -> Tensor:
        """Logits [B, 2]; train with cross-entropy against 0 (no beep) / 1 (beep)."""
        x = self.convs(ped_map).flatten(1)
        x = torch.relu(self.fc(torch.cat((x, action), dim=1)))
        return self.out(x)

    def beep_probability(self, ped_map: Tensor, action: Tensor) -> Tensor:
        """P(beep) [B, 1]."""
        return torch.softmax(self(ped_map, action), dim=1)[:, BEEP_CLASS : BEEP_CLASS + 1]
