"""Neural-controller pieces of the experiments: the one "controller for these options" (load a
file, or build, with a cache keyed by the full build settings and the model fingerprint), the
runtime's construction from experiment options, and the spike raster of the paper's Fig. 1B.

`controller_for(robot, opts, seed, ...)` is how every experiment and command gets a compiled
network, in order:
  1. a file named by the caller (`file=`): loaded and validated, refused when it was compiled
     for another robot model (its fingerprint);
  2. else, with `cache_dir=`, the file there named by the hash of `build_settings(...)` (every
     setting that changes the compiled arrays, and the model's fingerprint): reused when it
     exists, refused when what it records disagrees with these options;
  3. else built by `compile_for` (factorize over the robot profile's domain, compile the pools)
     and saved to the cache file, or to `save_to=`, unless the caller saves it itself
     (`save=False`: a worker process hands the build back to the process that writes files).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from spikeosc.robots.model import RobotModel


@dataclass(frozen=True)
class NeuralOptions:
    """How the spiking controller is built and run (defaults: the paper's system)."""

    neurons: int = 256
    neuron: str = "qif"
    encoders: str = "basis-pursuit"
    tuning: str = "measured"
    decode: str = "probabilistic"
    dt: float | None = None  # None: the runtime's default
    filter_tau: float | None = None
    latency: float | None = None
    usb_period: float | None = None
    input_mode: str = "deterministic"
    # the runtime neuron step's arithmetic (NeuralController's precision, docs/precision.md); a
    # run setting, not a build one: not in build_settings, the cache key
    precision: str = "exact"
    backend: str = "spikeosc"  # or "nengo": the same compiled network stepped by nengo.Simulator
    # Averaging time (s) of spike noise when the build validates the decoder ridge (None: the
    # build's default, spikeosc.nef.compile.DEFAULT_NOISE_T_AVG; 0: static error only). A contact
    # task wants less (DRAW_NOISE_T_AVG).
    noise_t_avg: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def runtime_kwargs(self) -> dict:
        kw = {"decode": self.decode, "input_mode": self.input_mode, "precision": self.precision}
        for k in ("dt", "filter_tau", "latency", "usb_period"):
            v = getattr(self, k)
            if v is not None:
                kw[k] = v
        return kw


# Averaging time (s) of spike noise for the drawing network's decoder ridge. Pen contact responds
# to torque noise within tens of milliseconds, not over the ~0.3 s that reaching averages:
# decoders validated for 30 ms of spike noise (ridge 0.1 instead of 0.03 at 256/pool) kept the
# pen down 98.5-99.7 % of the time under random:0.05 (seeds 0, 1) against 86-87 % with the
# reaching build. `spikeosc draw` and the report's drawing stage build with it.
DRAW_NOISE_T_AVG = 0.03


@dataclass(frozen=True)
class BuildExtras:
    """Build settings beyond NeuralOptions that only `spikeosc build` exposes (defaults: every
    experiment's): mesh points per input, a fixed ridge (None: validated), neuron parameters."""

    n_mesh: int = 10
    reg: float | None = None
    neuron_config: dict | None = None
    law: str = "jt"  # control.osc.LAWS: J^T f, or J^T Lambda(q) f (issue 17)
    task: str = "position"  # control.osc.TASKS: position, or pose (6-D f: force and moment)

    def compile_kwargs(self) -> dict:
        """compile_controller's keyword arguments (the law and task go to the factorization)."""
        kw: dict = {"n_mesh": self.n_mesh}
        if self.reg is not None:
            kw["reg"] = self.reg
        if self.neuron_config is not None:
            kw["neuron_config"] = dict(self.neuron_config)
        return kw


def _build_noise_t_avg(opts: NeuralOptions) -> dict:
    """compile_controller's noise_t_avg argument for `opts` (absent: its default; 0: None)."""
    return {} if opts.noise_t_avg is None else {"noise_t_avg": opts.noise_t_avg or None}


def build_settings(robot: RobotModel, opts: NeuralOptions, seed: int, profile=None, gravity: bool = True,
                   pattern: str | None = None, extras: BuildExtras = BuildExtras()) -> dict:
    """Every setting that changes a compiled controller's arrays (what compile_for uses), with the
    robot model's fingerprint and the package version; its hash names the cached file."""
    import spikeosc
    from spikeosc.robots.fingerprint import fingerprint
    from spikeosc.robots.profile import robot_profile

    profile = profile or robot_profile(robot)
    return {"spikeosc": spikeosc.__version__, "model": fingerprint(robot), "neurons": int(opts.neurons),
            "neuron": opts.neuron, "encoders": opts.encoders, "tuning": opts.tuning,
            "input_mode": opts.input_mode, "noise_t_avg": opts.noise_t_avg, "seed": int(seed),
            "domain_lo": [float(v) for v in profile.domain_lo], "domain_hi": [float(v) for v in profile.domain_hi],
            "force_range": float(profile.gains.force_limit), "max_dim": int(profile.max_dim),
            "gravity": bool(gravity), "pattern": pattern or profile.layering, "extras": asdict(extras)}


def cached_controller_path(cache_dir: str | Path, robot: RobotModel, opts: NeuralOptions, seed: int,
                           profile=None, gravity: bool = True, pattern: str | None = None,
                           extras: BuildExtras = BuildExtras()) -> Path:
    """Where controller_for caches (and looks for) the controller of these settings in cache_dir:
    <neurons>-seed<seed>-<hash of build_settings>.npz."""
    from spikeosc.experiments.io import settings_hash

    h = settings_hash(build_settings(robot, opts, seed, profile, gravity, pattern, extras), 8)
    return Path(cache_dir) / f"{int(opts.neurons)}-seed{int(seed)}-{h}.npz"


def compile_for(robot: RobotModel, opts: NeuralOptions, seed: int, profile=None, progress=None,
                gravity: bool = True, pattern: str | None = None, extras: BuildExtras = BuildExtras()):
    """Factorize the robot's control law over its profile's domain (joint box around the
    nominal posture, force limit, maximum pool dimension) and compile it into spiking pools.
    gravity=False compiles J^T f alone (for a robot that compensates gravity, e.g. a Franka).
    Raises spikeosc.factor.FactorizationError for a law that cannot be factorized, ValueError for
    one with no pools.

    extras.law "inertia" compiles J^T Lambda(q) S^-1 f (S = control.osc.nominal_task_mass at the
    profile's home) and extras.task "pose" the 6-D J^T with f3..f5 within the profile's moment
    limit (spikeosc.factor.layered); the file's settings record law, task, scale and moment range."""
    from spikeosc.factor import factor_robot
    from spikeosc.nef import compile_controller
    from spikeosc.robots.fingerprint import fingerprint
    from spikeosc.robots.profile import robot_profile

    profile = profile or robot_profile(robot)
    pattern = pattern or profile.layering
    law_kw = law_args(robot, profile, extras.law, extras.task)
    if extras.law != "jt" or extras.task != "position":
        pattern = "force-last"  # the only layering of the inertia law and the pose task
    t0 = time.perf_counter()
    fact = factor_robot(robot, max_dim=profile.max_dim, force_range=profile.gains.force_limit,
                        n_mesh=extras.n_mesh, domain=(np.array(profile.domain_lo), np.array(profile.domain_hi)),
                        gravity=gravity, pattern=pattern, **law_kw)
    t_factor = time.perf_counter() - t0
    if not fact.pools:
        raise ValueError(f"the control law of {robot.name!r} has no pools to compile")
    compiled = compile_controller(
        fact, neurons=opts.neurons, neuron=opts.neuron, encoders=opts.encoders, tuning=opts.tuning, seed=seed,
        input_mode=opts.input_mode, progress=progress, **_build_noise_t_avg(opts), **extras.compile_kwargs(),
    )
    compiled.model = fingerprint(robot)
    compiled.settings.update({"domain_lo": list(profile.domain_lo), "domain_hi": list(profile.domain_hi),
                              "force_range": profile.gains.force_limit, "gravity": bool(gravity),
                              "pattern": pattern, "layers": fact.n_layers, "max_dim": profile.max_dim,
                              "factor_time_s": t_factor, **law_settings(law_kw)})
    compiled.build_time_s += t_factor
    return compiled


@dataclass
class ControllerSource:
    """What controller_for returns: the network, the file it came from or was saved to (None:
    built and not saved), whether it was built now, and how long that took (s)."""

    compiled: object
    path: Path | None
    built: bool
    build_s: float = 0.0


# What a cached file must record as this run's options (the hash in its name says the rest).
_CACHE_CHECKED = ("neuron", "encoders", "tuning")


def controller_for(robot: RobotModel, opts: NeuralOptions, seed: int, *, file: str | Path | None = None,
                   cache_dir: str | Path | None = None, save_to: str | Path | None = None, save: bool = True,
                   profile=None, gravity: bool = True, pattern: str | None = None,
                   extras: BuildExtras = BuildExtras(), progress=None) -> ControllerSource:
    """The compiled controller for these options: a given file, the cached build, or a new build
    (see the module docstring). Raises CompiledFileError for a file that is invalid or for another
    model, ValueError for a cached file that records other options."""
    from spikeosc.nef.validate import validate_controller

    if file is not None:
        compiled = controller_file_for(file, robot)
        check_compiled_law(compiled, extras.law, extras.task)
        return ControllerSource(compiled, Path(file), built=False)
    target = None if save_to is None else Path(save_to)
    if cache_dir is not None:
        target = cached_controller_path(cache_dir, robot, opts, seed, profile, gravity, pattern, extras)
        if target.is_file():
            compiled = controller_file_for(target, robot)
            want = {k: getattr(opts, k) for k in _CACHE_CHECKED}
            have = {k: compiled.settings.get(k) for k in _CACHE_CHECKED}
            if have != want:
                raise ValueError(f"{target} was built with {have}, not {want}; remove it")
            return ControllerSource(compiled, target, built=False)
    t0 = time.perf_counter()
    compiled = compile_for(robot, opts, seed, profile=profile, progress=progress, gravity=gravity,
                           pattern=pattern, extras=extras)
    build_s = time.perf_counter() - t0
    if target is not None and save:
        validate_controller(compiled, str(target))  # never write what the loader would reject
        target.parent.mkdir(parents=True, exist_ok=True)
        compiled.save(target)
    return ControllerSource(compiled, target, built=True, build_s=build_s)


def controller_file_for(path: str | Path, robot: RobotModel):
    """The compiled controller in `path`, validated and checked to be compiled for `robot` (its
    model fingerprint); raises CompiledFileError naming what is wrong. Commands call it before any
    work, so that a bad --controller-file costs nothing."""
    from spikeosc.robots.fingerprint import fingerprint

    compiled = load_compiled(path)
    compiled.check_model(fingerprint(robot))
    return compiled


def law_args(robot: RobotModel, profile, law: str, task: str) -> dict:
    """factor_robot's law, task, moment_range and scale for the profile: S (the inertia law's
    scale) = control.osc.nominal_task_mass at the profile's home, the moment range = the
    orientation PD's moment clip. ValueError for an unknown law or task, or a pose task on an
    arm without orientation gains (fewer than 6 joints)."""
    from spikeosc.control.osc import check_law, nominal_task_mass

    check_law(law, task, robot.n)
    if task == "pose" and profile.orientation is None:
        raise ValueError("the pose task needs the profile's orientation gains (arms with >= 6 joints)")
    scale = nominal_task_mass(robot, np.array(profile.home), task) if law == "inertia" else None
    return {"law": law, "task": task, "scale": scale,
            "moment_range": profile.orientation.moment_limit if task == "pose" else None}


def law_settings(law_kw: dict) -> dict:
    """law_args as a compiled file's settings keys (JSON values)."""
    scale = law_kw["scale"]
    return {**law_kw, "scale": None if scale is None else [float(v) for v in scale]}


def check_compiled_law(compiled, law: str, task: str) -> None:
    """ValueError unless the compiled file computes `law` for `task` (files without the keys are
    the J^T position law)."""
    got = (compiled.settings.get("law", "jt"), compiled.settings.get("task", "position"))
    if got != (law, task):
        raise ValueError(f"the controller file computes the {got[0]} law for the {got[1]} task, "
                         f"not the {law} law for the {task} task (build it with --law {law} --task {task})")


def load_compiled(path: str | Path):
    """A compiled controller file, validated (spikeosc.nef.validate.load_validated)."""
    from spikeosc.nef.validate import load_validated

    return load_validated(path)


BACKENDS = ("spikeosc", "nengo")


def make_runtime(compiled, opts: NeuralOptions, seed: int, record: bool = False, batch: int = 1,
                 control_period: float = 1e-3):
    """The network runner: our batched runtime, or Nengo stepping the same compiled network.

    The Nengo backend decodes with float weights and has no USB model (its signal path is the
    runtime's decode="exact", latency = one dt), so --decode/--latency do not apply to it.
    """
    if opts.backend == "nengo" and getattr(compiled, "signals", ()):
        raise ValueError("the nengo backend runs one-layer networks; this controller has "
                         f"{len(compiled.signals)} intermediate signals (use --backend spikeosc)")
    if opts.backend == "nengo":
        from spikeosc.interop.nengo import NengoController
        from spikeosc.runtime.controller import DEFAULT_FILTER_TAU

        if batch != 1:
            raise ValueError("the nengo backend runs one robot per simulator (batch 1)")
        dt = opts.dt or compiled.neuron_model(0).NENGO_DT  # the step Nengo runs this model well at
        return NengoController(compiled, dt=dt, control_period=control_period,
                               filter_tau=opts.filter_tau or DEFAULT_FILTER_TAU, seed=seed, record=record)
    if opts.backend != "spikeosc":
        raise ValueError(f"unknown backend {opts.backend!r}; expected one of {', '.join(BACKENDS)}")
    from spikeosc.runtime import NeuralController

    return NeuralController(compiled, batch=batch, seed=seed, record=record, control_period=control_period,
                            **opts.runtime_kwargs())


def raster_figure(times, neurons, ctrl, log, window: tuple[float, float], out: Path) -> list[Path]:
    """Fig. 1B: spikes of every pool during one reach, the torques underneath."""
    import matplotlib.pyplot as plt

    from spikeosc.experiments.figures import _save

    n_tau = log["tau"].shape[2]
    fig, axs = plt.subplots(1 + n_tau, 1, figsize=(10, 4.5 + 1.3 * n_tau), sharex=True,
                            gridspec_kw={"height_ratios": [3] + [1] * n_tau})
    ax_r = axs[0]
    offs = ctrl.pool_offsets
    for p in range(len(offs) - 1):
        sel = (neurons >= offs[p]) & (neurons < offs[p + 1])
        ax_r.plot(times[sel], neurons[sel], ",", color=f"C{p}", alpha=0.6, rasterized=True)
        ax_r.text(window[1], 0.5 * (offs[p] + offs[p + 1]), f" pool {p}", va="center", fontsize=8, color=f"C{p}")
    ax_r.set_ylim(0, offs[-1])
    ax_r.set_ylabel("neuron")
    ax_r.set_title(f"Fig. 1B: spikes of {len(offs) - 1} pools x {ctrl.pool_sizes[0]} neurons during one reach")
    t = log["t"]
    sel = (t >= window[0]) & (t < window[1])
    for j, ax in enumerate(axs[1:]):
        ax.plot(t[sel], log["tau"][sel, 0, j], color=f"C{j}", lw=0.7, label="neural")
        if "tau_ref" in log:
            ax.plot(t[sel], log["tau_ref"][sel, 0, j], color="k", lw=0.9, label="analytical, same state")
        ax.set_ylabel(f"tau{j} (N m)")
        ax.grid(alpha=0.3)
    axs[1].legend(fontsize=7, ncol=2, loc="upper right")
    axs[-1].set_xlabel("time (s)")
    axs[-1].set_xlim(*window)
    fig.tight_layout()
    return _save(fig, out, "raster")


def run_neural_reach(robot, opts: NeuralOptions, seed: int, reach_cfg, plant_cfg, out: Path,
                     controller_file: Path | None = None, on_progress=None, log=print, profile=None,
                     host=(), adapt=None, law: str = "jt", task: str = "position"):
    """The reaching task driven by the spiking controller, with torque error and Fig. 1B.

    Builds the controller for `law` and `task` (and saves it as DIR/controller.npz) unless a
    file is given (which must compute the same law and task). The analytical controller of the
    same law is evaluated on the same measured states at every step as the reference for the
    torque error.

    With `adapt` (a `spikeosc.runtime.adaptive.AdaptiveConfig`) the adaptive pool joins the
    host terms: the file's adaptive section (learned decoders) if it has one, else a new pool.
    The controller with what the pool learned is then saved as DIR/controller.npz (a given
    file elsewhere is left as it was), and metrics["adaptive"] holds the pool's readouts.
    """
    from spikeosc.control.osc import AnalyticalController
    from spikeosc.engine import SpikeRaster
    from spikeosc.experiments.reach import run_reach, write_reach_outputs
    from spikeosc.robots.profile import robot_profile

    out = Path(out)
    profile = profile or robot_profile(robot)
    src = controller_for(robot, opts, seed, file=controller_file, save_to=out / "controller.npz", profile=profile,
                         extras=BuildExtras(law=law, task=task))
    compiled, source = src.compiled, str(src.path)
    if src.built:
        log(f"built the controller ({opts.neurons} {opts.neuron} neurons per pool) in {src.build_s:.1f} s")
    ctrl = make_runtime(compiled, opts, seed, record=True, control_period=plant_cfg.control_period)
    term = None
    if adapt is not None:
        from spikeosc.runtime.adaptive import make_adaptive_term

        term = make_adaptive_term(robot, profile, adapt, compiled=compiled,
                                  control_period=plant_cfg.control_period)
        host = (*host, term)
    seg = reach_cfg.reach_time + reach_cfg.hold_time
    r = 1 if reach_cfg.n_reaches > 1 else 0
    k0 = int(round(r * seg / plant_cfg.control_period))
    k1 = int(round((r * seg + reach_cfg.reach_time) / plant_cfg.control_period))
    rec = SpikeRaster(ctrl, k0, k1)
    result = run_reach(
        robot, ctrl, "neural", seed, reach=reach_cfg, plant=plant_cfg, profile=profile, task=task,
        reference=AnalyticalController(robot, law=law, task=task, home=np.array(profile.home)),
        on_progress=on_progress, recorders=[rec], host=host,
        extra_params={"neural": opts.to_dict(), "controller_file": source,
                      "runtime": {"dt": ctrl.dt, "control_period": ctrl.control_period,
                                  "filter_tau": ctrl.filter_tau, "latency": ctrl.latency,
                                  "usb_period": ctrl.usb_period, "decode": ctrl.decode_mode},
                      "compiled_settings": getattr(compiled, "settings", {})},
    )
    written = write_reach_outputs(result, out, f"{robot.name}: neural controller ({ctrl.n_neurons} neurons), seed {seed}")
    times, neurons = rec.arrays()
    window = (k0 * plant_cfg.control_period, k1 * plant_cfg.control_period)
    written["figures"] += [str(p) for p in raster_figure(times, neurons, ctrl, result.log, window, out)]
    if term is not None:
        from dataclasses import replace

        result.metrics["adaptive"] = term.stats()
        replace(compiled, adaptive=term.section()).save(out / "controller.npz")
        written["controller"] = [str(out / "controller.npz")]
    elif controller_file is None:
        written["controller"] = [source]
    return result, written
