"""The planner by imitation: behaviour cloning from the privileged expert, then DAgger.

Behaviour cloning regresses the planner's deterministic action (the mean head) onto the expert's
command, in units of each action's range (so v and ω weigh alike), with the mirror
augmentation. DAgger then drives episodes with the learned planner (the expert drives a step
with probability beta), labels every visited state with the expert's command, adds them to the
data set and trains again, so the planner learns to recover from its own mistakes.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from sli.models import InteractionConfig, InteractionNet, PlanningConfig, PlanningNet
from sli.sim.world import World
from sli.train.arrays import Columns, length
from sli.train.batches import (
    decode_sensor,
    minibatches,
    mirror_action,
    mirror_goal,
    mirror_half,
    mirror_maps,
    to_tensors,
)

PLANNER_KEYS = ("sensor_map", "ped_map", "goal", "action")


@dataclass(frozen=True)
class BCConfig:
    epochs: int = 6
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0


def planner_inputs(
    t: dict[str, Tensor], index: np.ndarray, mirror: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """(sensor_map, ped_map, goal, action) float32 batches, rows in `mirror` mirrored."""
    idx = torch.from_numpy(index)
    sensor = decode_sensor(t["sensor_map"][idx])
    ped = t["ped_map"][idx].to(torch.float32)
    goal = t["goal"][idx].clone()
    action = t["action"][idx].clone()
    if mirror.any():
        sensor[mirror] = mirror_maps(sensor[mirror], None)
        ped[mirror] = mirror_maps(ped[mirror], 2)
        goal[mirror] = mirror_goal(goal[mirror])
        action[mirror] = mirror_action(action[mirror])
    return sensor, ped, goal, action


def bc_loss(planner: PlanningNet, sensor, ped, goal, action) -> Tensor:
    return imitation_error(planner, planner.action_mean(sensor, ped, goal), action)


def imitation_error(planner: PlanningNet, mean: Tensor, target: Tensor) -> Tensor:
    """Squared error of the planner's `mean` actions against `target` [B, 2], each action in
    units of its range (so v and ω weigh alike), summed over the two and averaged over the
    batch."""
    scale = planner.action_high - planner.action_low
    return (((mean - target) / scale) ** 2).sum(-1).mean()


def train_bc(
    planner: PlanningNet,
    data: Columns,
    config: BCConfig,
    seed: int,
    log: Callable[[str], None] = lambda s: None,
) -> list[float]:
    """Train `planner` in place on `data`; returns the mean loss of every epoch."""
    t = to_tensors(data, PLANNER_KEYS)
    n = length(data)
    rng = np.random.default_rng(seed)
    optimiser = torch.optim.Adam(
        planner.parameters(), lr=config.lr, weight_decay=config.weight_decay
    )
    planner.train()
    losses = []
    for epoch in range(config.epochs):
        start, total, count = time.monotonic(), 0.0, 0
        for index in minibatches(n, config.batch_size, rng):
            batch = planner_inputs(t, index, mirror_half(len(index), rng))
            loss = bc_loss(planner, *batch)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(index)
            count += len(index)
        losses.append(total / count)
        rate = count / (time.monotonic() - start)
        log(f"bc epoch {epoch + 1}/{config.epochs} loss {losses[-1]:.5f} ({rate:.0f} samples/s)")
    planner.eval()
    return losses


# ----- the learned planner as a driver in collection worker processes -----


class PlannerDriver:
    """Picklable factory: builds the planner (and, when given, the SLI beside it) from their
    weights inside a worker process. The built driver returns (v, ω, P(beep) or None)."""

    def __init__(self, planner: PlanningNet, interaction: InteractionNet | None = None):
        self.planner = _state_bytes(planner), planner.config.to_dict()
        self.interaction = None
        if interaction is not None:
            self.interaction = _state_bytes(interaction), interaction.config.to_dict()

    def __call__(self) -> Callable[[World, tuple], tuple[float, float, float | None]]:
        torch.set_num_threads(1)
        planner = _net(PlanningNet(PlanningConfig.from_dict(self.planner[1])), self.planner[0])
        sli = None
        if self.interaction is not None:
            config = InteractionConfig.from_dict(self.interaction[1])
            sli = _net(InteractionNet(config), self.interaction[0])

        @torch.no_grad()
        def drive(world: World, obs: tuple) -> tuple[float, float, float | None]:
            sensor, ped, goal = (torch.from_numpy(a) for a in obs)
            a = planner.action_mean(sensor, ped, goal)
            p = None if sli is None else float(sli.beep_probability(ped, a)[0, 0])
            return float(a[0, 0]), float(a[0, 1]), p

        return drive


def _state_bytes(net: torch.nn.Module) -> bytes:
    buffer = io.BytesIO()
    torch.save(net.state_dict(), buffer)
    return buffer.getvalue()


def _net(net: torch.nn.Module, weights: bytes):
    net.load_state_dict(torch.load(io.BytesIO(weights), weights_only=True))
    return net.eval()
