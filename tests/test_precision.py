"""The runtime's precision setting (docs/precision.md): "fast" against "exact" within the stated
tolerance, on the polynomials, on single neurons and on a real Neurobot LIF network, open and
closed loop; and the settings it refuses."""

import math

import numpy as np
import pytest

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
    ce = NeuralController(neurobot_lif, dt=1e-3, decode=decode, seed=3, precision="exact", record=True)
    cf = NeuralController(neurobot_lif, dt=1e-3, decode=decode, seed=3, precision="fast", record=True)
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
    te, tf = np.concatenate(te), np.concatenate(tf)
    assert ne.sum() > 10 * ce.n_neurons  # > 5 Hz per neuron over the 2 s
    assert np.abs(ne - nf).max() <= 1
    rms = np.sqrt(np.mean(te ** 2))
    assert rms > 0.05
    assert np.sqrt(np.mean((te - tf) ** 2)) < 1e-3 * rms


def test_fast_precision_closed_loop_reach_matches_exact(neurobot_lif, neurobot):
    """The engine's compiled backend with the fast step: a 1 s Neurobot reach with the LIF network
    ends where the exact one does (end-effector paths within 1e-6 m)."""
    from spikeosc import engine
    from spikeosc.control.osc import Gains, TaskPD
    from spikeosc.sim.plant import Plant

    x0 = neurobot.fk(np.zeros(3))
    goal = x0 + np.array([0.04, -0.03, 0.05])
    logs = {}
    for precision in ("exact", "fast"):
        ctrl = NeuralController(neurobot_lif, dt=1e-3, seed=0, precision=precision)
        ep = engine.Episode(Plant(neurobot), ctrl, TaskPD(Gains()), 1.0, np.zeros(3),
                            target=lambda t: x0 + (goal - x0) * np.minimum(t, 0.5)[:, None] / 0.5)
        logs[precision] = engine.run(ep, backend="compiled")
        assert str(logs[precision]["backend"]) == "compiled"
    xe, xf = logs["exact"]["x"], logs["fast"]["x"]
    assert np.linalg.norm(xe[-1] - x0) > 0.02  # it moved
    assert np.abs(xe - xf).max() < 1e-6


def test_precision_settings_it_refuses(neurobot_lif):
    with pytest.raises(ControllerConfigError, match="not available for the qif"):
        from spikeosc.experiments.speed import synthetic

        NeuralController(synthetic(NeurogridQIF(), n=16), precision="fast")
    with pytest.raises(ControllerConfigError, match="tau_rc / 8"):
        NeuralController(neurobot_lif, dt=5e-3, control_period=5e-3, latency=0.0, usb_period=0.0,
                         precision="fast")
    with pytest.raises(ControllerConfigError, match="precision 'single'"):
        NeuralController(neurobot_lif, precision="single")


def test_cli_precision_check():
    from spikeosc.commands.common import UserError, check_neural_options
    from spikeosc.experiments.neural import NeuralOptions

    check_neural_options(NeuralOptions(neuron="lif", precision="fast"))
    with pytest.raises(UserError, match="--precision"):
        check_neural_options(NeuralOptions(neuron="qif", precision="fast"))
