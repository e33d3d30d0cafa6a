"""Drawing on a shaken surface: shapes, perturbations, the scene, a short closed-loop drawing and
the CLI's outputs and errors. Nothing here needs OpenGL."""

import json

import mujoco
import numpy as np
import pytest

from spikeosc.cli import main
from spikeosc.control.drawing import DrawingError, make_shape, parse_perturbation
from spikeosc.control.osc import AnalyticalController
from spikeosc.experiments.draw import DrawConfig, run_draw, write_draw_outputs
from spikeosc.robots.drawing_scene import SceneIds, scene_robot, write_scene
from spikeosc.robots.model import RobotModel


# ------------------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("name", ["circle", "square", "star", "figure-eight", "figure8"])
def test_builtin_shapes_fit_the_region_and_run_at_constant_speed(name):
    s = make_shape(name, size=0.03, speed=0.05)
    assert np.allclose(s.points[0], s.points[-1])  # closed
    ext = s.points.max(axis=0) - s.points.min(axis=0)
    assert np.isclose(ext.max(), 0.06) and np.all(np.abs(s.points) <= 0.03 + 1e-12)
    t = np.linspace(0.0, 0.99 * s.lap_time, 4000)
    p, v = s(t)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.05)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert step.max() <= 0.05 * (t[1] - t[0]) * (1 + 1e-9)  # never faster than the set speed
    np.testing.assert_allclose(s(s.lap_time)[0], s.points[0], atol=1e-12)  # lap after lap


def test_polyline_files(tmp_path):
    (tmp_path / "tri.json").write_text(json.dumps({"points": [[0, 0], [2, 0], [1, 1]]}))
    (tmp_path / "tri.csv").write_text("u,v\n0,0\n2,0\n1,1\n")
    a, b = make_shape(str(tmp_path / "tri.json"), size=0.04), make_shape(str(tmp_path / "tri.csv"), size=0.04)
    np.testing.assert_allclose(a.points, b.points)
    assert len(a.points) == 4 and np.allclose(a.points[0], a.points[-1])  # closed for us
    np.testing.assert_allclose(a.points.max(axis=0) - a.points.min(axis=0), [0.08, 0.04])  # aspect kept


@pytest.mark.parametrize(
    "content, suffix, message",
    [
        ("[[0, 0], [1, 1]]", ".json", "at least 3 distinct points"),
        ("[[0, 0], [1, 1], [2, 2]]", ".json", "no area"),
        ("{\"pts\": []}", ".json", "no 'points' list"),
        ("[[0, 0, 1], [1, 0, 1], [0, 1, 1]]", ".json", "malformed"),
        ("not json", ".json", "malformed"),
        ("0,0\n1,x\n0,1\n", ".csv", "malformed"),
        ("0,0\n1,nan\n0,1\n", ".csv", "non-finite"),
        ("0 0", ".txt", "must end in .json or .csv"),
    ],
)
def test_bad_polyline_files(tmp_path, content, suffix, message):
    path = tmp_path / f"shape{suffix}"
    path.write_text(content)
    with pytest.raises(DrawingError, match=message):
        make_shape(str(path)) if suffix != ".txt" else __import__(
            "spikeosc.control.drawing", fromlist=["load_polyline"]).load_polyline(path)


def test_unknown_shape():
    with pytest.raises(DrawingError, match="unknown shape 'hexagon'"):
        make_shape("hexagon")


# ------------------------------------------------------------------------------------- perturbations
def test_perturbations_are_bounded_smooth_and_seeded():
    t = np.arange(0, 10.0, 1e-3)
    for spec in ("random:0.05", "sine:0.03:1.5:xy", "step:0.05:xz:1", "random:0.02:3:z"):
        p = parse_perturbation(spec)
        d = p.displacement(t, np.random.default_rng(1), start=1.0)
        assert np.all(d[t < 1.0] == 0.0)  # at rest before the start
        assert np.isclose(np.max(np.linalg.norm(d, axis=1)), p.amplitude)
        v = np.diff(d, axis=0) / 1e-3
        assert np.max(np.abs(np.diff(v, axis=0))) < 0.05  # no jumps in velocity
        off = [i for i in range(3) if i not in p.axes]
        assert np.all(d[:, off] == 0.0)
    r = parse_perturbation("random:0.05")
    a, b = (r.displacement(t, np.random.default_rng(s)) for s in (7, 7))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, r.displacement(t, np.random.default_rng(8)))
    assert np.all(parse_perturbation("none").displacement(t, np.random.default_rng(0)) == 0)
    p = parse_perturbation("random:0.05:1.5")
    assert p.axes == (0, 1, 2) and p.frequency == 1.5


@pytest.mark.parametrize(
    "spec, message",
    [
        ("wiggle:0.01", "unknown perturbation 'wiggle:0.01'"),
        ("random:0.08", "amplitude 0.08 m is out of range"),
        ("random:-0.01", "out of range"),
        ("sine:0.03", "does not match sine:A:F"),
        ("sine:0.03:9", "frequency 9 Hz is out of range"),
        ("random:abc", "amplitude 'abc' is not a number"),
        ("step:0.05:w", "axes 'w' must be distinct letters"),
        ("step:0.05:x:0.1", "step period 0.1 s is out of range"),
        ("none:1", "takes no parameters"),
    ],
)
def test_bad_perturbations(spec, message):
    with pytest.raises(DrawingError, match=message):
        parse_perturbation(spec)


