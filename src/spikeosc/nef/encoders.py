"""Encoder selection: random unit vectors, or L1 basis pursuit over a larger candidate pool.

Basis pursuit (the paper: "encoding vectors were chosen using L1 basis-pursuit"): draw M > N
candidate neurons, each with its own mismatch and a random encoder; regress the pool's
sub-functions on the candidates' rates with a penalty that zeroes whole rows of the decoder
matrix at once (group lasso across outputs, scikit-learn's MultiTaskLasso); keep the N candidates
whose decoder rows are largest. The L2 decoders are then solved on the kept neurons alone.
"""

from __future__ import annotations

import warnings

import numpy as np


def random_encoders(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """n unit vectors uniform on the sphere in d dimensions, (n, d)."""
    e = rng.standard_normal((n, d))
    norm = np.linalg.norm(e, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    return e / norm


def basis_pursuit_select(A: np.ndarray, Y: np.ndarray, n_keep: int, alpha_ratio: float = 2e-3,
                         max_iter: int = 3000, tol: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the n_keep candidates (columns of A) with the largest group-lasso rows.

    A (points x M) candidate rates, Y (points x outputs) targets. Columns of A are standardized
    and outputs scaled by their range before the fit, so a row's norm is that neuron's share
    of the fit rather than an artefact of its rate scale. alpha = alpha_ratio * alpha_max, where
    alpha_max is the smallest penalty that zeroes every row. Rows still tied at zero (silent
    candidates, or a penalty too strong) are ranked by their correlation with the targets.
    Returns (indices, row norms of all candidates).
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import MultiTaskLasso

    A = np.asarray(A, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    mu = A.mean(axis=0)
    sd = A.std(axis=0)
    live = sd > 0
    # standardized in place, in the column order the coordinate descent reads (no copy there)
    Z = np.empty(A.shape, order="F")
    np.subtract(A, mu, out=Z)
    np.divide(Z, np.where(live, sd, 1.0), out=Z)
    Z[:, ~live] = 0.0
    ys = np.ptp(Y, axis=0)
    ys[ys == 0] = 1.0
    Yc = (Y - Y.mean(axis=0)) / ys
    n = A.shape[0]
    corr = np.linalg.norm(Z.T @ Yc, axis=1) / n
    alpha_max = np.max(corr)
    if alpha_max == 0:
        alpha_max = 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        fit = MultiTaskLasso(alpha=alpha_ratio * alpha_max, fit_intercept=False,
                             max_iter=max_iter, tol=tol).fit(Z, Yc)
    rows = np.linalg.norm(fit.coef_.T, axis=1)
    # lexicographic: group-lasso row norm first, then correlation to break ties at zero
    order = np.lexsort((-corr, -rows))
    keep = np.sort(order[:n_keep])
    return keep, rows
