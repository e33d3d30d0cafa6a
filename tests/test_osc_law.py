"""The full operational-space law (issue 17): the task inertia against MuJoCo's mass matrix, the
inertia law's straighter paths, the orientation error, the layered networks of the inertia law
and the pose task against the analytical law, and the flags through the console script."""

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spikeosc.control.osc import (INTEGRAL_SHARE, LAMBDA_DAMPING, AnalyticalController, Gains,
                                  PosePD, TaskPD, Tracking, damped_inverse, inertia_map,
                                  nominal_task_mass, orientation_error, task_inertia)
from spikeosc.experiments.neural import check_compiled_law
from spikeosc.experiments.osc_law import run_law_reach
from spikeosc.experiments.reach import plant_config
from spikeosc.factor import factor_robot
from spikeosc.factor.layered import evaluate_graph
from spikeosc.nef import compile_controller
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime.controller import NeuralController
from conftest import COLD_COMPILE_S

SCRIPT = Path(sys.executable).with_name("spikeosc")


def spikeosc(*args, timeout=COLD_COMPILE_S):
    cmd = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "spikeosc.cli"]
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=timeout)


def mujoco_lambda(robot, q, pose):
    """(J M^-1 J^T)^-1 straight from MuJoCo's mj_fullM and mj_jacSite, in qpos coordinates."""
    m = robot.model
    d = mujoco.MjData(m)
    d.qpos[robot.qpos_adr] = robot.Ainv @ q
    mujoco.mj_forward(m, d)
    M = np.empty((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, robot.site_id)
    J = np.vstack([jp, jr]) if pose else jp
    return np.linalg.inv(J @ np.linalg.solve(M, J.T))


@pytest.mark.parametrize("name,task", [("neurobot", "position"), ("fr3", "position"), ("fr3", "pose")])
def test_task_inertia_is_mujocos_within_the_damping(name, task):
    robot = RobotModel.builtin(name)
    prof = robot_profile(robot)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = np.array(prof.domain_lo) + (np.array(prof.domain_hi) - np.array(prof.domain_lo)) * rng.random(robot.n)
        want = mujoco_lambda(robot, q, task == "pose")
        got = task_inertia(robot, q, task)
        # LAMBDA_DAMPING's bound over the reach domains: 2 % of the largest entry
        assert np.abs(got - want).max() <= 0.02 * np.abs(want).max()
        assert np.allclose(got, got.T)


def test_damped_inverse_is_exact_when_well_conditioned_and_bounded_at_a_singularity():
    A = np.array([[2.0, 0.3, 0.1], [0.3, 0.5, 0.0], [0.1, 0.0, 1.0]])
    assert np.allclose(damped_inverse(A), np.linalg.inv(A), rtol=1e-3)
    # rotation-equivariant (the layered compiler's first-joint symmetry needs it)
    R = Rotation.from_rotvec([0.3, -1.0, 0.4]).as_matrix()
    assert np.allclose(damped_inverse(R @ A @ R.T), R @ damped_inverse(A) @ R.T)
    # rank two (a stretched arm): finite, and still a generalized inverse (S X S = S)
    u, v = np.array([1.0, 2.0, 0.0]), np.array([0.0, 1.0, -1.0])
    S = np.outer(u, u) + 0.5 * np.outer(v, v)
    lam = damped_inverse(S)
    assert np.all(np.isfinite(lam))
    assert np.allclose(S @ lam @ S, S, atol=1e-4)
    # near the singularity the scaled mass is capped at 1 / (2 rho); the exact inverse explodes
    near = S / (np.trace(S) / 3.0) + 1e-9 * np.eye(3)
    assert np.linalg.eigvalsh(damped_inverse(near)).max() <= 1.0 / (2 * LAMBDA_DAMPING) + 1e-6
    assert np.linalg.eigvalsh(np.linalg.inv(near)).max() > 1e8
    with pytest.raises(ValueError, match="3 x 3 or 6 x 6"):
        damped_inverse(np.eye(2))


def test_orientation_error_is_zero_at_the_target_and_points_back_to_it():
    R_des = Rotation.from_euler("xyz", [0.3, -0.2, 0.9]).as_matrix()
    assert np.allclose(orientation_error(R_des, R_des), 0.0, atol=1e-12)
    # the end effector turned +0.1 rad about world z past the target: the error turns it back
    R = Rotation.from_rotvec([0.0, 0.0, 0.1]).as_matrix() @ R_des
    assert np.allclose(orientation_error(R_des, R), [0.0, 0.0, -0.1], atol=1e-12)
    # a small rotation about the error's own axis shrinks the error, the opposite one grows it
    R = Rotation.from_rotvec([0.4, -0.5, 0.2]).as_matrix() @ R_des
    e = orientation_error(R_des, R)
    step = lambda s: Rotation.from_rotvec(s * 0.01 * e).as_matrix() @ R  # noqa: E731
    assert np.linalg.norm(orientation_error(R_des, step(1))) < np.linalg.norm(e)
    assert np.linalg.norm(orientation_error(R_des, step(-1))) > np.linalg.norm(e)
    assert np.isclose(np.linalg.norm(e), np.linalg.norm([0.4, -0.5, 0.2]))


def test_pose_pd_moment_turns_the_fr3_back_to_its_orientation():
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    home = np.array(prof.home)
    x0, R0, _ = robot.pose_terms(home)
    pd = PosePD(robot, prof.gains, prof.orientation, R_des=R0)
    q = home.copy()
    q[6] += 0.1  # the flange joint: a pure rotation about the last axis
    f = pd.command(q, np.zeros(robot.n), x0)[0]
    assert np.isclose(pd.last_orientation_error[0], 0.1, atol=1e-6)
    # the commanded moment's torque on the turned joint pushes it back toward home
    tau = AnalyticalController(robot, task="pose")(q, f)[0] - robot.task_terms(q)[2]
    assert tau[6] < -0.5 * prof.orientation.ko * 0.1


def test_inertia_law_gives_straighter_paths_than_jt_on_neurobot():
    """Analytical, ideal plant (the profile's plant's joint friction bends both laws' paths
    alike: see benchmarks/osc_law.py), same goals and gains."""
    robot = RobotModel.builtin("neurobot")
    prof = robot_profile(robot)
    plant = plant_config(True, (), base=prof.plant)
    dev = {law: run_law_reach(robot, "analytical", 0, prof.reach_config(1), prof, law=law,
                              plant=plant).metrics["path_deviation_max_m"] for law in ("jt", "inertia")}
    assert dev["jt"].shape == (1,) and dev["jt"][0] > 1e-4  # the J^T law bends the path
    assert dev["jt"][0] >= 2.0 * dev["inertia"][0]


def test_run_law_reach_builds_the_network_of_its_law_when_given_none():
    """benchmarks/osc_law.py's path: no compiled file, so run_law_reach compiles one for the law."""
    from spikeosc.experiments.neural import NeuralOptions

    robot = RobotModel.builtin("neurobot")
    prof = robot_profile(robot)
    opts = NeuralOptions(neurons=16, neuron="lif", tuning="analytic")
    r = run_law_reach(robot, "neural", 0, prof.reach_config(1, reach_time=0.2, hold_time=0.1), prof,
                      law="inertia", opts=opts)
    assert r.params["law"] == "inertia" and r.params["neurons"] == 16 * r.params["pools"]
    assert np.isfinite(r.metrics["path_deviation_max_m"]).all()


def test_nominal_task_mass_gives_equal_stiffness_determinant():
    robot = RobotModel.builtin("neurobot")
    home = np.zeros(3)
    s = nominal_task_mass(robot, home)
    lam = task_inertia(robot, home)
    assert np.isclose(np.linalg.det(lam / s[None, :]), 1.0, rtol=1e-9)


def test_layered_inertia_network_matches_the_analytical_law_on_the_mesh():
    robot = RobotModel.builtin("neurobot")
    prof = robot_profile(robot)
    home = np.zeros(3)
    scale = nominal_task_mass(robot, home)
    fz = factor_robot(robot, max_dim=3, force_range=prof.gains.force_limit, law="inertia", scale=scale,
                      domain=(np.array(prof.domain_lo), np.array(prof.domain_hi)))
    rng = np.random.default_rng(4)
    q = rng.uniform(np.array(prof.domain_lo), np.array(prof.domain_hi), (30, 3))
    f = rng.uniform(-prof.gains.force_limit, prof.gains.force_limit, (30, 3))
    want = np.array([inertia_map(robot, a, "position", scale) @ b + robot.gravity(a) for a, b in zip(q, f)])
    # the graph (each pool's exact sub-function) is the law to rounding
    assert np.abs(evaluate_graph(fz, np.concatenate([q, f], axis=1)) - want).max() < 1e-6 * np.abs(want).max()
    # the spiking pools' steady-state decode: within 12 % RMS of the torque (96 LIF per pool)
    comp = compile_controller(fz, neurons=96, neuron="lif", tuning="analytic", seed=3)
    static = NeuralController(comp, decode="exact", seed=1).rates_decode(q, f, decode="exact")
    rel = np.sqrt(np.mean((static - want) ** 2)) / np.sqrt(np.mean(want**2))
    assert rel < 0.12
    # a file records its law; a run asking for another law is refused in one line
    comp.settings.update(law="inertia", task="position")
    check_compiled_law(comp, "inertia", "position")
    with pytest.raises(ValueError, match="computes the inertia law for the position task, not the jt law"):
        check_compiled_law(comp, "jt", "position")


def test_layered_pose_graph_of_the_fr3_is_the_6d_jt():
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    ml = prof.orientation.moment_limit
    fz = factor_robot(robot, max_dim=3, force_range=prof.gains.force_limit, task="pose", moment_range=ml,
                      domain=(np.array(prof.domain_lo), np.array(prof.domain_hi)))
    assert fz.inputs[-6:] == tuple(f"f{i}" for i in range(6))
    rng = np.random.default_rng(5)
    q = rng.uniform(np.array(prof.domain_lo), np.array(prof.domain_hi), (20, robot.n))
    f = np.hstack([rng.uniform(-prof.gains.force_limit, prof.gains.force_limit, (20, 3)),
                   rng.uniform(-ml, ml, (20, 3))])
    want = np.array([robot.pose_terms(a)[2].T @ b + robot.gravity(a) for a, b in zip(q, f)])
    assert np.abs(evaluate_graph(fz, np.concatenate([q, f], axis=1)) - want).max() < 1e-6 * np.abs(want).max()
    # the moment alone: the angular rows of J^T (zero force)
    f[:, :3] = 0.0
    want = np.array([robot.pose_terms(a)[2][3:].T @ b[3:] + robot.gravity(a) for a, b in zip(q, f)])
    assert np.abs(evaluate_graph(fz, np.concatenate([q, f], axis=1)) - want).max() < 1e-6 * np.abs(want).max()


def test_cli_law_and_task_flags(tmp_path):
    r = spikeosc("reach", "--law", "inertia", "--reaches", "1", "--out", tmp_path / "a", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["params"]["law"] == "inertia" and doc["params"]["task"] == "position"
    assert len(doc["metrics"]["path_deviation_max_m"]) == 1
    r = spikeosc("reach", "--robot", "fr3", "--task", "pose", "--reaches", "1", "--out", tmp_path / "b", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["params"]["task"] == "pose" and doc["params"]["orientation"]["ko"] > 0
    assert 0 < doc["metrics"]["orientation_rmse_rad"] < 0.1
    # bad values: one line each, before any work
    for args, msg in ((("--law", "khatib"), "unknown law 'khatib'"),
                      (("--task", "pose"), "needs an arm with at least 6 joints"),
                      (("--task", "orient"), "unknown task 'orient'")):
        r = spikeosc("reach", *args, "--reaches", "1", "--out", tmp_path / "c")
        assert r.returncode == 2 and msg in r.stderr, r.stderr
    r = spikeosc("build", "--law", "khatib", "--out", tmp_path / "x.npz")
    assert r.returncode == 2 and "unknown law" in r.stderr


# ------------------------------------------------------------------ tracking terms (control.osc.Tracking)
def test_tracking_parse_refuses_an_unknown_term_in_one_line():
    assert Tracking.parse("velocity-ff,integral") == Tracking(velocity_ff=True, integral=True)
    assert not Tracking.parse("").active and not Tracking.parse("none").active
    with pytest.raises(ValueError, match="unknown tracking term") as e:
        Tracking.parse("velocity-ff,friction")
    assert "\n" not in str(e.value)


def test_velocity_feedforward_removes_the_damping_on_a_target_followed_exactly():
    """The arm on the ramp at the ramp's speed: the paper's f* = -kv v (the lag's cause), with
    the feedforward 0; the ramp's velocity comes from the target's own samples."""
    g = Gains()  # kp 60, kv 24 N s/m, clip 5.5 N
    v, dt = np.array([0.05, -0.02, 0.0]), 0.001
    plain, ff = TaskPD(g), TaskPD(g, tracking=Tracking(velocity_ff=True), dt=dt)
    for k in range(3):
        x = np.array([0.3, 0.0, 0.1]) + v * k * dt
        f_plain, f_ff = plain(x, v, x), ff(x, v, x)
    assert np.allclose(f_plain, [-1.2, 0.48, 0.0])  # -24 N s/m x v
    assert np.allclose(f_ff, 0.0, atol=1e-9)
    # a target that gives its velocity (an online target) is used as it is, on the first step
    # already and counted once
    given = TaskPD(g, tracking=Tracking(velocity_ff=True), dt=dt)
    assert np.allclose(given(x, v, x, v), 0.0, atol=1e-12)


def test_integral_grows_at_its_rate_and_stops_at_its_share_of_the_clip():
    """A held error of 1 cm: ki = kp omega / INTEGRAL_RATIO with omega = 2 kp / kv = 5 rad/s,
    60 x 5 / 5 = 60 N/(m s), so the integral adds 60 x 0.01 x 0.1 = 0.06 N in 0.1 s; it stops at
    INTEGRAL_SHARE of the 5.5 N clip (anti-windup)."""
    g = Gains()
    pd = TaskPD(g, tracking=Tracking(integral=True), dt=0.001)
    x, goal = np.zeros(3), np.array([0.01, 0.0, 0.0])
    for _ in range(101):  # the first step integrates after its output
        f = pd(x, np.zeros(3), goal)
    assert np.isclose(f[0], 0.6 + 0.06, rtol=1e-6)
    for _ in range(20000):
        f = pd(x, np.zeros(3), goal)
    assert np.isclose(f[0], 0.6 + INTEGRAL_SHARE * 5.5, rtol=1e-9)
    assert pd.clip_fraction == 0.0


def test_tracking_terms_take_the_fr3_pose_tasks_lag_and_friction_offset_out():
    """Analytical, the profile's plant (joint friction 0.25-1.1 N m), one reach: the ramp's lag
    and the hold offset that friction leaves are what the terms remove (benchmarks/osc_law.py
    measures 3 seeds x 10 reaches)."""
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    m = {}
    for name, tr in (("plain", Tracking()), ("tracking", Tracking(True, True))):
        r = run_law_reach(robot, "analytical", 0, prof.reach_config(1), replace(prof, tracking=tr),
                          task="pose")
        m[name] = r.metrics
        assert r.params["tracking"] == tr.to_dict()
    rmse = {k: np.linalg.norm(v["rmse_m"]) for k, v in m.items()}
    hold = {k: np.linalg.norm(v["hold_offset_m"]) for k, v in m.items()}
    assert rmse["tracking"] < 0.5 * rmse["plain"], rmse
    assert hold["tracking"] < 0.5 * hold["plain"], hold
    assert m["tracking"]["orientation_rmse_rad"] < m["plain"]["orientation_rmse_rad"]


def test_reach_refuses_an_unknown_tracking_term_in_one_line(tmp_path):
    r = spikeosc("reach", "--reaches", "1", "--tracking", "velocity-ff,bogus", "--out", tmp_path / "o")
    assert r.returncode == 2
    assert "--tracking: unknown tracking term(s) ['bogus']" in r.stderr
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_pose_task_goals_are_reachable_with_the_start_orientation_held():
    """Goals drawn for the pose task: MuJoCo's own forward kinematics at the pose IK's solution
    puts the hand on every goal with the start orientation, inside the path box; the position
    task's goals of the same seeds include ones the hand cannot reach without turning."""
    from spikeosc.control.trajectory import make_reach_trajectory, pose_ik

    robot = RobotModel.builtin("fr3")
    cfg = robot_profile(robot).reach_config(4)
    centre = np.array(cfg.centre_q)
    _, R0, _ = robot.pose_terms(centre)
    lim = np.radians(cfg.path_limit_deg)
    for seed in (0, 1):
        traj = make_reach_trajectory(robot, cfg, np.random.default_rng(seed), R_des=R0)
        q = centre
        for start, goal in zip(np.vstack([traj.start, traj.goals[:-1]]), traj.goals):
            for s in np.linspace(0.05, 1.0, 20):
                q, _, _ = pose_ik(robot, start + s * (goal - start), R0, q, q_rest=centre)
            x, R, _ = robot.pose_terms(q)
            assert np.linalg.norm(x - goal) < 1e-4
            assert np.linalg.norm(orientation_error(R0, R)) < 1e-3
            assert np.all(np.abs(q - centre) <= lim + 1e-9)
    # Seed 1's position goals (drawn with the orientation free): one of its first three cannot
    # be reached with R0 held; followed along its path, the pose IK stalls short of it.
    pos = make_reach_trajectory(robot, robot_profile(robot).reach_config(3), np.random.default_rng(1))
    q, worst = centre, 0.0
    for start, goal in zip(np.vstack([pos.start, pos.goals[:-1]]), pos.goals):
        for s in np.linspace(0.05, 1.0, 20):
            q, e_pos, e_rot = pose_ik(robot, start + s * (goal - start), R0, q, q_rest=centre)
        worst = max(worst, e_pos)
    assert worst > 5e-3, worst
