"""People from legs: the closest legs pair up, greedily, within a stride; a leg left over is a
person whose other leg is hidden (or merged into the same cluster)."""

from __future__ import annotations

import numpy as np

from sli.perception.geometry import pair_distances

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
    i, j, d = pair_distances(legs)
    close = (d <= max_pair).nonzero()[0]
    order = close[d[close].argsort(kind="stable")]  # nearest first; ties in row order
    # A handful of candidate pairs per scan: a plain loop over them is the cheapest greedy pass.
    used = [False] * n
    first, second = [], []
    for a, b in zip(i[order].tolist(), j[order].tolist(), strict=True):
        if not (used[a] or used[b]):
            used[a] = used[b] = True
            first.append(a)
            second.append(b)
    pairs = len(first)
    # Every leg once: the first legs of the pairs, their second legs, the lone ones.
    picked = legs.take(first + second + [k for k in range(n) if not used[k]], axis=0)
    people = picked[pairs:]
    people[:pairs] += picked[:pairs]
    people[:pairs] /= 2.0
    return people, np.arange(len(people)) < pairs
