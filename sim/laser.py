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
        n_c, n_s = len(circles), len(segments)
        # Everything in the sensor frame, in one pass over all points: circle centres, then
        # segment start points, then segment end points.
        dx = np.concatenate([circles[:, 0], segments[:, 0], segments[:, 2]]) - x
        dy = np.concatenate([circles[:, 1], segments[:, 1], segments[:, 3]]) - y
        px, py = cos * dx + sin * dy, -sin * dx + cos * dy
        phi = np.arctan2(py, px)
        cx, cy, r = px[:n_c], py[:n_c], circles[:, 2]
        ax, ay, bx, by = px[n_c : n_c + n_s], py[n_c : n_c + n_s], px[n_c + n_s :], py[n_c + n_s :]
        # Angular window of each object: a circle spans ± asin(r / d) around its bearing (all
        # around when the sensor is inside it); a segment spans the short arc between its ends.
        dist = norm(cx, cy)
        inside = dist <= r
        half = np.where(inside, np.pi, np.arcsin(np.minimum(r / np.maximum(dist, 1e-12), 1.0)))
        bearing, phi_a, phi_b = phi[:n_c], phi[n_c : n_c + n_s], phi[n_c + n_s :]
        sweep = (phi_b - phi_a + np.pi) % (2.0 * np.pi) - np.pi
        seg_lo = np.where(sweep >= 0.0, phi_a, phi_b)
        lo = np.concatenate([bearing - half, seg_lo])
        hi = np.concatenate([bearing + half, seg_lo + np.abs(sweep)])
        keep = np.ones(n_c + n_s, bool)
        np.less(dist - r, self.range_max, out=keep[:n_c])
        beams, obj, n_circle_pairs = self._windows(lo, hi, keep, n_c)
        ux, uy = self._cos[beams], self._sin[beams]
        # Circle pairs (the first ones): nearest root of |t u - c| = r.
        uxc, uyc, oc = ux[:n_circle_pairs], uy[:n_circle_pairs], obj[:n_circle_pairs]
        along = uxc * cx[oc] + uyc * cy[oc]
        r_sq = (r**2)[oc]
        perp_sq = (dist**2)[oc] - along**2
        t_c = along - np.sqrt(np.maximum(r_sq - perp_sq, 0.0))
        hit = (perp_sq <= r_sq) & (along > 0.0)
        t_c = np.where(hit, t_c, np.inf)
        if inside.any():  # a sensor inside a disc sees nothing valid (0 is below range_min)
            t_c[inside[oc]] = 0.0
        # Segment pairs: t u = a + s (b - a)  =>  t = (a × e) / (u × e).
        uxs, uys, os_ = ux[n_circle_pairs:], uy[n_circle_pairs:], obj[n_circle_pairs:] - n_c
        ex_all, ey_all = bx - ax, by - ay
        ex, ey = ex_all[os_], ey_all[os_]
        denom = uxs * ey - uys * ex
        numer = (ax * ey_all - ay * ex_all)[os_]
        crossing = np.abs(denom) > 1e-12  # a beam along a segment does not hit it
        t_s = np.divide(numer, denom, out=np.full(len(denom), np.inf), where=crossing)
        t_s[t_s <= 0.0] = np.inf
        ranges = np.full(self.n, np.inf)
        np.minimum.at(ranges, beams, np.concatenate([t_c, t_s]))
        if rng is not None and self.noise > 0.0:
            # What rng.normal(0, noise) draws, without its per-call broadcasting.
            noise = rng.standard_normal(self.n)
            noise *= self.noise
            ranges += noise
        ranges[ranges > self.range_max] = no_return
        ranges[ranges < self.range_min] = np.nan
        return ranges.astype(np.float32)

    def _windows(
        self, lo: np.ndarray, hi: np.ndarray, keep: np.ndarray, n_first: int
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """Beam indices and object indices of all pairs whose beam angle lies in [lo, hi] (sensor
        frame) for the objects to `keep`; a window that runs past ±π is also tried one turn back
        or on. Pairs of the first `n_first` objects come first; also returns their count."""
        objects = np.arange(len(lo))
        n_first_windows = n_first
        over, under = hi > np.pi, lo < -np.pi
        wraps = np.flatnonzero(keep & (over | under))
        if len(wraps):  # rare: only windows that reach behind the sensor
            shift = np.where(over[wraps], -2.0 * np.pi, 2.0 * np.pi)
            order = np.argsort(np.concatenate([objects, wraps]) >= n_first, kind="stable")
            lo = np.concatenate([lo, lo[wraps] + shift])[order]
            hi = np.concatenate([hi, hi[wraps] + shift])[order]
            keep = np.concatenate([keep, np.ones(len(wraps), bool)])[order]
            objects = np.concatenate([objects, wraps])[order]
            n_first_windows += int(np.count_nonzero(wraps < n_first))
        first = np.maximum(np.ceil((lo - self.angle_min) / self.increment - 1e-9), 0)
        last = np.minimum(np.floor((hi - self.angle_min) / self.increment + 1e-9), self.n - 1)
        counts = np.where(keep, np.maximum(last - first + 1, 0), 0).astype(np.int64)
        ends = np.add.accumulate(counts)
        total = int(ends[-1]) if len(ends) else 0
        n_first_pairs = int(ends[n_first_windows - 1]) if n_first_windows else 0
        # Pair k of a window starting at pair `start` looks along beam first + (k - start).
        beams = np.arange(total) + np.repeat(first.astype(np.int64) - (ends - counts), counts)
        return beams, np.repeat(objects, counts), n_first_pairs
