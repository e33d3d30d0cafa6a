"""`spikeosc drive`: run a controller on a robot link in real time (a real Franka, franky-sim on
loopback, or the MuJoCo plant), with the watchdog, and write metrics.json and log.npz."""

from __future__ import annotations

import signal
from pathlib import Path

import typer
from rich.table import Table

from spikeosc.cli import UserError, app
from spikeosc.commands.common import stderr, stdout
from spikeosc.experiments.io import OutputError, ensure_writable_dir, to_json


def _stopped(message: str, code: int) -> typer.Exit:
    """A run that ended non-zero: its one line on stderr, and the exit code for `cli.main`."""
    typer.echo(message, err=True)
    return typer.Exit(code)


def _floats(text: str | None, what: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"{what} {text!r} is not a comma list of numbers") from None


def timing_table(m: dict, title: str) -> Table:
    t = Table(title=title)
    for col in ("metric", "p50", "p99", "max"):
        t.add_column(col, justify="left" if col == "metric" else "right")
    for key, label in (("cycle_period_ms", "cycle period (ms)"), ("compute_ms", "compute per cycle (ms)")):
        s = m[key]
        t.add_row(label, *("-" if s[k] is None else f"{s[k]:.3f}" for k in ("p50", "p99", "max")))
    n = max(m["cycles"] - 1, 1)
    t.add_row(f"deadline misses (> {m['deadline_ms']:g} ms)", f"{m['deadline_misses']} ({100 * m['deadline_misses'] / n:.2f} %)", "", "")
    t.add_row("rate-limited cycles", str(m["rate_limited_cycles"]), "", "")
    if m["rmse_m"] is not None:
        t.add_row("RMSE x/y/z (mm)", *(f"{v * 1e3:.1f}" for v in m["rmse_m"]))
        worst = max((max(r) for r in m["per_reach_rmse_m"] if r is not None), default=None)
        if worst is not None:
            t.add_row("worst per-reach axis RMSE (mm)", f"{worst * 1e3:.1f}", "", "")
    t.caption = f"{m['cycles']} cycles; stopped_by: {m['stopped_by']}"
    return t


@app.command()
def drive(
    link: str = typer.Option("plant", help="franka (a real robot), franka-sim (franky-sim on loopback), plant or paced"),
    host: str = typer.Option(None, help="robot address for --link franka"),
    controller: str = typer.Option("analytical", help="analytical or neural"),
    controller_file: Path = typer.Option(None, help="compiled controller for --controller neural (spikeosc build); "
                                         "default: build one over the robot's profile and cache it in --out"),
    neuron: str = typer.Option("lif", help="neural build without --controller-file: neuron model, lif or qif"),
    neurons: int = typer.Option(64, help="neural build without --controller-file: neurons per pool"),
    tuning: str = typer.Option("measured", help="neural build without --controller-file: measured or analytic tuning"),
    task: str = typer.Option("reach", help="reach (straight-line reaches, each with a hold) or hold (stay put)"),
    reaches: int = typer.Option(3, help="number of reaches (hold: as long as this many reaches)"),
    seed: int = typer.Option(0, help="seed for the goals (and the network's randomness)"),
    out: Path = typer.Option(Path("out/drive"), help="directory for metrics.json and log.npz"),
    robot: str = typer.Option(None, help="plant links: neurobot (default) or fr3; franka links drive the FR3"),
    reach_time: float = typer.Option(3.0, help="seconds per reach"),
    hold_time: float = typer.Option(3.0, help="seconds of hold after each reach"),
    velocity_ff: bool = typer.Option(True, "--velocity-ff/--paper-law", help="damp xdot - xdot_des (default: no "
                                     "lag behind a moving target; FR3 worst reach 3.8 mm) or, with --paper-law, "
                                     "xdot alone as the paper's reaches do (19.2 mm: the PD trails the path by kv/kp)"),
    stale_ms: float = typer.Option(20.0, help="watchdog: stop when no new state arrives for this long (ms)"),
    deadline_ms: float = typer.Option(2.0, help="a cycle period above this (ms) counts as a deadline miss"),
    workspace: str = typer.Option(None, help="watchdog box xmin,xmax,ymin,ymax,zmin,zmax (m); default the task's box + 10 cm"),
    realtime: str = typer.Option("ignore", help="libfranka real-time check: ignore, or enforce (needs an RT kernel)"),
    inject_fault: str = typer.Option(None, hidden=True, help="test hook: nan@N, latency:MS@N[:EVERY], pause:MS@N, kill@N"),
    json: bool = typer.Option(False, "--json", help="print the metrics JSON to stdout instead of the table"),
) -> None:
    """Drive a robot in real time: host PD + controller over a robot link, with a watchdog.

    Every stop (stale state, NaN, joint limit, workspace, torque rate, lost connection, Ctrl-C)
    finishes the motion through the robot's protocol, is recorded as `stopped_by` in
    metrics.json, and exits non-zero (130 for Ctrl-C) with a one-line reason."""
    from spikeosc.links.base import LinkError
    from spikeosc.experiments.drive import DriveOptions, SessionError, run_session

    opts = DriveOptions(link=link, host=host, controller=controller, controller_file=controller_file, task=task,
                        reaches=reaches, seed=seed, robot=robot, reach_time=reach_time, hold_time=hold_time,
                        stale_ms=stale_ms, deadline_ms=deadline_ms, realtime_config=realtime,
                        workspace=_floats(workspace, "--workspace"), inject_fault=inject_fault,
                        velocity_ff=velocity_ff, neuron=neuron, neurons=neurons, tuning=tuning)
    try:
        opts.validate()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if link.startswith("franka"):
        from spikeosc.links.franka import import_pylibfranka

        try:
            import_pylibfranka()
        except LinkError as exc:
            raise UserError(str(exc)) from None
    try:
        out = ensure_writable_dir(out)
    except OutputError as exc:
        raise UserError(str(exc)) from None

    def on_term(signum, frame):  # SIGTERM stops like Ctrl-C: through the loop's clean stop
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        doc = run_session(opts, out, say=lambda s: stderr.print(s))
    except SessionError as exc:
        raise UserError(str(exc)) from None
    except LinkError as exc:
        raise _stopped(f"error: {exc}", 1) from None
    except KeyboardInterrupt:
        raise _stopped("stopped: interrupted before motion started", 130) from None
    finally:
        signal.signal(signal.SIGTERM, old)
    m = doc["metrics"]
    if json:
        text = to_json(doc)
        stdout.print_json(text) if stdout.is_terminal else print(text)
    else:
        stdout.print(timing_table(m, f"drive: {doc['params']['robot']} over {link}, {controller} controller"))
        stderr.print(f"wrote {out}/metrics.json, log.npz")
    if m["stopped_by"] is not None:
        raise _stopped(f"stopped: {m['stopped_by']}: {m['stop_reason']}", doc["exit_code"])
