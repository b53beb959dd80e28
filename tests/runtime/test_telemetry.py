"""Telemetry over real zenoh sessions on loopback: publishers, decimation, liveliness, status,
and the guarded inputs (estop, goal, pedestrians) sent from another session."""

from __future__ import annotations

import json
import math
import random
import time

import numpy as np
import pytest
import zenoh
from zenoh_loopback import Collector, connected, listening, loopback_endpoint, wait_for

from sli.drivers.base import Odometry, Scan, Tracks
from sli.runtime.telemetry import RateLimiter, Telemetry, check_robot_id
from sli.runtime.telemetry_payloads import decode_maps, decode_scan
from sli.runtime.zenoh_session import ZenohOptions, open_session

ROBOT = "t1"
PERIOD_60HZ = 1_000_000_000 // 60


@pytest.fixture
def link():
    """(robot session, operator session) joined over tcp/127.0.0.1."""
    endpoint = loopback_endpoint()
    with listening(endpoint) as robot, connected(endpoint) as operator:
        yield robot, operator


def subscribe(session: zenoh.Session, tel: Telemetry, topic: str) -> tuple[Collector, object]:
    collector = Collector()
    subscriber = session.declare_subscriber(f"sli/{ROBOT}/{topic}", collector)
    assert wait_for(lambda: tel.listening(topic)), f"robot never saw a {topic} subscriber"
    return collector, subscriber


def send(session: zenoh.Session, topic: str, payload: bytes | str) -> None:
    """Put once the robot's subscriber is known here, so the sample is not sent to nobody."""
    publisher = session.declare_publisher(f"sli/{ROBOT}/{topic}")
    assert wait_for(lambda: publisher.matching_status.matching)
    publisher.put(payload)
    publisher.undeclare()


def state_kwargs(now_ns: int) -> dict:
    return {
        "odom": Odometry(1.0, 2.0, 0.5, 0.3, -0.1, now_ns),
        "command": (0.25, -0.05),
        "beep": True,
        "beep_prob": 0.875,
        "goal": (4.0, 6.0, None),
        "safety": "stop",
        "reasons": ["bumper"],
    }


# ---- decimation ---------------------------------------------------------------------------


def test_rate_limiter_keeps_every_second_tick_of_a_jittery_60hz_loop():
    rng = random.Random(4)
    limiter = RateLimiter(30.0)
    admitted = [
        i
        for i in range(60)
        if limiter.due(10**12 + i * PERIOD_60HZ + rng.randint(-2_000_000, 2_000_000))
    ]
    assert admitted == list(range(0, 60, 2))


def test_rate_limiter_does_not_burst_after_a_stall():
    limiter = RateLimiter(30.0)
    start = 10**12
    assert limiter.due(start)
    resumed = start + 2_000_000_000
    admitted = [i for i in range(6) if limiter.due(resumed + i * PERIOD_60HZ)]
    assert admitted == [0, 2, 4]


def test_rate_limiter_off_and_unlimited():
    never, always = RateLimiter(0.0), RateLimiter(math.inf)
    assert not any(never.due(i) for i in range(10))
    assert all(always.due(i) for i in range(10))


def test_state_published_at_60hz_for_1s_arrives_at_most_30hz_with_drop_congestion(link):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        states, _sub = subscribe(operator, tel, "state")
        published = 0
        start = time.monotonic()
        next_tick = start
        while time.monotonic() - start < 1.0:
            now = time.monotonic_ns()
            published += tel.publish_state(now, **state_kwargs(now))
            next_tick += 1 / 60
            time.sleep(max(0.0, next_tick - time.monotonic()))
        assert wait_for(lambda: len(states.messages) >= published, timeout=2.0)
    assert 25 <= published <= 31
    assert len(states.messages) == published
    assert all(c == zenoh.CongestionControl.DROP for c in states.congestion)
    seqs = [message["seq"] for message in states.messages]
    assert seqs == list(range(len(seqs)))


