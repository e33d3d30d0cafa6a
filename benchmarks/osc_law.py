"""Operational-space law benchmark (issue 17): the J^T and inertia laws on Neurobot, and the FR3's
pose task, analytical and neural, same goals for both controllers.

    python benchmarks/osc_law.py --seeds 0,1,2 --reaches 10 --out out/osc_law
    python benchmarks/osc_law.py --parts neurobot --plants default,ideal --seeds 0 --reaches 4
    python benchmarks/osc_law.py --parts fr3 --seeds 0 --reaches 5 --tracking velocity-ff,integral --out D0
    python benchmarks/osc_law.py --combine D0/osc_law.json,D1/osc_law.json,D2/osc_law.json

`--tracking` adds the host's velocity feedforward and/or integral to f* for both controllers
(control.osc.Tracking); `--combine` prints the FR3 table over runs made one seed each, side by
side. Networks are built once per seed and cached in --out (`compiled_for`).

Steps:
  1. Neurobot, per law (jt, inertia) and seed: the network is built once (the profile's
     neurons, cached in --out); per plant (--plants: the profile's plant, and/or the ideal plant
     without friction, damping, motor curve and quantization), the analytical and the neural
     controller reach to the same goals at the same gains (control.osc.nominal_task_mass says
     why they are equal); per reach the largest distance from the straight segment.
  2. FR3, the pose task (position and the start orientation, f* of 6, the J^T law: the inertia
     law's J^T Lambda depends on 6 of the FR3's joints and pools take 3): analytical and neural,
     position and orientation RMSE; the second task (the null-space posture PD): the arm starts
     turned along the pose task's null space and the posture task brings it back, with the pose
     errors of the same run without it beside (`null_space_demo`).
  3. Prints the targets table, writes osc_law.json and two figures: deviation.png (per-reach
     maximum deviation, jt against inertia, per controller and plant) and fr3_pose.png
     (position and orientation error over time, analytical and neural).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from spikeosc.control.osc import Tracking
from spikeosc.experiments.io import to_json
from spikeosc.experiments.neural import BuildExtras, NeuralOptions, compile_for
from spikeosc.experiments.osc_law import run_law_reach
from spikeosc.experiments.reach import plant_config
from spikeosc.nef.compiled import CompiledController
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile


def compiled_for(robot, prof, opts, law, task, out: Path, seed: int = 0):
    """The network of this seed, built once and cached in --out as NAME_LAW_TASK_NEURONS_sSEED.npz
    (the file `spikeosc build --robot NAME --law LAW --task TASK --seed SEED --out FILE` writes)."""
    path = out / f"{robot.name}_{law}_{task}_{opts.neurons}_s{seed}.npz"
    if path.is_file():
        comp = CompiledController.load(path)
        return comp, comp.build_time_s
    t0 = time.perf_counter()
    comp = compile_for(robot, opts, seed, profile=prof, extras=BuildExtras(law=law, task=task))
    comp.save(path)
    return comp, time.perf_counter() - t0


def run_row(robot, kind, seed, cfg, prof, law, task, opts, comp, plant) -> dict:
    t0 = time.perf_counter()
    r = run_law_reach(robot, kind, seed, cfg, prof, law=law, task=task, opts=opts, compiled=comp,
                      plant=plant)
    m = r.metrics
    row = {"controller": kind, "law": law, "task": task, "seed": seed,
           "rmse_m": m["rmse_m"], "rmse_norm_m": float(np.linalg.norm(m["rmse_m"])),
           "path_deviation_max_m": m["path_deviation_max_m"],
           "clip": m["force_clip_fraction"], "max_error_m": m["max_error_m"],
           "max_joint_offset_deg": m.get("max_joint_offset_deg"), "wall_s": time.perf_counter() - t0}
    if "orientation_rmse_rad" in m:
        row["orientation_rmse_rad"] = m["orientation_rmse_rad"]
        row["t"] = r.log["t"]
        row["pos_err_m"] = np.linalg.norm(r.log["x"][:, 0] - r.log["x_des"][:, 0], axis=1)
        row["orient_err_rad"] = r.log["orientation_error"][:, 0]
    if kind == "neural":
        row["torque_error"] = m.get("torque_error")
        row["neurons"], row["pools"], row["layers"] = (r.params["neurons"], r.params["pools"],
                                                       r.params["layers"])
    print(robot.name, law, task, kind, seed, f"rmse {row['rmse_norm_m'] * 1e3:.2f} mm",
          f"dev {np.round(row['path_deviation_max_m'] * 1e3, 2)} mm",
          f"orient {row.get('orientation_rmse_rad', float('nan')):.4f} rad", f"{row['wall_s']:.0f} s",
          flush=True)
    return row


def neurobot(seeds, reaches, plants, out: Path, neurons, tracking: Tracking, reach_time: float,
             kinds=("analytical", "neural")) -> dict:
    robot = RobotModel.builtin("neurobot")
    prof = replace(robot_profile(robot), tracking=tracking)
    opts = NeuralOptions(neurons=neurons or prof.neurons, decode=prof.decode)
    cfg = prof.reach_config(reaches, reach_time=reach_time)
    res = {"runs": [], "build": {}}
    for law in ("jt", "inertia"):                                            # step 1
        for seed in seeds:
            comp = None
            if "neural" in kinds:
                comp, build_s = compiled_for(robot, prof, opts, law, "position", out, seed)
                res["build"][law] = {"pools": len(comp.pools), "neurons": int(comp.n_neurons), "build_s": build_s}
            for plant_name in plants:
                plant = prof.plant if plant_name == "default" else plant_config(True, (), base=prof.plant)
                for kind in kinds:
                    row = run_row(robot, kind, seed, cfg, prof, law, "position", opts, comp, plant)
                    row["plant"] = plant_name
                    res["runs"].append(row)
    return res


def fr3_pose(seeds, reaches, out: Path, neurons, tracking: Tracking) -> dict:
    robot = RobotModel.builtin("fr3")
    prof = replace(robot_profile(robot), tracking=tracking)
    opts = NeuralOptions(neurons=neurons or prof.neurons, decode=prof.decode)
    cfg = prof.reach_config(reaches)
    res = {"build": {}, "runs": [], "tracking": tracking.to_dict()}
    for seed in seeds:
        comp, build_s = compiled_for(robot, prof, opts, "jt", "pose", out, seed)  # step 2
        res["build"] = {"pools": len(comp.pools), "neurons": int(comp.n_neurons), "build_s": build_s}
        for kind in ("analytical", "neural"):
            res["runs"].append(run_row(robot, kind, seed, cfg, prof, "jt", "pose", opts, comp, prof.plant))
    res["null_space"] = null_space_demo(robot, prof, min(seeds))
    return res


def null_space_demo(robot, prof, seed: int, swivel: float = 0.3) -> dict:
    """The second task: start the FR3 turned `swivel` rad along the pose task's one null-space
    direction (the elbow's swivel: the same hand pose to first order), reach once, and follow the
    swivel coordinate s = n(q) . (q - rest) (n the unit null vector of J6(q)), with the posture
    task and without it; the pose errors show whether the posture task disturbs the pose task."""
    rest = np.array(prof.posture.rest)
    n0 = np.linalg.svd(robot.pose_terms(rest)[2])[2][-1]
    cfg = replace(prof.reach_config(1), start_q=tuple(rest + swivel * n0))
    out = {"swivel_start_rad": swivel}
    for name, p in (("with posture", prof), ("without posture", replace(prof, posture=None))):
        r = run_law_reach(robot, "analytical", seed, cfg, p, law="jt", task="pose")
        t, q = r.log["t"], r.log["q"][:, 0]
        idx = np.arange(0, len(t), 50)
        sw = []
        for k in idx:
            n = np.linalg.svd(robot.pose_terms(q[k])[2])[2][-1]
            sw.append(float(np.sign(n @ n0) * n @ (q[k] - rest)))
        out[name] = {"t": t[idx], "swivel_rad": np.array(sw),
                     "position_rmse_m": float(np.linalg.norm(r.metrics["rmse_m"])),
                     "orientation_rmse_rad": r.metrics["orientation_rmse_rad"],
                     "swivel_end_of_reach_rad": sw[int(np.searchsorted(t[idx], cfg.reach_time))],
                     "swivel_end_rad": sw[-1]}
        print("null space", name, {k: v for k, v in out[name].items() if k not in ("t", "swivel_rad")}, flush=True)
    return out


def table_neurobot(res) -> list[dict]:
    rows = []
    kinds = [k for k in ("analytical", "neural") if any(r["controller"] == k for r in res["runs"])]
    for plant in sorted({r["plant"] for r in res["runs"]}):
        for kind in kinds:
            dev = {law: np.concatenate([r["path_deviation_max_m"] for r in res["runs"]
                                        if (r["plant"], r["controller"], r["law"]) == (plant, kind, law)])
                   for law in ("jt", "inertia")}
            rows.append({"plant": plant, "controller": kind, "reaches": len(dev["jt"]),
                         "dev_median_mm": {k: float(np.median(v) * 1e3) for k, v in dev.items()},
                         "dev_ratio_jt_over_inertia": float(np.median(dev["jt"]) / np.median(dev["inertia"]))})
        for law in ("jt", "inertia") if len(kinds) == 2 else ():
            an = {r["seed"]: r["rmse_norm_m"] for r in res["runs"]
                  if (r["plant"], r["controller"], r["law"]) == (plant, "analytical", law)}
            ne = {r["seed"]: r["rmse_norm_m"] for r in res["runs"]
                  if (r["plant"], r["controller"], r["law"]) == (plant, "neural", law)}
            rows.append({"plant": plant, "law": law,
                         "rmse_ratio_neural_over_analytical": float(np.median([ne[s] / an[s] for s in ne]))})
    return rows


def deviation_figure(nbs, out: Path) -> None:
    """deviation.png: per-reach maximum deviation, jt (red) against inertia (blue), one panel per
    (run condition, plant, controller) of the Neurobot runs `nbs` [(condition, results)]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(cond, nb, plant, kind) for cond, nb in nbs
              for plant, kind in sorted({(r["plant"], r["controller"]) for r in nb["runs"]})]
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, (cond, nb, plant, kind) in zip(axes.flat, panels):
        for law, c in (("jt", "tab:red"), ("inertia", "tab:blue")):
            d = np.concatenate([r["path_deviation_max_m"] for r in nb["runs"]
                                if (r["plant"], r["controller"], r["law"]) == (plant, kind, law)])
            ax.plot(np.arange(len(d)), np.asarray(d) * 1e3, "o", color=c, label=law, ms=3)
            ax.axhline(np.median(d) * 1e3, color=c, lw=1)
        ax.set_title(f"Neurobot {kind}, {plant} plant" + (f"\n{cond}" if cond else ""), fontsize=8)
        ax.set_xlabel("reach (seeds in turn)", fontsize=8)
        ax.set_ylabel("max deviation from the line (mm)", fontsize=8)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "deviation.png", dpi=120)
    plt.close(fig)


