"""The neuron-count sweep (paper IV.B, Fig. 4): analytical and neural controllers on the same goals.

For every seed the analytical controller and the neural controller at each neuron count run the
same reaching task (goals from the seed). Each finished run is written to DIR/runs/<key>.json (and
a short trajectory excerpt to <key>.npz) before the next starts, so an interrupted sweep resumes
where it stopped: the same command skips every run whose file exists. Statistics pool the
per-reach RMSEs (and torque errors) over seeds: medians with bootstrapped 95 % confidence
intervals (scipy.stats.bootstrap, percentile method, seeded).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import stats

from spikeosc.control.osc import AnalyticalController, Gains
from spikeosc.control.trajectory import ReachConfig
from spikeosc.experiments.io import write_json, write_npz
from spikeosc.experiments.neural import NeuralOptions, compile_for, make_runtime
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

    def keys(self) -> list[tuple[str, int | None, int]]:
        out = []
        for s in self.seeds:
            out.append(("analytical", None, s))
            out += [("neural", n, s) for n in self.neurons]
        return out


def run_key(kind: str, n: int | None, seed: int) -> str:
    return f"analytical-seed{seed}" if kind == "analytical" else f"neural-{n}-seed{seed}"


def _one_run(robot, kind, n, seed, plan, opts, plant_cfg, out: Path, on_progress):
    reach_cfg = ReachConfig(n_reaches=plan.reaches)
    if kind == "analytical":
        result = run_reach(robot, AnalyticalController(robot), "analytical", seed, reach=reach_cfg,
                           gains=Gains(), plant=plant_cfg, on_progress=on_progress)
    else:
        o = NeuralOptions(**{**opts.to_dict(), "neurons": n})
        cpath = out / "controllers" / f"{n}-seed{seed}.npz"
        if cpath.exists():
            from spikeosc.experiments.neural import load_compiled

            compiled = load_compiled(cpath)
        else:
            compiled = compile_for(robot, o, seed)
            cpath.parent.mkdir(parents=True, exist_ok=True)
            compiled.save(cpath)
        ctrl = make_runtime(compiled, o, seed)
        result = run_reach(robot, ctrl, "neural", seed, reach=reach_cfg, gains=Gains(), plant=plant_cfg,
                           reference=AnalyticalController(robot), on_progress=on_progress,
                           extra_params={"neural": o.to_dict()})
        result.metrics["neurons_per_pool"] = n
    key = run_key(kind, n, seed)
    log = result.log
    k_end = int(round(EXCERPT_REACHES * result.traj.segment_time / plant_cfg.control_period))
    sl = slice(0, k_end, EXCERPT_STRIDE)
    write_npz(out / "runs" / f"{key}.npz", t=log["t"][sl], x=log["x"][sl, 0], x_des=log["x_des"][sl, 0])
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
    write_json(out / "runs" / f"{key}.json", record)
    return record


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


def run_sweep(robot: RobotModel, plan: SweepPlan, out: Path, opts: NeuralOptions = NeuralOptions(),
              plant_cfg: PlantConfig = PlantConfig(),
              on_run: Callable[[str, bool], None] | None = None,
              on_progress: Callable[[int, int], None] | None = None) -> dict:
    """Run (or resume) the sweep; returns the summary that is also written to DIR/sweep.json."""
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    records = []
    for kind, n, seed in plan.keys():
        key = run_key(kind, n, seed)
        path = out / "runs" / f"{key}.json"
        if path.exists():
            records.append(json.loads(path.read_text()))
            if on_run:
                on_run(key, True)
            continue
        records.append(_one_run(robot, kind, n, seed, plan, opts, plant_cfg, out, on_progress))
        if on_run:
            on_run(key, False)
    summary = summarize(records, plan)
    summary["runs"] = records
    summary["params"] = {"neural": opts.to_dict(), "plant": plant_cfg.to_dict(), "gains": Gains().to_dict(),
                         "robot": robot.name}
    write_json(out / "sweep.json", summary)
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
