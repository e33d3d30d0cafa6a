"""Stage 6: the quick speed benchmark, the real-time factors of the runs above, and the power row.
"""

from __future__ import annotations

from pathlib import Path

from spikeosc.experiments import speed as speed_experiments
from spikeosc.experiments.io import write_json
from spikeosc.experiments.report.common import REPO_ROOT, Run, cmp, fig, load_avg, shell_path, table


def power_row(run: Run) -> dict:
    """The paper's 3.75 mW beside an ESTIMATE from our network's measured activity."""
    from spikeosc.experiments.neural import load_compiled
    from spikeosc.interop.energy import SOURCES, measure_at_rest

    note = "not measured: software emulation on a general-purpose CPU"
    ours = None
    try:
        est = measure_at_rest(load_compiled(run.controller_path), seconds=0.5, seed=run.cfg.main_seed)
    except Exception as exc:  # no controller (its stage failed): the row says so
        note += f"; no estimate ({type(exc).__name__})"
    else:
        ours = round(est.neurogrid_w * 1e3, 3)
        note += (f"; ESTIMATE from this network's activity at rest ({est.spikes_per_s:.3g} spikes/s, "
                 f"{est.synaptic_events_per_s:.3g} synaptic events/s): Neurogrid board-power share "
                 f"{est.neurogrid_w * 1e3:.3g} mW [{SOURCES['neurogrid']}], Loihi dynamic "
                 f"{est.loihi_w * 1e3:.3g} mW [{SOURCES['loihi']}]")
    return cmp("power per robot (estimate)", "robots_per_chip", ours, "mW", note=note, paper=[3.75])



def speed(run: Run) -> dict:
    cfg = run.cfg
    out = run.out / "bench"
    pcfg_rate = 1.0 / run.sections.get("reach", {}).get("results", {}).get("control_period_s", 1e-3)
    # Real-time factors the runs above measured (always available).
    rtf_rows = []
    for r in run.sections.get("sweep", {}).get("results", {}).get("runs", []):
        rtf_rows.append([f"sweep {r['key']}", r["real_time_factor"]])
    rm = run.sections.get("reach", {}).get("results", {}).get("metrics")
    if rm:
        rtf_rows.append(["neural reaching run (with spike recording)", rm["real_time_factor"]])
    dm = run.sections.get("draw", {}).get("results", {}).get("metrics")
    if dm:
        rtf_rows.append(["drawing run (neural, with scene logging)", dm["real_time_factor"]])
    tables = [table("Closed-loop real-time factors measured by the runs above (robot time / wall time, one "
                     "robot)", ["run", "x real time"], rtf_rows, ["", ".2f"],
                     note="the machine was shared; load average at the start of this stage: "
                          + (", ".join(f"{v:.1f}" for v in (load_avg() or []))))]
    results: dict = {"control_rate_hz": pcfg_rate, "run_real_time_factors": rtf_rows}
    figures = []
    neural_rtf = [row[1] for row in rtf_rows if "neural" in row[0]]
    comparisons = [
        cmp("control rate (robot time)", "control_rate_hz", pcfg_rate, "Hz",
             note="the loop runs at 1 kHz of robot time; the emulation keeps pace with the wall clock where "
                  "the real-time factor is >= 1 (lowest neural run here: "
                  + (f"{min(neural_rtf):.2f}x)" if neural_rtf else "n/a)")),
    ]
    bench_error = None
    if cfg.bench_sections:
        try:
            out.mkdir(parents=True, exist_ok=True)
            res = run_bench(run, out)
            results["bench"] = res
            tables += bench_tables(res)
            if (out / "scaling.png").exists() and "scaling" in res:
                figures.append(fig(out / "scaling.png", run.out,
                                    "Network cost per 1 ms step: left, vs neurons per pool (5 pools, one "
                                    "robot); right, vs robots B stepped at once (5 x 256 LIF each); the "
                                    "dotted line is real time on one core."))
            comparisons += bench_comparisons(res)
            if res.get("errors"):
                bench_error = "benchmark sections that failed: " + "; ".join(
                    f"{k}: {v}" for k, v in res["errors"].items())
        except Exception as exc:  # the benchmark is someone else's moving target
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            bench_error = f"the speed benchmark failed: {type(exc).__name__}: {first}"[:400]
    if bench_error:
        results["bench_error"] = bench_error
    comparisons.append(power_row(run))
    only = " ".join(f"--only {s}" for s in cfg.bench_sections)
    cmd = (f"spikeosc bench{' --quick' if cfg.bench_quick else ''} {only} --brian2 {brian2_arg(run)!r} "
           f"--out {shell_path(out)}") if cfg.bench_sections else "spikeosc reach --controller neural (see above)"
    return {
        "title": "Speed",
        "results": results,
        "tables": tables,
        "figures": figures,
        "comparisons": comparisons,
        "command": cmd,
        "warning": bench_error,
        "text": ("" if cfg.bench_sections else
                                "The speed benchmark is not part of this configuration; the real-time factors "
                                "come from the runs above."),
    }



def brian2_arg(run: Run) -> str:
    venv = REPO_ROOT / ".venv-brian2" / "bin" / "python"
    return "numpy,cpp_standalone" if (not run.cfg.bench_quick and venv.exists()) else ""



