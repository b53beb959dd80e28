"""The robot's constants (Kobuki base / TurtleBot 2), shared by the simulator that trains the
policy, the safety supervisor that limits it on the robot, and the drivers.

SI units. The action bounds are the policy's: no reversing (the robot has no rear sensors).
"""

from __future__ import annotations

ROBOT_RADIUS = 0.17  # m, the Kobuki's footprint
WHEELBASE = 0.23  # m, distance between the two drive wheels

V_MIN = 0.0  # m/s
V_MAX = 0.6  # m/s
W_MAX = 0.9  # rad/s, symmetric bound on the yaw rate
W_MIN = -W_MAX

# Acceleration limits, as on the Kobuki's velocity smoother: speeding up and slowing down
# (or reversing through zero) each have their own.
V_ACCEL = 0.5  # m/s², while |v| grows
V_DECEL = 0.6  # m/s², while |v| shrinks
W_ACCEL = 3.5  # rad/s², while |ω| grows
W_DECEL = 4.2  # rad/s², while |ω| shrinks

# The goal is reached when the robot's centre is this close to it: the simulator's success, the
# training's end of an episode, and where the runtime stops the robot. One number, so that the
# robot never drives on to a distance the policy was never trained at.
GOAL_TOLERANCE = 0.3  # m
