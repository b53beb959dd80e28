"""A protocol session and a device emulator joined without a port, on a virtual clock.

    clock = VirtualClock()
    link = InProcessLink(ScipSession(), HokuyoEmulator("UTM-30LX", clock=clock), clock)
    link.open()
    link.run_until(lambda: link.scans, timeout_s=5.0)

Bytes pass at once in both directions, and the clock jumps to the next moment anything is due
(the emulator's next frame or scan, the session's next read at most `read_period_s` later, as
a serial read timeout gives it). So a protocol test runs the exchange the drivers run over a
pty, without threads, sleeps or wall-clock time, and gives the same result every run.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from sli.drivers.pty_device import DeviceModel

DEFAULT_READ_PERIOD_S = 0.02  # the pyserial drivers' read timeout


class VirtualClock:
    """Host time in ns that moves only when told to."""

    def __init__(self, start_ns: int = 1_000_000_000) -> None:
        self.now_ns = start_ns

    def __call__(self) -> int:
        return self.now_ns


class _Output(Protocol):
    writes: list[bytes]
    events: list[Any]


class Session(Protocol):
    def open(self, now_ns: int) -> Any: ...

    def feed(self, data: bytes, now_ns: int) -> Any: ...

    def deadline_ns(self) -> int | None: ...


class InProcessLink:
    """`session` (ScipSession or KobukiSession, run actively) talking to `device` (an emulator
    made with `clock=clock`, never started). Every output of the session is kept in `outputs`
    (`events` and `scans` / `feedback` gather theirs), every byte both ways in `wire`, as a
    recorder's raw tap sees them."""

    def __init__(
        self,
        session: Session,
        device: DeviceModel,
        clock: VirtualClock,
        *,
        read_period_s: float = DEFAULT_READ_PERIOD_S,
    ) -> None:
        self.session = session
        self.device = device
        self.clock = clock
        self.plugged = True  # False: the device lives on, but the two hear nothing of each other
        self._read_period_ns = int(read_period_s * 1e9)
        self.outputs: list[Any] = []
        self.wire: list[tuple[str, int, bytes]] = []  # (direction "rx" | "tx", ns, bytes)

    @property
    def events(self) -> list[Any]:
        return [e for out in self.outputs for e in out.events]

    @property
    def scans(self) -> list[Any]:
        return [s for out in self.outputs for s in out.scans]

    @property
    def feedback(self) -> list[Any]:
        return [f for out in self.outputs for f in out.feedback]

    def open(self) -> None:
        """The host opens the port: the session starts its set-up."""
        self._deliver(self.session.open(self.clock()))

    def step(self, until_ns: int | None = None) -> None:
        """Move the clock to the next moment something is due (never past `until_ns`), and let
        both sides act."""
        now = self.clock()
        due = [now + self._read_period_ns, self.device.next_due_ns(), self.session.deadline_ns()]
        self.clock.now_ns = max(min(t for t in [*due, until_ns] if t is not None), now + 1)
        data = self.device.poll(self.plugged)
        if data:
            self.wire.append(("rx", self.clock(), data))
        self._deliver(self.session.feed(data, self.clock()))

    def run_for(self, seconds: float) -> None:
        """Step until exactly `seconds` of virtual time have passed."""
        end = self.clock() + int(seconds * 1e9)
        while self.clock() < end:
            self.step(end)

    def run_until(self, condition: Callable[[], object], timeout_s: float) -> float:
        """Step until `condition()` holds; the virtual seconds it took. AssertionError (with
        the events so far) when it does not within `timeout_s` of virtual time."""
        start = self.clock()
        end = start + int(timeout_s * 1e9)
        while not condition():
            if self.clock() >= end:
                raise AssertionError(f"not within {timeout_s} s; events: {self.events}")
            self.step()
        return (self.clock() - start) / 1e9

    def _deliver(self, out: _Output) -> None:
        """Hand the session's writes to the device and its answers back, at this instant."""
        self.outputs.append(out)
        for data in out.writes:
            if not self.plugged:
                continue
            self.wire.append(("tx", self.clock(), data))
            answer = self.device.receive(data)
            if answer:
                self.wire.append(("rx", self.clock(), answer))
                self._deliver(self.session.feed(answer, self.clock()))
