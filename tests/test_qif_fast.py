"""The QIF block's vectorized two-pass form against a one-pass reading of the same dynamics.

`qif_block` runs a branch-free first pass over every neuron (so LLVM vectorizes it) and redoes
the listed "special" neurons (spikes, deep inhibition) in a second pass. Real networks rarely
reach some of its branches (deep inhibition, a spike in the step a refractory period ends, the
atanh crossing), so this drives states into each of them and checks every output bit against a
plain per-neuron loop written from the model's equations (docstring of `qif_block`).
"""

import math

import numpy as np
from numba import njit

from spikeosc.nef.neurons import _POLE, _qif_time_to_threshold, qif_block, qif_constants


@njit(error_model="numpy")
def _one_pass(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
              tau_ref, x_reset, x_th, dt, spiked):
    count = 0
    for i in range(x.shape[0]):
        g_e = ge[i] * ae[i] + n_exc[i] * je[i]
        g_i = gi[i] * ai[i] + n_inh[i] * ji[i]
        g_e = g_e if g_e > 1e-200 else 0.0
        g_i = g_i if g_i > 1e-200 else 0.0
        ge[i], gi[i] = g_e, g_i
        r = refr[i]
        tr = r if r < dt else dt
        t = dt - tr
        refr[i] = r - tr
        xs = x_reset[i] if r > 0.0 else x[i]
        b = 1.0 + g_e + g_i
        D = x0[i] + g_e * e_e[i] + g_i * e_i[i] - 0.5 * b * b
        y = xs - b
        yt = x_th[i] - b
        h = t * inv2tau[i]
        w = 2.0 * D * h * h
        hp = h * (135135.0 + w * (-17325.0 + w * (378.0 - w)))
        q = 135135.0 + w * (-62370.0 + w * (3150.0 - 28.0 * w))
        num = y * q + 2.0 * D * hp
        den = q - y * hp
        spiked[i] = 0.0
        if not (w >= _POLE or w <= -9.0 or den <= 0.0 or num >= yt * den):
            x[i] = num / den + b if t > 0.0 else x_reset[i]
            continue
        count += 1
        if w <= -9.0:  # deep inhibition: the tanh form
            k = math.sqrt(-2.0 * D)
            hk = math.tanh(k * h) / k
            num = y + 2.0 * D * hk
            den = 1.0 - y * hk
            if den > 0.0 and num < yt * den:
                x[i] = num / den + b
                continue
        t_hit = _qif_time_to_threshold(y, yt, D, tau_m[i])
        if t_hit > t:
            t_hit = t
        x[i] = x_reset[i]
        left = tau_ref[i] - (t - t_hit)
        refr[i] = left if left > 0.0 else 0.0
        spiked[i] = 1.0
    return count


@njit(error_model="numpy")  # the runtime's error model (kernels.period_of_groups)
def _block(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m, tau_ref,
           x_reset, x_th, dt, spiked):
    n = x.shape[0]
    return qif_block(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
                     tau_ref, x_reset, x_th, dt, spiked, np.empty(n), np.empty(n), np.empty(n))


