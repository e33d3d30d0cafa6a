"""Stage 1 of `spikeosc reproduce`: Table I, derived from the robot model and compared term by term
with the table as printed (pool 4's misprint, cos(q1) for cos(q2) in Gamma_2, flagged).
"""

from __future__ import annotations

import math
import time

import numpy as np

from spikeosc.experiments.report.common import Run, cmp, table
from spikeosc.experiments.report.config import MATCH_TOL, TABLE1_PRINTED


def factorization(run: Run) -> dict:
    import sympy as sp

    from spikeosc.factor import factor_robot

    t0 = time.perf_counter()
    run.fz = fz = factor_robot(run.robot)
    wall = time.perf_counter() - t0
    doc = fz.to_json(10)
    ours_by_domain = {frozenset(p["domain"]): (i, p) for i, p in enumerate(doc["pools"])}
    rng = np.random.default_rng(0)
    rows, entries, misprints = [], [], []
    for k, (domain, printed) in enumerate(TABLE1_PRINTED):
        i, pool = ours_by_domain.get(frozenset(domain), (None, None))
        outputs = sorted(set(printed) | set(pool["functions"] if pool else ()))
        for o in outputs:
            ours_s = pool["functions"].get(o, "0") if pool else None
            paper_s = printed.get(o, "0")
            diff, rel = None, None
            if pool is not None:
                syms = [sp.Symbol(v) for v in pool["domain"]]
                lo = np.array([pool["ranges"][v][0] for v in pool["domain"]])
                hi = np.array([pool["ranges"][v][1] for v in pool["domain"]])
                X = lo + (hi - lo) * rng.random((2000, len(syms)))
                f_o = sp.lambdify(syms, sp.sympify(ours_s), "numpy")
                f_p = sp.lambdify(syms, sp.sympify(paper_s), "numpy")
                a = np.broadcast_to(np.asarray(f_o(*X.T), float), (len(X),))
                b = np.broadcast_to(np.asarray(f_p(*X.T), float), (len(X),))
                diff = float(np.max(np.abs(a - b)))
                span = float(np.ptp(a)) or 1.0
                rel = diff / span
            ok = rel is not None and rel < MATCH_TOL
            verdict = "matches" if ok else ("MISPRINT in the paper (ours follows its Appendix)"
                                           if (k == 4 and o == "tau2") else "differs")
            if not ok:
                misprints.append({"paper_pool": k, "output": o, "printed": paper_s, "ours": ours_s})
            entries.append({"paper_pool": k, "our_pool": i, "domain": list(domain), "output": o,
                            "printed": paper_s, "ours": ours_s, "max_abs_diff_nm": diff,
                            "diff_fraction_of_range": rel, "matches": ok})
            rows.append([k, "-" if i is None else i, "{" + ", ".join(domain) + "}", o, paper_s,
                         ours_s or "-", diff if diff is not None else "-", verdict])
    pool_rows = [[i, "{" + ", ".join(p["domain"]) + "}", len(p["domain"]),
                  ", ".join(f"{o}: {r[0]:.3f} .. {r[1]:.3f}" for o, r in p["function_ranges"].items()),
                  10 ** len(p["domain"])] for i, p in enumerate(doc["pools"])]
    dims = sorted({len(p["domain"]) for p in doc["pools"]})
    r0 = doc["pools"][0]["ranges"]
    q_half = math.degrees(max(v[1] for k, v in r0.items() if k.startswith("q")))
    f_half = max(v[1] for k, v in r0.items() if k.startswith("f"))
    comparisons = [
        cmp("pools, inputs per pool", "pools", f"{len(doc['pools'])} pools × {dims[-1]} inputs", ""),
        cmp("joint and force ranges of the domain", "ranges", f"±{q_half:g}°, ±{f_half:g} N", ""),
        cmp("mesh points", "mesh", " × ".join(["10"] * dims[-1]) + " mesh", "",
             note=f"{doc['mesh_samples']} samples for all pools, vs {doc['unfactored_mesh_samples']} "
                  f"for one pool over all {len(doc['inputs'])} inputs"),
        cmp("Table I, pool 4, Gamma_2", "table1_misprint",
             next((e["ours"] for e in entries if e["paper_pool"] == 4 and e["output"] == "tau2"), None), "",
             note="ours is derived from the MJCF model; the printed cos(q1) contradicts the Appendix"),
    ]
    return {
        "title": "Factorization (Table I)",
        "results": {"factorization": doc, "table1_comparison": entries, "misprints": misprints,
                    "wall_s": wall, "joint_half_range_deg": q_half, "force_half_range_n": f_half},
        "tables": [
            table("Table I: printed in the paper vs derived here (pools matched by domain)",
                   ["paper pool", "our pool", "domain", "output", "paper (printed)", "ours (derived)",
                    "max |diff| (N m)", "verdict"], rows, ["d", "d", "", "", "", "", ".3g", ""],
                   note="max |diff| over 2000 random points of the pool's domain box; 'matches' = under "
                        f"{MATCH_TOL:.0%} of our sub-function's range (the paper rounds coefficients)."),
            table("Our pools (the order factor_robot chose)", ["pool", "domain", "inputs",
                   "sub-function ranges (N m)", "mesh samples (10 per input)"], pool_rows,
                   ["d", "", "d", "", "d"]),
        ],
        "figures": [],
        "comparisons": comparisons,
        "command": "spikeosc factor",
        "text": f"The control law Gamma = J^T f + Gamma_g is derived from the robot's MJCF with SymPy and "
                f"split into additive sub-functions by an exact minimum cover, in {wall:.1f} s.",
    }
