"""The adaptation study: learning curves of the adaptive pool against the fixed controllers.

Steps (`run_adaptation`), for each plant condition and seed:
  1. The plant: "friction" is the robot's profile plant (friction, motor, encoders: the paper's
     non-idealities, no model error); "error" adds the unmodelled payload and link-mass factor
     (`PlantConfig.payload_kg`, `mass_scale`). The controllers keep the nominal model.
  2. Fixed controllers: the analytical law and the neural controller (the compiled file), each
     run for `test_reaches` reaches to the seed's goals.
  3. The adaptive case: the neural controller plus the adaptive pool
     (`spikeosc.runtime.adaptive.AdaptiveTerm`), first trained for `train_reaches` reaches to
     other goals (seed + TRAIN_SEED_OFFSET), then run, still learning, on the same
     `test_reaches` reaches as the fixed controllers. The training time is train_reaches x
     (reach + hold) seconds of robot time.
  4. Per reach: RMSE of the end-effector path and the hold offset (the mean error over the last
     second of the hold, `experiments.metrics.reach_metrics`), as norms over x, y, z and per axis.
  5. Summary per (condition, controller): the median over seeds and reaches of the test phase
     with a bootstrapped 95 % CI (`experiments.sweep.median_ci`), mean per-axis values, and the
     per-reach learning curves (median and CI over seeds at each reach index).

Cases are independent and run in worker processes (`experiments.parallel.run_parallel`); the
parent writes adaptation.json and the figure. `report_section(doc, out)` makes the reproduce
report's "beyond the paper" figure and an HTML block from that JSON.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

TRAIN_SEED_OFFSET = 1000
CONTROLLERS = ("analytical", "neural", "neural+adapt")


@dataclass(frozen=True)
class AdaptationPlan:
    """What the study runs: robot, seeds, reaches, the model error, the adaptive pool."""

    robot: str = "neurobot"
    seeds: tuple[int, ...] = (0, 1, 2)
    test_reaches: int = 20
    train_reaches: int = 10
    payload_kg: float = 0.3
    mass_scale: float = 1.2
    conditions: tuple[str, ...] = ("friction", "error")
    controllers: tuple[str, ...] = CONTROLLERS
    controller_file: str | None = None
    adapt: dict = field(default_factory=dict)  # AdaptiveConfig overrides

    def to_dict(self) -> dict:
        return asdict(self)


def plant_for(prof, condition: str, plan: AdaptationPlan):
    if condition == "friction":
        return prof.plant
    if condition == "error":
        return replace(prof.plant, payload_kg=plan.payload_kg, mass_scale=plan.mass_scale)
    raise ValueError(f"unknown condition {condition!r}; expected friction or error")


def _per_reach(metrics: dict) -> dict:
    rm = np.asarray(metrics["per_reach_rmse_m"])
    ho = np.asarray(metrics["per_reach_hold_offset_m"])
    return {"rmse_m": np.linalg.norm(rm, axis=1).tolist(), "hold_m": np.linalg.norm(ho, axis=1).tolist(),
            "rmse_axis_m": rm.tolist(), "hold_axis_m": ho.tolist(),
            "hold_offset_axis_m": np.asarray(metrics["hold_offset_m"]).tolist(),
            "rmse_total_axis_m": np.asarray(metrics["rmse_m"]).tolist(),
            "diverged": bool(metrics.get("diverged"))}


def run_case(case: dict) -> dict:
    """One (condition, controller, seed): the fixed controller's test run, or the adaptive
    pool's training and test runs. Picklable in and out (a worker's task)."""
    from spikeosc.control.osc import AnalyticalController
    from spikeosc.experiments.neural import NeuralOptions, load_compiled, make_runtime
    from spikeosc.experiments.reach import run_reach
    from spikeosc.robots.model import RobotModel
    from spikeosc.robots.profile import robot_profile
    from spikeosc.runtime.adaptive import AdaptiveConfig, make_adaptive_term

    plan = AdaptationPlan(**{**case["plan"], "seeds": tuple(case["plan"]["seeds"]),
                             "conditions": tuple(case["plan"]["conditions"]),
                             "controllers": tuple(case["plan"]["controllers"])})
    robot = RobotModel.builtin(plan.robot)
    prof = robot_profile(robot)
    seed, kind = int(case["seed"]), case["controller"]
    pcfg = plant_for(prof, case["condition"], plan)
    compiled = load_compiled(plan.controller_file) if kind != "analytical" else None

    def controller():
        if compiled is None:
            return AnalyticalController(robot)
        opts = NeuralOptions(neurons=prof.neurons, decode=prof.decode)
        return make_runtime(compiled, opts, seed, control_period=pcfg.control_period)

    t0 = time.perf_counter()
    out = {"case": {k: case[k] for k in ("condition", "controller", "seed")}}
    host = []
    if kind == "neural+adapt":
        cfg = AdaptiveConfig(**{"seed": seed, **plan.adapt})
        term = make_adaptive_term(robot, prof, cfg, compiled=compiled, control_period=pcfg.control_period)
        host = [term]
        if plan.train_reaches > 0:
            tr = run_reach(robot, controller(), kind, seed + TRAIN_SEED_OFFSET,
                           reach=prof.reach_config(plan.train_reaches), plant=pcfg, profile=prof, host=host)
            out["train"] = _per_reach(tr.metrics)
            out["train_stats"] = term.stats()
    res = run_reach(robot, controller(), kind, seed, reach=prof.reach_config(plan.test_reaches),
                    plant=pcfg, profile=prof, host=host)
    out["test"] = _per_reach(res.metrics)
    if host:
        out["stats"] = host[0].stats()
    out["wall_s"] = time.perf_counter() - t0
    out["segment_s"] = prof.reach_config(1).reach_time + prof.reach_config(1).hold_time
    return out


def _summary(results: list[dict], plan: AdaptationPlan) -> dict:
    from spikeosc.experiments.sweep import median_ci

    summ = {}
    for cond in plan.conditions:
        for kind in plan.controllers:
            rs = [r for r in results if r["case"]["condition"] == cond and r["case"]["controller"] == kind]
            if not rs:
                continue
            entry = {"seeds": [r["case"]["seed"] for r in rs]}
            for key in ("rmse_m", "hold_m"):
                pooled = np.concatenate([r["test"][key] for r in rs])[:, None]
                med, lo, hi = median_ci(pooled)
                entry[key] = {"median": float(med[0]), "ci": [float(lo[0]), float(hi[0])],
                              "mean": float(np.mean(pooled))}
                curve = np.array([r.get("train", {}).get(key, []) + r["test"][key] for r in rs])
                med, lo, hi = median_ci(curve)
                entry[key]["curve"] = {"median": med.tolist(), "lo": lo.tolist(), "hi": hi.tolist()}
            entry["hold_offset_axis_m"] = np.mean([r["test"]["hold_offset_axis_m"] for r in rs], axis=0).tolist()
            entry["rmse_axis_m"] = np.mean([r["test"]["rmse_total_axis_m"] for r in rs], axis=0).tolist()
            entry["per_seed_hold_offset_axis_m"] = [r["test"]["hold_offset_axis_m"] for r in rs]
            entry["per_seed_rmse_axis_m"] = [r["test"]["rmse_total_axis_m"] for r in rs]
            entry["train_reaches"] = len(rs[0].get("train", {}).get("rmse_m", []))
            entry["diverged"] = any(r["test"]["diverged"] for r in rs)
            if "stats" in rs[0]:
                entry["adaptive"] = [r["stats"] for r in rs]
            summ[f"{cond}/{kind}"] = entry
    return summ


def targets(summary: dict) -> dict:
    """The issue's targets, read off the summary: ratios and whether each holds."""
    out = {}
    fa, fn, fad = (summary.get(f"friction/{k}") for k in CONTROLLERS)
    if fn and fad:
        ratio = np.asarray(fn["hold_offset_axis_m"]) / np.asarray(fad["hold_offset_axis_m"])
        out["friction_hold_ratio_neural_over_adaptive_axis"] = ratio.tolist()
        out["friction_hold_ratio_neural_over_adaptive_median"] = fn["hold_m"]["median"] / fad["hold_m"]["median"]
        out["friction_hold_5x"] = bool(np.all(ratio >= 5.0))
    if fa and fad:
        out["friction_hold_below_analytical"] = bool(
            np.all(np.asarray(fad["hold_offset_axis_m"]) < np.asarray(fa["hold_offset_axis_m"])))
    ea, en, ead = (summary.get(f"error/{k}") for k in CONTROLLERS)
    if ead and fn:
        out["error_rmse_ratio_adaptive_over_errorfree_neural"] = ead["rmse_m"]["median"] / fn["rmse_m"]["median"]
        out["error_rmse_within_1.1x"] = bool(out["error_rmse_ratio_adaptive_over_errorfree_neural"] <= 1.1)
    if ead and fad:
        out["error_rmse_ratio_adaptive_over_errorfree_adaptive"] = ead["rmse_m"]["median"] / fad["rmse_m"]["median"]
    return out


