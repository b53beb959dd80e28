"""ORCA pedestrians with the ERVO reaction to a beep.

`OrcaSolver` wraps one RVO2 simulator (the `pyrvo` binding) as a stateless velocity solver: every
call writes all positions, velocities and preferred velocities in, takes one step and reads the
new velocities out, so the world's numpy arrays stay the only state (snapshots need nothing from
RVO2). A compiled solver rather than numpy, because ORCA's incremental linear program is
sequential per agent (docs/simulator.md has its cost per call).
"""

from __future__ import annotations

import numpy as np

from sli.sim.geometry import Obstacles, norm
from sli.sim.params import SimParams


def _rvo():
    try:
        import pyrvo
    except ImportError:
        raise RuntimeError(
            "the crowd simulator needs the pyrvo package, a dependency of sli-runtime: "
            "pip install pyrvo"
        ) from None
    return pyrvo


class OrcaSolver:
    """One ORCA step for `n_peds` pedestrians (plus the robot as the last agent if visible)."""

    def __init__(
        self,
        params: SimParams,
        n_peds: int,
        obstacles: Obstacles,
        robot_visible: bool,
        max_speed: float | None = None,
    ):
        pyrvo = _rvo()
        self.n_peds = n_peds
        self.robot_visible = robot_visible
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(params.ped_period)
        for _ in range(n_peds):
            sim.add_agent(
                (0.0, 0.0),
                params.orca_neighbor_dist,
                params.orca_max_neighbors,
                params.orca_time_horizon,
                params.orca_time_horizon_obst,
                params.ped_radius,
                params.ped_max_speed if max_speed is None else max_speed,
            )
        if robot_visible:
            sim.add_agent(
                (0.0, 0.0),
                params.orca_neighbor_dist,
                params.orca_max_neighbors,
                params.orca_time_horizon,
                params.orca_time_horizon_obst,
                params.robot_radius + params.ped_robot_margin,
                params.v_max,
            )
        for polygon in obstacles.polygons():
            sim.add_obstacle([tuple(p) for p in polygon])
        sim.process_obstacles()
        self._sim = sim

    def velocities(
        self,
        pos: np.ndarray,
        vel: np.ndarray,
        pref: np.ndarray,
        robot_pos: np.ndarray,
        robot_vel: np.ndarray,
    ) -> np.ndarray:
        """New ORCA velocities [n, 2] for pedestrians at `pos` moving at `vel` who would like to
        move at `pref`; the robot (if visible) is an agent that keeps its current velocity."""
        sim = self._sim
        set_position, set_velocity = sim.set_agent_position, sim.set_agent_velocity
        set_pref = sim.set_agent_pref_velocity
        for i, (p, v, pv) in enumerate(zip(pos.tolist(), vel.tolist(), pref.tolist(), strict=True)):
            set_position(i, p)
            set_velocity(i, v)
            set_pref(i, pv)
        if self.robot_visible:
            r = self.n_peds
            robot_v = robot_vel.tolist()
            sim.set_agent_position(r, robot_pos.tolist())
            sim.set_agent_velocity(r, robot_v)
            sim.set_agent_pref_velocity(r, robot_v)
        sim.do_step()
        get_velocity = sim.get_agent_velocity
        return np.array([get_velocity(i).to_tuple() for i in range(self.n_peds)])


def preferred_velocities(
    pos: np.ndarray, goals: np.ndarray, speeds: np.ndarray, moving: np.ndarray, period: float
) -> np.ndarray:
    """Walk straight at the preferred speed towards the goal, slowing so as not to overshoot it
    within one period; zero for pedestrians that are not `moving`."""
    d = goals - pos
    dist = norm(d[:, 0], d[:, 1])
    speed = np.where(moving, np.minimum(speeds, dist / period), 0.0)
    return d * (speed / np.maximum(dist, 1e-9))[:, None]


def ervo_push(pos: np.ndarray, robot_xy: np.ndarray, radius: float, push: float) -> np.ndarray:
    """ERVO's evacuation term [n, 2]: `push` × the unit vector pointing away from the beeping
    robot for every pedestrian within `radius` (centre to centre), zero for the others."""
    d = pos - robot_xy
    dist = norm(d[:, 0], d[:, 1])
    near = (dist < radius) & (dist > 1e-9)
    return np.where(near[:, None], d * (push / np.maximum(dist, 1e-9))[:, None], 0.0)
