"""Regenerate the replay fixtures in tests/data/ (see tests/data/README.md).

    .venv/bin/python tools/make_fixtures.py [--out tests/data]

- `emulated_turtlebot.mcap`: 3 s of the Kobuki and UTM-30LX emulators on pseudo-terminals,
  recorded through the real drivers by `sli-record`'s device session. The laser sees the
  simulator's "circular" crowd scenario (pedestrians walking past a standing robot); the base
  is driven along an arc (0.2 m/s, 0.4 rad/s), so the odometry moves.
- `emulated_urg04lx.mcap`: 2 s of the URG-04LX emulator alone (SCIP 1.1 boot, 682 steps at
  10 Hz, the emulator's scripted room): the other geometry, taken from its PP reply.
- `olin_urg04lx.mcap`: `sli-record import-bag` of the Olin URG-04LX bag (178 scans of 512 beams):
  an imported log, decoded scans only.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import numpy as np

from sli.drivers.hokuyo.emulator import HokuyoEmulator
from sli.drivers.importers import import_ros_bag
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.drivers.record_cli import POLL_S, DeviceSession
from sli.drivers.recording import Recorder
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world

ROOT = Path(__file__).resolve().parents[1]


def simulated_ranges(seed: int = 3):
    """A range source for the UTM-30LX emulator: the simulator's laser, its world advanced to
    the time each scan starts (the emulator thread is the only caller)."""
    params = SimParams()
    world = make_world("circular", seed, params)
    start: list[int] = []

    def ranges(step0_ns: int) -> np.ndarray:
        if not start:
            start.append(step0_ns)
        due = int((step0_ns - start[0]) * 1e-9 / params.fine_step)
        if due > world.t:
            world.advance(due - world.t)
        return world.robot_scan()  # +inf = no return, as the robot reports it

    return ranges


def record(out: Path, seconds: float, kobuki: KobukiEmulator | None, hokuyo: HokuyoEmulator):
    out.unlink(missing_ok=True)
    recorder = Recorder(out, metadata={"source": "tools/make_fixtures.py"})
    session = DeviceSession(recorder, kobuki.port if kobuki else None, hokuyo.port)
    session.start(5.0)
    stop = threading.Event()
    driver = session.kobuki

    def drive() -> None:
        while driver is not None and not stop.wait(0.05):
            driver.set_velocity(0.2, 0.4)

    drive_thread = threading.Thread(target=drive, daemon=True)
    drive_thread.start()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        session.record_readings()
        time.sleep(POLL_S)
    stop.set()
    drive_thread.join()
    session.close()
    recorder.close()
    print(f"{out}: {out.stat().st_size} bytes", file=sys.stderr)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "tests" / "data")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with (
        KobukiEmulator() as kobuki,
        HokuyoEmulator("UTM-30LX", ranges=simulated_ranges()) as utm,
    ):
        record(args.out / "emulated_turtlebot.mcap", 3.0, kobuki, utm)
    with HokuyoEmulator("URG-04LX") as urg:
        record(args.out / "emulated_urg04lx.mcap", 2.0, None, urg)
    olin = args.out / "olin_urg04lx.mcap"
    olin.unlink(missing_ok=True)
    bag = ROOT / "tests" / "data" / "real" / "laser" / "olin-urg04lx-lidar.bag"
    report = import_ros_bag(bag, olin)
    print(f"{report.line()}; {olin.stat().st_size} bytes", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
