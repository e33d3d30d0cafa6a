"""Reaching with the spiking controller: outputs, robustness to bad sensor readings, stability."""

import json
from dataclasses import replace

import numpy as np
import pytest

from spikeosc.cli import main
from spikeosc.control.osc import AnalyticalController
from spikeosc.control.trajectory import ReachConfig
from spikeosc.experiments.neural import NeuralOptions, compile_for, make_runtime
from spikeosc.experiments.reach import run_reach
from spikeosc.sim.plant import PlantConfig

SMALL = NeuralOptions(neurons=48, neuron="lif", encoders="random", tuning="analytic")


@pytest.fixture(scope="module")
def small_file(neurobot, tmp_path_factory):
    path = tmp_path_factory.mktemp("ctrl") / "small.npz"
    compile_for(neurobot, SMALL, seed=0).save(path)
    return path


def test_cli_neural_reach_outputs(small_file, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["reach", "--controller", "neural", "--controller-file", str(small_file), "--reaches", "2",
                 "--out", str(out), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)["metrics"]
    for key in ("rmse_m", "rmse_pct", "hold_offset_m", "torque_error", "force_clip_fraction",
                "input_saturation_fraction", "real_time_factor", "controller_real_time_factor", "seed",
                "neurons_per_pool"):
        assert key in m, key
    assert m["neurons_per_pool"] == 48 and len(m["torque_error"]) == 3
    assert np.all(np.asarray(m["rmse_m"]) < 0.03)  # follows the path to a few centimetres
    for name in ("raster.png", "trajectory.png", "paths3d.png", "log.npz", "metrics.json"):
        assert (out / name).stat().st_size > 0
    log = np.load(out / "log.npz")
    assert "tau_ref" in log and np.all(np.isfinite(log["tau"]))


def test_dropped_and_out_of_domain_readings_are_saturated_counted_and_survived(neurobot, small_file):
    from spikeosc.nef.compiled import CompiledController

    compiled = CompiledController.load(small_file)
    ctrl = make_runtime(compiled, SMALL, seed=0)
    faulty = replace(PlantConfig(), sensor_fault_rate=0.01, fault_seed=4)
    # Start outside the +-30 deg domain: the pools saturate (counted) and the arm is brought in.
    cfg = ReachConfig(n_reaches=1, start_q=(0.0, np.deg2rad(-36.0), np.deg2rad(33.0)))
    res = run_reach(neurobot, ctrl, "neural", 0, reach=cfg, plant=faulty, reference=AnalyticalController(neurobot))
    m, log = res.metrics, res.log
    assert m["sensor_fault_fraction"] > 0.01  # ~3 % of steps have at least one NaN coordinate
    assert m["input_saturation_fraction"] > 0
    assert np.all(np.isfinite(log["tau"])) and np.all(np.isfinite(log["x"]))
    qdot = np.diff(log["q"][:, 0], axis=0) / 1e-3
    assert np.abs(qdot).max() < 5.0  # bounded velocity, no divergence
    assert np.linalg.norm(log["x"][-1, 0] - log["x_des"][-1, 0]) < 0.03


def test_neural_controller_holds_stable_through_holds(neurobot, small_file):
    from spikeosc.nef.compiled import CompiledController

    ctrl = make_runtime(CompiledController.load(small_file), SMALL, seed=1)
    res = run_reach(neurobot, ctrl, "neural", 3, reach=ReachConfig(n_reaches=3))
    t, err = res.log["t"], np.linalg.norm(res.log["x"][:, 0] - res.log["x_des"][:, 0], axis=1)
    for r in range(3):
        start, end = (t >= r * 6 + 3) & (t < r * 6 + 3.2), (t >= r * 6 + 5.8) & (t < r * 6 + 6)
        # The arm settles during every hold (overdamped, no divergence), to within a few cm even
        # with this 48-neuron network (friction and the low gains leave an offset, as in the paper).
        assert err[end].mean() < err[start].mean() and err[end].max() < 0.025
    qdot = np.diff(res.log["q"][:, 0], axis=0) / 1e-3
    assert np.abs(qdot).max() < 3.0
    assert res.metrics["force_clip_fraction"] < 0.05
