"""checkpoint -> verified ONNX file: the whole of `sli-export` except argument parsing."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import onnx

from sli.export import metadata as md
from sli.export.calibration import Calibration, load_calibration
from sli.export.onnx_export import OPSET, export_fused, set_metadata
from sli.export.probes import concat, verification_probes
from sli.export.quantize import compare_int8, quantize_int8
from sli.export.verify import structure_problems, verify_fp32
from sli.models import load_checkpoint
from sli.models.atomic import atomic_write
from sli.runtime.spec import ObsSpec

QUANTIZATIONS = ("int8",)


class ExportInputError(ValueError):
    """Bad arguments (as opposed to a model that fails verification)."""


@dataclass
class ExportReport:
    lines: list[str] = field(default_factory=list)
    written: Path | None = None  # None: verification failed or int8 refused; nothing written


def default_output(checkpoint: Path, quantize: str | None) -> Path:
    return checkpoint.with_suffix(f".{quantize}.onnx" if quantize else ".onnx")


def export_checkpoint(
    checkpoint_path: str | Path,
    output: str | Path | None = None,
    *,
    dynamic_batch: bool = False,
    quantize: str | None = None,
    calibration: str | Path | None = None,
    force: bool = False,
) -> ExportReport:
    """Export, verify and, only if verification passes, write `output` atomically.

    Raises CheckpointError, CalibrationError or ExportInputError for bad input, before any
    output exists. A model that fails verification is reported (`written` is None)."""
    checkpoint_path = Path(checkpoint_path)
    out = Path(output) if output is not None else default_output(checkpoint_path, quantize)
    _check_arguments(checkpoint_path, out, quantize, calibration)
    checkpoint = load_checkpoint(checkpoint_path)
    spec = checkpoint.spec
    calib = load_calibration(calibration, spec) if calibration is not None else None

    prov = checkpoint.provenance
    report = ExportReport()
    report.lines.append(
        f"checkpoint {checkpoint_path}: arch {checkpoint.arch}, seed {prov.seed}, "
        f"code {prov.code_version}, sha256 {checkpoint.sha256[:16]}"
    )
    policy = checkpoint.fused()
    model = export_fused(policy, spec, dynamic_batch)
    set_metadata(model, md.model_metadata(checkpoint, spec, dynamic_batch))
    final = model.SerializeToString()
    probes = verification_probes(spec=spec)
    verification = verify_fp32(final, policy, probes, spec, dynamic_batch)
    report.lines += verification.lines()
    if not verification.passed:
        report.lines.append("verification failed: nothing written")
        return report

    if calib is not None:
        final = _quantize(final, calib, probes, spec, dynamic_batch, force, report)
        if final is None:
            return report

    with atomic_write(out) as f:
        f.write(final)
    report.written = out
    kind = "int8 QDQ" if calib is not None else "fp32"
    batch = "dynamic batch" if dynamic_batch else "batch 1"
    report.lines.append(f"wrote {out} ({len(final) / 1e6:.2f} MB, opset {OPSET}, {batch}, {kind})")
    return report


def _check_arguments(
    checkpoint: Path, out: Path, quantize: str | None, calibration: str | Path | None
) -> None:
    if quantize is not None and quantize not in QUANTIZATIONS:
        raise ExportInputError(f"unknown quantization {quantize!r} (known: int8)")
    if (quantize is None) != (calibration is None):
        raise ExportInputError("--quantize int8 and --calibration FILE go together")
    if not out.parent.is_dir():
        raise ExportInputError(f"{out}: directory {out.parent} does not exist")
    if out.exists() and checkpoint.exists() and out.resolve() == checkpoint.resolve():
        raise ExportInputError(f"{out}: output would overwrite the checkpoint")


def _quantize(
    fp32_bytes: bytes,
    calib: Calibration,
    probes: dict,
    spec: ObsSpec,
    dynamic_batch: bool,
    force: bool,
    report: ExportReport,
) -> bytes | None:
    """The int8 model carrying the FP32 model's metadata plus its own, or None (reported)
    when it is broken or, without `force`, its beep decisions drift too far."""
    int8_bytes = quantize_int8(fp32_bytes, calib.observations)
    comparison = compare_int8(fp32_bytes, int8_bytes, concat(calib.observations, probes))
    int8 = onnx.load_from_string(int8_bytes)
    set_metadata(
        int8,
        {
            **{p.key: p.value for p in onnx.load_from_string(fp32_bytes).metadata_props},
            md.QUANTIZATION: "int8",
            md.CALIBRATION_SHA256: calib.sha256,
            md.CALIBRATION_COUNT: str(calib.count),
            md.INT8_BEEP_AGREEMENT: repr(comparison.beep_agreement),
            md.INT8_MAX_ACTION_ERROR: repr(comparison.action_error),
        },
    )
    int8_bytes = int8.SerializeToString()
    if problems := structure_problems(int8_bytes, spec, dynamic_batch):
        report.lines += [f"FAIL int8 model: {p}" for p in problems]
        report.lines.append("verification failed: nothing written")
        return None
    report.lines.append(
        f"ok   int8 QDQ model: onnx.checker and interface, {calib.count} calibration observations"
    )
    report.lines.append(comparison.line())
    if not comparison.acceptable:
        if not force:
            report.lines.append("int8 model refused: nothing written (--force writes it anyway)")
            return None
        report.lines.append("int8 model below the agreement bar, written because of --force")
    return int8_bytes
