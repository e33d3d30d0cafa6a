"""Decode error of the Neurobot controller vs pool size and encoder choice, and build timings.

    .venv/bin/python benchmarks/bench_encoders.py [--neurons 64 128 256] [--seeds 0] [--json FILE]

For each pool size and encoder method it compiles the whole controller (Neurogrid QIF, measured
tuning through the spiking input path) and prints each sub-function's held-out static RMSE (% of
its range, 300 random points per pool, rates measured the same way), the build time and the time
spent in measured tuning (mesh only, and mesh + held-out points). Numbers, not pass/fail.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numba
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--neurons", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--encoders", nargs="+", default=["random", "basis-pursuit"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--source", choices=["factor", "table1"], default="factor")
    ap.add_argument("--json", default=None)
    ap.add_argument("--robustness", default=None, metavar="FILE",
                    help="only re-measure a compiled file's held-out error at other dt / input modes")
    ap.add_argument("--timing-repeats", type=int, default=3,
                    help="repeats of the 5 x 256 measured-tuning timing (min is reported)")
    args = ap.parse_args()

    from spikeosc.nef.compile import compile_controller

    if args.robustness:
        robustness(args.robustness)
        return

    if args.source == "factor":
        from spikeosc.factor import factor_robot
        from spikeosc.robots import RobotModel

        fac = factor_robot(RobotModel.builtin("neurobot"))
    else:
        from spikeosc.nef.paper import table1

        fac = table1()
    # warm the numba kernels so the first build's timing is not compile time
    compile_controller(fac, neurons=8, n_mesh=3, n_test=5)
    load = os.getloadavg()[0]
    print(f"numba threads {numba.get_num_threads()}, cpus {os.cpu_count()}, load {load:.2f}")
    rows = []
    for n in args.neurons:
        for enc in args.encoders:
            for seed in args.seeds:
                t0 = time.perf_counter()
                c = compile_controller(fac, neurons=n, encoders=enc, seed=seed)
                wall = time.perf_counter() - t0
                tune = sum(p.info["time_tuning_s"] for p in c.pools)
                test = sum(p.info["time_test_s"] for p in c.pools)
                sel = sum(p.info["time_select_s"] for p in c.pools)
                errs = {f"pool{i}:{o}": float(e) for i, p in enumerate(c.pools)
                        for o, e in zip(p.outputs, p.decode_error)}
                rows.append({"neurons": n, "encoders": enc, "seed": seed, "build_s": wall,
                             "tuning_mesh_s": tune, "tuning_test_s": test, "select_s": sel,
                             "max_err": max(errs.values()), "mean_err": float(np.mean(list(errs.values()))),
                             "errors": errs,
                             "silent": [p.info["silent"] for p in c.pools],
                             "reg": [p.info["reg"] for p in c.pools]})
                r = rows[-1]
                print(f"N={n:4d} {enc:14s} seed {seed}: max {r['max_err']:.2f}% mean {r['mean_err']:.2f}%  "
                      f"build {wall:.2f} s (select {sel:.2f}, tuning mesh {tune:.2f}, held-out {test:.2f})  "
                      f"silent {r['silent']}")
                for i, p in enumerate(c.pools):
                    cells = "  ".join(f"{o} {e:5.2f}%" for o, e in zip(p.outputs, p.decode_error))
                    print(f"      pool {i} {{{', '.join(p.domain)}}}: {cells}   reg {p.info['reg']:.0e}")
    # measured tuning alone for the paper's controller (5 pools x 256 neurons x 10^3 mesh points)
    from spikeosc.nef.tuning import measured_rates, pool_drive

    c = compile_controller(fac, neurons=256, tuning="analytic", n_test=10)
    walls, cpus = [], []
    for _ in range(args.timing_repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for p in c.pools:
            m = p.model()
            measured_rates(m, p.params, pool_drive(m, p.encoders, p.mesh))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    steps = sum(p.mesh.shape[0] * p.n_neurons for p in c.pools) * 180
    print(f"measured tuning 5 x 256 x 1000 points: wall min {min(walls):.2f} s (all {np.round(walls, 2)}), "
          f"cpu {min(cpus):.2f} s = {1e9 * min(cpus) / steps:.1f} ns per neuron-step, "
          f"load {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


def robustness(path: str) -> None:
    """Decoders fit at build time, scored on fresh held-out points measured other ways."""
    from spikeosc.nef.compile import pool_function, decode_error_pct
    from spikeosc.nef.compiled import CompiledController
    from spikeosc.nef.tuning import measured_rates, pool_drive

    c = CompiledController.load(path)
    cases = [("dt 0.5 ms", dict(dt=5e-4)), ("dt 0.25 ms", dict(dt=2.5e-4)), ("dt 0.1 ms", dict(dt=1e-4)),
             ("poisson input", dict(input_mode="poisson")), ("1 s window", dict(t_window=1.0))]
    print("held-out RMSE % of range; columns:", " | ".join(n for n, _ in cases), "| closed form")
    rng = np.random.default_rng(99)
    for i, p in enumerate(c.pools):
        m = p.model()
        f = pool_function(p.domain, p.functions)
        S = rng.uniform(-1, 1, (300, p.dim))
        Y = f(p.unscale(S))
        U = pool_drive(m, p.encoders, S)
        cells = []
        for _, kw in cases:
            A = measured_rates(m, p.params, U, seed=5, **kw)
            cells.append(decode_error_pct(A @ p.decoders, Y, p.function_ranges))
        cells.append(decode_error_pct(m.rates(U, p.params) @ p.decoders, Y, p.function_ranges))
        print(f"pool {i} {{{', '.join(p.domain)}}}: " + " | ".join(
            " ".join(f"{e:.2f}" for e in cell) for cell in cells))


if __name__ == "__main__":
    main()
