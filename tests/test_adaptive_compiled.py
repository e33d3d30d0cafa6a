"""The adaptive pool (`runtime.adaptive.AdaptiveTerm`) on both engine backends.

Both backends call `runtime.adaptive.adaptive_robot` (the training signal J^T f*, the pool's
spiking neurons, transport, filters and PES), the compiled one per robot from its host-term
slot on the state the term holds, so the runs must agree bit for bit: the log (q, f, tau, x,
...), the learned decoders and the term's counters and clocks after the run. The episodes use
the default plant's non-idealities and sensor faults, as tests/test_engine.py's, and small pools
(64 neurons) so the pool learns within the 0.3 s episodes.
"""

from dataclasses import replace

import numpy as np
import pytest

from spikeosc import engine
from spikeosc.control.osc import AnalyticalController, Gains, TaskPD
from spikeosc.engine import Episode
from spikeosc.nef.neurons import NeurogridQIF
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime import NeuralController
from spikeosc.runtime.adaptive import AdaptiveConfig, AdaptiveTerm, draw_pool, input_box
from spikeosc.sim.plant import Plant

from test_engine import FAULTY, Q0, _assert_same_logs, _assert_same_pd, _ramp
from test_runtime import make_compiled

# kappa 15/s (the default) on 64 neurons: after 0.3 s the decoders are ~1e-5 N m/Hz, the pool's
# torque ~1e-3 N m; still_speed 0.3 rad/s weights the training signal by 0.4-1 on the ramp
CONFIGS = {"qif": AdaptiveConfig(neurons=64, neuron="qif", seed=2),
           "lif-velocity-still": AdaptiveConfig(neurons=64, neuron="lif", velocity=True, still_speed=0.3, seed=3)}


@pytest.fixture(scope="module")
def neurobot():
    return RobotModel.builtin("neurobot")


def _term(robot, cfg, B=2, decoders=None):
    lo, hi = input_box(robot_profile(robot), robot.n, cfg.speed_range, cfg.velocity)
    pool = draw_pool(robot.n, lo, hi, cfg, neuron=cfg.neuron)
    if decoders is not None:
        pool = replace(pool, decoders=decoders)
    return AdaptiveTerm(robot, pool, cfg, batch=B)


def _episode(robot, term, controller=None, B=2, duration=0.3, pd=None):
    return Episode(Plant(robot, FAULTY, batch=B), controller or AnalyticalController(robot),
                   pd or TaskPD(Gains()), duration, Q0, target=_ramp(robot.fk(np.zeros(3))), host=[term])


def _assert_same_terms(ta, tb):
    np.testing.assert_array_equal(ta.decoders, tb.decoders)
    np.testing.assert_array_equal(ta.activities, tb.activities)
    np.testing.assert_array_equal(ta._S, tb._S)  # every neuron's state
    np.testing.assert_array_equal(ta._ring, tb._ring)
    assert (ta._k, ta.steps, ta.trained_s) == (tb._k, tb.steps, tb.trained_s)
    assert ta.stats() == tb.stats()  # clipped inputs, largest torque, decoder norms


def _run_both(robot, make_term, make_controller=None, episodes=1, backends=("python", "compiled")):
    """One term per backend, run for `episodes` episodes in a row on it; [(logs, term, pds)]."""
    out = []
    for backend in backends:
        term, logs, pds = make_term(), [], []
        for _ in range(episodes):
            ep = _episode(robot, term, make_controller() if make_controller else None, B=term.batch)
            logs.append(engine.run(ep, backend=backend))
            pds.append(ep.pd)
        out.append((logs, term, pds))
    return out


@pytest.mark.parametrize("name", list(CONFIGS))
def test_analytical_with_learning_pool_backends_equal(neurobot, name):
    cfg = CONFIGS[name]
    assert engine.backend_for(_episode(neurobot, _term(neurobot, cfg))) == ("compiled", "")
    (la, ta, pa), (lb, tb, pb) = _run_both(neurobot, lambda: _term(neurobot, cfg))
    _assert_same_logs(la[0], lb[0], extra=("tau_ctrl",))
    _assert_same_pd(pa[0], pb[0])
    _assert_same_terms(ta, tb)
    assert la[0]["sensor_faults"].sum() > 0
    # the pool learned and acted: its decoders moved and its torque is in tau
    assert np.abs(tb.decoders).max() > 1e-7 and tb.trained_s == pytest.approx(0.3)
    assert not np.array_equal(lb[0]["tau"], lb[0]["tau_ctrl"])
    assert not np.array_equal(tb.decoders[0], tb.decoders[1])  # each robot learns its own


