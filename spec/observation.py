"""Observation spec v1: the contract between training, export and the runtime.

Every number that the sensor map, the pedestrian map, the goal vector and the action bounds
depend on lives here, so that training, `sli-export` metadata and the robot agree by
construction. See DESIGN.md, "Observation spec v1".
"""

from __future__ import annotations

from dataclasses import dataclass

from sli.spec.robot import ROBOT_RADIUS, V_MAX, V_MIN, W_MAX, W_MIN

OBS_SPEC_VERSION = "v1"


@dataclass(frozen=True)
class ObsSpec:
    version: str = OBS_SPEC_VERSION
    map_size: int = 48  # cells per side
    resolution: float = 0.125  # m per cell: 48 x 0.125 = 6 m
    free: float = 1.0
    occupied: float = 0.0
    unknown: float = 0.78
    footprint: float = 0.39
    robot_radius: float = ROBOT_RADIUS  # m
    pedestrian_radius: float = 0.3  # m, disk drawn in ped_map channel 0
    v_min: float = V_MIN
    v_max: float = V_MAX
    w_min: float = W_MIN
    w_max: float = W_MAX
    goal_dim: int = 5  # goal x, goal y (robot frame), goal yaw (relative), v, ω

    @property
    def half_extent(self) -> float:
        """Distance from the robot (map centre) to the map edge, m."""
        return self.map_size * self.resolution / 2.0

    @property
    def sensor_shape(self) -> tuple[int, int, int, int]:
        return (1, 1, self.map_size, self.map_size)

    @property
    def ped_shape(self) -> tuple[int, int, int, int]:
        return (1, 3, self.map_size, self.map_size)

    @property
    def goal_shape(self) -> tuple[int, int]:
        return (1, self.goal_dim)

    def to_metadata(self) -> dict[str, str]:
        """The ONNX `metadata_props` entries that describe this spec (all values strings)."""
        return {
            "sli.obs_spec": self.version,
            "sli.map_size": str(self.map_size),
            "sli.resolution": repr(self.resolution),
            "sli.action_bounds": f"{self.v_min!r},{self.v_max!r},{self.w_min!r},{self.w_max!r}",
            "sli.pedestrian_radius": repr(self.pedestrian_radius),
        }


SPEC_V1 = ObsSpec()

# Tensor names of spec v1, in the order the exported graph declares them.
INPUT_NAMES = ("sensor_map", "ped_map", "goal")
OUTPUT_NAMES = ("action", "beep")
