"""When the base's feedback times out, the driver writes a stop before it lets the port go."""

from __future__ import annotations

import threading
import time

from sli.drivers.kobuki.codec import BaseControl, RequestExtra
from sli.drivers.kobuki.driver import KobukiDriver
from sli.drivers.kobuki.emulator import KobukiEmulator


def test_feedback_timeout_sends_a_stop_before_closing(tmp_path):
    with KobukiEmulator(tmp_path / "kobuki") as emulator, KobukiDriver(emulator.port) as driver:
        stop = threading.Event()

        def keep_commanding() -> None:  # a loop that goes on asking for speed
            while not stop.wait(0.01):
                driver.set_velocity(0.3, 0.0)

        commander = threading.Thread(target=keep_commanding, daemon=True)
        commander.start()
        try:
            deadline = time.monotonic() + 5.0
            while emulator.commanded_velocity()[0] < 0.29:
                assert time.monotonic() < deadline
                time.sleep(0.005)
            handshakes = len(emulator.commands(RequestExtra))
            emulator.stall(3.0)  # silent, but still reading what the host writes
            while driver.connected:
                assert time.monotonic() < deadline + 5.0
                time.sleep(0.005)
            while len(emulator.commands(RequestExtra)) == handshakes:  # the driver retries
                assert time.monotonic() < deadline + 5.0
                time.sleep(0.005)
        finally:
            stop.set()
            commander.join()
        received = [c for c in emulator.commands() if isinstance(c, BaseControl | RequestExtra)]
        retry = [i for i, c in enumerate(received) if isinstance(c, RequestExtra)][handshakes]
        last_before_retry = next(
            c for c in reversed(received[:retry]) if isinstance(c, BaseControl)
        )
        assert last_before_retry == BaseControl(0, 0)