def test_state_schema(link):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        states, _sub = subscribe(operator, tel, "state")
        now = time.monotonic_ns()
        assert tel.publish_state(now, **state_kwargs(now))
        assert wait_for(lambda: states.messages)
    state = states.messages[0]
    assert states.encodings == ["application/json"]
    assert state["schema"] == "sli.state/1"
    assert state["robot"] == ROBOT
    assert state["stamp_ns"] == now == state["odom_stamp_ns"]
    assert abs(state["time"] - time.time()) < 5
    assert state["pose"] == {"x": 1.0, "y": 2.0, "yaw": 0.5}
    assert state["velocity"] == {"v": 0.3, "omega": -0.1}
    assert state["command"] == {"v": 0.25, "omega": -0.05}
    assert state["beep"] is True and state["beep_prob"] == 0.875
    assert state["goal"] == {"x": 4.0, "y": 6.0, "yaw": None}
    assert state["distance_to_goal"] == pytest.approx(5.0)
    assert state["safety"] == {"state": "stop", "reasons": ["bumper"]}


def test_state_without_odometry_and_with_non_finite_values_stays_valid_json(link):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        states, _sub = subscribe(operator, tel, "state")
        now = time.monotonic_ns()
        kwargs = state_kwargs(now) | {"odom": None, "beep_prob": math.nan, "goal": None}
        assert tel.publish_state(now, **kwargs)
        assert wait_for(lambda: states.messages)
    state = states.messages[0]
    assert state["pose"] is None and state["velocity"] is None
    assert state["beep_prob"] is None and state["distance_to_goal"] is None


def test_nothing_is_published_while_nobody_listens(link):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        now = time.monotonic_ns()
        assert not tel.listening("state")
        assert not tel.publish_state(now, **state_kwargs(now))
        _states, _sub = subscribe(operator, tel, "state")
        assert tel.publish_state(now, **state_kwargs(now))


# ---- scan, maps, stats, events --------------------------------------------------------------


def test_scan_round_trip_in_millimetres_with_nan_for_no_return(link):
    robot, operator = link
    angles = np.linspace(-2.356, 2.356, 1081).astype(np.float32)
    ranges = np.linspace(0.05, 29.9, 1081).astype(np.float32)
    ranges[::10] = np.nan
    ranges[5] = np.inf
    ranges[7] = 70.0  # beyond the encoding: saturates, and is still a distance
    scan = Scan(ranges, angles, stamp_ns=123_456, range_min=0.023, range_max=30.0)
    with Telemetry(robot, ROBOT, scan_hz=5.0) as tel:
        scans, _sub = subscribe(operator, tel, "scan")
        now = time.monotonic_ns()
        assert tel.publish_scan(now, scan)
        assert not tel.publish_scan(now + PERIOD_60HZ, scan)  # 5 Hz
        assert wait_for(lambda: scans.messages)
    message = scans.messages[0]
    assert message["schema"] == "sli.scan/1" and message["stamp_ns"] == 123_456
    assert message["count"] == 1081 and message["range_max"] == 30.0
    got_ranges, got_angles = decode_scan(message)
    assert np.array_equal(np.isnan(got_ranges), np.isnan(ranges))
    assert np.array_equal(np.isposinf(got_ranges), np.isposinf(ranges))
    assert got_ranges[7] == pytest.approx(65.534)
    valid = np.isfinite(ranges) & (ranges < 65.0)
    assert np.allclose(got_ranges[valid], ranges[valid], atol=0.0005)
    assert np.allclose(got_angles, angles, atol=1e-6)


def test_scan_with_uneven_angles_carries_them(link):
    robot, operator = link
    angles = np.array([-1.0, -0.2, 0.0, 0.7], np.float32)
    scan = Scan(np.ones(4, np.float32), angles, stamp_ns=1, range_min=0.1, range_max=10.0)
    with Telemetry(robot, ROBOT) as tel:
        scans, _sub = subscribe(operator, tel, "scan")
        assert tel.publish_scan(time.monotonic_ns(), scan)
        assert wait_for(lambda: scans.messages)
    assert np.allclose(decode_scan(scans.messages[0])[1], angles)


