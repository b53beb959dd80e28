"""Zenoh telemetry of the runtime: what the loop publishes and the guarded inputs it accepts.

Key space under `sli/<robot_id>/` (DESIGN.md): publishers `state`, `scan`, `maps`, `stats`,
`events`; liveliness token `alive`; queryable `status`; subscribers `estop` (always),
`goal` (honoured only with `accept_goals`) and `pedestrians`. Payload schemas: docs/telemetry.md.

The loop thread only ever calls `publish_*`, `event` and the mailbox getters. None of them
waits: publishers use congestion control DROP, rate limiting happens before any encoding,
nothing is encoded for a topic nobody subscribes to, and inputs arrive on zenoh's threads
into a mailbox that the loop reads in a few hundred nanoseconds.
"""

from __future__ import annotations

import itertools
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from importlib import metadata
from typing import Any

import numpy as np
import zenoh

from sli.drivers.base import Odometry, Scan, Tracks
from sli.runtime.telemetry_payloads import (
    EVENT_SCHEMA,
    HEADER_KEYS,
    MAPS_SCHEMA,
    MAX_REASON_CHARS,
    SCAN_SCHEMA,
    STATE_SCHEMA,
    STATS_SCHEMA,
    STATUS_SCHEMA,
    TRACKS_SCHEMA,
    Goal,
    MapsEncoder,
    PayloadError,
    ScanEncoder,
    dumps_compact,
    encode_state,
    parse_estop,
    parse_goal,
    parse_pedestrians,
    plain_json,
    tracks_fields,
)

DEFAULT_STATE_HZ = 30.0
DEFAULT_SCAN_HZ = 5.0
DEFAULT_MAPS_HZ = 2.0
DEFAULT_STATS_HZ = 1.0
# Per input: a flood of inputs must not become a flood of events. E-stop messages may come in
# short bursts from a person (stop, release, stop), so that input reports a few at once.
INPUT_EVENTS_HZ = 2.0
INPUT_EVENT_BURST = {"estop": 5, "goal": 1, "pedestrians": 1}
DEFAULT_TRACKS_HZ = 10.0
TRACKS_TOPIC = "pedestrians/tracked"  # the tracks the loop used; the input is `pedestrians`

_ROBOT_ID = re.compile(r"[A-Za-z0-9_.-]+")
_PUBLISHED = ("state", "scan", "maps", "stats", "events", TRACKS_TOPIC)
_INPUTS = ("estop", "goal", "pedestrians")


def check_robot_id(robot_id: str) -> str:
    """A robot id is one key-expression chunk: letters, digits, `_`, `.`, `-`.
    Usable as an argparse `type`."""
    if not _ROBOT_ID.fullmatch(robot_id):
        raise ValueError(f"robot id {robot_id!r}: use letters, digits, '_', '.' or '-'")
    return robot_id


def topic_key(robot_id: str, topic: str) -> str:
    return f"sli/{robot_id}/{topic}"


