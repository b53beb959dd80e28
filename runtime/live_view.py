"""`sli-runtime --foxglove`: a live view for Foxglove, through the foxglove-sdk WebSocket server.

Off by default, and bound to 127.0.0.1 unless `--foxglove-host` names another address: the
server has no access control, so whoever reaches it sees the robot's sensors (reach it from
another machine through an SSH tunnel). Its channels carry the messages of `ros2.outputs` in
CDR with their `ros2msg` schemas, as format-2 recordings do, so Foxglove shows a running robot
as it shows its recordings. A channel no client subscribes to encodes nothing. The view only
shows: nothing a client sends reaches the robot.

foxglove-sdk is the `live` extra (`pip install '.[live]'` in the source tree, or
`pip install foxglove-sdk` into an installed venv); without it `--foxglove` is refused in one line.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from sli.drivers import ros2_types as t
from sli.runtime.ros2.options import OutputSettings
from sli.runtime.ros2.outputs import TOPICS, ReadingsPublisher

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
EXTRA = "live"
REQUIREMENT = "foxglove-sdk>=0.30"  # as the extra in pyproject.toml says


class LiveViewError(RuntimeError):
    """The live view cannot start; the message is one line."""


def _foxglove() -> Any:
    try:
        import foxglove
    except ImportError:
        raise LiveViewError(
            f"--foxglove needs foxglove-sdk, the `{EXTRA}` extra: pip install '{REQUIREMENT}'"
        ) from None
    return foxglove


class _Channel:
    """One topic as a foxglove channel; `matched` while some client subscribes to it."""

    def __init__(self, foxglove: Any, context: Any, topic: str, typename: str) -> None:
        self.typename = typename
        self.matched = False
        definition = t.msgdef(typename).encode()
        schema = foxglove.Schema(name=typename, encoding="ros2msg", data=definition)
        self.channel = foxglove.Channel(
            topic, schema=schema, message_encoding="cdr", context=context
        )

    def put(self, cdr: bytes, source_ns: int | None = None) -> bool:
        self.channel.log(cdr, log_time=source_ns)
        return True


class _Subscriptions:
    """The server's listener (called on its threads): keeps each channel's `matched`."""

    def __init__(self, channels: dict[int, _Channel]) -> None:
        self._channels = channels
        self._clients: dict[int, set[int]] = {channel_id: set() for channel_id in channels}
        self._lock = threading.Lock()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._update(channel.id, client.id, add=True)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self._update(channel.id, client.id, add=False)

    def _update(self, channel_id: int, client_id: int, *, add: bool) -> None:
        with self._lock:
            clients = self._clients.get(channel_id)
            if clients is None:
                return
            if add:
                clients.add(client_id)
            else:
                clients.discard(client_id)
            self._channels[channel_id].matched = bool(clients)


class LiveView:
    """The WebSocket server and its channels. `clock` is the loop's clock: stamps are its times
    moved onto the UNIX epoch, as on ROS 2."""

    def __init__(
        self,
        settings: OutputSettings,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        foxglove = _foxglove()
        # Its own context, so that nothing else logged in this process shows up; the SDK holds
        # it weakly: without this reference the channels lose the server.
        self._context = context = foxglove.Context()
        channels = {
            name: _Channel(foxglove, context, "/" + topic.lstrip("/"), typename)
            for name, (topic, typename) in TOPICS.items()
        }
        listener = _Subscriptions({c.channel.id(): c for c in channels.values()})
        try:
            self.server = foxglove.start_server(
                name="sli-runtime", host=host, port=port, context=context, server_listener=listener
            )
        except RuntimeError as err:  # foxglove's own error: bind failures, bad addresses
            raise LiveViewError(f"Foxglove live view on {host}:{port}: {err}") from None
        self.url = f"ws://{host}:{self.server.port}"
        self._channels = channels
        self.outputs = ReadingsPublisher(channels, settings, time.time_ns() - clock())

    def publish(self, now_ns: int, **readings: Any) -> None:
        """The tick's readings, as `ros2.outputs.ReadingsPublisher.publish` takes them."""
        self.outputs.publish(now_ns, **readings)

    def close(self) -> None:
        self.server.stop()
        for channel in self._channels.values():
            channel.channel.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