def test_maps_round_trip_as_float16(link):
    robot, operator = link
    rng = np.random.default_rng(1)
    sensor = rng.choice([0.0, 0.39, 0.78, 1.0], size=(1, 1, 48, 48)).astype(np.float32)
    peds = rng.uniform(-1.5, 1.5, size=(1, 3, 48, 48)).astype(np.float32)
    with Telemetry(robot, ROBOT) as tel:
        maps, _sub = subscribe(operator, tel, "maps")
        assert tel.publish_maps(time.monotonic_ns(), sensor, peds, 0.125)
        assert wait_for(lambda: maps.messages)
    message = maps.messages[0]
    assert message["channels"] == ["sensor", "ped_occupancy", "ped_vx", "ped_vy"]
    assert message["shape"] == [4, 48, 48] and message["resolution"] == 0.125
    decoded = decode_maps(message)
    assert np.allclose(decoded[0], sensor[0, 0], atol=1e-3)
    assert np.allclose(decoded[1:], peds[0], atol=2e-3)


def test_tracks_and_legs_published_at_most_10hz(link):
    robot, operator = link
    tracks = Tracks(
        ids=np.array([3, 8]),
        positions=np.array([[1.0, 2.0], [-0.5, 4.25]], np.float32),
        velocities=np.array([[0.5, -0.125], [0.0, 1.0]], np.float32),
        stamp_ns=77,
    )
    legs = np.array([[1.1, 2.0], [0.9, 2.0]])
    with Telemetry(robot, ROBOT) as tel:
        tracked, _sub = subscribe(operator, tel, "pedestrians/tracked")
        now = time.monotonic_ns()
        sent = [tel.publish_tracks(now + i * PERIOD_60HZ, tracks, legs, "laser") for i in range(7)]
        assert sent == [True] + [False] * 5 + [True]  # 10 Hz on a 60 Hz loop
        assert tel.publish_tracks(now + 12 * PERIOD_60HZ, None, None, "zenoh")
        assert wait_for(lambda: len(tracked.messages) == 3)
    first, _, none = tracked.messages
    assert first["schema"] == "sli.tracks/1" and first["source"] == "laser"
    assert first["frame"] == "odom" and first["tracks_stamp_ns"] == 77
    assert first["tracks"] == [
        {"id": 3, "x": 1.0, "y": 2.0, "vx": 0.5, "vy": -0.125},
        {"id": 8, "x": -0.5, "y": 4.25, "vx": 0.0, "vy": 1.0},
    ]
    assert first["legs"] == [[1.1, 2.0], [0.9, 2.0]]
    assert none["tracks"] == [] and none["legs"] == [] and none["tracks_stamp_ns"] is None


def test_stats_once_per_period_made_only_when_due_and_kept_for_status(link):
    robot, operator = link
    calls = []

    def figures():
        calls.append(1)
        return {"rate_hz": np.float64(59.9), "overruns": np.int64(2), "jitter": math.nan}

    with Telemetry(robot, ROBOT, stats_hz=1.0) as tel:
        stats, _sub = subscribe(operator, tel, "stats")
        start = time.monotonic_ns()
        published = sum(tel.publish_stats(start + i * PERIOD_60HZ, figures) for i in range(120))
        assert wait_for(lambda: len(stats.messages) == 2)
        reply = _status(operator)
    assert published == 2 and len(calls) == 2
    message = stats.messages[0]
    assert message["schema"] == "sli.stats/1"
    assert message["rate_hz"] == 59.9 and message["overruns"] == 2 and message["jitter"] is None
    assert reply["last_stats"] == {"rate_hz": 59.9, "overruns": 2, "jitter": None}


