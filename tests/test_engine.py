"""The one closed-loop engine: its compiled and Python backends give the same run.

Every comparison is bit for bit (assert_array_equal): both backends call the same compiled
plant physics (sim/physics.py), the same control laws (control/osc.py, control/nullspace.py),
the same network kernels, and the compiled host kinematics call the MuJoCo functions that
RobotModel calls, in its order. The episodes use every plant non-ideality of the default
PlantConfig (motor response, asymmetric friction, quantized encoders, filtered velocity) and
sensor faults, so a drift in any of them shows.
"""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from spikeosc import engine
from spikeosc.control.nullspace import PostureTask
from spikeosc.control.osc import AnalyticalController, Gains, TaskDamping, TaskPD
from spikeosc.engine import Episode, NotCompiled, SpikeRaster
from spikeosc.nef.neurons import LIF, NeurogridQIF
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime import NeuralController
from spikeosc.sim.loop import MAX_FAULT_RUN, run_loop
from spikeosc.sim.plant import Plant, PlantConfig

from test_network_pin import _layered
from test_runtime import make_compiled

FAULTY = replace(PlantConfig(), sensor_fault_rate=0.02, fault_seed=3)
Q0 = np.deg2rad([5.0, -4.0, 6.0])
LOG_KEYS = ("t", "q", "q_meas", "x", "x_des", "f", "tau", "sensor_faults", "sensor_fault_readings")


def _ramp(x0, d=(0.03, -0.02, 0.04), T=0.1):
    return lambda t: x0 + np.array(d) * np.minimum(t, T)[:, None] / T


def _both(make_episode):
    """Run a fresh episode on each backend; ((log, episode) python, (log, episode) compiled)."""
    out = []
    for backend in ("python", "compiled"):
        ep = make_episode()
        out.append((engine.run(ep, backend=backend), ep))
    return out


def _assert_same_logs(a, b, extra=()):
    assert str(a["backend"]) == "python" and str(b["backend"]) == "compiled"
    assert sorted(set(a) - {"backend"}) == sorted(set(b) - {"backend"})
    for key in (*LOG_KEYS, *extra):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def _assert_same_pd(pa, pb):
    assert (pa.steps, pa.clipped_steps) == (pb.steps, pb.clipped_steps)
    np.testing.assert_array_equal(pa.clipped_components, pb.clipped_components)


@pytest.fixture(scope="module")
def neurobot():
    return RobotModel.builtin("neurobot")


def _analytical_episode(robot, cfg=FAULTY, duration=0.3, B=2, pd=None):
    return Episode(Plant(robot, cfg, batch=B), AnalyticalController(robot), pd or TaskPD(Gains()),
                   duration, Q0, target=_ramp(robot.fk(np.zeros(3))), reference=AnalyticalController(robot))


def test_neurobot_analytical_backends_equal(neurobot):
    (a, ea), (b, eb) = _both(lambda: _analytical_episode(neurobot))
    _assert_same_logs(a, b, extra=("tau_ref",))
    _assert_same_pd(ea.pd, eb.pd)
    assert ea.plant.time == eb.plant.time == pytest.approx(0.3)
    assert a["sensor_faults"].sum() > 0  # the fault path ran
    np.testing.assert_array_equal(a["tau"], a["tau_ref"])  # the reference is the same law
    # the Python backend is run_loop itself, whose log is what the commands read today
    c = run_loop(Plant(neurobot, FAULTY, batch=2), AnalyticalController(neurobot), TaskPD(Gains()),
                 _ramp(neurobot.fk(np.zeros(3))), 0.3, Q0, reference=AnalyticalController(neurobot))
    for key in LOG_KEYS:
        np.testing.assert_array_equal(a[key], c[key], err_msg=key)


def _neural_episodes(neurobot, comp, B, q0, duration, raster_steps):
    """(make_episode, ctrls, rasters): each call makes a fresh recording controller of B robots
    (seed 4) and its raster over raster_steps on a faulty plant, and keeps both."""
    ctrls, rasters = [], []

    def episode():
        ctrl = NeuralController(comp, batch=B, seed=4, record=True)
        rasters.append(SpikeRaster(ctrl, *raster_steps))
        ctrls.append(ctrl)
        return Episode(Plant(neurobot, FAULTY, batch=B), ctrl, TaskPD(Gains()), duration, q0,
                       target=_ramp(neurobot.fk(np.zeros(3))), reference=AnalyticalController(neurobot),
                       recorders=[rasters[-1]])

    return episode, ctrls, rasters


