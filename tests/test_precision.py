"""The runtime's precision setting (docs/precision.md): "fast" against "exact" within the stated
tolerance, on the polynomials, on single neurons and on a real Neurobot LIF network, open and
closed loop; and the settings it refuses."""

import math

import numpy as np
import pytest
from numba import njit

from spikeosc.nef import neurons
from spikeosc.nef.neurons import LIF, NeurogridQIF
from spikeosc.runtime import ControllerConfigError, NeuralController


def test_fast_lif_polynomials_meet_their_stated_bounds():
    """exp on [-1/8, 0] within 1.7e-12 relative, 2 atanh on |z| <= tanh(1/16) within 1.1e-14
    absolute, against libm (math.exp, math.log)."""
    xs = np.linspace(-neurons.FAST_LIF_MAX_DT_OVER_TAU, 0.0, 20001)
    err = max(abs(neurons._exp_short(x) / math.exp(x) - 1.0) for x in xs)
    assert err < 1.7e-12
    zmax = math.tanh(neurons.FAST_LIF_MAX_DT_OVER_TAU / 2)
    zs = np.linspace(-zmax, zmax, 20001)
    err = max(abs(neurons._log_ratio(z) - math.log((1 + z) / (1 - z))) for z in zs)
    assert err < 1.1e-14 + 2e-16


@pytest.mark.parametrize("dt", [1e-3, 2.5e-4])
def test_fast_lif_step_tracks_the_exact_step(dt):
    """lif_step_vec against the NEF one-pass lif_step on 400 neurons with drives across the
    tuning range, 4000 steps: the spike trains agree (a spike may move one step only where the
    exact crossing sits within ~1e-12 s of a step boundary) and the voltages stay within 1e-9."""
    rng = np.random.default_rng(5)
    N = 400
    m = LIF()
    params = m.sample(N, rng)
    kp = m.kernel_params(params)
    C = m.step_constants(np.vstack(kp), dt)
    a = m.state_init(N, rng)
    b = {k: v.copy() for k, v in a.items()}
    sa, sb = np.zeros(N), np.zeros(N)
    idx = np.zeros(N, dtype=np.int64)
    ca, cb = np.zeros(N), np.zeros(N)
    moved = 0
    for k in range(4000):
        if k % 200 == 0:  # a new drive every 200 steps
            J = np.ascontiguousarray(m.current(rng.uniform(-1, 1, N), params))
        neurons.lif_step(a["v"], a["refr"], J, *kp, dt, sa)
        cnt = neurons.lif_step_vec(b["v"], b["refr"], J, C[0], C[1], C[2], C[3], dt, sb, idx, True)
        np.testing.assert_array_equal(idx[:cnt], np.flatnonzero(sb))
        moved += int(np.sum(sa != sb))
        ca += sa
        cb += sb
    assert ca.sum() > 50 * N * 4000 * dt  # the neurons fire (> 50 Hz on average)
    assert np.abs(ca - cb).max() <= 1
    assert moved <= 2 * 1e-4 * ca.sum()
    same = (a["refr"] > 0) == (b["refr"] > 0)
    assert np.abs(a["v"] - b["v"])[same].max() < 1e-9


@pytest.fixture(scope="module")
def neurobot_lif():
    from spikeosc.nef.compile import build_neurobot

    return build_neurobot(neurons=64, neuron="lif", n_mesh=4, n_test=20, candidates=2, seed=2)


@pytest.mark.parametrize("decode", ["probabilistic", "exact"])
def test_fast_precision_matches_exact_on_the_neurobot_lif_network(neurobot_lif, decode):
    """A real NEF build (Neurobot, 5 x 64 LIF), 2 s of random-walk inputs at dt 1 ms: per-neuron
    spike counts within 1 of the exact path's (docs/precision.md's bound) and the decoded torques
    within 1e-3 of their RMS (exact decode: the dense sum's rounding, ~1e-16 when no spike moved)."""
    ne, nf, te, tf, n = _open_loop_exact_and_fast(neurobot_lif, 1e-3, decode)
    assert ne.sum() > 10 * n  # > 5 Hz per neuron over the 2 s
    assert np.abs(ne - nf).max() <= 1
    rms = np.sqrt(np.mean(te ** 2))
    assert rms > 0.05
    assert np.sqrt(np.mean((te - tf) ** 2)) < 1e-3 * rms


