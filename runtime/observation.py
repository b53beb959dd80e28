"""Observation spec v1: laser scan, pedestrian tracks and goal -> the three ONNX model inputs.

This is the only implementation of the spec: training renders its observations with it too, so
a policy sees the same pixels in the simulator and on the robot. See docs/observation.md for the
exact rules (cell geometry, what a NaN or a no-return beam means, overlapping pedestrians).

Speed comes from doing the geometry once. Per-cell polar coordinates depend only on the spec,
and the beam that owns each cell depends only on the scan's angles (cached, keyed on the angle
values), so one tick is a gather of per-beam free distances, a compare, and a scatter of the hit
cells.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sli.drivers.base import Odometry, Scan, Tracks
from sli.spec import INPUT_NAMES, SPEC_V1, ObsSpec, wrap_angle

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class Observation:
    """The model inputs, float32 and C-contiguous, shaped as spec v1 says.

    The arrays belong to the ObservationBuilder that made them and are overwritten by its next
    `build()`; call `copy()` to keep one.
    """

    sensor_map: np.ndarray  # [1, 1, S, S]
    ped_map: np.ndarray  # [1, 3, S, S]
    goal: np.ndarray  # [1, 5]

    def feed(self) -> dict[str, np.ndarray]:
        """Input name -> array, in the order of spec.INPUT_NAMES."""
        return dict(zip(INPUT_NAMES, (self.sensor_map, self.ped_map, self.goal), strict=True))

    def copy(self) -> Observation:
        return Observation(self.sensor_map.copy(), self.ped_map.copy(), self.goal.copy())


@dataclass(frozen=True)
class _BeamLookup:
    """Per-scan-geometry constants: which beams cross each cell, and the beams' unit vectors.

    The beams sorted by angle (with copies across ±π, for sectors that straddle the seam behind
    the robot) are the columns of a sparse table of running maxima; the beams that cross a cell
    are one contiguous run of columns, so the largest free distance among them is the larger of
    two table entries, `queries[0]` and `queries[1]` (flat indices; both point at a −inf
    sentinel for a cell that no beam crosses, or that the footprint covers).
    """

    key: bytes  # the float32 angle array this lookup was made for, as bytes (cache key)
    size: int  # beams
    sorted_beams: np.ndarray  # intp [m]: beam index of each table column
    queries: np.ndarray  # intp [2, S*S]
    table: np.ndarray  # float32 [levels, m + 1], refilled every tick; last column −inf
    # (lower, upper, out) views of the table that build each level ≥ 1 from the one below
    merges: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]
    # Robot-frame beam directions (cos, sin), float64 [2, n]: hits are placed in float64, so
    # that a hit on a cell boundary lands where a float64 reference puts it.
    directions: np.ndarray
    hit_points: np.ndarray  # float64 [2, n]: each tick's hit (row, col), refilled in place


class ObservationBuilder:
    """Builds spec-v1 observations into preallocated arrays.

    `angles` (the scan's beam angles, rad, laser frame) may be given up front so that the first
    `build()` does not pay for the beam lookup; a scan with other angles rebuilds it.
    `laser_pose` is where the laser sits on the base, (x, y, yaw) in the robot frame: beams are
    traced from there, so that a scan needs no resampling (the identity: the robot centre).
    """

    def __init__(
        self,
        spec: ObsSpec = SPEC_V1,
        angles: np.ndarray | None = None,
        laser_pose: Pose = (0.0, 0.0, 0.0),
    ) -> None:
        self.spec = spec
        self.laser_pose = laser_pose
        size, res, half = spec.map_size, spec.resolution, spec.half_extent
        # Cell centres in the robot frame: row 0 is +half (ahead), column 0 is +half (left).
        centres = half - (np.arange(size) + 0.5) * res
        robot_x = np.repeat(centres, size)
        robot_y = np.tile(centres, size)
        # The same in the laser frame, where beams start and their angles count.
        lx, ly, lyaw = laser_pose
        c, s = math.cos(lyaw), math.sin(lyaw)
        cell_x = c * (robot_x - lx) + s * (robot_y - ly)
        cell_y = -s * (robot_x - lx) + c * (robot_y - ly)
        self._cell_rho = np.hypot(cell_x, cell_y).astype(np.float32)
        # The angular sector each cell covers, from its corners (relative to its centre's
        # bearing, so that sectors behind the laser may run past ±π).
        phi = np.arctan2(cell_y, cell_x)
        corners = [
            np.arctan2(cell_y + (c * dx + s * dy), cell_x + (-s * dx + c * dy)) - phi
            for dx in (-res / 2, res / 2)
            for dy in (-res / 2, res / 2)
        ]
        corners = (np.stack(corners) + math.pi) % (2.0 * math.pi) - math.pi
        # Widened by a hair, so that a beam running exactly along a cell edge (0°, ±90°, 45°:
        # common angles) counts for the cells on both sides despite rounding.
        self._sector_lo = phi + corners.min(axis=0) - 1e-9
        self._sector_hi = phi + corners.max(axis=0) + 1e-9
        self._footprint = np.flatnonzero(np.hypot(robot_x, robot_y) <= spec.robot_radius)
        self._laser_xy = np.array([[lx], [ly]])
        # Hits are located by (row, col), each clamped to [−1, S]: as the key row·(S + 2) + col
        # (negative keys count from the end) they are distinct on a table of (S + 2)² entries,
        # which sends a cell on the map to its index and the rest to a spare cell after the map.
        spare = size * size
        edge = np.arange(-1, size + 1)
        hit_rows, hit_cols = np.meshgrid(edge, edge, indexing="ij")
        on_map = (hit_rows >= 0) & (hit_rows < size) & (hit_cols >= 0) & (hit_cols < size)
        self._hit_cell = np.empty((size + 2) ** 2, np.intp)
        self._hit_cell[hit_rows * (size + 2) + hit_cols] = np.where(
            on_map, hit_rows * size + hit_cols, spare
        )
        self._hit_key_weights = np.array([size + 2.0, 1.0])
        # Pedestrian disks are drawn on a padded copy of the grid, so that a disk crossing the
        # map edge needs no bounds checks: the window of cells around a pedestrian's own cell
        # that can hold disk cells, and positions clamped to just beyond the reach of the map.
        reach = math.ceil(spec.pedestrian_radius / res) + 1
        self._pad = 2 * reach + 2
        self._clamp = (-(reach + 1.0), size + reach + 1.0)
        self._disk_d2 = (spec.pedestrian_radius / res) ** 2
        padded = size + 2 * self._pad
        offsets = np.arange(-reach, reach + 1)
        window = np.stack(np.meshgrid(offsets, offsets, indexing="ij"), axis=0).reshape(2, -1)
        self._window = window.astype(np.float64)[None, :, :]  # [1, 2 (row, col), K]
        # (row, col) -> flat index on the padded canvas: strides for own cells, and the window
        # offsets counted from the canvas origin
        self._padded_strides = np.array([padded, 1.0])
        self._window_flat = (window[0] * padded + window[1])[None, :] + self._pad * (padded + 1)
        self._owner_grid = np.empty((0, window.shape[1]), np.intp)
        self._to_robot = np.empty((2, 2))
        self._to_cells = np.empty((2, 2))
        self._cells_per_metre = -1.0 / res  # the sign: rows and columns count down x and y
        self._cell_shift = np.empty(2)
        # channel 0 (disks) as flags, so that overlaps show in a cheap count; channels 1-2 the
        # velocities
        interior = np.s_[self._pad : -self._pad, self._pad : -self._pad]
        self._disk_cells = np.zeros(padded * padded, bool)
        self._disk_interior = self._disk_cells.reshape(padded, padded)[interior]
        self._ped_padded = np.zeros((2, padded, padded), np.float32)
        self._ped_padded_flat = self._ped_padded.reshape(2, -1)
        self._ped_interior = self._ped_padded[(slice(None), *interior)]

        # the sensor map's cells, then the spare cell that hits off the map land on
        self._sensor_cells = np.empty(spare + 1, np.float32)
        self._sensor_flat = self._sensor_cells[:spare]
        self.sensor_map = self._sensor_flat.reshape(spec.sensor_shape)
        self.ped_map = np.empty(spec.ped_shape, np.float32)
        self.goal = np.empty(spec.goal_shape, np.float32)
        self.observation = Observation(self.sensor_map, self.ped_map, self.goal)
        self._cell_free = np.empty((2, spare), np.float32)
        self._unknown_cells = np.empty(spare, bool)

        self._lookup: _BeamLookup | None = None
        if angles is not None:
            self._beam_lookup(np.asarray(angles, np.float32))

    # -- public API ---------------------------------------------------------------------------

    def build(
        self,
        scan_ranges: np.ndarray | None,
        scan_angles: np.ndarray | None,
        pose: Pose,
        ped_positions: np.ndarray | None,
        ped_velocities: np.ndarray | None,
        goal: Sequence[float | None] | None,
        v: float,
        omega: float,
        *,
        range_min: float = 0.0,
        range_max: float = math.inf,
    ) -> Observation:
        """Render one observation.

        scan_ranges/scan_angles: the laser in its own frame, placed on the robot by
        `laser_pose` (None: no scan, all unknown).
        pose: robot (x, y, yaw) in the odometry frame. ped_positions/ped_velocities: [n, 2] in
        the odometry frame (None or n = 0: empty pedestrian map). goal: (x, y) or (x, y, yaw) in
        the odometry frame, yaw None or NaN when not given (None: no goal, zero goal vector).
        v, omega: the robot's current velocity. Beams below `range_min` are invalid; beams at or
        beyond `range_max` (or +inf) are no-returns.
        """
        self._render_sensor_map(scan_ranges, scan_angles, range_min, range_max)
        self._render_ped_map(pose, ped_positions, ped_velocities)
        self._render_goal(pose, goal, v, omega)
        return self.observation

    def build_from(
        self,
        scan: Scan | None,
        odometry: Odometry | None,
        tracks: Tracks | None,
        goal: Sequence[float | None] | None,
    ) -> Observation:
        """`build()` from the robot interface's readings. Without odometry the robot is placed
        at the odometry origin at rest (the safety supervisor stops it on missing odometry)."""
        if odometry is None:
            pose, v, omega = (0.0, 0.0, 0.0), 0.0, 0.0
        else:
            pose, v, omega = (odometry.x, odometry.y, odometry.yaw), odometry.v, odometry.omega
        positions = None if tracks is None else tracks.positions
        velocities = None if tracks is None else tracks.velocities
        ranges, angles, range_min, range_max = (
            (None, None, 0.0, math.inf)
            if scan is None
            else (scan.ranges, scan.angles, scan.range_min, scan.range_max)
        )
        return self.build(
            ranges,
            angles,
            pose,
            positions,
            velocities,
            goal,
            v,
            omega,
            range_min=range_min,
            range_max=range_max,
        )

    # -- sensor map ---------------------------------------------------------------------------

    def _beam_lookup(self, angles: np.ndarray) -> _BeamLookup:
        """The cached lookup for `angles`, rebuilt when the angle values change (compared as
        bytes: cheaper than an element-wise compare, and an array changed in place since the
        last call still misses)."""
        key = angles.tobytes()
        lookup = self._lookup
        if lookup is not None and lookup.key == key:
            return lookup
        n = len(angles)
        wrapped = (angles.astype(np.float64) + math.pi) % (2.0 * math.pi) - math.pi
        order = np.argsort(wrapped, kind="stable")
        # Columns: the beams by angle, plus their copies one turn away that sectors reach.
        lo, hi = self._sector_lo, self._sector_hi
        column_angle = np.concatenate(
            (wrapped[order] - 2 * math.pi, wrapped[order], wrapped[order] + 2 * math.pi)
        )
        column_beam = np.concatenate((order, order, order))
        keep = (column_angle >= lo.min()) & (column_angle <= hi.max())
        column_angle, column_beam = column_angle[keep], column_beam[keep]
        m = len(column_angle)
        # The run of columns [first, last] whose beams lie inside each cell's sector.
        first = np.searchsorted(column_angle, lo, side="left")
        last = np.searchsorted(column_angle, hi, side="right") - 1
        count = last - first + 1
        crossed = count > 0
        # Footprint cells are overwritten whatever their beams saw; their wide sectors (a
        # corner at the laser) would need the most table levels.
        crossed[self._footprint] = False
        level = np.zeros_like(count)
        level[crossed] = np.floor(np.log2(count[crossed])).astype(count.dtype)
        levels = int(level.max()) + 1
        width = m + 1  # one −inf sentinel column
        queries = np.stack(
            (
                np.where(crossed, level * width + first, m),
                np.where(crossed, level * width + last - (1 << level) + 1, m),
            )
        )
        table = np.full((levels, width), -np.inf, np.float32)
        # Level j, column i is the larger of level j − 1's columns i and i + 2^(j−1).
        steps = [(1 << (j - 1), m - (1 << j) + 1) for j in range(1, levels)]
        merges = tuple(
            (table[j - 1, :count], table[j - 1, step : step + count], table[j, :count])
            for j, (step, count) in enumerate(steps, start=1)
        )
        robot_angles = angles.astype(np.float64) + self.laser_pose[2]
        lookup = _BeamLookup(
            key=key,
            size=n,
            sorted_beams=column_beam,
            queries=queries.astype(np.intp),
            table=table,
            merges=merges,
            directions=np.stack((np.cos(robot_angles), np.sin(robot_angles))),
            hit_points=np.empty((2, n)),
        )
        self._lookup = lookup
        return lookup

    def _render_sensor_map(
        self,
        ranges: np.ndarray | None,
        angles: np.ndarray | None,
        range_min: float,
        range_max: float,
    ) -> None:
        spec, flat = self.spec, self._sensor_flat
        if ranges is None or angles is None or len(ranges) == 0:
            flat.fill(spec.unknown)
            flat[self._footprint] = spec.footprint
            return
        ranges = np.asarray(ranges, np.float32)
        lookup = self._beam_lookup(np.asarray(angles, np.float32))
        if len(ranges) != lookup.size:
            raise ValueError(f"scan has {len(ranges)} ranges but {lookup.size} angles")
        # NaN compares False: neither a hit nor a no-return; its NaN below stays off the map.
        with np.errstate(invalid="ignore"):
            hit = (ranges >= range_min) & (ranges < range_max)
            no_return = ranges >= range_max
            # Per beam, the distance up to which it saw free space: the hit, range_max for a
            # no-return, nothing (−inf) for an invalid beam.
            free_dist = np.where(hit, ranges, -np.inf)
            np.copyto(free_dist, range_max, where=no_return)
            # Sparse table: level j, column i holds the largest free distance of columns
            # i .. i + 2^j − 1.
            table = lookup.table
            np.take(free_dist, lookup.sorted_beams, out=table[0, : len(lookup.sorted_beams)])
            for lower, upper, out in lookup.merges:
                np.maximum(lower, upper, out=out)
            cell_free = self._cell_free
            np.take(table.reshape(-1), lookup.queries, out=cell_free)
            np.maximum(cell_free[0], cell_free[1], out=cell_free[0])

            # free where the cell centre is nearer than the free distance of some beam crossing
            # the cell, unknown elsewhere
            np.greater_equal(self._cell_rho, cell_free[0], out=self._unknown_cells)
            flat.fill(spec.free)
            flat[self._unknown_cells] = spec.unknown

            # occupied: every hit's own cell, whichever beam owns that cell, computed for every
            # beam (NaN where none hit) in the float64 steps of the per-hit formula
            points = lookup.hit_points
            np.multiply(lookup.directions, np.where(hit, ranges, np.nan), out=points)
            points += self._laser_xy
            np.subtract(spec.half_extent, points, out=points)
            np.divide(points, spec.resolution, out=points)
            np.floor(points, out=points)
            # (row, col) clamped to one beyond the map (NaN too) -> a key on a grid with one
            # spare row and column -> the sensor map cell, or a spare cell behind the map.
            np.fmax(np.fmin(points, spec.map_size, out=points), -1.0, out=points)
        keys = (self._hit_key_weights @ points).astype(np.intp)
        self._sensor_cells[self._hit_cell[keys]] = spec.occupied
        flat[self._footprint] = spec.footprint

    # -- pedestrian map -----------------------------------------------------------------------

    def _render_ped_map(
        self, pose: Pose, positions: np.ndarray | None, velocities: np.ndarray | None
    ) -> None:
        if positions is None or len(positions) == 0:
            self.ped_map.fill(0.0)
            return
        positions = np.asarray(positions, np.float64).reshape(-1, 2)
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        # row vectors @ to_robot = rotation by −yaw; filled in place, cheaper than a new array
        to_robot, to_cells, k = self._to_robot, self._to_cells, self._cells_per_metre
        to_robot[0, 0], to_robot[0, 1], to_robot[1, 0], to_robot[1, 1] = c, -s, s, c
        to_cells[0, 0], to_cells[0, 1], to_cells[1, 0], to_cells[1, 1] = c * k, -s * k, s * k, c * k
        vel = (
            np.zeros_like(positions)
            if velocities is None
            else np.asarray(velocities, np.float64).reshape(-1, 2) @ to_robot
        )
        res, half = self.spec.resolution, self.spec.half_extent
        # Position in cell units (row, col) from the map corner, (half − R(−yaw)(p − t)) / res,
        # as one affine map; far or non-finite tracks are clamped to where their disks can only
        # touch the padding.
        cell_pos = positions @ to_cells
        shift = self._cell_shift
        shift[0], shift[1] = (half + c * x + s * y) / res, (half - s * x + c * y) / res
        cell_pos += shift
        lo, hi = self._clamp
        np.fmax(np.fmin(cell_pos, hi, out=cell_pos), lo, out=cell_pos)  # NaN -> hi
        own_cell = np.floor(cell_pos)
        # Squared distance (in cells) from each pedestrian to the centres of its window cells.
        np.subtract(cell_pos, own_cell, out=cell_pos)
        cell_pos -= 0.5
        offset = cell_pos[:, :, None] - self._window
        np.square(offset, out=offset)
        d2 = np.add(offset[:, 0], offset[:, 1])
        inside = d2 <= self._disk_d2
        base = (own_cell @ self._padded_strides).astype(np.intp)
        cells = (base[:, None] + self._window_flat)[inside]
        owner = self._owners(len(positions))[inside]
        disks = self._disk_cells
        disks.fill(False)
        disks[cells] = True
        if np.count_nonzero(disks) < len(cells):
            # A cell inside several disks takes the velocity of the nearest pedestrian (ties:
            # the first track), whatever the order of the tracks.
            order = np.lexsort((d2[inside], cells))
            cells, owner = cells[order], owner[order]
            first = np.ones(len(cells), bool)
            np.not_equal(cells[1:], cells[:-1], out=first[1:])
            cells, owner = cells[first], owner[first]
        flat = self._ped_padded_flat
        flat.fill(0.0)
        flat[0, cells] = vel[owner, 0]  # two plain assignments: faster than one 2-D one
        flat[1, cells] = vel[owner, 1]
        np.copyto(self.ped_map[0, 0], self._disk_interior)
        np.copyto(self.ped_map[0, 1:], self._ped_interior)

    def _owners(self, n: int) -> np.ndarray:
        """[n, K]: the track index of every window cell of n pedestrians (grown on demand)."""
        if len(self._owner_grid) < n:
            self._owner_grid = np.repeat(np.arange(2 * n)[:, None], self._window_flat.size, 1)
        return self._owner_grid[:n]

    # -- goal vector --------------------------------------------------------------------------

    def _render_goal(
        self, pose: Pose, goal: Sequence[float | None] | None, v: float, omega: float
    ) -> None:
        out = self.goal[0]
        out[3], out[4] = v, omega
        if goal is None:
            out[0:3] = 0.0
            return
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = float(goal[0]) - x, float(goal[1]) - y
        gx, gy = c * dx + s * dy, -s * dx + c * dy
        goal_yaw = goal[2] if len(goal) > 2 else None
        if goal_yaw is None or not math.isfinite(goal_yaw):
            # No yaw asked for: head for the goal, i.e. the relative yaw is its bearing.
            relative_yaw = math.atan2(gy, gx)
        else:
            relative_yaw = wrap_angle(goal_yaw - yaw)
        out[0], out[1], out[2] = gx, gy, relative_yaw
