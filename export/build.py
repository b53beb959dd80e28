"""The heavy half of `sli-export`: export, metadata and verification of an already validated
checkpoint, and int8 quantization behind its gate, producing the exact bytes to write (or
nothing)."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import onnx

from sli.export import metadata as md
from sli.export.calibration import observations_sha256, simulator_observations
from sli.export.gate import Int8Refused, closed_loop_gate, compare_outputs
from sli.export.onnx_export import OPSET, export_fused, get_metadata, set_metadata
from sli.export.probes import Batch, concat, verification_probes
from sli.export.quantize import quantize_int8
from sli.export.verify import structure_problems, verify_fp32
from sli.models import Checkpoint
from sli.spec import INPUT_NAMES, ObsSpec


@dataclass(frozen=True)
class BuiltModel:
    data: bytes
    description: str  # for the report, e.g. "opset 18, batch 1, fp32"


def build_model(
    checkpoint: Checkpoint, dynamic_batch: bool, report: Callable[[str], None]
) -> BuiltModel | None:
    """Verified FP32 model bytes, or None when verification failed; every check is reported."""
    spec = checkpoint.spec
    policy = checkpoint.fused()
    model = export_fused(policy, spec, dynamic_batch)
    set_metadata(model, md.model_metadata(checkpoint, spec, dynamic_batch))
    data = model.SerializeToString()
    verification = verify_fp32(data, policy, verification_probes(spec=spec), spec, dynamic_batch)
    for line in verification.lines():
        report(line)
    if not verification.passed:
        report("verification failed: nothing written")
        return None
    batch = "dynamic batch" if dynamic_batch else "batch 1"
    return BuiltModel(data, f"opset {OPSET}, {batch}, fp32")


@dataclass(frozen=True)
class Int8Plan:
    """What `sli-export --int8` calibrates on and how long its closed-loop gate runs."""

    calibration: list[tuple[str, Batch]]  # validated file and recording observations
    sim_episodes: int  # simulator episodes driven by the FP32 model, calibration data too
    gate_episodes: int
    gate_workers: int


def build_int8(
    fp32: bytes,
    spec: ObsSpec,
    dynamic_batch: bool,
    plan: Int8Plan,
    report: Callable[[str], None],
) -> bytes:
    """The int8 model bytes (the FP32 model's metadata plus its own), or Int8Refused naming the
    check it failed (`sli.export.gate`)."""
    with tempfile.TemporaryDirectory(prefix="sli-int8-") as tmp:
        fp32_path, int8_path = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        fp32_path.write_bytes(fp32)
        calibration = _calibration(fp32_path, plan, report)
        count = len(calibration[INPUT_NAMES[0]])
        int8 = quantize_int8(fp32, calibration)
        if problems := structure_problems(int8, spec, dynamic_batch):
            raise Int8Refused(f"int8 model is malformed: {problems[0]}")
        report(f"ok   int8 QDQ model: onnx.checker (full_check) and spec {spec.version} interface")
        parity = compare_outputs(fp32, int8, concat(calibration, verification_probes(spec=spec)))
        report(parity.line())
        if reason := parity.reason():
            raise Int8Refused(f"output parity: {reason}")
        model = onnx.load_from_string(int8)
        set_metadata(
            model,
            {
                **get_metadata(onnx.load_from_string(fp32)),
                md.QUANTIZATION: "int8",
                md.CALIBRATION_SHA256: observations_sha256(calibration),
                md.CALIBRATION_COUNT: str(count),
                md.INT8_BEEP_AGREEMENT: repr(parity.beep_agreement),
                md.INT8_MAX_ACTION_ERROR: repr(parity.action_error),
            },
        )
        int8 = model.SerializeToString()
        int8_path.write_bytes(int8)
        report(
            f"closed loop: episodes 0..{plan.gate_episodes - 1} of each scenario, fp32 and "
            f"int8, {plan.gate_workers} worker(s)"
        )
        gate = closed_loop_gate(fp32_path, int8_path, plan.gate_episodes, plan.gate_workers, report)
        if reason := gate.reason():
            raise Int8Refused(f"closed loop: {reason}")
    return int8


def _calibration(fp32_path: Path, plan: Int8Plan, report: Callable[[str], None]) -> Batch:
    parts = []
    for label, batch in plan.calibration:
        report(f"calibration: {len(batch[INPUT_NAMES[0]])} observations from {label}")
        parts.append(batch)
    if plan.sim_episodes:
        batch = simulator_observations(fp32_path, plan.sim_episodes)
        report(
            f"calibration: {len(batch[INPUT_NAMES[0]])} observations from {plan.sim_episodes} "
            "simulator episodes driven by the fp32 model"
        )
        parts.append(batch)
    return concat(*parts)