def test_fast_precision_closed_loop_reach_matches_exact(neurobot_lif, neurobot):
    """The engine's compiled backend with the fast step: a 1 s Neurobot reach with the LIF network
    ends where the exact one does (end-effector paths within 1e-6 m)."""
    x0, xe, xf = _reach_exact_and_fast(neurobot_lif, neurobot, 1e-3)
    assert np.linalg.norm(xe[-1] - x0) > 0.02  # it moved
    assert np.abs(xe - xf).max() < 1e-6


def test_precision_settings_it_refuses(neurobot_lif):
    from spikeosc.experiments.speed import synthetic

    qif = synthetic(NeurogridQIF(), n=16)
    assert NeuralController(qif, precision="fast")._precision_code == 1
    with pytest.raises(ControllerConfigError, match=r"precision 'single' is not available for the "
                                                    r"qif neuron \(it has exact, fast\)$"):
        NeuralController(qif, precision="single")
    with pytest.raises(ControllerConfigError, match="tau_rc / 8"):
        NeuralController(neurobot_lif, dt=5e-3, control_period=5e-3, latency=0.0, usb_period=0.0,
                         precision="fast")
    with pytest.raises(ControllerConfigError, match="precision 'single'"):
        NeuralController(neurobot_lif, precision="single")


def test_cli_precision_check():
    from spikeosc.commands.common import UserError, check_neural_options
    from spikeosc.experiments.neural import NeuralOptions

    check_neural_options(NeuralOptions(neuron="lif", precision="fast"))
    check_neural_options(NeuralOptions(neuron="qif", precision="fast"))
    with pytest.raises(UserError, match="--precision 'single' is not one of exact, fast"):
        check_neural_options(NeuralOptions(neuron="qif", precision="single"))
    with pytest.raises(UserError, match="--precision applies to the spikeosc runtime"):
        check_neural_options(NeuralOptions(neuron="qif", precision="fast", backend="nengo"))


# ------------------------------------------------------------------------------ the fast QIF step
@njit(error_model="numpy")
def _odd_series_grid(zs, sign, out):
    for j in range(zs.shape[0]):
        out[j] = zs[j] * neurons._odd_series(sign * zs[j] * zs[j])


@njit(error_model="numpy")
def _crossing_times(y, yt, D, tau, h, fast, exact, ok):
    for j in range(y.shape[0]):
        g, o = neurons._qif_time_fast(y[j], yt[j], D[j], 2.0 * D[j] * h * h)
        fast[j] = 2.0 * tau * g
        ok[j] = o
        exact[j] = neurons._qif_time_to_threshold(y[j], yt[j], D[j], tau)


