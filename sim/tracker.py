"""Pedestrian tracks as an external tracker delivers them: late, noisy, with missed detections.

The world keeps a short history of pedestrian states at every pedestrian decision (their
velocities are constant in between, so any past instant is exact). A report describes the world
`track_latency` seconds ago, drops each pedestrian with probability `track_dropout`, leaves out
pedestrians beyond `track_range` of the robot, and adds Gaussian noise to positions and
velocities.
"""

from __future__ import annotations

import math

import numpy as np

from sli.sim.geometry import norm
from sli.sim.params import SimParams


class History:
    """Ring buffer of (time, positions, velocities, present) at pedestrian decisions."""

    def __init__(self, params: SimParams, n_peds: int):
        self.capacity = int(np.ceil(params.track_latency / params.ped_period)) + 2
        self.times = np.full(self.capacity, -np.inf)
        self.pos = np.zeros((self.capacity, n_peds, 2))
        self.vel = np.zeros((self.capacity, n_peds, 2))
        self.present = np.zeros((self.capacity, n_peds), bool)
        self.newest = -1

    def push(self, t: float, pos: np.ndarray, vel: np.ndarray, present: np.ndarray) -> None:
        """Record the state at time t (replacing a record of the same instant)."""
        if self.newest < 0 or self.times[self.newest] != t:
            self.newest = (self.newest + 1) % self.capacity
        k = self.newest
        self.times[k], self.pos[k], self.vel[k], self.present[k] = t, pos, vel, present

    def at(self, t: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(stamp, positions, velocities, present) at time t, or at the oldest record if t is
        before it (then stamp is that record's time)."""
        # A handful of records: plain floats beat numpy's per-call overhead.
        times = self.times.tolist()
        valid = [k for k, time in enumerate(times) if math.isfinite(time)]
        before = [k for k in valid if times[k] <= t]
        if before:
            k = max(before, key=times.__getitem__)  # the first of equals, as np.argmax
            stamp = t
        else:
            k = min(valid, key=times.__getitem__) if valid else 0
            stamp = times[k]
        pos = self.pos[k] + self.vel[k] * (stamp - self.times[k])
        return stamp, pos, self.vel[k].copy(), self.present[k].copy()

    def copy(self) -> History:
        other = object.__new__(History)
        other.capacity, other.newest = self.capacity, self.newest
        other.times, other.pos = self.times.copy(), self.pos.copy()
        other.vel, other.present = self.vel.copy(), self.present.copy()
        return other


def observe(
    params: SimParams,
    history: History,
    now: float,
    ids: np.ndarray,
    robot_xy: np.ndarray,
    rng: np.random.Generator,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """One tracker report at time `now`: (stamp, ids [n], positions [n, 2], velocities [n, 2])
    in the world frame."""
    stamp, pos, vel, keep = history.at(now - params.track_latency)
    if math.isfinite(params.track_range):
        d = pos - robot_xy
        keep &= norm(d[:, 0], d[:, 1]) <= params.track_range
    if params.track_dropout > 0.0:
        keep &= rng.random(len(keep)) >= params.track_dropout
    pos, vel = pos[keep], vel[keep]
    if params.track_noise_pos > 0.0:
        pos = pos + rng.normal(0.0, params.track_noise_pos, pos.shape)
    if params.track_noise_vel > 0.0:
        vel = vel + rng.normal(0.0, params.track_noise_vel, vel.shape)
    return stamp, ids[keep], pos, vel
