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
  6. The long run (`long_reaches` > 0): one adaptive controller, seed plan.seeds[0], on the
     "friction" plant for long_reaches reaches in blocks of `long_block`, the pool's decoder
     norm and largest torque read after each block: boundedness and drift over robot time.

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
# Also runnable: the adaptive pool beside the analytical law (an arm without a compiled network).
ALL_CONTROLLERS = CONTROLLERS + ("analytical+adapt",)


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
    long_reaches: int = 0   # step 6: 100 reaches are the 10 minutes of robot time
    long_block: int = 10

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


def _plan(d: dict) -> AdaptationPlan:
    return AdaptationPlan(**{**d, "seeds": tuple(d["seeds"]), "conditions": tuple(d["conditions"]),
                             "controllers": tuple(d["controllers"])})


def run_case(case: dict) -> dict:
    """One (condition, controller, seed): the fixed controller's test run, or the adaptive
    pool's training and test runs; controller "long" is step 6. Picklable in and out (a
    worker's task)."""
    from spikeosc.control.osc import AnalyticalController
    from spikeosc.experiments.neural import NeuralOptions, load_compiled, make_runtime
    from spikeosc.experiments.reach import run_reach
    from spikeosc.robots.model import RobotModel
    from spikeosc.robots.profile import robot_profile
    from spikeosc.runtime.adaptive import AdaptiveConfig, make_adaptive_term

    plan = _plan(case["plan"])
    robot = RobotModel.builtin(plan.robot)
    prof = robot_profile(robot)
    seed, kind = int(case["seed"]), case["controller"]
    pcfg = plant_for(prof, case["condition"], plan)
    compiled = load_compiled(plan.controller_file) if kind.startswith("neural") or kind == "long" else None

    def controller():
        if compiled is None:
            return AnalyticalController(robot)
        opts = NeuralOptions(neurons=prof.neurons, decode=prof.decode)
        return make_runtime(compiled, opts, seed, control_period=pcfg.control_period)

    t0 = time.perf_counter()
    out = {"case": {k: case[k] for k in ("condition", "controller", "seed")}}
    host = []
    if kind == "long":
        cfg = AdaptiveConfig(**{"seed": seed, **plan.adapt})
        term = make_adaptive_term(robot, prof, cfg, compiled=compiled, control_period=pcfg.control_period)
        blocks, per = [], {"rmse_m": [], "hold_m": []}
        for b in range(-(-plan.long_reaches // plan.long_block)):
            k = min(plan.long_block, plan.long_reaches - b * plan.long_block)
            r = run_reach(robot, controller(), "neural+adapt", seed + 10 * TRAIN_SEED_OFFSET + b,
                          reach=prof.reach_config(k), plant=pcfg, profile=prof, host=[term])
            pr = _per_reach(r.metrics)
            per["rmse_m"] += pr["rmse_m"]
            per["hold_m"] += pr["hold_m"]
            st = term.stats()
            blocks.append({"reaches": len(per["hold_m"]), "robot_time_s": st["trained_s"],
                           "decoder_norm": st["decoder_norm"][0], "max_abs_decoder": st["max_abs_decoder"],
                           "max_abs_torque_nm": st["max_abs_torque_nm"], "diverged": pr["diverged"]})
            if pr["diverged"]:
                break
        out.update(long=per, blocks=blocks, stats=term.stats(), wall_s=time.perf_counter() - t0)
        return out
    if kind.endswith("+adapt"):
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
    lg = summary.get("long")
    if lg and lg["drift_last_over_second_quarter"] is not None:
        # No drift: the last quarter's holds no worse than 1.25x the second's (the first quarter
        # is still learning); bounded: the decoders' norm grew < 10 % over the second half.
        out["long_no_drift"] = bool(lg["drift_last_over_second_quarter"] <= 1.25 and not lg["diverged"])
        out["long_bounded"] = bool(lg["decoder_norm_growth_second_half"] is not None
                                   and lg["decoder_norm_growth_second_half"] < 1.1 and not lg["diverged"])
    return out


# What a fixed controller's case depends on: a case of an earlier document with these equal is
# the same deterministic run (the adaptive pool's settings do not enter it).
FIXED_CASE_KEYS = ("robot", "test_reaches", "payload_kg", "mass_scale", "controller_file")


def reusable(plan: AdaptationPlan, earlier: dict | None) -> dict:
    """{(condition, controller, seed): result} of `earlier`'s fixed-controller cases (analytical,
    neural) that this plan would run again identically (FIXED_CASE_KEYS equal)."""
    if not earlier:
        return {}
    old = earlier["plan"]
    if any(old.get(k) != getattr(plan, k) for k in FIXED_CASE_KEYS):
        return {}
    return {(r["case"]["condition"], r["case"]["controller"], r["case"]["seed"]): r
            for r in earlier.get("runs", []) if r["case"]["controller"] in ("analytical", "neural")}


def run_adaptation(plan: AdaptationPlan, workers: int = 1, on_done=None, partial: Path | None = None,
                   reuse: dict | None = None) -> dict:
    """Every case of the plan (steps 1-6); returns the JSON-able document. With `partial`, each
    case's result is appended to that file (one JSON line) as it ends, so a run that is stopped
    keeps what it finished. `reuse` (an earlier document) supplies the fixed controllers' cases
    that `reusable` finds, instead of running them again; the document lists them in "reused"."""
    from spikeosc.experiments.io import to_json
    from spikeosc.experiments.parallel import run_parallel

    cases = [{"plan": plan.to_dict(), "condition": c, "controller": k, "seed": s}
             for c in plan.conditions for k in plan.controllers for s in plan.seeds]
    if plan.long_reaches > 0:  # first: the longest task
        cases.insert(0, {"plan": plan.to_dict(), "condition": "friction", "controller": "long",
                         "seed": plan.seeds[0]})
    taken = reusable(plan, reuse)
    kept = [taken[(c["condition"], c["controller"], c["seed"])] for c in cases
            if (c["condition"], c["controller"], c["seed"]) in taken]
    cases = [c for c in cases if (c["condition"], c["controller"], c["seed"]) not in taken]
    results, failures = list(kept), {}

    def done(key, result):
        results.append(result)
        if partial is not None:
            with open(partial, "a") as fh:
                fh.write(to_json(result, indent=None) + "\n")
        if on_done is not None:
            on_done(key, len(results) - len(kept) + len(failures), len(cases))

    def failed(key, reason):
        failures[key] = reason
        if on_done is not None:
            on_done(key, len(results) - len(kept) + len(failures), len(cases))

    tasks = [(f"{c['condition']}/{c['controller']}/{c['seed']}", run_case, (c,)) for c in cases]
    run_parallel(tasks, workers=workers, on_done=done, on_failed=failed)
    results.sort(key=lambda r: (r["case"]["condition"], r["case"]["controller"], r["case"]["seed"]))
    long = [r for r in results if r["case"]["controller"] == "long"]
    results = [r for r in results if r["case"]["controller"] != "long"]
    summary = _summary(results, plan)
    if long:
        summary["long"] = _long_summary(long[0], plan)
    seg = results[0]["segment_s"] if results else 6.0
    return {"plan": plan.to_dict(), "training_time_s": plan.train_reaches * seg, "segment_s": seg,
            "summary": summary, "targets": targets(summary), "runs": results + long, "failures": failures,
            "reused": ["/".join(map(str, k)) for k in taken if k[2] in plan.seeds]}


def _long_summary(r: dict, plan: AdaptationPlan) -> dict:
    """Step 6 read off: hold offsets per quarter of the run (median), the decoder norm per
    block, the largest torque; drift is the last quarter's median over the second's."""
    hold = np.asarray(r["long"]["hold_m"])
    quarters = [float(np.median(q)) for q in np.array_split(hold, 4) if q.size]
    norms = [b["decoder_norm"] for b in r["blocks"]]
    return {"reaches": int(hold.size), "robot_time_s": r["blocks"][-1]["robot_time_s"] if r["blocks"] else 0.0,
            "hold_m": hold.tolist(), "rmse_m": r["long"]["rmse_m"], "hold_quarter_median_m": quarters,
            "drift_last_over_second_quarter": quarters[-1] / quarters[1] if len(quarters) == 4 else None,
            "decoder_norm_per_block": norms, "block_reaches": [b["reaches"] for b in r["blocks"]],
            "decoder_norm_growth_second_half": norms[-1] / norms[len(norms) // 2] if len(norms) >= 2 else None,
            "max_abs_torque_nm": r["stats"]["max_abs_torque_nm"],
            "diverged": any(b["diverged"] for b in r["blocks"])}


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
    long = summ.get("long")
    ncol = len(conds) + (long is not None)
    fig, axs = plt.subplots(2, ncol, figsize=(5.5 * ncol, 7), squeeze=False, sharex="col")
    colors = {"analytical": "k", "neural": "C0", "neural+adapt": "C3", "analytical+adapt": "C2"}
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
                # phase labels along the bottom edge, clear of the legend (upper right)
                for x_text, text in ((n_train + 0.7, "test"), (0.7, "training")):
                    ax.text(x_text, 0.02, text, fontsize=8, va="bottom", color="0.4",
                            transform=ax.get_xaxis_transform())
            ax.set_yscale("log")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3, which="both")
            if row == 0:
                title = "friction, nominal masses" if cond == "friction" else \
                    f"friction + {plan['payload_kg']:g} kg payload, links x{plan['mass_scale']:g}"
                ax.set_title(f"{plan['robot']}: {title}", fontsize=10)
            if row == 1:
                ax.set_xlabel("reach")
        axs[0, col].legend(fontsize=8, loc="upper right")
    if long is not None:
        ax = axs[0, -1]
        x = np.arange(1, long["reaches"] + 1)
        ax.plot(x, np.asarray(long["hold_m"]) * 1e3, ".-", ms=3, color="C3", lw=0.6, label="hold offset")
        ax.plot(x, np.asarray(long["rmse_m"]) * 1e3, ".-", ms=3, color="C1", lw=0.6, label="RMSE")
        ax.set_yscale("log")
        ax.set_ylabel("per reach (mm)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        ax.set_title(f"long run: {long['robot_time_s']:.0f} s of robot time, learning on", fontsize=10)
        ax = axs[1, -1]
        blocks = long["block_reaches"]
        ax.plot(blocks, long["decoder_norm_per_block"], "o-", ms=3, color="C3")
        ax.set_ylabel("decoder norm ||D|| (N m / Hz)")
        ax.set_xlabel("reach")
        ax.grid(alpha=0.3)
    ns = len(plan["seeds"])
    fig.suptitle(f"Adaptive spiking control: {ns} seed{'s' if ns != 1 else ''}, median and 95 % CI", fontsize=11)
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


def targets_table(doc: dict) -> dict:
    """The targets table (the reproduce report's table format: title, columns, rows, formats):
    test-phase values per (plant, controller), mm."""
    plan, summ = doc["plan"], doc["summary"]
    rows = []
    for key, e in summ.items():
        if key == "long":
            continue
        cond, kind = key.split("/")
        h, r = e["hold_m"], e["rmse_m"]
        rows.append([cond, kind, *[v * 1e3 for v in e["hold_offset_axis_m"]],
                     f"{h['median'] * 1e3:.2f} [{h['ci'][0] * 1e3:.2f}, {h['ci'][1] * 1e3:.2f}]",
                     f"{r['median'] * 1e3:.2f} [{r['ci'][0] * 1e3:.2f}, {r['ci'][1] * 1e3:.2f}]"])
    return {"title": f"Adaptation, {plan['robot']}: {len(plan['seeds'])} seeds x {plan['test_reaches']} test "
                     f"reaches after {doc['training_time_s']:.0f} s of training",
            "columns": ["plant", "controller", "hold x (mm)", "hold y (mm)", "hold z (mm)",
                        "per-reach hold, median [95 % CI] (mm)", "per-reach RMSE, median [95 % CI] (mm)"],
            "rows": rows, "formats": ["", "", ".2f", ".2f", ".2f", "", ""],
            "note": "plant friction: the profile's plant (friction, motor, encoders); error: plus a "
                    f"{plan['payload_kg']:g} kg payload and links x{plan['mass_scale']:g}, in the plant only. "
                    "Hold x/y/z: mean |offset| over seeds and test reaches."}


def run_benchmark(plan: AdaptationPlan, out: Path, workers: int = 1, on_done=None, reuse: dict | None = None) -> dict:
    """Steps 1-6, then adaptation.json and the learning-curve figure under `out`; returns the
    document (with "files" and "wall_s")."""
    from spikeosc.experiments.io import to_json

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    (out / "cases.jsonl").unlink(missing_ok=True)
    doc = run_adaptation(plan, workers=workers, on_done=on_done, partial=out / "cases.jsonl", reuse=reuse)
    doc["wall_s"] = time.perf_counter() - t0
    figs = learning_curve_figure(doc, out)
    doc["files"] = [str(out / "adaptation.json"), *map(str, figs)]
    (out / "adaptation.json").write_text(to_json(doc))
    return doc


# The report's plans: quick for a smoke run of the report, full for the targets.
QUICK_PLAN = AdaptationPlan(seeds=(0,), test_reaches=3, train_reaches=2, conditions=("friction",))
FULL_PLAN = AdaptationPlan(seeds=(0, 1, 2), test_reaches=20, train_reaches=10, long_reaches=100)
# the full reproduce report's: one seed, both conditions, a few minutes on 2 cores
REPORT_PLAN = AdaptationPlan(seeds=(0,), test_reaches=8, train_reaches=5)
PLANS = {"quick": QUICK_PLAN, "report": REPORT_PLAN, "full": FULL_PLAN}


def report_section(out_dir: Path, quick: bool | str = False, root: Path | None = None,
                   controller_file: Path | None = None, workers: int = 1) -> dict:
    """The reproduce report's "beyond the paper" section: runs the study (`quick` a key of PLANS,
    or True/False for QUICK_PLAN/FULL_PLAN) into `out_dir` and returns the section in the report's
    format (title, text, tables, figures with paths relative to `root`, default out_dir; command;
    wall_s; targets). Builds Neurobot's controller (seed 0) into out_dir unless a file is given."""
    out_dir = Path(out_dir)
    root = out_dir if root is None else Path(root)
    out_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(quick, str):
        if quick not in PLANS:
            raise ValueError(f"unknown adaptation plan {quick!r}; expected one of {', '.join(PLANS)}")
        base = PLANS[quick]
    else:
        base = QUICK_PLAN if quick else FULL_PLAN
    if controller_file is None:
        from spikeosc.experiments.neural import NeuralOptions, compile_for
        from spikeosc.robots.model import RobotModel
        from spikeosc.robots.profile import robot_profile

        controller_file = out_dir / f"controller_{base.robot}.npz"
        if not controller_file.is_file():
            robot = RobotModel.builtin(base.robot)
            prof = robot_profile(robot)
            compile_for(robot, NeuralOptions(neurons=prof.neurons, decode=prof.decode), 0,
                        profile=prof).save(controller_file)
    plan = replace(base, controller_file=str(controller_file))
    doc = run_benchmark(plan, out_dir, workers=workers)
    return section_from(doc, out_dir, root)


def section_from(doc: dict, out_dir: Path, root: Path | None = None) -> dict:
    """The report section (see `report_section`) from a finished study's document, whose figure
    is out_dir/adaptation.png."""
    from spikeosc.runtime.adaptive import AdaptiveConfig

    out_dir = Path(out_dir)
    root = out_dir if root is None else Path(root)
    plan = _plan(doc["plan"])
    png = out_dir / "adaptation.png"
    tg = doc["targets"]
    inputs = "(q, qdot)" if plan.adapt.get("velocity", AdaptiveConfig().velocity) else "q"
    decay = plan.adapt.get("decay", AdaptiveConfig().decay)
    text = (f"An adaptive pool of {plan.adapt.get('neurons', AdaptiveConfig().neurons)} spiking neurons over {inputs}, on the "
            "controller's neuron model and signal path, whose decoders learn online (PES) from the PD's "
            f"joint-space command J^T f*, with a decoder leak of {decay:g}/s. Trained for {doc['training_time_s']:.0f} s of robot time "
            f"({plan.train_reaches} reaches to other goals), then tested, still learning, on the fixed "
            "controllers' goals." + ("" if not tg else " Targets: " + "; ".join(f"{k} = {_fmt(v)}" for k, v in tg.items()) + "."))
    flags = (f"--robot {plan.robot} --seeds {','.join(map(str, plan.seeds))} --reaches {plan.test_reaches} "
             f"--train-reaches {plan.train_reaches} --conditions {','.join(plan.conditions)} "
             f"--controllers {','.join(plan.controllers)} --payload {plan.payload_kg:g} "
             f"--model-error {(plan.mass_scale - 1) * 100:g} --long-reaches {plan.long_reaches}")
    for key, flag in (("learning_rate", "--adapt-rate"), ("neurons", "--adapt-neurons"),
                      ("decay", "--adapt-decay"), ("still_speed", "--still-speed")):
        if key in plan.adapt:
            flags += f" {flag} {plan.adapt[key]:g}"
    if plan.adapt.get("velocity"):
        flags += " --velocity"
    cfile = f"--controller-file {plan.controller_file} " if plan.controller_file else ""
    return {"title": "Beyond the paper: adaptive spiking control", "status": "ok" if not doc["failures"] else "failed",
            "error": "; ".join(f"{k}: {v}" for k, v in doc["failures"].items()),
            "text": text, "tables": [targets_table(doc)],
            "figures": [{"file": png.relative_to(root).as_posix(),
                         "caption": "Per-reach RMSE and hold offset over reaches (median and 95 % CI over "
                                    "seeds), with and without the adaptive pool."}],
            "command": f"spikeosc adapt-bench {cfile}{flags} --out {out_dir}",
            "wall_s": doc.get("wall_s", 0.0), "targets": tg}


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)

