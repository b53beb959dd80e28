"""A learned model as a `sli-eval` planner: the robot's code path in the simulator.

The world is rendered by `SimObserver` (the runtime's observation builder) and the exported
ONNX model runs in the runtime's `Policy` (onnxruntime, one thread), so an evaluation measures
exactly what the robot would run. Torch is never imported here.
"""

from __future__ import annotations

from pathlib import Path

from sli.runtime.policy import DEFAULT_MODEL, Policy
from sli.sim.world import World
from sli.train.simobs import SimObserver


class ModelPlanner:
    """`(world) -> (v, ω, beep_prob)` from an ONNX model."""

    def __init__(self, path: str | Path = DEFAULT_MODEL):
        self.policy = Policy.load(path)
        self.observer = SimObserver(self.policy.spec)

    def __call__(self, world: World) -> tuple[float, float, float]:
        return self.policy.run(self.observer.observe(world))


class ModelPlannerFactory:
    """Picklable: each evaluation worker process loads its own session."""

    def __init__(self, path: str | Path = DEFAULT_MODEL):
        self.path = str(path)

    def __call__(self) -> ModelPlanner:
        return ModelPlanner(self.path)
