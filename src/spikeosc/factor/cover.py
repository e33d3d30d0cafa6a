"""Exact minimum cover of the terms' supports by input subsets of size <= k (pool domains).

Only unions of supports are candidates: shrinking any domain of an optimal cover to the union of
the supports it contains keeps it a cover and never grows its mesh, so nothing better is lost.
The objective is lexicographic and each level is solved exactly with scipy.optimize.milp:
  1. fewest domains;
  2. among those, smallest total mesh sum(n^|D|);
  3. among those, the lexicographically first cover in the candidate order (size, then input
     indices), found by fixing candidates one at a time and re-solving. The solver's own choice
     between equal optima is therefore never what decides the result.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp


def candidate_domains(supports: list[tuple[int, ...]], max_dim: int) -> list[tuple[int, ...]]:
    base = {frozenset(s) for s in supports}
    found = set(base)
    frontier = list(base)
    while frontier:
        nxt = []
        for c in frontier:
            for s in base:
                u = c | s
                if len(u) <= max_dim and u not in found:
                    found.add(u)
                    nxt.append(u)
        frontier = nxt
    return sorted((tuple(sorted(c)) for c in found), key=lambda c: (len(c), c))


def _solve(cost, A, lo, hi, fix_lo, fix_hi):
    res = milp(
        c=cost,
        constraints=[LinearConstraint(A, lo, hi)],
        integrality=np.ones(len(cost)),
        bounds=Bounds(fix_lo, fix_hi),
    )
    if res.status != 0 or res.x is None:
        return None
    return np.round(res.x).astype(int)


def minimum_cover(
    supports: list[tuple[int, ...]], max_dim: int, n_mesh: int
) -> list[tuple[int, ...]]:
    """Domains (tuples of input indices) of the optimal cover, in candidate order.

    Every support must already have at most max_dim elements (the caller checks and explains).
    """
    needed = sorted({tuple(sorted(s)) for s in supports if s}, key=lambda c: (len(c), c))
    if not needed:
        return [()]
    cands = candidate_domains(needed, max_dim)
    nc = len(cands)
    cover = np.array([[set(s) <= set(c) for c in cands] for s in needed], dtype=float)
    mesh = np.array([float(n_mesh) ** len(c) for c in cands])
    ones = np.ones(nc)
    lo_b, hi_b = np.zeros(nc), np.ones(nc)

    x = _solve(ones, cover, 1.0, np.inf, lo_b, hi_b)
    count = int(x.sum())
    A2 = np.vstack([cover, ones])
    lo2 = np.r_[np.ones(len(needed)), count]
    hi2 = np.r_[np.full(len(needed), np.inf), count]
    x = _solve(mesh, A2, lo2, hi2, lo_b, hi_b)
    total = float(mesh @ x)

    # Level 3: the first feasible optimal cover in candidate order.
    A3 = np.vstack([A2, mesh])
    lo3 = np.r_[lo2, total - 0.5]
    hi3 = np.r_[hi2, total + 0.5]
    fix_lo, fix_hi = lo_b.copy(), hi_b.copy()
    for i in range(nc):
        if fix_lo.sum() == count:
            break
        if x[i] == 1:
            fix_lo[i] = 1.0
            continue
        fix_lo[i] = 1.0
        trial = _solve(np.zeros(nc), A3, lo3, hi3, fix_lo, fix_hi)
        if trial is None:
            fix_lo[i], fix_hi[i] = 0.0, 0.0
        else:
            x = trial
    chosen = [cands[i] for i in range(nc) if fix_lo[i] == 1.0]
    assert len(chosen) == count
    return chosen
