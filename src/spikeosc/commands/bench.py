"""`spikeosc bench`: parse the options, run the speed experiments
(`spikeosc.experiments.speed`), print their tables and write bench.json."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from spikeosc.cli import app
from spikeosc.experiments import speed
from spikeosc.experiments.speed import BRIAN2_MODES, BRIAN2_VENV, SECTIONS, setup_brian2


def _tables(res) -> list[Table]:
    ts = []
    if "network" in res:
        t = Table(title=f"1. network alone, 5 x 256, 3-D in, 2 decoded out per pool (load {res['network']['load_avg'][0]:.1f})")
        for c in ("engine", "neuron", "dt ms", "decode", "us / sim ms", "x real time", "ours (exact) faster by"):
            t.add_column(c, justify="right")
        for r in res["network"]["rows"]:
            if "error" in r:
                t.add_row(r["engine"], r["model"], "", "", "error", r["error"][:40], "")
                continue
            sp = r.get("ours_exact_speedup")
            t.add_row(r["engine"], r["model"], f"{r['dt_ms']:g}", r["decode"], f"{r['us_per_sim_ms']:.1f}",
                      f"{r['real_time_factor']:.0f}", f"{sp:.1f}x" if sp else "")
        ts.append(t)
    if "loop" in res:
        t = Table(title=f"2+4. closed loop (MuJoCo + plant non-idealities + full signal path) (load {res['loop']['load_avg'][0]:.1f})")
        for c in ("loop", "controller", "dt ms", "B", "us / robot step", "x real time (per robot)",
                  "robots x real time", "robots in real time / core", "RSS MB / robot"):
            t.add_column(c, justify="right")
        for r in res["loop"]["rows"]:
            p = r.get("precision", "exact")
            label = r["controller"] + (f", precision {p}" if p != "exact" else "")
            t.add_row(r["loop"], label, f"{r.get('dt_ms', ''):}" if "dt_ms" in r else "",
                      str(r.get("B", 1)), f"{r['us_per_robot_step']:.1f}" if "us_per_robot_step" in r else "",
                      f"{r['real_time_factor']:.0f}", f"{r.get('robot_real_time_factor', r['real_time_factor']):.0f}",
                      f"{r['B_real_time_1core']:.0f}" if r.get("B_real_time_1core") else "",
                      f"{r['rss_mb_per_robot']:.2f}" if "rss_mb_per_robot" in r else "")
        ts.append(t)
    if "build" in res:
        t = Table(title=f"3. build (load {res['build']['load_avg'][0]:.1f})")
        t.add_column("what")
        t.add_column("median s", justify="right")
        t.add_column("min s", justify="right")
        for r in res["build"]["rows"]:
            t.add_row(r["what"], f"{r['s']:.2f}", f"{r['s_min']:.2f}")
        ts.append(t)
    if "scaling" in res:
        t = Table(title=f"5. scaling, LIF dt 1 ms, probabilistic decode (load {res['scaling']['load_avg'][0]:.1f})")
        for c in ("axis", "neurons/pool", "B", "us / step", "min us / step", "ns / neuron-step (min)"):
            t.add_column(c, justify="right")
        for r in res["scaling"]["rows"]:
            t.add_row(r["axis"], str(r["n"]), str(r["B"]), f"{r['us_per_step']:.1f}",
                      f"{r['us_per_step_min']:.1f}",
                      f"{r['us_per_step_min'] * 1e3 / (5 * r['n'] * r['B']):.2f}")
        ts.append(t)
    if res.get("targets"):
        t = Table(title="issue 13's speed targets (ratios of medians from this run)")
        for c in ("what", "measured", "target", "met"):
            t.add_column(c, justify="left" if c == "what" else "right")
        for r in res["targets"]:
            t.add_row(r["what"], f"{r['value']:.2f}", r["target"], "yes" if r["met"] else "no")
        ts.append(t)
    return ts


@app.command()
def bench(
    only: list[str] = typer.Option(None, "--only", help=f"sections to run: {', '.join(SECTIONS)}; comma-separated "
                                                        "or repeated (default all)"),
    quick: bool = typer.Option(False, help="fewer repeats and shorter runs"),
    brian2: str = typer.Option(None, help=f"Brian2 modes ({', '.join(BRIAN2_MODES)}), comma-separated; '' for "
                                          "none (default: numpy,cpp_standalone if .venv-brian2 exists, else none); "
                                          "a requested mode that cannot run makes the exit status 1"),
    setup_peers: bool = typer.Option(False, "--setup-peers", help="create .venv-brian2 (pip-installs Brian2 "
                                                                  "into it) if it is missing; nothing is "
                                                                  "installed without this flag"),
    out: Path = typer.Option(Path("out/bench"), help="folder for bench.json and scaling.png"),
) -> None:
    """Speed benchmarks: network vs Nengo and Brian2, closed loop, build, many robots, scaling."""
    from spikeosc.cli import RunFailed, UserError
    from spikeosc.experiments.io import OutputError, ensure_writable_dir, output_lock, write_json

    sections = [s.strip() for o in only for s in o.split(",") if s.strip()] if only else list(SECTIONS)
    bad = [s for s in sections if s not in SECTIONS]
    if bad or not sections:
        raise UserError(f"--only {(bad or [''])[0]!r}; expected one of {', '.join(SECTIONS)}")
    explicit = brian2 is not None
    if brian2 is None:
        brian2 = "numpy,cpp_standalone" if ((BRIAN2_VENV / "bin" / "python").exists() or setup_peers) else ""
    modes = [m.strip() for m in brian2.split(",") if m.strip()]
    unknown = [m for m in modes if m not in BRIAN2_MODES]
    if unknown:
        raise UserError(f"--brian2 {unknown[0]!r} is not a Brian2 mode; expected {', '.join(BRIAN2_MODES)} "
                        "(comma-separated) or '' for none")
    if modes and "network" not in sections:
        if explicit:
            raise UserError(f"--brian2 {brian2!r} runs in the network section, which --only leaves out")
        modes = []
    if modes and not (BRIAN2_VENV / "bin" / "python").exists() and not setup_peers:
        raise UserError(f"--brian2 {brian2!r} needs {BRIAN2_VENV.name} (missing); pass --setup-peers to create it "
                        "or --brian2 '' to leave Brian2 out")
    if any(s in sections for s in ("network", "build")):
        try:
            import nengo  # noqa: F401
        except ImportError:
            raise UserError("the network and build sections compare against Nengo, which is not installed "
                            "(pip install 'spikeosc[nengo]'); or --only loop,scaling") from None
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {str(out)!r} is a file; expected a folder for bench.json and scaling.png")
    try:
        out = ensure_writable_dir(out)
    except OutputError as exc:
        raise UserError(str(exc)) from None
    console = Console() if sys.stdout.isatty() else Console(width=200)
    log = lambda s: console.print(s, highlight=False)  # noqa: E731
    with output_lock(out):
        if modes and setup_peers and not (BRIAN2_VENV / "bin" / "python").exists():
            setup_brian2(log)
        res = speed.run_sections(sections, quick, log, modes, out)
        failures = res.get("peer_failures", [])
        for t in _tables(res):
            console.print(t)
        log(json.dumps(res["machine"]))
        write_json(out / "bench.json", res)
        log(f"wrote {out / 'bench.json'} in {res['wall_s']:.0f} s")
    if failures:
        raise RunFailed(f"requested peer(s) could not run: {'; '.join(failures)}")
