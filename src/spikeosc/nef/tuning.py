"""Tuning: the response matrix A (points x neurons) of a pool, measured or in closed form.

`measured` does what the paper did on the chip: hold the pool's input at one point, let the
neurons settle, count spikes over a window. Every (point, neuron) pair is an independent copy of
the neuron, so all points and neurons of a pool run at once in one compiled, thread-parallel
loop over points. The QIF copies are fed through the encoder-FPGA spike generator
(`spikeosc.signal.encoding`) and the same per-neuron dynamics as the runtime kernel
(`qif_block`), so the measured rates carry the input spike noise and the conductance
fluctuations the runtime will see. The LIF takes its current directly, as in Nengo.

Defaults: dt = 0.5 ms, settle 10 ms, count window 80 ms per point (rates in steps of 12.5 Hz).
On the chip the points are sequential, so a 10^3 mesh at 0.09 s per point takes 1.5 min, in line
with the paper's 2-3 min. Synaptic conductances start at their mean value for the point (what a
preceding point of a slow sweep would leave behind), voltages and input phases at random, so
10 ms (two synaptic time constants) settles them; longer windows (20 ms + 100 ms) change the
Neurobot decode errors by < 0.1 % of range.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from spikeosc.nef.neurons import LIF, NeurogridQIF, lif_step, qif_block, qif_constants
from spikeosc.signal.encoding import POISSON, _poisson, _uniform, mode_code

DEFAULT_DT = 5e-4
DEFAULT_SETTLE = 0.01
DEFAULT_WINDOW = 0.08


@njit(cache=True, inline="always")
def _splitmix(z):
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    if z == np.uint64(0):
        z = np.uint64(1)
    return z


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _measure_qif(U, x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th,
                 dt, n_settle, n_count, mode, seed, out):
    M, N = U.shape
    ae, je, ai, ji, inv2tau = qif_constants(w_e, w_i, tau_e, tau_i, tau_m, dt)
    for m in prange(M):
        x = np.empty(N)
        ge = np.empty(N)
        gi = np.empty(N)
        refr = np.zeros(N)
        pe = np.empty(N)
        pi = np.empty(N)
        rs = np.empty(N, dtype=np.uint64)
        re = np.empty(N)
        ri = np.empty(N)
        ne = np.empty(N)
        ni = np.empty(N)
        spk = np.empty(N)
        s_y = np.empty(N)
        s_D = np.empty(N)
        s_t = np.empty(N)
        cnt = np.zeros(N)
        base = np.uint64(seed) * np.uint64(0x100000001B3) + np.uint64(m) * np.uint64(N)
        for i in range(N):
            rs[i] = _splitmix(base + np.uint64(i))
            u = U[m, i]
            re[i] = u if u > 0.0 else 0.0
            ri[i] = -u if u < 0.0 else 0.0
            ge[i] = w_e[i] * re[i]
            gi[i] = w_i[i] * ri[i]
            pe[i] = _uniform(rs, i)
            pi[i] = _uniform(rs, i)
            x[i] = x_reset[i] + (x_th[i] - x_reset[i]) * 0.1 * _uniform(rs, i)
        for k in range(n_settle + n_count):
            if mode == POISSON:
                for i in range(N):
                    ne[i] = _poisson(re[i] * dt, rs, i)
                    ni[i] = _poisson(ri[i] * dt, rs, i)
            else:
                # the FPGA's accumulate-and-fire generator, as in encode_step
                for i in range(N):
                    p = pe[i] + re[i] * dt
                    f = math.floor(p)
                    pe[i] = p - f
                    ne[i] = f
                    p = pi[i] + ri[i] * dt
                    f = math.floor(p)
                    pi[i] = p - f
                    ni[i] = f
            qif_block(x, ge, gi, refr, ne, ni, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
                      tau_ref, x_reset, x_th, dt, spk, s_y, s_D, s_t)
            if k >= n_settle:
                for i in range(N):
                    cnt[i] += spk[i]
        for i in range(N):
            out[m, i] = cnt[i] / (n_count * dt)


@njit(cache=True, parallel=True, nogil=True)
def _measure_lif(J, tau_rc, tau_ref, dt, n_settle, n_count, seed, out):
    M, N = J.shape
    for m in prange(M):
        v = np.empty(N)
        refr = np.zeros(N)
        spk = np.zeros(N)
        cnt = np.zeros(N)
        rs = np.empty(N, dtype=np.uint64)
        base = np.uint64(seed) * np.uint64(0x100000001B3) + np.uint64(m) * np.uint64(N)
        for i in range(N):
            rs[i] = _splitmix(base + np.uint64(i))
            v[i] = _uniform(rs, i)
        for k in range(n_settle + n_count):
            lif_step(v, refr, J[m], tau_rc, tau_ref, dt, spk)
            if k >= n_settle:
                for i in range(N):
                    cnt[i] += spk[i]
        for i in range(N):
            out[m, i] = cnt[i] / (n_count * dt)


def pool_drive(model, encoders: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Drive u (points x neurons) of a pool with unit `encoders` (N, d) at scaled inputs S (P, d)."""
    S = np.atleast_2d(np.asarray(S, dtype=float))
    return model.drive(S @ np.asarray(encoders, dtype=float).T, S.shape[1])


