"""The neuron-count sweep (paper IV.B, Fig. 4): analytical and neural controllers on the same goals.

For every seed the analytical controller and the neural controller at each neuron count run the
same reaching task (goals from the seed). Each finished run is written to DIR/runs/<key>.json (and
a short trajectory excerpt to <key>.npz) before the next starts, so an interrupted sweep resumes
where it stopped. Resuming is keyed by the full settings: each run file records the hash of every
setting that changes its numbers (`run_settings`: controller, neurons, seed, reaches, neural
options, plant, gains, robot model, package version), and each cached controller's file name
carries the hash of its build settings (`controller_settings`). A run is reused only when its
hash matches this sweep's; files under runs/ and controllers/ made with other settings are
removed before any work (they would otherwise sit beside results they do not belong to), and
the sweep says what it reused and what it removed. Statistics pool the
per-reach RMSEs (and torque errors) over seeds: medians with bootstrapped 95 % confidence
intervals (scipy.stats.bootstrap, percentile method, seeded).

The runs are independent: `run_sweep(..., workers=N)` runs them on N local processes and
`scheduler="tcp://HOST:PORT"` on a Dask cluster (spikeosc.experiments.parallel,
docs/distributed.md), with the serial results bit for bit apart from timings.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import stats

from spikeosc.control.osc import AnalyticalController, Gains
from spikeosc.control.trajectory import ReachConfig
import spikeosc
from spikeosc.experiments.io import OutputError, first_difference, read_json, settings_hash, write_json, write_npz
from spikeosc.experiments.neural import (NeuralOptions, build_settings, cached_controller_path,
                                        controller_for, make_runtime)
from spikeosc.experiments.reach import run_reach
from spikeosc.robots.model import RobotModel
from spikeosc.sim.plant import PlantConfig

EXCERPT_REACHES = 2  # reaches kept per run for Fig. 4A
EXCERPT_STRIDE = 10  # keep every 10th control step (10 ms) in the excerpt


@dataclass(frozen=True)
class SweepPlan:
    neurons: tuple[int, ...]
    reaches: int
    seeds: tuple[int, ...]
    # The adaptive pool beside every neural run (`--adapt`): AdaptiveConfig fields, the seed
    # taken from the run's; None: no pool (the paper's sweep).
    adapt: dict | None = None

    def keys(self) -> list[tuple[str, int | None, int]]:
        out = []
        for s in self.seeds:
            out.append(("analytical", None, s))
            out += [("neural", n, s) for n in self.neurons]
        return out


def run_key(kind: str, n: int | None, seed: int) -> str:
    return f"analytical-seed{seed}" if kind == "analytical" else f"neural-{n}-seed{seed}"


_RUN_NAME = re.compile(r"^(?:analytical-seed(?P<aseed>\d+)|neural-(?P<n>\d+)-seed(?P<nseed>\d+))$")
_CONTROLLER_NAME = re.compile(r"^(?P<n>\d+)-seed(?P<seed>\d+)(?:-(?P<hash>[0-9a-f]+))?$")


def parse_run_key(key: str) -> tuple[str, int | None, int] | None:
    m = _RUN_NAME.match(key)
    if not m:
        return None
    if m.group("aseed") is not None:
        return "analytical", None, int(m.group("aseed"))
    return "neural", int(m.group("n")), int(m.group("nseed"))


def robot_fingerprint(robot: RobotModel) -> dict:
    """What identifies the robot a result was made for: name, end-effector site, model file hash."""
    fp = getattr(robot, "fingerprint", None)
    if callable(fp):
        fp = fp()
    if fp is not None:
        return {"name": robot.name, "fingerprint": fp}
    digest = None
    if getattr(robot, "path", None) is not None:
        try:
            digest = hashlib.sha256(Path(robot.path).read_bytes()).hexdigest()[:16]
        except OSError:
            digest = None
    return {"name": robot.name, "site": robot.site, "model_sha256": digest}


def controller_settings(robot: RobotModel, opts: NeuralOptions, n: int, seed: int) -> dict:
    """Every setting that changes a compiled controller's arrays (experiments.neural.build_settings)."""
    return build_settings(robot, replace(opts, neurons=int(n)), seed)