def test_events_are_published_at_once_and_reserved_fields_refused(link):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        events, _sub = subscribe(operator, tel, "events")
        assert tel.event("safety", state="stop", previous="run", reasons=["cliff"])
        assert tel.event("device", name="laser", connected=False, detail="timeout")
        with pytest.raises(TypeError, match="seq"):
            tel.event("beep", seq=3)
        assert wait_for(lambda: len(events.messages) == 2)
    safety, device = events.messages
    assert safety["schema"] == "sli.event/1" and safety["kind"] == "safety"
    assert safety["reasons"] == ["cliff"] and safety["previous"] == "run"
    assert device["kind"] == "device" and device["connected"] is False
    assert [safety["seq"], device["seq"]] == [0, 1]
    assert all(c == zenoh.CongestionControl.DROP for c in events.congestion)


# ---- liveliness and status ------------------------------------------------------------------


def test_liveliness_token_seen_while_open_and_lost_on_close(link):
    robot, operator = link
    news = []
    tel = Telemetry(robot, ROBOT)
    watcher = operator.liveliness().declare_subscriber(
        f"sli/{ROBOT}/alive", lambda sample: news.append(sample.kind), history=True
    )
    assert wait_for(lambda: news == [zenoh.SampleKind.PUT])
    tel.close()
    assert wait_for(lambda: news == [zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE])
    tel.close()  # twice is fine
    now = time.monotonic_ns()
    assert not tel.publish_state(now, **state_kwargs(now))
    watcher.undeclare()


def _alive(session: zenoh.Session) -> bool:
    return bool(list(session.liveliness().get(f"sli/{ROBOT}/alive", timeout=0.5)))


def _status(session: zenoh.Session) -> dict:
    assert wait_for(lambda: _alive(session))
    replies = list(session.get(f"sli/{ROBOT}/status", timeout=3.0))
    assert len(replies) == 1
    assert replies[0].ok is not None, replies[0].err.payload.to_string()
    assert str(replies[0].ok.encoding) == "application/json"
    return json.loads(replies[0].ok.payload.to_bytes())


def test_status_query_answers_with_version_uptime_and_runtime_part(link):
    robot, operator = link
    provider = {"model": {"sli.obs_spec": "v1"}, "safety": {"state": "run"}}
    with Telemetry(robot, ROBOT, accept_goals=True, status=lambda: provider):
        reply = _status(operator)
    assert reply["schema"] == "sli.status/1" and reply["robot"] == ROBOT
    assert reply["version"] == "0.1.0"
    assert 0 <= reply["uptime_s"] < 30
    assert reply["runtime"] == provider
    assert reply["telemetry"]["accept_goals"] is True
    assert reply["estop"] == {"active": False, "reason": ""}
    assert reply["last_stats"] is None


def test_status_provider_failure_becomes_an_error_reply(link):
    robot, operator = link

    def broken():
        raise RuntimeError("model not loaded")

    with Telemetry(robot, ROBOT, status=broken):
        assert wait_for(lambda: _alive(operator))
        replies = list(operator.get(f"sli/{ROBOT}/status", timeout=3.0))
    assert len(replies) == 1 and replies[0].err is not None
    assert "model not loaded" in replies[0].err.payload.to_string()
    assert str(replies[0].err.encoding) == "text/plain"


# ---- inputs ---------------------------------------------------------------------------------


def test_estop_latches_and_clears_only_after_the_loop_saw_it(link):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        events, _sub = subscribe(operator, tel, "events")
        assert tel.estop() == (False, "")
        send(operator, "estop", json.dumps({"stop": True, "reason": "operator"}))
        assert wait_for(lambda: tel.estop()[0])
        assert tel.estop() == (True, "operator")  # latched
        send(operator, "estop", json.dumps({"stop": False, "reason": "all clear"}))
        assert wait_for(lambda: not tel.estop()[0])
        assert tel.estop() == (False, "all clear")
        # Stop and clear both arrive before the loop looks: the stop is still seen once.
        send(operator, "estop", json.dumps({"stop": True, "reason": "blink"}))
        send(operator, "estop", json.dumps({"stop": False}))
        assert wait_for(lambda: len(events.messages) == 4)
        assert tel.estop() == (True, "blink")
        assert tel.estop() == (False, "")
    assert [(e["kind"], e["stop"]) for e in events.messages] == [
        ("estop", True),
        ("estop", False),
        ("estop", True),
        ("estop", False),
    ]


