"""The adaptive pool (issue 16): PES on real spiking pools cancels a real torque error, learned
decoders round-trip through the controller file, the plant-only payload and link-mass error
change the MuJoCo model's masses, and the reach command's flags work through the console script."""

import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from spikeosc.experiments.adaptation import section_from
from spikeosc.experiments.neural import NeuralOptions, compile_for, load_compiled
from spikeosc.nef.compiled import CompiledController, CompiledFileError
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime.adaptive import AdaptiveConfig, AdaptiveTerm, draw_pool, input_box, make_adaptive_term
from spikeosc.sim.plant import Plant, PlantConfig
from conftest import COLD_COMPILE_S

SMALL = NeuralOptions(neurons=48, neuron="lif", encoders="random", tuning="analytic")
SCRIPT = Path(sys.executable).with_name("spikeosc")


def spikeosc(*args, timeout=COLD_COMPILE_S):
    cmd = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "spikeosc.cli"]
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def small_file(neurobot, tmp_path_factory):
    path = tmp_path_factory.mktemp("adaptive") / "controller.npz"
    compile_for(neurobot, SMALL, seed=0).save(path)
    return path


def _pool(neurobot, neuron, **cfg):
    prof = robot_profile(neurobot)
    config = AdaptiveConfig(neurons=400, **cfg)
    lo, hi = input_box(prof, neurobot.n, config.speed_range)
    return draw_pool(neurobot.n, lo, hi, config, neuron=neuron), config


def _cancel(term, neurobot, tau_missing, seconds):
    """A held arm whose controller lacks tau_missing: the PD must push u = tau_missing - tau_adapt,
    f* = J^-T u. Returns |u| per control step."""
    q = np.zeros((1, 3))
    qdot = np.zeros((1, 3))
    J = neurobot.jacobian(q[0])
    tau = np.zeros(3)
    err = []
    for _ in range(int(round(seconds / term.control_period))):
        u = tau_missing - tau
        err.append(np.linalg.norm(u))
        f = np.linalg.solve(J.T, u)[None]
        tau = term(q, qdot, f)[0]
    return np.array(err)


@pytest.mark.parametrize("neuron", ["qif", "lif"])
def test_pes_cancels_a_missing_torque(neurobot, neuron):
    pool, cfg = _pool(neurobot, neuron, learning_rate=4.0)
    term = AdaptiveTerm(neurobot, pool, cfg)
    missing = np.array([0.05, -0.08, 0.06])  # N m, about Neurobot's Coulomb friction
    err = _cancel(term, neurobot, missing, 2.0)
    # kappa = 4/s: e^-8 in 2 s for an ideal integrator; the spiking one settles to its noise.
    assert err[0] == pytest.approx(np.linalg.norm(missing))
    assert err[-200:].mean() < 0.05 * err[0]
    assert np.all(np.isfinite(term.decoders)) and term.trained_s == pytest.approx(2.0)
    # Frozen, the same pool learns nothing: the error stays.
    frozen = AdaptiveTerm(neurobot, pool, replace(cfg, frozen=True))
    err_f = _cancel(frozen, neurobot, missing, 0.2)
    assert np.allclose(err_f, err[0]) and not np.any(frozen.decoders)


def test_learned_decoders_round_trip_through_the_file(neurobot, small_file, tmp_path):
    compiled = load_compiled(small_file)
    assert compiled.adaptive is None
    prof = robot_profile(neurobot)
    term = make_adaptive_term(neurobot, prof, AdaptiveConfig(neurons=300, learning_rate=4.0), compiled=compiled)
    assert term.pool.neuron == "lif"  # the controller's own neuron model
    _cancel(term, neurobot, np.array([0.05, -0.08, 0.06]), 0.5)
    path = tmp_path / "learned.npz"
    replace(compiled, adaptive=term.section()).save(path)
    header = json.loads(bytes(np.load(path)["header"]).decode())
    assert header["format_version"] == 3 and header["adaptive"]["n_neurons"] == 300
    back = CompiledController.load(path)
    assert np.array_equal(back.adaptive.decoders, term.decoders[0])
    assert np.array_equal(back.adaptive.encoders, term.pool.encoders)
    assert back.adaptive.info["trained_s"] == pytest.approx(0.5)
    # The loaded pool, frozen, decodes what the learned one decodes (same neurons, same state).
    cfg = AdaptiveConfig(neurons=300, frozen=True)
    a = AdaptiveTerm(neurobot, term.section(), cfg)
    b = make_adaptive_term(neurobot, prof, cfg, compiled=back)
    q, qd = np.full((1, 3), 0.1), np.zeros((1, 3))
    for _ in range(100):
        ta, tb = a(q, qd), b(q, qd)
    assert np.array_equal(ta, tb) and np.abs(ta).max() > 0.01
    # A file without the section stays version 2 and loads as before.
    plain = tmp_path / "plain.npz"
    compiled.save(plain)
    assert json.loads(bytes(np.load(plain)["header"]).decode())["format_version"] == 2
    assert CompiledController.load(plain).adaptive is None