def controller_path(out: Path, robot: RobotModel, opts: NeuralOptions, n: int, seed: int) -> Path:
    """Where the sweep caches (and looks for) the controller of n neurons per pool and seed:
    controller_for's cache in DIR/controllers."""
    return cached_controller_path(Path(out) / "controllers", robot, replace(opts, neurons=int(n)), seed)


def run_settings(robot: RobotModel, kind: str, n: int | None, seed: int, reaches: int, opts: NeuralOptions,
                 plant_cfg: PlantConfig, gains: Gains | None = None, adapt: dict | None = None) -> dict:
    """Every setting that changes one sweep run's numbers; its hash keys the run file. `adapt`
    (SweepPlan.adapt) enters a neural run's settings only when given, so runs without the
    adaptive pool keep their earlier hashes."""
    s = {"spikeosc": spikeosc.__version__, "robot": robot_fingerprint(robot), "controller": kind,
         "seed": int(seed), "reach": ReachConfig(n_reaches=int(reaches)).to_dict(),
         "plant": plant_cfg.to_dict(), "gains": (gains or Gains()).to_dict(),
         "excerpt": {"reaches": EXCERPT_REACHES, "stride": EXCERPT_STRIDE}}
    if kind == "neural":
        s["neurons_per_pool"] = int(n)
        s["neural"] = {**opts.to_dict(), "neurons": int(n)}
        s["controller"] = "neural"
        s["build"] = controller_settings(robot, opts, n, seed)
        if adapt is not None:
            s["adapt"] = adaptive_settings(adapt, seed)
    return s


def adaptive_settings(adapt: dict, seed: int) -> dict:
    """The adaptive pool's full AdaptiveConfig of a run (its seed the run's), as a dict."""
    from spikeosc.runtime.adaptive import AdaptiveConfig

    return AdaptiveConfig(**{**adapt, "seed": int(seed)}).to_dict()


RECORD_FIELDS = ("key", "controller", "neurons_per_pool", "seed", "rmse_m", "rmse_pct", "per_reach_rmse_m",
                 "per_reach_rmse_pct", "settings_hash")


def _compute_run(robot, kind, n, seed, plan, opts, plant_cfg, settings: dict, cpath: Path | None,
                 on_progress=None, save_controller: bool = False) -> dict:
    """One run's numbers, computed without writing its results: {"record", "excerpt", "compiled"}.

    Runs in this process (serial sweep) or in a worker. Everything it uses is seeded from its
    arguments, so where and in what order it runs does not change its numbers. A controller
    cached at `cpath` is used when this process can read it; otherwise it is built (the same
    arrays: the build is seeded) and returned as "compiled" for the caller to cache, or saved
    here at once when `save_controller` (the serial path: a later failure keeps the build).
    """
    reach_cfg = ReachConfig(n_reaches=plan.reaches)
    built = None
    host = []  # the adaptive pool of a neural run (plan.adapt)
    if kind == "analytical":
        result = run_reach(robot, AnalyticalController(robot), "analytical", seed, reach=reach_cfg,
                           gains=Gains(), plant=plant_cfg, on_progress=on_progress)
    else:
        o = NeuralOptions(**{**opts.to_dict(), "neurons": n})
        src = controller_for(robot, o, seed, cache_dir=None if cpath is None else cpath.parent,
                             save=save_controller)
        if src.built and not save_controller:
            built = src.compiled
        ctrl = make_runtime(src.compiled, o, seed)
        if plan.adapt is not None:  # the adaptive pool, learning from the run's first step
            from spikeosc.robots.profile import robot_profile
            from spikeosc.runtime.adaptive import AdaptiveConfig, make_adaptive_term

            host = [make_adaptive_term(robot, robot_profile(robot),
                                       AdaptiveConfig(**adaptive_settings(plan.adapt, seed)),
                                       compiled=src.compiled, control_period=plant_cfg.control_period)]
        result = run_reach(robot, ctrl, "neural", seed, reach=reach_cfg, gains=Gains(), plant=plant_cfg,
                           reference=AnalyticalController(robot), on_progress=on_progress,
                           extra_params={"neural": o.to_dict()}, host=host)
    key = run_key(kind, n, seed)
    log = result.log
    k_end = int(round(EXCERPT_REACHES * result.traj.segment_time / plant_cfg.control_period))
    sl = slice(0, k_end, EXCERPT_STRIDE)
    excerpt = {"t": log["t"][sl], "x": log["x"][sl, 0], "x_des": log["x_des"][sl, 0]}
    m = result.metrics
    record = {
        "key": key, "controller": kind, "neurons_per_pool": n, "seed": seed,
        "rmse_m": m["rmse_m"], "rmse_pct": m["rmse_pct"],
        "per_reach_rmse_m": m["per_reach_rmse_m"], "per_reach_rmse_pct": m["per_reach_rmse_pct"],
        "hold_offset_m": m["hold_offset_m"], "force_clip_fraction": m["force_clip_fraction"],
        "real_time_factor": m["real_time_factor"],
    }
    if "torque_error" in m:
        record["torque_error"] = m["torque_error"]
        record["per_reach_torque_error"] = m["per_reach_torque_error"]
        record["input_saturation_fraction"] = m.get("input_saturation_fraction", 0.0)
    for flag in ("diverged", "diverged_reason", "diverged_at_s"):
        if flag in m:
            record[flag] = m[flag]
    if host:
        record["adaptive"] = host[0].stats()
    record["settings_hash"] = settings_hash(settings)
    record["settings"] = settings
    return {"record": record, "excerpt": excerpt, "compiled": built}


