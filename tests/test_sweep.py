"""The neuron-count sweep: real (small) spiking controllers, statistics, figures and resuming."""

import json

import numpy as np

from spikeosc.experiments.neural import NeuralOptions
from spikeosc.experiments.sweep import SweepPlan, median_ci, run_sweep, sweep_figures

SMALL = NeuralOptions(neuron="lif", encoders="random", tuning="analytic")


def test_median_ci_brackets_the_median():
    x = np.random.default_rng(0).normal(size=(200, 3)) + [0, 5, 10]
    med, lo, hi = median_ci(x)
    assert np.all(lo <= med) and np.all(med <= hi)
    np.testing.assert_allclose(med, np.median(x, axis=0))
    assert np.all(hi - lo < 0.5)


def test_sweep_runs_summarizes_and_resumes(neurobot, tmp_path):
    plan = SweepPlan(neurons=(16, 48), reaches=1, seeds=(0,))
    seen = []
    summary = run_sweep(neurobot, plan, tmp_path, SMALL, on_run=lambda k, skipped: seen.append((k, skipped)))
    assert seen == [("analytical-seed0", False), ("neural-16-seed0", False), ("neural-48-seed0", False)]
    rows = {(r["controller"], r["neurons_per_pool"]): r for r in summary["rows"]}
    assert set(rows) == {("analytical", None), ("neural", 16), ("neural", 48)}
    for n in (16, 48):
        r = rows[("neural", n)]
        assert len(r["torque_error"]["median"]) == 3 and np.all(np.isfinite(r["rmse_ratio_to_analytical"]))
    # More neurons decode the law better, so the torque error drops.
    assert np.mean(rows[("neural", 48)]["torque_error"]["median"]) < np.mean(rows[("neural", 16)]["torque_error"]["median"])
    on_disk = json.loads((tmp_path / "sweep.json").read_text())
    assert on_disk["rows"][0]["controller"] == "analytical"
    figs = sweep_figures(summary, tmp_path)
    assert {p.name for p in figs} >= {"fig4a_trajectories.png", "fig4b_rmse.png", "fig4c_torque_error.png"}

    # Resume: nothing is recomputed, and a removed run is the only one redone.
    (tmp_path / "runs" / "neural-16-seed0.json").unlink()
    seen.clear()
    again = run_sweep(neurobot, plan, tmp_path, SMALL, on_run=lambda k, skipped: seen.append((k, skipped)))
    assert seen == [("analytical-seed0", True), ("neural-16-seed0", False), ("neural-48-seed0", True)]
    for i in range(3):  # the redone run reproduces its numbers exactly (same seed, same spikes)
        assert np.array_equal(again["rows"][i]["rmse_m"]["median"], summary["rows"][i]["rmse_m"]["median"])
