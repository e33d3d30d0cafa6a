"""Any arm through the installed console script: the FR3 and the UR5e-class arm reach with their
own profiles, a model file without sites works with --body/--offset, and bad arm options get
one-line errors before any work."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from conftest import COLD_COMPILE_S

SCRIPT = Path(sys.executable).with_name("spikeosc")


def spikeosc(*args, timeout=COLD_COMPILE_S):
    cmd = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "spikeosc.cli"]
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("robot", ["fr3", "ur5e"])
def test_analytical_reach_with_the_arms_profile(robot, tmp_path):
    out = tmp_path / robot
    r = spikeosc("reach", "--robot", robot, "--reaches", "2", "--seed", "1", "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    m, p = doc["metrics"], doc["params"]
    prof = robot_profile(RobotModel.builtin(robot))
    # The profile's gains, posture task and host damping were used, not Neurobot's.
    assert p["gains"]["kp"] == list(prof.gains.kp) and p["gains"]["kp"][0] > 100
    assert p["posture"] is not None and p["damping_on_host"] is True
    # Goals at least 15 cm apart, tracked to about a centimetre, joints near the posture.
    goals = np.vstack([p["start_m"], p["goals_m"]])
    assert np.all(np.linalg.norm(np.diff(goals, axis=0), axis=1) >= 0.15)
    assert np.all(np.array(m["per_reach_rmse_m"]) < 0.03)
    assert max(m["max_joint_offset_deg"]) < 35
    assert (out / "trajectory.png").stat().st_size > 0


def test_model_without_a_site_uses_body_and_offset(tmp_path):
    src = RobotModel.builtin("ur5e").path
    text = src.read_text()
    # The same arm with its site removed, as a URDF converted to MJCF would come.
    start = text.index("<site")
    end = text.index("/>", start) + 2
    bare = tmp_path / "ur5e_nosite.xml"
    bare.write_text(text[:start] + text[end:])
    r = spikeosc("reach", "--model", bare, "--reaches", "1", "--out", tmp_path / "o", "--json")
    assert r.returncode == 2 and "no site" in r.stderr
    m = RobotModel.builtin("ur5e").model
    import mujoco

    body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.site_bodyid[0]))
    pos = ",".join(f"{v:.6f}" for v in m.site_pos[0])
    r = spikeosc("reach", "--model", bare, "--body", body, "--offset", pos, "--reaches", "1",
                 "--out", tmp_path / "o", "--json")
    assert r.returncode == 0, r.stderr
    assert max(json.loads(r.stdout)["metrics"]["per_reach_rmse_m"][0]) < 0.03


@pytest.mark.parametrize("args, message", [
    (["reach", "--robot", "fr3", "--home", "0,0"], "--home needs 7 values"),
    (["reach", "--robot", "fr3", "--home", "0,0,0,0,0,0,0"], "outside the joint ranges"),
    (["reach", "--robot", "fr3", "--body", "nosuch", "--offset", "0,0,0"], "nosuch"),
    (["reach", "--robot", "fr3", "--offset", "0,0,0"], "--offset needs --body"),
    (["reach", "--robot", "fr3", "--kp", "-5"], "--kp must be a positive"),
    (["reach", "--robot", "ur5e", "--domain-deg", "0"], "--domain-deg must be in"),
    (["reach", "--robot", "fr3", "--control-period", "0.00075"], "--control-period"),
    (["build", "--robot", "fr3", "--max-dim", "1", "--neurons", "8"], "--max-dim >= 2"),
])
def test_bad_arm_options_are_one_line_errors(args, message, tmp_path):
    r = spikeosc(*args, "--out", tmp_path / "x" if args[0] == "reach" else tmp_path / "x.npz")
    assert r.returncode == 2, (args, r.stderr)
    assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1, r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("fixture", ["planar2", "arm4_offset_wrist"])
def test_arms_without_profile_files_reach_with_derived_settings(fixture, tmp_path):
    """Small arms the package does not know: a planar 2-link arm whose q = 0 is a stretched-out
    singularity (its task inertia along the arm is ~450 kg there), and a 4-joint arm whose law
    needs layers. Derived gains must not diverge."""
    path = Path(__file__).parent / "fixtures" / f"{fixture}.xml"
    r = spikeosc("reach", "--model", path, "--reaches", "2", "--out", tmp_path / fixture, "--json")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)["metrics"]
    assert m["diverged"] is False and max(m["rmse_m"]) < 0.03
    assert json.loads(r.stdout)["params"]["gains"]["kp"][0] < 1000
