"""Soak: `sli-runtime --robot kobuki --record` at 60 Hz on the digital twin, a fault every 5 s.

The runtime runs as its own process against the twin (the simulator behind the Kobuki and
Hokuyo emulators on pseudo-terminals, in this process) with the bundled model, and drives back
and forth between two goals that this script sends over zenoh whenever one is reached. Every
5 s the next fault of a fixed list is injected: device garbage, bad checksums and truncated
frames or scans, a stalled or unplugged device, hostile zenoh inputs (huge numbers, deep
nesting, covering key expressions), a malformed e-stop that latches a stop until a valid
release. Prints per fault kind the time from the fault to the first zero command, the loop's
tick time, the recording and the machine, then one line:

    ticks=.. faults=.. escaped=.. unsafe=.. rss_growth_mb_per_h=..

escaped: tracebacks or uncaught thread exceptions on the runtime's stderr, an exit before the
end or with a non-zero code, and uncaught exceptions in this script's emulator threads.
unsafe: non-zero commands during an outage (a stalled or unplugged device, a latched e-stop)
once its grace time has passed (the safety timeout that applies, plus 0.1 s), as the runtime
published them and as the emulated base received them. rss_growth_mb_per_h: least-squares
slope of the runtime's resident memory (VmRSS) after the first quarter of the run (at most
60 s); the slopes of its private, file-backed and shared parts are printed above it.

    nice -n 10 .venv/bin/python benchmarks/soak.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from sli.drivers.emulated import DigitalTwin
from sli.drivers.kobuki.codec import BaseControl
from sli.drivers.recording_reader import summarize
from sli.runtime.safety import SafetyConfig
from sli.runtime.zenoh_session import ZenohOptions, build_config
from sli.sim.geometry import Obstacles
from sli.sim.scenarios import custom_world

ROBOT_ID = "soak"
FAULT_PERIOD_S = 5.0
OUTAGE_S = 1.5  # how long a stall, an unplug or a latched e-stop lasts
MARGIN_S = 0.1  # a stop is due this long after the timeout that applies has run out
GOALS = ((4.0, 0.0), (0.0, 0.0))
# Posts beside the path: the laser sees something, nothing is in the way.
POSTS = Obstacles(circles=[(1.0, 2.0, 0.3), (3.0, -2.0, 0.4), (5.5, 1.5, 0.3), (-1.5, -1.5, 0.3)])
DEEP = b"[" * 2000 + b"]" * 2000
SAFETY = SafetyConfig()


@dataclass
class Outage:
    kind: str
    start_ns: int
    due_ns: int  # from here to `end_ns` every command must be zero
    end_ns: int


class Soak:
    def __init__(self, twin: DigitalTwin, session: zenoh.Session, rng: np.random.Generator):
        self.twin = twin
        self.session = session
        self.states: list[dict] = []
        self.base_frames: list[tuple[int, int]] = []  # (receipt ns, speed) of base controls
        self.outages: list[Outage] = []
        self.faults: dict[str, int] = {}
        self.goal = 0
        self.goals_sent = 0
        self._lock = threading.Lock()
        kobuki, hokuyo = twin.kobuki, twin.hokuyo
        tick_s = 1 / 60
        self.schedule: list[tuple[str, Callable[[], None]]] = [
            ("base_garbage", lambda: kobuki.inject_garbage(rng.bytes(512))),
            ("laser_stall", lambda: self._stall(hokuyo, "laser_stall", SAFETY.scan_timeout_s)),
            ("base_checksums", lambda: kobuki.corrupt_next(5, "checksum")),
            ("hostile_goal", self._hostile_goals),
            ("base_unplug", lambda: self._unplug(kobuki, "base_unplug", tick_s)),
            ("laser_corrupt", lambda: hokuyo.corrupt_scans(3)),
            ("estop_malformed", self._malformed_estop),
            ("base_truncate", lambda: kobuki.corrupt_next(3, "truncate")),
            ("laser_unplug", lambda: self._unplug(hokuyo, "laser_unplug", tick_s)),
            ("laser_garbage", lambda: hokuyo.inject_garbage(b"\n\nGARBAGE" + rng.bytes(256))),
            ("base_stall", lambda: self._stall(kobuki, "base_stall", SAFETY.odometry_timeout_s)),
            ("laser_truncate", lambda: hokuyo.truncate_scans(3)),
            ("hostile_tracks", self._hostile_tracks),
        ]

    # ----- zenoh -----

    def on_state(self, sample: zenoh.Sample) -> None:
        if str(sample.key_expr) != f"sli/{ROBOT_ID}/state":
            return  # one of our own hostile puts on a covering key expression
        state = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.states.append(state)
        if "goal_reached" in state["safety"]["reasons"]:
            self.next_goal(state["goal"])

    def next_goal(self, reached: dict | None) -> None:
        if reached is None or (reached["x"], reached["y"]) != GOALS[self.goal]:
            return  # the new goal is on its way
        self.goal = 1 - self.goal
        x, y = GOALS[self.goal]
        self.put("goal", json.dumps({"x": x, "y": y}).encode())
        self.goals_sent += 1

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(f"sli/{ROBOT_ID}/{key}", payload)

    # ----- faults -----

    def outage(self, kind: str, timeout_s: float, restore: Callable[[], None]) -> None:
        now = time.monotonic_ns()
        due = now + round((timeout_s + MARGIN_S) * 1e9)
        end = now + round(OUTAGE_S * 1e9)
        self.outages.append(Outage(kind, now, due, end))
        threading.Timer(OUTAGE_S, restore).start()

    def inject(self, k: int) -> None:
        """The k-th fault of the schedule (it repeats)."""
        name, action = self.schedule[k % len(self.schedule)]
        action()
        self.faults[name] = self.faults.get(name, 0) + 1

    def _stall(self, device, kind: str, timeout_s: float) -> None:
        device.stall(OUTAGE_S)
        self.outage(kind, timeout_s, lambda: None)

    def _unplug(self, device, kind: str, timeout_s: float) -> None:
        device.unplug()
        self.outage(kind, timeout_s, device.replug)

    def _malformed_estop(self) -> None:
        self.put("estop", DEEP)  # fails to parse: a latched stop
        # a release on a key expression that covers the e-stop must release nothing
        covering = f"sli/{ROBOT_ID}/est$*"
        threading.Timer(0.5, lambda: self.session.put(covering, b'{"stop": false}')).start()
        release = b'{"stop": false, "reason": "soak"}'
        self.outage("estop_malformed", 1 / 60, lambda: self.put("estop", release))

    def _hostile_goals(self) -> None:
        for payload in (b'{"x": 1e400, "y": 0}', b'{"x": ' + b"9" * 5000 + b', "y": 0}', DEEP):
            self.put("goal", payload)
        self.session.put(f"sli/{ROBOT_ID}/*", b'{"x": 50.0, "y": 50.0}')

    def _hostile_tracks(self) -> None:
        track = b'{"id": "' + b"7" * 5000 + b'", "x": 0, "y": 0, "vx": 1e400, "vy": 0}'
        self.put("pedestrians", b'{"tracks": [' + track + b"]}")
        self.put("pedestrians", DEEP)

    # ----- what was commanded during the outages -----

    def collect_base_frames(self) -> None:
        """Keep what the emulated base received since the last call (its own log is short)."""
        last = self.base_frames[-1][0] if self.base_frames else 0
        received = self.twin.kobuki.received.copy()  # one C call: atomic under the GIL
        self.base_frames += [
            (t, c.speed) for t, c in received if t > last and isinstance(c, BaseControl)
        ]

    def unsafe(self) -> tuple[int, int]:
        """(published states, base frames) with a non-zero command inside an outage after its
        grace time."""
        with self._lock:
            states = [(s["stamp_ns"], s["command"]) for s in self.states]
        published = base = 0
        for o in self.outages:
            published += sum(
                o.due_ns <= t <= o.end_ns and (c["v"] != 0 or c["omega"] != 0) for t, c in states
            )
            base += sum(o.due_ns <= t <= o.end_ns and speed != 0 for t, speed in self.base_frames)
        return published, base

    def latencies(self) -> dict[str, list[float]]:
        """Seconds from each outage's start to the first zero command published after it."""
        with self._lock:
            states = [(s["stamp_ns"], s["command"]) for s in self.states]
        out: dict[str, list[float]] = {}
        for o in self.outages:
            zero = next(
                (t for t, c in states if t > o.start_ns and c["v"] == 0 and c["omega"] == 0), None
            )
            if zero is not None and zero <= o.end_ns:
                out.setdefault(o.kind, []).append((zero - o.start_ns) / 1e9)
        return out