@pytest.mark.parametrize("model", [LIF(), NeurogridQIF()], ids=["lif", "qif"])
def test_neurobot_neural_backends_equal_spike_for_spike(neurobot, model):
    episode, ctrls, rasters = _neural_episodes(neurobot, make_compiled(model, n=64), 2, Q0, 0.3, (20, 120))
    (a, ea), (b, eb) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref",))
    _assert_same_pd(ea.pd, eb.pd)
    ca, cb = ctrls
    np.testing.assert_array_equal(ca._S, cb._S)  # every neuron's state
    np.testing.assert_array_equal(ca.spike_counts, cb.spike_counts)
    np.testing.assert_array_equal(ca.last_spikes(), cb.last_spikes())
    assert ca.transport_step == cb.transport_step == 300 * ca.n_sub
    np.testing.assert_array_equal(rasters[0].out, rasters[1].out)
    assert rasters[0].out.sum() > 100 and not np.array_equal(a["tau"], a["tau_ref"])
    # after the compiled run the controller goes on from where the loop left it
    q, f = np.zeros((2, 3)), np.ones((2, 3))
    np.testing.assert_array_equal(ca(q, f), cb(q, f))


def test_layered_network_backends_equal(neurobot):
    """A layered network's signals are relayed by the kernel, so the compiled loop feeds them."""
    comp = _layered(LIF(), n=48)
    ctrls = []

    def episode():  # the components of the test above: the same compiled loop, compiled once
        ctrls.append(NeuralController(comp, batch=2, seed=3, record=True))
        return Episode(Plant(neurobot, FAULTY, batch=2), ctrls[-1], TaskPD(Gains()), 0.2, Q0,
                       target=_ramp(neurobot.fk(np.zeros(3))), reference=AnalyticalController(neurobot),
                       recorders=[SpikeRaster(ctrls[-1], 0, 10)])

    (a, _), (b, _) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref",))
    np.testing.assert_array_equal(ctrls[0].spike_counts, ctrls[1].spike_counts)
    assert np.all(ctrls[0]._u[:, 6] != 0.0)  # the signal reached the downstream pools' inputs


def test_fr3_posture_and_host_damping_backends_equal():
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    home = np.asarray(prof.home)
    cfg = replace(prof.plant, sensor_fault_rate=0.01, fault_seed=2)

    def episode():
        terms = [PostureTask(robot, prof.posture), TaskDamping(robot, prof.gains.kv)]
        pd = TaskPD(replace(prof.gains, kv=(0.0, 0.0, 0.0)))
        return Episode(Plant(robot, cfg), AnalyticalController(robot), pd, 0.25, home,
                       target=_ramp(robot.fk(home), T=0.2), host=terms, reference=AnalyticalController(robot))

    (a, ea), (b, eb) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref", "tau_ctrl"))
    _assert_same_pd(ea.pd, eb.pd)
    assert np.abs(a["tau"] - a["tau_ctrl"]).max() > 0.1  # the host terms acted
    assert np.linalg.norm(a["x"][-1, 0] - a["x_des"][-1, 0]) < np.linalg.norm(a["x_des"][-1, 0] - a["x"][0, 0])


def test_blind_robot_stops_both_backends_at_the_same_step(neurobot):
    cfg = replace(PlantConfig(), sensor_fault_rate=1.0)
    (a, _), (b, _) = _both(lambda: _analytical_episode(neurobot, cfg=cfg))
    _assert_same_logs(a, b, extra=("tau_ref",))
    assert len(a["t"]) == MAX_FAULT_RUN + 1
    assert float(a["stopped_at_s"]) == float(b["stopped_at_s"])
    assert str(a["stop_reason"]) == str(b["stop_reason"])
    assert "unreadable for 50 consecutive readings" in str(b["stop_reason"])


def test_divergence_guard_stops_both_backends_with_the_same_reason(neurobot):
    # a PD 100x too stiff, undamped, without the torque limit, on a target 0.24 m away: a joint
    # passes the guard's speed bound within ~10 ms
    wild = Gains(kp=(8000.0,) * 3, kv=(0.0,) * 3, force_limit=1e6)
    cfg = replace(PlantConfig(), torque_limit_on=False)

    def episode():
        ep = _analytical_episode(neurobot, cfg=cfg, pd=TaskPD(wild), duration=1.0)
        ep.target = _ramp(neurobot.fk(np.zeros(3)), d=(0.2, -0.1, 0.1), T=0.05)
        return ep

    (a, _), (b, _) = _both(episode)
    assert "stop_reason" in a and "past the 15/s bound" in str(a["stop_reason"])
    _assert_same_logs(a, b, extra=("tau_ref",))
    assert str(a["stop_reason"]) == str(b["stop_reason"])
    assert float(a["stopped_at_s"]) == float(b["stopped_at_s"]) < 0.1


