"""The pose task (6-D f*: force and moment) on both engine backends, and its orientation error.

Both backends call the same compiled laws (`control.osc.pose_force`, `orientation_error_into`,
`tracking_force` on 6 rows, `analytical_torque` and `damping_torque` with the 6 x n J,
`control.nullspace.posture_torque` with the damped 6 x 6 filter), so FR3 pose episodes must
agree bit for bit: every log array (orientation_error too), the PD's clip counters, the
tracking terms' state, a network's spikes. The episodes are run_reach's for the FR3's pose task
(posture task, damping on the host) with sensor faults on.
"""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spikeosc import engine
from spikeosc.control.nullspace import PostureTask
from spikeosc.control.osc import AnalyticalController, PosePD, TaskDamping, Tracking, orientation_error
from spikeosc.engine import Episode
from spikeosc.nef.neurons import NeurogridQIF
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime import NeuralController
from spikeosc.sim.plant import Plant

from test_engine import LOG_KEYS, _assert_same_logs, _assert_same_pd, _both
from test_runtime import FakeCompiled, FakePool
from test_tracking_compiled import _assert_same_terms

FR3 = RobotModel.builtin("fr3")
PROF = robot_profile(FR3)
HOME = np.asarray(PROF.home)
R0 = FR3.pose_terms(HOME)[1]
KV6 = tuple(PROF.gains.kv) + (PROF.orientation.kw,) * 3
BOTH = Tracking(velocity_ff=True, integral=True)


def _target(d=(0.03, -0.02, 0.04), T=0.2):
    x0 = FR3.fk(HOME)
    return lambda t: x0 + np.array(d) * np.minimum(t, T)[:, None] / T


def _pose_episode(tracking=None, controller=None, B=1, duration=0.25, law="jt", host=True,
                  d=(0.03, -0.02, 0.04)):
    """run_reach's FR3 pose episode: posture task in the pose's null space, the damping on the
    host (the PD's kv and kw 0; the feedforward with the host's), the start orientation held.
    host=False: no host terms, the PD's own damping (and the compiled loop the position task's
    tests compile for their episodes without host terms: a cold Numba cache compiles less)."""
    cfg = replace(PROF.plant, sensor_fault_rate=0.01, fault_seed=2)
    g, o = PROF.gains, PROF.orientation
    terms = []
    if host:
        terms = [PostureTask(FR3, PROF.posture, task="pose"), TaskDamping(FR3, KV6)]
        g, o = replace(g, kv=(0.0, 0.0, 0.0)), replace(o, kw=0.0)
    pd = PosePD(FR3, g, o, R0, tracking=tracking, dt=cfg.control_period, kv_ff=KV6)
    q0 = HOME + 0.02 * np.arange(B)[:, None]
    return Episode(Plant(FR3, cfg, batch=B), controller or AnalyticalController(FR3, law=law, task="pose"),
                   pd, duration, q0, target=_target(d), host=terms,
                   reference=AnalyticalController(FR3, task="pose"))


