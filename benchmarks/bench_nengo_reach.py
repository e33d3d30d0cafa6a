"""Reaching RMSE with the controller stepped by Nengo (NengoController) versus our runtime.

Same compiled LIF controller, same goals (reach seeds), same plant; per-reach RMSE (norm over
x, y, z) pooled over seeds, median and bootstrapped 95 % CI (experiments.sweep.median_ci).
Rows: nengo (dt 1 ms, float decoders, Lowpass 10 ms, one step synapse delay); runtime-matched
(NeuralController with the same signal path: dt 1 ms, decode exact, latency = dt, no USB
batching); runtime-default (the hardware path: dt 0.25 ms, 8-bit probabilistic decoders, 2 ms
latency, 1 ms USB); analytical.

    .venv/bin/python benchmarks/bench_nengo_reach.py --neurons 128 --seeds 0 1 2 --reaches 10
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from spikeosc.control.trajectory import ReachConfig
from spikeosc.control.osc import AnalyticalController
from spikeosc.experiments.reach import run_reach
from spikeosc.experiments.sweep import median_ci
from spikeosc.robots import RobotModel


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--neurons", type=int, default=128)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--reaches", type=int, default=10)
    ap.add_argument("--build-seed", type=int, default=0)
    ap.add_argument("--tuning", default="measured")
    ap.add_argument("--controller-file", default=None)
    ap.add_argument("--out", default=None, help="write the per-reach RMSEs and summary as JSON")
    args = ap.parse_args()

    from spikeosc.factor import factor_robot
    from spikeosc.interop.nengo import NengoController, matching_runtime_kwargs
    from spikeosc.nef import CompiledController, compile_controller
    from spikeosc.runtime import NeuralController

    robot = RobotModel.builtin("neurobot")
    t0 = time.perf_counter()
    if args.controller_file:
        comp = CompiledController.load(args.controller_file)
    else:
        comp = compile_controller(factor_robot(robot), neurons=args.neurons, neuron="lif",
                                  encoders="basis-pursuit", tuning=args.tuning, seed=args.build_seed)
    print(f"controller: {comp.n_neurons} lif neurons ({time.perf_counter() - t0:.1f} s)", flush=True)

    makers = {
        "nengo": lambda s: NengoController(comp, dt=1e-3, control_period=1e-3, filter_tau=0.01, seed=s),
        "runtime-matched": lambda s: NeuralController(comp, dt=1e-3, seed=s, filter_tau=0.01,
                                                      **matching_runtime_kwargs(1e-3)),
        "runtime-default": lambda s: NeuralController(comp, seed=s),
        "analytical": lambda s: AnalyticalController(robot),
    }
    cfg = ReachConfig(n_reaches=args.reaches)
    per = {k: [] for k in makers}
    for seed in args.seeds:
        for name, make in makers.items():
            t1 = time.perf_counter()
            res = run_reach(robot, make(seed), name, seed, reach=cfg)
            r = np.linalg.norm(np.asarray(res.metrics["per_reach_rmse_m"]), axis=1)
            per[name] += r.tolist()
            print(f"seed {seed} {name:16s} median per-reach RMSE {1e3 * np.median(r):6.2f} mm "
                  f"({time.perf_counter() - t1:.1f} s wall)", flush=True)
    summary = {}
    for name, vals in per.items():
        med, lo, hi = median_ci(np.asarray(vals)[:, None])
        summary[name] = {"median_mm": 1e3 * float(med[0]), "ci_low_mm": 1e3 * float(lo[0]),
                         "ci_high_mm": 1e3 * float(hi[0]), "reaches": len(vals)}
        print(f"{name:16s} median {summary[name]['median_mm']:6.2f} mm  95% CI "
              f"[{summary[name]['ci_low_mm']:.2f}, {summary[name]['ci_high_mm']:.2f}]  n={len(vals)}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"args": vars(args), "per_reach_rmse_m": per, "summary": summary}, fh, indent=1)


if __name__ == "__main__":
    main()
