"""How well the laser people tracker sees the simulator's pedestrians, and the leg classifier
the real held-out scans.

Simulator: `random` episodes (seeds from --seed), the robot driven by the bundled policy on
ground-truth tracks, the tracker fed one scan per control step (10 Hz, its own noise draws).
At every step, each pedestrian within 5 m whose legs at least 3 beams hit (line of sight) should
have a reported track within 0.3 m: recall. Velocity error: |v_track − v_true| of those matches.
An ID switch: a pedestrian matched by another track id than at its previous match. False
tracks: reported tracks farther than 0.5 m from every pedestrian, per step.

The simulator's scans go through the bundled classifier for them (`sim`), the real ones through
the one the robot runs (`real`). Real scans (needs the leg bags, `$SLI_SHARED_DATA/laser/legs`):
the held-out figures of `sli-train legs --evaluate` (leg recall within 0.15 m, false legs per
negative scan), of both bundled classifiers.

    .venv/bin/python benchmarks/perception_accuracy.py [--episodes 100] [--seed 0]

Last line: sim_recall= vel_err_median= id_switches= real_recall= real_fp_per_scan=
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from sli.drivers.laser_pedestrians import WorldLaserTracks
from sli.perception.classifier import BUNDLED, load_classifier
from sli.perception.detector import LegDetector
from sli.sim.scenarios import make_world
from sli.train.legs import DEFAULT_SHARED, evaluate_real, split_real
from sli.train.model_planner import ModelPlanner

RANGE_M, MATCH_M, FALSE_M, MIN_BEAMS = 5.0, 0.3, 0.5, 3


def visible_people(world, ranges: np.ndarray) -> np.ndarray:
    """Per active pedestrian: whether at least MIN_BEAMS beams end on one of its legs."""
    legs = world.pedestrian_discs()  # [2p, 3]: first all left legs, then all right legs
    n = len(legs) // 2
    x, y, yaw = world.robot[:3]
    ang = world.laser_angles.astype(np.float64) + yaw
    ux, uy = np.cos(ang), np.sin(ang)
    cx, cy, r = legs[:, 0] - x, legs[:, 1] - y, legs[:, 2]
    along = ux[:, None] * cx + uy[:, None] * cy
    perp2 = cx**2 + cy**2 - along**2
    t = along - np.sqrt(np.maximum(r**2 - perp2, 0.0))
    hits = (perp2 <= r**2) & (along > 0) & (np.abs(ranges[:, None] - t) < 0.05)
    per_leg = hits.sum(0)
    return np.maximum(per_leg[:n], per_leg[n:]) >= MIN_BEAMS


def sim_figures(episodes: int, seed: int) -> dict:
    planner = ModelPlanner()
    seen = matched = steps = false_tracks = switches = 0
    vel_err: list[float] = []
    for s in range(seed, seed + episodes):
        world = make_world("random", s)
        source = WorldLaserTracks(s)
        last_id: dict[int, int] = {}
        while not world.done:
            v, w, _ = planner(world)
            world.step(v, w)
            _, ids, pos, vel = source(world)
            steps += 1
            act = np.flatnonzero(world.ped_active)
            ranges = world.scan(no_return=np.inf, rng=np.random.default_rng(0)).astype(np.float64)
            vis = visible_people(world, ranges)
            gt_pos, gt_vel = world.ped_pos[act], world.ped_vel[act]
            near = np.hypot(*(gt_pos - world.robot[:2]).T) <= RANGE_M
            want = np.flatnonzero(vis & near)
            if len(pos):
                d = np.hypot(*(gt_pos[:, None] - pos[None]).transpose(2, 0, 1))
                false_tracks += int((d.min(0) > FALSE_M).sum())
            for k in want:
                seen += 1
                if not len(pos):
                    continue
                j = int(np.argmin(d[k]))
                if d[k, j] > MATCH_M:
                    continue
                matched += 1
                vel_err.append(float(np.hypot(*(vel[j] - gt_vel[k]))))
                ped = int(world.ped_ids[act[k]])
                if ped in last_id and last_id[ped] != int(ids[j]):
                    switches += 1
                last_id[ped] = int(ids[j])
    return {
        "episodes": episodes,
        "steps": steps,
        "people_in_view": seen,
        "recall": round(matched / max(seen, 1), 4),
        "velocity_error_median": round(float(np.median(vel_err)), 4) if vel_err else None,
        "velocity_error_p90": round(float(np.percentile(vel_err, 90)), 4) if vel_err else None,
        "id_switches": switches,
        "id_switches_per_episode": round(switches / episodes, 3),
        "false_tracks_per_step": round(false_tracks / max(steps, 1), 4),
    }


def real_figures() -> dict | None:
    data = Path(os.environ.get("SLI_SHARED_DATA", DEFAULT_SHARED)) / "laser" / "legs"
    if not data.is_dir():
        print(f"no leg recordings in {data}: real figures left out", file=sys.stderr)
        return None
    _, held = split_real(data)
    figures = {}
    for domain in BUNDLED:
        detector = LegDetector(load_classifier(domain))
        figures[domain] = evaluate_real(detector, held["positive"], held["negative"])
    return figures


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    start = time.monotonic()
    sim = sim_figures(args.episodes, args.seed)
    print("simulator:", json.dumps(sim), f"({time.monotonic() - start:.0f} s)")
    real = real_figures()
    print("real held-out, by classifier:", json.dumps(real))
    real = (real or {}).get("real", {})
    print(
        f"sim_recall={sim['recall']} vel_err_median={sim['velocity_error_median']} "
        f"id_switches={sim['id_switches']} real_recall={real.get('recall')} "
        f"real_fp_per_scan={real.get('false_legs_per_scan')}"
    )


if __name__ == "__main__":
    main()
