"""Checks an exported model must pass before `sli-export` writes it.

1. `onnx.checker.check_model(full_check=True)` (structure and shape inference);
2. the graph's interface is spec v1's (names, float32, shapes, batch 1 unless dynamic);
3. onnxruntime against torch on every probe, max abs error on `action` and `beep` <= tolerance;
4. a few probes through `onnx.reference.ReferenceEvaluator`, an implementation independent of
   onnxruntime, against torch with the same tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx.reference import ReferenceEvaluator

from sli.export.probes import Batch
from sli.models import FusedPolicy
from sli.spec import INPUT_NAMES, OUTPUT_NAMES, ObsSpec

TOLERANCE = 1e-4
REFERENCE_PROBES = 3
Outputs = dict[str, np.ndarray]  # output name -> [N, ...]


@dataclass(frozen=True)
class Parity:
    """Max abs differences between two implementations over `count` inputs."""

    count: int
    action_error: float
    beep_error: float

    def within(self, tolerance: float) -> bool:
        return self.action_error <= tolerance and self.beep_error <= tolerance


@dataclass(frozen=True)
class Verification:
    problems: tuple[str, ...]  # checker / interface failures, empty when fine
    onnxruntime: Parity | None
    reference: Parity | None
    tolerance: float

    @property
    def passed(self) -> bool:
        return (
            not self.problems
            and self.onnxruntime is not None
            and self.reference is not None
            and self.onnxruntime.within(self.tolerance)
            and self.reference.within(self.tolerance)
        )

    def lines(self) -> list[str]:
        out = [f"FAIL {p}" for p in self.problems]
        if not self.problems:
            out.append("ok   onnx.checker (full_check) and spec v1 interface")
        for label, parity in (("onnxruntime", self.onnxruntime), ("reference", self.reference)):
            if parity is not None:
                verdict = "ok  " if parity.within(self.tolerance) else "FAIL"
                out.append(
                    f"{verdict} {label} vs torch on {parity.count} inputs: max |Δaction| "
                    f"{parity.action_error:.2e}, max |Δbeep| {parity.beep_error:.2e} "
                    f"(tolerance {self.tolerance:g})"
                )
        return out


def make_session(model_bytes: bytes, threads: int = 1) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(model_bytes, options, providers=["CPUExecutionProvider"])


def run_session(session: ort.InferenceSession | ReferenceEvaluator, batch: Batch) -> Outputs:
    """One call per input at batch 1, as the runtime does."""
    count = len(batch[INPUT_NAMES[0]])
    results = [
        session.run(list(OUTPUT_NAMES), {k: batch[k][i : i + 1] for k in INPUT_NAMES})
        for i in range(count)
    ]
    return {name: np.concatenate([r[j] for r in results]) for j, name in enumerate(OUTPUT_NAMES)}


def run_torch(policy: FusedPolicy, batch: Batch, chunk: int = 64) -> Outputs:
    count = len(batch[INPUT_NAMES[0]])
    parts: list[tuple[torch.Tensor, ...]] = []
    with torch.no_grad():
        for start in range(0, count, chunk):
            args = (torch.from_numpy(batch[k][start : start + chunk]) for k in INPUT_NAMES)
            parts.append(policy.eval()(*args))
    return {name: torch.cat([p[j] for p in parts]).numpy() for j, name in enumerate(OUTPUT_NAMES)}


def parity(a: Outputs, b: Outputs) -> Parity:
    action, beep = OUTPUT_NAMES
    return Parity(
        count=len(a[action]),
        action_error=float(np.max(np.abs(a[action] - b[action]))),
        beep_error=float(np.max(np.abs(a[beep] - b[beep]))),
    )


def worst(a: Parity, b: Parity) -> Parity:
    return Parity(
        max(a.count, b.count), max(a.action_error, b.action_error), max(a.beep_error, b.beep_error)
    )


def interface_problems(model: onnx.ModelProto, spec: ObsSpec, dynamic_batch: bool) -> list[str]:
    """Differences between the graph's declared inputs/outputs and spec v1."""
    expected_in = {"sensor_map": spec.sensor_shape, "ped_map": spec.ped_shape}
    expected_in["goal"] = spec.goal_shape
    expected_out = {"action": (1, 2), "beep": (1, 1)}
    problems = []
    for kind, values, expected in (
        ("inputs", model.graph.input, expected_in),
        ("outputs", model.graph.output, expected_out),
    ):
        names = tuple(v.name for v in values)
        wanted = INPUT_NAMES if kind == "inputs" else OUTPUT_NAMES
        if names != wanted:
            problems.append(f"graph {kind} are {names}, spec needs {wanted}")
            continue
        for value in values:
            tensor = value.type.tensor_type
            dims = tuple(d.dim_value if d.HasField("dim_value") else None for d in tensor.shape.dim)
            want = (None if dynamic_batch else 1, *expected[value.name][1:])
            if tensor.elem_type != onnx.TensorProto.FLOAT or dims != want:
                problems.append(f"{value.name} is declared {dims}, spec needs float32 {want}")
    return problems


def structure_problems(model_bytes: bytes, spec: ObsSpec, dynamic_batch: bool) -> list[str]:
    """The ONNX checker's verdict (full check) and the spec v1 interface, as problem lines."""
    model = onnx.load_from_string(model_bytes)
    try:
        onnx.checker.check_model(model, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as e:
        lines = str(e).strip().splitlines()
        return [f"onnx.checker: {lines[0] if lines else type(e).__name__}"]
    return interface_problems(model, spec, dynamic_batch)


def verify_fp32(
    model_bytes: bytes,
    policy: FusedPolicy,
    probes: Batch,
    spec: ObsSpec,
    dynamic_batch: bool = False,
    tolerance: float = TOLERANCE,
) -> Verification:
    """Run all checks on the exact bytes that would be written."""
    problems = structure_problems(model_bytes, spec, dynamic_batch)
    if problems:
        return Verification(tuple(problems), None, None, tolerance)
    model = onnx.load_from_string(model_bytes)
    expected = run_torch(policy, probes)
    session = make_session(model_bytes)
    on_ort = parity(run_session(session, probes), expected)
    if dynamic_batch:  # the whole probe set in one call, too
        batched = dict(zip(OUTPUT_NAMES, session.run(list(OUTPUT_NAMES), probes), strict=True))
        on_ort = worst(on_ort, parity(batched, expected))
    few = {k: v[:REFERENCE_PROBES] for k, v in probes.items()}
    few_expected = {k: v[:REFERENCE_PROBES] for k, v in expected.items()}
    on_reference = parity(run_session(ReferenceEvaluator(model), few), few_expected)
    return Verification((), on_ort, on_reference, tolerance)