def test_a_damaged_adaptive_section_is_refused(neurobot, small_file, tmp_path):
    compiled = load_compiled(small_file)
    pool, _ = _pool(neurobot, "lif")
    good = tmp_path / "good.npz"
    replace(compiled, adaptive=pool).save(good)
    data = dict(np.load(good))
    for key, value, words in (("adaptive.decoders", np.zeros((400, 2)), "adaptive.decoders"),
                              ("adaptive.decoders", np.full((400, 3), np.nan), "adaptive.decoders")):
        bad = dict(data, **{key: value})
        path = tmp_path / "bad.npz"
        np.savez(path, **bad)
        with pytest.raises(CompiledFileError, match=words):
            CompiledController.load(path)


def test_payload_and_model_error_change_the_plants_masses_only(neurobot):
    nominal = Plant(neurobot, PlantConfig())
    heavy = Plant(neurobot, PlantConfig(payload_kg=0.3, mass_scale=1.2))
    m0, m1 = nominal.model, heavy.model
    assert m1.body_mass.sum() == pytest.approx(1.2 * m0.body_mass.sum() + 0.3)
    # The controller's model is untouched.
    assert neurobot.model.body_mass.sum() == pytest.approx(m0.body_mass.sum())
    # The payload alone: at rest its weight adds J_site^T (0, 0, m g) to the gravity torques.
    only = Plant(neurobot, PlantConfig(payload_kg=0.3)).model
    q = np.array([0.2, -0.3, 0.4])
    bias = []
    for m in (m0, only):
        d = mujoco.MjData(m)
        d.qpos[:3] = q
        mujoco.mj_forward(m, d)
        bias.append(d.qfrc_bias[:3].copy())
        if m is only:
            jp = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, None, neurobot.site_id)
    g = -m0.opt.gravity[2]
    assert bias[1] - bias[0] == pytest.approx(jp[:, :3].T @ np.array([0, 0, 0.3 * g]), abs=1e-9)
    with pytest.raises(ValueError, match="payload_kg"):
        PlantConfig(payload_kg=-1).validate(3)
    with pytest.raises(ValueError, match="mass_scale"):
        PlantConfig(mass_scale=0).validate(3)


