"""The paper's Table I as a factorization, written out by hand (cross-check for factor_robot).

Pool 4's Gamma_2 is cos(q2) (-0.35 f2 - 1.612): Table I prints cos(q1), which contradicts the
appendix's J_x,2 and gravity terms. Objects duck-type spikeosc.factor's Pool/Factorization.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp


@dataclass(frozen=True)
class TablePool:
    domain: tuple[str, ...]
    ranges: dict
    functions: dict
    function_ranges: dict

    def mesh_size(self, n: int = 10) -> int:
        return int(n) ** len(self.domain)


@dataclass(frozen=True)
class TableFactorization:
    robot: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    max_dim: int
    pools: tuple[TablePool, ...]


def _range(expr, domain, ranges, n=21):
    import numpy as np

    syms = [sp.Symbol(v) for v in domain]
    f = sp.lambdify(syms, expr, "numpy")
    grids = np.meshgrid(*[np.linspace(*ranges[v], n) for v in domain], indexing="ij")
    vals = np.broadcast_to(np.asarray(f(*grids), float), grids[0].shape)
    return float(vals.min()), float(vals.max())


def table1(joint_range: float = math.pi / 6, force_range: float = 5.5) -> TableFactorization:
    q0, q1, q2, f0, f1, f2 = sp.symbols("q0 q1 q2 f0 f1 f2")
    rows = [
        (("q0", "q2", "f0"), {"tau0": -0.35 * sp.sin(q0) * sp.cos(q2) * f0,
                              "tau2": -0.35 * sp.cos(q0) * sp.sin(q2) * f0}),
        (("q0", "q1", "f0"), {"tau0": 0.225 * sp.sin(q0) * sp.sin(q1) * f0,
                              "tau1": -0.225 * sp.cos(q0) * sp.cos(q1) * f0}),
        (("q0", "q1", "f1"), {"tau0": -0.225 * sp.cos(q0) * sp.sin(q1) * f1,
                              "tau1": -0.225 * sp.sin(q0) * sp.cos(q1) * f1}),
        (("q0", "q2", "f1"), {"tau0": 0.35 * sp.cos(q0) * sp.cos(q2) * f1,
                              "tau2": -0.35 * sp.sin(q0) * sp.sin(q2) * f1}),
        (("q1", "q2", "f2"), {"tau1": sp.sin(q1) * (0.225 * f2 - 1.026),
                              "tau2": sp.cos(q2) * (-0.35 * f2 - 1.612)}),
    ]
    ranges = {v: (-joint_range, joint_range) for v in ("q0", "q1", "q2")}
    ranges.update({v: (-force_range, force_range) for v in ("f0", "f1", "f2")})
    pools = []
    for domain, funcs in rows:
        r = {v: ranges[v] for v in domain}
        pools.append(TablePool(domain=domain, ranges=r, functions=funcs,
                               function_ranges={o: _range(e, domain, r) for o, e in funcs.items()}))
    return TableFactorization(robot="neurobot", inputs=("q0", "q1", "q2", "f0", "f1", "f2"),
                              outputs=("tau0", "tau1", "tau2"), max_dim=3, pools=tuple(pools))