def run_adaptation(plan: AdaptationPlan, workers: int = 1, on_done=None) -> dict:
    """Every case of the plan (steps 1-5); returns the JSON-able document."""
    from spikeosc.experiments.parallel import run_parallel

    cases = [{"plan": plan.to_dict(), "condition": c, "controller": k, "seed": s}
             for c in plan.conditions for k in plan.controllers for s in plan.seeds]
    results, failures = [], {}

    def done(key, result):
        results.append(result)
        if on_done is not None:
            on_done(key, len(results) + len(failures), len(cases))

    def failed(key, reason):
        failures[key] = reason
        if on_done is not None:
            on_done(key, len(results) + len(failures), len(cases))

    tasks = [(f"{c['condition']}/{c['controller']}/{c['seed']}", run_case, (c,)) for c in cases]
    run_parallel(tasks, workers=workers, on_done=done, on_failed=failed)
    results.sort(key=lambda r: (r["case"]["condition"], r["case"]["controller"], r["case"]["seed"]))
    summary = _summary(results, plan)
    seg = results[0]["segment_s"] if results else 6.0
    return {"plan": plan.to_dict(), "training_time_s": plan.train_reaches * seg, "segment_s": seg,
            "summary": summary, "targets": targets(summary), "runs": results, "failures": failures}


