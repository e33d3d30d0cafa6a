"""Decoder solvers: d = argmin ||A d - y||^2 + lambda ||d||^2 (the paper's eq. 3).

Regularization is stated as in Nengo: `reg` is the noise level as a fraction of the largest
firing rate in A, and the ridge term is lambda = n_points * (reg * max(A))^2. That makes one
`reg` value mean the same thing whatever the number of points or the rate scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

DEFAULT_REGS = (3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def ridge_lambda(A: np.ndarray, reg: float) -> float:
    """The ridge weight lambda for noise level `reg` (fraction of max rate)."""
    return A.shape[0] * (reg * float(np.max(A))) ** 2


@dataclass(frozen=True)
class LstsqL2:
    """Regularized least squares through the normal equations (Cholesky), called as solver(A, Y)."""

    reg: float = 0.1

    def __call__(self, A: np.ndarray, Y: np.ndarray) -> np.ndarray:
        A = np.asarray(A, dtype=float)
        Y = np.asarray(Y, dtype=float)
        G = A.T @ A
        G[np.diag_indices_from(G)] += ridge_lambda(A, self.reg)
        try:
            return scipy.linalg.cho_solve(scipy.linalg.cho_factor(G, lower=False), A.T @ Y)
        except np.linalg.LinAlgError:
            # all-silent pools make G singular at reg = 0; lstsq still gives the minimum-norm fit
            return np.linalg.lstsq(G, A.T @ Y, rcond=None)[0]


def spike_noise_var(A: np.ndarray, d: np.ndarray, t_avg: float, mode: str = "probabilistic") -> np.ndarray:
    """Predicted variance (n_out,) of the decoded outputs from spiking, averaged over the mesh.

    Output spikes are treated as shot noise (Campbell's theorem) seen through an averaging
    window of `t_avg` seconds (an exponential filter of time constant t_avg has integral of
    h^2 equal to 1 / (2 t_avg)). Probabilistic 8-bit decoding: each neuron spike makes an output
    spike of size s_j = max_i |d_ij| (times 256/255) with probability p_ij = |d_ij| / s_j, a
    Bernoulli mark of variance s_j^2 p_ij (1 - p_ij), so the variance is
    s_j sum_i a_i |d_ij| (1 - p_ij) / (2 t_avg): it grows with the LARGEST decoder, which is why
    ridge regularization matters so much more on the chip than with float weights. Exact or
    quantized weights: sum_i a_i d_ij^2 / (2 t_avg) (a Poisson bound; regular spike trains do
    far better). The regular part of each thinned train is left out (it is small for rates
    well above 1 / t_avg); tests/test_decoder_noise.py checks the formula against the runtime.
    """
    rate = np.mean(A, axis=0)  # (N,) mean rate over the mesh [Hz]
    if mode == "probabilistic":
        s = np.max(np.abs(d), axis=0) * 256.0 / 255.0
        s_safe = np.where(s > 0, s, 1.0)
        return s * (rate @ (np.abs(d) * (1.0 - np.abs(d) / s_safe))) / (2.0 * t_avg)
    return (rate @ d**2) / (2.0 * t_avg)


def choose_reg(A: np.ndarray, Y: np.ndarray, regs=DEFAULT_REGS, folds: int = 5,
               rng: np.random.Generator | None = None, noise_t_avg: float | None = None,
               noise_mode: str = "probabilistic") -> tuple[float, np.ndarray]:
    """Pick `reg` by k-fold validation on held-out rows of (A, Y); returns (reg, mean errors).

    The error per fold is the RMSE over all outputs after scaling each output by its range, so
    outputs of different size count equally. With `noise_t_avg`, the predicted spike-noise
    variance of the decoders (`spike_noise_var`, same range scaling) is added to the held-out
    mean squared error, so the choice trades static accuracy against the noise the decoders
    inject through the given decoder mode and averaging time.
    """
    rng = rng or np.random.default_rng(0)
    A = np.asarray(A, dtype=float)
    Y = np.asarray(Y, dtype=float)
    scale = np.ptp(Y, axis=0)
    scale[scale == 0] = 1.0
    Ys = Y / scale
    idx = rng.permutation(A.shape[0])
    parts = np.array_split(idx, folds)
    # each fold's normal equations are the whole set's less its held-out rows (a fifth of the
    # work of forming them from the training rows; equal to rounding)
    G_all = A.T @ A
    b_all = A.T @ Ys
    errs = np.zeros(len(regs))
    for k in range(folds):
        test = parts[k]
        train = np.concatenate([parts[j] for j in range(folds) if j != k])
        At, Ae = A[train], A[test]
        G = G_all - Ae.T @ Ae
        b = b_all - Ae.T @ Ys[test]
        amax = float(np.max(At)) if At.size else 0.0
        for r, reg in enumerate(regs):
            Gr = G.copy()
            Gr[np.diag_indices_from(Gr)] += At.shape[0] * (reg * amax) ** 2
            try:
                d = scipy.linalg.cho_solve(scipy.linalg.cho_factor(Gr), b)
            except np.linalg.LinAlgError:
                d = np.linalg.lstsq(Gr, b, rcond=None)[0]
            mse = np.mean((Ae @ d - Ys[test]) ** 2)
            if noise_t_avg is not None:
                mse += np.mean(spike_noise_var(At, d, noise_t_avg, noise_mode))
            errs[r] += np.sqrt(mse)
    errs /= folds
    return float(regs[int(np.argmin(errs))]), errs