def test_fast_qif_series_and_crossing_time_meet_their_stated_bounds():
    """atan and atanh as z F(+-z^2) on |z| <= tan(pi/8) within 2 ulps of libm (the series'
    truncation is < 8.9e-17 relative); the crossing time `_qif_time_fast` on a dense grid of
    starts, thresholds and discriminants of both signs: it applies wherever D > 1e-12, lies
    within 1e-15 relative of the true time (mpmath, 40 digits) and within 1e-15 s of the exact
    step's for crossings inside a 0.5 ms step. Relative to the exact one it is off by up to ~3e-11
    where both atan lie near pi/2 (tiny D): that is the exact difference's cancellation, the fast
    form's single atan2 is the closer one there."""
    zmax = math.tan(math.pi / 8)
    zs = np.linspace(-zmax, zmax, 200001)
    zs = zs[zs != 0.0]
    out = np.empty_like(zs)
    for sign, ref in ((1.0, math.atan), (-1.0, math.atanh)):
        _odd_series_grid(zs, sign, out)
        exact = np.array([ref(z) for z in zs])
        assert np.max(np.abs(out / exact - 1.0)) <= 4.5e-16, ref
    rng = np.random.default_rng(0)
    n = 400_000
    b = 1.0 + rng.uniform(0.0, 3.0, n)
    y = rng.uniform(-5.0, 19.9, n) - b
    yt = 20.0 - b
    D = rng.choice([-1.0, 1.0], n) * rng.lognormal(-1.0, 3.0, n)
    tau, h = 1.5e-3, 5e-4 / 3e-3
    fast, exact, ok = np.empty(n), np.empty(n), np.zeros(n, dtype=np.bool_)
    _crossing_times(y, yt, D, tau, h, fast, exact, ok)
    assert ok[D > 1e-12].all() and 0.3 < ok[D < 0].mean() < 0.9  # D < 0: where it crosses
    assert np.all(np.isfinite(exact[ok]))
    rel = np.where(ok, np.abs(fast / exact - 1.0), 0.0)
    assert rel.max() < 1e-10
    short = ok & (exact < 5e-4)
    assert short.sum() > 1000 and np.max(np.abs(fast - exact)[short]) < 1e-15
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 40

    def true_time(y, yt, D):
        y, yt, D = mp.mpf(y), mp.mpf(yt), mp.mpf(D)
        if D > 0:
            a = mp.sqrt(2 * D)
            return 2 * tau / a * (mp.atan(yt / a) - mp.atan(y / a))
        k = mp.sqrt(-2 * D)
        return 2 * tau / k * (mp.atanh(k / y) - mp.atanh(k / yt))

    # the 20 farthest from the exact step's, and 2000 others
    pick = np.concatenate([np.argsort(rel)[-20:], rng.choice(np.flatnonzero(ok), 2000, replace=False)])
    err = max(abs(float(fast[j] / true_time(y[j], yt[j], D[j]) - 1)) for j in pick)
    assert err < 1e-15


def _qif_pool(n, seed):
    rng = np.random.default_rng(seed)
    m = NeurogridQIF()
    params = m.sample(n, rng)
    P = m.step_constants(np.vstack(m.kernel_params(params)), 5e-4)
    return m, params, P, rng


@njit(error_model="numpy")  # the runtime's error model (kernels.period_of_groups)
def _exact_block(S, n_exc, n_inh, P, dt, spiked, s_y):
    n = S.shape[1]
    return neurons.qif_block(S[0], S[1], S[2], S[3], n_exc, n_inh, P[0], P[1], P[2], P[3], P[4],
                             P[5], P[6], P[7], P[8], P[9], P[10], P[11], dt, spiked, s_y,
                             np.empty(n), np.empty(n))