class RateLimiter:
    """At most `hz` admissions per second on average, phase-locked to the first admission.

    A call up to half a caller period early (a quarter of ours at most) counts as on time, so a
    jittery 60 Hz loop publishes a 30 Hz topic on exactly every second tick instead of slipping
    to every third; after a stall it resumes at the rate instead of bursting to catch up.
    `hz <= 0` never admits; `hz = inf` always admits."""

    def __init__(self, hz: float) -> None:
        self.period_ns = 0 if hz == float("inf") else (-1 if hz <= 0 else round(1e9 / hz))
        self._next_ns: int | None = None
        self._last_call_ns: int | None = None

    def due(self, now_ns: int) -> bool:
        if self.period_ns <= 0:
            return self.period_ns == 0
        previous, self._last_call_ns = self._last_call_ns, now_ns
        slack = self.period_ns // 4
        if previous is not None:
            slack = min(slack, max(0, now_ns - previous) // 2)
        if self._next_ns is not None and now_ns < self._next_ns - slack:
            return False
        next_ns = now_ns if self._next_ns is None else self._next_ns
        self._next_ns = max(next_ns + self.period_ns, now_ns + self.period_ns - slack)
        return True


class EventBudget:
    """A token bucket: up to `burst` admissions at once, refilled at `hz` per second, and a
    count of the calls it refused since the last admission. Thread-safe."""

    def __init__(self, hz: float, burst: int) -> None:
        self._period_ns = round(1e9 / hz)
        self._burst = burst
        self._tokens = float(burst)
        self._last_ns: int | None = None
        self._refused = 0
        self._lock = threading.Lock()

    def admit(self, now_ns: int) -> int | None:
        """None when refused; else how many calls were refused since the last admission."""
        with self._lock:
            if self._last_ns is not None:
                elapsed = max(0, now_ns - self._last_ns)
                self._tokens = min(self._burst, self._tokens + elapsed / self._period_ns)
            self._last_ns = now_ns
            if self._tokens < 1.0:
                self._refused += 1
                return None
            self._tokens -= 1.0
            refused, self._refused = self._refused, 0
            return refused


class _Topic:
    """A DROP publisher that knows whether anyone is listening."""

    def __init__(self, session: zenoh.Session, key: str, hz: float) -> None:
        self.key = key
        self.limiter = RateLimiter(hz)
        self.publisher = session.declare_publisher(
            key,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        self.seq = itertools.count()
        self.matched = False
        # Listen first, then read: a change in between reaches the listener, none is lost.
        self._listener = self.publisher.declare_matching_listener(self._on_matching)
        self.matched = self.publisher.matching_status.matching

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.matched = status.matching

    def undeclare(self) -> None:
        self._listener.undeclare()
        self.publisher.undeclare()


class Telemetry:
    """Publishers, liveliness token, status queryable and input mailbox of one robot.

    `session` stays the caller's unless `own_session`; `status` returns the runtime's part of
    the `status` reply (model metadata, safety state, ...) and is called on a zenoh thread;
    `clock` stamps arriving pedestrian tracks and events raised by inputs, and must be the
    loop's clock (its virtual clock under `--fast`)."""

    def __init__(
        self,
        session: zenoh.Session,
        robot_id: str,
        *,
        state_hz: float = DEFAULT_STATE_HZ,
        scan_hz: float = DEFAULT_SCAN_HZ,
        maps_hz: float = DEFAULT_MAPS_HZ,
        stats_hz: float = DEFAULT_STATS_HZ,
        accept_goals: bool = False,
        status: Callable[[], Mapping[str, Any]] | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
        own_session: bool = False,
    ) -> None:
        self._session = session
        self._own_session = own_session
        self._closed = False
        self._entities: list[Any] = []
        try:
            self.robot_id = check_robot_id(robot_id)
        except ValueError:
            self.close()  # an owned session must not outlive a refused start
            raise
        self.accept_goals = accept_goals
        self._status = status
        self._clock = clock
        self._started_ns = time.monotonic_ns()
        self._version = _package_version()
        self._rates = {"state": state_hz, "scan": scan_hz, "maps": maps_hz, "stats": stats_hz}
        self._rates[TRACKS_TOPIC] = DEFAULT_TRACKS_HZ
        self.publish_errors = 0
        self._last_stats: dict[str, Any] | None = None
        self._scan_encoder = ScanEncoder()
        self._maps_encoder = MapsEncoder()

        # Mailbox. Goals: latest wins (a deque's append/popleft are atomic). Tracks: one
        # reference swap. E-stop: a lock held for a few assignments, see estop().
        self._goals: deque[Goal] = deque(maxlen=1)
        self._tracks: Tracks | None = None
        self._estop_lock = threading.Lock()
        self._estop_active = False
        self._estop_reason = ""
        self._estop_unseen = False  # a stop that the loop has not read yet
        self._estop_clear: str | None = None  # a clear request waiting for that read
        self._input_keys = {name: topic_key(robot_id, name) for name in _INPUTS}
        self._input_events = {
            name: EventBudget(INPUT_EVENTS_HZ, INPUT_EVENT_BURST[name]) for name in _INPUTS
        }

        try:
            self._topics = {
                name: _Topic(
                    session, topic_key(robot_id, name), self._rates.get(name, float("inf"))
                )
                for name in _PUBLISHED
            }
            self._entities += [
                session.declare_subscriber(self._input_keys[name], getattr(self, f"_on_{name}"))
                for name in _INPUTS
            ]
            self._entities.append(
                session.declare_queryable(topic_key(robot_id, "status"), self._on_status_query)
            )
            self._token = session.liveliness().declare_token(topic_key(robot_id, "alive"))
        except BaseException:
            self.close()
            raise

    # ---- publishing (loop thread) ---------------------------------------------------------

    def listening(self, topic: str) -> bool:
        """Whether some subscriber matches `topic` ("state", "scan", ...)."""
        return self._topics[topic].matched

    def publish_state(
        self,
        now_ns: int,
        *,
        odom: Odometry | None,
        command: tuple[float, float],
        beep: bool,
        beep_prob: float | None,
        goal: Goal | None,
        safety: str,
        reasons: Sequence[str] = (),
    ) -> bool:
        """Call every tick; publishes at most `state_hz`. True when a message went out."""
        topic = self._topics["state"]
        if not (topic.matched and topic.limiter.due(now_ns)) or self._closed:
            return False
        header = self._header(topic, now_ns, STATE_SCHEMA)
        payload = encode_state(header, odom, command, beep, beep_prob, goal, safety, reasons)
        return self._put(topic, payload)

    def publish_scan(self, now_ns: int, scan: Scan | None) -> bool:
        """Call every tick; publishes at most `scan_hz`. The message carries the scan's stamp."""
        topic = self._topics["scan"]
        if scan is None or not (topic.matched and topic.limiter.due(now_ns)) or self._closed:
            return False
        return self._put(
            topic, self._scan_encoder.encode(self._header(topic, now_ns, SCAN_SCHEMA), scan)
        )

    def publish_tracks(
        self, now_ns: int, tracks: Tracks | None, legs: np.ndarray | None, source: str
    ) -> bool:
        """Call every tick with the tracks the loop used; publishes at most 10 Hz."""
        topic = self._topics[TRACKS_TOPIC]
        if not (topic.matched and topic.limiter.due(now_ns)) or self._closed:
            return False
        message = self._header(topic, now_ns, TRACKS_SCHEMA)
        message.update(tracks_fields(tracks, legs, source))
        return self._put(topic, dumps_compact(message))

    def publish_maps(
        self, now_ns: int, sensor_map: np.ndarray, ped_map: np.ndarray, resolution: float
    ) -> bool:
        """Call every tick with the observation maps (spec v1 shapes); at most `maps_hz`."""
        topic = self._topics["maps"]
        if not (topic.matched and topic.limiter.due(now_ns)) or self._closed:
            return False
        header = self._header(topic, now_ns, MAPS_SCHEMA)
        return self._put(topic, self._maps_encoder.encode(header, sensor_map, ped_map, resolution))

    def publish_stats(
        self, now_ns: int, stats: Mapping[str, Any] | Callable[[], Mapping[str, Any]]
    ) -> bool:
        """Call every tick with loop figures (or a callable making them, called only when due);
        at most `stats_hz`. The latest figures also go into the `status` reply."""
        topic = self._topics["stats"]
        if not topic.limiter.due(now_ns) or self._closed:
            return False
        figures = plain_json(stats() if callable(stats) else stats)
        self._last_stats = figures
        if not topic.matched:
            return False
        message = self._header(topic, now_ns, STATS_SCHEMA)
        message.update((key, value) for key, value in figures.items() if key not in HEADER_KEYS)
        return self._put(topic, dumps_compact(message))

    def event(self, kind: str, now_ns: int | None = None, **details: Any) -> bool:
        """Publish one event right away (from any thread), stamped `now_ns` or else `clock()`.
        Kinds and their fields are listed in docs/telemetry.md; `details` must not reuse the
        header names."""
        clash = HEADER_KEYS.intersection(details) | ({"kind"} & details.keys())
        if clash:
            raise TypeError(f"event field {sorted(clash)[0]!r} is reserved")
        topic = self._topics["events"]
        if not topic.matched or self._closed:
            return False
        stamp = self._clock() if now_ns is None else now_ns
        message = self._header(topic, stamp, EVENT_SCHEMA)
        message["kind"] = kind
        message.update(details)
        return self._put(topic, dumps_compact(message))

    def _header(self, topic: _Topic, now_ns: int, schema: str) -> dict[str, Any]:
        return {
            "schema": schema,
            "robot": self.robot_id,
            "seq": next(topic.seq),
            "stamp_ns": now_ns,
            "time": round(time.time(), 6),
        }

    def _put(self, topic: _Topic, payload: bytes) -> bool:
        try:
            topic.publisher.put(payload)
        except zenoh.ZError:
            self.publish_errors += 1  # a closing session; the loop must keep steering anyway
            return False
        return True

    # ---- mailbox (loop thread) ------------------------------------------------------------

    def take_goal(self) -> Goal | None:
        """The newest goal received since the last call, (x, y, yaw or None) in the odometry
        frame, or None. Only with `accept_goals`; checked for form, not for reachability."""
        try:
            return self._goals.popleft()
        except IndexError:
            return None

    def estop(self) -> tuple[bool, str]:
        """(active, reason) of the remote e-stop. A stop latches; a clear request releases it
        only after this method has reported the stop at least once, so that a stop followed
        quickly by a clear still stops the robot for a tick."""
        with self._estop_lock:
            if self._estop_clear is not None and not self._estop_unseen:
                self._estop_active, self._estop_reason = False, self._estop_clear
                self._estop_clear = None
            self._estop_unseen = False
            return self._estop_active, self._estop_reason

    def latest_tracks(self) -> Tracks | None:
        """The newest valid pedestrian tracks from `sli/<id>/pedestrians`, stamped on `clock`
        at arrival (minus the sender's `age_s`), or None before the first."""
        return self._tracks

    # ---- inputs (zenoh threads) -----------------------------------------------------------

    # Zenoh delivers a put on any key expression that covers an input key (`sli/<id>/*`,
    # `sli/**`, `sli/<id>/go$*`, ...) to that input's subscriber, and an ACL rule written for the
    # exact key does not match it: such samples are refused here, whoever sent them.

    def _on_estop(self, sample: zenoh.Sample) -> None:
        if self._foreign_key("estop", sample):
            return
        # Fail safe: anything on the e-stop key that is not a well-formed clear is a stop.
        try:
            stop, reason = parse_estop(_payload(sample))
        except Exception as err:  # whatever the parser raises, the robot stops
            stop, reason = True, f"malformed e-stop ({_one_line(err)})"
        with self._estop_lock:
            if stop:
                self._estop_active, self._estop_reason = True, reason or "remote e-stop"
                self._estop_unseen = True
                self._estop_clear = None
            elif self._estop_active:
                self._estop_clear = reason
        suppressed = self._input_events["estop"].admit(time.monotonic_ns())
        if suppressed is not None:
            self.event("estop", stop=stop, reason=reason, source="zenoh", suppressed=suppressed)

    def _on_goal(self, sample: zenoh.Sample) -> None:
        if self._foreign_key("goal", sample):
            return
        if not self.accept_goals:
            self._reject("goal", "goals over zenoh are off (sli-runtime --accept-goals)")
            return
        try:
            goal = parse_goal(_payload(sample))
        except Exception as err:  # a refused goal is reported, never a dead callback
            self._reject("goal", _one_line(err))
            return
        self._goals.append(goal)

    def _on_pedestrians(self, sample: zenoh.Sample) -> None:
        if self._foreign_key("pedestrians", sample):
            return
        arrival_ns = self._clock()
        try:
            self._tracks = parse_pedestrians(_payload(sample), arrival_ns)
        except Exception as err:
            self._reject("pedestrians", _one_line(err))

    def _foreign_key(self, name: str, sample: zenoh.Sample) -> bool:
        """True (and reported) when `sample` was put on another key expression than the
        input's own."""
        key = str(sample.key_expr)
        if key == self._input_keys[name]:
            return False
        shown = key if len(key) <= 80 else f"{key[:80]}..."
        self._reject(name, f"key expression {shown} is not the input's own key")
        return True

    def _reject(self, name: str, reason: str) -> None:
        suppressed = self._input_events[name].admit(time.monotonic_ns())
        if suppressed is None:
            return
        kind = "goal_rejected" if name == "goal" else "input_rejected"
        self.event(kind, input=name, reason=reason, source="zenoh", suppressed=suppressed)

    def _on_status_query(self, query: zenoh.Query) -> None:
        try:
            runtime = None if self._status is None else plain_json(self._status())
        except Exception as err:  # the provider is the loop's; report, don't kill the thread
            query.reply_err(
                f"status provider failed: {type(err).__name__}: {err}",
                encoding=zenoh.Encoding.TEXT_PLAIN,
            )
            return
        active, reason = self._estop_active, self._estop_reason
        reply = {
            "schema": STATUS_SCHEMA,
            "robot": self.robot_id,
            "version": self._version,
            "uptime_s": round((time.monotonic_ns() - self._started_ns) / 1e9, 3),
            "time": round(time.time(), 6),
            "telemetry": {
                "rates_hz": self._rates,
                "accept_goals": self.accept_goals,
                "publish_errors": self.publish_errors,
            },
            "estop": {"active": active, "reason": reason},
            "last_stats": self._last_stats,
            "runtime": runtime,
        }
        query.reply(
            topic_key(self.robot_id, "status"),
            dumps_compact(reply),
            encoding=zenoh.Encoding.APPLICATION_JSON,
        )

    # ---- shutdown -------------------------------------------------------------------------

    def close(self) -> None:
        """Drop the liveliness token first (subscribers see the robot go at once), then every
        other entity; close the session if it is ours. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        token = getattr(self, "_token", None)
        if token is not None:
            token.undeclare()
        for entity in self._entities:
            entity.undeclare()
        for topic in getattr(self, "_topics", {}).values():
            topic.undeclare()
        if self._own_session:
            self._session.close()

    def __enter__(self) -> Telemetry:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _one_line(err: Exception) -> str:
    """A refusal's reason: the parser's own message, or for anything it did not foresee the
    exception's type too; one line, bounded."""
    text = str(err) if isinstance(err, PayloadError) else f"{type(err).__name__}: {err}"
    text = " ".join(text.split())
    return text if len(text) <= MAX_REASON_CHARS else f"{text[: MAX_REASON_CHARS - 3]}..."


def _payload(sample: zenoh.Sample) -> bytes:
    if sample.kind != zenoh.SampleKind.PUT:
        raise PayloadError("a delete carries no value")
    return sample.payload.to_bytes()


def _package_version() -> str:
    try:
        return metadata.version("sli-runtime")
    except metadata.PackageNotFoundError:
        return "unknown"
