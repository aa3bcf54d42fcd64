"""Which trials of a design search to render, and its Pareto front: pure numpy.

Objective values arrive as an (n, k) array already signed so that smaller is better
(a maximised figure negated); constraint violations as an (n, m) array, <= 0 when met.
"""

from __future__ import annotations

import numpy as np


def pareto_ranks(values: np.ndarray) -> np.ndarray:
    """Non-dominated sorting: 0 for the Pareto front, 1 for the front without it, ...

    Notes
    -----
    Deb's peeling: the front of the remaining set (the points no other remaining point
    dominates) gets the next rank and is removed, until none remain. O(n^2 k) per front;
    a study's few thousand trials take milliseconds.
    """
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    ranks = np.full(n, -1, dtype=np.int64)
    remaining = np.arange(n)
    rank = 0
    while remaining.size:
        sub = values[remaining]
        # dominated[i]: some j in the remaining set dominates i
        no_worse = np.all(sub[:, None, :] <= sub[None, :, :], axis=2)  # [j, i]
        better = np.any(sub[:, None, :] < sub[None, :, :], axis=2)
        dominated = np.any(no_worse & better, axis=0)
        ranks[remaining[~dominated]] = rank
        remaining = remaining[dominated]
        rank += 1
    return ranks


def total_violation(violations: np.ndarray) -> np.ndarray:
    """Sum of the unmet constraints' relative violations (0 where all are met)."""
    v = np.asarray(violations, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] == 0:
        return np.zeros(len(v))
    return np.clip(v, 0, None).sum(axis=1)


def promising(values: np.ndarray, violations: np.ndarray, count: int,
              positions: np.ndarray | None = None, spacing: float = 0.0) -> np.ndarray:
    """Indices of the ``count`` trials to promote, best first.

    The feasible trials by Pareto rank (ties: the first objective, then the index); then,
    when fewer than ``count`` are feasible, the infeasible ones by total violation. With
    ``positions`` (n, d), each trial's parameters scaled to [0, 1], a feasible trial
    closer than ``spacing`` to one already chosen waits until no other feasible trial is
    left (a sampler's near-copies of one design are not all rendered), and so does an
    infeasible one among the infeasible.

    Notes
    -----
    The distance is the RMS over the parameters, sqrt(sum (x_i - y_i)^2 / d): 0.1 is a
    tenth of every range, or a third of one of nine.
    """
    values = np.asarray(values, dtype=np.float64)
    bad = total_violation(violations)
    feasible = np.flatnonzero(bad == 0)
    infeasible = np.flatnonzero(bad > 0)
    first = []
    if feasible.size:
        ranks = pareto_ranks(values[feasible])
        keys = (feasible, values[feasible, 0], ranks)  # lexsort: last key first
        first = list(feasible[np.lexsort(keys)])
    then = list(infeasible[np.lexsort((infeasible, bad[infeasible]))])
    if positions is None or spacing <= 0:
        return np.asarray((first + then)[:count], dtype=np.int64)
    pos = np.asarray(positions, dtype=np.float64)
    chosen: list[int] = []
    for group in (first, then):
        spaced: list[int] = []
        for i in group:
            if all(np.sqrt(np.mean((pos[i] - pos[j]) ** 2)) >= spacing
                   for j in chosen + spaced):
                spaced.append(i)
        chosen += (spaced + [i for i in group if i not in spaced])[:count - len(chosen)]
    return np.asarray(chosen, dtype=np.int64)


def front(values: np.ndarray, feasible: np.ndarray) -> np.ndarray:
    """Indices of the feasible trials no other feasible trial dominates."""
    idx = np.flatnonzero(np.asarray(feasible, dtype=bool))
    if not idx.size:
        return idx
    return idx[pareto_ranks(np.asarray(values, dtype=np.float64)[idx]) == 0]
