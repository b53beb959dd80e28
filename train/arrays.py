"""Column stores of training samples: dicts of equally long numpy arrays, saved as one .npz.

Writes go through a temporary file and `os.replace`, so a failed or interrupted write never
leaves a half-written data set behind.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

Columns = dict[str, np.ndarray]


class DataError(ValueError):
    """A data file that cannot be used; the message is one line."""


def concat(parts: list[Columns]) -> Columns:
    """Row-wise concatenation of column stores with the same keys (empty list: empty dict)."""
    parts = [p for p in parts if p]
    if not parts:
        return {}
    keys = parts[0].keys()
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def length(columns: Columns) -> int:
    sizes = {len(v) for v in columns.values()}
    if len(sizes) > 1:
        raise DataError(f"columns of different lengths: {sorted(sizes)}")
    return sizes.pop() if sizes else 0


def take(columns: Columns, index: np.ndarray) -> Columns:
    return {k: v[index] for k, v in columns.items()}


def save(path: str | os.PathLike, columns: Columns) -> None:
    path = Path(path)
    length(columns)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}.npz")
    try:
        np.savez(tmp, **columns)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load(path: str | os.PathLike, required: dict[str, tuple[str, tuple[int, ...]]]) -> Columns:
    """Load and check: `required` maps column name -> (dtype kind letters, trailing shape)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            columns = {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise DataError(f"{path}: no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise DataError(f"{path}: not a data file ({type(e).__name__})") from None
    for name, (kinds, shape) in required.items():
        if name not in columns:
            raise DataError(f"{path}: missing column {name!r}")
        a = columns[name]
        if a.dtype.kind not in kinds or a.shape[1:] != shape:
            raise DataError(
                f"{path}: column {name!r} is {a.dtype}{list(a.shape)}, expected trailing shape "
                f"{list(shape)}"
            )
    try:
        length(columns)
    except DataError as e:
        raise DataError(f"{path}: {e}") from None
    return columns
