"""`spikeosc draw`: draw a shape with a pen on a surface that is being shaken (paper IV.A)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from spikeosc.cli import UserError, app
from spikeosc.commands.common import (MAX_DURATION_S, check_build_memory, check_choice, check_count,
                                      check_seconds, check_seed, progress_bar, stderr, stdout)
from spikeosc.experiments.io import OutputError, ensure_writable_dir, output_lock, to_json

# Drawing speed bound (m/s). The task-space PD (kp 60 N/m on ~0.5 kg of arm: a natural frequency of
# ~11 rad/s) follows a shape of half-size S only while the target's angular rate speed/S stays
# well under that; at the largest shape (0.06 m) ~5 rad/s is 0.3 m/s. Faster targets are not
# drawn, they are chased, and the stability check (end-effector speed < 2 m/s) is no verdict on them.
MAX_DRAW_SPEED = 0.3
MAX_DRAW_NEURONS = 8192
DECODE_MODES = ("probabilistic", "quantized", "exact")

CONTROLLERS = ("neural", "analytical")


def draw_table(m: dict, title: str) -> Table:
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_row("in-plane RMSE (mm)", f"{m['inplane_rmse_m'] * 1e3:.2f}")
    table.add_row("in-plane max error (mm)", f"{m['inplane_max_error_m'] * 1e3:.2f}")
    table.add_row("time in contact (%)", f"{100 * m['contact_fraction']:.1f}")
    table.add_row("lift-offs (>= 10 ms)", str(m["lift_offs"]))
    table.add_row("pen height p95 / max (mm)", f"{m['pen_height_p95_m'] * 1e3:.2f} / {m['pen_height_max_m'] * 1e3:.2f}")
    table.add_row("normal force mean / std / max (N)",
                  f"{m['normal_force_mean_n']:.2f} / {m['normal_force_std_n']:.2f} / {m['normal_force_max_n']:.2f}")
    table.add_row("peak end-effector speed (m/s)", f"{m['peak_ee_speed_m_s']:.3f}")
    table.add_row("surface peak displacement (cm)", f"{m['surface_peak_displacement_m'] * 100:.1f}")
    table.add_row("stable", "yes" if m["stable"] else "NO: " + ", ".join(k for k, v in m["stability_checks"].items() if not v))
    table.caption = (f"{m['shape']} under {m['perturbation']}; {m['sim_time_s']:.0f} s of robot time in "
                     f"{m['wall_time_s']:.1f} s; seed {m['seed']}")
    return table


@app.command()
def draw(
    shape: str = typer.Option("circle", help="circle, square, star, figure-eight, or a .json/.csv polyline file"),
    perturb: str = typer.Option("random:0.05", help="surface motion: none, step:A[:AXES[:PERIOD]], sine:A:F[:AXES], "
                                                    "random:A[:FC[:AXES]] (A in m, at most 0.05; F, FC in Hz)"),
    controller: str = typer.Option("neural", help=f"one of: {', '.join(CONTROLLERS)}"),
    seed: int = typer.Option(0, help="seed for the perturbation and the network's randomness"),
    out: Path = typer.Option(Path("out/draw"), help="directory for metrics.json, log.npz, drawing.png, scene.xml"),
    video: bool = typer.Option(False, "--video", help="also render drawing.mp4 offscreen (MUJOCO_GL egl or osmesa)"),
    duration: float = typer.Option(12.0, help="robot time (s), including 1.5 s for the pen to land"),
    speed: float = typer.Option(0.05, help="drawing speed along the shape (m/s)"),
    size: float = typer.Option(0.04, help="half the shape's larger extent (m), at most 0.06"),
    neurons: int = typer.Option(256, help="neurons per pool when building the network"),
    controller_file: Path = typer.Option(None, help="compiled controller (spikeosc build); default: build one now"),
    decode: str = typer.Option("probabilistic", help="decoder FPGA mode: probabilistic, quantized or exact"),
    sensor_fault_rate: float = typer.Option(0.0, "--sensor-fault-rate", help="probability that each joint "
                                            "reading of a control step is lost (NaN), 0 to 1"),
    json: bool = typer.Option(False, "--json", help="print the metrics JSON to stdout instead of the table"),
    adapt: bool = typer.Option(False, "--adapt", help="add the adaptive spiking pool (PES from the PD's command; "
                               "docs/adaptation.md); its learned decoders go into OUT/controller.npz"),
    adapt_rate: float = typer.Option(None, "--adapt-rate", help="the adaptive pool's learning rate kappa (1/s)"),
    adapt_neurons: int = typer.Option(None, "--adapt-neurons", help="neurons of a new adaptive pool"),
    adapt_velocity: bool = typer.Option(False, "--adapt-velocity", help="qdot among a new adaptive pool's inputs"),
    adapt_freeze: bool = typer.Option(False, "--adapt-freeze", help="run the adaptive pool without learning"),
) -> None:
    """Draw a shape on a surface that a shaker moves around, and measure tracking and contact."""
    from dataclasses import replace

    from spikeosc.control.drawing import DrawingError, make_shape, parse_perturbation
    from spikeosc.experiments.draw import DrawConfig
    from spikeosc.sim.plant import PlantConfig

    if controller not in CONTROLLERS:
        raise UserError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")
    check_seed(seed)
    check_count(neurons, "--neurons", 1, MAX_DRAW_NEURONS, why="neurons per pool; the build's memory grows as N^2")
    check_choice(decode, "--decode", DECODE_MODES)
    check_seconds(duration, "--duration", hi=MAX_DURATION_S,
                  why="the whole run is logged every 1 ms in memory")
    if not (speed > 0 and speed <= MAX_DRAW_SPEED):
        raise UserError(f"--speed {speed!r} must be in (0, {MAX_DRAW_SPEED:g}] m/s (the task-space gains follow a "
                        f"shape only while speed / size stays well under their ~11 rad/s bandwidth)")
    if not 0.0 <= sensor_fault_rate <= 1.0:
        raise UserError(f"--sensor-fault-rate {sensor_fault_rate} is not a probability (0 to 1)")
    if not (size > 0):
        raise UserError(f"--size {size!r} must be a positive number of metres (at most 0.06)")
    if (adapt_rate is not None or adapt_neurons is not None or adapt_freeze or adapt_velocity) and not adapt:
        raise UserError("--adapt-rate, --adapt-neurons, --adapt-velocity and --adapt-freeze need --adapt")
    if adapt and controller != "neural":
        raise UserError("--adapt needs --controller neural (the adaptive pool joins the spiking network)")
    from spikeosc.commands.robot_options import adaptive_config

    acfg = adaptive_config(adapt_rate, adapt_neurons, adapt_freeze, seed, adapt_velocity) if adapt else None
    if controller == "neural" and controller_file is None:
        check_build_memory(neurons)
    cfg = replace(DrawConfig(), shape=shape, perturb=perturb, duration=duration, speed=speed, size=size)
    try:
        make_shape(shape, size, speed)
        parse_perturbation(perturb)
        cfg.validate()
    except (DrawingError, ValueError) as exc:
        raise UserError(str(exc)) from None
    if controller == "neural" and controller_file is not None:  # a bad file costs nothing yet
        from spikeosc.experiments.draw import DRAW_ROBOT
        from spikeosc.experiments.neural import controller_file_for
        from spikeosc.nef.compiled import CompiledFileError
        from spikeosc.robots.model import RobotModel

        try:
            controller_file_for(controller_file, RobotModel.builtin(DRAW_ROBOT))
        except CompiledFileError as exc:
            raise UserError(str(exc)) from None
    try:
        out = ensure_writable_dir(out)
    except OutputError as exc:
        raise UserError(str(exc)) from None
    with output_lock(out):
        pcfg = PlantConfig(sensor_fault_rate=float(sensor_fault_rate), fault_seed=int(seed))
        _draw(cfg, controller, seed, out, video, duration, neurons, controller_file, decode, json, pcfg, acfg)


def _draw(cfg, controller, seed, out, video, duration, neurons, controller_file, decode, json, pcfg, adapt=None):
    from spikeosc.experiments.draw import draw_experiment, render_video
    from spikeosc.experiments.neural import DRAW_NOISE_T_AVG, NeuralOptions
    from spikeosc.nef.compiled import CompiledFileError

    steps = int(round(duration / pcfg.control_period))
    with progress_bar(f"drawing ({controller})", steps, lazy=True) as update:  # after the network's build
        try:
            opts = NeuralOptions(neurons=neurons, decode=decode, noise_t_avg=DRAW_NOISE_T_AVG)
            result, written = draw_experiment(cfg, controller, seed, out, pcfg, opts=opts,
                                              controller_file=controller_file, video=video, on_progress=update,
                                              log=stderr.print, adapt=adapt)
        except (ValueError, OSError, CompiledFileError) as exc:
            raise UserError(str(exc)) from None
    if video:
        with progress_bar("rendering drawing.mp4", 1):
            path, message = render_video(out)
        stderr.print(("" if path else "warning: ") + message)
        if path:
            written["video"] = [str(path)]
    doc = {"metrics": result.metrics, "params": result.params, "outputs": written}
    if json:
        print(to_json(doc))
    else:
        stdout.print(draw_table(result.metrics, f"draw: neurobot, {controller} controller"))
        stderr.print(f"wrote {out}/metrics.json, log.npz, drawing.png/svg, scene.xml"
                     + (", drawing.mp4" if "video" in written else ""))
    if "stop_reason" in result.log:
        from spikeosc.cli import RunFailed

        raise RunFailed(f"the run was stopped at t = {float(result.log['stopped_at_s']):.3f} s: "
                        f"{result.log['stop_reason']} (outputs up to then are in {out})")
