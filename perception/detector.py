"""Legs in one scan: segmentation, features, classifier (laser frame)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sli.perception.classifier import LegScorer, load_classifier
from sli.perception.features import cluster_features
from sli.perception.segmentation import Segmenter


@dataclass(frozen=True)
class Legs:
    positions: np.ndarray  # [n, 2] laser frame, cluster centroids
    probabilities: np.ndarray  # [n]
    clusters: int  # clusters classified
    dropped: int  # clusters left out by the segmentation cap


class LegDetector:
    def __init__(self, classifier: LegScorer | None = None, segmenter: Segmenter | None = None):
        self.classifier: LegScorer = classifier or load_classifier("real")
        self.segmenter = segmenter or Segmenter()

    def __call__(self, ranges: np.ndarray, angles: np.ndarray) -> Legs:
        clusters = self.segmenter(ranges, angles)
        prob = self.classifier.probabilities(cluster_features(clusters, angles))
        leg = prob >= self.classifier.threshold
        return Legs(clusters.centroids[leg], prob[leg], len(clusters), clusters.dropped)
