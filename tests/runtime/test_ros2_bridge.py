"""The ROS 2 bridge seen from a plain zenoh session: rmw_zenoh's keys, liveliness tokens and
attachments (from rmw_zenoh's docs/design.md), and CDR payloads decoded with rosbags'
deserialiser, independently of the runtime's own encoder."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
import zenoh
from ros2_cdr import pose_stamped
from rosbags.typesys import Stores, get_typestore
from zenoh_loopback import connected, listening, loopback_endpoint, wait_for

from sli.drivers.base import Odometry, Scan, Tracks
from sli.drivers.ros2_types import typestore
from sli.runtime.laser import LaserSettings
from sli.runtime.ros2 import rmw_zenoh
from sli.runtime.ros2.bridge import Ros2Bridge
from sli.runtime.ros2.options import OutputSettings, Ros2Options

# The design document's example: std_msgs/String's key chunks on topic `chatter`, domain 0.
CHATTER_KEY = (
    "0/chatter/std_msgs::msg::dds_::String_/"
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
)
# Token grammar of the design document (node, and publisher / subscription).
NODE_TOKEN = re.compile(
    r"@ros2_lv/(?P<domain>\d+)/(?P<zid>[0-9a-f]+)/(?P<node>\d+)/(?P=node)/NN/%/(?P<ns>[^/]+)/"
    r"(?P<name>[^/]+)"
)
ENTITY_TOKEN = re.compile(
    r"@ros2_lv/(?P<domain>\d+)/(?P<zid>[0-9a-f]+)/(?P<node>\d+)/(?P<entity>\d+)/(?P<kind>MP|MS)/"
    r"%/(?P<ns>[^/]+)/(?P<name>[^/]+)/(?P<topic>[^/]+)/(?P<type>[^/]+)/(?P<hash>RIHS01_[0-9a-f]{64})/"
    r"(?P<qos>[^/]+)"
)


def test_key_expression_of_the_design_document_example():
    assert rmw_zenoh.data_key(0, "/chatter", "std_msgs/msg/String") == CHATTER_KEY
    assert rmw_zenoh.data_key(0, "/robot1/chatter", "std_msgs/msg/String") == CHATTER_KEY.replace(
        "0/chatter", "0/robot1/chatter"
    )


def test_attachment_layout_round_trip():
    gid = bytes(range(16))
    data = rmw_zenoh.encode_attachment(7, 1_700_000_000_123_456_789, gid)
    assert len(data) == 8 + 8 + 1 + 16
    assert data[:8] == (7).to_bytes(8, "little")
    assert data[8:16] == (1_700_000_000_123_456_789).to_bytes(8, "little")
    assert data[16] == 16 and data[17:] == gid
    assert rmw_zenoh.decode_attachment(data) == (7, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError):
        rmw_zenoh.decode_attachment(data[:-1])


@pytest.mark.parametrize("namespace", ["robot 1", "/a//b", "/1a"])
def test_refused_namespaces(namespace):
    with pytest.raises(rmw_zenoh.Ros2NameError):
        rmw_zenoh.check_namespace(namespace)


SCAN_ANGLES = np.linspace(-2.356, 2.356, 1081).astype(np.float32)


def readings(stamp_ns: int):
    ranges = np.full(1081, 4.0, np.float32)
    ranges[10:20] = np.inf  # no return (REP-117 +inf)
    ranges[30:35] = np.nan  # invalid reading
    scan = Scan(ranges, SCAN_ANGLES, stamp_ns, 0.023, 30.0)
    odom = Odometry(1.0, -2.0, math.pi / 2, 0.3, 0.1, stamp_ns)
    tracks = Tracks(
        ids=np.array([4, 9]),
        positions=np.array([[2.0, 1.0], [0.5, -1.5]], np.float32),
        velocities=np.array([[0.1, 0.0], [-0.2, 0.3]], np.float32),
        stamp_ns=stamp_ns,
    )
    sensor_map = np.full((1, 1, 48, 48), 1.0, np.float32)
    sensor_map[0, 0, 0, 0] = 0.0  # occupied: 3 m ahead, 3 m left
    sensor_map[0, 0, 47, 47] = 0.78  # unknown: behind right
    return scan, odom, tracks, sensor_map


class Received:
    def __init__(self) -> None:
        self.samples: dict[str, list[zenoh.Sample]] = {}

    def __call__(self, sample: zenoh.Sample) -> None:
        self.samples.setdefault(str(sample.key_expr), []).append(sample)


@pytest.fixture()
def bridge_and_peer():
    endpoint = loopback_endpoint()
    laser = LaserSettings(x=0.1, y=0.02, yaw=math.pi, frame_id="laser")
    options = Ros2Options(
        domain_id=3, namespace="", accept_goals=True, outputs=OutputSettings(laser=laser)
    )
    with listening(endpoint) as robot, connected(endpoint) as peer:
        bridge = Ros2Bridge(robot, options)
        try:
            yield bridge, peer
        finally:
            bridge.close()


def test_liveliness_tokens_follow_the_design_document(bridge_and_peer):
    bridge, peer = bridge_and_peer
    tokens: list[str] = []
    assert wait_for(lambda: _tokens(peer, tokens) >= 11)  # node, 8 publishers, 2 subscriptions
    nodes = [NODE_TOKEN.fullmatch(token) for token in tokens if "/NN/" in token]
    assert len(nodes) == 1 and nodes[0] is not None
    assert nodes[0]["domain"] == "3" and nodes[0]["zid"] == bridge.node.zid
    assert nodes[0]["ns"] == "%" and nodes[0]["name"] == "sli_runtime"
    entities = [ENTITY_TOKEN.fullmatch(token) for token in tokens if "/NN/" not in token]
    assert all(entities), tokens
    store = get_typestore(Stores.ROS2_JAZZY)
    found = {}
    for entity in entities:
        assert entity["domain"] == "3" and entity["zid"] == bridge.node.zid
        assert entity["node"] == "0" and entity["entity"] != "0"
        assert entity["qos"] == "::,10:,:,:,,"  # reliable, volatile, keep last 10
        found[(entity["kind"], entity["topic"])] = entity["type"]
        package, _, _, rest = entity["type"].split("::")
        typename = f"{package}/msg/{rest.removesuffix('_')}"
        if package != "people_msgs":  # not in the Jazzy store, registered by the runtime
            assert entity["hash"] == store.hash_rihs01(typename)
    assert found == {
        ("MP", "%scan"): "sensor_msgs::msg::dds_::LaserScan_",
        ("MP", "%odom"): "nav_msgs::msg::dds_::Odometry_",
        ("MP", "%tf"): "tf2_msgs::msg::dds_::TFMessage_",
        ("MP", "%cmd_vel"): "geometry_msgs::msg::dds_::Twist_",
        ("MP", "%sli%people"): "people_msgs::msg::dds_::People_",
        ("MP", "%sli%people_markers"): "visualization_msgs::msg::dds_::MarkerArray_",
        ("MP", "%sli%beep"): "std_msgs::msg::dds_::Bool_",
        ("MP", "%sli%sensor_map"): "nav_msgs::msg::dds_::OccupancyGrid_",
        ("MS", "%goal_pose"): "geometry_msgs::msg::dds_::PoseStamped_",
        ("MS", "%people"): "people_msgs::msg::dds_::People_",
    }
    entity_ids = [entity["entity"] for entity in entities]
    assert len(set(entity_ids)) == len(entity_ids)
    bridge.close()  # tokens go with the node
    assert wait_for(lambda: _tokens(peer, tokens) == 0)


def _tokens(session: zenoh.Session, into: list[str]) -> int:
    into[:] = [
        str(reply.ok.key_expr) for reply in session.liveliness().get("@ros2_lv/**") if reply.ok
    ]
    return len(into)


def test_payloads_decode_with_rosbags(bridge_and_peer):
    bridge, peer = bridge_and_peer
    received = Received()
    subscriber = peer.declare_subscriber("3/**", received)
    try:
        topics = ("scan", "odom", "tf", "cmd_vel", "sli/people", "sli/people_markers", "sli/beep",
                  "sli/sensor_map")  # fmt: skip
        assert wait_for(lambda: all(sink.matched for sink in bridge.outputs.sinks.values()))
        start = time.monotonic_ns()
        for tick in range(3):
            now = start + tick * 100_000_000
            scan, odom, tracks, sensor_map = readings(now)
            bridge.publish(now, scan=scan, odom=odom, tracks=tracks, command=(0.25, -0.5),
                           beep=tick == 1, sensor_map=sensor_map, resolution=0.125)  # fmt: skip
        assert wait_for(
            lambda: (
                all(any(f"3/{topic}/" in key for key in received.samples) for topic in topics)
                and sum(len(s) for k, s in received.samples.items() if "/sli/beep/" in k) == 3
            )
        )
    finally:
        subscriber.undeclare()
    store = get_typestore(Stores.ROS2_JAZZY)
    by_topic = {key.split("/")[1] if key.count("/") == 3 else "/".join(key.split("/")[1:3]): s
                for key, s in received.samples.items()}  # fmt: skip
    epoch_now = time.time_ns()
    for key, samples in received.samples.items():
        assert str(samples[0].encoding) == "application/cdr", key
        sequences = []
        for sample in samples:
            sequence, source_ns, gid = rmw_zenoh.decode_attachment(sample.attachment.to_bytes())
            sequences.append(sequence)
            assert abs(source_ns - epoch_now) < 60e9 and len(gid) == 16
        assert sequences == sorted(sequences) and sequences[0] == 1

    def decode(topic: str, typename: str, index: int = 0):
        data = by_topic[topic][index].payload.to_bytes()
        store_of = typestore() if typename.startswith("people_msgs") else store
        return store_of.deserialize_cdr(data, typename)

    scan = decode("scan", "sensor_msgs/msg/LaserScan")
    assert scan.header.frame_id == "laser" and len(scan.ranges) == 1081
    assert np.isposinf(scan.ranges[10:20]).all() and np.isnan(scan.ranges[30:35]).all()
    assert scan.ranges[0] == 4.0 and math.isclose(scan.angle_min, -2.356, abs_tol=1e-6)
    assert math.isclose(scan.angle_increment, 4.712 / 1080, rel_tol=1e-5)
    assert scan.header.stamp.sec > 1_577_836_800  # after 2020: epoch time, not monotonic
    odom = decode("odom", "nav_msgs/msg/Odometry")
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_footprint")
    assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == (1.0, -2.0)
    q = odom.pose.pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), math.pi / 2)
    assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (0.3, 0.1)
    tf = decode("tf", "tf2_msgs/msg/TFMessage")
    chain = [(x.header.frame_id, x.child_frame_id) for x in tf.transforms]
    assert chain == [("odom", "base_footprint"), ("base_footprint", "base_link"),
                     ("base_link", "laser")]  # fmt: skip
    mount = tf.transforms[2].transform
    assert (mount.translation.x, mount.translation.y) == (0.1, 0.02)
    assert math.isclose(abs(mount.rotation.z), 1.0) and abs(mount.rotation.w) < 1e-9
    cmd = decode("cmd_vel", "geometry_msgs/msg/Twist")
    assert (cmd.linear.x, cmd.angular.z) == (0.25, -0.5)
    people = decode("sli/people", "people_msgs/msg/People")
    assert [p.name for p in people.people] == ["4", "9"]
    assert math.isclose(people.people[1].velocity.y, 0.3, rel_tol=1e-6)
    markers = decode("sli/people_markers", "visualization_msgs/msg/MarkerArray")
    assert [mk.action for mk in markers.markers] == [3, 0, 0]  # DELETEALL, then one per person
    assert markers.markers[1].pose.position.x == 2.0
    beeps = [store.deserialize_cdr(s.payload.to_bytes(), "std_msgs/msg/Bool").data
             for s in by_topic["sli/beep"]]  # fmt: skip
    assert True in beeps and beeps[-1] is False  # the beep, then the tick after says it ended
    grid = decode("sli/sensor_map", "nav_msgs/msg/OccupancyGrid")
    assert (grid.info.width, grid.info.height, grid.info.resolution) == (48, 48, 0.125)
    assert (grid.info.origin.position.x, grid.info.origin.position.y) == (-3.0, -3.0)
    cells = grid.data.reshape(48, 48)  # [y index, x index] from (-3, -3)
    assert cells[47, 47] == 100  # x, y = +3, +3: ahead and left, the occupied cell
    assert cells[0, 0] == -1  # behind right: unknown
    assert (cells == 0).sum() == 48 * 48 - 2


def test_nothing_is_encoded_without_subscribers(bridge_and_peer):
    bridge, _peer = bridge_and_peer
    scan, odom, tracks, sensor_map = readings(time.monotonic_ns())
    calls = []
    bridge.outputs._put = lambda sink, msg: calls.append(sink.key)  # type: ignore[method-assign]
    bridge.publish(time.monotonic_ns(), scan=scan, odom=odom, tracks=tracks, command=(0, 0),
                   beep=True, sensor_map=sensor_map, resolution=0.125)  # fmt: skip
    assert calls == []


@pytest.mark.parametrize(
    "covering",
    ["3/**", "3/goal_pose/*/*", "3/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/RI$*"],
)
def test_a_goal_put_on_a_covering_key_expression_is_refused(bridge_and_peer, covering):
    """An ACL rule written for the goal's data key does not match a put on a key expression
    that covers it, and zenoh delivers that put: the bridge refuses it itself."""
    bridge, peer = bridge_and_peer
    covering_pub = peer.declare_publisher(covering)
    assert wait_for(lambda: covering_pub.matching_status.matching)
    covering_pub.put(pose_stamped(1.0, 2.0))
    events: list[tuple[str, dict]] = []  # `3/**` covers /people too: refused there as well
    assert wait_for(lambda: events.extend(bridge.pop_events()) or "goal_rejected" in dict(events))
    assert "is not the input's own key" in dict(events)["goal_rejected"]["reason"]
    assert bridge.take_goal() is None
    own = rmw_zenoh.data_key(3, "/goal_pose", "geometry_msgs/msg/PoseStamped")
    own_pub = peer.declare_publisher(own)
    assert wait_for(lambda: own_pub.matching_status.matching)
    own_pub.put(pose_stamped(1.0, 2.0))
    goals: list = []
    assert wait_for(lambda: goals.append(bridge.take_goal()) or goals[-1] is not None)
    assert goals[-1] == (1.0, 2.0, 0.0)
