"""The int8 gate: an int8 model ships only if it behaves as its FP32 source.

1. Output parity, on the calibration observations plus the verification probes: the beep
   decision (P >= 0.5) agrees on at least 99 % of inputs and no action differs by more than
   0.05 (m/s or rad/s).
2. Closed loop: both models drive episodes 0..N-1 of each scenario through `sli-eval`'s engine
   (the robot's code path: observation builder, ONNX policy, the runtime's beep arbiter), and
   success, PedColl and beep rate agree within 0.01 each.

A model that fails raises `Int8Refused`, whose one-line message names the failed metric.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sli.export.probes import Batch
from sli.export.verify import make_session, run_session
from sli.sim.metrics import aggregate
from sli.sim.params import SimParams
from sli.spec import BEEP_THRESHOLD, OUTPUT_NAMES
from sli.train.evaluate import evaluate
from sli.train.model_planner import ModelPlannerFactory

MIN_AGREEMENT = 0.99
MAX_ACTION_ERROR = 0.05  # m/s or rad/s: a tenth of the speed range
GATE_EPISODES = 500  # episodes 0..499 of each scenario, as Table II
GATE_SCENARIOS = ("random", "circular")
GATE_INTERACTION = "sli"
# metric key of `sim.metrics.aggregate` -> (name in reports, largest |int8 - fp32| allowed)
GATE_METRICS = {
    "success": ("success", 0.01),
    "ped_collision": ("PedColl", 0.01),
    "beep": ("beep rate", 0.01),
}


class Int8Refused(RuntimeError):
    """The int8 model failed a check of the gate; the message names it (one line)."""


@dataclass(frozen=True)
class Int8Comparison:
    count: int
    beep_agreement: float  # fraction in [0, 1]
    action_error: float  # max abs, m/s or rad/s

    def line(self) -> str:
        verdict = "FAIL" if self.reason() else "ok  "
        return (
            f"{verdict} int8 vs fp32 on {self.count} inputs: beep agreement "
            f"{100 * self.beep_agreement:.2f}% (need {100 * MIN_AGREEMENT:g}%), "
            f"max |Δaction| {self.action_error:.2e} (allowed {MAX_ACTION_ERROR:g})"
        )

    def reason(self) -> str:
        """What failed, in one line (empty when the outputs agree)."""
        reasons = []
        if self.beep_agreement < MIN_AGREEMENT:
            reasons.append(
                f"beep agreement {100 * self.beep_agreement:.2f}% < {100 * MIN_AGREEMENT:g}%"
            )
        if self.action_error > MAX_ACTION_ERROR:
            reasons.append(f"max |Δaction| {self.action_error:.3f} > {MAX_ACTION_ERROR:g}")
        return "; ".join(reasons)


def compare_outputs(fp32: bytes, int8: bytes, inputs: Batch) -> Int8Comparison:
    action, beep = OUTPUT_NAMES
    ref = run_session(make_session(fp32), inputs)
    got = run_session(make_session(int8), inputs)
    same = (ref[beep] >= BEEP_THRESHOLD) == (got[beep] >= BEEP_THRESHOLD)
    return Int8Comparison(
        count=len(same),
        beep_agreement=float(np.mean(same)),
        action_error=float(np.max(np.abs(ref[action] - got[action]))),
    )


@dataclass(frozen=True)
class MetricCheck:
    scenario: str
    metric: str  # name in reports
    fp32: float
    int8: float
    tolerance: float

    @property
    def passed(self) -> bool:
        # a hair of slack: 0.88 - 0.87 is 0.010000000000000009 in floating point
        return abs(self.int8 - self.fp32) <= self.tolerance + 1e-9

    def line(self) -> str:
        verdict = "ok  " if self.passed else "FAIL"
        return f"{verdict} closed loop, {self.describe()}"

    def describe(self) -> str:
        return (
            f"{self.scenario} {self.metric}: int8 {self.int8:.3f} vs fp32 {self.fp32:.3f} "
            f"(|Δ| {abs(self.int8 - self.fp32):.3f}, allowed {self.tolerance:g})"
        )


@dataclass
class GateResult:
    episodes: int
    checks: list[MetricCheck] = field(default_factory=list)

    @property
    def failures(self) -> list[MetricCheck]:
        return [c for c in self.checks if not c.passed]

    def reason(self) -> str:
        """One line naming every metric that failed (empty when the gate passed)."""
        return "; ".join(c.describe() for c in self.failures)


def closed_loop_gate(
    fp32_model: Path,
    int8_model: Path,
    episodes: int,
    workers: int,
    progress: Callable[[str], None] | None = None,
) -> GateResult:
    """Table II figures of both models on episodes 0..episodes-1 of every gate scenario."""
    result = GateResult(episodes)
    for scenario in GATE_SCENARIOS:
        figures = {
            label: aggregate(
                list(
                    evaluate(
                        scenario,
                        episodes,
                        0,
                        SimParams(),
                        ModelPlannerFactory(model),
                        GATE_INTERACTION,
                        workers=workers,
                    )
                )
            )
            for label, model in (("fp32", fp32_model), ("int8", int8_model))
        }
        for key, (name, tolerance) in GATE_METRICS.items():
            check = MetricCheck(
                scenario, name, figures["fp32"][key], figures["int8"][key], tolerance
            )
            result.checks.append(check)
            if progress is not None:
                progress(check.line())
    return result
