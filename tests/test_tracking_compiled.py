"""The `Tracking` terms (velocity feedforward, integral with anti-windup) on both engine backends.

Both backends call `control.osc.tracking_force`, the compiled backend on state it holds per
robot (the last target sample, the integrals), so the runs must agree bit for bit (q, f, tau,
x and every other log array, the PD's clip counters, the terms' state after the run). The
episodes use the default plant's non-idealities and sensor faults, as tests/test_engine.py's.
"""

from dataclasses import replace

import numpy as np
import pytest

from spikeosc import engine
from spikeosc.control.nullspace import PostureTask
from spikeosc.control.osc import AnalyticalController, Gains, TaskDamping, TaskPD, Tracking
from spikeosc.engine import Episode
from spikeosc.nef.neurons import NeurogridQIF
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime import NeuralController
from spikeosc.sim.plant import Plant

from test_engine import FAULTY, LOG_KEYS, Q0, _assert_same_logs, _assert_same_pd, _both, _ramp
from test_runtime import make_compiled

TRACKINGS = [Tracking(velocity_ff=True, integral=True), Tracking(velocity_ff=True), Tracking(integral=True)]
IDS = ["ff+integral", "ff", "integral"]
# Neurobot's target: 8-14 cm in 10 ms, then a hold, so f* passes the 5.5 N clip with each term
# set (the clip counting and the integral's anti-windup run; 24-28 of 800 robot-steps clipped)
FAR, FAST = (0.08, -0.05, 0.10), 0.01


def _assert_same_terms(pa, pb):
    """The PDs' tracking state after the two runs: last target sample, integrals, started."""
    xa, za, sa = pa.terms.state(pa.terms.z.shape[0])
    xb, zb, sb = pb.terms.state(pb.terms.z.shape[0])
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(za, zb)
    assert sa and sb


@pytest.fixture(scope="module")
def neurobot():
    return RobotModel.builtin("neurobot")


def _neurobot_episode(robot, tracking, controller=None, B=2, duration=0.4):
    pd = TaskPD(Gains(), tracking=tracking, dt=FAULTY.control_period)
    return Episode(Plant(robot, FAULTY, batch=B), controller or AnalyticalController(robot), pd, duration,
                   Q0, target=_ramp(robot.fk(np.zeros(3)), d=FAR, T=FAST),
                   reference=AnalyticalController(robot))


@pytest.mark.parametrize("tracking", TRACKINGS, ids=IDS)
def test_neurobot_analytical_tracking_backends_equal(neurobot, tracking):
    assert engine.backend_for(_neurobot_episode(neurobot, tracking)) == ("compiled", "")
    (a, ea), (b, eb) = _both(lambda: _neurobot_episode(neurobot, tracking))
    assert "python_because" not in engine.run(_neurobot_episode(neurobot, tracking))  # auto: compiled
    _assert_same_logs(a, b, extra=("tau_ref",))
    _assert_same_pd(ea.pd, eb.pd)
    _assert_same_terms(ea.pd, eb.pd)
    assert a["sensor_faults"].sum() > 0 and eb.pd.clipped_steps > 0
    # the terms acted: the same episode with the paper's f* gives another run
    plain = engine.run(_neurobot_episode(neurobot, None), backend="compiled")
    assert not np.array_equal(plain["f"], b["f"])
    z = eb.pd.terms.z
    assert (np.abs(z).max() > 0) == tracking.integral


def test_neurobot_qif_network_tracking_backends_equal_spike_for_spike(neurobot):
    comp = make_compiled(NeurogridQIF(), n=16)
    ctrls = []

    def episode():
        ctrls.append(NeuralController(comp, batch=2, seed=4))
        return _neurobot_episode(neurobot, TRACKINGS[0], controller=ctrls[-1], duration=0.3)

    (a, ea), (b, eb) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref",))
    _assert_same_pd(ea.pd, eb.pd)
    _assert_same_terms(ea.pd, eb.pd)
    np.testing.assert_array_equal(ctrls[0].spike_counts, ctrls[1].spike_counts)
    assert ctrls[0].spike_counts.sum() > 0 and not np.array_equal(a["tau"], a["tau_ref"])


def _fr3_episode(tracking, B=1, duration=0.25):
    """As run_reach builds the FR3's position task: posture task, damping on the host (the PD's
    kv 0) and the feedforward with the host's kv."""
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    home = np.asarray(prof.home)
    cfg = replace(prof.plant, sensor_fault_rate=0.01, fault_seed=2)
    terms = [PostureTask(robot, prof.posture), TaskDamping(robot, prof.gains.kv)]
    pd = TaskPD(replace(prof.gains, kv=(0.0, 0.0, 0.0)), tracking=tracking, dt=cfg.control_period,
                kv_ff=prof.gains.kv)
    q0 = home + 0.02 * np.arange(B)[:, None]
    return Episode(Plant(robot, cfg, batch=B), AnalyticalController(robot), pd, duration, q0,
                   target=_ramp(robot.fk(home), T=0.2), host=terms, reference=AnalyticalController(robot))


@pytest.mark.parametrize("tracking", TRACKINGS, ids=IDS)
def test_fr3_posture_host_damping_tracking_backends_equal(tracking):
    assert engine.backend_for(_fr3_episode(tracking)) == ("compiled", "")
    (a, ea), (b, eb) = _both(lambda: _fr3_episode(tracking))
    _assert_same_logs(a, b, extra=("tau_ref", "tau_ctrl"))
    _assert_same_pd(ea.pd, eb.pd)
    _assert_same_terms(ea.pd, eb.pd)
    assert np.abs(a["tau"] - a["tau_ctrl"]).max() > 0.1  # the host terms acted


def test_fr3_tracking_on_threads_gives_the_serial_run():
    out = []
    for parallel in (True, False):
        ep = _fr3_episode(TRACKINGS[0], B=3, duration=0.1)
        out.append((engine.run(ep, backend="compiled", parallel=parallel), ep))
    (a, ea), (b, eb) = out
    for key in (*LOG_KEYS, "tau_ctrl"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    _assert_same_terms(ea.pd, eb.pd)
    assert not np.array_equal(a["q"][:, 0], a["q"][:, 1])  # the robots differ


def test_a_pd_used_again_goes_on_from_its_state_on_either_backend(neurobot):
    """The terms' state is the PD's: a second episode with the same PD starts from the first
    one's last target sample and integrals, whichever backend ran either episode."""
    def two(first, second):
        ep = _neurobot_episode(neurobot, TRACKINGS[0], duration=0.2)
        engine.run(ep, backend=first)
        z_mid = ep.pd.terms.z.copy()
        ep2 = Episode(Plant(neurobot, FAULTY, batch=2), AnalyticalController(neurobot), ep.pd, 0.2, Q0,
                      target=_ramp(neurobot.fk(np.zeros(3)), d=FAR, T=FAST))
        return engine.run(ep2, backend=second), ep.pd, z_mid

    (a, pa, za), (b, pb, zb) = two("python", "python"), two("compiled", "python")
    (c, pc, zc) = two("python", "compiled")
    np.testing.assert_array_equal(za, zb)
    assert np.abs(za).max() > 0
    for key in LOG_KEYS:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        np.testing.assert_array_equal(a[key], c[key], err_msg=key)
    _assert_same_pd(pa, pb)
    _assert_same_pd(pa, pc)
    # and the carried state mattered: a fresh PD gives another second episode
    fresh = engine.run(_neurobot_episode(neurobot, TRACKINGS[0], duration=0.2), backend="compiled")
    assert not np.array_equal(fresh["f"][:1], a["f"][:1])