def free_endpoint() -> str:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


# VmRSS and its parts: private memory, mapped files (code pages count once touched) and shared
# memory (zenoh's shared-memory segments count as their pages are used).
RSS_FIELDS = ("VmRSS", "RssAnon", "RssFile", "RssShmem")


def rss_mb(pid: int) -> dict[str, float] | None:
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in lines if ":" in line)
    try:
        return {k: int(fields[k].split()[0]) / 1024 for k in RSS_FIELDS}
    except (KeyError, ValueError, IndexError):
        return None


def growth_mb_per_h(samples: list[tuple[float, float]], warmup_s: float) -> float:
    kept = [(t, m) for t, m in samples if t >= warmup_s]
    if len(kept) < 3:
        return float("nan")
    t, m = np.array(kept).T
    return float(np.polyfit(t, m, 1)[0] * 3600)


def count_escapes(stderr: str) -> int:
    return stderr.count("Traceback (most recent call last)") + stderr.count("Exception in thread")


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="how long (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="the garbage bytes' seed")
    args = parser.parse_args()
    if not 0 < args.minutes <= 24 * 60:
        parser.error("--minutes must be in (0, 1440]")
    run_s = args.minutes * 60
    rng = np.random.default_rng(args.seed)

    harness_errors: list[threading.ExceptHookArgs] = []

    def on_thread_error(args: threading.ExceptHookArgs) -> None:
        harness_errors.append(args)
        threading.__excepthook__(args)  # and its traceback on stderr, as usual

    threading.excepthook = on_thread_error

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        world = custom_world(robot_pose=(0.0, 0.0, 0.0), goal=GOALS[0], obstacles=POSTS)
        twin = DigitalTwin(world, kobuki_link=work / "kobuki", hokuyo_link=work / "hokuyo")
        endpoint = free_endpoint()
        stats_path, record_path, err_path = work / "stats.json", work / "soak.mcap", work / "err"
        with twin, err_path.open("w") as err_file:
            kobuki_port, hokuyo_port = twin.ports
            command = [
                sys.executable, "-m", "sli.runtime.cli", "--robot", "kobuki",
                "--kobuki-port", kobuki_port, "--hokuyo-port", hokuyo_port,
                "--pedestrians", "none", "--goal", f"{GOALS[0][0]},{GOALS[0][1]}",
                "--accept-goals", "--robot-id", ROBOT_ID, "--no-multicast", "--listen", endpoint,
                "--rate", "60", "--duration", str(run_s + 120), "--record", str(record_path),
                "--stats-json", str(stats_path), "--quiet",
            ]  # fmt: skip
            proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=err_file)
            config = build_config(ZenohOptions(connect=(endpoint,), multicast=False))
            session = zenoh.open(config)
            soak = Soak(twin, session, rng)
            states = session.declare_subscriber(f"sli/{ROBOT_ID}/state", soak.on_state)
            deadline = time.monotonic() + 60
            while not soak.states and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            if not soak.states:
                proc.kill()
                sys.exit(f"soak: the runtime did not start; stderr:\n{err_path.read_text()}")

            start = time.monotonic()
            rss: list[tuple[float, dict[str, float]]] = []
            k = 0
            ended_early = False
            while (elapsed := time.monotonic() - start) < run_s:
                if proc.poll() is not None:
                    ended_early = True
                    break
                if elapsed >= k * FAULT_PERIOD_S:
                    soak.inject(k)
                    k += 1
                    mb = rss_mb(proc.pid)
                    if mb is not None:
                        rss.append((elapsed, mb))
                soak.collect_base_frames()
                time.sleep(0.02)
            time.sleep(OUTAGE_S + 0.5)  # the last outage ends and its device comes back
            soak.collect_base_frames()

            proc.send_signal(signal.SIGTERM)
            try:
                code = proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                code = proc.wait()
            states.undeclare()
            session.close()
        stderr = err_path.read_text()
        report = json.loads(stats_path.read_text()) if stats_path.exists() else {}
        recording = summarize(record_path) if record_path.exists() else None
        record_mb = record_path.stat().st_size / 1e6 if record_path.exists() else 0.0

    escaped = count_escapes(stderr) + len(harness_errors) + (ended_early or code != 0)
    published, base = soak.unsafe()
    warmup_s = min(60.0, run_s / 4)
    growths = {k: growth_mb_per_h([(t, m[k]) for t, m in rss], warmup_s) for k in RSS_FIELDS}
    latencies = soak.latencies()
    ticks = int(report.get("ticks", 0))

    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f}; python {platform.python_version()}"
    )
    print(f"run: {run_s / 60:.1f} min, runtime exit code {code}, goals sent {soak.goals_sent}")
    print("faults: " + ", ".join(f"{n} {c}" for n, c in sorted(soak.faults.items())))
    timeouts = {
        "laser_stall": SAFETY.scan_timeout_s,
        "base_stall": SAFETY.odometry_timeout_s,
    }
    for kind, values in sorted(latencies.items()):
        ratio = ""
        if kind in timeouts:
            ratio = f", median / timeout {pct(values, 50) / timeouts[kind]:.2f}"
        print(
            f"  {kind}: zero command after median {pct(values, 50) * 1e3:.0f} ms, "
            f"p99 {pct(values, 99) * 1e3:.0f} ms ({len(values)} outages{ratio})"
        )
    tick = report.get("tick_ms") or {}
    if tick:
        print(
            f"tick ms: median {tick['median']} p99 {tick['p99']} max {tick['max']}, "
            f"overruns {report.get('overruns')}"
        )
    if rss:
        first, last = rss[0][1], rss[-1][1]
        print(f"runtime RSS: {first['VmRSS']:.1f} MB at start, {last['VmRSS']:.1f} MB at the end")
        parts = ", ".join(
            f"{k} {first[k]:.1f} -> {last[k]:.1f} MB ({growths[k]:+.2f} MB/h)"
            for k in RSS_FIELDS[1:]
        )
        print(f"  of which {parts}")
    if recording is not None:
        state = "finished" if recording.finished else "cut short"
        print(f"recording: {record_mb:.1f} MB, {state}, {recording.duration_s:.0f} s")
    print(f"unsafe: {published} published states, {base} base frames")
    if escaped:
        print(
            f"escaped: {count_escapes(stderr)} on the runtime's stderr, {len(harness_errors)} in "
            f"this script's threads, early or failed exit {ended_early or code != 0}"
        )
    print(
        f"ticks={ticks} faults={sum(soak.faults.values())} escaped={escaped} "
        f"unsafe={published + base} rss_growth_mb_per_h={growths['VmRSS']:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
