"""The networks of one PPO rollout step exported as one ONNX graph (a `RolloutGraph`): the
planner's sampled action, the command the robot executes, its log-probability, the
critic's value and the SLI's P(beep).

At the batch sizes of a rollout group, onnxruntime on one thread runs these networks in less
than half of torch's time (benchmarks/train.py prints both). The exporter takes seconds, so a
PPO run exports once (`RolloutGraphs`) and, after every update, writes the current weights into
the graph's initializers. The export keeps them named as the torch parameters because its graph
optimiser is off: that optimiser folds some weights into constants (exp(log_std)) and merges
equal ones (a critic started from the planner's weights), which a later update would then miss.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import onnx
import torch
from onnx import numpy_helper
from torch import Tensor, nn

from sli.export.onnx_export import export_graph
from sli.train.rollout import INPUTS, OUTPUTS, RolloutGraph

_HALF_LOG_TWO_PI = 0.5 * math.log(2.0 * math.pi)


class RolloutStep(nn.Module):
    """One step for a batch: inputs as `INPUTS` (noise [B, 2] standard normal), outputs as
    `OUTPUTS`. The action is `mean + std · noise`, what `Normal(mean, std).sample()` draws from
    that noise, and its log-probability is `Normal.log_prob`'s formula; the command is the action
    clamped to the planner's bounds, and the SLI judges that command."""

    def __init__(self, planner: nn.Module, critic: nn.Module, interaction: nn.Module) -> None:
        super().__init__()
        self.planner, self.critic, self.interaction = planner, critic, interaction

    def forward(
        self, sensor: Tensor, ped: Tensor, goal: Tensor, time_left: Tensor, noise: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        planner = self.planner
        mean = planner.action_mean(sensor, ped, goal)
        log_std = planner.log_std.expand_as(mean)
        std = log_std.exp()
        action = noise * std + mean
        logp = (-((action - mean) ** 2) / (2.0 * std * std) - log_std - _HALF_LOG_TWO_PI).sum(-1)
        command = torch.max(torch.min(action, planner.action_high), planner.action_low)
        value = self.critic(sensor, ped, goal, time_left)
        beep = self.interaction.beep_probability(ped, command)[:, 0]
        return action, command, logp, value, beep


class RolloutGraphs:
    """The rollout graph of the networks' current weights: exported at construction, then
    refreshed by `current()` from the same modules after they have been trained."""

    def __init__(self, planner: nn.Module, critic: nn.Module, interaction: nn.Module) -> None:
        self.step = RolloutStep(planner, critic, interaction)
        self._proto = _export(self.step)
        tensors = self._tensors()
        for init in self._proto.graph.initializer:
            shape = tuple(init.dims)
            if init.name not in tensors or tensors[init.name].shape != shape:
                raise RuntimeError(f"rollout graph: initializer {init.name} {shape} is no weight")

    def current(self) -> RolloutGraph:
        tensors = self._tensors()
        for init in self._proto.graph.initializer:
            init.CopyFrom(numpy_helper.from_array(tensors[init.name], init.name))
        model = self._proto.SerializeToString()
        return RolloutGraph(model, hashlib.blake2b(model, digest_size=16).hexdigest())

    def _tensors(self) -> dict[str, np.ndarray]:
        named = {**dict(self.step.named_parameters()), **dict(self.step.named_buffers())}
        return {k: v.detach().cpu().numpy() for k, v in named.items()}


def _export(step: RolloutStep) -> onnx.ModelProto:
    spec = step.planner.spec
    batch = 2  # symbolic below; 1 would be specialised away
    example = (
        torch.zeros(batch, *spec.sensor_shape[1:]),
        torch.zeros(batch, *spec.ped_shape[1:]),
        torch.zeros(batch, spec.goal_dim),
        torch.zeros(batch),
        torch.zeros(batch, 2),
    )
    return export_graph(step, example, INPUTS, OUTPUTS, dynamic_batch=True, optimize=False)
