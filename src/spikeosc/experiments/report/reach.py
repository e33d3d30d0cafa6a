"""Stage 4: a neural reaching run with the Fig. 1B spike raster.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spikeosc.experiments.report.common import Run, cmp, fig, opts_flags, shell_path, table
from spikeosc.experiments.report.config import ReportError


def reach(run: Run) -> dict:
    from spikeosc.control.trajectory import ReachConfig
    from spikeosc.experiments.neural import run_neural_reach
    from spikeosc.sim.plant import PlantConfig

    cfg = run.cfg
    out = run.out / "reach"
    out.mkdir(parents=True, exist_ok=True)
    if not run.controller_path.exists():
        raise ReportError(f"no compiled controller at {run.controller_path} (the controller stage failed)")
    reach_cfg = ReachConfig(n_reaches=cfg.raster_reaches)
    pcfg = PlantConfig()
    result, written = run_neural_reach(run.robot, run.opts(), cfg.main_seed, reach_cfg, pcfg, out,
                                       controller_file=run.controller_path,
                                       on_progress=lambda d, t: run.p.step("neural reaching", d, t),
                                       log=run.p.log)
    m = result.metrics
    # Neural vs analytical executed paths on the same goals: the sweep's stored excerpts.
    vs_ana = None
    a_path = run.sweep_dir / "runs" / f"analytical-seed{cfg.main_seed}.npz"
    n_path = run.sweep_dir / "runs" / f"neural-{cfg.main_neurons}-seed{cfg.main_seed}.npz"
    if a_path.exists() and n_path.exists():
        a, n = np.load(a_path), np.load(n_path)
        k = min(len(a["x"]), len(n["x"]))
        vs_ana = float(np.sqrt(np.mean(np.sum((n["x"][:k] - a["x"][:k]) ** 2, axis=1))))
    sweep_norm = None
    sw = run.sections.get("sweep", {}).get("results", {}).get("runs", [])
    big = [r for r in sw if r["controller"] == "neural" and r["neurons_per_pool"] == cfg.main_neurons]
    if big:
        sweep_norm = float(np.mean([np.linalg.norm(r["rmse_m"]) for r in big]))
    figs = {Path(f).stem: Path(f) for f in written["figures"] if f.endswith(".png")}
    rows = [["RMSE (mm)", *[float(v) * 1e3 for v in m["rmse_m"]]],
            ["RMSE (% of span)", *[float(v) for v in m["rmse_pct"]]],
            ["hold offset (mm)", *[float(v) * 1e3 for v in m["hold_offset_m"]]],
            ["torque error (joint 0/1/2)", *[float(v) for v in m["torque_error"]]]]
    comparisons = [
        cmp("RMS tracking error, neural vs desired path (3-D norm)", "tracking_cm",
             float(m["rmse_norm_m"]) * 100, "cm", note=f"this run: {cfg.raster_reaches} reaches"),
    ]
    if sweep_norm is not None:
        comparisons.append(cmp("RMS tracking error, neural vs desired path (3-D norm), sweep runs", "tracking_cm",
                                sweep_norm * 100, "cm",
                                note=f"mean over seeds of the {cfg.main_neurons}/pool sweep runs"))
    if vs_ana is not None:
        comparisons.append(cmp("RMS distance of neural from analytical executed path (3-D)", "tracking_cm",
                                vs_ana * 100, "cm",
                                note="same goals and seed; the sweep's stored excerpt (first reaches, 10 ms "
                                     "samples)"))
    comparisons.append(cmp("total neurons", "total_neurons", int(m["total_neurons"]), "neurons"))
    flags = opts_flags(run.opts(), ("decode",))
    captions = {
        "raster": f"Fig. 1B: spikes of all {m['total_neurons']} neurons (one colour per pool) during reach "
                  f"{2 if cfg.raster_reaches > 1 else 1}, and below, each joint's commanded torque from the "
                  "spiking controller with the analytical controller's torque on the same states.",
        "trajectory": "Desired (dashed) and executed end-effector x, y, z over the whole neural run.",
        "paths3d": "The same run in 3-D: desired (dashed) and executed end-effector paths.",
    }
    return {
        "title": "Reaching with the spiking controller (Fig. 1B)",
        "results": {"metrics": {k: m[k] for k in ("rmse_m", "rmse_pct", "rmse_norm_m", "hold_offset_m",
                                                  "torque_error", "real_time_factor", "wall_time_s",
                                                  "sim_time_s", "mean_rate_hz", "total_neurons",
                                                  "neurons_per_pool", "input_saturation_fraction",
                                                  "force_clip_fraction", "seed") if k in m},
                    "neural_vs_analytical_rms_m": vs_ana, "sweep_rmse_norm_m": sweep_norm,
                    "control_period_s": pcfg.control_period},
        "tables": [table(f"Neural reaching: {cfg.raster_reaches} reaches, {m['total_neurons']} neurons, "
                          f"seed {cfg.main_seed}; {m['sim_time_s']:.0f} s of robot time at "
                          f"{m['real_time_factor']:.2f}x real time", ["metric", "x / joint 0",
                          "y / joint 1", "z / joint 2"], rows, ["", ".2f", ".2f", ".2f"])],
        "figures": [fig(figs[s], run.out, captions[s]) for s in ("raster", "trajectory", "paths3d") if s in figs],
        "comparisons": comparisons,
        "command": f"spikeosc reach --controller neural --controller-file {shell_path(run.controller_path)} "
                   f"--reaches {cfg.raster_reaches} --seed {cfg.main_seed}{flags} --out {shell_path(out)}",
        "text": f"Mean firing rate {m['mean_rate_hz']:.0f} Hz.",
    }