@pytest.mark.parametrize(
    "payload",
    [b"stop!", b'{"stop": "yes"}', b'{"halt": true}', b"[true]", b'{"stop": false, "x": 1}'],
)
def test_malformed_estop_stops_the_robot(link, payload):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        send(operator, "estop", payload)
        assert wait_for(lambda: tel.estop()[0])
        assert tel.estop()[1].startswith("malformed e-stop")


def test_goal_ignored_unless_accepted_and_reported(link):
    robot, operator = link
    with Telemetry(robot, ROBOT, accept_goals=False) as tel:
        events, _sub = subscribe(operator, tel, "events")
        send(operator, "goal", json.dumps({"x": 1.0, "y": 2.0}))
        assert wait_for(lambda: events.messages)
        assert tel.take_goal() is None
    event = events.messages[0]
    assert event["kind"] == "goal_rejected" and event["source"] == "zenoh"
    assert "--accept-goals" in event["reason"]


def test_goal_accepted_latest_wins_and_taken_once(link):
    robot, operator = link
    with Telemetry(robot, ROBOT, accept_goals=True) as tel:
        send(operator, "goal", json.dumps({"x": 1.0, "y": 2.0}))
        assert wait_for(lambda: (goal := tel.take_goal()) and goal == (1.0, 2.0, None))
        publisher = operator.declare_publisher(f"sli/{ROBOT}/goal")
        assert wait_for(lambda: publisher.matching_status.matching)
        publisher.put(json.dumps({"x": 5.0, "y": 5.0}))
        publisher.put(json.dumps({"x": 3, "y": -4.5, "yaw": 1.5, "frame": "odom"}))
        time.sleep(0.3)  # both delivered, in order, over one reliable publisher
        assert tel.take_goal() == (3.0, -4.5, 1.5)
        assert tel.take_goal() is None


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b'{"x": NaN, "y": 0}', "not a number JSON allows"),
        (b'{"x": Infinity, "y": 0}', "not a number JSON allows"),
        (b'{"x": 1e400, "y": 0}', "not finite"),
        (b'{"x": "1", "y": 0}', "x must be a number"),
        (b'{"x": true, "y": 0}', "x must be a number"),
        (b'{"x": 1}', "missing y"),
        (b'{"x": 1, "y": 2, "theta": 0}', "unknown field theta"),
        (b'{"x": 1, "y": 2, "frame": "map"}', "frame must be"),
        (b"go there", "not JSON"),
        (b"[1, 2]", "expected a JSON object"),
        (b'{"x": 1, "y": 2, "yaw": NaN}', "not a number JSON allows"),
    ],
)
def test_malformed_goal_rejected_with_an_event_and_never_queued(link, payload, reason):
    robot, operator = link
    with Telemetry(robot, ROBOT, accept_goals=True) as tel:
        events, _sub = subscribe(operator, tel, "events")
        send(operator, "goal", payload)
        assert wait_for(lambda: events.messages)
        assert tel.take_goal() is None
    event = events.messages[0]
    assert event["kind"] == "goal_rejected" and event["input"] == "goal"
    assert reason in event["reason"]


def test_rejection_events_are_rate_limited_and_count_what_they_skip(link):
    robot, operator = link
    with Telemetry(robot, ROBOT, accept_goals=True) as tel:
        events, _sub = subscribe(operator, tel, "events")
        publisher = operator.declare_publisher(f"sli/{ROBOT}/goal")
        assert wait_for(lambda: publisher.matching_status.matching)
        for _ in range(20):
            publisher.put(b"{}")
        time.sleep(0.6)  # past one rejection period (0.5 s) before the next bad goal
        publisher.put(b"{}")
        assert wait_for(lambda: len(events.messages) == 2)
        time.sleep(0.1)
    assert [e["suppressed"] for e in events.messages] == [0, 19]