def test_fast_qif_step_tracks_the_exact_step():
    """qif_block_fast against qif_block on 400 neurons (the model's mismatch draws), 4000 steps
    of 0.5 ms with Poisson input spikes at rates held 100 steps, excitatory or inhibitory:
    per-neuron spike counts within 1, spikes that moved a step <= 1e-4 of all, voltages and
    conductances within 1e-9 (where both agree on being refractory), every special neuron listed."""
    n, dt = 400, 5e-4
    m, params, P, rng = _qif_pool(n, 4)
    st = m.state_init(n, rng)
    a = np.ascontiguousarray(np.vstack([st[k] for k in m.STATE]))
    b = a.copy()
    sa, sb = np.zeros(n), np.zeros(n)
    ya, yb = np.zeros(n), np.zeros(n)
    scratch = [np.zeros(n) for _ in range(4)]
    ca, cb = np.zeros(n), np.zeros(n)
    moved = 0
    for k in range(4000):
        if k % 100 == 0:
            u = rng.uniform(-1000.0, 1000.0, n)
        n_exc = rng.poisson(np.maximum(u, 0.0) * dt).astype(float)
        n_inh = rng.poisson(np.maximum(-u, 0.0) * dt).astype(float)
        _exact_block(a, n_exc, n_inh, P, dt, sa, ya)
        cnt = neurons.qif_block_fast(b[0], b[1], b[2], b[3], n_exc, n_inh, *P, dt, sb, yb, *scratch)
        listed = yb.view(np.int64)[:cnt]
        assert np.array_equal(listed[sb[listed] > 0], np.flatnonzero(sb))
        moved += int(np.sum(sa != sb))
        ca += sa
        cb += sb
    assert ca.sum() > 20 * n * 4000 * dt  # > 20 Hz on average
    assert np.abs(ca - cb).max() <= 1
    assert moved <= 1e-4 * ca.sum()
    same = (a[3] > 0) == (b[3] > 0)
    assert np.abs(a[0] - b[0])[same].max() < 1e-9
    assert np.abs(a[1:3] - b[1:3]).max() < 1e-9


def test_fast_qif_step_covers_the_rare_branches_exactly():
    """The states `_qif_time_fast` leaves to the exact redo (deep inhibition, D < 0 near the
    unstable point, refractory periods ending inside the step): one step of each, fast against
    exact: the same spikes, the same conductances and the same voltages (only a crossing time,
    so a refractory period left, may differ, by < 1e-15 s)."""
    n, dt = 4000, 5e-4
    m, params, P, rng = _qif_pool(n, 3)
    x = rng.uniform(-1.0, 19.5, n)
    ge = rng.uniform(0.0, 2.0, n)
    gi = rng.choice([0.0, 0.5, 40.0], n)  # 40: deep inhibition
    refr = rng.choice([0.0, 0.0, 2e-4, 8e-4, 3e-3], n)
    a = np.ascontiguousarray(np.vstack([x, ge, gi, refr]))
    b = a.copy()
    n_exc = rng.poisson(0.3, n).astype(float)
    n_inh = rng.poisson(0.3, n).astype(float)
    sa, sb, ya, yb = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    ca = _exact_block(a, n_exc, n_inh, P, dt, sa, ya)
    cb = neurons.qif_block_fast(b[0], b[1], b[2], b[3], n_exc, n_inh, *P, dt, sb, yb,
                                *[np.zeros(n) for _ in range(4)])
    assert ca == cb and ca - sa.sum() > 50  # deep-inhibition neurons that did not spike
    assert np.array_equal(sa, sb) and sa.sum() > 50
    assert np.array_equal(a[:3], b[:3]) and np.abs(a[3] - b[3]).max() < 1e-15



@pytest.fixture(scope="module")
def neurobot_qif():
    from spikeosc.nef.compile import build_neurobot

    return build_neurobot(neurons=64, neuron="qif", n_mesh=4, n_test=20, candidates=2, seed=2)


@pytest.mark.parametrize("decode", ["probabilistic", "exact"])
def test_fast_precision_matches_exact_on_the_neurobot_qif_network(neurobot_qif, decode):
    """A real NEF build (Neurobot, 5 x 64 QIF), 2 s of random-walk inputs at dt 0.5 ms: per-neuron
    spike counts within 1 of the exact path's and the decoded torques within 1e-3 of their RMS."""
    ne, nf, te, tf, n = _open_loop_exact_and_fast(neurobot_qif, 5e-4, decode)
    assert ne.sum() > 10 * n
    assert np.abs(ne - nf).max() <= 1
    rms = np.sqrt(np.mean(te ** 2))
    assert rms > 0.05
    assert np.sqrt(np.mean((te - tf) ** 2)) < 1e-3 * rms


