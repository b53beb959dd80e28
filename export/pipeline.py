"""checkpoint -> verified ONNX file: the whole of `sli-export` except argument parsing.

Inputs are validated first, with only torch loaded; onnx, onnxruntime and the exporter
(`sli.export.build`) load afterwards, so bad input is refused quickly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sli.export.calibration import load_calibration
from sli.models import load_checkpoint
from sli.models.atomic import atomic_write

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
    """Export, verify and, only if verification passes, write `output` atomically
    (default: the checkpoint's path with `.onnx`, or `.int8.onnx`).

    Raises CheckpointError, CalibrationError or ExportInputError for bad input, before any
    output exists. A model that fails verification is reported (`written` is None)."""
    checkpoint_path = Path(checkpoint_path)
    out = Path(output) if output is not None else default_output(checkpoint_path, quantize)
    _check_arguments(checkpoint_path, out, quantize, calibration)
    checkpoint = load_checkpoint(checkpoint_path)
    calib = load_calibration(calibration, checkpoint.spec) if calibration is not None else None

    from sli.export.build import build_model

    prov = checkpoint.provenance
    report = ExportReport()
    report.lines.append(
        f"checkpoint {checkpoint_path}: arch {checkpoint.arch}, seed {prov.seed}, "
        f"code {prov.code_version}, sha256 {checkpoint.sha256[:16]}"
    )
    built = build_model(checkpoint, calib, dynamic_batch, force, report.lines)
    if built is None:
        return report
    with atomic_write(out) as f:
        f.write(built.data)
    report.written = out
    report.lines.append(f"wrote {out} ({len(built.data) / 1e6:.2f} MB, {built.description})")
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