# ------------------------------------------------------------------------------------- scene
def test_scene_keeps_the_robot_and_adds_pen_surface_and_weld(tmp_path):
    robot = scene_robot(write_scene(tmp_path / "scene.xml"))
    plain = RobotModel.builtin()
    m = robot.model
    assert robot.n == 3 and m.nq == 10 and m.nmocap == 1 and m.neq == 1
    assert int(m.eq_type[0]) == int(mujoco.mjtEq.mjEQ_WELD)
    q = np.random.default_rng(0).uniform(-0.5, 0.5, (6, 3))
    np.testing.assert_allclose(robot.fk(q), plain.fk(q), atol=1e-12)
    np.testing.assert_allclose(robot.gravity(q), plain.gravity(q), atol=1e-5)  # XML rounding only
    ids = SceneIds.of(m)
    # Only the pen tip and the surface collide.
    colliding = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)
                 if m.geom_contype[g] or m.geom_conaffinity[g]}
    assert colliding == {"pen_tip", "surface_top"}
    assert m.geom_bodyid[ids.pen_geom] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "forearm")


# ------------------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def short_drawing(tmp_path_factory):
    out = tmp_path_factory.mktemp("draw")
    rm = RobotModel.builtin()
    cfg = DrawConfig(shape="circle", perturb="random:0.03", duration=4.0)
    result = run_draw(AnalyticalController(rm), "analytical", 3, out, cfg)
    return out, result


def test_short_drawing_stays_in_contact_and_stable(short_drawing):
    out, r = short_drawing
    m = r.metrics
    assert m["stable"] and all(m["stability_checks"].values())
    assert m["contact_fraction"] > 0.95
    assert 0.5 < m["normal_force_mean_n"] < 2.5
    assert m["inplane_rmse_m"] < 0.015
    assert m["surface_peak_displacement_m"] > 0.02  # the surface did move
    # The pen follows the surface: in the world it moved much more than the shape alone needs.
    assert m["peak_ee_speed_m_s"] > 0.06


def test_drawing_outputs(short_drawing):
    out, r = short_drawing
    written = write_draw_outputs(r, out, "test")
    for name in ("metrics.json", "log.npz", "drawing.png", "drawing.svg", "scene.xml"):
        assert (out / name).stat().st_size > 0
    png = (out / "drawing.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    log = np.load(out / "log.npz")
    T = len(log["t"])
    assert log["pen_local"].shape == (T, 1, 3) and log["normal_force"].shape == (T, 1)
    assert log["qpos_full"].shape == (T, 1, 10)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["metrics"]["contact_fraction"] == r.metrics["contact_fraction"]
    assert doc["params"]["perturbation"]["kind"] == "random"
    assert written["figures"]


def test_same_seed_same_drawing(tmp_path):
    rm = RobotModel.builtin()
    cfg = DrawConfig(perturb="random:0.05", duration=1.8)
    a = run_draw(AnalyticalController(rm), "analytical", 4, tmp_path / "a", cfg)
    b = run_draw(AnalyticalController(rm), "analytical", 4, tmp_path / "b", cfg)
    for key in ("x", "tau", "normal_force", "surface_origin"):
        assert np.array_equal(a.log[key], b.log[key])


# ------------------------------------------------------------------------------------- CLI
def test_cli_draw_analytical(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["draw", "--controller", "analytical", "--shape", "star", "--perturb", "sine:0.02:1",
                 "--duration", "2.5", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["metrics"]["shape"] == "star" and doc["metrics"]["stable"]
    for name in ("metrics.json", "log.npz", "drawing.png", "scene.xml"):
        assert (out / name).stat().st_size > 0


@pytest.mark.parametrize(
    "args, message",
    [
        (["--shape", "hexagon"], "unknown shape 'hexagon'"),
        (["--perturb", "random:0.2"], "amplitude 0.2 m is out of range"),
        (["--perturb", "shake"], "unknown perturbation 'shake'"),
        (["--controller", "pid"], "unknown controller 'pid'"),
        (["--duration", "1"], "must exceed the approach"),
        (["--size", "0.2"], "shape size 0.2 m is out of range"),
        (["--shape", "missing.json"], "does not exist"),
    ],
)
def test_cli_draw_errors(tmp_path, capsys, args, message):
    assert main(["draw", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_short_neural_drawing(tmp_path):
    """A small spiking network (64 neurons per pool) draws for a few seconds under a shaken surface.

    The decoder FPGA runs in its 8-bit `quantized` mode, so the check does not hang on the
    Bernoulli noise of the `probabilistic` mode, which at 64 neurons per pool (4x the torque
    noise variance of 256) lifts the pen about 13 % of the time."""
    from spikeosc.experiments.neural import NeuralOptions, compile_for, make_runtime

    rm = RobotModel.builtin()
    opts = NeuralOptions(neurons=64, decode="quantized")
    ctrl = make_runtime(compile_for(rm, opts, 1), opts, 1)
    cfg = DrawConfig(perturb="random:0.03", duration=4.0)
    r = run_draw(ctrl, "neural", 1, tmp_path, cfg, reference=AnalyticalController(rm))
    m = r.metrics
    assert m["stable"]
    assert m["contact_fraction"] > 0.8
    assert m["inplane_rmse_m"] < 0.02
    write_draw_outputs(r, tmp_path, "neural test")
    assert (tmp_path / "drawing.png").stat().st_size > 10_000
