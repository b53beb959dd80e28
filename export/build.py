"""The heavy half of `sli-export`: export, metadata, verification and int8 quantization of an
already validated checkpoint, producing the exact bytes to write (or nothing)."""

from __future__ import annotations

from dataclasses import dataclass

import onnx

from sli.export import metadata as md
from sli.export.calibration import Calibration
from sli.export.onnx_export import OPSET, export_fused, set_metadata
from sli.export.probes import Batch, concat, verification_probes
from sli.export.quantize import compare_int8, quantize_int8
from sli.export.verify import structure_problems, verify_fp32
from sli.models import Checkpoint


@dataclass(frozen=True)
class BuiltModel:
    data: bytes
    description: str  # e.g. "opset 18, batch 1, fp32"


def build_model(
    checkpoint: Checkpoint,
    calibration: Calibration | None,
    dynamic_batch: bool,
    force: bool,
    report: list[str],
) -> BuiltModel | None:
    """Verified model bytes, or None when verification failed or int8 was refused; every
    check appends its line to `report`."""
    spec = checkpoint.spec
    policy = checkpoint.fused()
    model = export_fused(policy, spec, dynamic_batch)
    set_metadata(model, md.model_metadata(checkpoint, spec, dynamic_batch))
    data = model.SerializeToString()
    probes = verification_probes(spec=spec)
    verification = verify_fp32(data, policy, probes, spec, dynamic_batch)
    report += verification.lines()
    if not verification.passed:
        report.append("verification failed: nothing written")
        return None
    batch = "dynamic batch" if dynamic_batch else "batch 1"
    if calibration is None:
        return BuiltModel(data, f"opset {OPSET}, {batch}, fp32")
    int8 = _quantized(data, calibration, probes, dynamic_batch, force, checkpoint, report)
    return None if int8 is None else BuiltModel(int8, f"opset {OPSET}, {batch}, int8 QDQ")


def _quantized(
    fp32: bytes,
    calibration: Calibration,
    probes: Batch,
    dynamic_batch: bool,
    force: bool,
    checkpoint: Checkpoint,
    report: list[str],
) -> bytes | None:
    """The int8 model carrying the FP32 model's metadata plus its own, or None (reported)
    when it is broken or, without `force`, its beep decisions drift too far from FP32's."""
    int8_bytes = quantize_int8(fp32, calibration.observations)
    comparison = compare_int8(fp32, int8_bytes, concat(calibration.observations, probes))
    int8 = onnx.load_from_string(int8_bytes)
    set_metadata(
        int8,
        {
            **{p.key: p.value for p in onnx.load_from_string(fp32).metadata_props},
            md.QUANTIZATION: "int8",
            md.CALIBRATION_SHA256: calibration.sha256,
            md.CALIBRATION_COUNT: str(calibration.count),
            md.INT8_BEEP_AGREEMENT: repr(comparison.beep_agreement),
            md.INT8_MAX_ACTION_ERROR: repr(comparison.action_error),
        },
    )
    int8_bytes = int8.SerializeToString()
    if problems := structure_problems(int8_bytes, checkpoint.spec, dynamic_batch):
        report += [f"FAIL int8 model: {p}" for p in problems]
        report.append("verification failed: nothing written")
        return None
    report.append(
        "ok   int8 QDQ model: onnx.checker (full_check) and spec v1 interface, "
        f"calibrated on {calibration.count} observations"
    )
    report.append(comparison.line())
    if not comparison.acceptable:
        if not force:
            report.append("int8 model refused: nothing written (--force writes it anyway)")
            return None
        report.append("int8 model below the agreement bar, written because of --force")
    return int8_bytes
