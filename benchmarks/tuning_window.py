"""How short can the measured-tuning window be? Decoders fit on short-window rates, scored on
long-window ("true") rates at held-out points.

    .venv/bin/python benchmarks/tuning_window.py --controller-file nb.npz [more.npz ...]
        [--pools 0 2] [--windows 0.04 0.03 0.025 0.02 0.015] [--truth 1.0] [--json FILE]

For each pool of a compiled controller (its neurons, encoders and mesh):
  1. The truth: the pool's rates measured over `--truth` seconds (after a 20 ms settle) on the
     mesh and at 300 random held-out points of the domain.
  2. For each window: the rates measured over the window alone (no settle, the build's
     method), the ridge chosen as the build chooses it (`choose_reg`, 0.3 s spike-noise
     averaging), the decoders solved, and their RMSE (% of each output's range) when they decode
     the TRUE held-out rates. Also the rms difference of the rates from the truth.
  3. The same for decoders fit on the truth itself (the floor set by the mesh and the
     neurons), and for each file's own decoders as built (files with the same neurons, e.g.
     one seed built before and after a change of the tuning method; the first file's neurons
     are the ones measured).
Numbers, not pass/fail.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> None:
    from spikeosc.nef.compile import decode_error_pct, pool_function
    from spikeosc.nef.compiled import CompiledController
    from spikeosc.nef.neurons import model_from_config
    from spikeosc.nef.solvers import LstsqL2, choose_reg
    from spikeosc.nef.tuning import measured_rates, pool_drive

    ap = argparse.ArgumentParser()
    ap.add_argument("--controller-file", required=True, nargs="+")
    ap.add_argument("--pools", type=int, nargs="+", default=[0])
    ap.add_argument("--windows", type=float, nargs="+", default=[0.04, 0.03, 0.025, 0.02, 0.015])
    ap.add_argument("--truth", type=float, default=1.0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    files = [CompiledController.load(f) for f in a.controller_file]
    c = files[0]
    for f, other in zip(a.controller_file[1:], files[1:]):
        if any(not np.array_equal(p.encoders, q.encoders) for p, q in zip(c.pools, other.pools)):
            raise SystemExit(f"{f} has other neurons than {a.controller_file[0]}; compare builds of one seed")
    rows = []
    for k in a.pools:
        p = c.pools[k]
        model = model_from_config(p.neuron, p.neuron_config)
        f = pool_function(p.domain, p.functions)

        def raw(s):
            return p.lo + (s + 1.0) * 0.5 * (p.hi - p.lo)

        S = p.mesh
        S_test = np.random.default_rng(123).uniform(-1.0, 1.0, size=(300, S.shape[1]))
        Y, Y_test = f(raw(S)), f(raw(S_test))
        U, U_test = pool_drive(model, p.encoders, S), pool_drive(model, p.encoders, S_test)
        t0 = time.perf_counter()
        A_true = measured_rates(model, p.params, U, t_settle=0.02, t_window=a.truth, seed=7)
        A_test = measured_rates(model, p.params, U_test, t_settle=0.02, t_window=a.truth, seed=8)
        print(f"pool {k}: truth ({a.truth} s) in {time.perf_counter() - t0:.1f} s; "
              f"{np.mean(A_true == 0):.2f} of the mesh rates are 0, max {A_true.max():.0f} Hz", flush=True)

        def score(A, what, wall=None, dec=None):
            reg = float("nan")
            if dec is None:
                reg, _ = choose_reg(A, Y, rng=np.random.default_rng(5), noise_t_avg=0.3)
                dec = LstsqL2(reg=reg)(A, Y)
            err = decode_error_pct(A_test @ dec, Y_test, p.function_ranges)
            row = {"pool": k, "what": what, "reg": reg, "err_pct": [float(e) for e in err],
                   "err_mean": float(err.mean()), "rms_rate_diff_hz": float(np.sqrt(np.mean((A - A_true) ** 2))),
                   "silent": int(np.sum(~np.any(A > 0, axis=0))), "wall_s": wall}
            rows.append(row)
            print(f"  {what:24s} rates rms {row['rms_rate_diff_hz']:6.2f} Hz from the truth, reg {reg:.0e}, "
                  f"silent {row['silent']:3d}, held-out error on true rates {np.round(err, 3)} "
                  f"(mean {err.mean():.3f}) %" + ("" if wall is None else f", {wall:.2f} s"), flush=True)

        score(A_true, f"truth {a.truth:g} s")
        for f, other in zip(a.controller_file, files):
            q = other.pools[k]
            score(q.rates, f"{os.path.basename(f)} as built", dec=q.decoders)
        for w in a.windows:
            t0 = time.perf_counter()
            A = measured_rates(model, p.params, U, t_settle=0.0, t_window=w, seed=21)
            score(A, f"window {w * 1e3:g} ms", time.perf_counter() - t0)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"rows": rows, "load_avg": os.getloadavg()}, fh, indent=1)


if __name__ == "__main__":
    main()
