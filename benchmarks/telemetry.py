"""What telemetry costs the loop thread: per-call time of every publish_* call and mailbox read
in a paced 60 Hz loop, first with nobody listening, then with a subscriber to every topic in a
separate process over loopback TCP (the real situation: `sli-telemetry` on a laptop).

    .venv/bin/python benchmarks/telemetry.py [--duration S] [--rate HZ]

Prints per call the median and p99 of the thread's CPU time and the p99 of wall time (µs), and
the whole telemetry share of a tick; the last line (CPU time) is
`state_median_us=<..> state_p99_us=<..> tick_telemetry_p99_us=<..> received=<..>`.
"""

from __future__ import annotations

import argparse
import itertools
import socket
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable

import numpy as np

from sli.drivers.base import Odometry, Scan
from sli.runtime.telemetry import Telemetry
from sli.runtime.zenoh_session import ZenohOptions, open_session

ROBOT = "bench"

# A subscriber to everything under sli/bench/, in its own process; it prints how many samples
# and bytes it got when stdin closes.
SUBSCRIBER = """
import sys, zenoh
config = zenoh.Config()
config.insert_json5("mode", '"peer"')
config.insert_json5("scouting/multicast/enabled", "false")
config.insert_json5("connect/endpoints", '["%s"]')
session = zenoh.open(config)
counts = [0, 0]
def take(sample):
    counts[0] += 1
    counts[1] += len(sample.payload.to_bytes())
sub = session.declare_subscriber("sli/bench/**", take)
print("ready", flush=True)
sys.stdin.read()
print(counts[0], counts[1], flush=True)
session.close()
"""


def free_endpoint() -> str:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def inputs() -> tuple[Odometry, Scan, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    angles = np.linspace(-2.356, 2.356, 1081).astype(np.float32)
    ranges = rng.uniform(0.1, 29.0, 1081).astype(np.float32)
    ranges[rng.random(1081) < 0.1] = np.nan
    scan = Scan(ranges, angles, time.monotonic_ns(), 0.023, 30.0)
    sensor = rng.choice([0.0, 0.39, 0.78, 1.0], (1, 1, 48, 48)).astype(np.float32)
    peds = np.zeros((1, 3, 48, 48), np.float32)
    odom = Odometry(1.234, -0.567, 0.89, 0.31, -0.12, time.monotonic_ns())
    return odom, scan, sensor, peds


class Timer:
    """Wall time and this thread's CPU time of each timed call: on a shared machine the wall
    time includes waiting for a core; the CPU time is what the call itself costs."""

    def __init__(self) -> None:
        self.wall: dict[str, list[int]] = defaultdict(list)
        self.cpu: dict[str, list[int]] = defaultdict(list)

    def time(self, name: str, call) -> object:
        wall, cpu = time.perf_counter_ns(), time.thread_time_ns()
        result = call()
        self.cpu[name(result) if callable(name) else name].append(time.thread_time_ns() - cpu)
        self.wall[name(result) if callable(name) else name].append(time.perf_counter_ns() - wall)
        return result


def sent_or_skipped(call_name: str):
    return lambda sent: f"{call_name} ({'sent' if sent else 'skipped'})"


def run_phase(
    telemetry: Telemetry, duration: float, rate: float, clock_ns: Callable[[], int]
) -> Timer:
    odom, scan, sensor, peds = inputs()
    stats = {"rate_hz": 60.0, "overruns": 0, "stages": {"infer": {"median_ms": 1.2, "p99_ms": 2}}}
    timer = Timer()
    period = 1.0 / rate if rate > 0 else 0.0
    next_tick = time.monotonic()
    end = next_tick + duration
    ticks = 0

    def one_tick(now: int) -> None:
        # Control: a call that does nearly nothing shows what waking from sleep costs here.
        timer.time("control: 3 empty calls", lambda: (0, 0, 0))
        timer.time(
            "mailbox (3 reads)",
            lambda: (telemetry.take_goal(), telemetry.estop(), telemetry.latest_tracks()),
        )
        timer.time(
            sent_or_skipped("publish_state"),
            lambda: telemetry.publish_state(
                now, odom=odom, command=(0.3, -0.1), beep=False, beep_prob=0.07,
                goal=(5.0, 2.0, None), safety="run", reasons=(),
            ),
        )  # fmt: skip
        timer.time(sent_or_skipped("publish_scan"), lambda: telemetry.publish_scan(now, scan))
        timer.time(
            sent_or_skipped("publish_maps"),
            lambda: telemetry.publish_maps(now, sensor, peds, 0.125),
        )
        timer.time(sent_or_skipped("publish_stats"), lambda: telemetry.publish_stats(now, stats))
        if ticks % 30 == 0:
            timer.time("event", lambda: telemetry.event("beep", prob=0.81))

    while next_tick < end:
        now = clock_ns()
        timer.time("tick total", lambda now=now: one_tick(now))
        ticks += 1
        next_tick += period
        if rate > 0:
            time.sleep(max(0.0, next_tick - time.monotonic()))
        else:
            next_tick = time.monotonic()
    return timer


def report(title: str, timer: Timer) -> None:
    print(f"{title}:")
    print(f"  {'call':26s} {'n':>5s} {'cpu median':>11s} {'cpu p99':>8s} {'wall p99':>9s} (µs)")
    for name in sorted(timer.cpu):
        cpu = np.asarray(timer.cpu[name]) / 1000.0
        wall = np.asarray(timer.wall[name]) / 1000.0
        print(
            f"  {name:26s} {cpu.size:5d} {np.median(cpu):11.1f} "
            f"{np.percentile(cpu, 99):8.1f} {np.percentile(wall, 99):9.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per phase")
    parser.add_argument(
        "--rate",
        type=float,
        default=60.0,
        help="loop rate, Hz; 0: back to back on a virtual 60 Hz clock (like --fast)",
    )
    args = parser.parse_args()

    # Back to back, the loop's clock is virtual (as with --fast), one that both phases share.
    clock_ns = time.monotonic_ns if args.rate > 0 else itertools.count(0, 16_666_667).__next__
    endpoint = free_endpoint()
    session = open_session(ZenohOptions(listen=(endpoint,), multicast=False))
    telemetry = Telemetry(session, ROBOT, own_session=True)
    try:
        quiet = run_phase(telemetry, min(args.duration, 3.0), args.rate, clock_ns)
        report("nobody listening", quiet)
        subscriber = subprocess.Popen(
            [sys.executable, "-c", SUBSCRIBER % endpoint],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert subscriber.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 10
        topics = ("state", "scan", "maps", "stats", "events")
        while not all(telemetry.listening(t) for t in topics) and time.monotonic() < deadline:
            time.sleep(0.01)
        watched = run_phase(telemetry, args.duration, args.rate, clock_ns)
        time.sleep(0.5)
        received, volume = subscriber.communicate("", timeout=30)[0].split()
        report(f"subscriber in another process ({received} samples, {int(volume) / 1e3:.0f} kB)",
               watched)  # fmt: skip
    finally:
        telemetry.close()
    state = np.asarray(watched.cpu["publish_state (sent)"]) / 1000.0
    total = np.asarray(watched.cpu["tick total"]) / 1000.0
    print(
        f"state_median_us={np.median(state):.1f} state_p99_us={np.percentile(state, 99):.1f} "
        f"tick_telemetry_p99_us={np.percentile(total, 99):.1f} received={received}"
    )


if __name__ == "__main__":
    main()
