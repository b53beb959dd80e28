"""Torch views of the column stores, mini-batches, and the left-right mirror augmentation.

Mirroring the world about the robot's x axis is a symmetry of the task: map columns reverse,
lateral velocities, the goal's y and yaw, and every yaw rate change sign. Half of each training
batch is mirrored, which doubles the situations the networks see at no simulation cost.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch import Tensor

from sli.train.arrays import Columns


def decode_sensor(codes: Tensor) -> Tensor:
    """uint8 [B, H, W] hundredths -> float32 [B, 1, H, W] (as `simobs.decode_sensor_map`)."""
    return (codes.to(torch.float32) / 100.0).unsqueeze(1)


def mirror_maps(maps: Tensor, lateral_channel: int | None) -> Tensor:
    """Mirror [B, C, H, W] maps left-right; negate `lateral_channel` (the vy channel) if given."""
    out = maps.flip(-1)
    if lateral_channel is not None:
        out[:, lateral_channel] = -out[:, lateral_channel]
    return out


def mirror_goal(goal: Tensor) -> Tensor:
    """goal [B, 5] = (x, y, yaw, v, ω): negate y, yaw and ω."""
    return goal * goal.new_tensor([1.0, -1.0, -1.0, 1.0, -1.0])


def mirror_action(action: Tensor) -> Tensor:
    """(v, ω) [B, 2]: negate ω."""
    return action * action.new_tensor([1.0, -1.0])


def to_tensors(columns: Columns, keys: tuple[str, ...]) -> dict[str, Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(columns[k])) for k in keys}


def minibatches(n: int, batch_size: int, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Shuffled index batches covering 0..n-1 once (the last one may be smaller)."""
    order = rng.permutation(n)
    for start in range(0, n, batch_size):
        yield order[start : start + batch_size]


def mirror_half(n: int, rng: np.random.Generator) -> Tensor:
    """A bool mask [n] choosing the rows to mirror."""
    return torch.from_numpy(rng.random(n) < 0.5)
