"""experiments.neural.controller_for (the one "controller for these options": file, cache or build)
and experiments.metrics.episode_metrics (the one end-of-run metrics path of reach and draw), on
real builds of small Neurobot networks and real closed-loop runs."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from spikeosc.control.osc import AnalyticalController
from spikeosc.control.trajectory import ReachConfig
from spikeosc.experiments.neural import NeuralOptions, cached_controller_path, controller_for, make_runtime
from spikeosc.experiments.reach import run_reach
from spikeosc.nef.compiled import CompiledFileError
from spikeosc.robots.model import RobotModel

# Small LIF pools with closed-form tuning: a build in about a second.
SMALL = NeuralOptions(neurons=16, neuron="lif", encoders="random", tuning="analytic", decode="quantized")


@pytest.fixture(scope="module")
def neurobot():
    return RobotModel.builtin("neurobot")


@pytest.fixture(scope="module")
def cache(neurobot, tmp_path_factory):
    """A cache folder holding one build of SMALL, seed 0, and what controller_for said about it."""
    d = tmp_path_factory.mktemp("cache")
    return d, controller_for(neurobot, SMALL, 0, cache_dir=d)


def test_a_build_lands_in_the_cache_and_is_reused(neurobot, cache):
    d, first = cache
    assert first.built and first.build_s > 0
    assert first.path == cached_controller_path(d, neurobot, SMALL, 0) and first.path.is_file()
    again = controller_for(neurobot, SMALL, 0, cache_dir=d)
    assert not again.built and again.path == first.path
    for a, b in zip(first.compiled.pools, again.compiled.pools):
        np.testing.assert_array_equal(a.decoders, b.decoders)
    assert sorted(p.name for p in d.iterdir()) == [first.path.name]  # nothing else written


def test_the_cache_key_is_every_build_setting_and_no_run_setting(neurobot, tmp_path):
    key = cached_controller_path(tmp_path, neurobot, SMALL, 0)
    for changed in (replace(SMALL, neurons=32), replace(SMALL, neuron="qif"), replace(SMALL, tuning="measured"),
                    replace(SMALL, encoders="basis-pursuit"), replace(SMALL, noise_t_avg=0.03),
                    replace(SMALL, input_mode="poisson")):
        assert cached_controller_path(tmp_path, neurobot, changed, 0) != key, changed
    assert cached_controller_path(tmp_path, neurobot, SMALL, 1) != key  # the seed
    assert cached_controller_path(tmp_path, neurobot, SMALL, 0, gravity=False) != key
    for run_only in (replace(SMALL, decode="probabilistic"), replace(SMALL, dt=5e-4),
                     replace(SMALL, latency=0.002), replace(SMALL, backend="nengo")):
        assert cached_controller_path(tmp_path, neurobot, run_only, 0) == key, run_only


def test_a_file_for_another_robot_is_refused(cache):
    _, first = cache
    with pytest.raises(CompiledFileError, match="built for model 'neurobot'"):
        controller_for(RobotModel.builtin("ur5e"), SMALL, 0, file=first.path)


def test_a_cached_file_that_records_other_options_is_refused(neurobot, cache, tmp_path):
    _, first = cache
    other = replace(SMALL, tuning="measured")  # where a measured build of these options would be cached
    shutil.copy(first.path, cached_controller_path(tmp_path, neurobot, other, 0))
    with pytest.raises(ValueError, match="was built with"):
        controller_for(neurobot, other, 0, cache_dir=tmp_path)


def test_a_broken_file_is_refused_with_its_name(neurobot, tmp_path):
    bad = tmp_path / "controller.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(CompiledFileError, match="controller.npz"):
        controller_for(neurobot, SMALL, 0, file=bad)


def test_episode_metrics_of_a_neural_reach(neurobot, cache):
    """The one metrics path: the network's numbers and the torque error come with the run, no patch."""
    _, src = cache
    ctrl = make_runtime(src.compiled, SMALL, 0)
    cfg = ReachConfig(n_reaches=1, reach_time=0.5, hold_time=0.3)
    r = run_reach(neurobot, ctrl, "neural", 0, reach=cfg, reference=AnalyticalController(neurobot))
    m, log = r.metrics, r.log
    assert m["neurons_per_pool"] == 16 and m["pools"] == len(src.compiled.pools)
    assert m["total_neurons"] == 16 * len(src.compiled.pools)
    assert m["mean_rate_hz"] > 0 and 0 <= m["input_saturation_fraction"] <= 1
    tau = log["tau_ctrl"] if "tau_ctrl" in log else log["tau"]
    d = tau[:, 0] - log["tau_ref"][:, 0]
    want = np.sqrt(np.mean(d**2, axis=0)) / np.sqrt(np.mean(log["tau_ref"][:, 0] ** 2, axis=0))
    np.testing.assert_allclose(m["torque_error"], want, rtol=1e-12)
    assert m["sim_time_s"] == pytest.approx(0.8) and m["real_time_factor"] == pytest.approx(0.8 / m["wall_time_s"])
    assert m["diverged"] is False and m["sensor_fault_fraction"] == 0.0
    assert m["controller"] == "neural" and m["seed"] == 0
