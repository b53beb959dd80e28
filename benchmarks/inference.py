"""Inference latency of the fused policy (`paper` unless --arch) at batch 1 on one thread:
torch eager against onnxruntime FP32 (and int8 QDQ), as the robot runs it (one call per tick).

    .venv/bin/python benchmarks/inference.py [--arch paper] [--runs 1000] [--warmup 200] [--no-int8]

Prints median and p99 per engine, the model's MFLOPs per call (multiply-adds counted as two
FLOPs, convolutions and fully-connected layers only) and the GFLOP/s the ORT median implies.
Then the ORT calls under the loop's conditions, against back to back: after streaming 64 MB
through the caches (what the simulator, the observation builder and the drivers do between two
inferences), after sleeping to the next 60 Hz deadline (the loop idles most of each period,
and whatever runs meanwhile takes the caches) and after spinning for a period instead (the same
wait on a core kept busy by this process, which touches almost no memory).
The last line is exactly `torch_ms=<median> ort_ms=<median> speedup=<torch/ort>`.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np
import onnxruntime as ort
import torch
from torch import nn

from sli.export.onnx_export import export_fused
from sli.export.probes import random_probes, verification_probes
from sli.export.quantize import quantize_int8
from sli.models import ARCHS, FusedPolicy, build_networks
from sli.runtime.policy import session_options
from sli.spec import INPUT_NAMES, OUTPUT_NAMES, SPEC_V1


def time_calls(call: Callable[[], object], runs: int, warmup: int) -> np.ndarray:
    """Per-call wall time in ms."""
    for _ in range(warmup):
        call()
    times = np.empty(runs)
    for i in range(runs):
        start = time.perf_counter_ns()
        call()
        times[i] = (time.perf_counter_ns() - start) / 1e6
    return times


EVICT = np.ones(64 * 2**20 // 8)  # 64 MB, more than the last-level cache
PERIOD_S = 1 / 60


def spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def time_in_loop_conditions(call: Callable[[], object], runs: int) -> dict[str, np.ndarray]:
    """Per-call wall time in ms back to back, after evicting the caches, after a sleep, after
    spinning as long."""
    before = {"back to back": lambda: None, "after 64 MB": EVICT.sum}
    before["after a sleep"] = lambda: time.sleep(PERIOD_S)
    before["after spinning a period"] = lambda: spin(PERIOD_S)
    times = {name: np.empty(runs) for name in before}
    for i in range(runs):
        for name, prepare in before.items():
            prepare()
            start = time.perf_counter_ns()
            call()
            times[name][i] = (time.perf_counter_ns() - start) / 1e6
    return times


def flops_per_call(policy: FusedPolicy, example: tuple[torch.Tensor, ...]) -> int:
    """2 x multiply-adds of every Conv2d and Linear layer in one forward pass."""
    total = 0

    def count(module: nn.Module, _inputs: object, output: torch.Tensor) -> None:
        nonlocal total
        if isinstance(module, nn.Conv2d):
            kh, kw = module.kernel_size
            per_output = module.in_channels // module.groups * kh * kw
            total += 2 * per_output * output.numel()
        elif isinstance(module, nn.Linear):
            total += 2 * module.in_features * output.numel()

    hooks = [m.register_forward_hook(count) for m in policy.modules()]
    with torch.no_grad():
        policy(*example)
    for h in hooks:
        h.remove()
    return total


def ort_session(model_bytes: bytes) -> ort.InferenceSession:
    """A session set up exactly as the robot's policy runner sets it up."""
    return ort.InferenceSession(model_bytes, session_options(), providers=["CPUExecutionProvider"])


def summary(name: str, times: np.ndarray) -> str:
    return (
        f"{name:<28} median {np.median(times):7.3f} ms   p99 {np.percentile(times, 99):7.3f} ms"
        f"   ({len(times)} runs)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arch", choices=sorted(ARCHS), default="paper")
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--no-int8", action="store_true", help="skip the int8 QDQ model")
    parser.add_argument(
        "--loop-runs", type=int, default=300, help="calls per loop condition (default 300)"
    )
    args = parser.parse_args()

    torch.set_num_threads(1)
    planner, interaction = build_networks(args.arch, seed=0)
    policy = FusedPolicy(planner, interaction).eval()
    obs = verification_probes(count=16)
    feeds = {k: obs[k][3:4] for k in INPUT_NAMES}  # a pedestrian in front, goal ahead
    example = tuple(torch.from_numpy(feeds[k]) for k in INPUT_NAMES)
    mflops = flops_per_call(policy, example) / 1e6
    fp32 = export_fused(policy, SPEC_V1).SerializeToString()

    with torch.inference_mode():
        torch_ms = time_calls(lambda: policy(*example), args.runs, args.warmup)
    session = ort_session(fp32)
    ort_ms = time_calls(lambda: session.run(list(OUTPUT_NAMES), feeds), args.runs, args.warmup)
    engines = {"ort fp32": session}

    print(
        f"{args.arch} fused policy, batch 1, 1 thread; torch {torch.__version__}, "
        f"onnxruntime {ort.__version__}"
    )
    print(
        f"model: {mflops:.1f} MFLOPs per call; machine: {platform.machine()}, {os.cpu_count()} CPUs"
    )
    print(summary("torch eager", torch_ms))
    print(summary("ort fp32", ort_ms))
    if not args.no_int8:
        # Synthetic observations stand in for a recording: latency does not depend on them.
        int8 = ort_session(quantize_int8(fp32, random_probes(32, seed=1)))
        int8_ms = time_calls(lambda: int8.run(list(OUTPUT_NAMES), feeds), args.runs, args.warmup)
        print(summary("ort int8 qdq", int8_ms))
        engines["ort int8 qdq"] = int8
    for engine, engine_session in engines.items():
        conditions = time_in_loop_conditions(
            lambda e=engine_session: e.run(list(OUTPUT_NAMES), feeds), args.loop_runs
        )
        hot = float(np.median(conditions["back to back"]))
        for name, times in conditions.items():
            ratio = np.median(times) / hot
            print(f"{summary(f'{engine}, {name}', times)}   {ratio:.2f}x back to back")
    torch_median, ort_median = float(np.median(torch_ms)), float(np.median(ort_ms))
    print(f"ort fp32 throughput: {mflops / ort_median:.1f} GFLOP/s at the median")
    speedup = torch_median / ort_median
    print(f"torch_ms={torch_median:.3f} ort_ms={ort_median:.3f} speedup={speedup:.2f}")


if __name__ == "__main__":
    main()
