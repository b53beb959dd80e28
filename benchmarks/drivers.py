"""Time the two device codecs on what the robot receives most: one Kobuki feedback frame (the
real 81-byte capture in tests/data/real/kobuki/feedback_real_1.bin, fed to a streaming parser as
it arrives every 20 ms) and one UTM-30LX MD scan reply (1081 steps, 3-character encoding, line
split + checksums + layout + decode to metres, as the driver does 40 times a second).

    .venv/bin/python benchmarks/drivers.py [--calls N] [--scan-calls N]

Prints median and p99 wall time per call (and on-CPU time: the machine may be shared); targets
are <= 50 us per Kobuki frame and <= 300 us per UTM-30LX scan. Last line:
`kobuki_frame_us=<median> utm_scan_us=<median>`.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np
from timing import wall_and_cpu_us

from sli.drivers.hokuyo.emulator import MODELS, sample_md_scan_bytes
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.parser import decode_scan_reply
from sli.drivers.kobuki.parser import feedback_parser

ROOT = Path(__file__).resolve().parents[1]
FRAME = "kobuki/feedback_real_1.bin"
WARMUP = 500


def summary(name: str, wall: np.ndarray, cpu: np.ndarray, target_us: float) -> float:
    median = float(np.median(wall))
    print(
        f"{name}: median {median:.2f} us, p99 {np.percentile(wall, 99):.2f} us "
        f"(on-CPU median {np.median(cpu):.2f} us), {len(wall)} calls, target <= {target_us:g} us"
    )
    return median


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20_000, help="Kobuki frames (>= 10000)")
    ap.add_argument("--scan-calls", type=int, default=5_000, help="UTM-30LX scans")
    args = ap.parse_args()
    if args.calls < 10_000 or args.scan_calls < 100:
        print("error: --calls must be >= 10000 and --scan-calls >= 100", file=sys.stderr)
        return 2
    data = ROOT / "tests" / "data" / "real"
    frame = (data / FRAME).read_bytes()

    parser = feedback_parser()
    decoded = parser.feed(frame)
    if len(frame) != 81 or len(decoded) != 1 or parser.counters.total_errors():
        print(f"error: {FRAME} is not one intact 81-byte feedback frame", file=sys.stderr)
        return 1
    raw = sample_md_scan_bytes("UTM-30LX")
    geometry = ScanGeometry.from_pp(MODELS["UTM-30LX"].pp)
    _, ranges = decode_scan_reply(raw, geometry)
    if ranges.shape != (1081,):
        print(f"error: the sample scan decoded to {ranges.shape} steps", file=sys.stderr)
        return 1

    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"{os.cpu_count()} CPUs visible (shared machine: wall times are noisy)"
    )
    print(f"kobuki frame: {len(frame)} bytes; UTM-30LX MD reply: {len(raw)} bytes, 1081 steps")
    wall, cpu = wall_and_cpu_us(lambda: parser.feed(frame), args.calls, WARMUP)
    if parser.counters.total_errors() or parser.buffered:
        print("error: the streaming parser lost frames while timed", file=sys.stderr)
        return 1
    kobuki_us = summary("kobuki feedback frame (streaming parser)", wall, cpu, 50)
    wall, cpu = wall_and_cpu_us(lambda: feedback_parser().feed(frame), args.calls // 4, WARMUP)
    summary("kobuki feedback frame (fresh parser each call)", wall, cpu, 50)
    wall, cpu = wall_and_cpu_us(lambda: decode_scan_reply(raw, geometry), args.scan_calls, WARMUP)
    utm_us = summary("UTM-30LX scan decode", wall, cpu, 300)
    print(f"kobuki_frame_us={kobuki_us:.2f} utm_scan_us={utm_us:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
