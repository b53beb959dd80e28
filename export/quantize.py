"""Static int8 quantization (QDQ) of a verified FP32 model: activations calibrated (min/max)
on observations, weights quantized per channel. Whether the result may ship is
`sli.export.gate`'s call."""

from __future__ import annotations

import contextlib
import logging
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from onnxruntime.quantization import (
    CalibrationDataReader,
    QuantFormat,
    QuantType,
    quantize_static,
)

from sli.export.probes import Batch
from sli.spec import INPUT_NAMES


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
