"""`sli-export checkpoint.pt [-o model.onnx]`: checkpoint -> verified ONNX model for the robot.

Exit codes: 0 written; 1 the model failed verification (or int8 was refused), nothing written;
2 bad input (missing or invalid checkpoint or calibration file, bad arguments), nothing written.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from sli.export.calibration import CalibrationError
from sli.export.pipeline import QUANTIZATIONS, ExportInputError, export_checkpoint
from sli.models import CheckpointError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sli-export",
        description="Export a checkpoint to one ONNX model (planner + interaction head, spec v1 "
        "inputs and outputs, metadata), verified against torch before it is written.",
        epilog="Exit codes: 0 written, 1 verification failed or int8 refused, 2 bad input. "
        "Nothing is written unless verification passes.",
    )
    parser.add_argument("checkpoint", type=Path, help="checkpoint written by sli-train")
    parser.add_argument(
        "-o", "--output", type=Path, help="ONNX file to write (default: CHECKPOINT.onnx)"
    )
    parser.add_argument(
        "--dynamic-batch",
        action="store_true",
        help="symbolic batch dimension (for evaluation; the robot uses batch 1)",
    )
    parser.add_argument(
        "--quantize", choices=QUANTIZATIONS, help="static QDQ quantization (needs --calibration)"
    )
    parser.add_argument(
        "--calibration",
        type=Path,
        metavar="FILE",
        help=".npz of recorded observations: sensor_map [N,1,48,48], ped_map [N,3,48,48], "
        "goal [N,5]",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write the int8 model even if beep decisions agree with FP32 on fewer than 99%%",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        report = export_checkpoint(
            args.checkpoint,
            args.output,
            dynamic_batch=args.dynamic_batch,
            quantize=args.quantize,
            calibration=args.calibration,
            force=args.force,
        )
    except (CheckpointError, CalibrationError, ExportInputError) as e:
        print(f"sli-export: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # e.g. the output directory is not writable
        print(f"sli-export: error: {e.filename or ''}: {e.strerror}", file=sys.stderr)
        return 2
    print("\n".join(report.lines))
    return 0 if report.written is not None else 1


if __name__ == "__main__":
    sys.exit(main())
