"""Pieces shared by subcommands: robot selection, progress bars, option checks."""

from __future__ import annotations

import math
import os
import sys
from contextlib import contextmanager
from typing import Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from spikeosc.cli import UserError

# Piped output gets a wide console so tables keep one row per line.
stdout = Console(width=None if sys.stdout.isatty() else 160)
stderr = Console(stderr=True)


@contextmanager
def progress_bar(description: str, total: int, enabled: bool = True, lazy: bool = False) -> Iterator:
    """A Rich progress bar on stderr; yields update(done, total). lazy=True starts the bar at the
    first update: work before it (a factorization that may fail) leaves stderr untouched, so its
    error stays the one line the user sees."""
    if not enabled:
        yield lambda done, total: None
        return
    prog = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeRemainingColumn(), console=stderr, transient=True)
    task = None

    def update(done, total_):
        nonlocal task
        if task is None:
            prog.start()
            task = prog.add_task(description, total=total_)
        prog.update(task, completed=done, total=total_)

    try:
        if not lazy:
            update(0, total)
        yield update
    finally:
        if task is not None:
            prog.stop()


# ------------------------------------------------------------------ option checks (before any work)
# Each raises UserError with one line naming the option, the value and what was expected.

# Reaches per run: each is 6 s of robot time (3 s reach + 3 s hold) logged at every 1 ms control
# step (positions, targets, forces, torques: ~25 floats), so 1000 reaches are 6000 s of robot
# time, ~1.2 GB of log in memory and (at ~10x real time) about 10 minutes of wall time per run.
MAX_REACHES = 1000
# Robot time of one drawing run, s: the whole log is kept in memory as for reaching (see above).
MAX_DURATION_S = 600.0


def check_seed(seed: int | None, name: str = "--seed") -> None:
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise UserError(f"{name} {seed!r} must be an integer >= 0 (seeds of numpy.random.default_rng)")


def check_seeds(seeds, name: str = "--seeds") -> None:
    for s in seeds:
        check_seed(s, name)


def check_count(value: int, name: str, lo: int = 1, hi: int | None = None, why: str = "") -> None:
    """An integer option within [lo, hi]; `why` says where the upper bound comes from."""
    if value < lo or (hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"between {lo} and {hi}"
        raise UserError(f"{name} {value} must be {rng}" + (f" ({why})" if why else ""))


def check_reaches(reaches: int, name: str = "--reaches") -> None:
    check_count(reaches, name, 1, MAX_REACHES,
                why=f"each reach is 6 s of robot time logged every 1 ms; {MAX_REACHES} reaches are "
                    f"{6 * MAX_REACHES} s, ~1.2 GB of log and ~10 min per run")


def check_seconds(value: float | None, name: str, allow_zero: bool = False, hi: float | None = None,
                  why: str = "") -> None:
    """A finite duration in seconds, > 0 (or >= 0), at most hi; None means the default."""
    if value is None:
        return
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise UserError(f"{name} {value!r} must be a finite {'non-negative' if allow_zero else 'positive'} "
                        "number of seconds")
    if hi is not None and value > hi:
        raise UserError(f"{name} {value!r} must be at most {hi:g} s" + (f" ({why})" if why else ""))


def check_choice(value: str, name: str, allowed) -> None:
    if value not in allowed:
        raise UserError(f"{name} {value!r} is not one of {', '.join(allowed)}")


NEURON_MODELS = ("qif", "lif")
ENCODER_CHOICES = ("basis-pursuit", "random")
TUNING_CHOICES = ("measured", "analytic")


def check_neural_options(opts, control_period: float = 1e-3) -> None:
    """Everything the runtime would reject about `opts` (NeuralOptions), checked before any build.

    The same checks as NeuralController.__init__ (decode mode, dt, filter, latency, USB period,
    input mode) on the values the run would use, so a bad option costs no build.
    """
    from spikeosc.runtime import controller as rc
    from spikeosc.signal import decoding, filters, transport

    check_choice(opts.neuron, "--neuron", NEURON_MODELS)
    check_choice(opts.encoders, "--encoders", ENCODER_CHOICES)
    check_choice(opts.tuning, "--tuning", TUNING_CHOICES)
    check_choice(opts.decode, "--decode", decoding.DECODE_MODES)
    check_choice(opts.backend, "--backend", ("spikeosc", "nengo"))
    from spikeosc.nef.neurons import MODELS

    check_choice(opts.precision, "--precision", MODELS[opts.neuron].PRECISIONS)
    if opts.backend == "nengo" and opts.precision != "exact":
        raise UserError("--precision applies to the spikeosc runtime, not --backend nengo")
    for flag, v in (("--dt", opts.dt), ("--filter-tau", opts.filter_tau), ("--latency", opts.latency),
                    ("--usb-period", opts.usb_period)):
        check_seconds(v, flag, allow_zero=flag in ("--latency", "--filter-tau"))
    if opts.backend == "nengo" and opts.filter_tau == 0:
        raise UserError("--filter-tau 0 is not available with --backend nengo (its output synapse needs tau > 0)")
    dt = opts.dt if opts.dt is not None else rc.DEFAULT_DT
    try:
        transport.steps_of(control_period, dt, "control_period")
        t = transport.Transport(dt=dt, usb_period=opts.usb_period if opts.usb_period is not None
                                else transport.DEFAULT_USB_PERIOD,
                                latency=opts.latency if opts.latency is not None else transport.DEFAULT_LATENCY)
        t.latency_steps, t.usb_steps
        filters.filter_coefficient(dt, opts.filter_tau if opts.filter_tau is not None else rc.DEFAULT_FILTER_TAU)
    except ValueError as exc:
        raise UserError(f"--dt {dt!r}: {exc}") from None
    if dt > control_period:
        raise UserError(f"--dt {dt!r} must be at most the control period {control_period!r} s")


def build_memory_bytes(neurons: int, n_mesh: int = 10, dim: int = 3, candidates: int = 4,
                       encoders: str = "basis-pursuit") -> int:
    """Peak memory of compiling one pool, bytes: the rates of the mesh (P x N, and P x candidates*N
    when basis pursuit screens candidates) and ~3 Gram matrices (N x N) in the ridge solves."""
    P = int(n_mesh) ** int(dim)
    M = candidates * neurons if encoders == "basis-pursuit" else neurons
    return 8 * (P * M + 2 * P * neurons + 3 * neurons * neurons)


def available_memory_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_build_memory(neurons: int, n_mesh: int = 10, dim: int = 3, encoders: str = "basis-pursuit",
                       name: str = "--neurons") -> None:
    """UserError when compiling pools of `neurons` would not fit in the memory available now."""
    need = build_memory_bytes(neurons, n_mesh, dim, encoders=encoders)
    have = available_memory_bytes()
    if have is not None and need > 0.8 * have:
        raise UserError(f"{name} {neurons} (mesh {n_mesh}^{dim}) needs ~{need / 2**30:.1f} GiB to build, "
                        f"more than the {have / 2**30:.1f} GiB available; use fewer neurons or a coarser mesh")
