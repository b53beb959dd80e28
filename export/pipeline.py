"""checkpoint (or FP32 model) -> verified ONNX file: the whole of `sli-export` except argument
parsing.

Inputs are validated first (checkpoint, calibration files and recordings); onnx and the
exporter (`sli.export.build`) load afterwards, so bad input is refused quickly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from sli.export.calibration import CalibrationError, load_calibration_sources
from sli.export.probes import Batch
from sli.models import load_checkpoint
from sli.models.atomic import atomic_write
from sli.spec import SPEC_V1, ObsSpec
from sli.train.processes import MAX_WORKERS

ONNX_SUFFIX = ".onnx"
DEFAULT_SIM_EPISODES = 20  # calibration episodes, scenarios alternating: about 500 observations
DEFAULT_GATE_EPISODES = 500  # episodes 0..499 of each scenario, as Table II
MAX_EPISODES = 100_000  # per scenario and model: days of simulation on two cores


class ExportInputError(ValueError):
    """Bad arguments (as opposed to a bad checkpoint or calibration file)."""


@dataclass(frozen=True)
class Int8Options:
    """`--int8`: what to calibrate on and how many episodes the closed-loop gate runs."""

    calibration: tuple[Path, ...] = ()  # .npz observation files and .mcap recordings
    sim_episodes: int = DEFAULT_SIM_EPISODES
    gate_episodes: int = DEFAULT_GATE_EPISODES
    gate_workers: int = 2

    def __post_init__(self) -> None:
        if not 0 <= self.sim_episodes <= MAX_EPISODES:
            raise ExportInputError(f"calibration episodes must be in [0, {MAX_EPISODES}]")
        if not 1 <= self.gate_episodes <= MAX_EPISODES:
            raise ExportInputError(f"gate episodes must be in [1, {MAX_EPISODES}]")
        if not 1 <= self.gate_workers <= MAX_WORKERS:
            raise ExportInputError(f"gate workers must be in [1, {MAX_WORKERS}]")


@dataclass
class ExportReport:
    lines: list[str] = field(default_factory=list)
    written: Path | None = None  # None: verification failed or int8 refused; nothing written
    refused: str | None = None  # the int8 gate's one-line reason, when it refused the model


def default_output(source: Path, int8: bool) -> Path:
    stem = source.with_suffix("") if source.suffix == ONNX_SUFFIX else source
    return stem.with_suffix(".int8.onnx") if int8 else source.with_suffix(ONNX_SUFFIX)


def export_checkpoint(
    source: str | Path,
    output: str | Path | None = None,
    *,
    dynamic_batch: bool = False,
    int8: Int8Options | None = None,
    progress: Callable[[str], None] | None = None,
) -> ExportReport:
    """Export and verify a checkpoint, or take an FP32 model that sli-export wrote (with
    `int8` only); quantize it if `int8` is given; write `output` atomically only if every check
    passes (default: the source's path with `.onnx`, or `.int8.onnx`).

    Raises CheckpointError, CalibrationError or ExportInputError for bad input, before any
    output exists. A model that fails verification or the int8 gate is reported (`written` is
    None; `refused` names the failed int8 check). `progress` sees each report line as it comes
    (the closed-loop gate takes minutes)."""
    source = Path(source)
    out = Path(output) if output is not None else default_output(source, int8 is not None)
    _check_arguments(source, out, int8)
    report = ExportReport()

    def note(line: str) -> None:
        report.lines.append(line)
        if progress is not None:
            progress(line)

    if source.suffix == ONNX_SUFFIX:
        fp32, metadata = _fp32_model(source)
        spec, dynamic_batch = SPEC_V1, metadata.get("sli.batch") == "dynamic"
        calibration = _calibration_sources(int8, spec)
        note(f"model {source}: fp32, checkpoint sha256 {metadata['sli.checkpoint_sha256'][:16]}")
        description = "int8 QDQ"
    else:
        checkpoint = load_checkpoint(source)
        spec = checkpoint.spec
        calibration = _calibration_sources(int8, spec)
        from sli.export.build import build_model

        prov = checkpoint.provenance
        note(
            f"checkpoint {source}: arch {checkpoint.arch}, seed {prov.seed}, "
            f"code {prov.code_version}, sha256 {checkpoint.sha256[:16]}"
        )
        built = build_model(checkpoint, dynamic_batch, note)
        if built is None:
            return report
        fp32, description = built.data, built.description
    data = fp32
    if int8 is not None:
        from sli.export.build import Int8Plan, build_int8
        from sli.export.gate import Int8Refused

        plan = Int8Plan(calibration, int8.sim_episodes, int8.gate_episodes, int8.gate_workers)
        try:
            data = build_int8(fp32, spec, dynamic_batch, plan, note)
        except Int8Refused as refusal:
            report.refused = str(refusal)
            note(f"int8 model refused ({refusal}): nothing written")
            return report
        description = description.replace("fp32", "int8 QDQ")
    with atomic_write(out) as f:
        f.write(data)
    report.written = out
    note(f"wrote {out} ({len(data) / 1e6:.2f} MB, {description})")
    return report


def _calibration_sources(int8: Int8Options | None, spec: ObsSpec) -> list[tuple[str, Batch]]:
    return [] if int8 is None else load_calibration_sources(list(int8.calibration), spec)


def _fp32_model(path: Path) -> tuple[bytes, dict[str, str]]:
    """Bytes and metadata of an FP32 model that sli-export wrote for this runtime's spec
    (ExportInputError otherwise)."""
    from sli.runtime.policy import Policy, PolicyError

    try:
        metadata = Policy.load(path).metadata
    except PolicyError as e:
        raise ExportInputError(str(e)) from None
    quantization = metadata.get("sli.quantization")
    if quantization != "none" or "sli.checkpoint_sha256" not in metadata:
        raise ExportInputError(
            f"{path}: not an FP32 model of sli-export (sli.quantization={quantization!r})"
        )
    return path.read_bytes(), metadata


def _check_arguments(source: Path, out: Path, int8: Int8Options | None) -> None:
    if source.suffix == ONNX_SUFFIX and int8 is None:
        raise ExportInputError(f"{source}: already an ONNX model (--int8 quantizes one)")
    if not out.parent.is_dir():
        raise ExportInputError(f"{out}: directory {out.parent} does not exist")
    if out.exists() and source.exists() and out.resolve() == source.resolve():
        raise ExportInputError(f"{out}: output would overwrite its source")
    if int8 is not None and not int8.calibration and int8.sim_episodes == 0:
        raise CalibrationError("no calibration data: give --calibration or calibration episodes")
