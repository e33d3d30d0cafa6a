"""The inertia law (Gamma = J^T Lambda S^-1 f* + Gamma_g, issue 17) on both engine backends.

Both backends call `control.osc.inertia_torque` (Lambda from `task_inertia_law`, the damped
inverse `damped_inverse_law`), the compiled one with the host's J, Gamma_g and M at the measured
state, so the runs agree bit for bit; the episodes use the default plant's non-idealities and
sensor faults, as tests/test_engine.py's.
"""

from dataclasses import replace

import numpy as np
import pytest

from spikeosc import engine
from spikeosc.control.nullspace import PostureTask
from spikeosc.control.osc import (LAMBDA_DAMPING, AnalyticalController, Gains, TaskDamping, TaskPD,
                                  damped_inverse, inertia_map, nominal_task_mass)
from spikeosc.engine import Episode
from spikeosc.experiments.neural import BuildExtras, NeuralOptions, compile_for
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime import NeuralController
from spikeosc.sim.plant import Plant

from test_engine import FAULTY, Q0, _assert_same_logs, _assert_same_pd, _both, _ramp


@pytest.fixture(scope="module")
def neurobot():
    return RobotModel.builtin("neurobot")


def test_damped_inverse_is_the_documented_formula():
    """Against the formula written out in NumPy: per-block scaling, eigenvalues s -> s/(s^2+rho^2)."""
    rng = np.random.default_rng(2)
    for m in (3, 6):
        X = rng.normal(size=(m, m))
        w = np.r_[[2.0] * 3, [0.1] * (m - 3)]  # blocks of other units (kg^-1, kg^-1 m^-2)
        A = w[:, None] * (X @ X.T) * w[None, :]
        c = np.repeat([np.trace(A[i:i + 3, i:i + 3]) / 3 for i in range(0, m, 3)], 3)
        d = 1.0 / np.sqrt(c)
        s, V = np.linalg.eigh(d[:, None] * A * d[None, :])
        want = d[:, None] * ((V * (s / (s**2 + LAMBDA_DAMPING**2))) @ V.T) * d[None, :]
        np.testing.assert_allclose(damped_inverse(A), want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    with pytest.raises(ValueError, match="3 x 3 or 6 x 6"):
        damped_inverse(np.eye(4))


def test_inertia_law_torque_is_its_map(neurobot):
    """The controller's torque is W(q) f* + Gamma_g with W = J^T Lambda S^-1 (inertia_map)."""
    ctrl = AnalyticalController(neurobot, law="inertia")
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.4, 0.4, (5, 3))
    f = rng.uniform(-5, 5, (5, 3))
    want = np.array([inertia_map(neurobot, a, "position", ctrl.scale) @ b + neurobot.gravity(a)
                     for a, b in zip(q, f)])
    np.testing.assert_allclose(ctrl(q, f), want, rtol=1e-12, atol=1e-12)
    # and not the jt law's
    assert np.abs(AnalyticalController(neurobot)(q, f) - want).max() > 1e-3


def _neurobot_episode(robot, controller=None, B=2, duration=0.4):
    ref = AnalyticalController(robot, law="inertia")
    return Episode(Plant(robot, FAULTY, batch=B), controller or AnalyticalController(robot, law="inertia"),
                   TaskPD(Gains()), duration, Q0, target=_ramp(robot.fk(np.zeros(3)), d=(0.08, -0.05, 0.1)),
                   reference=ref)


def test_neurobot_inertia_law_backends_equal(neurobot):
    assert engine.backend_for(_neurobot_episode(neurobot)) == ("compiled", "")
    (a, ea), (b, eb) = _both(lambda: _neurobot_episode(neurobot))
    _assert_same_logs(a, b, extra=("tau_ref",))
    _assert_same_pd(ea.pd, eb.pd)
    assert a["sensor_faults"].sum() > 0
    # the law acted: the jt law's episode runs another path
    ep = _neurobot_episode(neurobot)
    ep.controller = AnalyticalController(neurobot)
    jt = engine.run(ep, backend="compiled")
    assert np.abs(jt["x"] - b["x"]).max() > 1e-4


def test_neurobot_inertia_network_with_inertia_reference_backends_equal(neurobot):
    """A layered inertia-law network (16 LIF per pool) against the analytical inertia reference."""
    prof = robot_profile(neurobot)
    comp = compile_for(neurobot, NeuralOptions(neurons=16, neuron="lif", tuning="analytic"), 0, prof,
                       extras=BuildExtras(law="inertia"))
    ctrls = []

    def episode():
        ctrls.append(NeuralController(comp, batch=2, seed=4))
        return _neurobot_episode(neurobot, controller=ctrls[-1], duration=0.25)

    (a, _), (b, _) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref",))
    np.testing.assert_array_equal(ctrls[0].spike_counts, ctrls[1].spike_counts)
    assert ctrls[0].spike_counts.sum() > 0


def test_fr3_inertia_law_with_posture_and_damping_backends_equal():
    """The FR3's position task as run_reach builds it (posture task, host damping), inertia law."""
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    home = np.asarray(prof.home)
    cfg = replace(prof.plant, sensor_fault_rate=0.01, fault_seed=2)

    def episode():
        terms = [PostureTask(robot, prof.posture), TaskDamping(robot, prof.gains.kv)]
        law = AnalyticalController(robot, law="inertia", home=home)
        return Episode(Plant(robot, cfg, batch=1), law, TaskPD(replace(prof.gains, kv=(0.0, 0.0, 0.0))),
                       0.25, home, target=_ramp(robot.fk(home), T=0.2), host=terms,
                       reference=AnalyticalController(robot, law="inertia", home=home))

    assert engine.backend_for(episode()) == ("compiled", "")
    (a, ea), (b, eb) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref", "tau_ctrl"))
    _assert_same_pd(ea.pd, eb.pd)
    np.testing.assert_array_equal(a["tau_ctrl"], a["tau_ref"])  # the controller is the reference
    assert np.all(nominal_task_mass(robot, home) > 0)
