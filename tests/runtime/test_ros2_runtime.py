"""`sli-runtime --ros2` end to end: a PoseStamped on /goal_pose, serialised by rosbags as a ROS 2
node would send it, moves the simulated robot; malformed CDR on /goal_pose and /people is
refused with events, never a traceback."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys

from ros2_cdr import STORE, pose_stamped
from zenoh_loopback import connected, loopback_endpoint, wait_for

from sli.runtime.ros2.rmw_zenoh import data_key


def test_goal_pose_moves_the_simulated_robot_and_bad_cdr_is_refused():
    endpoint = loopback_endpoint()
    runtime = subprocess.Popen(
        [sys.executable, "-m", "sli.runtime.cli", "--robot", "sim", "--scenario", "circular",
         "--ros2", "--accept-goals", "--robot-id", "t", "--listen", endpoint, "--no-multicast",
         "--duration", "60", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    events: list[dict] = []
    poses: list[tuple[float, float]] = []
    states: list[dict] = []

    def on_odom(sample):
        odom = STORE.deserialize_cdr(sample.payload.to_bytes(), "nav_msgs/msg/Odometry")
        poses.append((odom.pose.pose.position.x, odom.pose.pose.position.y))

    try:
        with connected(endpoint) as peer:
            peer.declare_subscriber(
                "sli/t/events", lambda s: events.append(json.loads(s.payload.to_bytes()))
            )
            peer.declare_subscriber(
                "sli/t/state", lambda s: states.append(json.loads(s.payload.to_bytes()))
            )
            peer.declare_subscriber("0/odom/nav_msgs::msg::dds_::Odometry_/*", on_odom)
            assert wait_for(lambda: poses and states, timeout=60), runtime.stderr
            goal_key = data_key(0, "/goal_pose", "geometry_msgs/msg/PoseStamped")
            people_key = data_key(0, "/people", "people_msgs/msg/People").rsplit("/", 1)[0] + "/x"
            goal_pub = peer.declare_publisher(goal_key)
            people_pub = peer.declare_publisher(people_key)

            def kinds(kind: str) -> list[dict]:
                return [e for e in events if e["kind"] == kind and e.get("source") == "ros2"]

            # malformed CDR, then a goal in a frame the robot does not know
            assert wait_for(lambda: goal_pub.matching_status.matching, timeout=30)
            goal_pub.put(b"\x00\x01\x00\x00\xff\xff\xff\x7f")
            assert wait_for(lambda: kinds("goal_rejected"), timeout=30)
            assert "not a CDR PoseStamped" in kinds("goal_rejected")[0]["reason"]
            people_pub.put(b"\x00\x01\x00\x00garbage")
            assert wait_for(lambda: kinds("input_rejected"), timeout=30)
            assert kinds("input_rejected")[0]["input"] == "people"

            # a goal 2 m to the side of the episode's own goal: driving there is no accident
            x0, y0 = poses[-1]
            gx, gy = states[-1]["goal"]["x"], states[-1]["goal"]["y"]
            heading = math.atan2(gy - y0, gx - x0) + math.pi / 2
            goal = (x0 + 2.0 * math.cos(heading), y0 + 2.0 * math.sin(heading))
            start_distance = math.dist(poses[-1], goal)
            goal_pub.put(pose_stamped(*goal))
            assert wait_for(lambda: any(e["kind"] == "goal_accepted" for e in events), timeout=30)
            accepted = next(e for e in events if e["kind"] == "goal_accepted")
            assert math.isclose(accepted["x"], goal[0]) and math.isclose(accepted["y"], goal[1])
            assert wait_for(lambda: math.dist(poses[-1], goal) < start_distance - 1.0, timeout=40)
    finally:
        runtime.send_signal(signal.SIGINT)
        _out, err = runtime.communicate(timeout=60)
    assert runtime.returncode == 0, err
    assert "Traceback" not in err
