"""`spikeosc reach`: the reaching experiment with a chosen controller."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from spikeosc.cli import RunFailed, UserError, app
from spikeosc.commands.common import progress_bar, stderr, stdout
from spikeosc.commands.robot_options import load_robot, profile_for
from spikeosc.experiments.io import OutputError, ensure_writable_dir, output_lock, to_json

CONTROLLERS = ("analytical", "neural")
DECODES = ("probabilistic", "quantized", "exact")


def metrics_table(m: dict, title: str) -> Table:
    table = Table(title=title)
    table.add_column("metric")
    for axis in ("x", "y", "z"):
        table.add_column(axis, justify="right")
    table.add_row("RMSE (mm)", *[f"{v * 1e3:.2f}" for v in m["rmse_m"]])
    table.add_row("RMSE (% of span)", *[f"{v:.2f}" for v in m["rmse_pct"]])
    table.add_row("hold offset (mm)", *[f"{v * 1e3:.2f}" for v in m["hold_offset_m"]])
    table.add_row("path deviation, max over reaches (mm)", f"{np.max(m['path_deviation_max_m']) * 1e3:.2f}", "", "")
    if "orientation_rmse_rad" in m:
        table.add_row("orientation RMSE (rad)", f"{m['orientation_rmse_rad']:.4f}", "", "")
    table.add_row("force clip fraction", *[f"{v:.4f}" for v in m["force_clip_fraction_per_axis"]])
    if "input_saturation_fraction" in m:
        table.add_row("input saturation fraction", f"{m['input_saturation_fraction']:.4f}", "", "")
    if "torque_error" in m:
        te = m["torque_error"]
        table.add_row(f"torque error (joints 0-{len(te) - 1})", " ".join(f"{v:.3f}" for v in te), "", "")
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
    robot: str = typer.Option(None, help="built-in robot: neurobot (default), fr3, ur5e"),
    model: Path = typer.Option(None, help="an MJCF (or URDF) file instead of a built-in robot"),
    site: str = typer.Option(None, help="end-effector site name in the model"),
    body: str = typer.Option(None, help="end-effector body, where the model has no site (with --offset)"),
    offset: str = typer.Option(None, help="end-effector point X,Y,Z (m) in --body's frame"),
    home: str = typer.Option(None, help="nominal posture q0,q1,... (rad): start, domain centre, posture task; "
                             "default the profile's (keyframe 'home')"),
    domain_deg: float = typer.Option(None, "--domain-deg", help="neural domain: home +- DEG in each joint "
                                     "(default the profile's, 30)"),
    kp: float = typer.Option(None, help="task stiffness (N/m); default from the task inertia at home"),
    kv: float = typer.Option(None, help="task damping (N s/m); default keeps the profile's damping ratio"),
    force_limit: float = typer.Option(None, "--force-limit", help="task force clip = neural force domain (N)"),
    control_period: float = typer.Option(None, "--control-period", help="control period (s), default 0.001"),
    max_dim: int = typer.Option(None, "--max-dim", help="largest pool dimension when building (default 3)"),
    ideal: bool = typer.Option(False, help="ideal plant: no friction, damping, motor non-linearity, quantization"),
    sensor_fault_rate: float = typer.Option(0.0, "--sensor-fault-rate", help="probability that each joint "
                                            "reading of a control step is lost (NaN), 0 to 1"),
    disable: str = typer.Option("", help="comma list of plant features to switch off: damping,friction,motor,limit,quantize"),
    payload: float = typer.Option(None, help="unmodelled point mass (kg) at the end effector, in the plant only"),
    model_error: float = typer.Option(None, "--model-error", help="the plant's link masses and inertias "
                                      "PCT percent off the model's (20: 20 percent heavier), in the plant only"),
    adapt: bool = typer.Option(False, "--adapt", help="add the adaptive spiking pool (PES from the PD's "
                               "command; --controller neural); its learned decoders are saved in "
                               "OUT/controller.npz, and a --controller-file with learned decoders starts from them"),
    adapt_rate: float = typer.Option(None, "--adapt-rate", help="the adaptive pool's learning rate kappa (1/s), default 15"),
    adapt_neurons: int = typer.Option(None, "--adapt-neurons", help="neurons of a new adaptive pool, default 1000"),
    adapt_velocity: bool = typer.Option(False, "--adapt-velocity", help="qdot among a new adaptive pool's inputs "
                                        "(default q alone; see AdaptiveConfig.velocity)"),
    adapt_freeze: bool = typer.Option(False, "--adapt-freeze", help="run the adaptive pool without learning "
                                      "(the decoders stay as the --controller-file has them)"),
    controller_file: Path = typer.Option(None, help="compiled controller (spikeosc build); default: build one now"),
    neurons: int = typer.Option(None, help="neurons per pool when building on the fly (default the "
                                "profile's: 256 for Neurobot, 128 for layered arms)"),
    neuron: str = typer.Option("qif", help="neuron model when building on the fly: qif or lif"),
    encoders: str = typer.Option("basis-pursuit", help="encoder selection when building: basis-pursuit or random"),
    tuning: str = typer.Option("measured", help="tuning when building: measured or analytic"),
    decode: str = typer.Option(None, help="decoder mode: probabilistic, quantized or exact (default the "
                               "profile's: probabilistic for Neurobot, quantized for layered arms)"),
    dt: float = typer.Option(None, help="neural time step (s); default the runtime's"),
    precision: str = typer.Option("exact", help="neuron step arithmetic: exact (bitwise the NEF kernels) "
                                  "or fast (LIF: vectorized, polynomial exp/log; QIF: polynomial "
                                  "crossing times; docs/precision.md)"),
    filter_tau: float = typer.Option(None, help="host spike filter time constant (s)"),
    latency: float = typer.Option(None, help="USB buffer latency (s)"),
    backend: str = typer.Option("spikeosc", help="network runner for --controller neural: spikeosc or nengo"),
    law: str = typer.Option("jt", help="torque law: jt (Gamma = J^T f*) or inertia (J^T Lambda(q) f*, "
                            "Lambda = (J M^-1 J^T)^-1: decoupled, straight task dynamics)"),
    task: str = typer.Option("position", help="task: position, or pose (also hold the start orientation; "
                             "f* of 6, arms with >= 6 joints)"),
    tracking: str = typer.Option(None, help="host terms added to f*, a comma list: velocity-ff (damp the "
                                 "velocity error; no ramp lag), integral (with anti-windup; takes out friction "
                                 "offsets); default none (the paper's f*), see control.osc.Tracking"),
    json: bool = typer.Option(False, "--json", help="print the metrics JSON to stdout instead of the table"),
) -> None:
    """Reach to random goals in task space and measure tracking against the desired path."""
    from spikeosc.commands.common import check_neural_options, check_reaches, check_seed
    from spikeosc.commands.robot_options import adaptive_config, with_model_error
    from spikeosc.experiments.reach import plant_config

    if controller not in CONTROLLERS:
        raise UserError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")
    check_seed(seed)
    check_reaches(reaches)
    if decode is not None and decode not in DECODES:
        raise UserError(f"--decode {decode!r} is not one of {', '.join(DECODES)}")
    rm = load_robot(robot, model, site, body, offset)
    from spikeosc.control.osc import check_law

    try:
        check_law(law, task, rm.n)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    prof = profile_for(rm, home=home, domain_deg=domain_deg, kp=kp, kv=kv, force_limit=force_limit,
                       max_dim=max_dim, control_period=control_period)
    if tracking is not None:
        from spikeosc.control.osc import Tracking

        try:
            prof = replace(prof, tracking=Tracking.parse(tracking))
        except ValueError as exc:
            raise UserError(f"--tracking: {exc}") from None
    if controller_file is not None:  # before any work: a file for another robot is refused
        from spikeosc.experiments.neural import check_compiled_law, controller_file_for
        from spikeosc.nef.compiled import CompiledFileError

        try:
            comp = controller_file_for(controller_file, rm)
            check_compiled_law(comp, law, task)
        except (CompiledFileError, ValueError) as exc:
            raise UserError(str(exc)) from None
    try:
        out = ensure_writable_dir(out)
    except OutputError as exc:
        raise UserError(str(exc)) from None
    if not 0.0 <= sensor_fault_rate <= 1.0:
        raise UserError(f"--sensor-fault-rate {sensor_fault_rate} is not a probability (0 to 1)")
    try:
        pcfg = plant_config(ideal, tuple(d for d in disable.split(",") if d), base=prof.plant)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    pcfg = replace(pcfg, sensor_fault_rate=float(sensor_fault_rate), fault_seed=int(seed))
    pcfg = with_model_error(pcfg, payload, model_error)
    if (adapt_rate is not None or adapt_neurons is not None or adapt_freeze or adapt_velocity) and not adapt:
        raise UserError("--adapt-rate, --adapt-neurons, --adapt-velocity and --adapt-freeze need --adapt")
    if adapt and controller != "neural":
        raise UserError("--adapt needs --controller neural (the adaptive pool joins the spiking network)")
    acfg = adaptive_config(adapt_rate, adapt_neurons, adapt_freeze, seed, adapt_velocity) if adapt else None
    if controller == "neural":
        from spikeosc.experiments.neural import NeuralOptions

        opts = NeuralOptions(neurons=prof.neurons if neurons is None else neurons, neuron=neuron, encoders=encoders, tuning=tuning,
                             decode=decode or prof.decode, dt=dt, filter_tau=filter_tau, precision=precision,
                             latency=latency, backend=backend)
        check_neural_options(opts, pcfg.control_period)
    reach_cfg = prof.reach_config(reaches)
    with output_lock(out):
        _run(controller, rm, prof, pcfg, reach_cfg, seed, out, controller_file,
             opts if controller == "neural" else None, json, acfg, law, task)


# Everything a reach run may write into --out; what this run did not write is an earlier run's.
OUTPUT_NAMES = ("metrics.json", "log.npz", "trajectory.png", "trajectory.svg", "paths3d.png",
                "paths3d.svg", "raster.png", "raster.svg", "controller.npz")


def _remove_stale(out: Path, written: dict, keep: Path | None) -> None:
    mine = {Path(p).name for paths in written.values() for p in paths}
    for name in OUTPUT_NAMES:
        path = out / name
        if name in mine or not path.is_file():
            continue
        if keep is not None and path.resolve() == Path(keep).resolve():
            continue  # the controller file this run was given
        path.unlink()


def _run(controller, rm, prof, pcfg, reach_cfg, seed, out, controller_file, opts, json, adapt=None,
         law="jt", task="position") -> None:
    from spikeosc.control.osc import AnalyticalController
    from spikeosc.experiments.reach import run_reach, write_reach_outputs

    steps = int(round(reach_cfg.n_reaches * (reach_cfg.reach_time + reach_cfg.hold_time) / pcfg.control_period))
    if controller == "analytical":
        with progress_bar(f"reaching ({controller})", steps) as update:
            ctrl = AnalyticalController(rm, law=law, task=task, home=np.array(prof.home))
            result = run_reach(rm, ctrl, controller, seed, reach=reach_cfg, plant=pcfg,
                               profile=prof, on_progress=update, task=task,
                               extra_params={"profile": prof.to_dict(), "law": law, "task": task})
        written = write_reach_outputs(result, out, f"{rm.name}: {controller} controller, seed {seed}")
    else:
        from spikeosc.experiments.neural import run_neural_reach
        from spikeosc.nef.compiled import CompiledFileError

        try:
            with progress_bar("reaching (neural)", steps) as update:
                result, written = run_neural_reach(rm, opts, seed, reach_cfg, pcfg, out, controller_file,
                                                   on_progress=update, log=stderr.print, profile=prof,
                                                   adapt=adapt, law=law, task=task)
        except (ValueError, CompiledFileError) as exc:
            raise UserError(str(exc)) from None
    _remove_stale(out, written, controller_file)
    doc = {"metrics": result.metrics, "params": result.params, "outputs": written}
    if json:
        stdout.print_json(to_json(doc)) if stdout.is_terminal else print(to_json(doc))
    else:
        stdout.print(metrics_table(result.metrics, f"reach: {rm.name}, {controller} controller"))
        if "adaptive" in result.metrics:
            a = result.metrics["adaptive"]
            stderr.print(f"adaptive pool: {a['neurons']} {a['neuron']} neurons, trained {a['trained_s']:.0f} s, "
                         f"largest torque {max(a['max_abs_torque_nm']):.3f} N m; learned decoders in {out}/controller.npz")
        stderr.print(f"wrote {out}/metrics.json, log.npz, trajectory.png/svg, paths3d.png/svg")
    if result.metrics.get("diverged"):
        raise RunFailed(f"the run was stopped at t = {result.metrics['diverged_at_s']:.3f} s: "
                        f"{result.metrics['diverged_reason']} (outputs up to then are in {out})")