# ----------------------------------------------------------------------------- figure, report
def learning_curve_figure(doc: dict, out: Path) -> list[Path]:
    """Per-reach RMSE and hold offset over reaches (median and 95 % CI over seeds), one column
    per condition: the adaptive controller's training then test reaches, the fixed controllers
    on the test reaches beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan, summ = doc["plan"], doc["summary"]
    conds = [c for c in plan["conditions"] if any(k.startswith(c + "/") for k in summ)]
    fig, axs = plt.subplots(2, len(conds), figsize=(5.5 * len(conds), 7), squeeze=False, sharex="col")
    colors = {"analytical": "k", "neural": "C0", "neural+adapt": "C3"}
    n_train = plan["train_reaches"]
    for col, cond in enumerate(conds):
        for row, (key, label) in enumerate((("rmse_m", "per-reach RMSE (mm)"), ("hold_m", "hold offset (mm)"))):
            ax = axs[row, col]
            for kind in plan["controllers"]:
                e = summ.get(f"{cond}/{kind}")
                if e is None:
                    continue
                c = e[key]["curve"]
                med = np.asarray(c["median"]) * 1e3
                lo, hi = np.asarray(c["lo"]) * 1e3, np.asarray(c["hi"]) * 1e3
                start = 0 if e["train_reaches"] else n_train
                x = np.arange(start, start + med.size) + 1
                ax.plot(x, med, "o-", ms=3, color=colors.get(kind), label=kind)
                ax.fill_between(x, lo, hi, color=colors.get(kind), alpha=0.15)
            if n_train:
                ax.axvline(n_train + 0.5, color="0.5", ls="--", lw=0.8)
                ax.text(n_train + 0.7, ax.get_ylim()[1] * 0.95, "test", fontsize=8, va="top", color="0.4")
                ax.text(0.7, ax.get_ylim()[1] * 0.95, "training", fontsize=8, va="top", color="0.4")
            ax.set_yscale("log")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3, which="both")
            if row == 0:
                title = "friction, nominal masses" if cond == "friction" else \
                    f"friction + {plan['payload_kg']:g} kg payload, links x{plan['mass_scale']:g}"
                ax.set_title(f"{plan['robot']}: {title}", fontsize=10)
            if row == 1:
                ax.set_xlabel("reach")
        axs[0, col].legend(fontsize=8)
    fig.suptitle(f"Adaptive spiking control: {len(plan['seeds'])} seeds, median and 95 % CI", fontsize=11)
    fig.tight_layout()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "svg"):
        p = out / f"adaptation.{ext}"
        fig.savefig(p, dpi=130)
        paths.append(p)
    plt.close(fig)
    return paths


def report_section(doc: dict | str | Path, out: Path) -> tuple[list[Path], str]:
    """The report's "beyond the paper" section from the benchmark's JSON (a dict or its path):
    the learning-curve figure written under `out`, and an HTML block (a table of the test-phase
    medians and the targets) that refers to it by file name."""
    import html
    import json

    if not isinstance(doc, dict):
        doc = json.loads(Path(doc).read_text())
    paths = learning_curve_figure(doc, out)
    plan, summ, tg = doc["plan"], doc["summary"], doc.get("targets", {})
    rows = []
    for key, e in summ.items():
        cond, kind = key.split("/")
        ho = " / ".join(f"{v * 1e3:.2f}" for v in e["hold_offset_axis_m"])
        rm = " / ".join(f"{v * 1e3:.2f}" for v in e["rmse_axis_m"])
        r, h = e["rmse_m"], e["hold_m"]
        rows.append(f"<tr><td>{html.escape(cond)}</td><td>{html.escape(kind)}</td><td>{rm}</td>"
                    f"<td>{r['median'] * 1e3:.2f} [{r['ci'][0] * 1e3:.2f}, {r['ci'][1] * 1e3:.2f}]</td>"
                    f"<td>{ho}</td><td>{h['median'] * 1e3:.2f} [{h['ci'][0] * 1e3:.2f}, {h['ci'][1] * 1e3:.2f}]</td></tr>")
    tgt = "".join(f"<li>{html.escape(k)}: {html.escape(json.dumps(v))}</li>" for k, v in tg.items())
    block = (
        "<section id=\"adaptation\"><h2>Beyond the paper: adaptive spiking control</h2>"
        f"<p>An adaptive pool of spiking neurons over (q, qdot) whose decoders learn online (PES) from "
        f"the PD's joint-space command J<sup>T</sup>f*. {html.escape(plan['robot'])}, "
        f"{len(plan['seeds'])} seeds x {plan['test_reaches']} test reaches after "
        f"{doc['training_time_s']:.0f} s of training ({plan['train_reaches']} reaches); model error: "
        f"{plan['payload_kg']:g} kg payload, link masses x{plan['mass_scale']:g}.</p>"
        f"<img src=\"{paths[0].name}\" alt=\"learning curves\" style=\"max-width:100%\">"
        "<table><tr><th>plant</th><th>controller</th><th>RMSE x/y/z (mm)</th>"
        "<th>per-reach RMSE median [95 % CI] (mm)</th><th>hold offset x/y/z (mm)</th>"
        "<th>per-reach hold offset median [95 % CI] (mm)</th></tr>"
        + "".join(rows) + "</table>"
        f"<ul>{tgt}</ul></section>")
    return paths, block
