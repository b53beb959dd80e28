"""Multi-person tracker: one constant-velocity Kalman filter per person, gated Hungarian
assignment, track birth, confirmation, coasting through occlusions and deletion.

State per track: (x, y, vx, vy) in a fixed frame (the odometry frame), white-acceleration
process noise. A detection is a person position with an isotropic standard deviation (a pair
of legs is better placed than a lone leg). Costs are squared Mahalanobis distances; pairs
beyond the chi-square gate are never assigned (scipy's `linear_sum_assignment` solves the rest).
A new detection starts a tentative track; `confirm_hits` updates confirm it; a tentative track
unseen for `tentative_timeout_s` is dropped, a confirmed one coasts on its prediction for
`coast_s` and is then deleted. Only confirmed tracks are reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from sli.perception.geometry import pair_distances


@dataclass(frozen=True)
class TrackerConfig:
    accel_std: float = 2.0  # m/s², how fast a walking person may change velocity
    init_speed_std: float = 1.0  # m/s, velocity uncertainty of a new track
    gate_chi2: float = 9.21  # 99 % quantile of a 2-dof chi-square
    confirm_hits: int = 3
    tentative_timeout_s: float = 0.3
    coast_s: float = 1.0
    merge_m: float = 0.25  # two confirmed tracks this close are one person: the younger goes
    max_tracks: int = 64


@dataclass(frozen=True)
class TrackReport:
    """Confirmed tracks at `stamp` (seconds)."""

    stamp: float
    ids: np.ndarray  # [n] int64
    positions: np.ndarray  # [n, 2]
    velocities: np.ndarray  # [n, 2]
    coasting: np.ndarray  # [n] bool, not seen in the last update


_BIG = 1e9
# Constant velocity: F = I with dt at (x, vx) and (y, vy), as indices into (0, 1, dt); the white
# acceleration noise as indices into (0, qp, qc, qv).
_MOTION_CELLS = np.array([[1, 0, 2, 0], [0, 1, 0, 2], [0, 0, 1, 0], [0, 0, 0, 1]])
_NOISE_CELLS = np.array([[1, 0, 2, 0], [0, 1, 0, 2], [2, 0, 3, 0], [0, 2, 0, 3]])
_NONE = np.zeros(0, np.int64)
_NONE.flags.writeable = False


class PersonTracker:
    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.ids = np.zeros(0, np.int64)
        self.x = np.zeros((0, 4))
        self.p = np.zeros((0, 4, 4))
        self.hits = np.zeros(0, np.int64)
        self.last_seen = np.zeros(0)
        self.confirmed = np.zeros(0, bool)
        self._next_id = 1
        self.births = 0
        self._motion: tuple[float, np.ndarray, np.ndarray] | None = None  # dt, F, Q

    def __len__(self) -> int:
        return len(self.ids)

    def update(self, t: float, z: np.ndarray, z_std: np.ndarray) -> TrackReport:
        """Advance to time `t` and take detections `z` [m, 2] with standard deviations [m]."""
        if self.t is not None and t < self.t:
            self.reset()  # time went backwards: a new recording or a restarted clock
        if self.t is not None:
            self._predict(t - self.t)
        self.t = t
        z = np.asarray(z, np.float64).reshape(-1, 2)
        r = np.asarray(z_std, np.float64).reshape(-1) ** 2
        rows, cols = self._assign(z, r)
        self._correct(rows, z.take(cols, axis=0), r[cols])
        self.hits[rows] += 1
        self.last_seen[rows] = t
        self.confirmed |= self.hits >= self.config.confirm_hits
        if len(cols) < len(z):
            fresh = np.ones(len(z), bool)
            fresh[cols] = False
            self._birth(t, z[fresh], r[fresh])
        self._delete(t)
        return self.report()

    def report(self) -> TrackReport:
        c = self.confirmed
        stamp = 0.0 if self.t is None else self.t
        x = self.x[c]  # boolean indexing copies: the report does not follow the tracker
        return TrackReport(stamp, self.ids[c], x[:, :2], x[:, 2:], self.last_seen[c] < stamp)

    # ----- filter steps -----

    def _predict(self, dt: float) -> None:
        if dt <= 0.0 or not len(self.ids):
            return
        # Scans of one laser have one period, but stamps summed in floating point (or taken
        # from a clock) differ in the last bits from scan to scan: the model is rebuilt often,
        # from its few distinct entries placed by index.
        if self._motion is None or self._motion[0] != dt:
            f = np.array((0.0, 1.0, dt)).take(_MOTION_CELLS)
            q = self.config.accel_std**2
            qp, qc, qv = q * dt**4 / 4.0, q * dt**3 / 2.0, q * dt**2
            noise = np.array((0.0, qp, qc, qv)).take(_NOISE_CELLS)
            self._motion = (dt, f, noise)
        _, f, noise = self._motion
        self.x = self.x @ f.T
        self.p = f @ self.p @ f.T + noise

    def _distances(self, z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances [n, m] of detections `z` from the predicted tracks."""
        a = self.p[:, 0, 0, None] + r[None]
        c = self.p[:, 1, 1, None] + r[None]
        b = self.p[:, 0, 1, None]
        dx = z[None, :, 0] - self.x[:, None, 0]
        dy = z[None, :, 1] - self.x[:, None, 1]
        return (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / (a * c - b * b)

    def _assign(self, z: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not len(self.ids) or not len(z):
            return _NONE, _NONE
        d2 = self._distances(z, r)
        gated = d2 <= self.config.gate_chi2
        # Nothing within the gate: every pair costs _BIG and `ok` below drops them all.
        rows, cols = linear_sum_assignment(np.where(gated, d2, _BIG))
        ok = gated[rows, cols]
        return rows[ok], cols[ok]

    def _correct(self, rows: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
        if not len(rows):
            return
        p = self.p.take(rows, axis=0)
        inv = np.empty((len(rows), 2, 2))  # of the innovation covariance P[:2, :2] + r I
        inv[:, 0, 0] = p[:, 1, 1] + r
        inv[:, 1, 1] = p[:, 0, 0] + r
        inv[:, 0, 1] = inv[:, 1, 0] = -p[:, 0, 1]
        inv /= (inv[:, 0, 0] * inv[:, 1, 1] - inv[:, 0, 1] * inv[:, 0, 1])[:, None, None]
        gain = p[:, :, :2] @ inv  # [k, 4, 2]
        x = self.x.take(rows, axis=0)
        self.x[rows] = x + (gain @ (z - x[:, :2])[:, :, None])[:, :, 0]
        self.p[rows] = p - gain @ p[:, :2, :]

    def _birth(self, t: float, z: np.ndarray, r: np.ndarray) -> None:
        room = self.config.max_tracks - len(self.ids)
        z, r = z[: max(room, 0)], r[: max(room, 0)]
        k = len(z)
        if not k:
            return
        v = self.config.init_speed_std**2
        p = np.zeros((k, 4, 4))
        p[:, 0, 0] = p[:, 1, 1] = r
        p[:, 2, 2] = p[:, 3, 3] = v
        self.ids = np.concatenate([self.ids, np.arange(self._next_id, self._next_id + k)])
        self._next_id += k
        self.births += k
        self.x = np.concatenate([self.x, np.column_stack([z, np.zeros((k, 2))])])
        self.p = np.concatenate([self.p, p])
        self.hits = np.concatenate([self.hits, np.ones(k, np.int64)])
        self.last_seen = np.concatenate([self.last_seen, np.full(k, t)])
        self.confirmed = np.concatenate([self.confirmed, np.zeros(k, bool)])

    def _delete(self, t: float) -> None:
        cfg = self.config
        unseen = t - self.last_seen
        keep = unseen <= np.where(self.confirmed, cfg.coast_s, cfg.tentative_timeout_s)
        conf = (self.confirmed & keep).nonzero()[0]
        if len(conf) > 1:
            i, j, d = pair_distances(self.x.take(conf, axis=0)[:, :2])
            close = (d < cfg.merge_m).nonzero()[0]
            if len(close):
                i, j = i[close], j[close]
                # Of two tracks on one person, the one with fewer hits (the younger) goes.
                younger = np.where(self.hits[conf[i]] >= self.hits[conf[j]], conf[j], conf[i])
                keep[younger] = False
        if keep.all():
            return
        for name in ("ids", "x", "p", "hits", "last_seen", "confirmed"):
            setattr(self, name, getattr(self, name)[keep])
