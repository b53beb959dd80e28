"""Static int8 quantization (QDQ) of a verified FP32 model, and how far it drifts from FP32.

Activations are calibrated (min/max) on recorded observations; weights are quantized per
channel. The int8 model is judged against the FP32 ONNX model on the calibration observations
plus the verification probes: the fraction of inputs where the beep decision (P >= 0.5) is the
same, and the max abs action difference.
"""

from __future__ import annotations

import contextlib
import logging
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from onnxruntime.quantization import (
    CalibrationDataReader,
    QuantFormat,
    QuantType,
    quantize_static,
)

from sli.export.probes import Batch
from sli.export.verify import make_session, run_session
from sli.runtime.spec import INPUT_NAMES, OUTPUT_NAMES

BEEP_THRESHOLD = 0.5
MIN_AGREEMENT = 0.99


@dataclass(frozen=True)
class Int8Comparison:
    count: int
    beep_agreement: float  # fraction in [0, 1]
    action_error: float  # max abs, m/s or rad/s

    @property
    def acceptable(self) -> bool:
        return self.beep_agreement >= MIN_AGREEMENT

    def line(self) -> str:
        verdict = "ok  " if self.acceptable else "FAIL"
        return (
            f"{verdict} int8 vs fp32 on {self.count} inputs: beep agreement "
            f"{100 * self.beep_agreement:.2f}% (need {100 * MIN_AGREEMENT:g}%), "
            f"max |Δaction| {self.action_error:.2e}"
        )


class _Observations(CalibrationDataReader):
    """Feeds the calibrator one observation at a time (batch 1, like the runtime)."""

    def __init__(self, batch: Batch) -> None:
        self._batch = batch
        self._next = 0

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self._next >= len(self._batch[INPUT_NAMES[0]]):
            return None
        i, self._next = self._next, self._next + 1
        return {k: self._batch[k][i : i + 1] for k in INPUT_NAMES}


def quantize_int8(fp32_bytes: bytes, calibration: Batch) -> bytes:
    with tempfile.TemporaryDirectory(prefix="sli-quant-") as tmp:
        src, dst = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        src.write_bytes(fp32_bytes)
        with _quiet_quantizer():
            quantize_static(
                str(src),
                str(dst),
                _Observations(calibration),
                quant_format=QuantFormat.QDQ,
                per_channel=True,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
            )
        return dst.read_bytes()


def compare_int8(fp32_bytes: bytes, int8_bytes: bytes, inputs: Batch) -> Int8Comparison:
    action, beep = OUTPUT_NAMES
    ref = run_session(make_session(fp32_bytes), inputs)
    got = run_session(make_session(int8_bytes), inputs)
    same = (ref[beep] >= BEEP_THRESHOLD) == (got[beep] >= BEEP_THRESHOLD)
    return Int8Comparison(
        count=len(same),
        beep_agreement=float(np.mean(same)),
        action_error=float(np.max(np.abs(ref[action] - got[action]))),
    )


@contextlib.contextmanager
def _quiet_quantizer() -> Iterator[None]:
    # quantize_static logs advice (pre-processing) on the root logger; keep sli-export's
    # report the only thing the user reads.
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        yield
    finally:
        root.setLevel(level)
