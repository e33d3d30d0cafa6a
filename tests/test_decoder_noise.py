"""The spike-noise model behind the choice of decoder regularization, checked against the real
spiking runtime: a constant input, the probabilistic decoder FPGA, the host filter."""

import numpy as np
import pytest

from spikeosc.factor import factor_robot
from spikeosc.nef import compile_controller
from spikeosc.nef.solvers import choose_reg, spike_noise_var
from spikeosc.runtime import NeuralController

TAU = 0.02


@pytest.fixture(scope="module")
def small(neurobot):
    return compile_controller(factor_robot(neurobot), neurons=64, neuron="lif", encoders="random",
                              tuning="analytic", seed=0, reg=0.01)


def test_predicted_noise_matches_the_runtime(small):
    q, f = np.array([[0.1, -0.2, 0.15]]), np.array([[1.0, -2.0, 0.5]])
    measured = {}
    for mode in ("probabilistic", "exact"):
        ctrl = NeuralController(small, seed=3, decode=mode, filter_tau=TAU)
        rec = []
        for k in range(12000):
            ctrl(q, f)
            if k >= 500:
                rec.append(ctrl.stream_rates[0] * ctrl.table.scale)
        measured[mode] = np.var(np.array(rec), axis=0)
    x = np.concatenate([q[0], f[0]])
    predicted = []
    for p, pool in enumerate(small.pools):
        idx = [small.inputs.index(n) for n in pool.domain]
        model = small.neuron_model(p)
        a = model.rates(model.drive(pool.scale(x[idx]) @ pool.encoders.T, pool.dim), pool.params)
        predicted.append(spike_noise_var(a[None, :], pool.decoders, TAU, "probabilistic"))
    predicted = np.concatenate(predicted)
    ratio = measured["probabilistic"] / predicted
    # Shot noise of Bernoulli-thinned spike trains; the variance estimate from ~11 s of a 20 ms
    # filter has ~10 % standard error, and the regular part of the trains adds a little.
    assert np.all(ratio > 0.7) and np.all(ratio < 1.4), ratio
    print("measured / predicted variance per stream:", np.round(ratio, 3))
    # With float weights every spike carries its own weight: far less noise than 8-bit thinning.
    assert np.all(measured["exact"] < 0.5 * measured["probabilistic"])


def test_noise_term_pushes_validation_to_stronger_regularization(small):
    pool = small.pools[0]
    rng = np.random.default_rng(0)
    A = pool.rates
    Y = A @ pool.decoders + 0.001 * rng.standard_normal((A.shape[0], pool.decoders.shape[1]))
    static, _ = choose_reg(A, Y, rng=np.random.default_rng(1))
    noisy, _ = choose_reg(A, Y, rng=np.random.default_rng(1), noise_t_avg=0.05)
    assert noisy > static
