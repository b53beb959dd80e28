"""Labelled laser clusters for the leg classifier: real annotated scans and simulated legs.

Real data (ROS 1 bags of the leg_tracker project, read with `rosbags`): in a positive bag each
`/training_scan` follows the `/leg_cluster_positions` that annotate its leg clusters (laser
frame); the clusters nearest those positions are legs, every other cluster is left out because
legs outside the annotation box were not labelled. In the negative bag every cluster of every
scan topic is a non-leg.

Simulated data: scans of `random` scenario worlds (the two-leg pedestrian model); a cluster
whose centroid lies on a pedestrian's leg is a leg, one far from every pedestrian is not, the
ones in between (a cluster that spans a leg and something else) are left out.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sli.drivers.importers import LASER_SCAN_TYPES, scan_from_ros
from sli.perception.features import cluster_features
from sli.perception.segmentation import Segmenter

LABEL_MATCH_M = 0.15  # an annotated leg and a cluster centroid this close are the same leg


@dataclass(frozen=True)
class AnnotatedScan:
    ranges: np.ndarray  # float32 [n], NaN invalid, +inf no return
    angles: np.ndarray  # float32 [n]
    legs: np.ndarray  # [k, 2] annotated leg positions, laser frame (empty: a negative scan)


def read_positive_bag(path: Path) -> list[AnnotatedScan]:
    """Scans of a positive bag with the leg positions annotated just before each of them."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: list[AnnotatedScan] = []
    pending: np.ndarray | None = None
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        topics = ("/training_scan", "/leg_cluster_positions")
        wanted = [c for c in reader.connections if c.topic in topics]
        for conn, bag_ns, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/leg_cluster_positions":
                pending = np.array([[p.position.x, p.position.y] for p in msg.poses]).reshape(-1, 2)
            elif pending is not None:
                scan = scan_from_ros(msg, bag_ns)
                out.append(AnnotatedScan(scan.ranges, scan.angles, pending))
                pending = None
    return out


def read_negative_bag(path: Path) -> dict[str, list[AnnotatedScan]]:
    """Every scan of every LaserScan topic, by topic, in time order."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[AnnotatedScan]] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        wanted = [c for c in reader.connections if c.msgtype in LASER_SCAN_TYPES]
        for conn, bag_ns, raw in reader.messages(connections=wanted):
            scan = scan_from_ros(reader.deserialize(raw, conn.msgtype), bag_ns)
            legs = np.zeros((0, 2))
            out.setdefault(conn.topic, []).append(AnnotatedScan(scan.ranges, scan.angles, legs))
    return out


def label_real(scans: list[AnnotatedScan], segmenter: Segmenter) -> tuple[np.ndarray, np.ndarray]:
    """Features and labels of the clusters that the annotation decides: in a positive scan the
    cluster nearest each annotated leg (within LABEL_MATCH_M), in a negative scan all."""
    feats, labels = [], []
    for scan in scans:
        clusters = segmenter(scan.ranges, scan.angles)
        f = cluster_features(clusters, scan.angles)
        if not len(scan.legs):
            feats.append(f)
            labels.append(np.zeros(len(f)))
            continue
        if not len(f):
            continue
        c = clusters.centroids
        d = np.hypot(*(scan.legs[:, None] - c[None]).transpose(2, 0, 1))
        nearest = d.argmin(1)
        hit = np.unique(nearest[d[np.arange(len(d)), nearest] <= LABEL_MATCH_M])
        feats.append(f[hit])
        labels.append(np.ones(len(hit)))
    if not feats:
        return np.zeros((0, f.shape[1]), np.float32), np.zeros(0)
    return np.concatenate(feats), np.concatenate(labels)


def simulated_scans(
    seeds: range, per_world: int = 20
) -> Iterator[tuple[AnnotatedScan, np.ndarray]]:
    """Scans of `random` worlds with the robot driving, with every pedestrian's leg centres
    [2p, 2] in the laser frame. The robot turns and drives at random so that legs are seen
    from every side and distance."""
    from sli.sim.params import SimParams
    from sli.sim.scenarios import make_world

    params = SimParams()
    for seed in seeds:
        world = make_world("random", seed, params)
        rng = np.random.default_rng(seed)
        for _ in range(per_world):
            for _ in range(3):
                world.step(float(rng.uniform(0.0, 0.6)), float(rng.uniform(-0.9, 0.9)))
            x, y, yaw = world.robot[:3]
            c, s = np.cos(yaw), np.sin(yaw)
            legs = world.pedestrian_discs()[:, :2] - (x, y)
            legs = legs @ np.array([[c, -s], [s, c]])
            scan = AnnotatedScan(world.robot_scan(), world.laser_angles, legs)
            yield scan, legs


def label_simulated(
    scans: Iterator[tuple[AnnotatedScan, np.ndarray]], segmenter: Segmenter, leg_radius: float
) -> tuple[np.ndarray, np.ndarray]:
    feats, labels = [], []
    for scan, legs in scans:
        clusters = segmenter(scan.ranges, scan.angles)
        f = cluster_features(clusters, scan.angles)
        if not len(f):
            continue
        c = clusters.centroids
        if len(legs):
            d = np.hypot(*(c[:, None] - legs[None]).transpose(2, 0, 1)).min(1)
        else:
            d = np.full(len(c), np.inf)
        # On a leg: the centroid of its visible arc lies inside the disc; two merged legs of one
        # person put it between them.
        pos, neg = d <= leg_radius + 0.12, d >= 0.6
        feats += [f[pos], f[neg]]
        labels += [np.ones(pos.sum()), np.zeros(neg.sum())]
    return np.concatenate(feats), np.concatenate(labels)
