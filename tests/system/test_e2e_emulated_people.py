"""`sli-runtime --robot kobuki` with no --pedestrians flag on the digital twin: the laser people
tracker is the default, the robot drives to its goal, and the tracks it publishes on
sli/<id>/pedestrians/tracked match the simulated pedestrians. The twin's laser is the
simulator's, so the run takes the leg classifier made for it (`--leg-classifier sim`); the
default one, trained on real scans alone, measured 0.88 recall here (docs/perception.md)."""

from __future__ import annotations

import json
import math

import numpy as np
from e2e_emulated import runtime_on_twin, wait_for

from sli.drivers.emulated import DigitalTwin
from sli.sim.scenarios import custom_world

RANGE_M, MATCH_M, FALSE_M = 5.0, 0.3, 0.5  # the recall rule; a track this far is false


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[len(a), len(b)] distances between two sets of points."""
    return np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])


def people_twin(tmp_path) -> DigitalTwin:
    """The robot at the origin facing +x (so the odometry frame is the world's), goal 4 m
    ahead; two people stand beside its path and one walks along it, slowly enough to be near
    the robot however long the runtime takes to start."""
    world = custom_world(
        robot_pose=(0.0, 0.0, 0.0),
        goal=(4.0, 0.0),
        ped_pos=[(2.0, 1.3), (3.5, -1.4), (-1.0, 2.4)],
        ped_goals=[(2.0, 1.3), (3.5, -1.4), (30.0, 2.4)],
        ped_speeds=[0.0, 0.0, 0.3],
    )
    return DigitalTwin(world, kobuki_link=tmp_path / "kobuki", hokuyo_link=tmp_path / "hokuyo")


def test_default_laser_tracks_match_the_people_and_the_robot_reaches_its_goal(tmp_path):
    twin = people_twin(tmp_path)
    stats = tmp_path / "stats.json"
    extra = ("--stats-json", str(stats), "--leg-classifier", "sim")
    with runtime_on_twin(twin, *extra, goal="4,0", pedestrians=None) as run:
        wait_for(
            lambda: any(e.get("reason") == "goal_reached" for e in list(run.events)),
            60,
            "the robot to reach its goal",
        )
        code, err = run.terminate()
    assert code == 0 and "Traceback" not in err, err
    x, y, _ = twin.pose()
    assert math.hypot(x - 4.0, y) < 0.5

    wanted = matched = false = 0
    assert {(m["source"], m["frame"]) for m, _, _ in run.tracked} == {("laser", "odom")}
    for message, people, (rx, ry, _) in run.tracked[10:]:  # the first second confirms tracks
        tracks = np.array([[t["x"], t["y"]] for t in message["tracks"]]).reshape(-1, 2)
        near = people[np.hypot(people[:, 0] - rx, people[:, 1] - ry) <= RANGE_M]
        wanted += len(near)
        if len(tracks):
            matched += int((distances(near, tracks).min(1, initial=np.inf) <= MATCH_M).sum())
            false += int((distances(people, tracks).min(0) > FALSE_M).sum())
    recall = matched / max(wanted, 1)
    false_rate = false / max(len(run.tracked) - 10, 1)
    print(
        f"twin, default --pedestrians: recall {recall:.3f} of {wanted} person-messages within "
        f"{RANGE_M} m, {false_rate:.3f} false tracks per message"
    )
    assert wanted > 50
    # People in the open, two standing, one at a stroll: it measured 1.0 and no false tracks
    # on a 2-core machine at load average 7, 0.88 at load average 12 (runtime and twin starved).
    assert recall >= 0.8 and false_rate <= 0.2
    report = json.loads(stats.read_text())
    assert report["perception"]["scans"] > 100 and report["perception"]["tracks_born"] >= 3
