"""`spikeosc sweep`: the neuron-count sweep of the paper's Fig. 4."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from spikeosc.cli import RunFailed, UserError, app
from spikeosc.commands.common import (ENCODER_CHOICES, MAX_REACHES, NEURON_MODELS, TUNING_CHOICES,
                                      check_build_memory, check_count, check_neural_options, check_reaches,
                                      check_seeds, progress_bar, stderr, stdout)
from spikeosc.commands.robot_options import load_robot
from spikeosc.experiments.io import OutputError, ensure_writable_dir, output_lock, to_json

# Neurons per pool the sweep accepts: beyond this the build's Gram matrices (N x N per pool)
# and mesh rates dominate memory and minutes; check_build_memory refines it for this machine.
MAX_NEURONS = 8192


def _parse_ints(text: str, what: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UserError(f"{what} must be a comma-separated list of integers, got {text!r}") from None
    if not vals:
        raise UserError(f"{what} is empty")
    return vals


def _fmt(stat: dict, i: int, scale: float = 1.0, digits: int = 2) -> str:
    return (f"{stat['median'][i] * scale:.{digits}f} "
            f"[{stat['ci_low'][i] * scale:.{digits}f}, {stat['ci_high'][i] * scale:.{digits}f}]")


def sweep_table(summary: dict) -> Table:
    table = Table(title="sweep: per-reach RMSE (% of span) and torque error, median [95% CI]")
    table.add_column("controller")
    for a in "xyz":
        table.add_column(f"RMSE {a} (%)", justify="right")
    table.add_column("RMSE ratio x/y/z", justify="right")
    for j in range(3):
        table.add_column(f"torque err {j}", justify="right")
    for r in summary["rows"]:
        name = "analytical" if r["controller"] == "analytical" else f"neural {r['neurons_per_pool']}"
        ratio = "/".join(f"{v:.2f}" for v in r["rmse_ratio_to_analytical"]) if "rmse_ratio_to_analytical" in r else ""
        te = [_fmt(r["torque_error"], j, digits=3) for j in range(3)] if "torque_error" in r else ["", "", ""]
        table.add_row(name, *[_fmt(r["rmse_pct"], i) for i in range(3)], ratio, *te)
    return table


@app.command()
def sweep(
    neurons: str = typer.Option("64,128,256", help=f"comma list of neurons per pool (1..{MAX_NEURONS})"),
    reaches: int = typer.Option(10, help=f"reaches per run (1..{MAX_REACHES})"),
    seeds: str = typer.Option("0", help="comma list of seeds >= 0 (one run per seed and controller)"),
    out: Path = typer.Option(Path("out/sweep"), help="output directory (re-running with the same settings resumes)"),
    robot: str = typer.Option(None, help="built-in robot (default neurobot)"),
    model: Path = typer.Option(None, help="an MJCF file instead of a built-in robot"),
    neuron: str = typer.Option("qif", help=f"neuron model: {' or '.join(NEURON_MODELS)}"),
    encoders: str = typer.Option("basis-pursuit", help=f"encoder selection: {' or '.join(ENCODER_CHOICES)}"),
    tuning: str = typer.Option("measured", help=f"tuning: {' or '.join(TUNING_CHOICES)}"),
    decode: str = typer.Option("probabilistic", help="decoder FPGA mode: probabilistic, quantized or exact"),
    filter_tau: float = typer.Option(None, help="host spike filter time constant (s); default the runtime's"),
    dt: float = typer.Option(None, help="neural time step (s); default the runtime's"),
    json: bool = typer.Option(False, "--json", help="print sweep.json to stdout instead of the table"),
    workers: int = typer.Option(None, help="local worker processes for the runs (default: the number of "
                                           "cores; 1 = one after another in this process)"),
    adapt: bool = typer.Option(False, "--adapt", help="the adaptive spiking pool beside every neural run, "
                               "learning online from its first step (docs/adaptation.md)"),
    adapt_rate: float = typer.Option(None, "--adapt-rate", help="the adaptive pool's learning rate kappa (1/s)"),
    adapt_neurons: int = typer.Option(None, "--adapt-neurons", help="the adaptive pool's neurons"),
    adapt_velocity: bool = typer.Option(False, "--adapt-velocity", help="qdot among the adaptive pool's inputs"),
    scheduler: str = typer.Option(None, help="a Dask scheduler (tcp://HOST:PORT) to run the runs on instead "
                                             "of local workers; needs spikeosc\\[dask] (docs/distributed.md)"),
) -> None:
    """Analytical vs neural controllers over neuron counts on the same goals (Fig. 4A-C)."""
    from spikeosc.experiments.neural import NeuralOptions
    from spikeosc.experiments.parallel import default_workers
    from spikeosc.experiments.sweep import SweepFailed, SweepPlan, run_sweep, sweep_figures

    ns = _parse_ints(neurons, "--neurons")
    for n in ns:
        check_count(n, "--neurons", 1, MAX_NEURONS, why="neurons per pool; the build's memory grows as N^2")
    if len(set(ns)) != len(ns):
        raise UserError(f"--neurons {neurons!r} lists a count twice")
    ss = _parse_ints(seeds, "--seeds")
    check_seeds(ss)
    if len(set(ss)) != len(ss):
        raise UserError(f"--seeds {seeds!r} lists a seed twice")
    check_reaches(reaches)
    if workers is None:
        workers = default_workers()
    check_count(workers, "--workers", 1, 1024, why="local worker processes")
    if scheduler is not None and ":" not in scheduler:  # --workers does not apply: the cluster has its own
        raise UserError(f"--scheduler {scheduler!r} is not a scheduler address; expected tcp://HOST:PORT")
    if (adapt_rate is not None or adapt_neurons is not None or adapt_velocity) and not adapt:
        raise UserError("--adapt-rate, --adapt-neurons and --adapt-velocity need --adapt")
    adapt_fields = None
    if adapt:
        from spikeosc.commands.robot_options import adaptive_config

        adapt_fields = adaptive_config(adapt_rate, adapt_neurons, False, 0, adapt_velocity).to_dict()
        del adapt_fields["seed"]  # each run's own
    opts = NeuralOptions(neuron=neuron, encoders=encoders, tuning=tuning, decode=decode, filter_tau=filter_tau,
                         dt=dt)
    check_neural_options(opts)
    check_build_memory(max(ns), encoders=encoders)
    rm = load_robot(robot, model, None, None, None)
    try:
        out = ensure_writable_dir(out)
    except OutputError as exc:
        raise UserError(str(exc)) from None
    plan = SweepPlan(ns, reaches, ss, adapt=adapt_fields)
    keys = plan.keys()
    with output_lock(out), progress_bar("sweep runs", len(keys)) as update_runs:
        done = [0]

        def on_run(key, skipped):
            done[0] += 1
            update_runs(done[0], len(keys))
            stderr.print(f"{'reused (same settings)' if skipped else 'finished'} {key}")

        def on_failed(key, reason):
            done[0] += 1
            update_runs(done[0], len(keys))
            stderr.print(f"[red]failed[/red] {escape(key)}: {escape(reason)}", highlight=False)

        failed = None
        try:
            summary = run_sweep(rm, plan, out, opts, on_run=on_run, log=stderr.print, workers=workers,
                                scheduler=scheduler, on_failed=on_failed)
        except SweepFailed as exc:
            summary, failed = exc.summary, exc
        except ValueError as exc:
            raise UserError(str(exc)) from None
        figs = sweep_figures(summary, out) if failed is None else []
    if failed is not None:
        if summary["rows"]:
            stdout.print(sweep_table(summary))
        raise RunFailed(f"{failed}; the finished runs are in {out}/runs, re-run the same command to retry the rest")
    if json:
        print(to_json(summary))
    else:
        stdout.print(sweep_table(summary))
        reused = summary.get("reused_runs", [])
        stderr.print(f"wrote {out}/sweep.json and {len(figs)} figure files"
                     + (f"; reused {len(reused)} of {len(keys)} runs made with the same settings" if reused else ""))
