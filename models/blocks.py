"""Building blocks shared by both networks."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


def conv_stack(in_channels: int, channels: Sequence[int]) -> nn.Sequential:
    """Conv3x3 (same padding) -> ReLU -> MaxPool2, once per entry of `channels`, computed as
    Conv3x3 -> MaxPool2 -> ReLU: the same numbers (ReLU is monotonic, so it commutes with a
    maximum), with the ReLU on a quarter of the values.

    The weights are channels-last: oneDNN runs these few-channel convolutions faster in that
    layout on CPU, forward and backward (docs/experiments.md). The exported graph is the same.
    """
    layers: list[nn.Module] = []
    for out in channels:
        layers += [nn.Conv2d(in_channels, out, 3, padding=1), nn.MaxPool2d(2), nn.ReLU()]
        in_channels = out
    return nn.Sequential(*layers).to(memory_format=torch.channels_last)


def conv_stack_output_size(map_size: int, channels: Sequence[int]) -> int:
    """Flattened size after `conv_stack` on a map_size x map_size input."""
    side = map_size
    for _ in channels:
        if side < 2:
            raise ValueError(f"map of {map_size} cells is too small for {len(channels)} poolings")
        side //= 2
    return channels[-1] * side * side
