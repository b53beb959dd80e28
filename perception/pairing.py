"""People from legs: the closest legs pair up, greedily, within a stride; a leg left over is a
person whose other leg is hidden (or merged into the same cluster)."""

from __future__ import annotations

import numpy as np

DEFAULT_MAX_PAIR_M = 0.5  # centre-to-centre distance of a person's two legs in mid stride


def pair_legs(
    legs: np.ndarray, max_pair: float = DEFAULT_MAX_PAIR_M
) -> tuple[np.ndarray, np.ndarray]:
    """Person positions [p, 2] (a pair's midpoint or a lone leg) from leg positions [n, 2], and
    whether each came from two legs [p]."""
    n = len(legs)
    if n < 2:
        return np.asarray(legs, np.float64).reshape(n, 2), np.zeros(n, bool)
    d = np.hypot(*(legs[:, None, :] - legs[None, :, :]).transpose(2, 0, 1))
    i, j = np.triu_indices(n, 1)
    close = d[i, j] <= max_pair
    i, j = i[close], j[close]
    order = np.argsort(d[i, j], kind="stable")
    used = np.zeros(n, bool)
    people, paired = [], []
    for a, b in zip(i[order].tolist(), j[order].tolist(), strict=True):
        if not (used[a] or used[b]):
            used[a] = used[b] = True
            people.append((legs[a] + legs[b]) / 2.0)
            paired.append(True)
    for a in np.flatnonzero(~used).tolist():
        people.append(legs[a])
        paired.append(False)
    return np.array(people, np.float64).reshape(-1, 2), np.array(paired, bool)