def figures(nb, fr, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if nb:
        deviation_figure([("", nb)], out)
    if fr:
        fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 7))
        seed = min(r["seed"] for r in fr["runs"])
        for r in fr["runs"]:
            if r["seed"] != seed:
                continue
            a1.plot(r["t"], r["pos_err_m"] * 1e2, lw=0.8, label=r["controller"])
            a2.plot(r["t"], r["orient_err_rad"], lw=0.8, label=r["controller"])
        a1.set_ylabel("|x_des - x| (cm)")
        a2.set_ylabel("orientation error (rad)")
        a2.set_xlabel("t (s)")
        on = [k for k, v in fr.get("tracking", {}).items() if v]
        a1.set_title(f"FR3 pose task (J^T law), seed {seed}, tracking {'+'.join(on) or 'none'}: "
                     "position and orientation error", fontsize=9)
        a1.legend(fontsize=8)
        ns = fr["null_space"]
        for k in ("with posture", "without posture"):
            a3.plot(ns[k]["t"], ns[k]["swivel_rad"], label=k)
        a3.axhline(0.0, color="k", lw=0.5)
        a3.set_ylabel("swivel from rest (rad)")
        a3.set_xlabel("t (s)")
        a3.set_title("second task: null-space posture, start swivelled (analytical, one reach)", fontsize=9)
        a3.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "fr3_pose.png", dpi=120)
        plt.close(fig)


