"""Neural-controller pieces of the experiments: building or loading a compiled controller, the
runtime's construction from experiment options, and the spike raster of the paper's Fig. 1B."""

from __future__ import annotations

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
    backend: str = "spikeosc"  # or "nengo": the same compiled network stepped by nengo.Simulator
    # Averaging time (s) of spike noise when the build validates the decoder ridge (None: the
    # build's default, spikeosc.nef.compile.DEFAULT_NOISE_T_AVG). A contact task wants less.
    noise_t_avg: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def runtime_kwargs(self) -> dict:
        kw = {"decode": self.decode, "input_mode": self.input_mode}
        for k in ("dt", "filter_tau", "latency", "usb_period"):
            v = getattr(self, k)
            if v is not None:
                kw[k] = v
        return kw


def compile_for(robot: RobotModel, opts: NeuralOptions, seed: int, profile=None, progress=None,
                gravity: bool = True, pattern: str | None = None, law: str = "jt",
                task: str = "position"):
    """Factorize the robot's control law over its profile's domain (joint box around the
    nominal posture, force limit, maximum pool dimension) and compile it into spiking pools.
    gravity=False compiles J^T f alone (for a robot that compensates gravity, e.g. a Franka).

    law "inertia" compiles J^T Lambda(q) S^-1 f (S = control.osc.nominal_task_mass at the
    profile's home) and task "pose" the 6-D J^T with f3..f5 within the profile's moment limit
    (spikeosc.factor.layered); the file's settings record law, task, scale and moment range."""
    from spikeosc.factor import factor_robot
    from spikeosc.nef import compile_controller
    from spikeosc.robots.fingerprint import fingerprint
    from spikeosc.robots.profile import robot_profile

    profile = profile or robot_profile(robot)
    pattern = pattern or profile.layering
    law_kw = law_args(robot, profile, law, task)
    if law != "jt" or task != "position":
        pattern = "force-last"  # the only layering of the inertia law and the pose task
    fact = factor_robot(robot, max_dim=profile.max_dim, force_range=profile.gains.force_limit,
                        domain=(np.array(profile.domain_lo), np.array(profile.domain_hi)),
                        gravity=gravity, pattern=pattern, **law_kw)
    extra = {} if opts.noise_t_avg is None else {"noise_t_avg": opts.noise_t_avg}
    compiled = compile_controller(
        fact, neurons=opts.neurons, neuron=opts.neuron, encoders=opts.encoders, tuning=opts.tuning, seed=seed,
        progress=progress, **extra,
    )
    compiled.model = fingerprint(robot)
    compiled.settings.update({"domain_lo": list(profile.domain_lo), "domain_hi": list(profile.domain_hi),
                              "force_range": profile.gains.force_limit, "gravity": bool(gravity),
                              "pattern": pattern, "layers": fact.n_layers, **law_settings(law_kw)})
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
    from spikeosc.nef.compiled import CompiledController

    return CompiledController.load(path)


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


class SpikeRecorder:
    """Collects (time, neuron) of every spike in a window of control steps, robot 0."""

    def __init__(self, controller, k_start: int, k_stop: int):
        self.ctrl = controller
        self.k_start, self.k_stop = k_start, k_stop
        self.times: list[np.ndarray] = []
        self.neurons: list[np.ndarray] = []

    def __call__(self, k: int) -> None:
        if not (self.k_start <= k < self.k_stop):
            return
        raster = self.ctrl.last_spikes()[0]  # (n_sub, N)
        sub, idx = np.nonzero(raster)
        self.times.append((k + (sub + 1) / raster.shape[0]) * self.ctrl.control_period)
        self.neurons.append(idx)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.times:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        return np.concatenate(self.times), np.concatenate(self.neurons)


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
                     law: str = "jt", task: str = "position"):
    """The reaching task driven by the spiking controller, with torque error and Fig. 1B.

    Builds the controller for `law` and `task` (and saves it as DIR/controller.npz) unless a
    file is given (which must compute the same law and task). The analytical controller of the
    same law is evaluated on the same measured states at every step as the reference for the
    torque error.
    """
    import time

    from spikeosc.control.osc import AnalyticalController
    from spikeosc.experiments.reach import run_reach, write_reach_outputs
    from spikeosc.robots.fingerprint import fingerprint
    from spikeosc.robots.profile import robot_profile

    out = Path(out)
    profile = profile or robot_profile(robot)
    if controller_file is not None:
        compiled = load_compiled(controller_file)
        compiled.check_model(fingerprint(robot))
        check_compiled_law(compiled, law, task)
        source = str(controller_file)
    else:
        t0 = time.perf_counter()
        compiled = compile_for(robot, opts, seed, profile=profile, law=law, task=task)
        log(f"built the controller ({opts.neurons} {opts.neuron} neurons per pool) in {time.perf_counter() - t0:.1f} s")
        compiled.save(out / "controller.npz")
        source = str(out / "controller.npz")
    ctrl = make_runtime(compiled, opts, seed, record=True, control_period=plant_cfg.control_period)
    seg = reach_cfg.reach_time + reach_cfg.hold_time
    r = 1 if reach_cfg.n_reaches > 1 else 0
    k0 = int(round(r * seg / plant_cfg.control_period))
    k1 = int(round((r * seg + reach_cfg.reach_time) / plant_cfg.control_period))
    rec = SpikeRecorder(ctrl, k0, k1)
    result = run_reach(
        robot, ctrl, "neural", seed, reach=reach_cfg, plant=plant_cfg, profile=profile, task=task,
        reference=AnalyticalController(robot, law=law, task=task, home=np.array(profile.home)),
        on_progress=on_progress, on_step=rec,
        extra_params={"neural": opts.to_dict(), "controller_file": source,
                      "runtime": {"dt": ctrl.dt, "control_period": ctrl.control_period,
                                  "filter_tau": ctrl.filter_tau, "latency": ctrl.latency,
                                  "usb_period": ctrl.usb_period, "decode": ctrl.decode_mode},
                      "compiled_settings": getattr(compiled, "settings", {})},
    )
    result.metrics["neurons_per_pool"] = int(ctrl.pool_sizes[0])
    result.metrics["total_neurons"] = int(ctrl.n_neurons)
    result.metrics["pools"] = int(ctrl.n_pools)
    result.metrics["layers"] = int(getattr(ctrl, "n_layers", 1))
    result.metrics["mean_rate_hz"] = float(ctrl.mean_rate()[0])
    written = write_reach_outputs(result, out, f"{robot.name}: neural controller ({ctrl.n_neurons} neurons), seed {seed}")
    times, neurons = rec.arrays()
    window = (k0 * plant_cfg.control_period, k1 * plant_cfg.control_period)
    written["figures"] += [str(p) for p in raster_figure(times, neurons, ctrl, result.log, window, out)]
    if controller_file is None:
        written["controller"] = [source]
    return result, written
