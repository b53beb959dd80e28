"""The contract every package shares: observation spec v1, the robot's constants, the beep
decision's parameters, and the two motion helpers they imply (`wrap_angle`, `ramp`).

A leaf: it imports nothing but the standard library, so models, export, training, the simulator,
the drivers and the runtime can all depend on it without depending on each other.
"""

from sli.spec.beep import BEEP_DURATION_S, BEEP_HYSTERESIS, BEEP_INTERVAL_S, BEEP_THRESHOLD
from sli.spec.motion import ramp, wrap_angle
from sli.spec.observation import INPUT_NAMES, OBS_SPEC_VERSION, OUTPUT_NAMES, SPEC_V1, ObsSpec
from sli.spec.robot import (
    GOAL_TOLERANCE,
    ROBOT_RADIUS,
    V_ACCEL,
    V_DECEL,
    V_MAX,
    V_MIN,
    W_ACCEL,
    W_DECEL,
    W_MAX,
    W_MIN,
    WHEELBASE,
)

__all__ = [
    "BEEP_DURATION_S",
    "BEEP_HYSTERESIS",
    "BEEP_INTERVAL_S",
    "BEEP_THRESHOLD",
    "GOAL_TOLERANCE",
    "INPUT_NAMES",
    "OBS_SPEC_VERSION",
    "OUTPUT_NAMES",
    "ROBOT_RADIUS",
    "SPEC_V1",
    "V_ACCEL",
    "V_DECEL",
    "V_MAX",
    "V_MIN",
    "WHEELBASE",
    "W_ACCEL",
    "W_DECEL",
    "W_MAX",
    "W_MIN",
    "ObsSpec",
    "ramp",
    "wrap_angle",
]