def condition(doc: dict) -> str:
    """A run's reach time and tracking terms, from its arguments (older runs: 3 s, none)."""
    a = doc.get("args", {})
    return f"{a.get('reach_time', 3.0):g} s reaches, tracking {a.get('tracking') or 'none'}"


def combine(paths: list[Path], out: Path) -> None:
    """Tables over runs written by separate invocations: the FR3 pose table over runs made one
    seed each side by side (per seed analytical / neural, the medians over seeds and the
    ratios), and each Neurobot run's deviation table with its condition; deviation.png then
    holds every Neurobot run's panels."""
    docs = [json.loads(Path(p).read_text()) for p in paths]
    runs = [r for d in docs for r in d.get("fr3_pose", {}).get("runs", [])]
    if runs:
        seeds = sorted({r["seed"] for r in runs})
        get = {(r["seed"], r["controller"]): r for r in runs}
        print("FR3 pose task (J^T law), seeds", seeds, "-", condition(next(d for d in docs if "fr3_pose" in d)))
        for key, unit, scale in (("rmse_norm_m", "cm", 100.0), ("orientation_rmse_rad", "rad", 1.0)):
            an = [get[s, "analytical"][key] * scale for s in seeds]
            ne = [get[s, "neural"][key] * scale for s in seeds]
            print(f"  {key}: per seed analytical / neural " +
                  ", ".join(f"{a:.4g} / {n:.4g}" for a, n in zip(an, ne)) +
                  f"; medians {np.median(an):.4g} / {np.median(ne):.4g} {unit}; ratio per seed " +
                  ", ".join(f"{n / a:.2f}" for a, n in zip(an, ne)) + f", of medians {np.median(ne) / np.median(an):.2f}")
    nbs = [(condition(d), d["neurobot"]) for d in docs if "neurobot" in d]
    for cond, nb in nbs:
        print(f"Neurobot, {cond}: median per-reach max deviation (mm)")
        for row in table_neurobot(nb):
            if "controller" in row:
                dm = row["dev_median_mm"]
                print(f"  {row['plant']:8} {row['controller']:10} jt {dm['jt']:6.2f}  inertia {dm['inertia']:6.2f}"
                      f"  jt/inertia {row['dev_ratio_jt_over_inertia']:5.2f}  ({row['reaches']} reaches)")
    if nbs:
        deviation_figure(nbs, out)
        print(f"wrote {out}/deviation.png")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--combine", default=None, help="comma list of osc_law.json files: print their "
                    "tables (the FR3's over seeds), draw deviation.png of every Neurobot run into --out, stop")
    ap.add_argument("--parts", default="neurobot,fr3")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--reaches", type=int, default=10)
    ap.add_argument("--fr3-seeds", default=None, help="default --seeds")
    ap.add_argument("--fr3-reaches", type=int, default=None, help="default --reaches")
    ap.add_argument("--plants", default="default,ideal", help="default (the profile's) and/or ideal")
    ap.add_argument("--neurons", type=int, default=None, help="per pool; default the profile's")
    ap.add_argument("--tracking", default="", help="host terms in f*: velocity-ff,integral "
                    "(control.osc.Tracking); default none, the paper's f*")
    ap.add_argument("--reach-time", type=float, default=3.0, help="Neurobot's reach time (s)")
    ap.add_argument("--controllers", default="analytical,neural", help="Neurobot's controllers")
    ap.add_argument("--out", type=Path, default=Path("out/osc_law"))
    a = ap.parse_args()
    if a.combine:
        a.out.mkdir(parents=True, exist_ok=True)
        combine([Path(p) for p in a.combine.split(",")], a.out)
        return
    tracking = Tracking.parse(a.tracking)
    a.out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in a.seeds.split(",")]
    parts = a.parts.split(",")
    nb = (neurobot(seeds, a.reaches, a.plants.split(","), a.out, a.neurons, tracking, a.reach_time,
                   tuple(a.controllers.split(",")))
          if "neurobot" in parts else None)
    fr = (fr3_pose([int(s) for s in (a.fr3_seeds or a.seeds).split(",")], a.fr3_reaches or a.reaches,
                   a.out, a.neurons, tracking) if "fr3" in parts else None)
    doc = {"args": vars(a)}                                                      # step 3
    if nb:
        doc["neurobot"] = {"table": table_neurobot(nb), **nb}
        print("\nNeurobot: median per-reach max deviation from the straight line (mm)")
        for row in doc["neurobot"]["table"]:
            if "controller" in row:
                d = row["dev_median_mm"]
                print(f"  {row['plant']:8} {row['controller']:10} jt {d['jt']:6.2f}  inertia {d['inertia']:6.2f}"
                      f"  jt/inertia {row['dev_ratio_jt_over_inertia']:5.2f}  ({row['reaches']} reaches)")
            else:
                print(f"  {row['plant']:8} {row['law']:8} neural/analytical RMSE {row['rmse_ratio_neural_over_analytical']:.2f}")
        print("  networks:", nb["build"])
    if fr:
        an = [r for r in fr["runs"] if r["controller"] == "analytical"]
        ne = [r for r in fr["runs"] if r["controller"] == "neural"]
        ns = fr["null_space"]
        summ = {"position_rmse_m": {k: float(np.median([r["rmse_norm_m"] for r in v])) for k, v in
                                    (("analytical", an), ("neural", ne))},
                "orientation_rmse_rad": {k: float(np.median([r["orientation_rmse_rad"] for r in v])) for k, v in
                                         (("analytical", an), ("neural", ne))},
                "neurons": ne[0]["neurons"], "pools": ne[0]["pools"], "layers": ne[0]["layers"],
                "null_space": {k: {kk: vv for kk, vv in v.items() if kk not in ("t", "swivel_rad")}
                               for k, v in ns.items() if isinstance(v, dict)},
                "build": fr["build"]}
        summ["ratio"] = {k: summ[k]["neural"] / summ[k]["analytical"] for k in ("position_rmse_m", "orientation_rmse_rad")}
        doc["fr3_pose"] = {"summary": summ, **fr}
        print("\nFR3 pose task (J^T law):")
        print(f"  position RMSE  analytical {summ['position_rmse_m']['analytical'] * 100:.2f} cm  neural "
              f"{summ['position_rmse_m']['neural'] * 100:.2f} cm  ratio {summ['ratio']['position_rmse_m']:.2f}")
        print(f"  orientation RMSE analytical {summ['orientation_rmse_rad']['analytical']:.4f} rad  neural "
              f"{summ['orientation_rmse_rad']['neural']:.4f} rad  ratio {summ['ratio']['orientation_rmse_rad']:.2f}")
        print(f"  network: {summ['neurons']} neurons, {summ['pools']} pools, {summ['layers']} layers, "
              f"build {fr['build']['build_s']:.0f} s")
        for k, v in summ["null_space"].items():
            print(f"  second task, start swivelled {ns['swivel_start_rad']} rad, {k}: swivel at the end of the "
                  f"reach {v['swivel_end_of_reach_rad']:+.3f} rad, of the hold {v['swivel_end_rad']:+.3f} rad; "
                  f"position RMSE {v['position_rmse_m'] * 100:.2f} cm, orientation RMSE "
                  f"{v['orientation_rmse_rad']:.4f} rad (analytical)")
    figures(nb, fr, a.out)
    for part in ("neurobot", "fr3_pose"):  # the time series stay in the figures, not the JSON
        for r in doc.get(part, {}).get("runs", []):
            for k in ("t", "pos_err_m", "orient_err_rad"):
                r.pop(k, None)
    for v in doc.get("fr3_pose", {}).get("null_space", {}).values():
        if isinstance(v, dict):
            v.pop("t", None)
    (a.out / "osc_law.json").write_text(to_json(doc) + "\n")
    print(f"wrote {a.out}/osc_law.json, deviation.png, fr3_pose.png")


if __name__ == "__main__":
    main()
