"""The QIF network's two runtime precisions, exact and fast, side by side in ONE process.

    python benchmarks/qif_precision_ab.py [--chunks 21] [--B 100] [--rounds 4]
        [--controller FILE | --cache DIR] [--skip network,loop1,threads] [--neuron qif]

The paper's Neurobot network (5 x 256, seed 0; built once into --cache, default /tmp/qifcache,
by `experiments.neural.controller_for`), dt 0.5 ms (LIF: 1 ms), probabilistic decode.

  1. network: one NeuralController per precision, B robots held at random (q, f) as in
     `spikeosc bench --only network`, 50 warm-up periods; chunks of 10 control periods, the
     precisions taking turns (each first in every other round), thread CPU time; median us
     per robot-step (one robot, one 1 ms period), and the spike counts and largest state
     difference of the two at the end;
  2. loop1: the closed loop on the engine's compiled backend, one thread
     (`speed._loop_case`, B robots, 0.2 s per run, 3 runs a case), --rounds rounds taking turns;
  3. threads: the same on Numba's threads (0.5 s per run), the bench's "Neurobots in real time"
     case, wall clock.
Prints medians, fast / exact ratios and the load averages seen. Numbers, not pass/fail.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, default=21)
    ap.add_argument("--B", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--controller", default=None, help="a compiled Neurobot file (else the cache's)")
    ap.add_argument("--cache", default="/tmp/qifcache")
    ap.add_argument("--skip", default="", help="comma list of network, loop1, threads")
    ap.add_argument("--neuron", default="qif", choices=("qif", "lif"))
    a = ap.parse_args()
    import numba

    from spikeosc.experiments.neural import NeuralOptions, controller_for
    from spikeosc.experiments.speed import _loop_case
    from spikeosc.robots.model import RobotModel
    from spikeosc.runtime import NeuralController

    robot = RobotModel.builtin("neurobot")
    src = controller_for(robot, NeuralOptions(neuron=a.neuron), 0, file=a.controller,
                         cache_dir=None if a.controller else Path(a.cache))
    comp, B, dt = src.compiled, a.B, 5e-4 if a.neuron == "qif" else 1e-3
    skip = set(filter(None, a.skip.split(",")))
    loads = [os.getloadavg()[0]]
    print(f"{a.neuron} dt {dt * 1e3:g} ms, B = {B}, {numba.get_num_threads()} Numba threads")

    if "network" not in skip:  # 1.
        rng = np.random.default_rng(1)
        q, f = rng.uniform(-0.4, 0.4, (B, 3)), rng.uniform(-4, 4, (B, 3))
        ctl = {p: NeuralController(comp, batch=B, dt=dt, control_period=1e-3, seed=0, precision=p)
               for p in ("exact", "fast")}
        for c in ctl.values():
            for _ in range(50):
                c(q, f)
        us = {p: [] for p in ctl}
        for k in range(a.chunks):
            for p in (("exact", "fast") if k % 2 == 0 else ("fast", "exact")):
                t0 = time.thread_time()
                for _ in range(10):
                    ctl[p](q, f)
                us[p].append((time.thread_time() - t0) / 10 / B * 1e6)
        loads.append(os.getloadavg()[0])
        me, mf = np.median(us["exact"]), np.median(us["fast"])
        dS = float(np.abs(ctl["exact"]._S - ctl["fast"]._S).max())
        print(f"network alone, us per robot-step (CPU): exact {me:.2f}, fast {mf:.2f}, x {mf / me:.3f}; "
              f"spikes {ctl['exact'].spike_counts.sum():.0f} / {ctl['fast'].spike_counts.sum():.0f}, "
              f"largest state difference {dS:.2e}")

    for case, parallel, sim_s in (("loop1", False, 0.2), ("threads", True, 0.5)):  # 2., 3.
        if case in skip:
            continue
        res = {"exact": [], "fast": []}
        for k in range(a.rounds):
            for p in (("exact", "fast") if k % 2 == 0 else ("fast", "exact")):
                res[p].append(_loop_case(robot, comp, dt, B, sim_s, 3, parallel=parallel,
                                         precision=p)["us_per_robot_step"])
        loads.append(os.getloadavg()[0])
        me, mf = np.median(res["exact"]), np.median(res["fast"])
        what = "one thread" if not parallel else f"robots on {numba.get_num_threads()} threads"
        # robots in real time = B * sim_s / wall = 1000 / (us per robot-step)
        print(f"closed loop, {what}, us per robot-step (wall): exact {me:.2f} ({1e3 / me:.1f} robots "
              f"in real time), fast {mf:.2f} ({1e3 / mf:.1f}), x {mf / me:.3f}; fastest runs "
              f"{min(res['exact']):.2f} / {min(res['fast']):.2f}; runs exact "
              f"{np.round(res['exact'], 1)}, fast {np.round(res['fast'], 1)}")
    print("load averages seen:", " ".join(f"{x:.2f}" for x in loads))


if __name__ == "__main__":
    main()