class _Bias:
    """A user's host term: a constant torque, no compiled implementation."""

    def __call__(self, q, qdot, f=None):
        return np.full_like(np.atleast_2d(q), 0.01)


def test_components_without_compiled_form_fall_back_or_raise(neurobot):
    ep = lambda **kw: Episode(Plant(neurobot), AnalyticalController(neurobot), TaskPD(Gains()), 0.05,  # noqa: E731
                              np.zeros(3), target=_ramp(neurobot.fk(np.zeros(3))), **kw)
    assert engine.backend_for(ep()) == ("compiled", "")
    seen = []
    cases = {"host term _Bias": dict(host=[_Bias()]), "on_step hooks": dict(hooks=[seen.append]),
             "online": dict(target_online=lambda k, t, plant: plant.robot.fk(np.zeros(3)))}
    for words, kw in cases.items():
        log = engine.run(ep(**kw))  # auto
        assert str(log["backend"]) == "python" and words in str(log["python_because"])
        assert len(log["t"]) == 50
        with pytest.raises(NotCompiled, match=words):
            engine.run(ep(**kw), backend="compiled")
    assert seen == list(range(50))  # the hook ran on the Python backend, once per step

    class Mine:
        def __call__(self, q, f):
            return np.zeros_like(q)

        def reset(self):
            pass

    with pytest.raises(NotCompiled, match="controller Mine"):
        engine.run(Episode(Plant(neurobot), Mine(), TaskPD(Gains()), 0.05, np.zeros(3),
                           target=_ramp(neurobot.fk(np.zeros(3)))), backend="compiled")
    with pytest.raises(ValueError, match="backend 'numba'"):
        engine.run(ep(), backend="numba")
    with pytest.raises(ValueError, match="needs a target"):
        Episode(Plant(neurobot), AnalyticalController(neurobot), TaskPD(Gains()), 0.05, np.zeros(3))
    with pytest.raises(ValueError, match="duration"):
        ep_bad = dict(target=_ramp(neurobot.fk(np.zeros(3))))
        Episode(Plant(neurobot), AnalyticalController(neurobot), TaskPD(Gains()), -1.0, np.zeros(3), **ep_bad)


def test_physics_vs_loop_times_both_sides(neurobot):
    from spikeosc.engine.timing import physics_vs_loop

    r = physics_vs_loop(neurobot, PlantConfig(), sim_s=0.2, repeats=2)
    assert r["substeps"] == 400 and r["physics_s"] > 0 and r["loop_s"] > 0
    assert r["ratio"] == pytest.approx(r["loop_s"] / r["physics_s"])
    # the loop steps the same physics and more, and it is not slower than the Python loop's
    # ~100 us per step of host overhead (a 2-core machine under load gives noisy medians)
    assert 1.0 < r["ratio"] < 20.0
    # a two-step episode: the run's setup, part of every loop's wall
    assert 0.0 < r["setup_s"] < r["loop_s"]


def _parallel_vs_serial(make_episode):
    """The same episode with the robots on Numba's threads and on one; (parallel, serial) logs."""
    out = []
    for parallel in (True, False):
        ep = make_episode()
        out.append((engine.run(ep, backend="compiled", parallel=parallel), ep))
    return out


