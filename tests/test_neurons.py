"""Neuron models: closed-form rates against Nengo (LIF) and against their own simulation (QIF)."""

import numpy as np
import pytest
from numba import njit

from spikeosc.nef.neurons import LIF, NeurogridQIF, lif_step, model_from_config, qif_step
from spikeosc.signal.encoding import (DETERMINISTIC, POISSON, encode_step, encoder_state,
                                      split_drive)


def test_lif_rates_equal_nengo():
    nengo = pytest.importorskip("nengo")
    m = LIF(tau_rc=0.02, tau_ref=0.002)
    rng = np.random.default_rng(1)
    p = m.sample(200, rng)
    u = np.linspace(-1.5, 1.5, 31)[:, None] * np.ones(200)
    ref = nengo.LIFRate(tau_rc=0.02, tau_ref=0.002).rates(u, p["gain"], p["bias"])
    np.testing.assert_allclose(m.rates(u, p), ref, rtol=0, atol=1e-10)
    # gains and biases from max rate / intercept agree with nengo's own construction
    g, b = nengo.LIFRate(tau_rc=0.02, tau_ref=0.002).gain_bias(p["max_rate"], p["intercept"])
    np.testing.assert_allclose(p["gain"], g, rtol=1e-12)
    np.testing.assert_allclose(p["bias"], b, rtol=1e-12, atol=1e-12)


def test_lif_step_matches_rates():
    m = LIF()
    rng = np.random.default_rng(2)
    n = 50
    p = m.sample(n, rng)
    u = rng.uniform(-1, 1, n)
    J = m.current(u, p)
    st = m.state_init(n, rng)
    dt, T = 1e-3, 2.0
    c = np.zeros(n)
    for _ in range(int(T / dt)):
        c += m.step(st, J, p, dt)
    # counting over T quantizes to 1/T; exact interpolation keeps the bias below that
    np.testing.assert_allclose(c / T, m.rates(u, p), atol=1.0 / T + 1e-9)


def _qif_sim_rate(m, p, ne, ni, dt, T, settle=0.05, seed=0):
    st = m.state_init(len(p["x0"]), np.random.default_rng(seed))
    for _ in range(int(settle / dt)):
        m.step(st, ne, ni, p, dt)
    c = np.zeros(len(p["x0"]))
    for _ in range(int(T / dt)):
        c += m.step(st, ne, ni, p, dt)
    return c / T


@pytest.mark.parametrize("dt", [1e-4, 5e-4])
def test_qif_closed_form_matches_simulation_constant_conductance(dt):
    # fractional counts u*dt each step hold the conductances at exactly w*u: the closed form's case
    m = NeurogridQIF()
    rng = np.random.default_rng(3)
    n = 300
    p = m.sample(n, rng)
    u = rng.uniform(-m.r_max, m.r_max, n)
    sim = _qif_sim_rate(m, p, np.maximum(u, 0) * dt, np.maximum(-u, 0) * dt, dt, T=1.0)
    ana = m.rates(u, p)
    assert np.sum(ana > 0) > 100 and np.sum(ana == 0) > 10
    # one spike of counting error over the 1 s window, plus phase at the window's ends
    np.testing.assert_allclose(sim, ana, atol=2.0)
    # neurons below rheobase stay silent (a near-bifurcation one may finish one slow spike)
    assert np.all(sim[ana == 0] <= 1.0)


def test_qif_atanh_branch():
    # reset above the unstable fixed point: D < 0 but the neuron still fires (atanh case)
    m = NeurogridQIF(x_reset=3.0, sigma_x0=0.0, sigma_g=0.0, sigma_tau=0.0, x0=0.3)
    p = m.sample(4, np.random.default_rng(0))
    u = np.zeros(4)
    ana = m.rates(u, p)
    b = 1.0
    D = 0.3 - 0.5
    assert D < 0 and (3.0 - b) > np.sqrt(-2 * D)
    sim = _qif_sim_rate(m, p, u, u, 1e-4, T=1.0)
    assert ana[0] > 50
    np.testing.assert_allclose(sim, ana, atol=2.0)


def test_qif_rates_vectorized_and_monotone():
    m = NeurogridQIF()
    p = m.sample(64, np.random.default_rng(4))
    u = np.linspace(-m.r_max, m.r_max, 41)
    U = np.broadcast_to(u[:, None], (41, 64))
    R = m.rates(U, p)
    assert R.shape == (41, 64)
    B = m.rates(np.stack([U, U]), p)  # batch axis first
    np.testing.assert_array_equal(B[1], R)
    # more drive never lowers the rate, except for the rare neuron whose mismatched excitatory
    # weight is so large that the conductance shunts it (it pulls the voltage towards e_e)
    mono = np.all(np.diff(R, axis=0) >= -1e-9, axis=0)
    assert np.all(np.diff(R[:21], axis=0) >= -1e-9)
    assert np.mean(mono) > 0.95
    with pytest.raises(ValueError):
        m.rates(np.zeros((3, 5)), p)


