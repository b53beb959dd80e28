"""Cost-to-go around static obstacles: the shortest-path distance to the goal on a grid.

Gives the expert planner a sense of direction that a short rollout lacks (a box straight between
the robot and its goal is a dead end for "get closer"). Cells closer to an obstacle than the
inflation radius are blocked; distances grow by 1 or √2 cells per 8-connected move, relaxed with
whole-array minimum updates until nothing changes. Blocked cells sit on a plateau above all
reachable costs.
"""

from __future__ import annotations

import numpy as np

from sli.sim.geometry import Obstacles

GRID_RESOLUTION = 0.1  # m per cell

_SQRT2 = float(np.sqrt(2.0))
# (row shift, column shift, step length in cells) of the 8 moves.
_MOVES = [(dr, dc, _SQRT2 if dr and dc else 1.0) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
_MOVES = [m for m in _MOVES if m[:2] != (0, 0)]
_PLATEAU = 1.0  # m above the largest reachable cost, for blocked cells


class CostToGo:
    def __init__(
        self,
        obstacles: Obstacles,
        goal: np.ndarray,
        inflate: float,
        points: np.ndarray,
        resolution: float = GRID_RESOLUTION,
        margin: float = 2.0,
    ):
        """Grid over `points` [k, 2] (and the obstacles) plus `margin`, goal at `goal`."""
        corners = [np.asarray(points, dtype=np.float64).reshape(-1, 2), goal[None, :2]]
        corners += [obstacles.circles[:, :2], obstacles.box_corners.reshape(-1, 2)]
        corners.append(obstacles.walls.reshape(-1, 2))
        allp = np.concatenate(corners)
        self.goal = np.asarray(goal[:2], dtype=np.float64)
        self.res = resolution
        # The goal sits exactly on a grid node, so its cost is exactly 0.
        self.origin = self.goal - resolution * np.ceil(
            (self.goal - allp.min(axis=0) + margin) / resolution
        )
        shape = np.ceil((allp.max(axis=0) + margin - self.origin) / resolution).astype(int) + 1
        ys = self.origin[1] + resolution * np.arange(shape[1])
        xs = self.origin[0] + resolution * np.arange(shape[0])
        grid = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)  # [rows=y, cols=x, 2]
        blocked = obstacles.clearance(grid) < inflate
        self.values = self._relax(blocked, self._cell(self.goal))
        # Each node's value with those of its neighbours at +x, +y and +x+y, by the node's flat
        # index: a bilinear lookup takes one row instead of four scattered values.
        v = self.values
        right, up = np.roll(v, -1, axis=1), np.roll(v, -1, axis=0)
        self._corners = np.stack([v, right, up, np.roll(up, -1, axis=1)], axis=-1).reshape(-1, 4)

    def _cell(self, xy: np.ndarray) -> tuple[int, int]:
        col, row = np.round((xy - self.origin) / self.res).astype(int)
        return int(row), int(col)

    def _relax(self, blocked: np.ndarray, goal_cell: tuple[int, int]) -> np.ndarray:
        rows, cols = blocked.shape
        dist = np.full((rows + 2, cols + 2), np.inf)  # padded: moves off the grid see inf
        inner = dist[1:-1, 1:-1]
        r, c = goal_cell
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError("the goal lies outside the cost-to-go grid")
        inner[r, c] = 0.0
        free = ~blocked
        free[r, c] = True
        while True:  # shortest paths through the free cells
            best = inner.copy()
            for dr, dc, step in _MOVES:
                neighbour = dist[1 + dr : rows + 1 + dr, 1 + dc : cols + 1 + dc]
                np.minimum(best, neighbour + step, out=best)
            best[~free] = np.inf
            if np.array_equal(best, inner):
                break
            inner[:] = best
        # Blocked and unreachable cells get a plateau above every reachable cost: interpolation
        # next to an obstacle stays finite and pushes away from it, never through it.
        finite = np.isfinite(inner)
        inner[~finite] = inner[finite].max() + _PLATEAU / self.res
        return inner * self.res

    def value(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Path distance (m) from each point (x, y) (arrays of one shape) to the goal: bilinear
        on the grid, plus the straight distance to the grid for points beyond it."""
        fx0, fy0 = (x - self.origin[0]) / self.res, (y - self.origin[1]) / self.res
        rows, cols = self.values.shape
        fx = np.clip(fx0, 0.0, cols - 1.0)
        fy = np.clip(fy0, 0.0, rows - 1.0)
        c0 = np.minimum(fx.astype(int), cols - 2)
        r0 = np.minimum(fy.astype(int), rows - 2)
        tx, ty = fx - c0, fy - r0
        corners = self._corners.take(r0 * cols + c0, axis=0)  # [..., 4]
        sx = 1 - tx
        top = corners[..., 0] * sx + corners[..., 1] * tx
        bottom = corners[..., 2] * sx + corners[..., 3] * tx
        ex, ey = fx0 - fx, fy0 - fy
        value = top * (1 - ty) + bottom * ty
        if ex.any() or ey.any():  # some points lie beyond the grid
            value += np.sqrt(ex**2 + ey**2) * self.res
        return value
