"""Checkpoint -> ONNX export with verification and optional int8 quantization (`sli-export`)."""

from sli.export.calibration import Calibration, CalibrationError, load_calibration, save_calibration
from sli.export.pipeline import ExportInputError, ExportReport, export_checkpoint

__all__ = [
    "Calibration",
    "CalibrationError",
    "ExportInputError",
    "ExportReport",
    "export_checkpoint",
    "load_calibration",
    "save_calibration",
]