def _write_run(out: Path, done: dict, cpath: Path | None) -> dict:
    """Write a computed run: its built controller (if new), the excerpt, then the record last
    (a run counts as finished once its .json exists). Returns the record as read back would be."""
    if done.get("compiled") is not None and cpath is not None and not cpath.exists():
        cpath.parent.mkdir(parents=True, exist_ok=True)
        done["compiled"].save(cpath)
    key = done["record"]["key"]
    write_npz(out / "runs" / f"{key}.npz", **done["excerpt"])
    write_json(out / "runs" / f"{key}.json", done["record"])
    return done["record"]


def _one_run(robot, kind, n, seed, plan, opts, plant_cfg, out: Path, on_progress, settings: dict):
    cpath = controller_path(out, robot, opts, n, seed) if kind == "neural" else None
    done = _compute_run(robot, kind, n, seed, plan, opts, plant_cfg, settings, cpath, on_progress,
                        save_controller=True)
    return _write_run(out, done, cpath)


def _load_record(path: Path) -> dict | None:
    """A finished run's record, or None when the file is unreadable or lacks fields."""
    try:
        rec = read_json(path, "sweep run")
    except OutputError:
        return None
    if not isinstance(rec, dict) or any(k not in rec for k in RECORD_FIELDS):
        return None
    return rec


@dataclass
class SweepState:
    """What a sweep's folder holds for this sweep's settings: reusable runs, and what is stale."""

    reusable: dict[str, dict]
    stale: list[tuple[Path, str]]  # (file, why)


def scan_sweep_dir(robot: RobotModel, plan: SweepPlan, out: Path, opts: NeuralOptions,
                   plant_cfg: PlantConfig) -> SweepState:
    """Sort DIR/runs and DIR/controllers into reusable results and files made with other settings.

    Every run file is judged by the settings its key would have in this sweep (so a run of
    another neuron count made with the same options is kept for later, not removed).
    """
    out = Path(out)
    reusable: dict[str, dict] = {}
    stale: list[tuple[Path, str]] = []
    runs = out / "runs"
    if runs.is_dir():
        for f in sorted(runs.glob("*.json")):
            parsed = parse_run_key(f.stem)
            if parsed is None:
                continue
            kind, n, seed = parsed
            want = run_settings(robot, kind, n, seed, plan.reaches, opts, plant_cfg, adapt=plan.adapt)
            rec = _load_record(f)
            if rec is None:
                stale.append((f, "unreadable or incomplete"))
            elif rec.get("settings_hash") != settings_hash(want):
                diff = first_difference(rec.get("settings", {}), want) or "settings hash differs"
                stale.append((f, diff))
            elif not (runs / f"{f.stem}.npz").is_file():
                stale.append((f, "its trajectory excerpt is missing"))
            else:
                reusable[f.stem] = rec
        for f in sorted(runs.glob("*.npz")):
            if parse_run_key(f.stem) is not None and f.stem not in reusable and \
                    not any(p == runs / f"{f.stem}.json" for p, _ in stale):
                stale.append((f, "no finished run record"))
    ctrl_dir = out / "controllers"
    if ctrl_dir.is_dir():
        for f in sorted(ctrl_dir.glob("*.npz")):
            m = _CONTROLLER_NAME.match(f.stem)
            if not m:
                continue
            n, seed = int(m.group("n")), int(m.group("seed"))
            if f != controller_path(out, robot, opts, n, seed):
                stale.append((f, "built with other settings"))
    return SweepState(reusable, stale)


