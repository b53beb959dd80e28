"""The Kobuki emulator keeps sending feedback whatever its motion model reports."""

from __future__ import annotations

import os
import select
import time

from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.drivers.kobuki.parser import feedback_parser


def test_a_rate_beyond_the_gyro_range_saturates(tmp_path):
    # The digital twin's mean rate over a short emulator period can spike far beyond what the
    # gyro's int16 fields hold; that killed the emulator's thread (struct.error).
    emulator = KobukiEmulator(tmp_path / "kobuki", motion=lambda v, omega, dt: (0.0, 50.0))
    with emulator:
        fd = os.open(emulator.port, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            parser, frames = feedback_parser(), []
            deadline = time.monotonic() + 5.0
            while len(frames) < 3 and time.monotonic() < deadline:
                if select.select([fd], [], [], 0.1)[0]:
                    frames += parser.feed(os.read(fd, 4096))
        finally:
            os.close(fd)
    assert len(frames) >= 3
    inertial = frames[-1].inertial
    assert inertial is not None and inertial.angle_rate == 32767
