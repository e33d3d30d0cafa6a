"""Measured tuning from exact spike times (spikeosc.nef.tuning): short windows, no count steps."""

import numpy as np

from spikeosc.nef.encoders import random_encoders
from spikeosc.nef.neurons import LIF, NeurogridQIF
from spikeosc.nef.tuning import DEFAULT_WINDOW, measured_rates, mesh, pool_drive
from spikeosc.signal.encoding import DETERMINISTIC, encode_step, encoder_state, split_drive


def test_lif_rates_are_its_exact_intervals():
    # a constant current from reset: every interval is the closed-form one, so the 25 ms
    # measurement equals the closed form to rounding wherever a spike falls in the window,
    # and reads 0 exactly where the period is longer than the window
    m = LIF()
    rng = np.random.default_rng(4)
    p = m.sample(40, rng)
    U = pool_drive(m, random_encoders(40, 2, rng), mesh(2, 9))
    A = measured_rates(m, p, U)
    R = m.rates(U, p)
    on = A > 0
    assert on.mean() > 0.3 and (R == 0).mean() > 0.1
    np.testing.assert_allclose(A[on], R[on], rtol=1e-9)
    assert np.all(R[~on] < 1.0 / DEFAULT_WINDOW + 1e-9)
    assert np.all(A[R < 1.0 / DEFAULT_WINDOW - 1e-9] == 0)


def _qif_long_count(m, p, u, dt, T):
    """Spike counts over T of the numpy-face QIF step fed by the FPGA generator, from a
    separate random start (the independent reference the measurement is compared with)."""
    n = u.shape[0]
    rng = np.random.default_rng(9)
    st = m.state_init(n, rng)
    es = encoder_state(n, rng)
    re, ri, ne, ni = (np.zeros(n) for _ in range(4))
    split_drive(u, re, ri)
    c = np.zeros(n)
    for k in range(int(T / dt)):
        encode_step(re, ri, es["phase_exc"], es["phase_inh"], es["rng_state"], dt, DETERMINISTIC, ne, ni)
        s = m.step(st, ne, ni, p, dt)
        if k * dt >= 0.05:
            c += s
    return c / (T - 0.05)


def test_qif_short_window_rates_match_a_long_simulation():
    m = NeurogridQIF()
    rng = np.random.default_rng(5)
    n = 200
    p = m.sample(n, rng)
    u = rng.uniform(-m.r_max, m.r_max, n)
    ref = _qif_long_count(m, p, u, 5e-4, 2.05)  # 2 s count: steps of 0.5 Hz
    A = measured_rates(m, p, u[None, :], seed=3)[0]
    fast = ref > 150
    slow = (ref > 40) & ~fast
    assert fast.sum() > 40 and slow.sum() > 5 and (ref == 0).sum() > 20
    # the 80 ms count this replaced was off by up to 12.5 Hz at every rate
    assert np.median(np.abs(A[fast] - ref[fast])) < 1.5
    assert np.median(np.abs(A[slow] - ref[slow])) < 4.0
    assert np.mean(A[ref == 0] > 0) < 0.05


def test_qif_pruned_copies_are_the_ones_that_never_fire():
    # the measurement skips the copies `qif_cannot_fire` proves silent; stepping every copy
    # (prune=False) must give the same bits, over the build's 25 ms and over 0.4 s, for
    # biases around rheobase (0.5) and inhibition from none to the strongest
    from spikeosc.nef.neurons import qif_cannot_fire, qif_constants

    m = NeurogridQIF()
    rng = np.random.default_rng(12)
    n = 300
    p = m.sample(n, rng)
    p["x0"] = np.concatenate([rng.uniform(0.0, 1.5, n - 60), 0.5 + rng.uniform(-1e-5, 1e-5, 60)])
    U = rng.uniform(-1.0, 0.3, size=(40, n)) * m.r_max
    U[0] = 0.0
    U[1] = -1e-3  # inhibition too weak to count
    dt = 5e-4
    _, _, ai, ji, _ = qif_constants(p["w_e"], p["w_i"], p["tau_e"], p["tau_i"], p["tau_m"], dt)
    proved = np.array([[qif_cannot_fire(U[k, i], dt, p["x0"][i], ai[i], ji[i], p["w_i"][i],
                                        p["e_i"][i], p["x_reset"][i], p["x_th"][i])
                        for i in range(n)] for k in range(U.shape[0])])
    assert 0.2 < proved.mean() < 0.8
    assert np.all(U[proved] <= 0.0)
    for window in (DEFAULT_WINDOW, 0.4):
        full = measured_rates(m, p, U, t_window=window, seed=2, prune=False)
        pruned = measured_rates(m, p, U, t_window=window, seed=2)
        np.testing.assert_array_equal(pruned, full)
        assert np.all(full[proved] == 0.0) and (full[~proved] > 0).mean() > 0.3


def test_lif_pruning_changes_no_rate():
    m = LIF()
    rng = np.random.default_rng(13)
    p = m.sample(120, rng)
    U = pool_drive(m, random_encoders(120, 3, rng), mesh(3, 6))
    full = measured_rates(m, p, U, prune=False)
    np.testing.assert_array_equal(measured_rates(m, p, U), full)
    assert 0.2 < np.mean(m.current(U, p) < 1.0) < 0.8
