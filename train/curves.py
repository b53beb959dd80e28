"""Learning curves (episode return, success rate) from a PPO CSV log, drawn with OpenCV."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import cv2
import numpy as np

_W, _H, _M = 640, 260, 50  # panel size and margin, px


def _panel(x: np.ndarray, y: np.ndarray, title: str, color: tuple[int, int, int]) -> np.ndarray:
    img = np.full((_H, _W, 3), 255, np.uint8)
    ok = np.isfinite(y)
    cv2.putText(img, title, (_M, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (_M, 30), (_W - 10, _H - 30), (0, 0, 0), 1)
    if ok.sum() == 0:
        return img
    x, y = x[ok], y[ok]
    x0, x1 = float(x.min()), float(max(x.max(), x.min() + 1))
    y0, y1 = float(y.min()), float(y.max())
    if math.isclose(y0, y1):
        y0, y1 = y0 - 1, y1 + 1
    px = _M + (x - x0) / (x1 - x0) * (_W - 10 - _M)
    py = (_H - 30) - (y - y0) / (y1 - y0) * (_H - 60)
    cv2.polylines(img, [np.stack([px, py], 1).astype(np.int32)], False, color, 2, cv2.LINE_AA)
    for value, yy in ((y1, 35), (y0, _H - 32)):
        cv2.putText(img, f"{value:.3g}", (2, yy + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    cv2.putText(
        img,
        f"env steps {x0:.0f} .. {x1:.0f}",
        (_M, _H - 10),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (0, 0, 0),
        1,
    )
    return img


def write_curves(csv_path: Path, png_path: Path) -> None:
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    x = np.array([float(r["env_steps"]) for r in rows])
    ret = np.array([float(r["mean_return"]) for r in rows])
    success = np.array([float(r["success_rate"]) for r in rows])
    img = np.vstack(
        [
            _panel(x, ret, "mean episode return", (200, 80, 0)),
            _panel(x, success, "success rate", (0, 150, 0)),
        ]
    )
    tmp = png_path.with_name(f".{png_path.name}.tmp.png")
    if not cv2.imwrite(str(tmp), img):
        raise OSError(f"cannot write {png_path}")
    os.replace(tmp, png_path)
