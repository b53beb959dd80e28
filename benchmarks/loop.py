"""The runtime loop on the simulated robot with the `paper` model, pinned to one core.

Runs `sli-runtime --robot sim` as its own process (so torch, needed here only to make the model,
never enters it) at 60 Hz for --duration seconds, with `sli-telemetry state` subscribed from a
second process over loopback, and prints per-stage median/p99, tick time, period jitter,
overruns and peak RSS. Last line: `tick_p99_ms=.. jitter_p99_ms=.. overruns=.. rss_mb=..`.

    .venv/bin/python benchmarks/loop.py [--duration 60] [--cpu 0] [--arch paper]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_model(arch: str, workdir: Path) -> Path:
    checkpoint, model = workdir / f"{arch}.pt", workdir / f"{arch}.onnx"
    subprocess.run(
        [BIN / "sli-train", "init", "--arch", arch, "--seed", "0", "-o", checkpoint],
        check=True,
        capture_output=True,
    )
    subprocess.run([BIN / "sli-export", checkpoint, "-o", model], check=True, capture_output=True)
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=60.0)
    parser.add_argument("--cpu", type=int, default=0, help="core for the runtime process")
    parser.add_argument("--arch", default="paper", choices=["paper", "compact"])
    parser.add_argument(
        "--no-realtime", action="store_true", help="leave out --realtime (SCHED_FIFO, mlockall)"
    )
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        model = make_model(args.arch, workdir)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        stats_path = workdir / "stats.json"
        runtime_cmd = [
            "taskset", "-c", str(args.cpu),
            BIN / "sli-runtime", "--robot", "sim", "--model", model, "--rate", str(args.rate),
            "--duration", str(args.duration), "--stats-json", stats_path, "--quiet",
            "--no-multicast", "--listen", endpoint,
        ]  # fmt: skip
        if not args.no_realtime:
            runtime_cmd += ["--realtime", "--cpu", str(args.cpu)]
        runtime = subprocess.Popen(runtime_cmd, stderr=subprocess.PIPE, text=True)
        time.sleep(1.0)  # let the runtime's session listen before the subscriber connects
        # The subscriber writes to a file: a pipe nobody reads would fill and stall it.
        with open(workdir / "state.jsonl", "wb") as state_log:
            subscriber = subprocess.Popen(
                [BIN / "sli-telemetry", "--robot-id", "sim", "--no-multicast", "--connect",
                 endpoint, "--timeout", str(max(1.0, args.duration - 2.0)), "state"],
                stdout=state_log,
                stderr=subprocess.DEVNULL,
            )  # fmt: skip
            try:
                _, err = runtime.communicate(timeout=args.duration + 60)
                subscriber.wait(timeout=30)  # it stops by itself (--timeout)
            finally:
                subscriber.kill()
        received = (workdir / "state.jsonl").read_bytes().count(b"\n")
        if runtime.returncode != 0:
            sys.exit(f"sli-runtime failed ({runtime.returncode}): {err.strip()}")
        report = json.loads(stats_path.read_text())

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs")
    print(f"model: {args.arch}; rate {args.rate:g} Hz for {args.duration:g} s on CPU {args.cpu}")
    print(f"{'stage':<10} {'median_ms':>10} {'p99_ms':>10}")
    for name, figures in report["stages"].items():
        print(f"{name:<10} {figures['median_ms']:>10.4f} {figures['p99_ms']:>10.4f}")
    tick, jitter = report["tick_ms"], report["period_jitter_ms"]
    print(f"tick ms: median {tick['median']} p99 {tick['p99']} max {tick['max']}")
    print(f"|period - nominal| ms: median {jitter['median']} p99 {jitter['p99']}")
    print(f"ticks {report['ticks']}, overruns {report['overruns']}, state messages received "
          f"by the subscriber process: {received}")  # fmt: skip
    print(f"peak RSS {report['peak_rss_mb']} MB; torch imported: {report['torch_imported']}")
    print(
        f"tick_p99_ms={tick['p99']} jitter_p99_ms={jitter['p99']} "
        f"overruns={report['overruns']} rss_mb={report['peak_rss_mb']}"
    )


if __name__ == "__main__":
    main()
