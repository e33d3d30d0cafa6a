"""Network-alone speed of the spiking runtime: the 5 x 256 3-D controller, no physics.

For each neuron model and decoder mode, and for B = 1 and B = 100 robots, runs the fused
NeuralController kernel on constant inputs and prints neural steps per second, the wall time per
simulated millisecond and the real-time factor (simulated seconds per wall second, summed over
the robots for B > 1), as medians over repeats. Not a test: numbers, not pass/fail.

Runs compiled Neurobot controllers given as files (`spikeosc build`), else a synthetic network of
the same shape (5 pools x 256 neurons, 3-D, 2 decoded streams per pool, decoders fit by ridge
regression on the rate curves, so spike and decode traffic is realistic).

    .venv/bin/python benchmarks/bench_network.py [--quick] [--json out.json]
        [--qif-file nb_qif.npz] [--lif-file nb_lif.npz]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numba
import numpy as np

# The synthetic network of Neurobot's shape lives with the speed experiments (spikeosc bench).
from spikeosc.experiments.speed import synthetic
from spikeosc.nef.neurons import LIF, NeurogridQIF
from spikeosc.runtime import NeuralController


def build(model_name, n, files):
    """The compiled Neurobot controller from a file when given, else the synthetic network."""
    path = files.get(model_name)
    if path:
        from spikeosc.nef import CompiledController

        return CompiledController.load(path), f"neurobot:{path}"
    return synthetic(LIF() if model_name == "lif" else NeurogridQIF(), n), "synthetic"


def bench(compiled, B, dt, decode, sim_time, repeats, parallel=False):
    ctrl = NeuralController(compiled, batch=B, dt=dt, control_period=1e-3, decode=decode, seed=0,
                            parallel=parallel)
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.4, 0.4, (B, 3))
    f = rng.uniform(-4, 4, (B, 3))
    for _ in range(50):  # compile and settle
        ctrl(q, f)
    periods = int(round(sim_time / 1e-3))
    walls = []
    for _ in range(repeats):  # medians resist the other jobs on a shared 2-core machine
        t0 = time.perf_counter()
        for _ in range(periods):
            ctrl(q, f)
        walls.append(time.perf_counter() - t0)
    wall = float(np.median(walls))
    sim = periods * 1e-3
    return {
        "B": B, "dt": dt, "decode": decode, "neurons": ctrl.n_neurons,
        "neural_steps_per_s": periods * ctrl.n_sub / wall,
        "us_per_sim_ms": wall / periods * 1e6,
        "us_per_sim_ms_min": min(walls) / periods * 1e6,
        "real_time_factor": sim / wall,
        "robot_real_time_factor": B * sim / wall,
        "mean_rate_hz": float(ctrl.mean_rate().mean()),
        "parallel": ctrl.parallel,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json")
    ap.add_argument("--neurons", type=int, default=256)
    ap.add_argument("--qif-file", help="compiled controller (spikeosc build) with QIF pools")
    ap.add_argument("--lif-file", help="compiled controller with LIF pools")
    args = ap.parse_args()
    repeats = 3 if args.quick else 7
    rows = []
    for model in ("qif", "lif"):
        compiled, kind = build(model, args.neurons, {"qif": args.qif_file, "lif": args.lif_file})
        for dt in ((5e-4, 1e-3) if model == "lif" else (2.5e-4, 5e-4)):
            for decode in ("probabilistic", "quantized", "exact"):
                for B, par in ((1, False), (100, False), (100, True)):
                    if B == 100 and decode != "probabilistic":
                        continue
                    sim = 0.5 if B == 1 else 0.05
                    if args.quick:
                        sim /= 2
                    r = bench(compiled, B, dt, decode, sim, repeats, par)
                    r.update(model=model, network=kind)
                    rows.append(r)
                    print(f"{model:4s} dt={dt*1e3:5.2f}ms {decode:13s} B={B:<3d}{'p' if par else 's'} "
                          f"{r['neural_steps_per_s']:11.0f} steps/s  {r['us_per_sim_ms']:9.1f} us/sim-ms "
                          f"(min {r['us_per_sim_ms_min']:8.1f})  "
                          f"RTF {r['real_time_factor']:8.1f}  robots*RTF {r['robot_real_time_factor']:8.1f}  "
                          f"rate {r['mean_rate_hz']:.0f} Hz", flush=True)
    meta = {"load_avg": os.getloadavg(), "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "numba_threads": numba.config.NUMBA_NUM_THREADS, "numba": numba.__version__}
    print(json.dumps(meta))
    if args.json:
        with open(args.json + ".tmp", "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1)
        os.replace(args.json + ".tmp", args.json)


if __name__ == "__main__":
    main()
