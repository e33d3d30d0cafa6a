"""`spikeosc reach`: the reaching experiment with a chosen controller."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from spikeosc.cli import UserError, app
from spikeosc.commands.common import load_robot, progress_bar, stderr, stdout
from spikeosc.control.osc import Gains
from spikeosc.control.trajectory import ReachConfig
from spikeosc.experiments.io import OutputError, ensure_writable_dir, to_json

CONTROLLERS = ("analytical", "neural")


def metrics_table(m: dict, title: str) -> Table:
    table = Table(title=title)
    table.add_column("metric")
    for axis in ("x", "y", "z"):
        table.add_column(axis, justify="right")
    table.add_row("RMSE (mm)", *[f"{v * 1e3:.2f}" for v in m["rmse_m"]])
    table.add_row("RMSE (% of span)", *[f"{v:.2f}" for v in m["rmse_pct"]])
    table.add_row("hold offset (mm)", *[f"{v * 1e3:.2f}" for v in m["hold_offset_m"]])
    table.add_row("force clip fraction", *[f"{v:.4f}" for v in m["force_clip_fraction_per_axis"]])
    if "input_saturation_fraction" in m:
        table.add_row("input saturation fraction", f"{m['input_saturation_fraction']:.4f}", "", "")
    if "torque_error" in m:
        table.add_row("torque error (joint 0/1/2)", *[f"{v:.3f}" for v in m["torque_error"]])
    table.caption = (
        f"{m['sim_time_s']:.0f} s of robot time in {m['wall_time_s']:.1f} s "
        f"({m['real_time_factor']:.1f}x real time); seed {m['seed']}"
    )
    return table


@app.command()
def reach(
    controller: str = typer.Option("analytical", help=f"one of: {', '.join(CONTROLLERS)}"),
    reaches: int = typer.Option(10, help="number of consecutive reaches (each 3 s reach + 3 s hold)"),
    seed: int = typer.Option(0, help="seed for the goals (and the network's randomness)"),
    out: Path = typer.Option(Path("out/reach"), help="directory for metrics.json, log.npz and figures"),
    robot: str = typer.Option(None, help="built-in robot (default neurobot)"),
    model: Path = typer.Option(None, help="an MJCF file instead of a built-in robot"),
    site: str = typer.Option(None, help="end-effector site name in the model"),
    ideal: bool = typer.Option(False, help="ideal plant: no friction, damping, motor non-linearity, quantization"),
    disable: str = typer.Option("", help="comma list of plant features to switch off: damping,friction,motor,limit,quantize"),
    controller_file: Path = typer.Option(None, help="compiled controller (spikeosc build); default: build one now"),
    neurons: int = typer.Option(256, help="neurons per pool when building on the fly"),
    neuron: str = typer.Option("qif", help="neuron model when building on the fly: qif or lif"),
    encoders: str = typer.Option("basis-pursuit", help="encoder selection when building: basis-pursuit or random"),
    tuning: str = typer.Option("measured", help="tuning when building: measured or analytic"),
    decode: str = typer.Option("probabilistic", help="decoder FPGA mode: probabilistic, quantized or exact"),
    dt: float = typer.Option(None, help="neural time step (s); default the runtime's"),
    filter_tau: float = typer.Option(None, help="host spike filter time constant (s)"),
    latency: float = typer.Option(None, help="USB buffer latency (s)"),
    backend: str = typer.Option("spikeosc", help="network runner for --controller neural: spikeosc or nengo"),
    json: bool = typer.Option(False, "--json", help="print the metrics JSON to stdout instead of the table"),
) -> None:
    """Reach to random goals in task space and measure tracking against the desired path."""
    from spikeosc.experiments.reach import analytical, plant_config, run_reach, write_reach_outputs

    if controller not in CONTROLLERS:
        raise UserError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")
    if reaches <= 0:
        raise UserError(f"--reaches must be a positive number of reaches, got {reaches}")
    try:
        out = ensure_writable_dir(out)
    except OutputError as exc:
        raise UserError(str(exc)) from None
    rm = load_robot(robot, model, site)
    try:
        pcfg = plant_config(ideal, tuple(d for d in disable.split(",") if d))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    reach_cfg = ReachConfig(n_reaches=reaches)
    steps = int(round(reach_cfg.n_reaches * (reach_cfg.reach_time + reach_cfg.hold_time) / pcfg.control_period))
    if controller == "analytical":
        with progress_bar(f"reaching ({controller})", steps) as update:
            result = run_reach(rm, analytical(rm), controller, seed, reach=reach_cfg, gains=Gains(), plant=pcfg,
                               on_progress=update)
        written = write_reach_outputs(result, out, f"{rm.name}: {controller} controller, seed {seed}")
    else:
        from spikeosc.experiments.neural import NeuralOptions, run_neural_reach

        opts = NeuralOptions(neurons=neurons, neuron=neuron, encoders=encoders, tuning=tuning, decode=decode,
                             dt=dt, filter_tau=filter_tau, latency=latency, backend=backend)
        try:
            with progress_bar("reaching (neural)", steps) as update:
                result, written = run_neural_reach(rm, opts, seed, reach_cfg, pcfg, out, controller_file,
                                                   on_progress=update, log=stderr.print)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    doc = {"metrics": result.metrics, "params": result.params, "outputs": written}
    if json:
        stdout.print_json(to_json(doc)) if stdout.is_terminal else print(to_json(doc))
    else:
        stdout.print(metrics_table(result.metrics, f"reach: {rm.name}, {controller} controller"))
        stderr.print(f"wrote {out}/metrics.json, log.npz, trajectory.png/svg, paths3d.png/svg")
