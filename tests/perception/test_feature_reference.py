"""The vectorised segmentation and features against a plain computation from their definitions,
one cluster at a time, on real scans (tests/data/real/laser): a faster implementation that
drifted from what the bundled trees were trained on fails here."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sli.perception.features import (
    FEATURE_NAMES,
    LEG_WIDTH_M,
    MAX_GAP_M,
    MAX_NEIGHBOUR_M,
    MAX_RADIUS_M,
    cluster_features,
)
from sli.perception.segmentation import DEFAULT_JUMP_M, DEFAULT_MAX_RANGE_M, Segmenter
from sli.perception.track_cli import read_scans

RECORDINGS = [
    ("legs/extract.bag", "/training_scan"),  # 768 beams, people
    ("legs/extract.bag", "/right_scan"),  # rooms without people
    ("olin-urg04lx-lidar.bag", None),  # 512 beams
    ("intel-corrected.log.gz", None),  # 180 beams of a SICK
]


def reference_segments(ranges: np.ndarray, angles: np.ndarray) -> list[dict]:
    """Clusters of at least 3 points, each with its points and the points beside it."""
    ranges, angles = np.asarray(ranges, np.float64), np.asarray(angles, np.float64)
    ok = np.isfinite(ranges) & np.isfinite(angles) & (ranges > 0) & (ranges <= DEFAULT_MAX_RANGE_M)
    r, a = ranges[ok], angles[ok]
    points = [
        (ri * math.cos(ai), ri * math.sin(ai))
        for ri, ai in zip(r.tolist(), a.tolist(), strict=True)
    ]
    runs, run = [], [0]
    for i in range(1, len(points)):
        if math.dist(points[i], points[i - 1]) > DEFAULT_JUMP_M:
            runs.append(run)
            run = []
        run.append(i)
    runs.append(run)
    out = []
    for run in runs:
        if len(run) < 3:
            continue
        before, after = run[0] - 1, run[-1] + 1
        has_before, has_after = before >= 0, after < len(points)
        out.append(
            {
                "p": np.array([points[i] for i in run]),
                "gap_before": math.dist(points[before], points[run[0]]) if has_before else np.inf,
                "gap_after": math.dist(points[after], points[run[-1]]) if has_after else np.inf,
                "rise_before": r[before] - r[run[0]] if has_before else np.inf,
                "rise_after": r[after] - r[run[-1]] if has_after else np.inf,
            }
        )
    return out


def reference_shape(p: np.ndarray) -> dict[str, float]:
    """The shape features of one cluster's points [n, 2]."""
    n = len(p)
    centroid = p.mean(axis=0)
    q = p - centroid
    minor2, major2 = np.linalg.eigvalsh(q.T @ q / n)
    chord = p[-1] - p[0]
    width = math.hypot(*chord)
    # Kåsa fit, |q|^2 = 2 q.c + r^2 - |c|^2 in least squares, by its normal equations (what the
    # trees were trained on; lstsq is better conditioned, so it differs on short arcs).
    squared = (q * q).sum(axis=1)
    scatter = q.T @ q
    radius = np.inf
    if np.linalg.det(scatter) != 0.0:
        cx, cy = np.linalg.solve(scatter, 0.5 * q.T @ squared)
        radius = math.sqrt(cx * cx + cy * cy + squared.mean())
    if not radius <= MAX_RADIUS_M:  # a flat cluster: the capped radius, the spread across it
        radius, residual = MAX_RADIUS_M, math.sqrt(max(minor2, 0.0))
    else:
        residual = math.sqrt(np.mean((np.hypot(*(q - (cx, cy)).T) - radius) ** 2))
    normal = np.array([-chord[1], chord[0]])
    to_sensor = normal if normal @ -p[0] >= 0.0 else -normal
    inscribed = []  # the angle first-point-last at each inner point
    for (ax, ay), (bx, by) in zip(p[0] - p[1:-1], p[-1] - p[1:-1], strict=True):
        inscribed.append(abs(math.atan2(ax * by - ay * bx, ax * bx + ay * by)))
    return {
        "range": math.hypot(*centroid),
        "width": width,
        "spread_major": math.sqrt(major2),
        "spread_minor": math.sqrt(max(minor2, 0.0)),
        "circle_radius": radius,
        "circle_residual": residual,
        "bulge": float(np.mean((p - p[0]) @ to_sensor)) / max(width, 1e-9),
        "inscribed_mean": float(np.mean(inscribed)) if inscribed else 0.0,
        "inscribed_std": float(np.std(inscribed)) if inscribed else 0.0,
        "path_ratio": float(np.hypot(*np.diff(p, axis=0).T).sum()) / max(width, 1e-3),
        "points": n,
    }


def reference_features(ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    spacing = abs(float(np.mean(np.diff(np.asarray(angles, np.float64)))))
    rows = []
    for seg in reference_segments(ranges, angles):
        f = reference_shape(seg["p"])
        for side in ("before", "after"):
            f[f"gap_{side}"] = min(seg[f"gap_{side}"], MAX_GAP_M)
            f[f"rise_{side}"] = float(np.clip(seg[f"rise_{side}"], -MAX_GAP_M, MAX_GAP_M))
        f["expected_beams"] = f["width"] / (max(f["range"], 1e-3) * spacing)
        f["centroid"] = seg["p"].mean(axis=0)
        rows.append(f)
    for f in rows:
        others = sorted(
            (math.dist(f["centroid"], g["centroid"]), g["width"])
            for g in rows
            if g is not f and LEG_WIDTH_M[0] <= g["width"] <= LEG_WIDTH_M[1]
        )
        near = [(d, w) for d, w in others if d < MAX_NEIGHBOUR_M]
        f["neighbour_distance"] = near[0][0] if near else MAX_NEIGHBOUR_M
        f["neighbour2_distance"] = near[1][0] if len(near) > 1 else MAX_NEIGHBOUR_M
        f["neighbour_width"] = near[0][1] if near else 0.0
    return np.array([[f[name] for name in FEATURE_NAMES] for f in rows]).reshape(-1, 19)


@pytest.mark.parametrize("name,topic", RECORDINGS, ids=[f"{n}{t or ''}" for n, t in RECORDINGS])
def test_the_features_are_their_definitions_on_real_scans(real_data: Path, name, topic):
    scans = [(r, a) for _, r, a, _ in read_scans(real_data / "laser" / name, topic)][:120]
    segmenter = Segmenter()
    fast, ref = [], []
    for ranges, angles in scans:
        clusters = segmenter(ranges, angles)
        assert clusters.dropped == 0  # the reference has no cap
        fast.append(cluster_features(clusters, angles))
        ref.append(reference_features(ranges, angles))
        assert len(fast[-1]) == len(ref[-1])
    fast, ref = np.concatenate(fast), np.concatenate(ref)
    assert len(fast) > 100
    # The reference sums in float64 in another order: after rounding to float32 the two agree
    # but where a difference cancels (the residual and the inscribed spread near 0: 6e-8 at
    # most) and in expected_beams, which divides by the float32 range as the trees were trained.
    for j, feature in enumerate(FEATURE_NAMES):
        np.testing.assert_allclose(fast[:, j], ref[:, j], rtol=1e-6, atol=2e-7, err_msg=feature)
    # The scans hold what the features tell apart: arcs, flat clusters and leg-sized neighbours.
    radius = fast[:, FEATURE_NAMES.index("circle_radius")]
    assert (radius < MAX_RADIUS_M).any() and (radius == MAX_RADIUS_M).any()
    assert (fast[:, FEATURE_NAMES.index("neighbour_distance")] < MAX_NEIGHBOUR_M).any()