def test_qif_mismatch_leaves_some_neurons_silent():
    m = NeurogridQIF()
    p = m.sample(2000, np.random.default_rng(5))
    for k in ("x0", "w_e", "w_i", "tau_e", "tau_i", "tau_m", "tau_ref"):
        assert p[k].shape == (2000,) and np.all(p[k] > 0)
        assert np.std(np.log(p[k])) > 0.1  # lognormal spread
    # the strongest drive an axis-aligned encoder gets on the 3-d cube leaves a few silent
    top = m.rates(np.full(2000, m.drive(1.0, 3)), p)
    assert 0.002 < np.mean(top == 0) < 0.1


def test_qif_step_face_equals_kernel_and_spikes_are_binary():
    m = NeurogridQIF()
    rng = np.random.default_rng(6)
    p = m.sample(32, rng)
    st = m.state_init(32, rng)
    st2 = {k: v.copy() for k, v in st.items()}
    ne = rng.poisson(0.5, 32).astype(float)
    ni = rng.poisson(0.2, 32).astype(float)
    s1 = m.step(st, ne, ni, p, 5e-4)
    s2 = np.zeros(32)
    qif_step(st2["x"], st2["ge"], st2["gi"], st2["refr"], ne, ni, *m.kernel_params(p), 5e-4, s2)
    np.testing.assert_array_equal(s1, s2)
    for k in st:
        np.testing.assert_array_equal(st[k], st2[k])
    assert set(np.unique(s1)) <= {0.0, 1.0}


@njit
def _closed_loop(rate_e, rate_i, x, ge, gi, refr, pe, pi, rs, params, dt, steps, mode):
    n = x.shape[0]
    ne = np.zeros(n)
    ni = np.zeros(n)
    spk = np.zeros(n)
    total = np.zeros(n)
    x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th = params
    for _ in range(steps):
        encode_step(rate_e, rate_i, pe, pi, rs, dt, mode, ne, ni)
        qif_step(x, ge, gi, refr, ne, ni, x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i,
                 x_reset, x_th, dt, spk)
        total += spk
    return total


def test_kernels_compose_inside_njit_with_spiking_input():
    m = NeurogridQIF()
    rng = np.random.default_rng(7)
    n = 200
    p = m.sample(n, rng)
    u = rng.uniform(-m.r_max, m.r_max, n)
    re, ri = np.empty(n), np.empty(n)
    split_drive(u, re, ri)
    T, dt = 1.0, 5e-4
    ana = m.rates(u, p)
    for mode in (DETERMINISTIC, POISSON):
        st = m.state_init(n, rng)
        es = encoder_state(n, rng)
        c = _closed_loop(re, ri, st["x"], st["ge"], st["gi"], st["refr"], es["phase_exc"],
                         es["phase_inh"], es["rng_state"], m.kernel_params(p), dt, int(T / dt), mode)
        on = ana > 100
        # spiking input fluctuates the conductances; the rate stays near the mean-field one
        rel = np.abs(c[on] / T - ana[on]) / ana[on]
        assert np.median(rel) < (0.05 if mode == DETERMINISTIC else 0.15)


def test_lif_step_inside_njit():
    @njit
    def run(v, refr, J, tau_rc, tau_ref, dt, steps):
        spk = np.zeros(v.shape[0])
        tot = np.zeros(v.shape[0])
        for _ in range(steps):
            lif_step(v, refr, J, tau_rc, tau_ref, dt, spk)
            tot += spk
        return tot

    m = LIF()
    p = m.sample(10, np.random.default_rng(0))
    J = m.current(np.full(10, 0.9), p)
    tot = run(np.zeros(10), np.zeros(10), J, *m.kernel_params(p), 1e-3, 1000)
    np.testing.assert_allclose(tot, m.rates(np.full(10, 0.9), p), atol=1.01)