def analytic_rates(model, params: dict[str, np.ndarray], U: np.ndarray) -> np.ndarray:
    """Closed-form steady-state rates [Hz] for drive U (..., N)."""
    return model.rates(U, params)


def measured_rates(model, params: dict[str, np.ndarray], U: np.ndarray, *, dt: float = DEFAULT_DT,
                   t_settle: float = DEFAULT_SETTLE, t_window: float = DEFAULT_WINDOW,
                   input_mode: str | int = "deterministic", seed: int = 0) -> np.ndarray:
    """Spike-count rates [Hz] of every neuron at every point of drive U (P, N), simulated.

    Each point is held for t_settle + t_window and the spikes in the window are counted, so the
    rates are multiples of 1 / t_window. `seed` fixes the initial voltages, input phases and, in
    Poisson mode, the input spikes.
    """
    U = np.ascontiguousarray(np.atleast_2d(U), dtype=np.float64)
    n_settle = int(round(t_settle / dt))
    n_count = int(round(t_window / dt))
    if n_count < 1:
        raise ValueError(f"count window {t_window!r} s is shorter than the step {dt!r} s")
    out = np.empty_like(U)
    seed = int(seed) % (2**63)
    if isinstance(model, NeurogridQIF):
        if dt > float(np.min(params["tau_ref"])):
            raise ValueError(f"tuning step {dt} s exceeds the shortest refractory period")
        _measure_qif(U, *model.kernel_params(params), float(dt), n_settle, n_count,
                     mode_code(input_mode), seed, out)
    elif isinstance(model, LIF):
        J = np.ascontiguousarray(model.current(U, params))
        _measure_lif(J, *model.kernel_params(params), float(dt), n_settle, n_count, seed, out)
    else:
        raise TypeError(f"no tuning measurement for {type(model).__name__}")
    return out


def response_matrix(model, params, encoders, S, tuning: str = "measured", seed: int = 0,
                    **kwargs) -> np.ndarray:
    """A (points x neurons) at scaled inputs S, by `tuning` in {'measured', 'analytic'}."""
    U = pool_drive(model, encoders, S)
    if tuning == "analytic":
        return analytic_rates(model, params, U)
    if tuning == "measured":
        return measured_rates(model, params, U, seed=seed, **kwargs)
    raise ValueError(f"unknown tuning {tuning!r}; expected 'measured' or 'analytic'")


def mesh(d: int, n: int = 10) -> np.ndarray:
    """The n^d grid over [-1, 1]^d in scaled units, (n^d, d), last axis varying fastest."""
    g = np.linspace(-1.0, 1.0, n)
    return np.stack(np.meshgrid(*([g] * d), indexing="ij"), axis=-1).reshape(-1, d)
