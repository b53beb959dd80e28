"""What one feedback frame tells the robot interface: odometry and safety inputs. Shared by the
live driver and the replay of recorded bytes, so both turn frames into readings alike."""

from __future__ import annotations

from sli.drivers.base import Odometry, SafetyInputs
from sli.drivers.kobuki.codec import Feedback
from sli.drivers.kobuki.odometry import KobukiOdometry


def feedback_readings(
    odometry: KobukiOdometry, fb: Feedback
) -> tuple[Odometry, SafetyInputs] | None:
    """Advance `odometry` with the frame's encoders (and gyro heading), and read its contact
    and battery state; None for a frame without the basic sensor record."""
    basic = fb.basic_sensor
    if basic is None:
        return None
    gyro = fb.inertial.angle_rad if fb.inertial is not None else None
    odom = odometry.update(
        basic.left_encoder, basic.right_encoder, fb.stamp_ns, gyro, basic.timestamp_ms
    )
    safety = SafetyInputs(
        bumper=basic.bumper,
        cliff=basic.cliff,
        wheel_drop=basic.wheel_drop,
        battery_v=basic.battery_v,
        stamp_ns=fb.stamp_ns,
    )
    return odom, safety