def test_fast_qif_precision_closed_loop_reach_matches_exact(neurobot_qif, neurobot):
    """The engine's compiled backend with the fast QIF step: a 1 s Neurobot reach ends where the
    exact one does (end-effector paths within 1e-6 m)."""
    x0, xe, xf = _reach_exact_and_fast(neurobot_qif, neurobot, 5e-4)
    assert np.linalg.norm(xe[-1] - x0) > 0.02
    assert np.abs(xe - xf).max() < 1e-6


def test_bench_targets_report_the_neurobots_rows_for_both_precisions():
    """`spikeosc bench`'s targets: a Neurobots-in-real-time row per precision from the threaded
    B = 100 loop rows (rows without a precision, from before it, count as exact)."""
    from spikeosc.experiments.speed import targets

    def loop_row(controller, dt_ms, B_rt, precision=None):
        r = {"loop": "engine (compiled, robots on threads)", "controller": controller, "B": 100,
             "dt_ms": dt_ms, "threads": 2, "B_real_time": B_rt, "real_time_factor": B_rt / 100}
        return r if precision is None else {**r, "precision": precision}

    rows = [loop_row("neural qif", 0.5, 49.0, "exact"), loop_row("neural qif", 0.5, 61.0, "fast"),
            loop_row("neural lif", 1.0, 120.0)]
    got = {t["what"]: (t["value"], t["met"]) for t in targets({"loop": {"rows": rows}})}
    assert got == {
        "Neurobots in real time on 2 threads, LIF (B = 100, dt 1 ms, precision exact; measured)": (120.0, False),
        "Neurobots in real time on 2 threads, QIF (B = 100, dt 0.5 ms, precision exact; measured)": (49.0, False),
        "Neurobots in real time on 2 threads, QIF (B = 100, dt 0.5 ms, precision fast; measured)": (61.0, True)}


def _open_loop_exact_and_fast(compiled, dt, decode):
    """The network at both precisions, 2000 control periods of the same random-walk (q, f):
    (spike counts per neuron exact, fast; torques exact, fast; neurons)."""
    kw = dict(dt=dt, decode=decode, seed=3, record=True)
    ce = NeuralController(compiled, precision="exact", **kw)
    cf = NeuralController(compiled, precision="fast", **kw)
    rng = np.random.default_rng(0)
    q, f = np.zeros((1, 3)), np.zeros((1, 3))
    te, tf = [], []
    ne, nf = np.zeros(ce.n_neurons), np.zeros(cf.n_neurons)
    for _ in range(2000):
        q = np.clip(q + rng.normal(0, 0.01, q.shape), -0.5, 0.5)
        f = np.clip(f + rng.normal(0, 0.2, f.shape), -5, 5)
        te.append(ce(q, f))
        tf.append(cf(q, f))
        ne += ce.last_spikes()[0].sum(axis=0)
        nf += cf.last_spikes()[0].sum(axis=0)
    return ne, nf, np.concatenate(te), np.concatenate(tf), ce.n_neurons


def _reach_exact_and_fast(compiled, robot, dt):
    """A 1 s reach on the engine's compiled backend at both precisions: (x0, paths exact, fast)."""
    from spikeosc import engine
    from spikeosc.control.osc import Gains, TaskPD
    from spikeosc.sim.plant import Plant

    x0 = robot.fk(np.zeros(3))
    goal = x0 + np.array([0.04, -0.03, 0.05])
    logs = {}
    for precision in ("exact", "fast"):
        ctrl = NeuralController(compiled, dt=dt, seed=0, precision=precision)
        ep = engine.Episode(Plant(robot), ctrl, TaskPD(Gains()), 1.0, np.zeros(3),
                            target=lambda t: x0 + (goal - x0) * np.minimum(t, 0.5)[:, None] / 0.5)
        logs[precision] = engine.run(ep, backend="compiled")
        assert str(logs[precision]["backend"]) == "compiled"
    return x0, logs["exact"]["x"], logs["fast"]["x"]