@pytest.mark.parametrize("model", [LIF(), NeurogridQIF()], ids=["lif", "qif"])
def test_robots_on_threads_give_the_serial_run_bit_for_bit(neurobot, model):
    """Every robot's arithmetic and random streams are its own, so threads change nothing."""
    q0 = Q0 + np.deg2rad(np.arange(5.0))[:, None]  # five different robots
    episode, ctrls, rasters = _neural_episodes(neurobot, make_compiled(model, n=64), 5, q0, 0.2, (10, 60))
    (a, ea), (b, eb) = _parallel_vs_serial(episode)
    for key in (*LOG_KEYS, "tau_ref"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    _assert_same_pd(ea.pd, eb.pd)
    np.testing.assert_array_equal(ctrls[0]._S, ctrls[1]._S)
    np.testing.assert_array_equal(ctrls[0].spike_counts, ctrls[1].spike_counts)
    np.testing.assert_array_equal(rasters[0].out, rasters[1].out)
    assert a["sensor_faults"].sum() > 0 and rasters[0].out.sum() > 0
    assert not np.array_equal(a["q"][:, 0], a["q"][:, 1])  # the robots differ


def test_fr3_on_threads_with_host_terms_gives_the_serial_run(neurobot):
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    home = np.asarray(prof.home)
    cfg = replace(prof.plant, sensor_fault_rate=0.01, fault_seed=2)

    def episode():
        terms = [PostureTask(robot, prof.posture), TaskDamping(robot, prof.gains.kv)]
        q0 = home + 0.02 * np.arange(3)[:, None]
        return Episode(Plant(robot, cfg, batch=3), AnalyticalController(robot),
                       TaskPD(replace(prof.gains, kv=(0.0, 0.0, 0.0))), 0.1, q0,
                       target=_ramp(robot.fk(home), T=0.1), host=terms)

    (a, _), (b, _) = _parallel_vs_serial(episode)
    for key in (*LOG_KEYS, "tau_ctrl"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_exact_coordinate_maps_give_blas_bits():
    """The compiled host multiplies by Ainv in order instead of through BLAS only where that
    cannot change a bit: entries in {-1, 0, 1}, at most two nonzero per row and column."""
    from spikeosc.engine.compiled import exact_map

    neurobot_inv = np.linalg.inv(RobotModel.builtin("neurobot").A)
    assert exact_map(np.eye(7)) and exact_map(neurobot_inv)
    assert not exact_map(np.array([[1.0, 0.5], [0.0, 1.0]]))  # a gear ratio
    assert not exact_map(np.array([[1.0, 1.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))  # three terms
    rng = np.random.default_rng(0)
    for M in (neurobot_inv, neurobot_inv.T):
        for _ in range(2000):
            v = rng.normal(size=3) * 10.0 ** rng.integers(-8, 4)
            mine = np.array([sum((M[i, j] * v[j] for j in range(3)), 0.0) for i in range(3)])
            np.testing.assert_array_equal(mine, M @ v)


def test_true_x_is_the_plants_own_kinematics(neurobot):
    """The log's true x is MuJoCo's kinematics at the plant's qpos: the compiled backend reads it
    from the first substep's forward pass, the Python backend computes it (Plant.site_x); the two
    are equal bit for bit in every backend-equality test above. Against the q -> qpos round trip
    of RobotModel.fk (the log's x before): the same bits where the coordinate map is the identity
    (FR3), rounding level where it couples (Neurobot's q2 = qpos1 + qpos2)."""
    (a, _), (b, _) = _both(lambda: _analytical_episode(neurobot, duration=0.2))
    np.testing.assert_array_equal(a["x"], b["x"])
    fk = neurobot.fk(b["q"].reshape(-1, 3)).reshape(b["x"].shape)
    assert np.abs(b["x"] - fk).max() < 1e-15 and np.abs(b["x"] - b["x"][0]).max() > 1e-3
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    home = np.asarray(prof.home)
    log = engine.run(Episode(Plant(robot, prof.plant), AnalyticalController(robot), TaskPD(prof.gains),
                             0.05, home, target=_ramp(robot.fk(home), T=0.05)), backend="compiled")
    np.testing.assert_array_equal(log["x"], robot.fk(log["q"].reshape(-1, 7)).reshape(log["x"].shape))


def test_rk4_plant_gives_x_from_its_own_kinematics_pass(neurobot):
    """RK4's later stages overwrite the first substep's kinematics, so the compiled backend runs
    a kinematics pass of its own there (`compiled.x_in_step`); the backends still agree."""
    import mujoco

    from spikeosc.engine.compiled import x_in_step

    def episode():
        ep = _analytical_episode(neurobot, duration=0.1)
        ep.plant.model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
        return ep

    assert not x_in_step(episode().plant.model) and x_in_step(Plant(neurobot).model)
    (a, _), (b, _) = _both(episode)
    _assert_same_logs(a, b, extra=("tau_ref",))


def test_compiled_run_turns_mujocos_profiling_timers_off_and_back_on(neurobot):
    """The compiled loop runs MuJoCo without its profiling timers (mjcb_time NULL: mj_step still
    counts its calls in mjData.timer but adds no time) and restores the bindings' clock after."""
    from spikeosc.engine import mujoco_c as C

    assert C.timers_on()  # the bindings' default
    plant = Plant(neurobot)
    x0 = neurobot.fk(np.zeros(3))
    ep = Episode(plant, AnalyticalController(neurobot), TaskPD(Gains()), 0.05, np.zeros(3),
                 target=lambda t: np.broadcast_to(x0, (len(t), 3)))
    def timer():
        t = plant.data[0].timer[mujoco.mjtTimer.mjTIMER_STEP]
        return int(t.number), float(t.duration)

    engine.run(ep, backend="compiled")  # (its plant reset zeroes the timers)
    assert timer() == (50 * plant.substeps, 0.0)
    assert C.timers_on()
    mujoco.mj_step(plant.model, plant.data[0])  # the bindings' own call: timed again
    assert timer()[0] == 50 * plant.substeps + 1 and timer()[1] > 0.0
