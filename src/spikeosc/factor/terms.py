"""Split each output of a control law into additive terms and find what each term depends on."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from spikeosc.factor.errors import FactorizationError


@dataclass(frozen=True)
class Term:
    output: int                 # index into the outputs
    expr: sp.Expr
    support: tuple[int, ...]    # indices into the inputs, ascending

    def factors(self) -> frozenset[sp.Expr]:
        """Non-numeric factors, used to keep related terms together in one sub-function."""
        return frozenset(a for a in sp.Mul.make_args(self.expr) if not a.is_number)


def plain(expr: sp.Expr, names: dict[str, int]) -> sp.Expr:
    """Replace every input symbol by a plain Symbol of the same name; reject foreign symbols.

    Matching by name lets callers use symbols with assumptions (real=True, ...) while every
    sub-function we hand out is written in plain symbols, exactly what sympify(str(f)) returns.
    Floats are rounded to the 15 significant digits sympy prints (a change below 1e-15 relative)
    for the same reason: a printed function parses back to the identical expression.
    """
    expr = sp.sympify(expr)
    subs = {}
    for s in expr.free_symbols:
        if s.name not in names:
            raise FactorizationError(
                f"expression {expr} uses symbol {s.name!r}, which is not among the inputs "
                f"{list(names)}"
            )
        subs[s] = sp.Symbol(s.name)
    for f in expr.atoms(sp.Float):
        subs[f] = sp.Float(float(f"{float(f):.15g}"))
    return expr.xreplace(subs)


def split_terms(exprs: list[sp.Expr], names: dict[str, int]) -> list[Term]:
    """Expand products over sums (no trigonometric expansion) and list the additive terms.

    Terms come out grouped by output in output order and, inside an output, sorted by sympy's
    default_sort_key, so the list (and everything derived from it) is the same on every run.
    """
    terms: list[Term] = []
    for j, e in enumerate(exprs):
        expanded = sp.expand(plain(e, names))
        for t in sorted(sp.Add.make_args(expanded), key=sp.default_sort_key):
            if t == 0:
                continue
            support = tuple(sorted(names[s.name] for s in t.free_symbols))
            terms.append(Term(output=j, expr=t, support=support))
    return terms
