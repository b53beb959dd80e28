"""`sli-export checkpoint.pt [-o model.onnx]`: checkpoint -> verified ONNX model for the robot;
`sli-export checkpoint.pt|model.onnx --int8`: the int8 model, only if it passes the gate.

Exit codes: 0 written; 1 the FP32 model failed verification, nothing written; 2 bad input
(missing or invalid checkpoint, model or calibration data, bad arguments) or an int8 model that
failed the gate (the line names the metric), nothing written.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from sli.export.calibration import CalibrationError
from sli.export.pipeline import (
    DEFAULT_GATE_EPISODES,
    DEFAULT_SIM_EPISODES,
    MAX_EPISODES,
    ExportInputError,
    Int8Options,
    export_checkpoint,
)
from sli.models import CheckpointError
from sli.options.numbers import integer
from sli.options.parser import OneLineParser
from sli.train.processes import MAX_WORKERS


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="sli-export",
        description="Export a checkpoint to one ONNX model (planner + interaction head, spec v1 "
        "inputs and outputs, metadata), verified against torch before it is written; with "
        "--int8, quantize it (or an FP32 model sli-export wrote) and write the int8 model only "
        "if it matches its FP32 source on outputs and in closed-loop simulator episodes.",
        epilog="Exit codes: 0 written, 1 FP32 verification failed, 2 bad input or the int8 "
        "model failed the gate. Nothing is written unless every check passes.",
    )
    parser.add_argument(
        "source", type=Path, help="checkpoint written by sli-train, or (with --int8) an FP32 model"
    )
    parser.add_argument(
        "-o", "--output", type=Path, help="ONNX file to write (default: SOURCE.onnx, .int8.onnx)"
    )
    parser.add_argument(
        "--dynamic-batch",
        action="store_true",
        help="symbolic batch dimension (for evaluation; the robot uses batch 1)",
    )
    parser.add_argument(
        "--int8",
        action="store_true",
        help="static QDQ int8 (per-channel weights), gated against the FP32 model",
    )
    parser.add_argument(
        "--calibration",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="more int8 calibration data, repeatable: .npz of observations (sensor_map "
        "[N,1,48,48], ped_map [N,3,48,48], goal [N,5]) or an .mcap recording (sli-record)",
    )
    parser.add_argument(
        "--calibration-episodes",
        type=integer(0, MAX_EPISODES),
        default=DEFAULT_SIM_EPISODES,
        metavar="N",
        help="simulator episodes driven by the FP32 model whose observations are calibration "
        f"data (default {DEFAULT_SIM_EPISODES}; 0: the --calibration files only)",
    )
    parser.add_argument(
        "--gate-episodes",
        type=integer(1, MAX_EPISODES),
        default=DEFAULT_GATE_EPISODES,
        metavar="N",
        help="closed-loop gate: episodes 0..N-1 of each scenario with both models; success, "
        f"PedColl and beep rate must agree within 0.01 (default {DEFAULT_GATE_EPISODES})",
    )
    parser.add_argument(
        "--gate-workers",
        type=integer(1, MAX_WORKERS),
        default=2,
        metavar="W",
        help="processes for the gate (2)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.calibration and not args.int8:
            raise ExportInputError("--calibration needs --int8")
        int8 = None
        if args.int8:
            int8 = Int8Options(
                tuple(args.calibration),
                args.calibration_episodes,
                args.gate_episodes,
                args.gate_workers,
            )
        report = export_checkpoint(
            args.source, args.output, dynamic_batch=args.dynamic_batch, int8=int8, progress=print
        )
    except (CheckpointError, CalibrationError, ExportInputError) as e:
        print(f"sli-export: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # e.g. the output directory is not writable
        print(f"sli-export: error: {e.filename or ''}: {e.strerror}", file=sys.stderr)
        return 2
    if report.refused is not None:
        print(f"sli-export: error: int8 model refused, {report.refused}", file=sys.stderr)
        return 2
    return 0 if report.written is not None else 1


if __name__ == "__main__":
    sys.exit(main())
