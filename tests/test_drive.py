"""The real-time driver over its links: plant and paced plant (Neurobot, always), and the Franka
link against franky-sim on loopback (skipped where the `franka` extra is not installed).

Every franka-sim run is a subprocess of the installed console script with a hard timeout
(RUN_TIMEOUT); faults are injected with the command's hidden --inject-fault hook at cycle 400.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from spikeosc.control.osc import AnalyticalController
from spikeosc.links.drive import DriveConfig, HostModel, drive, limit_torque, posture_torque
from spikeosc.links.plant import PlantLink
from spikeosc.experiments.drive import DriveOptions, run_session
from spikeosc.robots.model import RobotModel

RUN_TIMEOUT = 90  # s, per franka-sim subprocess (server start ~1-2 s, a run 2-6 s)
HAVE_FRANKA = importlib.util.find_spec("pylibfranka") is not None and importlib.util.find_spec("franky_sim") is not None
franka = pytest.mark.skipif(not HAVE_FRANKA, reason="the franka extra (pylibfranka, franky-sim) is not installed")
SHORT = dict(reaches=1, reach_time=1.0, hold_time=0.5)


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


# ------------------------------------------------------------------------------ plant links
def test_plant_link_reaches_and_writes_outputs(tmp_path):
    doc = run_session(DriveOptions(link="plant", **SHORT), tmp_path)
    m = doc["metrics"]
    assert m["stopped_by"] is None and doc["exit_code"] == 0
    assert m["cycles"] == 1500
    assert max(m["rmse_m"]) < 0.03
    for key in ("p50", "p99", "max"):
        assert m["cycle_period_ms"][key] is not None and m["compute_ms"][key] is not None
    assert {"deadline_misses", "rate_limited_cycles", "per_reach_rmse_m"} <= set(m)
    assert _metrics(tmp_path)["metrics"]["stopped_by"] is None
    log = np.load(tmp_path / "log.npz")
    assert log["q"].shape == (1500, 3)


def test_paced_link_runs_on_the_wall_clock(tmp_path):
    """The paced link's contract: state k comes no earlier than k control periods after the
    first, and a driver that falls behind gets the late states at once (so it catches up). The
    per-cycle periods are the log's; their median is ~1 ms on an idle machine, but one stall of
    the process (another job on the core) is followed by back-to-back cycles, so the test checks
    the schedule itself, which holds under any load."""
    opts = DriveOptions(link="paced", reaches=1, reach_time=0.5, hold_time=0.2, stale_ms=500)
    doc = run_session(opts, tmp_path)
    m = doc["metrics"]
    assert m["stopped_by"] is None
    assert m["wall_time_s"] >= 0.69  # 700 cycles of 1 ms cannot finish sooner
    period = np.load(tmp_path / "log.npz")["period_ms"]
    since_first = np.cumsum(np.nan_to_num(period))  # ms from the first state to state k
    k = np.arange(len(period))
    # never ahead of the wall clock: state k is due k periods after the link opened, and the
    # driver's first read comes a few ms after that (its setup: the host model's MjData, the
    # log), which the first cycles make up
    assert np.all(since_first >= k * 1.0 - 10.0)
    assert since_first[-1] < 1.5 * len(period)  # and not left behind: it keeps up
    assert m["cycle_period_ms"]["max"] < 500  # no state older than the stale limit


def test_plant_nan_in_state_stops_and_keeps_the_log(tmp_path):
    doc = run_session(DriveOptions(link="plant", inject_fault="nan@200", **SHORT), tmp_path)
    m = doc["metrics"]
    assert m["stopped_by"] == "nonfinite_state" and doc["exit_code"] == 1
    assert m["cycles"] == 200
    assert np.load(tmp_path / "log.npz")["q"].shape == (200, 3)


def test_paced_latency_over_the_stale_limit_stops(tmp_path):
    doc = run_session(DriveOptions(link="paced", inject_fault="latency:80@200", stale_ms=40, **SHORT), tmp_path)
    assert doc["metrics"]["stopped_by"] == "stale_state"
    assert doc["metrics"]["cycles"] == 200


def _neurobot_run(controller, cfg=DriveConfig(kp=(60.0,) * 3, kv=(24.0,) * 3, force_limit=5.5), ranges=None,
                  steps=600):
    robot = RobotModel.builtin("neurobot")
    x0 = robot.fk(np.zeros(3))
    x_des = x0 + np.linspace(0, 1, steps)[:, None] * np.array([0.0, 0.05, 0.0])
    with PlantLink(robot) as link:
        return drive(link, robot, controller, x_des, np.zeros(3), cfg, joint_ranges=ranges)


def test_watchdog_command_faults_and_limits():
    robot = RobotModel.builtin("neurobot")
    ana = AnalyticalController(robot)
    calls = {"k": 0}

    def faulty(kind):
        def ctrl(q, f):
            calls["k"] += 1
            tau = ana(q, f)
            if calls["k"] > 100:
                if kind == "nan":
                    tau[0, 1] = np.nan
                elif kind == "jump":
                    tau[0, 0] += 50.0
                elif kind == "raise":
                    raise RuntimeError("network diverged")
            return tau
        return ctrl

    for kind, code in (("nan", "nonfinite_command"), ("jump", "torque_rate"), ("raise", "controller_error")):
        calls["k"] = 0
        res = _neurobot_run(faulty(kind))
        assert res.stopped_by == code, kind
        # a sustained jump stops once it has been rate-limited for 30 cycles in a row
        assert res.cycles == (100 + 30 if kind == "jump" else 100), kind
    # joint range of +-0.5 deg (margin 0): the 5 cm reach leaves it
    res = _neurobot_run(ana, ranges=np.tile([-0.5, 0.5], (3, 1)) * np.pi / 180 + 0.0,
                        cfg=DriveConfig(kp=(60.0,) * 3, kv=(24.0,) * 3, force_limit=5.5, joint_margin_deg=0.0))
    assert res.stopped_by == "joint_limit" and 0 < res.cycles < 600
    x0 = robot.fk(np.zeros(3))
    box = tuple(v for c in x0 for v in (c - 0.01, c + 0.01))
    res = _neurobot_run(ana, cfg=DriveConfig(kp=(60.0,) * 3, kv=(24.0,) * 3, force_limit=5.5, workspace=box))
    assert res.stopped_by == "workspace" and 0 < res.cycles < 600


def test_rate_limiter_and_null_space_kernels():
    out, prev = np.zeros(3), np.zeros(3)
    limits = np.array([87.0, 87.0, 0.5])
    limited, deficit = limit_torque(np.array([5.0, -0.5, -9.0]), prev, 1.0, np.zeros(3), limits, out)
    assert limited and np.allclose(out, [1.0, -0.5, -0.5]) and deficit == pytest.approx(8.5)
    assert np.allclose(prev, out)
    # gravity is added after the limiter (never rate-limited), then the sum is clipped
    prev[:] = 0.0
    limited, _ = limit_torque(np.zeros(3), prev, 1.0, np.array([30.0, -0.2, 3.0]), limits, out)
    assert not limited and np.allclose(out, [30.0, -0.2, 0.5]) and np.allclose(prev, 0.0)
    # the posture kernel is PostureTask's dynamically consistent law, on the host model's one-pass terms
    from spikeosc.control.nullspace import PostureTask
    from spikeosc.robots.profile import robot_profile

    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot)
    rng = np.random.default_rng(0)
    q = np.array(prof.home) + rng.normal(0, 0.2, 7)
    dq = rng.normal(0, 0.5, 7)
    x, J, G, M = HostModel(robot)(q)
    assert np.allclose(x, robot.fk(q)) and np.allclose(J, robot.jacobian(q))
    assert np.allclose(G, robot.gravity(q)) and np.allclose(M, robot.mass_matrix(q))
    tau = np.zeros(7)
    posture_torque(J, M, q, dq, np.array(prof.home), np.array(prof.posture.kp), np.array(prof.posture.kd), tau)
    assert np.abs(tau).max() > 0.1
    assert np.allclose(tau, PostureTask(robot, prof.posture)(q, dq)[0], atol=1e-6)
    assert np.allclose(J @ np.linalg.solve(M, tau), 0.0, atol=1e-6)  # no end-effector acceleration


def test_bad_options_are_one_line_errors(capsys):
    from spikeosc.cli import main

    for argv in (["drive", "--link", "bogus"], ["drive", "--link", "franka"], ["drive", "--neuron", "izh"],
                 ["drive", "--reaches", "0"], ["drive", "--workspace", "1,2,3"], ["drive", "--inject-fault", "kill@3"],
                 ["drive", "--controller", "neural", "--controller-file", "/nonexistent.npz"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:"), (argv, err)


def _small_fr3_network(path: Path, home=None, gravity: bool = False, neurons: int = 16) -> Path:
    """A small FR3 network (LIF, analytic tuning: a few seconds), gravity off by default."""
    from spikeosc.experiments.neural import NeuralOptions, compile_for
    from spikeosc.robots.profile import robot_profile

    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot, home=home)
    c = compile_for(robot, NeuralOptions(neurons=neurons, neuron="lif", tuning="analytic"), 0, profile=prof,
                    gravity=gravity)
    c.save(path)
    return path


def test_plant_fr3_neural_without_gravity_gets_the_model_gravity_added(tmp_path):
    """A gravity-free FR3 network on the plant (which does not compensate gravity): the driver
    adds the host model's G after the limiter, nothing is subtracted, torques stay in the limits
    and the run ends cleanly."""
    from spikeosc.experiments.drive import SessionError

    f = _small_fr3_network(tmp_path / "fr3_lif16.npz")
    opts = DriveOptions(link="plant", robot="fr3", controller="neural", controller_file=f, **SHORT)
    doc = run_session(opts, tmp_path / "run")
    m = doc["metrics"]
    assert m["stopped_by"] is None and doc["exit_code"] == 0, m["stop_reason"]
    g = m["gravity"]
    assert g["controller_includes_gravity"] is False and g["model_gravity_subtracted"] is False
    assert g["model_gravity_added"] is True and g["link_compensates_gravity"] is False
    assert m["controller"]["gravity"] is False and m["controller"]["pools"] == 79
    limits = RobotModel.builtin("fr3").torque_limits()
    assert np.all(np.asarray(m["max_abs_torque_nm"]) <= limits + 1e-9)
    assert m["rmse_norm_m"] < 0.1  # 16 neurons per pool: it holds the arm and follows roughly
    log = np.load(tmp_path / "run" / "log.npz")
    # the network's output is J^T f only: the torque sent minus the model's gravity is what the
    # limiter let through (plus the posture term), never the gravity torque twice
    robot = RobotModel.builtin("fr3")
    G0 = robot.gravity(log["q"][0])
    assert np.abs(log["tau"][0] - G0).max() < 2.0
    assert m["controller_ms"]["p50"] is not None
    # the same file for Neurobot is refused before any link starts (another model's fingerprint)
    with pytest.raises(SessionError, match="built for model 'fr3'"):
        run_session(DriveOptions(link="plant", controller="neural", controller_file=f, **SHORT), tmp_path / "nb")
    assert not (tmp_path / "nb" / "metrics.json").exists()


# ------------------------------------------------------------------------------ franka-sim
def _script() -> str:
    exe = Path(sys.executable).with_name("spikeosc")
    return str(exe) if exe.exists() else shutil.which("spikeosc")


def _env() -> dict:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _drive_sim(out: Path, *extra: str, stale_ms: float = 200.0) -> subprocess.CompletedProcess:
    cmd = [_script(), "drive", "--link", "franka-sim", "--reaches", "1", "--reach-time", "1", "--hold-time", "0.5",
           "--stale-ms", str(stale_ms), "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT, env=_env())


def _server_gone(doc: dict) -> bool:
    host = doc["params"]["host"]
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if "franky_sim.run_server" in cmdline and host in cmdline:
                return False
    return True


@franka
def test_franka_sim_reach_through_the_console_script(tmp_path):
    p = _drive_sim(tmp_path, "--json", "--velocity-ff")
    assert p.returncode == 0, p.stderr[-2000:]
    doc = json.loads(p.stdout)
    m = doc["metrics"]
    assert m["stopped_by"] is None and m["finish"] == "motion_finished"
    assert max(max(r) for r in m["per_reach_rmse_m"]) < 0.05  # a fast 1 s reach; the benchmark has the 3 s numbers
    assert m["rate_limited_cycles"] >= 0 and m["deadline_misses"] >= 0
    assert doc["params"]["compensates_gravity"] is True
    assert _metrics(tmp_path)["metrics"]["cycles"] == m["cycles"] > 1000
    assert _server_gone(doc)


@franka
@pytest.mark.parametrize("fault, stale_ms, stopped_by", [
    ("nan@400", 200, "nonfinite_state"),
    ("latency:60@400", 30, "stale_state"),
    ("pause:50@400", 30, "stale_state"),
    ("kill@400", 200, "connection_lost"),
])
def test_franka_sim_faults_stop_cleanly(tmp_path, fault, stale_ms, stopped_by):
    t0 = time.monotonic()
    p = _drive_sim(tmp_path, "--inject-fault", fault, stale_ms=stale_ms)
    assert time.monotonic() - t0 < RUN_TIMEOUT
    assert p.returncode == 1, p.stderr[-2000:]
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith(f"stopped: {stopped_by}:"), last
    doc = _metrics(tmp_path)
    assert doc["metrics"]["stopped_by"] == stopped_by
    cycles = doc["metrics"]["cycles"]
    # the pause is sent by a separate process, so it may land a few cycles after cycle 400; a
    # SIGKILL lands asynchronously, and a state the server sent before it died may still be
    # read (seen once: 401 cycles)
    late = 20 if fault.startswith("pause") else 2 if fault.startswith("kill") else 0
    assert 400 <= cycles <= 400 + late, cycles
    assert np.load(tmp_path / "log.npz")["q"].shape == (cycles, 7)
    if fault.startswith("kill"):
        assert doc["metrics"]["finish"].startswith("motion_finished failed")
    else:
        assert doc["metrics"]["finish"] == "motion_finished"
    assert _server_gone(doc)


@franka
def test_franka_sim_latency_under_the_limit_counts_deadline_misses(tmp_path):
    p = _drive_sim(tmp_path, "--inject-fault", "latency:5@300:100")
    assert p.returncode == 0, p.stderr[-2000:]
    m = _metrics(tmp_path)["metrics"]
    assert m["stopped_by"] is None
    assert m["deadline_misses"] >= 10  # 12 late cycles of 5 ms (> the 2 ms deadline)


@franka
def test_franka_sim_ctrl_c_stops_with_130(tmp_path):
    cmd = [_script(), "drive", "--link", "franka-sim", "--reaches", "1", "--reach-time", "30", "--hold-time", "0",
           "--stale-ms", "200", "--out", str(tmp_path)]
    # A shell starts background jobs with SIGINT ignored, and Python then never raises
    # KeyboardInterrupt: give the child the default action, as a terminal's Ctrl-C finds it.
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + RUN_TIMEOUT
        while not (tmp_path / "franky_sim.log").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(4.0)  # connected and moving (server start ~1-2 s)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=RUN_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    doc = _metrics(tmp_path)
    assert doc["metrics"]["stopped_by"] == "interrupted"
    assert doc["metrics"]["finish"] == "motion_finished"
    assert _server_gone(doc)


@franka
def test_franka_sim_neural_builds_a_gravity_free_network_and_reuses_it(tmp_path):
    """`--controller neural` without a file on franka-sim: builds a small gravity-free network
    around the start posture, caches it in --out, sends its torque without subtracting anything,
    stops cleanly; a second run reuses the cache. A network built around the keyframe `home`
    (joint 7 90 deg away from franky-sim's start) is refused before motion."""
    small = ("--controller", "neural", "--neuron", "lif", "--neurons", "16", "--tuning", "analytic", "--json")
    p = _drive_sim(tmp_path, *small)
    assert p.returncode == 0, p.stderr[-2000:]
    m = json.loads(p.stdout)["metrics"]
    assert m["stopped_by"] is None and m["finish"] == "motion_finished"
    assert m["controller"]["built"] is True and m["controller"]["gravity"] is False
    assert m["gravity"]["model_gravity_subtracted"] is False and m["gravity"]["model_gravity_added"] is False
    assert np.all(np.asarray(m["max_abs_torque_nm"]) <= np.array([87.0] * 4 + [12.0] * 3) + 1e-9)
    cached = list(tmp_path.glob("16-seed0-*.npz"))  # controller_for's cache name
    assert len(cached) == 1
    p = _drive_sim(tmp_path, *small)
    assert p.returncode == 0, p.stderr[-2000:]
    assert json.loads(p.stdout)["metrics"]["controller"]["built"] is False
    keyframe_net = _small_fr3_network(tmp_path / "keyframe.npz", neurons=8)
    p = _drive_sim(tmp_path / "refused", "--controller", "neural", "--controller-file", str(keyframe_net))
    assert p.returncode == 2, p.stderr[-2000:]
    err = p.stderr.strip().splitlines()[-1]
    assert err.startswith("error:") and "joint 7 starts at 45.0 deg, outside the network's domain" in err, err
    assert not (tmp_path / "refused" / "log.npz").exists()


def test_cli_neural_build_defaults_are_the_sessions():
    """`spikeosc drive`'s --neuron/--neurons/--tuning defaults are the measured choice in
    spikeosc.experiments.drive (docs/drive.md: LIF, 64 per pool, measured tuning)."""
    import inspect

    from spikeosc.commands.drive import drive as cmd
    from spikeosc.experiments import drive as session

    params = inspect.signature(cmd).parameters
    assert params["neuron"].default.default == DriveOptions.neuron == session.DEFAULT_NEURON == "lif"
    assert params["neurons"].default.default == DriveOptions.neurons == session.DEFAULT_NEURONS == 64
    assert params["tuning"].default.default == DriveOptions.tuning == session.DEFAULT_TUNING


def test_build_no_gravity_records_the_flag(tmp_path):
    """`spikeosc build --no-gravity` compiles J^T f alone and says so in the file, which is how
    `spikeosc drive` knows not to subtract the model's gravity from the network's torque."""
    from spikeosc.cli import main
    from spikeosc.experiments.drive import compiled_gravity
    from spikeosc.nef.compiled import CompiledController

    out = tmp_path / "nb.npz"
    assert main(["build", "--robot", "neurobot", "--neurons", "8", "--neuron", "lif", "--tuning", "analytic",
                 "--no-gravity", "--quiet", "--out", str(out)]) in (0, None)
    c = CompiledController.load(out)
    assert c.settings["gravity"] is False and compiled_gravity(c) is False
    c.settings.pop("gravity")
    assert compiled_gravity(c) is True  # a file from before the flag computed gravity