def test_qif_block_equals_a_one_pass_loop_in_every_branch():
    rng = np.random.default_rng(3)
    n, dt = 4000, 5e-4
    p = {"x0": rng.lognormal(np.log(0.6), 1.3, n), "w_e": rng.lognormal(np.log(5e-4), 0.8, n),
         "w_i": rng.lognormal(np.log(1.5e-3), 0.8, n), "tau_e": np.full(n, 5e-3),
         "tau_i": np.full(n, 5e-3), "tau_m": rng.lognormal(np.log(1.5e-3), 0.15, n),
         "tau_ref": rng.lognormal(np.log(1e-3), 0.15, n)}
    ae, je, ai, ji, inv2tau = qif_constants(p["w_e"], p["w_i"], p["tau_e"], p["tau_i"],
                                            p["tau_m"], dt)
    const = (ae, je, ai, ji, p["x0"], np.full(n, 6.0), np.full(n, -1.0), inv2tau, p["tau_m"],
             p["tau_ref"], np.zeros(n), np.full(n, 20.0))
    x = rng.uniform(-1.0, 19.5, n)           # from below rest to just under threshold
    ge = rng.uniform(0.0, 2.0, n)
    gi = rng.choice([0.0, 0.5, 40.0], n)     # 40: deep inhibition, w far below -9
    refr = rng.choice([0.0, 0.0, 2e-4, 8e-4, 3e-3], n)  # free, ending inside the step, all step
    n_exc = rng.poisson(0.3, n).astype(float)
    n_inh = rng.poisson(0.3, n).astype(float)
    a = [v.copy() for v in (x, ge, gi, refr)]
    b = [v.copy() for v in (x, ge, gi, refr)]
    spk_a, spk_b = np.zeros(n), np.zeros(n)
    for step in range(20):
        ca = _block(*a, n_exc, n_inh, *const, dt, spk_a)
        cb = _one_pass(*b, n_exc, n_inh, *const, dt, spk_b)
        assert ca == cb
        for u, v in zip(a + [spk_a], b + [spk_b]):
            assert np.array_equal(u, v), f"step {step}: the two forms differ"
        if step == 0:
            # every branch was taken: spikes, refractory neurons, deep inhibition without a spike
            assert spk_a.sum() > 50 and (cb - spk_a.sum()) > 50
            assert np.sum((refr > 0) & (refr < dt) & (spk_a > 0)) > 0
        n_exc = rng.poisson(0.3, n).astype(float)
        n_inh = rng.poisson(0.3, n).astype(float)


@njit(error_model="numpy")
def _block_listing(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
                   tau_ref, x_reset, x_th, dt, spiked, s_y):
    n = x.shape[0]
    return qif_block(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
                     tau_ref, x_reset, x_th, dt, spiked, s_y, np.empty(n), np.empty(n))


def test_qif_block_leaves_its_special_neurons_listed_for_the_spike_list():
    # runtime_step takes the decoder's spike list (index order) from the special neurons that
    # qif_block leaves listed in s_y, instead of scanning every neuron: the spikes must all be
    # there, in index order, among neurons that were special (some deep-inhibition ones not
    # spiking), on states with spikes, refractory ends and deep inhibition
    rng = np.random.default_rng(5)
    n, dt = 3000, 5e-4
    x0 = rng.lognormal(np.log(0.6), 1.3, n)
    w_e, w_i = rng.lognormal(np.log(5e-4), 0.8, n), rng.lognormal(np.log(1.5e-3), 0.8, n)
    tau_m, tau_ref = rng.lognormal(np.log(1.5e-3), 0.15, n), rng.lognormal(np.log(1e-3), 0.15, n)
    ae, je, ai, ji, inv2tau = qif_constants(w_e, w_i, np.full(n, 5e-3), np.full(n, 5e-3), tau_m, dt)
    const = (ae, je, ai, ji, x0, np.full(n, 6.0), np.full(n, -1.0), inv2tau, tau_m, tau_ref,
             np.zeros(n), np.full(n, 20.0))
    x, ge = rng.uniform(-1.0, 19.5, n), rng.uniform(0.0, 2.0, n)
    gi = rng.choice([0.0, 0.5, 40.0], n)
    refr = rng.choice([0.0, 0.0, 2e-4, 8e-4, 3e-3], n)
    spk, s_y = np.zeros(n), np.full(n, np.nan)
    quiet_specials = 0
    for step in range(10):
        n_exc = rng.poisson(0.3, n).astype(float)
        n_inh = rng.poisson(0.3, n).astype(float)
        count = _block_listing(x, ge, gi, refr, n_exc, n_inh, *const, dt, spk, s_y)
        listed = s_y.view(np.int64)[:count]
        assert np.all(np.diff(listed) > 0) and (count == 0 or (listed[0] >= 0 and listed[-1] < n))
        assert np.array_equal(listed[spk[listed] > 0], np.flatnonzero(spk)), f"step {step}"
        quiet_specials += int(np.sum(spk[listed] == 0))
    assert np.flatnonzero(spk).size > 50 and quiet_specials > 50  # both kinds were listed
