"""Runtime neuron steps with the per-neuron constants of a fixed dt hoisted out of the step.

LIF: `spikeosc.nef.neurons.lif_step` recomputes exp(-dt/tau_rc) for every neuron at every step;
`lif_step_fast` takes it precomputed (`lif_constants`) and otherwise evaluates the same
expressions in the same order, so it is bitwise equal (tests/test_runtime.py checks it); off
the refractory period, most steps, a neuron's update is one multiply-add and a compare.

QIF: the NEF module's `qif_block` already takes its constants precomputed and is what the
measured tuning runs, so the runtime calls it directly; `qif_constants` lays those constants
out as rows of one array for the kernel. The LIF gain is the larger: off the refractory period, which is most steps, a neuron's update
is one multiply-add and a compare instead of an exp.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from spikeosc.nef.neurons import qif_constants as _nef_qif_constants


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
    """(12, N) rows in `qif_block`'s order: ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
    tau_ref, x_reset, x_th, from the 11 `NeurogridQIF.kernel_params` rows, for step dt."""
    k = [np.ascontiguousarray(r) for r in kernel_params]
    x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th = k
    ae, je, ai, ji, inv2tau = _nef_qif_constants(w_e, w_i, tau_e, tau_i, tau_m, float(dt))
    return np.ascontiguousarray(np.vstack([ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m, tau_ref,
                                           x_reset, x_th]))


@njit(cache=True, nogil=True, inline="always")
def lif_step_fast(v, refr, J, tau_rc, tau_ref, decay, dt, spiked, idx):
    """`lif_step` with decay = exp(-dt/tau_rc) precomputed; same arguments otherwise.

    Also lists the neurons that spiked in idx[:count] and returns count, so the decoder visits
    only those instead of scanning every neuron.

    Two passes, because most neurons on most steps only decay toward J: the first does that
    branch-free for every neuron (so it vectorizes) and marks the "special" ones -- refractory
    or crossing threshold -- in idx; the second runs `lif_step`'s full arithmetic on those
    alone, in index order (the decoder's random draws follow that order). A special neuron's
    state is left untouched by the first pass, so both passes together compute exactly what
    the one-pass loop did. idx doubles as the mark array: pass two writes idx[count] with
    count <= i only after reading mark i.
    """
    n = v.shape[0]
    for i in range(n):
        vi = v[i]
        Ji = J[i]
        vn = Ji + (vi - Ji) * decay[i]
        special = (refr[i] > 0.0) | (vn >= 1.0)
        vc = vn if vn >= 0.0 else 0.0
        v[i] = vi if special else vc
        spiked[i] = 0.0
        idx[i] = 1 if special else 0
    count = 0
    for i in range(n):
        if idx[i] == 0:
            continue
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
