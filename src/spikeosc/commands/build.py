"""`spikeosc build` (compile a controller into a file) and `spikeosc inspect` (summarize one)."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from spikeosc.cli import UserError, app
from spikeosc.commands.common import progress_bar
from spikeosc.commands.robot_options import load_robot, profile_for

NEURONS = ("qif", "lif")
ENCODERS = ("basis-pursuit", "random")
TUNINGS = ("measured", "analytic")
INPUT_MODES = ("deterministic", "poisson")


def _console() -> Console:
    c = Console()
    return c if c.is_terminal else Console(width=200)


def summary_table(ctrl) -> Table:
    layers = f", {ctrl.settings['layers']} layers" if ctrl.settings.get("layers", 1) > 1 else ""
    t = Table(title=f"{ctrl.robot}: {len(ctrl.pools)} pools{layers}, {ctrl.n_neurons} {ctrl.pools[0].neuron if ctrl.pools else ''} neurons "
                    f"({ctrl.settings.get('encoders')}, {ctrl.settings.get('tuning')} tuning, seed {ctrl.seed})")
    t.add_column("pool", justify="right")
    t.add_column("domain")
    t.add_column("neurons", justify="right")
    t.add_column("silent", justify="right")
    t.add_column("reg", justify="right")
    for o in ctrl.outputs:
        t.add_column(f"{o} err %", justify="right")
    for i, p in enumerate(ctrl.pools):
        errs = {o: f"{e:.2f}" for o, e in zip(p.outputs, p.decode_error)}
        t.add_row(str(i), "{" + ", ".join(p.domain) + "}", str(p.n_neurons), str(int(p.silent().sum())),
                  f"{p.info.get('reg', float('nan')):.0e}", *[errs.get(o, "-") for o in ctrl.outputs])
    return t


@app.command()
def build(
    robot: str = typer.Option(None, help="built-in robot: neurobot (default), fr3, ur5e"),
    model: Path = typer.Option(None, help="an MJCF (or URDF) file instead of a built-in robot"),
    site: str = typer.Option(None, help="end-effector site name in the model"),
    body: str = typer.Option(None, help="end-effector body, where the model has no site (with --offset)"),
    offset: str = typer.Option(None, help="end-effector point X,Y,Z (m) in --body's frame"),
    home: str = typer.Option(None, help="nominal posture q0,q1,... (rad), the domain's centre; default the profile's"),
    neurons: int = typer.Option(None, help="neurons per pool (default the profile's: 256 for Neurobot, "
                                "128 for layered arms)"),
    neuron: str = typer.Option("qif", help="neuron model: qif (Neurogrid) or lif"),
    tau_ref: float = typer.Option(None, "--tau-ref", help="LIF refractory period (s), default 0.002; "
                                  "0 exports exactly to NIR (`spikeosc export --to nir`)"),
    encoders: str = typer.Option("basis-pursuit", help="encoder choice: basis-pursuit or random"),
    tuning: str = typer.Option("measured", help="response matrix: measured (spiking) or analytic"),
    seed: int = typer.Option(0, help="seed of every random draw"),
    out: Path = typer.Option(Path("controller.npz"), help="compiled controller file to write"),
    n_mesh: int = typer.Option(10, "--n-mesh", help="mesh points per input"),
    reg: float = typer.Option(None, help="ridge as a fraction of the max rate (default: validated)"),
    noise_t_avg: float = typer.Option(0.3, help="averaging time (s) of the spike noise weighed against static "
                                      "error when validating reg; 0 = static error only"),
    input_mode: str = typer.Option("deterministic", "--input-mode", help="encoder FPGA spikes: deterministic or poisson"),
    max_dim: int = typer.Option(None, "--max-dim", help="largest pool dimension (default the profile's, 3); "
                                "wider terms are computed by layers of pools"),
    joint_range: float = typer.Option(None, "--joint-range", help="each q ranges over home +-DEG degrees "
                                      "(default the profile's domain, 30)"),
    force_range: float = typer.Option(None, "--force-range", help="each f ranges over +-N newtons "
                                      "(default the profile's force limit: 5.5 for Neurobot)"),
    layering: str = typer.Option(None, help="for laws wider than --max-dim: force-last (the force only in "
                                 "the last layer) or rne (rotated into the link frames); default the profile's"),
    gravity: bool = typer.Option(True, "--gravity/--no-gravity", help="--no-gravity: compile J^T f alone, for a "
                                 "robot that compensates gravity itself (a Franka; `spikeosc drive` then sends "
                                 "the network's torque as it is)"),
    law: str = typer.Option("jt", help="torque law: jt (J^T f) or inertia (J^T Lambda(q) f, the task-space "
                            "inertia decoupling the task; layered)"),
    task: str = typer.Option("position", help="task: position (f of 3) or pose (position and orientation, "
                             "f of 6; arms with >= 6 joints; layered)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar or table"),
) -> None:
    """Compile the robot's task-space controller into spiking neuron pools, written to one file."""
    from spikeosc.factor import FactorizationError

    for name, value, allowed in (("--neuron", neuron, NEURONS), ("--encoders", encoders, ENCODERS),
                                 ("--tuning", tuning, TUNINGS), ("--input-mode", input_mode, INPUT_MODES)):
        if value not in allowed:
            raise UserError(f"{name} {value!r} is not one of {', '.join(allowed)}")
    if neurons is not None and neurons < 1:
        raise UserError(f"--neurons must be at least 1, got {neurons}")
    if tau_ref is not None and (neuron != "lif" or not (tau_ref >= 0 and math.isfinite(tau_ref))):
        raise UserError(f"--tau-ref {tau_ref!r} needs --neuron lif and a finite non-negative number of seconds")
    if n_mesh < 2:
        raise UserError(f"--n-mesh must be at least 2, got {n_mesh}")
    from spikeosc.commands.common import check_build_memory

    if neurons is not None:
        check_build_memory(neurons, n_mesh, max_dim or 3, encoders)
    if reg is not None and not (reg >= 0 and math.isfinite(reg)):
        raise UserError(f"--reg must be a non-negative number, got {reg}")
    if not (noise_t_avg >= 0 and math.isfinite(noise_t_avg)):
        raise UserError(f"--noise-t-avg must be a non-negative number of seconds, got {noise_t_avg}")
    if seed < 0:
        raise UserError(f"--seed must be non-negative, got {seed}")
    if out.exists() and out.is_dir():
        raise UserError(f"--out {str(out)!r} is a directory; expected a file path")
    if joint_range is not None and not joint_range > 0:
        raise UserError(f"--joint-range must be a positive number of degrees, got {joint_range}")
    if force_range is not None and not force_range > 0:
        raise UserError(f"--force-range must be a positive number of newtons, got {force_range}")
    from spikeosc.factor.layered import PATTERNS

    if layering is not None and layering not in PATTERNS:
        raise UserError(f"--layering {layering!r} is not one of {', '.join(PATTERNS)}")
    rm = load_robot(robot, model, site, body, offset)
    prof = profile_for(rm, home=home, domain_deg=joint_range, force_limit=force_range, max_dim=max_dim)
    layering = layering or prof.layering
    max_dim = prof.max_dim
    if neurons is None:
        neurons = prof.neurons
        check_build_memory(neurons, n_mesh, max_dim, encoders)
    from spikeosc.experiments.neural import BuildExtras, NeuralOptions, controller_for, law_args

    try:
        law_args(rm, prof, law, task)  # an unknown law or task, or a pose task on a short arm
    except ValueError as exc:
        raise UserError(str(exc)) from None

    opts = NeuralOptions(neurons=neurons, neuron=neuron, encoders=encoders, tuning=tuning, input_mode=input_mode,
                         noise_t_avg=noise_t_avg)
    extras = BuildExtras(n_mesh=n_mesh, reg=reg, neuron_config=None if tau_ref is None else {"tau_ref": tau_ref},
                         law=law, task=task)
    # lazy: the bar starts when the pools do, after a factorization whose error is one line
    with progress_bar("compiling pools", 1, enabled=not quiet, lazy=True) as update:
        try:  # validated before it is written: never a file the loader would reject
            src = controller_for(rm, opts, seed, save_to=out, profile=prof, progress=update, gravity=gravity,
                                 pattern=layering, extras=extras)
        except (FactorizationError, ValueError, OSError) as exc:
            raise UserError(str(exc)) from None
    ctrl, path = src.compiled, src.path
    if not quiet:
        _console().print(summary_table(ctrl))
    t_tune = sum(p.info.get("time_tuning_s", 0.0) for p in ctrl.pools)
    typer.echo(f"wrote {path} ({ctrl.n_neurons} neurons, build {ctrl.build_time_s:.2f} s, "
               f"tuning {t_tune:.2f} s)")


