"""An emulated device on a pseudo-terminal: the serial path of a driver without hardware.

`PtyDevice` runs a device model (`DeviceModel`: bytes in, bytes out, and what it sends on its
own when its time comes) behind the master end of a pty. The driver under test opens the slave,
or a symlink to it (as udev's /dev/kobuki and /dev/hokuyo are), exactly as it opens a real port.
Unplugging removes the symlink and closes the pty; replugging makes a new pty behind the same
link.

One thread owns the descriptors: `unplug()` and `replug()` from other threads are run on it,
between two reads, and return when done, so no thread ever reads a descriptor number that was
closed (and perhaps reused) under it. The model is called with `lock` held; fault injection
from other threads takes the same lock.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, Self

OUTPUT_LIMIT = 1 << 16  # what the device buffers for a host that does not read
IDLE_WAIT_S = 0.02  # longest wait when the model has nothing due


class DeviceModel(Protocol):
    def receive(self, data: bytes) -> bytes:
        """Bytes from the host; returns the device's answer (may be empty)."""
        ...

    def poll(self, plugged: bool = True) -> bytes:
        """What the device sends on its own by now (scans, feedback, injected garbage);
        `plugged` False while nobody can hear it (it may still go on living)."""
        ...

    def next_due_ns(self) -> int | None:
        """When `poll` has something to do next (None: only when bytes come)."""
        ...


class PtyDevice:
    def __init__(
        self,
        model: DeviceModel,
        lock: threading.Lock,
        link: str | os.PathLike[str] | None = None,
        *,
        name: str = "device",
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.model = model
        self.lock = lock
        self.link = Path(link) if link is not None else None
        self._name = name
        self._clock = clock
        self._master = -1
        self._slave = -1
        self.slave_name = ""
        self._out = bytearray()
        self.bytes_dropped = 0  # the host was not reading (real UARTs lose them too)
        self._requests: deque[tuple[Callable[[], object], threading.Event]] = deque()
        self._wake_r = self._wake_w = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> str:
        """The path to give the driver: the link when there is one, else the pty slave."""
        return str(self.link) if self.link is not None else self.slave_name

    @property
    def plugged(self) -> bool:
        return self._master >= 0

    def start(self) -> None:
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._plug()
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._stop.is_set() or self._thread is None:
            return
        self._stop.set()
        self._wake()
        self._thread.join(timeout=2.0)
        self._thread = None
        self._unplug()
        os.close(self._wake_r)
        os.close(self._wake_w)
        self._wake_r = self._wake_w = -1

    def unplug(self) -> None:
        """The device vanishes: link removed, pty closed (done when this returns)."""
        self._on_device_thread(self._unplug)

    def replug(self, power_on: Callable[[], None] | None = None) -> None:
        """The device comes back on a fresh pty behind the same link; `power_on` (with the
        lock held) first, for a device that comes back freshly powered."""

        def plug() -> None:
            if power_on is not None:
                with self.lock:
                    power_on()
            if self._master < 0:
                self._plug()

        self._on_device_thread(plug)

    # --- the owner thread -------------------------------------------------------------------

    def _wake(self) -> None:
        if self._wake_w < 0:
            return
        with contextlib.suppress(OSError):  # already signalled
            os.write(self._wake_w, b"x")

    def _on_device_thread(self, action: Callable[[], object]) -> None:
        thread = self._thread
        if thread is None or not thread.is_alive():
            action()
            return
        done = threading.Event()
        self._requests.append((action, done))
        self._wake()
        done.wait(2.0)

    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo or line editing before the driver configures the port
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.slave_name = os.ttyname(slave)
        self._out.clear()
        if self.link is not None:
            tmp = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(self.slave_name)
            os.replace(tmp, self.link)

    def _unplug(self) -> None:
        if self.link is not None and self.link.is_symlink():
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1
        self._out.clear()

    def _run(self) -> None:
        while not self._stop.is_set():
            while self._requests:
                action, done = self._requests.popleft()
                action()
                done.set()
            master = self._master
            watch = [self._wake_r] if master < 0 else [self._wake_r, master]
            writing = [master] if master >= 0 and self._out else []
            ready, _, _ = select.select(watch, writing, [], self._wait_s())
            if self._wake_r in ready:
                with contextlib.suppress(BlockingIOError):
                    os.read(self._wake_r, 256)
            data = self._read(master) if master in ready else b""
            with self.lock:
                out = self.model.receive(data) if data else b""
                out += self.model.poll(master >= 0)
            if master >= 0:
                self._send(out)

    def _wait_s(self) -> float:
        due = self.model.next_due_ns()
        if due is None:
            return IDLE_WAIT_S
        return min(max((due - self._clock()) / 1e9, 0.0), IDLE_WAIT_S)

    def _read(self, master: int) -> bytes:
        try:
            return os.read(master, 4096)
        except BlockingIOError:
            return b""
        except OSError as e:  # EIO: nobody holds the slave open (our own fd keeps it open)
            if e.errno != errno.EIO:
                raise
            return b""

    def _send(self, data: bytes) -> None:
        self._out += data
        if len(self._out) > OUTPUT_LIMIT:  # nobody reads: the device's buffer overflows
            self.bytes_dropped += len(self._out) - OUTPUT_LIMIT
            del self._out[: len(self._out) - OUTPUT_LIMIT]
        while self._out:
            try:
                n = os.write(self._master, self._out)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.bytes_dropped += len(self._out)
                self._out.clear()
                return
            del self._out[:n]


class PtyEmulator:
    """What every emulator offers as a device on a pty; a subclass makes `self._pty`."""

    _pty: PtyDevice

    @property
    def port(self) -> str:
        """The path to give the driver (the link when one is used)."""
        return self._pty.port

    @property
    def slave_name(self) -> str:
        """The current pty slave (changes on every replug)."""
        return self._pty.slave_name

    def start(self) -> Self:
        """Serve the pty from a thread of its own (without `start`, the emulator is driven
        in-process through `receive` and `poll`)."""
        self._pty.start()
        return self

    def close(self) -> None:
        self._pty.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
