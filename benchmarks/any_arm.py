"""Any-arm benchmark (issue 12): neural vs analytical reaching on the FR3, the UR5e-class arm and
Neurobot, with each arm's profile (gains, domain, posture task), same goals for both controllers.

    python benchmarks/any_arm.py --arms fr3,ur5e --seeds 0,1,2 --reaches 10 --out out/any_arm
    python benchmarks/any_arm.py --arms fr3 --seeds 0 --pattern rne      # the RNE layering

Prints, per arm: pools, layers, neurons, build time, and medians over seeds of the per-axis RMSE
of each controller, their ratio, the median per-reach RMSE, divergence, joint offsets; writes
any_arm.json. Controllers are built once per arm (seed 0) and cached in --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from spikeosc.control.osc import AnalyticalController
from spikeosc.experiments.io import to_json
from spikeosc.experiments.neural import NeuralOptions, controller_for, make_runtime
from spikeosc.experiments.reach import run_reach
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile


def run_arm(name: str, seeds: list[int], reaches: int, out: Path, neurons: int | None,
            pattern: str = "force-last") -> dict:
    robot = RobotModel.builtin(name)
    prof = robot_profile(robot)
    neurons = neurons or prof.neurons
    opts = NeuralOptions(neurons=neurons, decode=prof.decode)
    # experiments.neural.controller_for's cache in OUT (keyed by every build setting and the model)
    src = controller_for(robot, opts, 0, cache_dir=out, profile=prof, pattern=pattern)
    comp = src.compiled
    build_s = src.build_s if src.built else comp.build_time_s
    row = {"arm": name, "pattern": pattern, "pools": len(comp.pools), "neurons": comp.n_neurons,
           "max_pool_dim": max(len(p.domain) for p in comp.pools), "build_s": build_s,
           "decode": prof.decode, "gains": prof.gains.to_dict(), "runs": []}
    for seed in seeds:
        cfg = prof.reach_config(reaches)
        for kind in ("analytical", "neural"):
            ctrl = AnalyticalController(robot) if kind == "analytical" else make_runtime(comp, opts, seed)
            t0 = time.perf_counter()
            try:
                r = run_reach(robot, ctrl, kind, seed, reach=cfg, plant=prof.plant, profile=prof,
                              reference=AnalyticalController(robot) if kind == "neural" else None)
                m = r.metrics
                per = np.linalg.norm(m["per_reach_rmse_m"], axis=1)
                run = {"seed": seed, "controller": kind, "rmse_m": m["rmse_m"],
                       "per_reach_rmse_norm_m": per, "hold_offset_m": m["hold_offset_m"],
                       "max_joint_offset_deg": m.get("max_joint_offset_deg"),
                       "clip": m["force_clip_fraction"], "diverged": bool(m["max_error_m"] > 0.2),
                       "wall_s": time.perf_counter() - t0}
                if kind == "neural":
                    run["layers"] = int(ctrl.n_layers)
                    run["torque_error"] = m["torque_error"]
                    run["input_saturation_fraction"] = m["input_saturation_fraction"]
            except Exception as exc:  # a diverged run is a result, not a crash of the benchmark
                run = {"seed": seed, "controller": kind, "error": str(exc), "diverged": True}
            row["runs"].append(run)
            print(name, seed, kind, {k: v for k, v in run.items() if k in ("rmse_m", "diverged", "wall_s", "error")},
                  flush=True)
    ok = [r for r in row["runs"] if "rmse_m" in r]
    an = np.array([r["rmse_m"] for r in ok if r["controller"] == "analytical"])
    ne = np.array([r["rmse_m"] for r in ok if r["controller"] == "neural"])
    if len(an) and len(ne):
        row["ratio_per_axis"] = np.median(ne / an[: len(ne)], axis=0)
        row["median_per_reach_rmse_m"] = {
            k: float(np.median(np.concatenate([r["per_reach_rmse_norm_m"] for r in ok if r["controller"] == k])))
            for k in ("analytical", "neural")}
    row["layers"] = next((r["layers"] for r in ok if "layers" in r), None)
    row["diverged"] = any(r["diverged"] for r in row["runs"])
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arms", default="fr3,ur5e")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--reaches", type=int, default=10)
    ap.add_argument("--neurons", type=int, default=None, help="per pool; default the profile's")
    ap.add_argument("--out", type=Path, default=Path("out/any_arm"))
    ap.add_argument("--pattern", default="force-last", help="layering: force-last or rne")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    rows = [run_arm(name, [int(s) for s in a.seeds.split(",")], a.reaches, a.out, a.neurons, a.pattern)
            for name in a.arms.split(",")]
    print(f"\n{'arm':8} {'pools':>5} {'layers':>6} {'neurons':>7} {'build s':>7}  ratio x/y/z        "
          f"per-reach RMSE an/neural (cm)  diverged")
    for r in rows:
        ratio = "/".join(f"{v:.2f}" for v in r.get("ratio_per_axis", [np.nan] * 3))
        pr = r.get("median_per_reach_rmse_m", {})
        print(f"{r['arm']:8} {r['pools']:5d} {str(r['layers']):>6} {r['neurons']:7d} {r['build_s']:7.1f}  "
              f"{ratio:18} {100 * pr.get('analytical', np.nan):.2f} / {100 * pr.get('neural', np.nan):.2f}"
              f"               {r['diverged']}")
    (a.out / f"any_arm_{a.pattern}_{a.neurons or 'profile'}.json").write_text(to_json({"rows": rows}) + "\n")


if __name__ == "__main__":
    main()
