"""Hostile inputs over real zenoh sessions on loopback: samples on key expressions that cover
an input key, payloads built to crash a JSON parser (deep nesting, huge numbers, long ids), and
floods. Every one is refused with a rate-limited event; on the e-stop key it is a stop."""

from __future__ import annotations

import json
import time

import pytest
import zenoh
from zenoh_loopback import Collector, connected, handled, listening, loopback_endpoint, wait_for

from sli.runtime.telemetry import Telemetry
from sli.runtime.telemetry_payloads import (
    PayloadError,
    parse_estop,
    parse_goal,
    parse_pedestrians,
)

ROBOT = "h1"
DIGITS_400 = "9" * 400
DIGITS_5000 = "7" * 5000
DEEP = "[" * 2000 + "]" * 2000


def track(**fields: object) -> str:
    values = {"id": "1", "x": "0", "y": "0", "vx": "0", "vy": "0"} | fields
    return "{" + ", ".join(f'"{k}": {v}' for k, v in values.items()) + "}"


HOSTILE = {
    "estop": [
        DEEP,
        '{"stop": false, "reason": ' + DEEP + "}",
        '{"stop": ' + DIGITS_5000 + "}",
        '{"stop": false, "reason": "x", "n": ' + DIGITS_400 + "}",
        '{"stop": false, "reason": "x", "n": 1e400}',
    ],
    "goal": [
        DEEP,
        '{"x": ' + DEEP + ', "y": 0}',
        '{"x": ' + DIGITS_400 + ', "y": 0}',
        '{"x": -' + DIGITS_5000 + ', "y": 0}',
        '{"x": 1, "y": 1e400}',
        '{"x": 1, "y": 0.' + DIGITS_5000 + "}",
    ],
    "pedestrians": [
        DEEP,
        '{"tracks": [' + track(id=DIGITS_5000) + "]}",
        '{"tracks": [' + track(x=DIGITS_400) + "]}",
        '{"tracks": [' + track(vx="1e400") + "]}",
        '{"tracks": [' + track(y=DEEP) + "]}",
        '{"tracks": [], "age_s": ' + DIGITS_400 + "}",
    ],
}
PARSERS = {
    "estop": parse_estop,
    "goal": parse_goal,
    "pedestrians": lambda payload: parse_pedestrians(payload, 0),
}
CASES = [(name, payload) for name, payloads in HOSTILE.items() for payload in payloads]


@pytest.mark.parametrize(("name", "payload"), CASES)
def test_parsers_refuse_hostile_payloads_with_a_payload_error(name, payload):
    with pytest.raises(PayloadError) as caught:
        PARSERS[name](payload.encode())
    assert "\n" not in str(caught.value) and len(str(caught.value)) < 300


@pytest.fixture(scope="module")
def link():
    endpoint = loopback_endpoint()
    with listening(endpoint) as robot, connected(endpoint) as operator:
        yield robot, operator


def subscribe_events(session: zenoh.Session, tel: Telemetry) -> tuple[Collector, object]:
    events = Collector()
    subscriber = session.declare_subscriber(f"sli/{ROBOT}/events", events)
    assert wait_for(lambda: tel.listening("events"))
    return events, subscriber


def put(session: zenoh.Session, key: str, payloads: list[bytes]) -> None:
    publisher = session.declare_publisher(key)
    assert wait_for(lambda: publisher.matching_status.matching)
    for payload in payloads:
        publisher.put(payload)
    publisher.undeclare()


def test_hostile_estop_payloads_each_latch_a_stop(link):
    robot, operator = link
    for payload in HOSTILE["estop"]:
        with Telemetry(robot, ROBOT) as tel:
            put(operator, f"sli/{ROBOT}/estop", [payload.encode()])
            assert wait_for(lambda t=tel: t.estop()[0]), payload[:40]
            assert tel.estop()[1].startswith("malformed e-stop")


@pytest.mark.parametrize("name", ["goal", "pedestrians"])
def test_hostile_goals_and_tracks_are_rejected_with_an_event(link, name):
    robot, operator = link
    kind = "goal_rejected" if name == "goal" else "input_rejected"
    for payload in HOSTILE[name]:
        with Telemetry(robot, ROBOT, accept_goals=True) as tel:
            events, _sub = subscribe_events(operator, tel)
            put(operator, f"sli/{ROBOT}/{name}", [payload.encode()])
            assert wait_for(lambda e=events: e.messages), payload[:40]
            assert tel.take_goal() is None and tel.latest_tracks() is None
        event = events.messages[0]
        assert (event["kind"], event["input"]) == (kind, name)


COVERING = (
    "sli/h1/go$*",
    "sli/h1/est$*",
    "sli/h1/pedestrian$*",
    "sli/h1/*",
    "sli/*/*",
    "sli/**",
    "**",
)


def test_samples_on_covering_key_expressions_are_refused(link):
    robot, operator = link
    with Telemetry(robot, ROBOT, accept_goals=True) as tel:
        put(operator, f"sli/{ROBOT}/estop", [b'{"stop": true, "reason": "operator"}'])
        assert wait_for(lambda: tel.estop() == (True, "operator"))
        events, _sub = subscribe_events(operator, tel)
        for key in COVERING:
            put(operator, key, [b'{"stop": false, "reason": "released"}'])
            put(operator, key, [b'{"x": 1.0, "y": 2.0}'])
            put(operator, key, [b'{"tracks": []}'])
        assert handled(operator, ROBOT)
        assert tel.estop() == (True, "operator")
        assert tel.take_goal() is None
        assert tel.latest_tracks() is None

        # The operator's subscriber to the events gets the covering puts too: keep the events.
        def refusals() -> list[dict]:
            return [e for e in events.messages if e.get("schema") == "sli.event/1"]

        assert wait_for(lambda: len({e["input"] for e in refusals()}) == 3)
    for event in refusals():
        assert event["kind"] in ("goal_rejected", "input_rejected")
        assert "not the input's own key" in event["reason"]


def test_estop_events_are_rate_limited_and_count_what_they_skip(link):
    robot, operator = link
    with Telemetry(robot, ROBOT) as tel:
        events, _sub = subscribe_events(operator, tel)
        flood = [json.dumps({"stop": True, "reason": f"flood {i}"}).encode() for i in range(500)]
        put(operator, f"sli/{ROBOT}/estop", flood)
        assert wait_for(lambda: tel.estop() == (True, "flood 499"))
        assert handled(operator, ROBOT)
        reported_before = len(events.messages)
        # Once the budget refills, the next message is reported with the count it skipped.
        sent, deadline = 500, time.monotonic() + 5.0
        while len(events.messages) == reported_before:
            assert time.monotonic() < deadline, "the event budget never refilled"
            put(operator, f"sli/{ROBOT}/estop", [b'{"stop": true, "reason": "later"}'])
            sent += 1
            assert handled(operator, ROBOT)  # its event, if any, came before the answer
    reported = [e for e in events.messages if e["kind"] == "estop"]
    assert len(reported) < 20
    # The event and the answer to the last put travel on different keys, so the loop may put
    # once more after the awaited event was admitted; that put is counted by a later event.
    assert sum(e["suppressed"] for e in reported) + len(reported) in (sent - 1, sent)
