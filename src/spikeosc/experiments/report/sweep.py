"""Stage 3: Fig. 4A-C, analytical vs neural at each neuron count on the same goals.
"""

from __future__ import annotations

import time

import numpy as np

from spikeosc.experiments.report.common import Run, cmp, fig, opts_flags, shell_path, table
from spikeosc.experiments.report.config import NORMALIZATION, PAPER_CLAIMS, ReportError


def check_sweep_dir(run: Run, plan) -> None:
    """Refuse a DIR whose sweep results (runs or cached controllers) were made with any other
    setting than this run's (reaches, neural options, plant, gains, robot, version)."""
    from spikeosc.experiments.sweep import scan_sweep_dir
    from spikeosc.sim.plant import PlantConfig

    state = scan_sweep_dir(run.robot, plan, run.sweep_dir, run.opts(), PlantConfig())
    if state.stale:
        f, why = state.stale[0]
        raise ReportError(f"{run.sweep_dir} holds sweep results made with other settings ({f.name}: {why}); "
                          f"use another --out or remove {run.sweep_dir}")



def sweep(run: Run) -> dict:
    from spikeosc.control.trajectory import ReachConfig
    from spikeosc.experiments.sweep import SweepPlan, run_sweep, sweep_figures

    cfg = run.cfg
    plan = SweepPlan(tuple(cfg.neurons), cfg.reaches, tuple(cfg.seeds))
    check_sweep_dir(run, plan)
    keys = plan.keys()
    done = [0]
    skipped = []

    def on_run(key, was_skipped):
        done[0] += 1
        if was_skipped:
            skipped.append(key)
        run.p.log(f"  sweep: {'reused' if was_skipped else 'finished'} {key} ({done[0]}/{len(keys)})")

    def on_progress(d, t):
        run.p.step(f"sweep run {done[0] + 1}/{len(keys)}", d, t)

    from spikeosc.experiments.io import output_lock

    t0 = time.perf_counter()
    with output_lock(run.sweep_dir):  # nobody runs `spikeosc sweep` into it meanwhile
        summary = run_sweep(run.robot, plan, run.sweep_dir, run.opts(), on_run=on_run,
                            on_progress=on_progress, log=run.p.log, workers=run.workers)
    figs = [f for f in sweep_figures(summary, run.sweep_dir) if f.suffix == ".png"]
    wall = time.perf_counter() - t0
    rows_out = []
    for r in summary["rows"]:
        name = "analytical" if r["controller"] == "analytical" else f"neural {r['neurons_per_pool']}"
        te = r.get("torque_error")
        rows_out.append([name, r["runs"], r["reaches"],
                         *[f"{r['rmse_pct']['median'][i]:.2f} [{r['rmse_pct']['ci_low'][i]:.2f}, "
                           f"{r['rmse_pct']['ci_high'][i]:.2f}]" for i in range(3)],
                         *([float(te["median"][j]) for j in range(3)] if te else ["-"] * 3)])
    by = {(r["controller"], r["neurons_per_pool"]): r for r in summary["rows"]}
    ana = by.get(("analytical", None))
    big = by.get(("neural", cfg.main_neurons))
    comparisons = []
    paper_n, paper_a = PAPER_CLAIMS["rmse_neural_256"]["value"], PAPER_CLAIMS["rmse_analytical"]["value"]
    if big is not None:
        comparisons.append(cmp(f"neural RMSE x/y/z, {cfg.main_neurons}/pool (median per reach)",
                                "rmse_neural_256", [float(v) for v in big["rmse_pct"]["median"]], "%",
                                note="" if cfg.main_neurons == 256 else f"ours at {cfg.main_neurons}/pool"))
    if ana is not None:
        comparisons.append(cmp("analytical RMSE x/y/z (median per reach)", "rmse_analytical",
                                [float(v) for v in ana["rmse_pct"]["median"]], "%"))
    if big is not None and ana is not None:
        comparisons.append(cmp("neural / analytical RMSE ratio x/y/z", "rmse_neural_256",
                                [float(v) for v in np.asarray(big["rmse_pct"]["median"]) /
                                 np.asarray(ana["rmse_pct"]["median"])], "ratio",
                                paper=[round(a / b, 2) for a, b in zip(paper_n, paper_a)],
                                note="paper value computed from the two quoted triples"))
    neural = [r for r in summary["rows"] if r["controller"] == "neural"]
    if len(neural) >= 2:
        te = np.array([np.mean(r["torque_error"]["median"]) for r in neural])
        trend = "decreases" if np.all(np.diff(te) < 0) else "not monotone"
        comparisons.append(cmp("torque error vs neuron count (mean over joints of the medians)",
                                "torque_error_trend",
                                f"{trend}: " + ", ".join(f"{r['neurons_per_pool']}: {v:.3f}"
                                                         for r, v in zip(neural, te)), ""))
    comparisons.append(cmp("neurons per pool swept", "neuron_counts", list(cfg.neurons), "neurons per pool"))
    rc = ReachConfig()
    comparisons.append(cmp("reach / hold durations", "reach_task",
                            f"{rc.reach_time:g} s reach, {rc.hold_time:g} s hold", "",
                            note="spikeosc.control.trajectory.ReachConfig"))
    flags = opts_flags(run.opts(), ("neuron", "decode"))
    seeds = ",".join(str(s) for s in cfg.seeds)
    captions = {
        "fig4a_trajectories": "Fig. 4A: desired (dashed) and executed end-effector x, y, z over the first "
                              f"reaches of seed {cfg.main_seed}, analytical and each neuron count, same goals.",
        "fig4b_rmse": "Fig. 4B: per-reach RMSE (% of the desired path's span) vs neurons per pool, median and "
                      "bootstrapped 95% CI (grey); analytical median as a blue line with its CI band.",
        "fig4c_torque_error": "Fig. 4C: torque error (RMS of neural minus analytical torque on the same states, "
                              "over the RMS analytical torque) vs neurons per pool, per joint, median and CI.",
    }
    return {
        "title": "Neuron-count sweep (Fig. 4A-C)",
        "results": {"summary": {k: summary[k] for k in ("plan", "rows", "params")}, "wall_s": wall,
                    "runs_reused": skipped, "runs": [
                        {k: r[k] for k in ("key", "controller", "neurons_per_pool", "seed", "rmse_m", "rmse_pct",
                                           "real_time_factor")} for r in summary["runs"]]},
        "tables": [table(f"Per-reach RMSE (% of span) median [95% CI] and torque error median; "
                          f"{len(cfg.seeds)} seed(s) x {cfg.reaches} reaches",
                          ["controller", "runs", "reaches", "RMSE x (%)", "RMSE y (%)", "RMSE z (%)",
                           "torque err j0", "torque err j1", "torque err j2"], rows_out,
                          ["", "d", "d", "", "", "", ".3f", ".3f", ".3f"],
                          note=NORMALIZATION)],
        "figures": [fig(f, run.out, captions.get(f.stem, f.stem)) for f in figs],
        "comparisons": comparisons,
        "command": f"spikeosc sweep --neurons {','.join(map(str, cfg.neurons))} --reaches {cfg.reaches} "
                   f"--seeds {seeds}{flags} --out {shell_path(run.sweep_dir)}",
        "text": f"{len(keys)} runs ({len(skipped)} reused from an earlier run) in {wall:.0f} s.",
    }
