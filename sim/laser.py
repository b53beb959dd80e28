"""Simulated Hokuyo UTM-30LX: 1081 beams over 270° (0.25° apart), 0.023–30 m, range noise.

Each circle and segment shadows a window of beams that follows from its angular extent, so only
(beam, object) pairs that can intersect are computed; a scatter-minimum keeps the nearest hit per
beam. Beams closer than range_min (a sensor inside a disc) are NaN, an invalid reading; beams
without a hit, or beyond range_max, are `no_return`: NaN by default, +inf as a robot reports
them (`sli.drivers.base.Scan`: free space up to the range limit). Angles are
counter-clockwise, 0 straight ahead, in the sensor frame, which is the robot frame (the sensor
sits on the robot centre).
"""

from __future__ import annotations

import numpy as np

from sli.sim.geometry import norm
from sli.sim.params import SimParams


class Laser:
    def __init__(self, params: SimParams):
        self.n = params.laser_beams
        self.angle_min = -params.laser_fov / 2.0
        self.increment = params.laser_fov / (self.n - 1)
        angles = self.angle_min + self.increment * np.arange(self.n)
        self.angles = angles.astype(np.float32)
        self._cos, self._sin = np.cos(angles), np.sin(angles)
        self.range_min = params.laser_range_min
        self.range_max = params.laser_range_max
        self.noise = params.laser_noise

    def scan(
        self,
        pose: np.ndarray,
        circles: np.ndarray,
        segments: np.ndarray,
        rng: np.random.Generator | None = None,
        no_return: float = np.nan,
    ) -> np.ndarray:
        """Ranges float32 [n] from a sensor at `pose` (x, y, yaw) that sees `circles` [C, 3]
        (cx, cy, r) and `segments` [S, 4] (x0, y0, x1, y1), in the world frame. Noise is drawn
        from `rng` when given (and the noise std is non-zero); beams without a return within
        range_max get `no_return`."""
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        cos, sin = np.cos(yaw), np.sin(yaw)
        # Everything in the sensor frame: circle centres, segment end points.
        cdx, cdy = circles[:, 0] - x, circles[:, 1] - y
        cx, cy, r = cos * cdx + sin * cdy, -sin * cdx + cos * cdy, circles[:, 2]
        adx, ady = segments[:, 0] - x, segments[:, 1] - y
        bdx, bdy = segments[:, 2] - x, segments[:, 3] - y
        ax, ay = cos * adx + sin * ady, -sin * adx + cos * ady
        bx, by = cos * bdx + sin * bdy, -sin * bdx + cos * bdy
        # Angular window of each object: a circle spans ± asin(r / d) around its bearing (all
        # around when the sensor is inside it); a segment spans the short arc between its ends.
        dist = norm(cx, cy)
        inside = dist <= r
        half = np.where(inside, np.pi, np.arcsin(np.minimum(r / np.maximum(dist, 1e-12), 1.0)))
        bearing = np.arctan2(cy, cx)
        phi_a, phi_b = np.arctan2(ay, ax), np.arctan2(by, bx)
        sweep = (phi_b - phi_a + np.pi) % (2.0 * np.pi) - np.pi
        seg_lo = np.where(sweep >= 0.0, phi_a, phi_b)
        lo = np.concatenate([bearing - half, seg_lo])
        hi = np.concatenate([bearing + half, seg_lo + np.abs(sweep)])
        in_range = np.concatenate([dist - r < self.range_max, np.ones(len(segments), bool)])
        beams, obj = self._windows(lo, hi, in_range)
        ux, uy = self._cos[beams], self._sin[beams]
        n_c = len(circles)
        is_c = obj < n_c
        t = np.full(len(beams), np.inf)
        # Circle pairs: nearest root of |t u - c| = r.
        bc, oc = is_c, obj[is_c]
        along = ux[bc] * cx[oc] + uy[bc] * cy[oc]
        perp_sq = dist[oc] ** 2 - along**2
        t_c = along - np.sqrt(np.maximum(r[oc] ** 2 - perp_sq, 0.0))
        hit = (perp_sq <= r[oc] ** 2) & (along > 0.0)
        # A sensor inside a disc sees nothing valid (range 0 is below range_min).
        t[bc] = np.where(inside[oc], 0.0, np.where(hit, t_c, np.inf))
        # Segment pairs: t u = a + s (b - a)  =>  t = (a × e) / (u × e).
        bs, os_ = ~is_c, obj[~is_c] - n_c
        ex, ey = bx[os_] - ax[os_], by[os_] - ay[os_]
        denom = ux[bs] * ey - uy[bs] * ex
        numer = ax[os_] * ey - ay[os_] * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t_s = numer / denom
        t[bs] = np.where((np.abs(denom) > 1e-12) & (t_s > 0.0), t_s, np.inf)
        ranges = np.full(self.n, np.inf)
        np.minimum.at(ranges, beams, t)
        if rng is not None and self.noise > 0.0:
            ranges += rng.normal(0.0, self.noise, self.n)
        ranges[ranges > self.range_max] = no_return
        ranges[ranges < self.range_min] = np.nan
        return ranges.astype(np.float32)

    def _windows(
        self, lo: np.ndarray, hi: np.ndarray, keep: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Beam indices and object indices of all pairs whose beam angle lies in [lo, hi] (sensor
        frame) for the objects to `keep`; a window that runs past ±π is also tried one turn back
        or on."""
        two_pi = 2.0 * np.pi
        shift = np.where(hi > np.pi, -two_pi, np.where(lo < -np.pi, two_pi, 0.0))
        lo = np.concatenate([lo, lo + shift])
        hi = np.concatenate([hi, hi + shift])
        objects = np.concatenate([np.arange(len(shift))] * 2)
        keep = np.concatenate([keep, keep & (shift != 0.0)])
        first = np.maximum(np.ceil((lo - self.angle_min) / self.increment - 1e-9), 0)
        last = np.minimum(np.floor((hi - self.angle_min) / self.increment + 1e-9), self.n - 1)
        counts = np.where(keep, np.maximum(last - first + 1, 0), 0).astype(np.int64)
        total = int(counts.sum())
        starts = np.cumsum(counts) - counts
        offsets = np.arange(total) - np.repeat(starts, counts)
        beams = np.repeat(first.astype(np.int64), counts) + offsets
        return beams, np.repeat(objects, counts)
