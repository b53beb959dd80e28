"""Calibration files for int8 quantization: recorded observations in an .npz archive.

Format (all arrays floating point, cast to float32; other arrays in the archive are ignored):

    sensor_map  [N, 1, 48, 48]   values in [0, 1]
    ped_map     [N, 3, 48, 48]   channel 0 in [0, 1]
    goal        [N, 5]

i.e. N observations of spec v1 stacked along axis 0, exactly what the policy sees at runtime.
Write one with `numpy.savez(path, sensor_map=..., ped_map=..., goal=...)`.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sli.export.probes import Batch
from sli.models.atomic import atomic_write
from sli.runtime.spec import INPUT_NAMES, ObsSpec


class CalibrationError(ValueError):
    """A calibration file that cannot be used; one-line message."""


@dataclass(frozen=True)
class Calibration:
    observations: Batch
    sha256: str  # of the file's bytes

    @property
    def count(self) -> int:
        return len(self.observations[INPUT_NAMES[0]])


def load_calibration(path: str | Path, spec: ObsSpec) -> Calibration:
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read ({e.strerror})") from None
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, EOFError, ValueError, zipfile.BadZipFile):
        raise CalibrationError(f"{path}: not an .npz archive") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise CalibrationError(f"{path}: not an .npz archive (a single array)")
    with archive:
        if missing := [k for k in INPUT_NAMES if k not in archive.files]:
            raise CalibrationError(f"{path}: lacks arrays {', '.join(missing)}")
        try:
            arrays = {k: archive[k] for k in INPUT_NAMES}
        except ValueError:  # object arrays need pickle, which a data file has no business with
            raise CalibrationError(f"{path}: holds pickled objects (refused)") from None
        except (OSError, EOFError, zipfile.BadZipFile):
            raise CalibrationError(f"{path}: corrupt .npz archive") from None
    return Calibration(_validate(path, arrays, spec), hashlib.sha256(data).hexdigest())


def _validate(path: Path, arrays: dict[str, np.ndarray], spec: ObsSpec) -> Batch:
    shapes = {"sensor_map": spec.sensor_shape, "ped_map": spec.ped_shape}
    shapes["goal"] = spec.goal_shape
    count = len(arrays["sensor_map"]) if arrays["sensor_map"].ndim else 0
    if count < 1:
        raise CalibrationError(f"{path}: holds no observations")
    out: Batch = {}
    for name, array in arrays.items():
        want = (count, *shapes[name][1:])
        if array.shape != want:
            raise CalibrationError(
                f"{path}: {name} has shape {list(array.shape)}, need {list(want)}"
            )
        if not np.issubdtype(array.dtype, np.floating):
            raise CalibrationError(f"{path}: {name} has dtype {array.dtype}, need floating point")
        if not np.isfinite(array).all():
            raise CalibrationError(f"{path}: {name} holds NaN/Inf values")
        out[name] = np.ascontiguousarray(array, dtype=np.float32)
    for name, values in (("sensor_map", out["sensor_map"]), ("ped_map", out["ped_map"][:, 0])):
        if values.min() < 0.0 or values.max() > 1.0:
            raise CalibrationError(f"{path}: {name} occupancy values outside [0, 1]")
    return out


def save_calibration(path: str | Path, batch: Batch) -> None:
    """Write observations in the calibration format (for recorders and tests)."""
    with atomic_write(path) as f:
        np.savez(f, **{k: np.asarray(batch[k], np.float32) for k in INPUT_NAMES})
