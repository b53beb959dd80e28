"""ROS 2 inputs are hostile: goals and people parse within limits or are refused in one line."""

from __future__ import annotations

import contextlib
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sli.drivers import ros2_messages as msgs
from sli.drivers import ros2_types as t
from sli.runtime.ros2 import inputs as m

YAW_1 = (0.0, 0.0, math.sin(0.5), math.cos(0.5))


def goal_bytes(x=1.0, y=2.0, q=YAW_1, frame="odom") -> bytes:
    msg = t.message(
        t.POSE_STAMPED,
        header=msgs.header(1_800_000_000 * 10**9, frame),
        pose=t.message(
            "geometry_msgs/msg/Pose",
            position=t.message("geometry_msgs/msg/Point", x=x, y=y, z=0.0),
            orientation=t.message("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )
    return t.serialize(msg, t.POSE_STAMPED)


def people_bytes(persons, frame="odom") -> bytes:
    def point(x, y):
        return t.message("geometry_msgs/msg/Point", x=x, y=y, z=0.0)

    def person(name, p, v):
        return t.message(
            "people_msgs/msg/Person", name=name, position=point(*p), velocity=point(*v),
            reliability=0.9, tagnames=[], tags=[],
        )  # fmt: skip

    msg = t.message(t.PEOPLE, header=msgs.header(0, frame), people=[person(*x) for x in persons])
    return t.serialize(msg, t.PEOPLE)


def test_goal_pose_gives_position_and_yaw():
    x, y, yaw = m.parse_goal_pose(goal_bytes())
    assert (x, y) == (1.0, 2.0) and math.isclose(yaw, 1.0)
    assert m.parse_goal_pose(goal_bytes(frame="/odom"))[:2] == (1.0, 2.0)


@pytest.mark.parametrize(
    "data,reason",
    [
        (goal_bytes(frame="map"), "goal in frame 'map'"),
        (goal_bytes(x=math.nan), "not finite"),
        (goal_bytes(y=1e9), "out of range"),
        (goal_bytes(q=(0.0, 0.0, 0.0, 0.0)), "not a unit quaternion"),
        (goal_bytes()[:-5], "not a CDR PoseStamped"),
        (b"", "not a CDR PoseStamped"),
        (bytes(5000), "more than 4096"),
    ],
)
def test_refused_goals(data, reason):
    with pytest.raises(m.InputError, match=reason.replace("(", r"\(")):
        m.parse_goal_pose(data)


def test_people_become_tracks():
    tracks = m.parse_people(
        people_bytes([("7", (1.0, 2.0), (0.5, 0.0)), ("anna", (3, 4), (0, 0))]), 99
    )
    assert tracks.ids[0] == 7 and tracks.ids[1] != 7
    assert tracks.positions.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert tracks.velocities[0].tolist() == [0.5, 0.0]
    assert tracks.stamp_ns == 99


@pytest.mark.parametrize(
    "data,reason",
    [
        (people_bytes([("1", (1, 1), (0, 0))], frame="base_link"), "people in frame 'base_link'"),
        (people_bytes([("1", (math.inf, 1), (0, 0))]), "person 0: position"),
        (people_bytes([(str(i), (1, 1), (0, 0)) for i in range(201)]), "201 people, more than 200"),
    ],
)
def test_refused_people(data, reason):
    with pytest.raises(m.InputError, match=reason):
        m.parse_people(data, 0)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_are_refused_or_parsed_never_crash(data):
    for parse in (m.parse_goal_pose, lambda d: m.parse_people(d, 0)):
        with contextlib.suppress(m.InputError):
            parse(data)


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=0, max_value=200), st.binary(min_size=1, max_size=8))
def test_corrupted_valid_messages_never_crash(position, noise):
    people = people_bytes([("1", (1, 1), (0, 0))])
    cases = ((goal_bytes(), m.parse_goal_pose), (people, lambda d: m.parse_people(d, 0)))
    for data, parse in cases:
        cut = position % (len(data) + 1)
        corrupted = data[:cut] + noise + data[cut + len(noise) :]
        with contextlib.suppress(m.InputError):
            parse(corrupted)