def test_encoder_deterministic_and_poisson_counts():
    n = 1000
    rate = np.linspace(0, 1000, n)
    zero = np.zeros(n)
    es = encoder_state(n, np.random.default_rng(8))
    dt, steps = 1e-3, 2000
    ne, ni = np.zeros(n), np.zeros(n)
    tot = np.zeros(n)
    for _ in range(steps):
        encode_step(rate, zero, es["phase_exc"], es["phase_inh"], es["rng_state"], dt,
                    DETERMINISTIC, ne, ni)
        tot += ne
        assert np.all(ni == 0)
    assert np.all(np.abs(tot - rate * dt * steps) <= 1.0 + 1e-9)  # accumulate-and-fire: off by < 1
    # Poisson: mean and variance rate*T, reproducible from the seed
    runs = []
    for _ in range(2):
        es = encoder_state(n, np.random.default_rng(9))
        tot = np.zeros(n)
        for _ in range(steps):
            encode_step(rate, zero, es["phase_exc"], es["phase_inh"], es["rng_state"], dt,
                        POISSON, ne, ni)
            tot += ne
        runs.append(tot)
    np.testing.assert_array_equal(runs[0], runs[1])
    lam = rate * dt * steps
    z = (runs[0] - lam)[lam > 0] / np.sqrt(lam[lam > 0])
    assert abs(np.mean(z)) < 0.15 and 0.85 < np.std(z) < 1.15


def test_model_config_round_trip():
    for m in (LIF(tau_rc=0.03), NeurogridQIF(tau_m=0.002, r_max=800.0)):
        assert model_from_config(m.name, m.config()) == m
    with pytest.raises(ValueError):
        model_from_config("hh", {})


def test_qif_step_matches_exact_flow_over_one_step():
    # the kernel's Pade/Moebius update against tan/tanh evaluated directly
    from spikeosc.nef.neurons import _qif_advance, _qif_time_to_threshold

    m = NeurogridQIF()
    rng = np.random.default_rng(10)
    n = 2000
    p = m.sample(n, rng)
    x = rng.uniform(-1.0, 15.0, n)
    ge = rng.uniform(0.0, 2.0, n) * (rng.random(n) < 0.5)
    gi = rng.uniform(0.0, 4.0, n) * (ge == 0)
    dt = 5e-4
    st = {"x": x.copy(), "ge": ge.copy(), "gi": gi.copy(), "refr": np.zeros(n)}
    # zero input counts and no decay (huge synaptic tau) keep the conductances fixed for the step
    p = dict(p, tau_e=np.full(n, 1e9), tau_i=np.full(n, 1e9))
    spk = m.step(st, np.zeros(n), np.zeros(n), p, dt)
    checked = 0
    for i in range(n):
        b = 1 + ge[i] + gi[i]
        D = p["x0"][i] + ge[i] * p["e_e"][i] + gi[i] * p["e_i"][i] - 0.5 * b * b
        y, yt = x[i] - b, p["x_th"][i] - b
        hit = _qif_time_to_threshold(y, yt, D, p["tau_m"][i])
        if hit <= dt * (1 - 1e-9):
            assert spk[i] == 1.0
        elif hit > dt * (1 + 1e-6):
            assert spk[i] == 0.0
            exact = _qif_advance(y, D, dt, p["tau_m"][i]) + b
            assert abs(st["x"][i] - exact) <= 1e-5 * max(1.0, abs(exact))
            checked += 1
    assert checked > 500


def test_qif_refractory_draws_are_floored_at_the_step_and_measurable():
    """A refractory draw below the 0.5 ms step (4.6 sigma, ~2e-6 of draws) is raised to the
    floor, every other draw is the plain lognormal of the same stream, and the measurement
    that refused such a pool now runs (it crashed the FR3's 256-neuron pose build at seed 1)."""
    from spikeosc.nef.tuning import measured_rates

    m = NeurogridQIF()
    n = 2_000_000
    p = m.sample(n, np.random.default_rng(1))
    z = np.random.default_rng(1).standard_normal((7, n))  # the draws in sample()'s order
    raw = m.tau_ref * np.exp(m.sigma_tau * z[6])
    low = raw < m.TAU_REF_FLOOR
    assert low.sum() >= 1  # the stream has such draws; they are floored, the rest untouched
    assert np.all(p["tau_ref"][low] == m.TAU_REF_FLOOR)
    np.testing.assert_array_equal(p["tau_ref"][~low], raw[~low])
    i = np.flatnonzero(low)[:1]
    pool = {k: v[i] for k, v in p.items()}
    U = np.full((3, 1), 1.0) * np.array([[-800.0], [0.0], [800.0]])
    r = measured_rates(m, pool, U, dt=5e-4, seed=0)
    assert r.shape == (3, 1) and np.all(np.isfinite(r)) and np.all(r >= 0)