def run_bench(run: Run, out: Path) -> dict:
    """The bench sections of the report's configuration (`experiments.speed.run_sections`), one
    section's failure keeping the others' numbers; written to out/bench.json."""
    secs = run.cfg.bench_sections
    res = speed_experiments.run_sections(secs, run.cfg.bench_quick, run.p.log,
                                         [m for m in brian2_arg(run).split(",") if m], out, keep_going=True,
                                         on_section=lambda i, n, s: run.p.step(f"bench: {s}", i, n))
    write_json(out / "bench.json", res)
    return res



def _controller_label(r: dict) -> str:
    """A loop row's controller, with its runtime precision when not exact (docs/precision.md)."""
    p = r.get("precision", "exact")
    return r["controller"] if p == "exact" else f"{r['controller']}, precision {p}"


def bench_tables(res: dict) -> list[dict]:
    ts = []
    if "network" in res:
        rows = []
        for r in res["network"]["rows"]:
            if "us_per_sim_ms" in r:
                rows.append([r["engine"], r["model"], r["dt_ms"], r["decode"], r["us_per_sim_ms"],
                             r["real_time_factor"], r.get("ours_exact_speedup", "-")])
            else:
                rows.append([r["engine"], r["model"], "-", "-", "-", "-", str(r.get("error", ""))[:60]])
        ts.append(table("Benchmark 1: the network alone, 5 pools x 256 neurons, 3-D input, 2 decoded outputs "
                         "per pool", ["engine", "neuron", "dt (ms)", "decode", "us per simulated ms",
                                      "x real time", "time / spikeosc lif exact"], rows,
                         ["", "", "g", "", ".1f", ".1f", ".2f"],
                         note=f"medians of {res['network'].get('repeats')} repeats; load average "
                              f"{res['network']['load_avg'][0]:.1f}"))
    if "loop" in res:
        rows = [[r["loop"], _controller_label(r), r.get("dt_ms", "-"), r.get("B", 1), r.get("us_per_robot_step", "-"),
                 r["real_time_factor"], r.get("robot_real_time_factor", r["real_time_factor"]),
                 r.get("B_real_time_1core", "-")] for r in res["loop"]["rows"]]
        ts.append(table("Benchmark 2: closed loop (MuJoCo plant + full signal path), B robots at once",
                         ["loop", "controller", "dt (ms)", "B", "us per robot step", "x real time",
                          "robots x real time", "robots in real time per core"], rows,
                         ["", "", "g", "d", ".1f", ".1f", ".1f", ".0f"],
                         note=f"load average {res['loop']['load_avg'][0]:.1f}"))
    if "build" in res:
        rows = [[r["what"], r["s"], r["s_min"]] for r in res["build"]["rows"]]
        ts.append(table("Benchmark 3: building the controller", ["what", "median (s)", "min (s)"], rows,
                         ["", ".1f", ".1f"]))
    if "scaling" in res:
        rows = [[r["axis"], r["n"], r["B"], r["us_per_step"], r["us_per_step"] * 1e3 / (5 * r["n"] * r["B"])]
                for r in res["scaling"]["rows"]]
        ts.append(table("Benchmark 4: scaling of the network step (LIF, dt 1 ms, probabilistic decode)",
                         ["axis", "neurons per pool", "robots B", "us per 1 ms step", "ns per neuron-step"],
                         rows, ["", "d", "d", ".1f", ".2f"],
                         note=f"load average {res['scaling']['load_avg'][0]:.1f}"))
    return ts



def bench_comparisons(res: dict) -> list[dict]:
    out = []
    loop = [r for r in res.get("loop", {}).get("rows", [])
            if isinstance(r.get("B_real_time_1core"), (int, float)) and isinstance(r.get("B"), int)
            and str(r.get("controller", "")).startswith("neural") and r["B"] > 1]
    for model in ("qif", "lif"):  # qif: the paper's silicon neuron
        rows = [r for r in loop if r["controller"].endswith(model)]
        if not rows:
            continue
        best = max(rows, key=lambda r: r["B_real_time_1core"])
        out.append(cmp(f"robots one CPU core keeps in real time (closed loop, {model.upper()} neurons)",
                        "robots_per_chip", best["B_real_time_1core"], "robots",
                        note=f"5 x 256 {model.upper()}, dt {best.get('dt_ms')} ms, measured at B = {best['B']}; "
                             "the paper's figure is robots on one Neurogrid", paper=[800]))
    sc = [r for r in res.get("scaling", {}).get("rows", []) if r.get("axis") == "B" and isinstance(r.get("B"), int)
          and r["B"] > 1 and isinstance(r.get("us_per_step"), (int, float))]
    if sc:
        best = max(sc, key=lambda r: r["B"] * 1e3 / r["us_per_step"])
        out.append(cmp("robots' networks one CPU core steps in real time (network only)", "robots_per_chip",
                        best["B"] * 1e3 / best["us_per_step"], "robots",
                        note=f"5 x {best['n']} LIF each, measured at B = {best['B']}; the paper's figure is robots "
                             "on one Neurogrid", paper=[800]))
    return out
