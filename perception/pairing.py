"""People from legs: the closest legs pair up, greedily, within a stride; a leg left over is a
person whose other leg is hidden (or merged into the same cluster)."""

from __future__ import annotations

import numpy as np

DEFAULT_MAX_PAIR_M = 0.5  # centre-to-centre distance of a person's two legs in mid stride


def pair_legs(
    legs: np.ndarray, max_pair: float = DEFAULT_MAX_PAIR_M
) -> tuple[np.ndarray, np.ndarray]:
    """Person positions [p, 2] (the pairs' midpoints, then the lone legs) from leg positions
    [n, 2], and whether each came from two legs [p]."""
    legs = np.asarray(legs, np.float64).reshape(-1, 2)
    n = len(legs)
    if n < 2:
        return legs.copy(), np.zeros(n, bool)
    d = np.hypot(legs[:, None, 0] - legs[None, :, 0], legs[:, None, 1] - legs[None, :, 1])
    i, j = np.nonzero(d <= max_pair)
    i, j = i[i < j], j[i < j]
    order = np.argsort(d[i, j], kind="stable")
    # A handful of candidate pairs per scan: a plain loop over them is the cheapest greedy pass.
    used = [False] * n
    first, second = [], []
    for a, b in zip(i[order].tolist(), j[order].tolist(), strict=True):
        if not (used[a] or used[b]):
            used[a] = used[b] = True
            first.append(a)
            second.append(b)
    alone = [k for k in range(n) if not used[k]]
    people = np.concatenate([(legs[first] + legs[second]) / 2.0, legs[alone]])
    return people, np.arange(len(people)) < len(first)
