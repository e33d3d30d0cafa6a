"""factorize(): split any vector of sympy expressions into pools over <= k inputs.

Steps, in order:
  1. expand each output and split it into additive terms with their supports (terms.py);
  2. fail, naming the widest term and the smallest k that works, if a support exceeds k;
  3. choose the pool domains as an exact minimum cover of the supports (cover.py);
  4. assign each term to one pool containing its support (rule in `_assign`);
  5. order the pools by the first term they serve (outputs in order, terms in sympy's canonical
     order), so pool numbers follow the outputs rather than the solver;
  6. check that the pools sum back to the law, symbolically and at random points;
  7. measure each sub-function's range over its domain box (ranges.py).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import sympy as sp

from spikeosc.factor.cover import minimum_cover
from spikeosc.factor.errors import FactorizationError
from spikeosc.factor.pools import Factorization, Pool
from spikeosc.factor.ranges import function_range
from spikeosc.factor.terms import Term, plain, split_terms

CHECK_POINTS = 64
CHECK_SEED = 20140101


def _assign(terms: list[Term], domains: list[tuple[int, ...]]) -> list[int]:
    """Pool index (into `domains`) for each term.

    A term whose support fits in one domain goes there. The others (in Neurobot, the gravity
    terms -1.026 sin q1 and -1.612 cos q2, which fit in three pools each) are then placed in
    term order, preferring, in turn:
      a pool that already has a term for the same output sharing a non-numeric factor with this
        one (so the sub-function stays a product such as sin(q1) (0.225 f2 - 1.026), as in the
        paper's Table I, and its range is that of few distinct shapes);
      a pool that already decodes that output (no extra decoder);
      the smaller domain (smaller mesh);
      the earlier domain in cover order.
    """
    cands = [[i for i, d in enumerate(domains) if set(t.support) <= set(d)] for t in terms]
    owner: list[int | None] = [c[0] if len(c) == 1 else None for c in cands]
    for k, t in enumerate(terms):
        if owner[k] is not None:
            continue
        facs = t.factors()

        def key(i: int) -> tuple:
            mine = [terms[m] for m in range(len(terms)) if owner[m] == i and terms[m].output == t.output]
            shares = any(facs & o.factors() for o in mine)
            return (not shares, not mine, len(domains[i]), i)

        owner[k] = min(cands[k], key=key)
    return [int(o) for o in owner]


def _check_exact(exprs, pool_fns, inputs, box) -> None:
    for j, e in enumerate(exprs):
        total = sp.Add(*[fns[j] for fns in pool_fns if j in fns])
        if sp.expand(total - e) != 0:
            raise FactorizationError(f"internal error: pools do not sum to output {j} symbolically")
    rng = np.random.default_rng(CHECK_SEED)
    lo = np.array([b[0] for b in box])
    hi = np.array([b[1] for b in box])
    pts = lo + (hi - lo) * rng.random((CHECK_POINTS, len(inputs)))
    for j, e in enumerate(exprs):
        total = sp.Add(*[fns[j] for fns in pool_fns if j in fns])
        want = np.broadcast_to(np.asarray(sp.lambdify(inputs, e, docstring_limit=0)(*pts.T), float), (CHECK_POINTS,))
        got = np.broadcast_to(np.asarray(sp.lambdify(inputs, total, docstring_limit=0)(*pts.T), float), (CHECK_POINTS,))
        if not np.allclose(got, want, rtol=1e-9, atol=1e-9):
            raise FactorizationError(f"internal error: pools do not sum to output {j} numerically")


def factorize(
    exprs: Sequence[sp.Expr] | Mapping[str, sp.Expr],
    input_ranges: Mapping[str, tuple[float, float]],
    max_dim: int = 3,
    n_mesh: int = 10,
    robot: str = "",
) -> Factorization:
    """Factorize outputs `exprs` (a list, named tau0.., or a name -> expr mapping).

    `input_ranges` names the inputs, in order, with their (lo, hi) box; keys may be names or
    sympy symbols. Raises FactorizationError with a one-line message.
    """
    if isinstance(max_dim, bool) or not isinstance(max_dim, (int, np.integer)) or max_dim < 1:
        raise FactorizationError(f"max_dim must be an integer >= 1, got {max_dim!r}")
    if isinstance(exprs, Mapping):
        outputs, exprs = tuple(str(k) for k in exprs), list(exprs.values())
    else:
        exprs = list(exprs)
        outputs = tuple(f"tau{i}" for i in range(len(exprs)))
    names_list = [str(k) for k in input_ranges]
    box = []
    for name, r in zip(names_list, input_ranges.values()):
        lo, hi = (float(v) for v in r)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise FactorizationError(f"range of input {name!r} must be finite lo <= hi, got {r!r}")
        box.append((lo, hi))
    names = {n: i for i, n in enumerate(names_list)}
    inputs = [sp.Symbol(n) for n in names_list]
    exprs = [plain(e, names) for e in exprs]

    terms = split_terms(exprs, names)
    widest = max(terms, key=lambda t: len(t.support), default=None)
    if widest is not None and len(widest.support) > max_dim:
        need = len(widest.support)
        on = ", ".join(names_list[i] for i in widest.support)
        raise FactorizationError(
            f"term {widest.expr} of {outputs[widest.output]} depends on {need} inputs ({on}) but "
            f"the maximum pool dimension is {max_dim}; the smallest that works is {need} "
            f"in one layer (factor_robot composes lower-dimensional pools in layers instead, each "
            f"layer adding a hop of neural delay)"
        )

    domains = minimum_cover([t.support for t in terms], max_dim, n_mesh)
    owner = _assign(terms, domains)

    first = {}
    for k, o in enumerate(owner):
        first.setdefault(o, k)
    used = sorted(set(owner), key=lambda i: first[i])  # an all-zero law has no pools

    pool_fns: list[dict[int, sp.Expr]] = []
    for i in used:
        fns: dict[int, sp.Expr] = {}
        for k, t in enumerate(terms):
            if owner[k] == i:
                fns[t.output] = fns.get(t.output, sp.Integer(0)) + t.expr
        pool_fns.append(fns)
    _check_exact(exprs, pool_fns, inputs, box)

    pools = []
    for i, fns in zip(used, pool_fns):
        dom = domains[i]
        syms = [inputs[d] for d in dom]
        dbox = [box[d] for d in dom]
        pools.append(
            Pool(
                domain=tuple(names_list[d] for d in dom),
                ranges={names_list[d]: box[d] for d in dom},
                functions={outputs[j]: fns[j] for j in sorted(fns)},
                function_ranges={
                    outputs[j]: function_range(fns[j], syms, dbox) for j in sorted(fns)
                },
            )
        )
    return Factorization(
        robot=robot,
        inputs=tuple(names_list),
        outputs=outputs,
        max_dim=int(max_dim),
        pools=tuple(pools),
    )
