"""Real pedestrian trajectories in the ETH/UCY text formats, one row per pedestrian and frame:
`frame ped_id x y`, or the BIWI `obsmat.txt` layout `frame ped_id x z y vx vz vy` (8 columns,
the ground plane is x-y; its velocities are not used, they follow from the positions).

The file is resampled once onto its regular frame grid (`step_s` apart, 0.4 s for ETH/UCY):
`positions[f, p]` is pedestrian p at frame f, linearly interpolated across frames where the
annotation skipped it, NaN before its first and after its last annotation. Replayed pedestrians
move along straight lines between frames; how they react to the robot is the world's business
(`replay_mode` in `SimParams`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True, eq=False)
class Trajectories:
    path: str
    step_s: float
    ids: np.ndarray  # [P] int64, the file's pedestrian ids
    positions: np.ndarray  # [F, P, 2] float64, NaN where the pedestrian is not in the scene
    last_line: int  # line number of the file's last row, for messages about the whole file

    @property
    def duration(self) -> float:
        return (len(self.positions) - 1) * self.step_s

    def at(self, t: float, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions [n, 2] of pedestrians `columns` at time t (s from the first frame), and the
        mask of those present (both neighbouring frames annotated)."""
        f = t / self.step_s
        i = min(max(math.floor(f), 0), len(self.positions) - 2)
        alpha = min(max(f - i, 0.0), 1.0)
        a, b = self.positions[i, columns], self.positions[i + 1, columns]
        if alpha == 0.0:
            pos = a
            present = ~np.isnan(a[:, 0])
        else:
            pos = a + alpha * (b - a)
            present = ~np.isnan(pos[:, 0])
        return np.where(present[:, None], pos, 0.0), present


def load_trajectories(path: str | os.PathLike, step_s: float = 0.4) -> Trajectories:
    """Read an ETH/UCY trajectory file; raise ValueError with a one-line reason if it is not one.
    Parsed files are cached by path, size and modification time."""
    path = os.fspath(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ValueError(f"cannot read trajectory file {path}: {exc.strerror}") from None
    return _load_cached(path, st.st_size, st.st_mtime_ns, float(step_s))


@lru_cache(maxsize=8)
def _load_cached(path: str, _size: int, _mtime: int, step_s: float) -> Trajectories:
    rows, last_line = _parse_rows(path)
    frames, ids = rows[:, 0], rows[:, 1]
    unique_frames = np.unique(frames)
    if len(unique_frames) < 2:
        raise ValueError(f"trajectory file {path}: needs at least two distinct frames")
    frame_step = np.min(np.diff(unique_frames))
    offsets = (unique_frames - unique_frames[0]) / frame_step
    if not np.allclose(offsets, np.round(offsets)):
        raise ValueError(
            f"trajectory file {path}: frame numbers are not on a regular grid (step {frame_step:g})"
        )
    frame_index = np.round((frames - unique_frames[0]) / frame_step).astype(np.int64)
    n_frames = int(frame_index.max()) + 1
    ped_ids, column = np.unique(ids.astype(np.int64), return_inverse=True)
    keys = frame_index * len(ped_ids) + column
    if len(np.unique(keys)) != len(keys):
        raise ValueError(f"trajectory file {path}: a pedestrian appears twice in one frame")
    positions = np.full((n_frames, len(ped_ids), 2), np.nan)
    for p in range(len(ped_ids)):
        rows_p = column == p
        f_p = frame_index[rows_p]
        order = np.argsort(f_p)
        f_p, xy = f_p[order], rows[rows_p][order, 2:4]
        span = np.arange(f_p[0], f_p[-1] + 1)
        positions[span, p, 0] = np.interp(span, f_p, xy[:, 0])
        positions[span, p, 1] = np.interp(span, f_p, xy[:, 1])
    positions.setflags(write=False)
    return Trajectories(
        path=path, step_s=step_s, ids=ped_ids, positions=positions, last_line=last_line
    )


# Columns of (frame, ped_id, x, y) in each accepted layout, by its number of columns.
LAYOUTS = {4: (0, 1, 2, 3), 8: (0, 1, 2, 4)}


def _parse_rows(path: str) -> tuple[np.ndarray, int]:
    """Rows [n, 4] of (frame, ped_id, x, y) and the line number of the last one."""
    rows = []
    layout = None
    lineno = 0
    try:
        with open(path, encoding="utf-8") as fh:
            for lineno, line in enumerate(fh, start=1):
                text = line.strip()
                if not text or text.startswith("#"):
                    continue
                parts = text.split()
                where = f"trajectory file {path}, line {lineno}"
                if len(parts) not in LAYOUTS:
                    raise ValueError(
                        f"{where}: expected 4 columns 'frame ped_id x y' or the 8 of obsmat.txt "
                        f"'frame ped_id x z y vx vz vy', got {len(parts)}"
                    )
                if layout is None:
                    layout = len(parts)
                elif len(parts) != layout:
                    raise ValueError(f"{where}: {len(parts)} columns after rows of {layout}")
                try:
                    numbers = [float(part) for part in parts]
                except ValueError:
                    raise ValueError(f"{where}: not numbers: {text[:60]!r}") from None
                if not all(math.isfinite(v) for v in numbers):
                    raise ValueError(f"{where}: non-finite value")
                values = [numbers[i] for i in LAYOUTS[layout]]
                if values[0] != round(values[0]) or values[1] != round(values[1]):
                    raise ValueError(f"{where}: frame and ped_id must be integers")
                rows.append(values)
    except UnicodeDecodeError:
        raise ValueError(f"trajectory file {path}: not a text file") from None
    except OSError as exc:
        raise ValueError(f"cannot read trajectory file {path}: {exc.strerror}") from None
    if not rows:
        raise ValueError(f"trajectory file {path}: no trajectory rows")
    return np.asarray(rows, dtype=np.float64), lineno
