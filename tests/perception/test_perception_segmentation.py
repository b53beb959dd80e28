"""Segmentation and detection on real geometry and on hostile scans."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sli.perception.detector import LegDetector
from sli.perception.pipeline import PeoplePerception
from sli.perception.segmentation import Segmenter
from sli.sim.laser import Laser
from sli.sim.params import SimParams


@pytest.mark.parametrize(
    "beams,fov", [(1081, 270.0), (682, 240.0), (512, 180.0), (768, 270.0 - 0.35)]
)
def test_two_posts_cut_a_wall_into_five_clusters_on_every_geometry(beams, fov):
    laser = Laser(SimParams(laser_beams=beams, laser_fov=math.radians(fov), laser_noise=0.0))
    posts = np.array([[1.5, 0.5, 0.08], [1.5, -0.5, 0.08]])
    wall = np.array([[3.0, -4.0, 3.0, 4.0]])
    ranges = laser.scan(np.zeros(3), posts, wall, no_return=np.inf)
    clusters = Segmenter()(ranges, laser.angles)
    assert len(clusters) == 5  # wall, post, wall between the shadows, post, wall
    c = clusters.centroids
    near = np.hypot(c[:, 0], c[:, 1]) < 2.0
    assert near.tolist() == [False, True, False, True, False]
    # the posts' centroids lie on their visible arcs, in front of their centres
    assert np.allclose(np.sort(c[near, 1]), [-0.5, 0.5], atol=0.06)


def test_jump_distance_splits_and_invalid_beams_do_not():
    angles = np.linspace(-0.2, 0.2, 41)
    ranges = np.full(41, 2.0)
    ranges[20] = np.nan  # one invalid beam inside a surface: still one cluster
    assert len(Segmenter()(ranges, angles)) == 1
    ranges[20:] = 3.0  # a 1 m step in range: two clusters
    assert len(Segmenter()(ranges, angles)) == 2


@pytest.mark.parametrize(
    "ranges",
    [
        np.full(1081, np.nan),
        np.full(1081, np.inf),
        np.full(1081, -1.0),
        np.zeros(0),
        np.array([np.nan, np.inf, -np.inf, 0.0, 1e30]),
    ],
    ids=["nan", "no-return", "invalid", "zero-beams", "mixed"],
)
def test_degenerate_scans_give_no_legs_and_no_error(ranges):
    angles = np.linspace(-2.3, 2.3, len(ranges))
    perception = PeoplePerception()
    frame = perception.update(ranges, angles, 0.0, (0.0, 0.0, 0.0))
    assert len(frame.legs.positions) == 0 and len(frame.tracks.ids) == 0


def test_ten_thousand_clusters_are_capped_and_counted():
    n = 40_000
    angles = np.linspace(-math.pi, math.pi, n)
    ranges = np.where((np.arange(n) // 4) % 2 == 0, 2.0, 6.0) + 0.001 * np.arange(n) % 0.01
    segmenter = Segmenter()
    clusters = segmenter(ranges, angles)
    assert len(clusters) == segmenter.max_clusters
    assert clusters.dropped >= 9_000
    perception = PeoplePerception(LegDetector(segmenter=segmenter))
    start = time.perf_counter()
    perception.update(ranges, angles, 0.0)
    assert time.perf_counter() - start < 5.0  # bounded, not a timing claim: a hang guard
    assert perception.stats.capped_scans == 1
    assert perception.stats.dropped_clusters == clusters.dropped


def test_mismatched_angles_are_refused_with_a_message():
    with pytest.raises(ValueError, match="ranges but"):
        Segmenter()(np.ones(10), np.ones(9))
