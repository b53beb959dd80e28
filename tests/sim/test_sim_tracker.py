"""The simulated pedestrian tracker: truth by default; latency, dropouts, noise and range."""

import dataclasses

import numpy as np
import pytest

from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world

WALKER = {"ped_pos": [(0.0, 3.0), (6.0, -3.0)], "ped_goals": [(10.0, 3.0), (6.0, -3.0)]}


def _world(**changes):
    params = dataclasses.replace(SimParams(), **changes)
    return custom_world((0.0, 0.0, 0.0), (50.0, 0.0), params=params, **WALKER)


def test_ideal_tracker_reports_the_truth():
    w = _world()
    for _ in range(15):
        w.step(0.0, 0.0)
    stamp, ids, pos, vel = w.tracks()
    assert stamp == pytest.approx(w.time)
    assert list(ids) == [0, 1]
    assert np.allclose(pos, w.ped_pos, rtol=0, atol=1e-12) and np.array_equal(vel, w.ped_vel)


def test_latency_reports_the_past():
    late = _world(track_latency=0.35)
    now = _world()
    positions = []
    for _ in range(20):
        now.step(0.0, 0.0)
        late.step(0.0, 0.0)
        positions.append(now.ped_pos[0].copy())
    stamp, _, pos, _ = late.tracks()
    assert stamp == pytest.approx(late.time - 0.35)
    # 0.35 s ago lies between the states recorded 0.4 s and 0.3 s ago.
    assert positions[-5][0] < pos[0, 0] < positions[-4][0]
    assert pos[0, 0] < late.ped_pos[0, 0] - 0.2


def test_dropouts_and_range():
    w = _world(track_dropout=0.5)
    counts = []
    for _ in range(200):
        w.step(0.0, 0.0)
        counts.append(len(w.tracks()[1]))
    assert 0.35 < np.mean(counts) / 2 < 0.65
    near_only = _world(track_range=4.0)
    _, ids, _, _ = near_only.tracks()
    assert list(ids) == [0]  # the standing pedestrian is 6.7 m away


def test_noise_has_the_configured_spread():
    w = _world(track_noise_pos=0.1, track_noise_vel=0.2)
    errors_p, errors_v = [], []
    for _ in range(150):
        w.step(0.0, 0.0)
        _, _, pos, vel = w.tracks()
        errors_p.append(pos - w.ped_pos)
        errors_v.append(vel - w.ped_vel)
    assert np.std(errors_p) == pytest.approx(0.1, rel=0.2)
    assert np.std(errors_v) == pytest.approx(0.2, rel=0.2)