@pytest.mark.parametrize("near_half_turn", [False, True], ids=["any", "within-8-deg-of-half-turn"])
def test_orientation_error_is_scipys_rotation_vector(near_half_turn):
    """e(R_des, R) is the rotation vector of R_des R^T (scipy's matrix logarithm), also where
    the compiled branch reads the axis from the symmetric part (c < HALF_TURN_COS)."""
    rng = np.random.default_rng(7)
    R = Rotation.random(400, random_state=5).as_matrix()
    if near_half_turn:  # R_des R^T = a rotation by 172..180 deg about a random axis
        axis = rng.normal(size=(400, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        angle = np.pi - np.deg2rad(rng.uniform(1e-3, 8.0, 400))
        R_des = Rotation.from_rotvec(axis * angle[:, None]).as_matrix() @ R
    else:
        R_des = Rotation.random(400, random_state=6).as_matrix()
    for Rd, Rb in zip(R_des, R):
        want = Rotation.from_matrix(Rd @ Rb.T).as_rotvec()
        np.testing.assert_allclose(orientation_error(Rd, Rb), want, rtol=0, atol=1e-12)
    if near_half_turn:  # the branch ran: every angle above 172 deg
        angles = [np.linalg.norm(orientation_error(Rd, Rb)) for Rd, Rb in zip(R_des, R)]
        assert min(angles) > np.deg2rad(172.0)
    assert np.array_equal(orientation_error(R[0], R[0]), np.zeros(3))


@pytest.mark.parametrize("tracking", [None, BOTH], ids=["paper", "ff+integral"])
def test_fr3_pose_analytical_backends_equal(tracking):
    assert engine.backend_for(_pose_episode(tracking)) == ("compiled", "")
    (a, ea), (b, eb) = _both(lambda: _pose_episode(tracking))
    _assert_same_logs(a, b, extra=("tau_ref", "tau_ctrl", "orientation_error"))
    _assert_same_pd(ea.pd, eb.pd)
    assert a["f"].shape[-1] == 6 and a["orientation_error"].max() > 1e-3
    assert np.abs(a["tau"] - a["tau_ctrl"]).max() > 0.1  # the host terms acted
    if tracking is not None:
        _assert_same_terms(ea.pd, eb.pd)
        assert np.abs(eb.pd.terms.z[:, 3:]).max() > 0  # the orientation rows integrated


def test_fr3_pose_pd_damping_and_clip_backends_equal():
    """The PD's own damping (no host terms) and a far target that clips f*."""
    mk = lambda: _pose_episode(host=False, duration=0.15, d=(0.3, -0.2, 0.2))  # noqa: E731
    (a, ea), (b, eb) = _both(mk)
    _assert_same_logs(a, b, extra=("tau_ref", "orientation_error"))
    _assert_same_pd(ea.pd, eb.pd)
    assert eb.pd.clipped_steps > 0


def _fr3_pose_network(n=16, seed=0):
    """A small spiking network with the FR3 pose controller's inputs (q0..q6, f0..f5) and
    outputs (tau0..tau6): three 3-D pools of n QIF neurons, decoders fit to smooth torques."""
    model = NeurogridQIF()
    rng = np.random.default_rng(seed)
    fl, ml = PROF.gains.force_limit, PROF.orientation.moment_limit
    spec = ((("q1", "f0", "f3"), ("tau0", "tau1")), (("q3", "f1", "f4"), ("tau2", "tau3")),
            (("q5", "f2", "f5"), ("tau4", "tau5", "tau6")))
    pools = []
    for domain, outs in spec:
        hi = np.array([3.0, fl, ml])
        enc = rng.normal(size=(n, 3))
        enc /= np.linalg.norm(enc, axis=1, keepdims=True)
        params = model.sample(n, rng)
        s = rng.uniform(-1, 1, (1000, 3))
        A = model.rates(model.drive(s @ enc.T, 3), params)
        Y = np.stack([0.2 * np.sin(s[:, 0] + k) * s[:, 1] + 0.1 * s[:, 2] for k in range(len(outs))], axis=1)
        dec = np.linalg.solve(A.T @ A + (0.1 * A.max()) ** 2 * len(s) * np.eye(n), A.T @ Y)
        pools.append(FakePool(domain, -hi, hi, outs, enc, model.name, params, dec))
    inputs = tuple(f"q{i}" for i in range(7)) + tuple(f"f{i}" for i in range(6))
    return FakeCompiled(pools, [model] * 3, inputs, tuple(f"tau{i}" for i in range(7)))


def test_fr3_pose_qif_network_backends_equal_spike_for_spike():
    comp = _fr3_pose_network()
    ctrls = []

    def episode():
        ctrls.append(NeuralController(comp, batch=1, seed=4, control_period=PROF.plant.control_period))
        return _pose_episode(BOTH, controller=ctrls[-1], duration=0.1, host=False)

    assert engine.backend_for(episode()) == ("compiled", "")
    ctrls.clear()
    (a, ea), (b, eb) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref", "orientation_error"))
    _assert_same_pd(ea.pd, eb.pd)
    _assert_same_terms(ea.pd, eb.pd)
    np.testing.assert_array_equal(ctrls[0].spike_counts, ctrls[1].spike_counts)
    assert ctrls[0].spike_counts.sum() > 0 and not np.array_equal(a["tau"], a["tau_ref"])


def test_fr3_pose_on_threads_gives_the_serial_run():
    out = []
    for parallel in (True, False):
        ep = _pose_episode(BOTH, B=3, duration=0.05)
        out.append((engine.run(ep, backend="compiled", parallel=parallel), ep))
    (a, ea), (b, eb) = out
    for key in (*LOG_KEYS, "tau_ctrl", "orientation_error"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    _assert_same_terms(ea.pd, eb.pd)
    assert not np.array_equal(a["q"][:, 0], a["q"][:, 1])  # the robots differ


def test_fr3_pose_inertia_law_backends_equal():
    """The pose task's inertia law (J^T Lambda S^-1 f* + G with the 6-D Lambda: `inertia_torque`)."""
    mk = lambda: _pose_episode(law="inertia", duration=0.15)  # noqa: E731
    assert engine.backend_for(mk()) == ("compiled", "")
    (a, ea), (b, eb) = _both(mk)
    _assert_same_logs(a, b, extra=("tau_ref", "tau_ctrl", "orientation_error"))
    _assert_same_pd(ea.pd, eb.pd)
    assert np.abs(a["tau_ctrl"] - a["tau_ref"]).max() > 1e-3  # the law is not the reference's jt


def test_a_position_controller_under_the_pose_pd_is_refused():
    ep = _pose_episode(controller=AnalyticalController(FR3), duration=0.01)  # f* of 3, PD's of 6
    with pytest.raises(ValueError, match="takes f\\* of 3; the task PD gives 6"):
        engine.run(ep, backend="compiled")