@app.command()
def inspect(
    file: Path = typer.Argument(..., help="compiled controller (.npz) from `spikeosc build`"),
    pool: int = typer.Option(None, help="pool for the Fig. 3 panels (default: the (q0, q2, f0) pool)"),
    out: Path = typer.Option(None, help="folder to write the Fig. 3 PNG into"),
    output: str = typer.Option(None, help="which of the pool's outputs to plot (default its first)"),
) -> None:
    """Summarize a compiled controller; with --out, draw the paper's Fig. 3 for one pool."""
    from spikeosc.nef.compiled import CompiledController, CompiledFileError

    try:
        ctrl = CompiledController.load(file)
    except CompiledFileError as exc:
        raise UserError(str(exc)) from None
    _console().print(summary_table(ctrl))
    typer.echo(f"version {ctrl.version}, seed {ctrl.seed}, build {ctrl.build_time_s:.2f} s, "
               f"settings {ctrl.settings}")
    if pool is not None and not 0 <= pool < len(ctrl.pools):
        raise UserError(f"--pool {pool} is out of range; the controller has pools 0..{len(ctrl.pools) - 1}")
    if out is None:
        return
    if pool is None:
        pool = next((i for i, p in enumerate(ctrl.pools) if set(p.domain) == {"q0", "q2", "f0"}), 0)
    p = ctrl.pools[pool]
    j = 0
    if output is not None:
        if output not in p.outputs:
            raise UserError(f"--output {output!r} is not an output of pool {pool}; it has {', '.join(p.outputs)}")
        j = p.outputs.index(output)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {str(out)!r} is a file; expected a folder")
    from spikeosc.nef.figures import fig3

    path = fig3(p, out / f"fig3_pool{pool}_{p.outputs[j]}.png", output=j, settings=ctrl.settings)
    typer.echo(f"wrote {path}")
