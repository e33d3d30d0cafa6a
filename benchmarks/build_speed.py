"""Build time of the default Neurobot controller (issue 13's build row), two source trees side by
side: `build_neurobot(neurons=256, neuron="qif", seed=0)`, what `spikeosc bench --only build` times.

    python benchmarks/build_speed.py --src /path/to/other/src src [--rounds 3] [--builds 3]
        [--threads N] [--seed 0]

Steps:
  1. For each round, for each tree in the order given: a fresh process with that tree on its
     PYTHONPATH (NUMBA_NUM_THREADS=N with --threads) builds once to warm up (Numba caches,
     sympy) and then `builds` times, each timed by wall clock and by process CPU time (all
     threads), with the per-pool step times the build records (select, tuning, test).
  2. Per tree: the medians over every timed build of every round; then each tree's median wall
     and CPU over the first tree's, and the load averages seen. Alternating trees in fresh
     processes spreads a shared machine's load over both.
The trees must build the same controller: the script says so if their decoders differ.
Numbers, not pass/fail.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

import numpy as np


def child(builds: int, seed: int) -> None:
    from spikeosc.nef.compile import build_neurobot

    build_neurobot(neurons=256, neuron="qif", seed=seed)  # warm-up
    rows = []
    for _ in range(builds):
        t0, c0 = time.perf_counter(), time.process_time()
        c = build_neurobot(neurons=256, neuron="qif", seed=seed)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        info = [p.info for p in c.pools]
        rows.append({"wall": wall, "cpu": cpu,
                     "measure": sum(i["time_tuning_s"] + i["time_test_s"] for i in info),
                     "select": sum(i["time_select_s"] for i in info)})
    h = hashlib.sha256()
    for p in c.pools:
        for a in (p.decoders, p.rates, p.encoders):
            h.update(np.ascontiguousarray(a).tobytes())
    print(json.dumps({"rows": rows, "digest": h.hexdigest()[:16], "load": os.getloadavg()}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", nargs="+", required=True, help="source trees (each a folder holding spikeosc/)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--builds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.builds, a.seed)
        return
    for s in a.src:
        if not os.path.isdir(os.path.join(s, "spikeosc")):
            raise SystemExit(f"--src {s}: no spikeosc package there")
    env = dict(os.environ)
    if a.threads is not None:
        env["NUMBA_NUM_THREADS"] = str(a.threads)
    res = {s: {"rows": [], "digests": set()} for s in a.src}
    loads = []
    for r in range(a.rounds):
        for s in a.src:
            out = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", "--src", s,
                                  "--builds", str(a.builds), "--seed", str(a.seed)],
                                 env={**env, "PYTHONPATH": os.path.abspath(s)},
                                 capture_output=True, text=True, check=True)
            d = json.loads(out.stdout.strip().splitlines()[-1])
            res[s]["rows"] += d["rows"]
            res[s]["digests"].add(d["digest"])
            loads.append(round(d["load"][0], 2))
    base = None
    for s in a.src:
        rows = res[s]["rows"]
        med = {k: float(np.median([x[k] for x in rows])) for k in ("wall", "cpu", "measure", "select")}
        base = base or med
        print(f"{s}: wall {med['wall']:.3f} s (min {min(x['wall'] for x in rows):.3f}, n {len(rows)}), "
              f"cpu {med['cpu']:.3f} s, measuring {med['measure']:.3f} s, select {med['select']:.3f} s; "
              f"/ first tree: wall {med['wall'] / base['wall']:.3f}, cpu {med['cpu'] / base['cpu']:.3f}; "
              f"controller {'/'.join(sorted(res[s]['digests']))}")
    if len({d for s in a.src for d in res[s]["digests"]}) > 1:
        print("the trees build different controllers")
    print(f"load averages (1 min) after each process: {loads}; threads {a.threads or 'default'}")


if __name__ == "__main__":
    main()
