"""Laser faults while `sli-runtime --robot kobuki` drives the digital twin.

Latencies are measured on the base-control frames the emulated Kobuki received (host stamps):
- stall: the driver reports the laser down once three scan periods pass without a scan (75 ms
  at 40 Hz), long before the 0.2 s scan timeout; the zero command must come within 100 ms of
  the moment the sensor went silent;
- unplug: zero within 100 ms of the port vanishing; after replug the driver reconnects and the
  robot drives again within 2 s.
"""

from __future__ import annotations

import time

from e2e_emulated import open_field_twin, report, runtime_on_twin, settled_base_control, wait_for

from sli.drivers.kobuki.codec import BaseControl

STOP_WITHIN_S = 0.1
DRIVE_AGAIN_WITHIN_S = 2.0


def test_laser_stall_and_unplug_stop_the_base_and_it_recovers(tmp_path):
    twin = open_field_twin(tmp_path)
    laser = twin.hokuyo
    with runtime_on_twin(twin, "--duration", "50") as run:
        run.wait_driving(timeout=20)

        # --- stall: the sensor goes silent for 1 s
        stall_at = time.monotonic_ns()
        laser.stall(1.0)
        zero = run.latency_to(stall_at, moving=False, timeout=2.0)
        report("laser stall: zero command after the sensor went silent", zero)
        assert zero <= STOP_WITHIN_S
        reason = "device_disconnected:hokuyo"
        wait_for(lambda: run.stop_events("stop_started", reason), 2, "device_disconnected")
        wait_for(lambda: run.stop_events("stop_started", "scan_stale"), 2, "scan_stale event")
        stall_end = stall_at + 1_000_000_000
        wait_for(lambda: time.monotonic_ns() > stall_end, 2, "the end of the stall")
        again = run.latency_to(stall_end, moving=True, timeout=5.0)
        report("laser stall: driving again after the sensor spoke again", again)
        assert again <= DRIVE_AGAIN_WITHIN_S

        # --- unplug for 1 s, then replug
        run.wait_driving(timeout=5)
        started = len(run.stop_events("stop_started", reason))  # the stall's stops so far
        cleared = len(run.stop_events("stop_cleared", reason))
        unplug_at = time.monotonic_ns()
        laser.unplug()
        zero = run.latency_to(unplug_at, moving=False, timeout=2.0)
        report("laser unplug: zero command after the port vanished", zero)
        assert zero <= STOP_WITHIN_S
        wait_for(lambda: len(run.stop_events("stop_started", reason)) > started, 2, "a stop")
        time.sleep(1.0)
        assert not any(c.speed for t, c in run.base_commands() if t > unplug_at + 0.1e9)
        replug_at = time.monotonic_ns()
        laser.replug()
        wait_for(lambda: any(s.sent_ns > replug_at for s in laser.scans), 3, "a new scan")
        streaming = next(s.sent_ns for s in laser.scans if s.sent_ns > replug_at)
        report("laser replug: streaming again", (streaming - replug_at) / 1e9)
        again = run.latency_to(replug_at, moving=True, timeout=5.0)
        report("laser replug: driving again", again)
        assert again <= DRIVE_AGAIN_WITHIN_S
        wait_for(lambda: len(run.stop_events("stop_cleared", reason)) > cleared, 2, "a clear")

        code, err = run.terminate()
        assert code == 0, err
        assert settled_base_control(twin.kobuki) == BaseControl(0, 0)
