"""ROS 2 publishers and subscriptions on a zenoh session, in the formats of rmw_zenoh_cpp.

From rmw_zenoh's design document (docs/design.md of ros2/rmw_zenoh):

- data key: `<domain_id>/<fully qualified topic, no leading slash>/<dds type name>/<type hash>`;
- liveliness tokens, where a mangled name has each `/` replaced by `%` and `%` stands for an
  empty enclave or namespace:
  node `@ros2_lv/<domain>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node>`,
  publisher / subscription
  `@ros2_lv/<domain>/<zid>/<node_id>/<entity_id>/MP|MS/<enclave>/<namespace>/<node>/`
  `<mangled topic>/<dds type name>/<type hash>/<qos>`;
- every put carries an attachment: sequence number (int64 LE), source time (int64 LE, ns since
  the UNIX epoch), the GID length (one byte, 16) and the 16-byte publisher GID.

`ros2 topic list / echo` with `RMW_IMPLEMENTATION=rmw_zenoh_cpp` build their graph from the
tokens and read the data keys; nothing here needs ROS installed.
"""

from __future__ import annotations

import itertools
import os
import re
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from sli.drivers.ros2_types import dds_name, type_hash
from sli.runtime.ros2.options import MAX_DOMAIN_ID

LIVELINESS_PREFIX = "@ros2_lv"
# The QoS chunk of a token for the default profile (reliable, volatile, keep last 10): empty
# fields mean "the default", as rmw_zenoh writes them.
DEFAULT_QOS = "::,10:,:,:,,"
GID_SIZE = 16
ATTACHMENT = struct.Struct("<qqB16s")

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class Ros2NameError(ValueError):
    """A node name, namespace or topic that ROS 2 would refuse; one line for users."""


def check_node_name(name: str) -> str:
    if not _NAME.fullmatch(name):
        raise Ros2NameError(f"ROS 2 node name {name!r}: use letters, digits and '_'")
    return name


def check_namespace(namespace: str) -> str:
    """'' or '/a/b' (a trailing slash is dropped)."""
    parts = namespace.strip("/").split("/") if namespace.strip("/") else []
    if not all(_NAME.fullmatch(part) for part in parts):
        raise Ros2NameError(f"ROS 2 namespace {namespace!r}: use /name/name...")
    return "/" + "/".join(parts) if parts else ""


def fully_qualified(namespace: str, topic: str) -> str:
    """`/scan` stays absolute; `scan` is placed under the namespace."""
    if topic.startswith("/"):
        return topic
    return f"{namespace}/{topic}"


def mangle(name: str) -> str:
    return name.replace("/", "%") or "%"


def data_key(domain_id: int, topic_fqn: str, typename: str) -> str:
    return f"{domain_id}/{topic_fqn.lstrip('/')}/{dds_name(typename)}/{type_hash(typename)}"


def encode_attachment(sequence: int, source_ns: int, gid: bytes) -> bytes:
    return ATTACHMENT.pack(sequence, source_ns, GID_SIZE, gid)


def decode_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source time ns, GID); ValueError if it is not rmw_zenoh's layout."""
    if len(data) != ATTACHMENT.size:
        raise ValueError(f"attachment of {len(data)} bytes, expected {ATTACHMENT.size}")
    sequence, source_ns, size, gid = ATTACHMENT.unpack(data)
    if size != GID_SIZE:
        raise ValueError(f"GID length {size}, expected {GID_SIZE}")
    return sequence, source_ns, gid


@dataclass(frozen=True)
class NodeName:
    domain_id: int
    namespace: str  # '' or '/a/b'
    name: str