def test_pedestrian_tracks_validated_and_stamped_on_arrival(link):
    robot, operator = link
    clock = iter(range(5_000_000_000, 6_000_000_000, 1_000_000))
    with Telemetry(robot, ROBOT, clock=lambda: next(clock)) as tel:
        assert tel.latest_tracks() is None
        tracks = [
            {"id": 7, "x": 1.5, "y": -2.0, "vx": 0.5, "vy": 0.0},
            {"id": 9, "x": 0.0, "y": 3.0, "vx": -0.2, "vy": 1.1},
        ]
        send(operator, "pedestrians", json.dumps({"tracks": tracks, "age_s": 0.25}))
        assert wait_for(lambda: tel.latest_tracks() is not None)
    got = tel.latest_tracks()
    assert got.ids.tolist() == [7, 9] and got.ids.dtype == np.int64
    assert got.positions.dtype == np.float32 and got.positions.shape == (2, 2)
    assert np.allclose(got.positions, [[1.5, -2.0], [0.0, 3.0]])
    assert np.allclose(got.velocities, [[0.5, 0.0], [-0.2, 1.1]])
    assert got.stamp_ns == 5_000_000_000 - 250_000_000


def test_empty_track_list_is_a_fresh_no_pedestrians_reading(link):
    robot, operator = link
    with Telemetry(robot, ROBOT, clock=lambda: 42) as tel:
        send(operator, "pedestrians", b'{"tracks": [], "frame": "odom"}')
        assert wait_for(lambda: tel.latest_tracks() is not None)
        assert tel.latest_tracks().positions.shape == (0, 2)
        assert tel.latest_tracks().stamp_ns == 42


@pytest.mark.parametrize(
    ("tracks", "reason"),
    [
        ([{"id": 1, "x": 0, "y": 0, "vx": 30.0, "vy": 0}], "beyond"),
        ([{"id": 1, "x": 0, "y": 0, "vx": 8.0, "vy": 8.0}], "speed above"),
        ([{"id": 1, "x": 0, "y": 0, "vx": 0, "vy": 0}] * 2, "unique"),
        ([{"id": 1, "x": 0, "y": 0, "vx": 0}], "missing vy"),
        ([{"id": -1, "x": 0, "y": 0, "vx": 0, "vy": 0}], "id must be"),
        ([{"id": 1.5, "x": 0, "y": 0, "vx": 0, "vy": 0}], "id must be"),
        ([[1, 0, 0, 0, 0]], "must be an object"),
    ],
)
def test_invalid_tracks_rejected_and_previous_tracks_kept(link, tracks, reason):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        events, _sub = subscribe(operator, tel, "events")
        send(operator, "pedestrians", b'{"tracks": [{"id": 1, "x": 1, "y": 1, "vx": 0, "vy": 0}]}')
        assert wait_for(lambda: tel.latest_tracks() is not None)
        before = tel.latest_tracks()
        send(operator, "pedestrians", json.dumps({"tracks": tracks}))
        assert wait_for(lambda: events.messages)
        assert tel.latest_tracks() is before
    event = events.messages[0]
    assert event["kind"] == "input_rejected" and event["input"] == "pedestrians"
    assert reason in event["reason"]


def test_robot_id_must_be_one_key_chunk(link):
    robot, _operator = link
    for bad in ("a/b", "*", "**", "r$1", "", "a b"):
        with pytest.raises(ValueError, match="robot id"):
            check_robot_id(bad)
    with pytest.raises(ValueError, match="robot id"):
        Telemetry(robot, "sli/*")
    assert not robot.is_closed()
    owned = open_session(ZenohOptions(listen=(loopback_endpoint(),), multicast=False))
    with pytest.raises(ValueError, match="robot id"):
        Telemetry(owned, "a/b", own_session=True)
    assert owned.is_closed()
    assert check_robot_id("tb2-lab.01_a") == "tb2-lab.01_a"
