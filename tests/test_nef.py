"""Encoders, tuning measurement, decoder solvers and pool compilation on real spiking neurons."""

import numpy as np
import pytest

from spikeosc.nef.compile import compile_controller, compile_pool, decode_error_pct
from spikeosc.nef.encoders import basis_pursuit_select, random_encoders
from spikeosc.nef.neurons import LIF, NeurogridQIF
from spikeosc.nef.paper import table1
from spikeosc.nef.solvers import LstsqL2, choose_reg
from spikeosc.nef.tuning import mesh, measured_rates, pool_drive, response_matrix


@pytest.fixture(scope="module")
def fac():
    return table1()


def test_lstsq_l2_equals_nengo():
    nengo = pytest.importorskip("nengo")
    rng = np.random.default_rng(0)
    m = NeurogridQIF()
    p = m.sample(80, rng)
    A = m.rates(pool_drive(m, random_encoders(80, 3, rng), mesh(3, 6)), p)
    Y = rng.standard_normal((A.shape[0], 2))
    for reg in (1e-3, 0.01, 0.1):
        ours = LstsqL2(reg=reg)(A, Y)
        ref, _ = nengo.solvers.LstsqL2(reg=reg)(A, Y)
        np.testing.assert_allclose(ours, ref, rtol=1e-7, atol=1e-12 * np.abs(ref).max())


def test_choose_reg_validates_on_held_out_rows():
    rng = np.random.default_rng(1)
    A = rng.uniform(0, 100, (200, 40))
    Y = A[:, :2] @ np.array([[0.01, 0.0], [0.0, 0.02]]) + 0.3 * rng.standard_normal((200, 2))
    reg, errs = choose_reg(A, Y, regs=(1e-4, 1e-2, 1.0), rng=rng)
    assert reg in (1e-4, 1e-2, 1.0) and errs.shape == (3,)
    assert errs[2] > errs.min()  # heavy regularization loses to a validated one


def test_random_encoders_are_unit_and_uniform():
    e = random_encoders(5000, 3, np.random.default_rng(2))
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0)
    assert np.all(np.abs(e.mean(axis=0)) < 0.05)


def test_mesh_is_the_paper_grid():
    S = mesh(3, 10)
    assert S.shape == (1000, 3)
    np.testing.assert_allclose(np.unique(S[:, 0]), np.linspace(-1, 1, 10))


def test_measured_tuning_is_vectorized_seeded_and_near_closed_form():
    rng = np.random.default_rng(3)
    m = NeurogridQIF()
    n = 40
    p = m.sample(n, rng)
    E = random_encoders(n, 3, rng)
    S = mesh(3, 5)
    U = pool_drive(m, E, S)
    A = measured_rates(m, p, U, seed=7)
    assert A.shape == (125, n)
    np.testing.assert_array_equal(A, measured_rates(m, p, U, seed=7))  # same seed, same rates
    assert not np.array_equal(A, measured_rates(m, p, U, seed=8))
    # rates come from exact spike intervals, not counts: no 1 / window steps
    on = A > 0
    assert np.mean(np.abs(A[on] * 0.025 - np.round(A[on] * 0.025)) > 1e-3) > 0.9
    ana = m.rates(U, p)
    on = ana > 50
    assert np.median(np.abs(A[on] - ana[on]) / ana[on]) < 0.1
    # input spike noise makes a few sub-threshold neurons fire now and then, as on the chip
    assert np.mean(A[ana == 0] > 0) < 0.05
    # Poisson input is noisier than the accumulate-and-fire FPGA generator
    Ap = measured_rates(m, p, U, seed=7, input_mode="poisson")
    assert np.mean(np.abs(Ap - ana)) > np.mean(np.abs(A - ana))


def test_measured_lif_matches_its_closed_form():
    rng = np.random.default_rng(4)
    m = LIF()
    p = m.sample(30, rng)
    U = pool_drive(m, random_encoders(30, 2, rng), mesh(2, 7))
    A = measured_rates(m, p, U, dt=1e-3, t_settle=0.02, t_window=0.5)
    np.testing.assert_allclose(A, m.rates(U, p), atol=2.0 / 0.5 + 1e-9)


