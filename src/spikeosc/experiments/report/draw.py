"""Stage 5: drawing a circle on a randomly shaken surface (trace image, video if GL works).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from spikeosc.experiments.report.common import Run, cmp, fig, opts_flags, shell_path, table


def draw(run: Run) -> dict:
    """`spikeosc draw`'s run (experiments.draw.draw_experiment): the network built as the command
    builds it, with this report's neural options and the drawing's ridge (DRAW_NOISE_T_AVG)."""
    from spikeosc.experiments.draw import DrawConfig, draw_experiment, render_video
    from spikeosc.experiments.neural import DRAW_NOISE_T_AVG, load_compiled
    from spikeosc.sim.plant import PlantConfig

    cfg = run.cfg
    out = run.out / "draw"
    out.mkdir(parents=True, exist_ok=True)
    dcfg = replace(DrawConfig(), shape=cfg.draw_shape, perturb=cfg.draw_perturb, duration=cfg.draw_duration)
    pcfg = PlantConfig()
    opts = replace(run.opts(), noise_t_avg=DRAW_NOISE_T_AVG)
    result, written = draw_experiment(dcfg, "neural", cfg.main_seed, out, pcfg, opts=opts, video=cfg.video,
                                      on_progress=lambda d, t: run.p.step("drawing", d, t), log=run.p.log)
    controller_file = Path(result.params["controller_file"])
    compiled = load_compiled(controller_file)
    m = result.metrics
    video, video_msg = None, "video not requested in this configuration"
    if cfg.video:
        run.p.step("rendering drawing.mp4", 0, 1)
        path, video_msg = render_video(out)
        run.p.step("rendering drawing.mp4", 1, 1)
        if path is not None:
            video = Path(path).relative_to(run.out).as_posix()
    figs = [Path(f) for f in written["figures"] if f.endswith(".png")]
    reach_t = run.compiled.settings.get("noise_t_avg") if run.compiled is not None else None
    ridge = float(np.mean([p.info.get("reg", float("nan")) for p in compiled.pools]))
    keys = ("inplane_rmse_m", "inplane_max_error_m", "contact_fraction", "lift_offs", "pen_height_p95_m",
            "normal_force_mean_n", "normal_force_commanded_n", "surface_peak_displacement_m",
            "surface_peak_speed_m_s", "peak_ee_speed_m_s", "stable", "stability_checks", "laps",
            "real_time_factor", "wall_time_s", "sim_time_s", "shape", "perturbation", "torque_error",
            "total_neurons", "seed")
    rows = [["in-plane RMSE (mm)", m["inplane_rmse_m"] * 1e3], ["in-plane max error (mm)", m["inplane_max_error_m"] * 1e3],
            ["time in contact (%)", 100 * m["contact_fraction"]], ["lift-offs (>= 10 ms)", m["lift_offs"]],
            ["pen height above surface, 95th percentile (mm)", m["pen_height_p95_m"] * 1e3],
            ["normal force mean (N)", m["normal_force_mean_n"]],
            ["normal force commanded, kp_z x press depth (N)", m["normal_force_commanded_n"]],
            ["surface peak displacement (cm)", m["surface_peak_displacement_m"] * 100],
            ["surface peak speed (m/s)", m["surface_peak_speed_m_s"]],
            ["laps of the shape", m["laps"]],
            ["stable (finite, speeds and torques bounded)", "yes" if m["stable"] else "NO"]]
    comparisons = [
        cmp("peak displacement of the drawing surface", "perturbation_cm", m["surface_peak_displacement_m"] * 100,
             "cm", note=f"{m['perturbation']}; the controller stayed " + ("stable" if m["stable"] else "UNSTABLE")),
    ]
    flags = opts_flags(opts, ("decode",))
    flags += f" --neurons {opts.neurons}" if opts.neurons != 256 else ""  # the command builds the same network
    vflag = " --video" if cfg.video else ""
    return {
        "title": "Drawing on a shaken surface (Sec. IV.A)",
        "results": {"metrics": {k: m[k] for k in keys if k in m}, "video": video, "video_message": video_msg,
                    "network": {"file": Path(controller_file).relative_to(run.out).as_posix(),
                                "own_build": True, "noise_t_avg_s": opts.noise_t_avg, "mean_ridge": ridge},
                    "gains_kp": list(dcfg.kp), "duration_s": dcfg.duration},
        "tables": [table(f"Drawing a {m['shape']} with {m['total_neurons']} spiking neurons under "
                          f"{m['perturbation']} ({m['sim_time_s']:.1f} s of robot time)", ["metric", "value"],
                          rows, ["", ".2f"],
                          note=f"vertical gain kp_z = {dcfg.kp[2]:g} N/m vs {dcfg.kp[0]:g} in-plane: the "
                               "paper 'reduced the vertical axis gains during this task to increase "
                               "compliance' (IV.A). Only the drawing phase (after the pen lands) counts.")],
        "figures": [fig(f, run.out, "The ink left on the surface (in the surface's frame) over the desired "
                                      f"{m['shape']} (dashed); the surface's displacement over time; the pen's "
                                      "normal force.") for f in figs],
        "video": video,
        "video_message": video_msg,
        "comparisons": comparisons,
        "command": f"spikeosc draw --shape {cfg.draw_shape} --perturb {cfg.draw_perturb} --controller neural "
                   f"--duration {cfg.draw_duration:g} --seed {cfg.main_seed}{flags}{vflag} --out {shell_path(out)}",
        "text": (f"The drawing network is built as `spikeosc draw` builds it: {opts.neurons} neurons per pool, "
                 f"its decoder ridge validated against {opts.noise_t_avg:g} s of spike noise"
                 + (f" (the reaching network above: {reach_t:g} s)" if reach_t is not None else "")
                 + f"; mean ridge over pools {ridge:.2g}. ") + video_msg,
    }