class Node:
    """One ROS 2 node on a zenoh session: its `NN` token, and the publishers and subscriptions
    created through it (each with its own token). `close()` undeclares everything."""

    NODE_ID = 0

    def __init__(self, session: zenoh.Session, node: NodeName) -> None:
        if not 0 <= node.domain_id <= MAX_DOMAIN_ID:
            raise Ros2NameError(f"ROS 2 domain id {node.domain_id}: use 0..{MAX_DOMAIN_ID}")
        check_node_name(node.name)
        self.node = NodeName(node.domain_id, check_namespace(node.namespace), node.name)
        self.session = session
        self.zid = str(session.zid())
        self._entity_ids = itertools.count(self.NODE_ID + 1)
        self._entities: list[Publisher | Subscription] = []
        self._closed = False
        self._token = session.liveliness().declare_token(self._token_key(self.NODE_ID, "NN"))

    def _token_key(self, entity_id: int, kind: str, entity: str = "") -> str:
        node = self.node
        key = (
            f"{LIVELINESS_PREFIX}/{node.domain_id}/{self.zid}/{self.NODE_ID}/{entity_id}/{kind}/"
            f"%/{mangle(node.namespace)}/{node.name}"
        )
        return f"{key}/{entity}" if entity else key

    def _entity(self, kind: str, topic: str, typename: str) -> tuple[str, str]:
        """(data key, liveliness token key) of a new publisher or subscription."""
        fqn = fully_qualified(self.node.namespace, topic)
        entity = f"{mangle(fqn)}/{dds_name(typename)}/{type_hash(typename)}/{DEFAULT_QOS}"
        token = self._token_key(next(self._entity_ids), kind, entity)
        return data_key(self.node.domain_id, fqn, typename), token

    def publisher(self, topic: str, typename: str) -> Publisher:
        key, token = self._entity("MP", topic, typename)
        publisher = Publisher(self.session, key, token, typename)
        self._entities.append(publisher)
        return publisher

    def subscription(
        self,
        topic: str,
        typename: str,
        callback: Callable[[zenoh.Sample], None],
        foreign: Callable[[str], None],
    ) -> Subscription:
        """Subscribes to `topic` with any type hash: Humble's rmw_zenoh publishes
        `TypeHashNotSupported` there; the type name still has to match. `foreign` gets the key
        of a sample that was not put on the topic's own data key."""
        key, token = self._entity("MS", topic, typename)
        any_hash = key.rsplit("/", 1)[0] + "/*"
        subscription = Subscription(self.session, any_hash, token, callback, foreign)
        self._entities.append(subscription)
        return subscription

    def close(self) -> None:
        """Undeclare the entities, then the node. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        for entity in self._entities:
            entity.close()
        self._entities.clear()
        self._token.undeclare()


class Publisher:
    """A DROP publisher of CDR bytes that knows whether anyone listens (like the telemetry's)."""

    def __init__(self, session: zenoh.Session, key: str, token: str, typename: str) -> None:
        self.key = key
        self.token_key = token
        self.typename = typename
        self.gid = os.urandom(GID_SIZE)
        self._sequence = itertools.count(1)
        self._publisher = session.declare_publisher(
            key,
            encoding=zenoh.Encoding.APPLICATION_CDR,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        self.matched = False
        # Listen first, then read: a change in between reaches the listener.
        self._listener = self._publisher.declare_matching_listener(self._on_matching)
        self.matched = self._publisher.matching_status.matching
        self._token = session.liveliness().declare_token(token)

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.matched = status.matching

    def put(self, cdr: bytes, source_ns: int | None = None) -> bool:
        stamp = time.time_ns() if source_ns is None else source_ns
        attachment = encode_attachment(next(self._sequence), stamp, self.gid)
        try:
            self._publisher.put(cdr, attachment=attachment)
        except zenoh.ZError:
            return False  # a closing session; the loop keeps steering
        return True

    def close(self) -> None:
        self._token.undeclare()
        self._listener.undeclare()
        self._publisher.undeclare()


class Subscription:
    """Takes the topic's data key with any type hash (`key` ends in `/*`). Zenoh also delivers
    a put on any covering key expression (`0/**`, `0/goal_pose/*/*`, `0/go$*`), which an ACL
    rule written for the exact key does not match: such samples go to `foreign` instead."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        token: str,
        callback: Callable[[zenoh.Sample], None],
        foreign: Callable[[str], None],
    ) -> None:
        self.key = key
        self.token_key = token
        self._prefix = key.removesuffix("*")
        self._callback, self._foreign = callback, foreign
        self._subscriber = session.declare_subscriber(key, self._deliver)
        self._token = session.liveliness().declare_token(token)

    def owns(self, key: str) -> bool:
        """`key` is this topic's data key with one literal hash chunk."""
        chunk = key.removeprefix(self._prefix)
        return key.startswith(self._prefix) and bool(chunk) and not any(c in chunk for c in "/*$")

    def _deliver(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if self.owns(key):
            self._callback(sample)
        else:
            self._foreign(key)

    def close(self) -> None:
        self._token.undeclare()
        self._subscriber.undeclare()