def test_neural_controller_with_learning_pool_backends_equal_two_episodes(neurobot):
    """A 16-neuron-per-pool QIF network with the pool, two episodes in a row on the same term
    (the decoders and the clocks carried on); the second episode's pool starts from the first's
    decoders, so it differs from a fresh pool's."""
    comp = make_compiled(NeurogridQIF(), n=16)
    cfg = CONFIGS["qif"]
    ctrl = lambda: NeuralController(comp, batch=2, seed=4)  # noqa: E731
    (la, ta, _), (lb, tb, _) = _run_both(neurobot, lambda: _term(neurobot, cfg), ctrl, episodes=2)
    for a, b in zip(la, lb):
        _assert_same_logs(a, b, extra=("tau_ctrl",))
    _assert_same_terms(ta, tb)
    # reset() restarts the transport clock at each episode, not the decoders or the counters
    assert tb.steps == 600 and tb._k == 300 * tb.n_sub and tb.trained_s == pytest.approx(0.6)
    fresh = _run_both(neurobot, lambda: _term(neurobot, cfg), ctrl, backends=("compiled",))[0]
    assert np.array_equal(fresh[0][0]["tau"], lb[0]["tau"])  # episode 1 is a fresh pool's
    assert not np.array_equal(fresh[0][0]["tau"], lb[1]["tau"])
    # a compiled episode after a Python one goes on from the term's state as a Python one does
    (lc, tc, _), = _run_both(neurobot, lambda: _term(neurobot, cfg), ctrl, backends=("python",))
    engine.run(_episode(neurobot, tc, ctrl()), backend="compiled")
    _assert_same_terms(ta, tc)


def test_frozen_pool_backends_equal(neurobot):
    """A frozen pool with learned decoders: the same torques on both, the decoders untouched."""
    cfg = CONFIGS["qif"]
    learned = _run_both(neurobot, lambda: _term(neurobot, cfg, B=1), backends=("compiled",))[0][1].decoders[0]

    def frozen():
        term = _term(neurobot, cfg, decoders=learned)
        term.freeze()
        return term

    (la, ta, _), (lb, tb, _) = _run_both(neurobot, frozen)
    _assert_same_logs(la[0], lb[0], extra=("tau_ctrl",))
    _assert_same_terms(ta, tb)
    np.testing.assert_array_equal(tb.decoders, np.broadcast_to(learned, tb.decoders.shape))
    assert tb.trained_s == 0.0 and tb.steps == 300
    assert not np.array_equal(lb[0]["tau"], lb[0]["tau_ctrl"])  # the loaded decoders act


def test_pool_robots_on_threads_equal_one_thread(neurobot):
    cfg = CONFIGS["lif-velocity-still"]
    runs = []
    for parallel in (False, True):
        term = _term(neurobot, cfg, B=3)
        runs.append((engine.run(_episode(neurobot, term, B=3), backend="compiled", parallel=parallel), term))
    (a, ta), (b, tb) = runs
    for key in ("q", "q_meas", "x", "f", "tau", "tau_ctrl", "sensor_faults"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    _assert_same_terms(ta, tb)


def test_pool_with_the_fr3_pose_task_backends_equal():
    """J^T f* of a 6-D f*: the training signal with the pose Jacobian (linear rows, then angular),
    which the compiled host computes for the pose task as RobotModel.pose_terms does."""
    from test_pose_compiled import FR3, _pose_episode

    runs = []
    for backend in ("python", "compiled"):
        term = _term(FR3, CONFIGS["qif"], B=1)
        ep = _pose_episode(host=False, duration=0.15)
        ep.host = (term,)
        runs.append((engine.run(ep, backend=backend), term))
    (a, ta), (b, tb) = runs
    _assert_same_logs(a, b, extra=("tau_ctrl", "orientation_error"))
    _assert_same_terms(ta, tb)
    assert a["f"].shape[-1] == 6 and np.abs(ta.decoders).max() > 0
