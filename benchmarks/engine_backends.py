"""The engine's two backends side by side (issue 13): Neurobot reaching, analytical and neural,
real-time factor of the Python backend (run_loop) and the compiled one, and the analytical loop's
cost beside MuJoCo physics alone.

    PYTHONPATH=src python benchmarks/engine_backends.py [--reaches 2] [--repeats 3]
        [--controller-file neurobot_qif_256.npz] [--physics-repeats 15]

Each row: the median wall time of `repeats` runs after one warm-up run (compiles, or loads the
Numba cache), the real-time factor (simulated / wall seconds) and the reach RMSE, which must be
the same for both backends (they agree bit for bit: tests/test_engine.py). Without
--controller-file the neural controller is built (build_neurobot, 256 QIF per pool, seed 0).
Then `spikeosc.engine.timing.physics_vs_loop` on Neurobot's default plant. Numbers, not pass/fail.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reaches", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--controller-file", default=None)
    ap.add_argument("--physics-repeats", type=int, default=15)
    args = ap.parse_args()

    from spikeosc import engine
    from spikeosc.control.osc import AnalyticalController, Gains, TaskPD
    from spikeosc.control.trajectory import ReachConfig, make_reach_trajectory
    from spikeosc.engine.timing import physics_vs_loop
    from spikeosc.experiments.metrics import reach_metrics
    from spikeosc.robots.model import RobotModel
    from spikeosc.runtime import NeuralController
    from spikeosc.sim.plant import Plant, PlantConfig

    robot = RobotModel.builtin("neurobot")
    if args.controller_file:
        from spikeosc.nef.compiled import CompiledController

        comp = CompiledController.load(args.controller_file)
    else:
        from spikeosc.nef.compile import build_neurobot

        comp = build_neurobot(neurons=256, neuron="qif", seed=0)
    traj = make_reach_trajectory(robot, ReachConfig(n_reaches=args.reaches), np.random.default_rng(0))
    makers = {"analytical": lambda: AnalyticalController(robot),
              "neural qif 256": lambda: NeuralController(comp, batch=1, seed=0)}
    print(f"Neurobot, {args.reaches} reaches ({traj.duration:.0f} s), default plant, median of "
          f"{args.repeats}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for name, make in makers.items():
        walls = {}
        for backend in ("python", "compiled"):
            w = []
            for r in range(args.repeats + 1):
                ep = engine.Episode(Plant(robot, PlantConfig()), make(), TaskPD(Gains()), traj.duration,
                                    np.zeros(3), target=traj, reference=AnalyticalController(robot))
                t0 = time.perf_counter()
                log = engine.run(ep, backend=backend)
                if r:
                    w.append(time.perf_counter() - t0)
            walls[backend] = float(np.median(w))
            rmse = reach_metrics(log, traj)["rmse_m"]
            print(f"  {name:15s} {backend:8s} {traj.duration / walls[backend]:7.1f}x real time "
                  f"(wall {walls[backend]:.3f} s)  RMSE {np.round(np.asarray(rmse) * 1e3, 3).tolist()} mm",
                  flush=True)
        print(f"  {name:15s} compiled / python: {walls['python'] / walls['compiled']:.1f}x faster")
    r = physics_vs_loop(robot, PlantConfig(), sim_s=2.0, repeats=args.physics_repeats)
    print(f"analytical loop vs MuJoCo alone, {r['sim_s']:g} s, median of {r['repeats']}: "
          f"loop {r['loop_s'] * 1e3:.1f} ms, physics {r['physics_s'] * 1e3:.1f} ms, ratio {r['ratio']:.2f} "
          f"(of the fastest runs {r['ratio_of_minima']:.2f})")


if __name__ == "__main__":
    main()
