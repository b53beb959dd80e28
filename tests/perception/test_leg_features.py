"""The context features of the leg classifier and the out-of-fold threshold rule of
`sli-train legs`."""

from __future__ import annotations

import numpy as np

from sli.perception.features import FEATURE_NAMES, MAX_NEIGHBOUR_M, beam_spacing, cluster_features
from sli.perception.segmentation import Segmenter
from sli.train.legs import fold_blocks, out_of_fold_probabilities, threshold_at

LEG_RADIUS = 0.06


def scan_of_discs(centres, spacing_deg=0.25, radius=LEG_RADIUS):
    """Exact ranges of a 270° scan that sees only discs (no return elsewhere)."""
    angles = np.radians(np.arange(-135.0, 135.0 + 1e-9, spacing_deg))
    ux, uy = np.cos(angles), np.sin(angles)
    ranges = np.full(len(angles), np.inf)
    for cx, cy in centres:
        along = ux * cx + uy * cy
        perp2 = cx * cx + cy * cy - along * along
        hit = (perp2 < radius**2) & (along > 0)
        near = along - np.sqrt(np.maximum(radius**2 - perp2, 0.0))
        ranges = np.where(hit, np.minimum(ranges, near), ranges)
    return ranges, angles


def features_of(centres, spacing_deg=0.25):
    ranges, angles = scan_of_discs(centres, spacing_deg)
    clusters = Segmenter()(ranges, angles)
    return dict(zip(FEATURE_NAMES, cluster_features(clusters, angles).T, strict=True))


def test_a_leg_beside_another_leg_sized_cluster_sees_it_and_a_lone_leg_does_not():
    pair = features_of([(2.0, 0.15), (2.0, -0.15)])
    alone = features_of([(2.0, 0.15)])
    assert len(pair["width"]) == 2 and len(alone["width"]) == 1
    # The centroids of the two visible arcs lie 0.3 m apart; each is the other's neighbour.
    assert np.allclose(pair["neighbour_distance"], 0.3, atol=0.01)
    assert np.allclose(pair["neighbour_width"], pair["width"][::-1])
    assert np.all(pair["neighbour2_distance"] == MAX_NEIGHBOUR_M)  # no third cluster
    assert alone["neighbour_distance"][0] == alone["neighbour2_distance"][0] == MAX_NEIGHBOUR_M
    assert alone["neighbour_width"][0] == 0.0
    # A wall is not leg-sized: it is nobody's neighbour, though it has neighbours itself.
    wall_and_leg = features_of([(2.0, 0.15), *((3.0, y) for y in np.arange(-1.0, 1.0, 0.05))])
    wall = np.argmax(wall_and_leg["width"])
    leg = 1 - wall
    assert wall_and_leg["neighbour_distance"][leg] == MAX_NEIGHBOUR_M
    assert wall_and_leg["neighbour_distance"][wall] < 1.5


def test_the_second_neighbour_and_the_cap():
    three = features_of([(2.0, 0.15), (2.0, -0.15), (2.0, -0.75)])
    order = np.argsort(three["neighbour_distance"])
    assert np.allclose(np.sort(three["neighbour_distance"]), [0.3, 0.3, 0.6], atol=0.03)
    assert np.allclose(three["neighbour2_distance"][order[-1]], 0.9, atol=0.03)
    far = features_of([(2.0, 2.0), (2.0, -2.0)])  # 4 m apart: beyond the cap
    assert np.all(far["neighbour_distance"] == MAX_NEIGHBOUR_M)
    assert np.all(far["neighbour_width"] == 0)


def test_beam_counts_follow_the_scan_geometry():
    fine = features_of([(2.0, 0.0)], spacing_deg=0.25)
    coarse = features_of([(2.0, 0.0)], spacing_deg=0.5)
    assert np.isclose(beam_spacing(np.radians([0.0, 0.5, 1.0])), np.radians(0.5))
    # The same leg: the same width, half the points and half the expected beams.
    assert np.isclose(fine["width"][0], coarse["width"][0], rtol=0.05)
    assert np.isclose(fine["expected_beams"][0], 2 * coarse["expected_beams"][0], rtol=0.1)
    assert abs(fine["points"][0] - 2 * coarse["points"][0]) <= 2
    # A solid arc gets about the beams its width spans.
    assert abs(fine["expected_beams"][0] - (fine["points"][0] - 1)) < 1.5


def test_a_scan_at_the_cluster_cap_gets_finite_features():
    angles = np.linspace(-np.pi, np.pi, 4000, endpoint=False)
    ranges = np.where(np.arange(4000) % 8 < 4, 1.0 + (np.arange(4000) // 8) % 5, np.nan)
    clusters = Segmenter()(ranges, angles)
    assert len(clusters) == 256 and clusters.dropped > 0
    features = cluster_features(clusters, angles)
    assert features.shape == (256, len(FEATURE_NAMES)) and np.isfinite(features).all()


class Memoriser:
    """Scores the clusters it was trained on 0.01 and every other one 0.9."""

    def __init__(self, seen: np.ndarray) -> None:
        self.seen = set(seen[:, 0].tolist())

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        return np.array([0.01 if f in self.seen else 0.9 for f in features[:, 0]])


def test_fold_blocks_are_contiguous_and_cover_every_scan():
    blocks = fold_blocks(912, 5)
    assert len(blocks) == 5 and [b.start for b in blocks] == [0, 182, 365, 547, 730]
    assert [i for b in blocks for i in b] == list(range(912))
    assert fold_blocks(3, 5) == [range(0, 1), range(1, 2), range(2, 3)]


def test_the_out_of_fold_threshold_holds_on_negatives_the_model_never_saw():
    # 50 negative scans of one cluster each, every cluster distinct: a model that memorises its
    # training negatives scores them all 0.01 in-sample, so the in-sample rule picks a threshold
    # that lets every unseen negative through. Out of fold, each block is scored by a model that
    # did not see it, like held-out scans are.
    negatives = [np.array([[float(i), 0.0]]) for i in range(50)]
    fits = []

    def fit(kept):
        fits.append(kept)
        return Memoriser(kept)

    everything = np.concatenate(negatives)
    in_sample = threshold_at(fit(everything).probabilities(everything), len(negatives))
    oof = out_of_fold_probabilities(fit, negatives, 5)
    assert len(fits) == 6 and all(len(kept) == 40 for kept in fits[1:])
    assert np.all(oof == 0.9)
    oof_threshold = threshold_at(oof, len(negatives))
    unseen = Memoriser(everything).probabilities(np.array([[100.0 + i, 0.0] for i in range(50)]))
    assert (unseen >= in_sample).mean() == 1.0  # one false leg per scan
    assert (unseen >= oof_threshold).mean() <= 0.3  # the target