def _pool_error(pool, encoders, n, seed, tuning="analytic", neuron="qif"):
    rng = np.random.default_rng(seed)
    cp = compile_pool(pool, neurons=n, neuron=neuron, encoders=encoders, tuning=tuning, rng=rng,
                      n_mesh=7, n_test=200)
    return cp


def test_basis_pursuit_beats_random_at_equal_n(fac):
    pool = fac.pools[0]
    bp, rnd = [], []
    for seed in range(3):
        bp.append(_pool_error(pool, "basis-pursuit", 24, seed).decode_error.max())
        rnd.append(_pool_error(pool, "random", 24, seed).decode_error.max())
    assert np.mean(bp) < np.mean(rnd)


def test_basis_pursuit_select_keeps_informative_candidates():
    rng = np.random.default_rng(5)
    A = rng.uniform(0, 1, (300, 50))
    A[:, 10:] *= 0.0  # forty silent candidates
    A[:, 10:20] = rng.uniform(0, 1, (300, 10))  # ten of them are noise, unrelated to Y
    Y = A[:, :5] @ rng.uniform(1, 2, (5, 2))
    keep, rows = basis_pursuit_select(A, Y, 5)
    assert set(keep) == set(range(5))
    keep, _ = basis_pursuit_select(A, Y, 25)  # more than the live ones: ties broken, no crash
    assert len(keep) == 25 and set(range(5)) <= set(keep)


def test_compile_pool_measured_qif_small(fac):
    cp = _pool_error(fac.pools[4], "basis-pursuit", 64, 0, tuning="measured")
    n_out = len(cp.outputs)
    assert cp.encoders.shape == (64, 3) and cp.decoders.shape == (64, n_out)
    assert cp.rates.shape == (343, 64) and cp.mesh.shape == (343, 3)
    assert all(v.shape == (64,) for v in cp.params.values())
    assert np.all(cp.decode_error < 5.0), cp.decode_error
    # the decoders fit the targets on the mesh: y ~= A d
    assert max(cp.info["train_error"]) < 5.0


def test_compile_lif_analytic_small(fac):
    cp = _pool_error(fac.pools[1], "random", 64, 1, tuning="analytic", neuron="lif")
    assert cp.neuron == "lif" and np.all(cp.decode_error < 5.0)


def test_decode_error_is_percent_of_range():
    Y = np.array([[0.0], [1.0], [2.0], [3.0]])
    err = decode_error_pct(Y + 0.1, Y, np.array([[0.0, 2.0]]))
    np.testing.assert_allclose(err, [5.0])


def test_neurobot_256_qif_basis_pursuit_measured_within_3_percent(fac):
    # the acceptance bar: every sub-function within 3 % of its range, held out, measured
    ctrl = compile_controller(fac, neurons=256, neuron="qif", encoders="basis-pursuit",
                              tuning="measured", seed=0)
    errs = np.concatenate([p.decode_error for p in ctrl.pools])
    assert len(ctrl.pools) == 5 and errs.size == 10
    assert np.all(errs <= 3.0), errs
    assert ctrl.n_neurons == 1280 and ctrl.build_time_s > 0


def test_factor_robot_pools_compile():
    factor = pytest.importorskip("spikeosc.factor")
    from spikeosc.robots import RobotModel

    fz = factor.factor_robot(RobotModel.builtin("neurobot"))
    ctrl = compile_controller(fz, neurons=16, tuning="analytic", n_mesh=5, n_test=50)
    assert [p.domain for p in ctrl.pools] == [tuple(p.domain) for p in fz.pools]
    assert ctrl.outputs == tuple(fz.outputs)


def test_bad_settings_are_rejected(fac):
    rng = np.random.default_rng(0)
    for kw in ({"neuron": "hh"}, {"encoders": "pca"}, {"tuning": "guess"}, {"neurons": 0}):
        with pytest.raises(ValueError):
            compile_pool(fac.pools[0], rng=rng, n_mesh=3, **kw)
    with pytest.raises(ValueError):
        response_matrix(LIF(), LIF().sample(3, rng), random_encoders(3, 2, rng), mesh(2, 3),
                        tuning="guess")
