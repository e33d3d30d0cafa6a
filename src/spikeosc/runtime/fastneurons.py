"""Runtime versions of the neuron step kernels, with the per-neuron constants of a fixed dt hoisted.

`spikeosc.nef.neurons.lif_step` and `qif_step` recompute exp(-dt/tau) for every neuron at every
step; at a fixed dt those factors are per-neuron constants. These kernels take them precomputed
(`lif_constants`, `qif_constants`) and otherwise evaluate the same expressions in the same order,
so their results equal the reference kernels': bitwise for LIF, and for QIF the same spikes
with voltages equal to the last bits (LLVM orders the inlined closed form slightly differently);
tests/test_runtime.py checks both. The LIF gain is the larger: off the refractory period, which is most steps, a neuron's update
is one multiply-add and a compare instead of an exp.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from spikeosc.nef.neurons import _qif_advance, _qif_time_to_threshold


@njit(cache=True)
def _decay(dt, tau):
    # numba's exp, not Python's: the two may differ in the last bit, and equality is the point
    out = np.empty_like(tau)
    for i in range(tau.shape[0]):
        out[i] = math.exp(-dt / tau[i])
    return out


def lif_constants(kernel_params: np.ndarray, dt: float) -> np.ndarray:
    """(3, N): tau_rc, tau_ref and the free-running decay exp(-dt/tau_rc)."""
    tau_rc, tau_ref = kernel_params[0], kernel_params[1]
    decay = _decay(float(dt), np.ascontiguousarray(tau_rc))
    return np.ascontiguousarray(np.vstack([tau_rc, tau_ref, decay]))


def qif_constants(kernel_params: np.ndarray, dt: float) -> np.ndarray:
    """(15, N): the 11 QIF kernel parameters, then ae, 1 - ae, ai, 1 - ai for this dt."""
    ae = _decay(float(dt), np.ascontiguousarray(kernel_params[3]))
    ai = _decay(float(dt), np.ascontiguousarray(kernel_params[4]))
    return np.ascontiguousarray(np.vstack([kernel_params, ae, 1.0 - ae, ai, 1.0 - ai]))


@njit(cache=True, nogil=True, inline="always")
def lif_step_fast(v, refr, J, tau_rc, tau_ref, decay, dt, spiked, idx):
    """`lif_step` with decay = exp(-dt/tau_rc) precomputed; same arguments otherwise.

    Also lists the neurons that spiked in idx[:count] and returns count, so the decoder visits
    only those instead of scanning every neuron.
    """
    count = 0
    for i in range(v.shape[0]):
        vi = v[i]
        Ji = J[i]
        if refr[i] <= 0.0:
            t = dt
            vn = Ji + (vi - Ji) * decay[i]
        elif refr[i] >= dt:
            # refractory all step: t = 0, exp(0) = 1 exactly, same arithmetic without the exp
            t = 0.0
            refr[i] -= dt
            vn = Ji + (vi - Ji)
        else:
            t = dt - refr[i]
            if t < 0.0:
                t = 0.0
            refr[i] -= dt
            if refr[i] < 0.0:
                refr[i] = 0.0
            vn = Ji + (vi - Ji) * math.exp(-t / tau_rc[i])
        spiked[i] = 0.0
        if vn >= 1.0:
            r = (Ji - 1.0) / (Ji - vi)
            t_after = t + tau_rc[i] * math.log(r) if r > 0.0 else 0.0
            if t_after < 0.0:
                t_after = 0.0
            spiked[i] = 1.0
            idx[count] = i
            count += 1
            vn = 0.0
            refr[i] = tau_ref[i] - t_after
            if refr[i] < 0.0:
                refr[i] = 0.0
        elif vn < 0.0:
            vn = 0.0
        v[i] = vn
    return count


_HALF_PI_SAFE = 1.2  # addition-theorem path only for angle steps well below pi/2


@njit(cache=True, inline="always")
def _qif_advance_or_fire(y, yt, D, t, tau):
    """(y after t, False) when tau dy/dt = (y^2 + 2D)/2 stays below yt for t, else (0, True).

    D > 0: y = a tan(phi), phi advances by a t / (2 tau); tan(phi + th) = (Y + T) / (1 - Y T).
    D < 0: y = -k tanh(.) below k, -k coth(.) above; tanh(A + B) likewise. A blow-up shows as
    the denominator changing sign, and tan, tanh are monotone there, so "reaches yt within t"
    is "the advanced value passes yt or blows up". |D| ~ 0 and large angle steps return
    fires=True, which sends the caller to the reference formulas.
    """
    h = t / (2.0 * tau)
    if D > 1e-12:
        a = math.sqrt(2.0 * D)
        th = a * h
        if th >= _HALF_PI_SAFE:
            return 0.0, True
        T = math.tan(th)
        Y = y / a
        den = 1.0 - Y * T
        if den <= 0.0:
            return 0.0, True
        yn = a * (Y + T) / den
        return yn, yn >= yt
    if D < -1e-12:
        k = math.sqrt(-2.0 * D)
        Tb = math.tanh(k * h)
        if y > k:
            A = -k / y  # y = -k / tanh(atanh(A) + k h)
            den = A + Tb
            if den >= 0.0:
                return 0.0, True
            yn = -k * (1.0 + A * Tb) / den
            return yn, yn >= yt
        if y > -k:
            A = -y / k  # y = -k tanh(atanh(A) + k h), settles towards -k, never fires
            return -k * (A + Tb) / (1.0 + A * Tb), False
        return 0.0, True  # below -k: rare (strong inhibition); use the reference
    return 0.0, True


@njit(cache=True, nogil=True, inline="always")
def qif_step_fast(x, ge, gi, refr, n_exc, n_inh, C, dt, spiked, idx, fast_voltage):
    """`qif_step` with the synaptic decays precomputed; C is `qif_constants` (15, N).

    fast_voltage: advance the voltage with one tan/tanh by the addition theorems
    (`_qif_advance_or_fire`) instead of the reference's three to four inverse-trig calls, and
    fall back to the reference closed form only on steps that fire. Same trajectory to rounding;
    a spike can move by one step only when the threshold is met within rounding of the step end.
    Spiking neurons are listed in idx[:count]; returns count.
    """
    count = 0
    x0, w_e, w_i, tau_m, tau_ref = C[0], C[1], C[2], C[5], C[6]
    e_e, e_i, x_reset, x_th = C[7], C[8], C[9], C[10]
    ae, ome, ai, omi = C[11], C[12], C[13], C[14]
    for i in range(x.shape[0]):
        g_e = ge[i] * ae[i] + n_exc[i] * w_e[i] * ome[i] / dt
        g_i = gi[i] * ai[i] + n_inh[i] * w_i[i] * omi[i] / dt
        ge[i] = g_e
        gi[i] = g_i
        spiked[i] = 0.0
        t = dt
        if refr[i] > 0.0:
            if refr[i] >= t:
                refr[i] -= t
                x[i] = x_reset[i]
                continue
            t -= refr[i]
            refr[i] = 0.0
            x[i] = x_reset[i]
        b = 1.0 + g_e + g_i
        D = x0[i] + g_e * e_e[i] + g_i * e_i[i] - 0.5 * b * b
        y = x[i] - b
        yt = x_th[i] - b
        if fast_voltage:
            yn, fires = _qif_advance_or_fire(y, yt, D, t, tau_m[i])
            if not fires:
                x[i] = yn + b
                continue
        t_hit = _qif_time_to_threshold(y, yt, D, tau_m[i])
        if t_hit <= t:
            spiked[i] = 1.0
            idx[count] = i
            count += 1
            x[i] = x_reset[i]
            left = tau_ref[i] - (t - t_hit)
            refr[i] = left if left > 0.0 else 0.0
        else:
            x[i] = _qif_advance(y, D, t, tau_m[i]) + b
    return count