def remove_stale(state: SweepState) -> list[Path]:
    removed = []
    for f, _ in state.stale:
        for p in (f, f.with_suffix(".npz") if f.suffix == ".json" else None):
            if p is not None and p.exists():
                p.unlink()
                removed.append(p)
    return removed


def median_ci(samples: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-column median and bootstrapped 95 % CI of the median, samples (n, k)."""
    samples = np.asarray(samples, dtype=float)
    med = np.median(samples, axis=0)
    if samples.shape[0] < 2:
        return med, med.copy(), med.copy()
    res = stats.bootstrap((samples,), np.median, axis=0, confidence_level=0.95, n_resamples=2000,
                          method="percentile", rng=np.random.default_rng(seed))
    return med, res.confidence_interval.low, res.confidence_interval.high


def summarize(records: list[dict], plan: SweepPlan) -> dict:
    def group(kind, n):
        return [r for r in records if r["controller"] == kind and r["neurons_per_pool"] == n]

    rows = []
    for kind, n in [("analytical", None)] + [("neural", n) for n in plan.neurons]:
        rs = group(kind, n)
        if not rs:
            continue
        per_reach_m = np.concatenate([np.asarray(r["per_reach_rmse_m"]) for r in rs])
        per_reach_pct = np.concatenate([np.asarray(r["per_reach_rmse_pct"]) for r in rs])
        row = {"controller": kind, "neurons_per_pool": n, "runs": len(rs), "reaches": int(len(per_reach_m))}
        for name, arr in (("rmse_m", per_reach_m), ("rmse_pct", per_reach_pct)):
            med, lo, hi = median_ci(arr)
            row[name] = {"median": med, "ci_low": lo, "ci_high": hi}
        row["run_rmse_pct"] = np.mean([r["rmse_pct"] for r in rs], axis=0)
        if kind == "neural":
            te = np.concatenate([np.asarray(r["per_reach_torque_error"]) for r in rs])
            med, lo, hi = median_ci(te)
            row["torque_error"] = {"median": med, "ci_low": lo, "ci_high": hi}
            row["input_saturation_fraction"] = float(np.mean([r["input_saturation_fraction"] for r in rs]))
        rows.append(row)
    ana = next((r for r in rows if r["controller"] == "analytical"), None)
    if ana is not None:
        for r in rows:
            if r["controller"] == "neural":
                r["rmse_ratio_to_analytical"] = r["rmse_m"]["median"] / ana["rmse_m"]["median"]
    return {"plan": {"neurons": plan.neurons, "reaches": plan.reaches, "seeds": plan.seeds}, "rows": rows}


class SweepFailed(RuntimeError):
    """Some runs of a sweep failed (each with its reason); the others finished and were written.

    `summary` is what was written to DIR/sweep.json (its "failed_runs" lists the failures); a
    re-run resumes from the finished runs and retries the failed ones.
    """

    def __init__(self, summary: dict):
        self.summary = summary
        failed = summary["failed_runs"]
        first = failed[0]
        super().__init__(f"{len(failed)} of {len(summary['runs']) + len(failed)} sweep runs failed "
                         f"(first: {first['key']}: {first['reason']})")


def run_sweep(robot: RobotModel, plan: SweepPlan, out: Path, opts: NeuralOptions = NeuralOptions(),
              plant_cfg: PlantConfig = PlantConfig(),
              on_run: Callable[[str, bool], None] | None = None,
              on_progress: Callable[[int, int], None] | None = None,
              log: Callable[[str], None] | None = None,
              workers: int = 1, scheduler: str | None = None,
              on_failed: Callable[[str, str], None] | None = None) -> dict:
    """Run (or resume) the sweep; returns the summary that is also written to DIR/sweep.json.

    Reuses only runs made with identical settings (see the module docstring); removes files
    under runs/ and controllers/ made with other settings first, and says so through `log`.

    workers=1 and no scheduler: the runs one after another in this process (on_progress sees
    each run's steps). Otherwise the runs to do go to `workers` local processes, or to the Dask
    cluster at `scheduler` (spikeosc.experiments.parallel); this process writes each result as it
    arrives and calls on_run(key, False) then. The results are those of the serial sweep, bit
    for bit apart from timings: every run seeds itself from its settings, each (neurons, seed)
    controller belongs to exactly one run (so no build is made twice or raced), and the records
    are kept in plan order whatever order they finish in. A run that raises is reported through
    on_failed(key, reason) while the others go on; if any failed, sweep.json is still written
    (with "failed_runs") and SweepFailed is raised at the end.
    """
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    state = scan_sweep_dir(robot, plan, out, opts, plant_cfg)
    removed = remove_stale(state)
    if removed and log:
        f, why = state.stale[0]
        log(f"removed {len(removed)} file(s) of earlier runs with other settings (e.g. {f.name}: {why})")
    keys = plan.keys()
    if len({run_key(*k) for k in keys}) != len(keys):
        raise ValueError("the sweep plan lists a run twice (a neuron count or seed given twice)")
    by_key: dict[str, dict] = {}
    reused: list[str] = []
    failures: dict[str, str] = {}
    serial = workers <= 1 and scheduler is None
    todo = []

    def fail(key, reason):
        failures[key] = reason
        if on_failed:
            on_failed(key, reason)

    for kind, n, seed in keys:  # reused runs are announced in plan order (serially: between the runs)
        key = run_key(kind, n, seed)
        settings = run_settings(robot, kind, n, seed, plan.reaches, opts, plant_cfg, adapt=plan.adapt)
        if key in state.reusable:
            by_key[key] = state.reusable[key]
            reused.append(key)
            if on_run:
                on_run(key, True)
        elif not serial:
            todo.append((key, kind, n, seed, settings))
        else:
            try:
                by_key[key] = _one_run(robot, kind, n, seed, plan, opts, plant_cfg, out, on_progress, settings)
            except Exception as exc:  # noqa: BLE001 - reported with its reason; the others go on
                from spikeosc.experiments.parallel import _reason

                fail(key, _reason(exc))
                continue
            if on_run:
                on_run(key, False)
    if not serial:
        from spikeosc.experiments.parallel import run_parallel

        cpaths = {key: controller_path(out, robot, opts, n, seed) if kind == "neural" else None
                  for key, kind, n, seed, _ in todo}
        tasks = [(key, _compute_run, (robot, kind, n, seed, plan, opts, plant_cfg, settings, cpaths[key]))
                 for key, kind, n, seed, settings in todo]

        def done(key, result):
            by_key[key] = _write_run(out, result, cpaths[key])
            if on_run:
                on_run(key, False)

        run_parallel(tasks, workers=workers, scheduler=scheduler, on_done=done, on_failed=fail)
    records = [by_key[run_key(*k)] for k in keys if run_key(*k) in by_key]
    summary = summarize(records, plan)
    summary["runs"] = records
    summary["reused_runs"] = reused
    summary["removed_stale_files"] = [p.relative_to(out).as_posix() for p in removed]
    summary["params"] = {"neural": opts.to_dict(), "plant": plant_cfg.to_dict(), "gains": Gains().to_dict(),
                         "robot": robot.name, "robot_fingerprint": robot_fingerprint(robot),
                         "spikeosc": spikeosc.__version__, "adapt": plan.adapt}
    if failures:
        summary["failed_runs"] = [{"key": run_key(*k), "reason": failures[run_key(*k)]}
                                  for k in keys if run_key(*k) in failures]
    write_json(out / "sweep.json", summary)
    if failures:
        raise SweepFailed(summary)
    return summary


def sweep_figures(summary: dict, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    from spikeosc.experiments.figures import _save

    out = Path(out)
    rows = summary["rows"]
    plan = summary["plan"]
    seed0 = plan["seeds"][0]
    written = []
    # Fig. 4A: desired vs executed trajectories, one column per controller.
    cols = [("analytical", None)] + [("neural", n) for n in plan["neurons"]]
    cols = [c for c in cols if (out / "runs" / f"{run_key(c[0], c[1], seed0)}.npz").exists()]
    fig, axs = plt.subplots(3, len(cols), figsize=(3.2 * len(cols), 6.5), sharex=True, sharey="row", squeeze=False)
    for j, (kind, n) in enumerate(cols):
        d = np.load(out / "runs" / f"{run_key(kind, n, seed0)}.npz")
        for i in range(3):
            ax = axs[i, j]
            ax.plot(d["t"], d["x_des"][:, i] * 100, "--", color="0.3", lw=1)
            ax.plot(d["t"], d["x"][:, i] * 100, color="C0" if kind == "analytical" else "C3", lw=1)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{'xyz'[i]} (cm)")
        axs[0, j].set_title("analytical" if kind == "analytical" else f"{n} neurons/pool")
        axs[-1, j].set_xlabel("time (s)")
    fig.suptitle("Fig. 4A: desired (dashed) vs executed end-effector trajectories")
    fig.tight_layout()
    written += _save(fig, out, "fig4a_trajectories")

    neural = [r for r in rows if r["controller"] == "neural"]
    ana = next((r for r in rows if r["controller"] == "analytical"), None)
    ns = np.array([r["neurons_per_pool"] for r in neural])
    if len(neural):
        fig, axs = plt.subplots(1, 3, figsize=(11, 3.6), sharey=True)
        for i, ax in enumerate(axs):
            med = np.array([r["rmse_pct"]["median"][i] for r in neural])
            lo = np.array([r["rmse_pct"]["ci_low"][i] for r in neural])
            hi = np.array([r["rmse_pct"]["ci_high"][i] for r in neural])
            ax.fill_between(ns, lo, hi, color="0.85")
            ax.plot(ns, med, "o-", color="C3", label="neural")
            if ana is not None:
                ax.axhspan(ana["rmse_pct"]["ci_low"][i], ana["rmse_pct"]["ci_high"][i], color="C0", alpha=0.15)
                ax.axhline(ana["rmse_pct"]["median"][i], color="C0", label="analytical")
            ax.set_xscale("log", base=2)
            ax.set_xticks(ns, [str(n) for n in ns])
            ax.set_title(f"{'xyz'[i]}")
            ax.set_xlabel("neurons per pool")
            ax.grid(alpha=0.3)
        axs[0].set_ylabel("per-reach RMSE (% of span)")
        axs[0].legend(fontsize=8)
        fig.suptitle("Fig. 4B: tracking error vs neurons per pool (median, bootstrapped 95% CI)")
        fig.tight_layout()
        written += _save(fig, out, "fig4b_rmse")

        fig, ax = plt.subplots(figsize=(5, 3.6))
        for j in range(len(neural[0]["torque_error"]["median"])):
            med = np.array([r["torque_error"]["median"][j] for r in neural])
            lo = np.array([r["torque_error"]["ci_low"][j] for r in neural])
            hi = np.array([r["torque_error"]["ci_high"][j] for r in neural])
            ax.fill_between(ns, lo, hi, color=f"C{j}", alpha=0.15)
            ax.plot(ns, med, "o-", color=f"C{j}", label=f"joint {j}")
        ax.set_xscale("log", base=2)
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.set_xlabel("neurons per pool")
        ax.set_ylabel("torque error (RMS err / RMS analytical)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_title("Fig. 4C: torque error vs neurons per pool")
        fig.tight_layout()
        written += _save(fig, out, "fig4c_torque_error")
    return written
