"""Readings as ROS 2 messages (rosbags classes), for the ROS 2 node and the recordings.

Frames (REP-105): `odom` → `base_footprint` (odometry) → `base_link` (identity: the Kobuki has
no offset between them) → the laser frame (the mount pose). Scan ranges keep REP-117's meaning:
+inf is "no return within range", NaN an invalid reading, as in `sli.drivers.base.Scan`.
Stamps are UNIX-epoch times (`builtin_interfaces/Time`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sli.drivers import ros2_types as t
from sli.drivers.base import Odometry, Scan, Tracks

ODOM_FRAME = "odom"
FOOTPRINT_FRAME = "base_footprint"
BASE_FRAME = "base_link"

# OccupancyGrid values of the sensor map's cells (spec v1: free 1.0, occupied 0.0, unknown 0.78,
# footprint 0.39 — the robot's own cells are free space for a map viewer).
_OCCUPIED, _FREE, _UNKNOWN = 100, 0, -1


def stamp(epoch_ns: int) -> Any:
    return t.message("builtin_interfaces/msg/Time", sec=epoch_ns // 10**9, nanosec=epoch_ns % 10**9)


def header(epoch_ns: int, frame_id: str) -> Any:
    return t.message("std_msgs/msg/Header", stamp=stamp(epoch_ns), frame_id=frame_id)


def _vector(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return t.message("geometry_msgs/msg/Vector3", x=x, y=y, z=z)


def _point(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return t.message("geometry_msgs/msg/Point", x=x, y=y, z=z)


def _yaw_quaternion(yaw: float) -> Any:
    return t.message(
        "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )


def pose(x: float, y: float, yaw: float) -> Any:
    return t.message(
        "geometry_msgs/msg/Pose", position=_point(x, y), orientation=_yaw_quaternion(yaw)
    )


def laser_scan(scan: Scan, epoch_ns: int, frame_id: str) -> Any:
    """A LaserScan from a scan with evenly spaced angles (what every driver here makes)."""
    angles = scan.angles
    # over the whole fan: adjacent float32 angles differ by a few ulps less or more
    n = len(angles)
    increment = (float(angles[-1]) - float(angles[0])) / (n - 1) if n > 1 else 0.0
    return t.message(
        t.LASER_SCAN,
        header=header(epoch_ns, frame_id),
        angle_min=float(angles[0]) if len(angles) else 0.0,
        angle_max=float(angles[-1]) if len(angles) else 0.0,
        angle_increment=increment,
        time_increment=0.0,
        scan_time=0.0,
        range_min=float(scan.range_min),
        range_max=float(scan.range_max),
        ranges=np.ascontiguousarray(scan.ranges, np.float32),
        intensities=np.zeros(0, np.float32),
    )


def odometry(odom: Odometry, epoch_ns: int) -> Any:
    covariance = np.zeros(36, np.float64)
    twist = t.message(
        "geometry_msgs/msg/Twist", linear=_vector(odom.v), angular=_vector(z=odom.omega)
    )
    return t.message(
        t.ODOMETRY,
        header=header(epoch_ns, ODOM_FRAME),
        child_frame_id=FOOTPRINT_FRAME,
        pose=t.message(
            "geometry_msgs/msg/PoseWithCovariance",
            pose=pose(odom.x, odom.y, odom.yaw),
            covariance=covariance,
        ),
        twist=t.message(
            "geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=covariance.copy()
        ),
    )


def _transform(epoch_ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    return t.message(
        "geometry_msgs/msg/TransformStamped",
        header=header(epoch_ns, parent),
        child_frame_id=child,
        transform=t.message(
            "geometry_msgs/msg/Transform",
            translation=_vector(x, y),
            rotation=_yaw_quaternion(yaw),
        ),
    )


def odometry_transforms(odom: Odometry, epoch_ns: int) -> list[Any]:
    """odom → base_footprint → base_link."""
    return [
        _transform(epoch_ns, ODOM_FRAME, FOOTPRINT_FRAME, odom.x, odom.y, odom.yaw),
        _transform(epoch_ns, FOOTPRINT_FRAME, BASE_FRAME, 0.0, 0.0, 0.0),
    ]


def mount_transform(epoch_ns: int, laser_frame: str, mount: tuple[float, float, float]) -> Any:
    """base_link → laser, from the mount pose."""
    return _transform(epoch_ns, BASE_FRAME, laser_frame, *mount)


def tf_message(transforms: list[Any]) -> Any:
    return t.message(t.TF_MESSAGE, transforms=transforms)


def twist(v: float, omega: float) -> Any:
    return t.message("geometry_msgs/msg/Twist", linear=_vector(v), angular=_vector(z=omega))


def boolean(value: bool) -> Any:
    return t.message(t.BOOL, data=value)


def people(tracks: Tracks, epoch_ns: int) -> Any:
    persons = [
        t.message(
            "people_msgs/msg/Person",
            name=str(int(track_id)),
            position=_point(float(p[0]), float(p[1])),
            velocity=_point(float(v[0]), float(v[1])),
            reliability=1.0,
            tagnames=[],
            tags=[],
        )
        for track_id, p, v in zip(tracks.ids, tracks.positions, tracks.velocities, strict=True)
    ]
    return t.message(t.PEOPLE, header=header(epoch_ns, ODOM_FRAME), people=persons)


_MARKER_DEFAULTS: dict[str, Any] = {}


def _marker(epoch_ns: int, marker_id: int, kind: int, action: int, **fields: Any) -> Any:
    marker_class = t.typestore().types["visualization_msgs/msg/Marker"]
    if not _MARKER_DEFAULTS:
        _MARKER_DEFAULTS.update(
            pose=pose(0.0, 0.0, 0.0),
            scale=_vector(),
            color=t.message("std_msgs/msg/ColorRGBA", r=0.0, g=0.0, b=0.0, a=0.0),
            lifetime=t.message("builtin_interfaces/msg/Duration", sec=0, nanosec=0),
            frame_locked=False,
            points=[],
            colors=[],
            texture_resource="",
            texture=t.message(
                "sensor_msgs/msg/CompressedImage",
                header=header(0, ""),
                format="",
                data=np.zeros(0, np.uint8),
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=t.message(
                "visualization_msgs/msg/MeshFile", filename="", data=np.zeros(0, np.uint8)
            ),
            mesh_use_embedded_materials=False,
        )
    values = {**_MARKER_DEFAULTS, **fields}
    return marker_class(
        header=header(epoch_ns, ODOM_FRAME),
        ns="people",
        id=marker_id,
        type=kind,
        action=action,
        **values,
    )


def people_markers(tracks: Tracks, epoch_ns: int, radius: float) -> Any:
    """A cylinder per pedestrian (the observation's disk radius), after a DELETEALL, so that
    RViz drops the people who left."""
    marker = t.typestore().types["visualization_msgs/msg/Marker"]
    markers = [_marker(epoch_ns, 0, marker.CUBE, marker.DELETEALL)]
    color = t.message("std_msgs/msg/ColorRGBA", r=1.0, g=0.55, b=0.0, a=0.8)
    for track_id, position in zip(tracks.ids, tracks.positions, strict=True):
        markers.append(
            _marker(
                epoch_ns,
                int(track_id) & 0x7FFFFFFF,
                marker.CYLINDER,
                marker.ADD,
                pose=pose(float(position[0]), float(position[1]), 0.0),
                scale=_vector(2 * radius, 2 * radius, 1.7),
                color=color,
            )
        )
    return t.message(t.MARKER_ARRAY, markers=markers)


def occupancy_grid(sensor_map: np.ndarray, resolution: float, epoch_ns: int) -> Any:
    """The observation's egocentric sensor map (spec v1: row 0 ahead, column 0 left) as an
    OccupancyGrid in `base_link` (row-major from the cell at -x, -y)."""
    grid = sensor_map.reshape(sensor_map.shape[-2:])
    size = grid.shape[0]
    values = np.full(grid.shape, _FREE, np.int8)
    values[grid == 0.0] = _OCCUPIED
    values[np.isclose(grid, 0.78)] = _UNKNOWN
    data = values[::-1, ::-1].T  # [y index, x index], both counted from -half
    half = size * resolution / 2
    info = t.message(
        "nav_msgs/msg/MapMetaData",
        map_load_time=stamp(epoch_ns),
        resolution=float(resolution),
        width=size,
        height=size,
        origin=pose(-half, -half, 0.0),
    )
    return t.message(
        t.OCCUPANCY_GRID,
        header=header(epoch_ns, BASE_FRAME),
        info=info,
        data=np.ascontiguousarray(data).reshape(-1),
    )
