"""Observation spec v1: laser scan, pedestrian tracks and goal -> the three ONNX model inputs.

This is the only implementation of the spec: training renders its observations with it too, so
a policy sees the same pixels in the simulator and on the robot. See docs/observation.md for the
exact rules (cell geometry, what a NaN or a no-return beam means, overlapping pedestrians).

Speed comes from doing the geometry once. Per-cell polar coordinates depend only on the spec,
and the beam that owns each cell depends only on the scan's angles (cached, keyed on the angle
array), so one tick is a gather of per-beam free distances, a compare, and a scatter of the hit
cells.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sli.drivers.base import Odometry, Scan, Tracks
from sli.runtime.spec import INPUT_NAMES, SPEC_V1, ObsSpec

Pose = tuple[float, float, float]


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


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
    """Per-scan-geometry constants: which beam owns each cell, and the beams' unit vectors."""

    angles: np.ndarray  # float32 copy of the angle array this lookup was made for (cache key)
    cell_beam: np.ndarray  # intp [S*S]: beam index, or n (a sentinel beam) outside the FOV
    cos: np.ndarray  # float32 [n]
    sin: np.ndarray  # float32 [n]


class ObservationBuilder:
    """Builds spec-v1 observations into preallocated arrays.

    `angles` (the scan's beam angles, rad, robot frame) may be given up front so that the first
    `build()` does not pay for the beam lookup; a scan with other angles rebuilds it.
    """

    def __init__(self, spec: ObsSpec = SPEC_V1, angles: np.ndarray | None = None) -> None:
        self.spec = spec
        size, res, half = spec.map_size, spec.resolution, spec.half_extent
        # Cell centres in the robot frame: row 0 is +half (ahead), column 0 is +half (left).
        centres = half - (np.arange(size) + 0.5) * res
        cell_x = np.repeat(centres, size)
        cell_y = np.tile(centres, size)
        self._cell_rho = np.hypot(cell_x, cell_y).astype(np.float32)
        self._cell_phi = np.arctan2(cell_y, cell_x)
        self._footprint = np.flatnonzero(self._cell_rho <= spec.robot_radius)
        # Pedestrian disks are drawn on a padded copy of the grid, so that a disk crossing the
        # map edge needs no bounds checks: the window of cells around a pedestrian's own cell
        # that can hold disk cells, and positions clamped to just beyond the reach of the map.
        reach = math.ceil(spec.pedestrian_radius / res) + 1
        self._pad = 2 * reach + 2
        self._clamp = (-(reach + 1.0), size + reach + 1.0)
        padded = size + 2 * self._pad
        offsets = np.arange(-reach, reach + 1)
        window = np.stack(np.meshgrid(offsets, offsets, indexing="ij"), axis=0).reshape(2, -1)
        self._window = window.astype(np.float64)[None, :, :]  # [1, 2 (row, col), K]
        self._window_flat = (window[0] * padded + window[1])[None, :]  # [1, K]
        self._ped_padded = np.zeros((3, padded, padded), np.float32)
        self._ped_padded_flat = self._ped_padded.reshape(3, -1)
        self._ped_interior = self._ped_padded[:, self._pad : -self._pad, self._pad : -self._pad]

        self.sensor_map = np.empty(spec.sensor_shape, np.float32)
        self.ped_map = np.empty(spec.ped_shape, np.float32)
        self.goal = np.empty(spec.goal_shape, np.float32)
        self.observation = Observation(self.sensor_map, self.ped_map, self.goal)
        self._sensor_flat = self.sensor_map.reshape(-1)
        self._ped_flat = self.ped_map.reshape(3, -1)
        self._cell_free_dist = np.empty(size * size, np.float32)
        self._unknown_cells = np.empty(size * size, bool)

        self._lookup: _BeamLookup | None = None
        self._free_dist = np.empty(1, np.float32)  # per beam + sentinel; sized by the lookup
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

        scan_ranges/scan_angles: the laser in the robot frame (None: no scan, all unknown).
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
        if scan is None:
            return self.build(None, None, pose, positions, velocities, goal, v, omega)
        return self.build(
            scan.ranges,
            scan.angles,
            pose,
            positions,
            velocities,
            goal,
            v,
            omega,
            range_min=scan.range_min,
            range_max=scan.range_max,
        )

    # -- sensor map ---------------------------------------------------------------------------

    def _beam_lookup(self, angles: np.ndarray) -> _BeamLookup:
        """The cached lookup for `angles`, rebuilt when the angle array changes."""
        lookup = self._lookup
        if lookup is not None and np.array_equal(lookup.angles, angles):
            return lookup
        n = len(angles)
        wrapped = (angles.astype(np.float64) + math.pi) % (2.0 * math.pi) - math.pi
        cell_beam = np.full(self._cell_phi.shape, n, np.intp)
        if n:
            order = np.argsort(wrapped, kind="stable")
            ordered = wrapped[order]
            gaps = np.diff(ordered)
            gaps = gaps[gaps > 0]
            # A cell belongs to its nearest beam if it lies within half a beam spacing of it:
            # that covers a regular scan without holes and extends its FOV by half a step at
            # each end, while gaps wider than the spacing stay unknown.
            tolerance = 0.5 * float(np.median(gaps)) + 1e-9 if len(gaps) else 1e-9
            # Neighbours across ±π, so that a 360° scan has no seam behind the robot.
            ext_angles = np.concatenate(
                ([ordered[-1] - 2 * math.pi], ordered, [ordered[0] + 2 * math.pi])
            )
            ext_beams = np.concatenate(([order[-1]], order, [order[0]]))
            right = np.searchsorted(ext_angles, self._cell_phi)  # in 1..n+1, see ext_angles
            left = right - 1
            d_left = np.abs(self._cell_phi - ext_angles[left])
            d_right = np.abs(ext_angles[right] - self._cell_phi)
            nearest = np.where(d_left <= d_right, left, right)
            distance = np.minimum(d_left, d_right)
            inside = distance <= tolerance
            cell_beam[inside] = ext_beams[nearest[inside]]
        lookup = _BeamLookup(
            angles=angles.copy(),
            cell_beam=cell_beam,
            cos=np.cos(wrapped).astype(np.float32),
            sin=np.sin(wrapped).astype(np.float32),
        )
        self._lookup = lookup
        self._free_dist = np.empty(n + 1, np.float32)
        self._free_dist[n] = -np.inf  # the sentinel beam: nothing is free outside the FOV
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
        if len(ranges) != len(lookup.angles):
            raise ValueError(f"scan has {len(ranges)} ranges but {len(lookup.angles)} angles")
        n = len(ranges)
        with np.errstate(invalid="ignore"):  # NaN compares False: neither a hit nor a no-return
            hit = (ranges >= range_min) & (ranges < range_max)
            no_return = ranges >= range_max
        # Per beam, the distance up to which it saw free space: the hit, range_max for a
        # no-return, nothing (−inf) for an invalid beam.
        free_dist = self._free_dist
        free_dist[:n] = -np.inf
        np.copyto(free_dist[:n], ranges, where=hit)
        free_dist[:n][no_return] = range_max
        np.take(free_dist, lookup.cell_beam, out=self._cell_free_dist)

        # free where the cell centre is nearer than its beam's free distance, unknown elsewhere
        np.greater_equal(self._cell_rho, self._cell_free_dist, out=self._unknown_cells)
        flat.fill(spec.free)
        flat[self._unknown_cells] = spec.unknown

        # occupied: every hit's own cell, whichever beam owns that cell
        r = ranges[hit]
        half, res, size = spec.half_extent, spec.resolution, spec.map_size
        rows = np.floor((half - r * lookup.cos[hit]) / res)
        cols = np.floor((half - r * lookup.sin[hit]) / res)
        in_map = (rows >= 0) & (rows < size) & (cols >= 0) & (cols < size)
        flat[(rows[in_map] * size + cols[in_map]).astype(np.intp)] = spec.occupied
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
        to_robot = np.array([[c, -s], [s, c]])  # row vectors @ to_robot = rotation by −yaw
        rel = (positions - (x, y)) @ to_robot
        vel = (
            np.zeros_like(rel)
            if velocities is None
            else np.asarray(velocities, np.float64).reshape(-1, 2) @ to_robot
        )
        spec, pad = self.spec, self._pad
        res = spec.resolution
        # Position in cell units (row, col) from the map corner; far or non-finite tracks are
        # clamped to where their disks can only touch the padding.
        cell_pos = (spec.half_extent - rel) / res
        lo, hi = self._clamp
        np.fmax(np.fmin(cell_pos, hi, out=cell_pos), lo, out=cell_pos)  # NaN -> hi
        own_cell = np.floor(cell_pos)
        # Squared distance (in cells) from each pedestrian to the centres of its window cells.
        offset = (cell_pos - own_cell - 0.5)[:, :, None] - self._window
        d2 = np.square(offset, out=offset).sum(axis=1)
        inside = d2 <= (spec.pedestrian_radius / res) ** 2
        padded_size = self._ped_padded.shape[1]
        base = (own_cell[:, 0] + pad) * padded_size + own_cell[:, 1] + pad
        cells = (base.astype(np.intp)[:, None] + self._window_flat)[inside]
        owner = np.nonzero(inside)[0]
        # A cell inside several disks takes the velocity of the nearest pedestrian (ties: the
        # first track), whatever the order of the tracks.
        order = np.lexsort((d2[inside], cells))
        cells, owner = cells[order], owner[order]
        first = np.ones(len(cells), bool)
        np.not_equal(cells[1:], cells[:-1], out=first[1:])
        cells, owner = cells[first], owner[first]
        flat = self._ped_padded_flat
        flat.fill(0.0)
        flat[0, cells] = 1.0
        flat[1, cells] = vel[owner, 0]
        flat[2, cells] = vel[owner, 1]
        np.copyto(self.ped_map[0], self._ped_interior)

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
