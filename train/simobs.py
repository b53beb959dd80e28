"""What the robot sees in the simulator: a `World` rendered through the runtime's observation
builder (`sli.runtime.observation`), so training, evaluation and the robot share one set of pixels.

The laser ranges are the robot's (`World.robot_scan()`, as `SimRobot` reports them): a beam
with no return within range is +inf, free space up to the range limit. The pedestrian tracks
and the goal come in the odometry frame, the robot's velocity from the base's measured (v, ω),
exactly the inputs the runtime loop gives the builder.

This module must not import torch: `sli-eval --model` uses it.
"""

from __future__ import annotations

import numpy as np

from sli.runtime.observation import Observation, ObservationBuilder
from sli.sim.world import World
from sli.spec import SPEC_V1, ObsSpec


class SimObserver:
    """Renders spec observations of simulated worlds (one builder, reused: call `copy()` on the
    returned observation to keep it past the next call)."""

    def __init__(self, spec: ObsSpec = SPEC_V1):
        self.builder = ObservationBuilder(spec)
        self.spec = spec

    def observe(self, world: World) -> Observation:
        p = world.params
        ranges = world.robot_scan()
        _, _, positions, velocities = world.tracks()
        return self.builder.build(
            ranges,
            world.laser_angles,
            (float(world.odom[0]), float(world.odom[1]), float(world.odom[2])),
            positions,
            velocities,
            tuple(float(g) for g in world.goal_in_odom),
            float(world.robot[3]),
            float(world.robot[4]),
            range_min=p.laser_range_min,
            range_max=p.laser_range_max,
        )


def encode_sensor_map(sensor_map: np.ndarray) -> np.ndarray:
    """Sensor map values (hundredths in the spec) as uint8, a lossless quarter of the memory."""
    return np.rint(sensor_map * 100.0).astype(np.uint8)


def decode_sensor_map(codes: np.ndarray) -> np.ndarray:
    return codes.astype(np.float32) / np.float32(100.0)
