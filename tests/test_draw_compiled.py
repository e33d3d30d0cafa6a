"""The drawing on the engine's compiled backend (issue 13): its online surface target and its scene
recorder (surface frame, pen in it, contact normal force, pen friction, shaker) are declared
components whose laws both backends call, so a drawing gives the same log bit for bit on either.

The episodes are short but exercise every part: the pen lands within 0.2 s and presses, the
shaker moves the surface (random:0.05 ramping in over 0.1 s), and the pen friction acts; the
asserts below check that each of these happened, so a run where one of them is idle fails.
"""

import json

import numpy as np
import pytest

from spikeosc.cli import main
from spikeosc.control.osc import AnalyticalController
from spikeosc.engine import mujoco_c as C
from spikeosc.experiments.draw import DRAW_ROBOT, DrawConfig, run_draw
from spikeosc.nef.neurons import NeurogridQIF
from spikeosc.robots.model import RobotModel
from spikeosc.runtime import NeuralController

from test_runtime import make_compiled

# the pen lands at 0.2 s, draws from 0.3 s with the shaker ramping in over 0.1 s
SHORT = DrawConfig(duration=0.8, approach_time=0.2, settle_time=0.1, ramp=0.1, perturb="random:0.05")
KEYS = ("t", "q", "q_meas", "x", "x_des", "f", "tau", "pen_local", "normal_force", "friction_force",
        "surface_origin", "surface_rot", "shaker_pos", "qpos_full", "target_local")


def _both(tmp_path, make_controller, reference=None):
    rm = RobotModel.builtin(DRAW_ROBOT)
    logs = {}
    for backend in ("python", "compiled"):
        ref = reference(rm) if reference else None
        r = run_draw(make_controller(rm), "x", 0, tmp_path / backend, SHORT, reference=ref, backend=backend)
        assert str(r.log["backend"]) == backend
        logs[backend] = r.log
    return logs["python"], logs["compiled"]


def _assert_same_and_active(a, b, extra=()):
    for key in KEYS + extra:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert len(a["t"]) == int(round(SHORT.duration / 1e-3))  # not stopped
    draw = a["t"] >= SHORT.t_draw
    assert np.mean(a["normal_force"][draw, 0] > 1e-3) > 0.5  # the pen is down (76 % analytical)
    assert np.linalg.norm(a["friction_force"][draw, 0], axis=1).max() > 0.05  # friction acts (N)
    moved = np.linalg.norm(a["surface_origin"][-1, 0] - a["surface_origin"][0, 0])
    assert moved > 1e-3  # the shaker moved the surface (m)
    assert np.abs(np.diff(a["x_des"][:, 0], axis=0)).max() > 0  # the online target moves


def test_analytical_drawing_same_bits_on_both_backends(tmp_path):
    a, b = _both(tmp_path, AnalyticalController)
    _assert_same_and_active(a, b)


def test_neural_drawing_same_bits_on_both_backends(tmp_path):
    comp = make_compiled(NeurogridQIF(), n=32)
    a, b = _both(tmp_path, lambda rm: NeuralController(comp, batch=1, seed=4), reference=AnalyticalController)
    _assert_same_and_active(a, b, extra=("tau_ref",))
    assert not np.array_equal(a["tau"], a["tau_ref"])  # the network's torque is its own


def test_contact_layout_matches_the_bindings():
    lay = C.contact_layout()  # raises where the declarations and the bindings disagree
    assert lay.size > lay.efc > lay.geom1 > lay.geom0 > 0 and lay.contact > lay.ncon > 0


def test_cli_draw_runs_compiled(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["draw", "--controller", "analytical", "--duration", "1.6", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["metrics"]["engine_backend"] == "compiled"
    assert "engine_python_because" not in doc["metrics"]


def test_an_episode_longer_than_the_drawings_arrays_is_refused(tmp_path):
    """The compiled laws index the target's path and the recorder's logs without bounds checks:
    an episode past them is a clear error on either backend, not a read past their end."""
    from spikeosc.control.drawing import make_shape
    from spikeosc.control.osc import TaskPD
    from spikeosc.control.trajectory import ik
    from spikeosc.engine import Episode, run
    from spikeosc.experiments.draw import SceneRecorder, SurfaceTarget
    from spikeosc.robots.drawing_scene import SHAKER_BODY, SceneIds, scene_robot, write_scene
    from spikeosc.sim.plant import Plant

    cfg = DrawConfig(duration=0.35, approach_time=0.2, settle_time=0.1)
    plant = Plant(scene_robot(write_scene(tmp_path / "scene.xml", cfg.scene)))
    tracker = SurfaceTarget(cfg, make_shape("circle", cfg.size, cfg.speed), SceneIds.of(plant.model),
                            cfg.scene.pen_radius, 1e-3, plant)
    rest = plant.model.body(SHAKER_BODY).pos  # the shaker stays at rest
    rec = SceneRecorder(plant, tracker, np.zeros((350, 3)), rest.copy())
    rm = RobotModel.builtin(DRAW_ROBOT)
    q0 = ik(plant.robot, cfg.scene.surface_top + tracker.local(0.0)[0], np.zeros(3))  # as run_draw
    for backend, words in (("compiled", "covers 350 steps of 1 robots; the episode runs 400"),
                           ("python", "350 steps of 1 robots; asked for step 350")):
        ep = Episode(plant, AnalyticalController(rm), TaskPD(cfg.gains()), 0.4, q0,
                     target_online=tracker, recorders=(rec,))
        with pytest.raises(ValueError, match=words):
            run(ep, backend=backend)
