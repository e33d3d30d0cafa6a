"""Stage 2: the largest network of the sweep compiled once (where the sweep's cache looks for it, so
the sweep reuses it), per-pool decode errors, and Fig. 3.
"""

from __future__ import annotations

import time

from spikeosc.experiments.report.common import Run, cmp, fig, opts_flags, shell_path, table
from spikeosc.experiments.report.config import ReportError


def controller(run: Run) -> dict:
    from spikeosc.experiments.neural import controller_for
    from spikeosc.nef.figures import fig3

    cfg, opts = run.cfg, run.opts()
    t0 = time.perf_counter()
    try:  # the sweep's cache: the sweep stage reuses this build
        src = controller_for(run.robot, opts, cfg.main_seed, cache_dir=run.controller_path.parent,
                             progress=lambda d, t: run.p.step("compiling pools", d, t))
    except ValueError as exc:  # a cached file that records other options
        raise ReportError(f"{exc}; use another --out or remove {run.sweep_dir}") from None
    compiled, reused = src.compiled, not src.built
    assert src.path == run.controller_path, (src.path, run.controller_path)
    wall = time.perf_counter() - t0
    run.compiled = compiled
    s = compiled.settings
    pools = []
    rows = []
    for i, p in enumerate(compiled.pools):
        info = {k: v for k, v in p.info.items() if isinstance(v, (int, float, str))}
        pools.append({"pool": i, "domain": list(p.domain), "outputs": list(p.outputs),
                      "neurons": int(p.n_neurons), "silent": int(p.silent().sum()),
                      "decode_error_pct": [float(e) for e in p.decode_error], "info": info})
        errs = {o: float(e) for o, e in zip(p.outputs, p.decode_error)}
        rows.append([i, "{" + ", ".join(p.domain) + "}", int(p.n_neurons), int(p.silent().sum()),
                     info.get("reg", "-"), *[errs.get(o, "-") for o in compiled.outputs],
                     info.get("time_tuning_s", "-")])
    mesh_points = int(s.get("n_mesh", 10)) ** max(len(p.domain) for p in compiled.pools)
    per_point = float(s.get("t_settle", 0.0)) + float(s.get("t_window", 0.0)) if s.get("tuning") == "measured" else 0.0
    sampling_pool_s = mesh_points * per_point
    tuning_wall = float(sum(p.info.get("time_tuning_s", 0.0) for p in compiled.pools))
    # Fig. 3: the (q0, q2, f0) pool, as in the paper; where `spikeosc inspect` would write it.
    fig_dir = run.out / "fig3"
    k = next((i for i, p in enumerate(compiled.pools) if set(p.domain) == {"q0", "q2", "f0"}), 0)
    pool = compiled.pools[k]
    run.p.step("Fig. 3 (measuring the slices)", 0, 1)
    fig_path = fig3(pool, fig_dir / f"fig3_pool{k}_{pool.outputs[0]}.png", output=0, settings=s)
    run.p.step("Fig. 3 (measuring the slices)", 1, 1)
    held = "q2 = 0 (left) and q2 = pi/8 (right)" if pool.domain[1] == "q2" else "two values of the middle input"
    flags = opts_flags(opts, ("neuron", "encoders", "tuning"))
    out_rel = shell_path(run.controller_path)
    comparisons = [
        cmp("total neurons", "total_neurons", int(compiled.n_neurons), "neurons",
             note=f"{len(compiled.pools)} pools x {compiled.pools[0].n_neurons}"),
        cmp("mesh points", "mesh", " × ".join([str(int(s.get("n_mesh", 10)))] * pool.dim) + " mesh", ""),
        cmp("spiking-response sampling time", "sampling_time",
             [sampling_pool_s / 60.0, len(compiled.pools) * sampling_pool_s / 60.0], "min of neuron time",
             note=(f"{mesh_points} mesh points x ({s.get('t_settle', 0)} s settle + {s.get('t_window', 0)} s "
                   f"count) = {sampling_pool_s:.0f} s per pool: pools sampled at once / one after another. "
                   f"Emulating it took {tuning_wall:.1f} s of wall time here.")
             if per_point else "closed-form tuning (no sampling) in this configuration"),
    ]
    return {
        "title": "Compiled controller (Fig. 3)",
        "results": {"pools": pools, "settings": s, "seed": compiled.seed, "n_neurons": int(compiled.n_neurons),
                    "build_time_s": float(compiled.build_time_s), "wall_s": wall, "reused_file": reused,
                    "file": run.controller_path.relative_to(run.out).as_posix(),
                    "mesh_points_per_pool": mesh_points, "sampling_neuron_time_per_pool_s": sampling_pool_s,
                    "tuning_wall_s": tuning_wall, "fig3_pool": k},
        "tables": [table(f"Pools of the compiled controller ({compiled.n_neurons} {s.get('neuron')} neurons, "
                          f"{s.get('encoders')} encoders, {s.get('tuning')} tuning, seed {compiled.seed})",
                          ["pool", "domain", "neurons", "silent", "ridge (frac. of max rate)",
                           *[f"{o} decode error (% of range)" for o in compiled.outputs], "tuning wall (s)"],
                          rows, ["d", "", "d", "d", ".0e", *[".2f"] * len(compiled.outputs), ".1f"],
                          note="decode error: held-out static RMSE at random points of the domain, "
                               "% of the sub-function's range")],
        "figures": [fig(fig_path, run.out,
                         f"Fig. 3 for our pool {k} {{{', '.join(pool.domain)}}} (the paper's pool 0), output {pool.outputs[0]} = "
                         f"{pool.functions[0]}: target (row 1) and decoded (row 2) sub-function over "
                         f"{pool.domain[0]} and {pool.domain[2]} with {held}; below, the measured tuning of "
                         f"the nine neurons with the largest decoders on the same slices.")],
        "comparisons": comparisons,
        "command": (f"spikeosc build --neurons {opts.neurons}{flags} --seed {cfg.main_seed} --out {out_rel} && "
                    f"spikeosc inspect {out_rel} --out {shell_path(fig_dir)}"),
        "text": f"Compiled {compiled.n_neurons} neurons in {compiled.build_time_s:.1f} s"
                + (" (loaded from an earlier run)" if reused else "") + ".",
    }
