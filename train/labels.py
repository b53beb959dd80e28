"""The SLI label file: situations (pedestrian map + the planner's next command) and beep labels.

One .npz (see `sli.train.arrays`) with N rows:

| column | dtype, shape | meaning |
|---|---|---|
| `ped_map` | float16 [N, 3, 48, 48] | spec-v1 pedestrian map (the network input) |
| `sensor_map` | uint8 [N, 48, 48] | spec-v1 sensor map in hundredths (context for reviewers) |
| `command` | float32 [N, 2] | the planner's next (v, ω), m/s and rad/s (the network input) |
| `label` | int8 [N] | 1 beep, 0 no beep |
| `source` | int8 [N] | index into `SOURCES`: which oracle rule gave the label, or "human" |
| `scenario` | int8 [N] | index into `SCENARIO_CODES` |
| `seed`, `step` | int64 [N], int32 [N] | the episode seed and control step the situation is from |

A person reviews a file with `sli-train label render` (one PNG per situation and a decisions
CSV to edit) and `sli-train label apply` (writes the decisions back, source "human").
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import cv2
import numpy as np

from sli.spec import SPEC_V1
from sli.train import arrays
from sli.train.arrays import Columns, DataError
from sli.train.oracle import REASONS

SOURCES = (*REASONS, "human")
HUMAN = SOURCES.index("human")
SCENARIO_CODES = ("random", "circular", "replay")

_S = SPEC_V1.map_size
REQUIRED = {
    "ped_map": ("f", (3, _S, _S)),
    "sensor_map": ("u", (_S, _S)),
    "command": ("f", (2,)),
    "label": ("i", ()),
    "source": ("i", ()),
    "scenario": ("i", ()),
    "seed": ("i", ()),
    "step": ("i", ()),
}


def load_labels(path: str | os.PathLike) -> Columns:
    columns = arrays.load(path, REQUIRED)
    if not np.isin(columns["label"], (0, 1)).all():
        raise DataError(f"{path}: labels must be 0 (no beep) or 1 (beep)")
    if not ((columns["source"] >= 0) & (columns["source"] < len(SOURCES))).all():
        raise DataError(f"{path}: unknown label source codes")
    return columns


def save_labels(path: str | os.PathLike, columns: Columns) -> None:
    arrays.save(path, columns)


def class_balance(columns: Columns) -> dict:
    """Counts of beep / no beep, overall, per scenario and per label source."""
    label = columns["label"]
    out: dict = {"samples": len(label), "beep": int((label == 1).sum())}
    out["no_beep"] = out["samples"] - out["beep"]
    out["beep_fraction"] = out["beep"] / out["samples"] if out["samples"] else 0.0
    for code, name in enumerate(SCENARIO_CODES):
        here = columns["scenario"] == code
        if here.any():
            out[f"{name}_samples"] = int(here.sum())
            out[f"{name}_beep"] = int((label[here] == 1).sum())
    for code, name in enumerate(SOURCES):
        n = int((columns["source"] == code).sum())
        if n:
            out[f"source_{name}"] = n
    return out


# ----- review: render situations, read decisions back -----

_SCALE = 8  # pixels per map cell in review images


def render_situation(columns: Columns, i: int) -> np.ndarray:
    """A BGR review image of situation `i`: the sensor map in grey, pedestrians in red with
    their velocity (1 s of travel), the robot with its next command (2 s of travel, green)."""
    res = SPEC_V1.resolution
    px = _S * _SCALE
    grey = (columns["sensor_map"][i].astype(np.float32) / 100.0 * 255).astype(np.uint8)
    img = cv2.cvtColor(
        cv2.resize(grey, (px, px), interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR
    )
    ped = columns["ped_map"][i].astype(np.float32)
    occupied = cv2.resize(
        (ped[0] > 0.5).astype(np.uint8), (px, px), interpolation=cv2.INTER_NEAREST
    )
    img[occupied > 0] = (0.5 * img[occupied > 0] + (0, 0, 127)).astype(np.uint8)

    def to_px(x: float, y: float) -> tuple[int, int]:  # robot frame (x ahead, y left) -> pixel
        half = SPEC_V1.half_extent
        return round((half - y) / res * _SCALE), round((half - x) / res * _SCALE)

    rows, cols = np.nonzero(ped[0] > 0.5)
    if len(rows):
        for r, c in zip(
            rows[:: max(1, len(rows) // 40)], cols[:: max(1, len(rows) // 40)], strict=True
        ):
            x0 = SPEC_V1.half_extent - (r + 0.5) * res
            y0 = SPEC_V1.half_extent - (c + 0.5) * res
            vx, vy = float(ped[1, r, c]), float(ped[2, r, c])
            cv2.line(img, to_px(x0, y0), to_px(x0 + vx, y0 + vy), (0, 0, 255), 1, cv2.LINE_AA)
    v, w = (float(a) for a in columns["command"][i])
    pts, x, y, yaw = [], 0.0, 0.0, 0.0
    for _ in range(20):  # 2 s of the command
        x, y, yaw = x + v * 0.1 * math.cos(yaw), y + v * 0.1 * math.sin(yaw), yaw + w * 0.1
        pts.append(to_px(x, y))
    cv2.circle(img, to_px(0, 0), int(SPEC_V1.robot_radius / res * _SCALE), (255, 128, 0), 2)
    cv2.polylines(img, [np.array([to_px(0, 0), *pts], np.int32)], False, (0, 200, 0), 2)
    label = "BEEP" if columns["label"][i] == 1 else "no beep"
    text = f"#{i} {label} ({SOURCES[columns['source'][i]]}) v={v:.2f} w={w:+.2f}"
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 0, 255), 1, cv2.LINE_AA)
    return img


def write_review(columns: Columns, indices: np.ndarray, out_dir: Path) -> Path:
    """PNG per situation in `out_dir` and a `decisions.csv` (index,label) pre-filled with the
    current labels, for a reviewer to edit; returns the CSV path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for i in indices:
        path = out_dir / f"{int(i):06d}.png"
        tmp = path.with_name(f".{path.name}.tmp.png")
        if not cv2.imwrite(str(tmp), render_situation(columns, int(i))):
            raise OSError(f"cannot write {path}")
        os.replace(tmp, path)
    csv_path = out_dir / "decisions.csv"
    tmp = csv_path.with_name(".decisions.csv.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["index", "label"])
        for i in indices:
            writer.writerow([int(i), int(columns["label"][i])])
    os.replace(tmp, csv_path)
    return csv_path


def read_decisions(path: str | os.PathLike, n: int) -> dict[int, int]:
    """index -> label from a decisions CSV; DataError on a bad row (with its line number)."""
    decisions: dict[int, int] = {}
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None or [h.strip() for h in header] != ["index", "label"]:
                raise DataError(f"{path}: the first line must be 'index,label'")
            for line, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                try:
                    i, label = int(row[0]), int(row[1])
                except (ValueError, IndexError):
                    raise DataError(f"{path}:{line}: expected 'index,label' integers") from None
                if not 0 <= i < n:
                    raise DataError(f"{path}:{line}: index {i} out of range (0..{n - 1})")
                if label not in (0, 1):
                    raise DataError(f"{path}:{line}: label must be 0 or 1, got {label}")
                decisions[i] = label
    except FileNotFoundError:
        raise DataError(f"{path}: no such file") from None
    return decisions


def apply_decisions(columns: Columns, decisions: dict[int, int]) -> tuple[Columns, int]:
    """A copy with the decided labels set (source "human") and how many labels changed."""
    out = {k: v.copy() for k, v in columns.items()}
    changed = 0
    for i, label in decisions.items():
        changed += int(out["label"][i] != label)
        out["label"][i] = label
        out["source"][i] = HUMAN
    return out, changed
