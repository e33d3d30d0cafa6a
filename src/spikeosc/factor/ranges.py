"""Range of a sub-function over its domain box, for scaling decoders.

Dense sampling then polishing: the function is evaluated on a grid of about 4096 points (odd count per input) that
includes the box's corners and edges, and the best sample for the minimum and for the maximum is
refined with bounded L-BFGS-B. Every reported bound is a value the function attains in the box, so
the interval is never wider than the truth; for the smooth trigonometric-polynomial terms of these
control laws the polish makes it exact to solver tolerance unless the grid misses an extremum's
basin entirely, which a grid this fine does not for the link counts in play (checked in tests
against a much denser sample).
"""

from __future__ import annotations

import numpy as np
import sympy as sp
from scipy.optimize import minimize

GRID_POINTS = 4096


def function_range(
    expr: sp.Expr, symbols: list[sp.Symbol], box: list[tuple[float, float]]
) -> tuple[float, float]:
    if not symbols or expr.is_number:
        v = float(expr)
        return v, v
    d = len(symbols)
    f = sp.lambdify(symbols, expr, modules="numpy", docstring_limit=0)
    # Odd, so the grid holds the box centre, where cosines of symmetric joint ranges peak.
    per_dim = max(3, int(round(GRID_POINTS ** (1.0 / d))) | 1)
    axes = [np.linspace(lo, hi, per_dim) for lo, hi in box]
    grid = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    vals = np.broadcast_to(np.asarray(f(*grid.T), dtype=float), (len(grid),))

    def scalar(x, sign):
        return sign * float(f(*x))

    lo, hi = float(vals.min()), float(vals.max())
    for sign, start in ((1.0, grid[np.argmin(vals)]), (-1.0, grid[np.argmax(vals)])):
        res = minimize(scalar, start, args=(sign,), method="L-BFGS-B", bounds=box,
                       options={"ftol": 1e-13, "gtol": 1e-10})
        v = sign * float(res.fun)
        if sign > 0:
            lo = min(lo, v)
        else:
            hi = max(hi, v)
    return lo, hi
