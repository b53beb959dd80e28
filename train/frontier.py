"""The success / beep-rate frontier of `sli-eval --table`, drawn with OpenCV: one panel per
scenario, every method a marker at (beep rate, success), the FD(d) and FDV(1.0, v) sweeps joined
by lines in the order of their parameter, and a legend."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from sli.sim.render import write_atomic

_W, _H = 560, 420  # one panel, px
_LEFT, _RIGHT, _TOP, _BOTTOM = 70, 20, 40, 60
_WHITE, _BLACK, _GRID = (255, 255, 255), (0, 0, 0), (225, 225, 225)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_BEEP_AXES = (0.1, 0.2, 0.25, 0.5, 1.0)  # beep-rate axis ends: labels every fifth are round
# BGR colour and marker of each method family.
_STYLE = {
    "Base": ((110, 110, 110), cv2.MARKER_SQUARE),
    "FD": ((190, 110, 30), cv2.MARKER_DIAMOND),
    "FDV": ((30, 140, 230), cv2.MARKER_TRIANGLE_UP),
    "SLI": ((40, 40, 220), cv2.MARKER_STAR),
    "Expert": ((40, 150, 40), cv2.MARKER_CROSS),
}


def family(method: str) -> str:
    """The legend entry of a method label: Base, FD, FDV, SLI or Expert."""
    for name in ("FDV", "FD", "SLI", "Expert"):
        if method.startswith(name):
            return name
    return "Base"


def _text(img, text, org, scale=0.45, color=_BLACK, thickness=1) -> None:
    cv2.putText(img, text, org, _FONT, scale, color, thickness, cv2.LINE_AA)


def _panel(scenario: str, points: list[tuple[str, float, float]], beep_max: float) -> np.ndarray:
    img = np.full((_H, _W, 3), _WHITE, np.uint8)
    x0, x1, y1 = _LEFT, _W - _RIGHT, _H - _BOTTOM
    y_low = max(0.0, np.floor(min(s for _, _, s in points) * 10) / 10 - 0.1)

    def px(beep: float, success: float) -> tuple[int, int]:
        u = x0 + beep / beep_max * (x1 - x0)
        v = y1 - (success - y_low) / (1.0 - y_low) * (y1 - _TOP)
        return round(u), round(v)

    for k in range(11):  # grid and tick labels
        beep = beep_max * k / 10
        u, _ = px(beep, y_low)
        cv2.line(img, (u, _TOP), (u, y1), _GRID, 1)
        if k % 2 == 0:
            _text(img, f"{beep:.2f}", (u - 14, y1 + 18), 0.4)
        success = y_low + (1.0 - y_low) * k / 10
        _, v = px(0.0, success)
        cv2.line(img, (x0, v), (x1, v), _GRID, 1)
        if k % 2 == 0:
            _text(img, f"{success:.2f}", (x0 - 44, v + 4), 0.4)
    cv2.rectangle(img, (x0, _TOP), (x1, y1), _BLACK, 1)
    _text(img, f"{scenario}: success against beep rate", (x0, 24), 0.55, thickness=1)
    _text(img, "beep rate (beeping steps / all steps)", (x0 + 90, _H - 18), 0.45)
    label = np.full((20, 120, 3), _WHITE, np.uint8)
    _text(label, "success rate", (2, 15), 0.45)
    img[_TOP + 60 : _TOP + 180, 4:24] = cv2.rotate(label, cv2.ROTATE_90_COUNTERCLOCKWISE)

    for name in ("FD", "FDV"):  # sweeps as lines, in the order of their parameter
        sweep = [px(b, s) for m, b, s in points if family(m) == name]
        if len(sweep) > 1:
            cv2.polylines(img, [np.array(sweep, np.int32)], False, _STYLE[name][0], 1, cv2.LINE_AA)
    for method, beep, success in points:
        colour, marker = _STYLE[family(method)]
        u, v = px(beep, success)
        cv2.drawMarker(img, (u, v), colour, marker, 12, 2, cv2.LINE_AA)
        _text(img, method, (u + 7, v - 6), 0.33, colour)

    families = [f for f in _STYLE if any(family(m) == f for m, _, _ in points)]
    lx, ly = x1 - 110, y1 - 18 * len(families) - 8
    cv2.rectangle(img, (lx - 8, ly - 14), (x1 - 6, y1 - 6), _BLACK, 1)
    for k, name in enumerate(families):
        colour, marker = _STYLE[name]
        cv2.drawMarker(img, (lx, ly + 18 * k), colour, marker, 10, 2, cv2.LINE_AA)
        _text(img, name, (lx + 12, ly + 18 * k + 5), 0.42)
    return img


def write_frontier(rows: list[dict], path: str | os.PathLike) -> None:
    """`rows`: {"scenario", "method", "aggregate"} per evaluated method; writes one PNG with a
    panel per scenario (Base is drawn at beep rate 0)."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    if not scenarios:
        raise ValueError("no evaluated methods to draw")
    highest = max(r["aggregate"]["beep"] for r in rows) * 1.1
    beep_max = next((m for m in _BEEP_AXES if m >= highest), 1.0)
    panels = []
    for scenario in scenarios:
        points = [
            (r["method"], r["aggregate"]["beep"], r["aggregate"]["success"])
            for r in rows
            if r["scenario"] == scenario
        ]
        panels.append(_panel(scenario, points, beep_max))
    ok, data = cv2.imencode(".png", np.hstack(panels))
    if not ok:
        raise ValueError(f"could not encode a PNG for {path}")
    write_atomic(Path(path), data.tobytes())
