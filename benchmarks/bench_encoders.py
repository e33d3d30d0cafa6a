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
    args = ap.parse_args()

    from spikeosc.nef.compile import compile_controller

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
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