def test_reach_adapt_flags_through_the_console_script(small_file, tmp_path):
    out = tmp_path / "run"
    r = spikeosc("reach", "--controller", "neural", "--controller-file", small_file, "--adapt",
                 "--adapt-neurons", "300", "--payload", "0.3", "--model-error", "20", "--reaches", "1",
                 "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    a = doc["metrics"]["adaptive"]
    assert a["trained_s"] == pytest.approx(6.0) and a["neurons"] == 300 and a["max_abs_decoder"] > 0
    assert doc["params"]["plant"]["payload_kg"] == 0.3 and doc["params"]["plant"]["mass_scale"] == 1.2
    learned = CompiledController.load(out / "controller.npz").adaptive
    assert learned is not None and learned.info["trained_s"] == pytest.approx(6.0)
    assert CompiledController.load(small_file).adaptive is None  # the given file is left as it was
    # Loaded again and frozen: it runs with the learned decoders and learns nothing more.
    again = tmp_path / "again"
    shutil.copy(out / "controller.npz", tmp_path / "learned.npz")
    r = spikeosc("reach", "--controller", "neural", "--controller-file", tmp_path / "learned.npz", "--adapt",
                 "--adapt-freeze", "--reaches", "1", "--out", again, "--json")
    assert r.returncode == 0, r.stderr
    a2 = json.loads(r.stdout)["metrics"]["adaptive"]
    assert a2["trained_s"] == pytest.approx(6.0) and a2["max_abs_decoder"] == pytest.approx(a["max_abs_decoder"])
    # Bad input: one line, exit code 2, before any work.
    for args, words in ((("--payload", "-1"), "--payload"), (("--model-error", "-100"), "--model-error"),
                        (("--adapt-rate", "2"), "need --adapt"), (("--controller", "neural", "--adapt", "--adapt-rate", "-1"), "learning_rate"),
                        (("--adapt", "--controller", "analytical"), "--controller neural")):
        r = spikeosc("reach", "--reaches", "1", "--out", tmp_path / "bad", *args)
        assert r.returncode == 2 and words in r.stderr, (args, r.stderr)


def test_adapt_bench_writes_the_table_json_and_figure(tmp_path):
    out = tmp_path / "bench"
    r = spikeosc("adapt-bench", "--seeds", "0", "--reaches", "1", "--train-reaches", "1",
                 "--conditions", "error", "--controllers", "analytical,analytical+adapt",
                 "--adapt-neurons", "300", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "error" in r.stdout and "analytical+adapt" in r.stdout
    doc = json.loads((out / "adaptation.json").read_text())
    e = doc["summary"]["error/analytical+adapt"]
    assert e["train_reaches"] == 1 and len(e["hold_m"]["curve"]["median"]) == 2
    assert doc["plan"]["payload_kg"] == 0.3 and doc["plan"]["mass_scale"] == pytest.approx(1.2)
    assert (out / "adaptation.png").stat().st_size > 10_000
    assert len((out / "cases.jsonl").read_text().splitlines()) == 2
    # The report's section from the same document: the table's rows and the figure beside it.
    sec = section_from(doc, out, root=tmp_path)
    assert [r[:2] for r in sec["tables"][0]["rows"]] == [["error", "analytical"], ["error", "analytical+adapt"]]
    assert (tmp_path / sec["figures"][0]["file"]).is_file() and sec["command"].startswith("spikeosc adapt-bench")
    for args, words in ((("--seeds", "x"), "--seeds"), (("--controllers", "pid"), "--controllers"),
                        (("--payload", "-0.1"), "--payload")):
        r = spikeosc("adapt-bench", "--out", tmp_path / "bad", *args)
        assert r.returncode == 2 and words in r.stderr, (args, r.stderr)


def test_reuse_takes_only_identical_fixed_controller_runs():
    from spikeosc.experiments.adaptation import AdaptationPlan, reusable

    earlier = json.loads((Path(__file__).parents[1] / "docs/adaptation/neurobot_kappa5.json").read_text())
    same = AdaptationPlan(**{k: earlier["plan"][k] for k in ("robot", "test_reaches", "payload_kg", "mass_scale",
                                                              "controller_file")}, adapt={"velocity": False})
    taken = reusable(same, earlier)
    assert sorted({k[1] for k in taken}) == ["analytical", "neural"] and len(taken) == 12
    assert taken[("friction", "neural", 0)]["test"]["hold_m"] == next(
        r for r in earlier["runs"] if r["case"] == {"condition": "friction", "controller": "neural", "seed": 0})["test"]["hold_m"]
    assert reusable(replace(same, test_reaches=same.test_reaches + 1), earlier) == {}
    assert reusable(replace(same, payload_kg=0.5), earlier) == {}


def test_still_speed_gates_learning_to_the_arm_at_rest(neurobot):
    """With still_speed the PD's command trains the pool at rest (qdot = 0) as before, and not
    while the joints move at 10 still_speeds (weight e^-100)."""
    cfg = AdaptiveConfig(neurons=400, learning_rate=4.0, still_speed=0.05)
    lo, hi = input_box(robot_profile(neurobot), neurobot.n, cfg.speed_range, velocity=False)
    pool = draw_pool(neurobot.n, lo, hi, cfg, neuron="lif")
    q, f = np.zeros((1, 3)), np.array([[0.2, -0.1, 0.3]])
    moving, still = AdaptiveTerm(neurobot, pool, cfg), AdaptiveTerm(neurobot, pool, cfg)
    ungated = AdaptiveTerm(neurobot, pool, replace(cfg, still_speed=0.0))
    for _ in range(50):
        moving(q, np.array([[0.5, 0.0, 0.0]]), f)
        still(q, np.zeros((1, 3)), f)
        ungated(q, np.array([[0.5, 0.0, 0.0]]), f)
    assert np.abs(moving.decoders).max() < 1e-30 < np.abs(still.decoders).max()
    assert np.array_equal(still.decoders, ungated.decoders)  # qdot is no input: same activities
    with pytest.raises(ValueError, match="still_speed"):
        AdaptiveConfig(still_speed=-1.0).validate()


def test_sweep_and_draw_adapt_through_the_console_script(small_file, tmp_path):
    """--adapt on sweep (every neural run learns from its first step; the analytical run has no
    pool) and on draw (its learned decoders saved into OUT/controller.npz)."""
    out = tmp_path / "sweep"
    r = spikeosc("sweep", "--neurons", "16", "--reaches", "1", "--neuron", "lif", "--encoders", "random",
                 "--tuning", "analytic", "--workers", "1", "--adapt", "--adapt-neurons", "200", "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    runs = {x["key"]: x for x in json.loads(r.stdout)["runs"]}
    a = runs["neural-16-seed0"]["adaptive"]
    assert a["neurons"] == 200 and a["trained_s"] == pytest.approx(6.0) and a["max_abs_decoder"] > 0
    assert "adaptive" not in runs["analytical-seed0"]
    assert runs["neural-16-seed0"]["settings"]["adapt"]["neurons"] == 200
    d = tmp_path / "draw"
    r = spikeosc("draw", "--controller-file", small_file, "--duration", "2", "--adapt", "--adapt-neurons", "200",
                 "--out", d, "--json")
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)["metrics"]["adaptive"]
    assert a["trained_s"] == pytest.approx(2.0) and a["neurons"] == 200
    learned = CompiledController.load(d / "controller.npz").adaptive
    assert learned is not None and np.abs(learned.decoders).max() == pytest.approx(a["max_abs_decoder"])
    for cmd, args, words in (("sweep", ("--adapt-rate", "2"), "need --adapt"),
                             ("draw", ("--adapt-neurons", "200"), "need --adapt"),
                             ("draw", ("--adapt", "--controller", "analytical"), "--controller neural")):
        r = spikeosc(cmd, "--out", tmp_path / "bad", *args)
        assert r.returncode == 2 and words in r.stderr, (cmd, args, r.stderr)
