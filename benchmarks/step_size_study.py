"""Step-size study for the neural runtime: does halving the neural dt change reaching error?

Runs the reaching task with the same compiled controller (256 QIF neurons per pool by default)
at dt and dt/2 over several seeds (each seed: its own goals and spike randomness) and prints
the per-reach RMSE medians with bootstrapped 95 % CIs side by side, plus the paired differences.

    .venv/bin/python benchmarks/step_size_study.py --reaches 6 --seeds 0,1,2
"""

from __future__ import annotations

import argparse

import numpy as np

from spikeosc.control.osc import AnalyticalController
from spikeosc.control.trajectory import ReachConfig
from spikeosc.experiments.neural import NeuralOptions, compile_for, make_runtime
from spikeosc.experiments.reach import run_reach
from spikeosc.experiments.sweep import median_ci
from spikeosc.robots import RobotModel


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reaches", type=int, default=6)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--neurons", type=int, default=256)
    ap.add_argument("--dt", type=float, default=None, help="base neural dt (default: the runtime's)")
    ap.add_argument("--filter-tau", type=float, default=None, help="host filter (default: the runtime's)")
    args = ap.parse_args()
    robot = RobotModel.builtin()
    seeds = [int(s) for s in args.seeds.split(",")]
    compiled = compile_for(robot, NeuralOptions(neurons=args.neurons), seed=0)
    from spikeosc.runtime.controller import DEFAULT_DT

    base = args.dt or DEFAULT_DT
    per = {}
    for dt in (base, base / 2):
        rows = []
        for s in seeds:
            ctrl = make_runtime(compiled, NeuralOptions(neurons=args.neurons, dt=dt, filter_tau=args.filter_tau), seed=s)
            res = run_reach(robot, ctrl, "neural", s, reach=ReachConfig(n_reaches=args.reaches),
                            reference=AnalyticalController(robot))
            rows.append(res.metrics["per_reach_rmse_m"])
            print(f"dt {dt * 1e3:.4f} ms seed {s}: RMSE {np.round(res.metrics['rmse_m'] * 1e3, 2)} mm, "
                  f"network {res.metrics['controller_real_time_factor']:.1f}x real time", flush=True)
        per[dt] = np.concatenate(rows)
    for dt, arr in per.items():
        med, lo, hi = median_ci(arr)
        print(f"dt = {dt * 1e3:.4f} ms: per-reach RMSE median (mm) {np.round(med * 1e3, 2)} "
              f"CI [{np.round(lo * 1e3, 2)}, {np.round(hi * 1e3, 2)}]")
    a, b = per[base], per[base / 2]
    med, lo, hi = median_ci(b - a)
    print(f"paired difference (dt/2 - dt), mm: median {np.round(med * 1e3, 2)} CI [{np.round(lo * 1e3, 2)}, {np.round(hi * 1e3, 2)}]")


if __name__ == "__main__":
    main()
