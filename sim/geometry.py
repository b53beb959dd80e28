"""Static obstacles: circles, oriented boxes and thin walls, as numpy arrays.

One immutable `Obstacles` value answers the three questions the simulator asks: how far a point
is from the nearest surface (collisions, the expert planner, spawning), which segments and circles
a laser beam can hit, and which polygons the ORCA pedestrians must avoid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Circles become regular polygons for ORCA; circumscribed so pedestrians never clip the circle.
_CIRCLE_POLYGON_SIDES = 12


@dataclass(frozen=True, eq=False)
class Obstacles:
    circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # [C, 3] cx, cy, r
    boxes: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 5))
    )  # [B, 5] cx, cy, hx, hy, yaw
    walls: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # [W, 4] x0, y0, x1, y1

    def __post_init__(self) -> None:
        for name, width in (("circles", 3), ("boxes", 5), ("walls", 4)):
            array = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1, width)
            if not np.all(np.isfinite(array)):
                raise ValueError(f"obstacle {name} must be finite")
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if np.any(self.circles[:, 2] <= 0) or np.any(self.boxes[:, 2:4] <= 0):
            raise ValueError("obstacle circles and boxes must have positive size")
        cos, sin = np.cos(self.boxes[:, 4]), np.sin(self.boxes[:, 4])
        object.__setattr__(self, "_box_rot", np.stack([cos, sin], axis=1))
        # Box corners counter-clockwise: (+,+) (-,+) (-,-) (+,-) in the box frame.
        signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
        local = signs[None, :, :] * self.boxes[:, None, 2:4]
        corners = np.empty_like(local)
        corners[..., 0] = cos[:, None] * local[..., 0] - sin[:, None] * local[..., 1]
        corners[..., 1] = sin[:, None] * local[..., 0] + cos[:, None] * local[..., 1]
        corners += self.boxes[:, None, 0:2]
        object.__setattr__(self, "box_corners", corners)
        box_edges = np.concatenate([corners, np.roll(corners, -1, axis=1)], axis=2).reshape(-1, 4)
        segments = np.concatenate([box_edges, self.walls], axis=0)
        segments.setflags(write=False)
        object.__setattr__(self, "segments", segments)

    @property
    def count(self) -> int:
        return len(self.circles) + len(self.boxes) + len(self.walls)

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance from each point [..., 2] to the nearest obstacle surface (negative
        inside a circle or a box); +inf when there are no obstacles."""
        points = np.asarray(points, dtype=np.float64)
        shape = points.shape[:-1]
        # Obstacles along the first axis: reducing over it is an elementwise minimum.
        px, py = points[..., 0].reshape(1, -1), points[..., 1].reshape(1, -1)
        best = np.full(px.shape[1], np.inf)
        if len(self.circles):
            c = self.circles
            d = norm(px - c[:, 0, None], py - c[:, 1, None]) - c[:, 2, None]
            best = np.minimum(best, d.min(axis=0))
        if len(self.boxes):
            b, rot = self.boxes, self._box_rot
            dx, dy = px - b[:, 0, None], py - b[:, 1, None]
            cos, sin = rot[:, 0, None], rot[:, 1, None]
            qx = np.abs(cos * dx + sin * dy) - b[:, 2, None]
            qy = np.abs(cos * dy - sin * dx) - b[:, 3, None]
            outside = norm(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
            inside = np.minimum(np.maximum(qx, qy), 0.0)
            best = np.minimum(best, (outside + inside).min(axis=0))
        if len(self.walls):
            best = np.minimum(best, _segment_distance(px, py, self.walls).min(axis=0))
        return best.reshape(shape)

    def contact_directions(self, point: np.ndarray, radius: float) -> np.ndarray:
        """Unit vectors [k, 2] from `point` towards every obstacle surface closer than `radius`
        (towards the obstacle's centre when the point is inside it)."""
        p = np.asarray(point, dtype=np.float64)
        closest = []
        for cx, cy, r in self.circles:
            if norm(p[0] - cx, p[1] - cy) - r < radius:
                closest.append((cx, cy))
        for (cx, cy, hx, hy, _), (cos, sin) in zip(self.boxes, self._box_rot, strict=True):
            dx, dy = p[0] - cx, p[1] - cy
            lx, ly = cos * dx + sin * dy, -sin * dx + cos * dy
            qx, qy = np.clip(lx, -hx, hx), np.clip(ly, -hy, hy)
            inside = qx == lx and qy == ly
            if inside or norm(lx - qx, ly - qy) < radius:
                target = (
                    (cx, cy) if inside else (cx + cos * qx - sin * qy, cy + sin * qx + cos * qy)
                )
                closest.append(target)
        for x0, y0, x1, y1 in self.walls:
            ex, ey = x1 - x0, y1 - y0
            s = np.clip(((p[0] - x0) * ex + (p[1] - y0) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
            qx, qy = x0 + s * ex, y0 + s * ey
            if norm(p[0] - qx, p[1] - qy) < radius:
                closest.append((qx, qy))
        if not closest:
            return np.zeros((0, 2))
        d = np.asarray(closest) - p
        return d / np.maximum(norm(d[:, 0], d[:, 1]), 1e-12)[:, None]

    def polygons(self) -> list[np.ndarray]:
        """Obstacles as RVO2 polygons (vertices counter-clockwise; a wall is a 2-vertex polygon)."""
        out = [corners for corners in self.box_corners]
        k = np.arange(_CIRCLE_POLYGON_SIDES) * (2 * np.pi / _CIRCLE_POLYGON_SIDES)
        scale = 1.0 / np.cos(np.pi / _CIRCLE_POLYGON_SIDES)
        for cx, cy, r in self.circles:
            out.append(np.stack([cx + r * scale * np.cos(k), cy + r * scale * np.sin(k)], axis=1))
        out.extend(wall.reshape(2, 2) for wall in self.walls)
        return out


def norm(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Euclidean length of (dx, dy), elementwise; much faster than np.hypot, whose overflow
    care the simulator's metre-scale values do not need."""
    return np.sqrt(dx * dx + dy * dy)


def _segment_distance(px: np.ndarray, py: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance [S, P] from points (px, py) [1, P] to segments [S, 4]."""
    ex, ey = (seg[:, 2] - seg[:, 0])[:, None], (seg[:, 3] - seg[:, 1])[:, None]
    wx, wy = px - seg[:, 0, None], py - seg[:, 1, None]
    s = np.clip((wx * ex + wy * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0.0, 1.0)
    return norm(wx - s * ex, wy - s * ey)


def arena_walls(half: float) -> np.ndarray:
    """Four walls [4, 4] closing the square [-half, half]²."""
    c = [(-half, -half), (half, -half), (half, half), (-half, half)]
    return np.array([(*c[i], *c[(i + 1) % 4]) for i in range(4)], dtype=np.float64)
