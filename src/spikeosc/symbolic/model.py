"""SymbolicModel: x(q), J(q) and Gamma_g(q) of a RobotModel as sympy expressions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from spikeosc.robots.model import RobotModel
from spikeosc.symbolic.kinematics import body_frames, num, point_in_body


def coord_symbols(n: int) -> tuple[sp.Symbol, ...]:
    # Plain symbols (no assumptions) so that str() -> sympify() round-trips to the same objects.
    return tuple(sp.Symbol(f"q{i}") for i in range(n))


def force_symbols() -> tuple[sp.Symbol, ...]:
    return tuple(sp.Symbol(f"f{i}") for i in range(3))


@dataclass(frozen=True)
class SymbolicModel:
    """Closed-form end-effector position, Jacobian dx/dq and gravity compensation, in q."""

    name: str
    q: tuple[sp.Symbol, ...]
    x: sp.Matrix          # (3, 1) site position, m
    J: sp.Matrix          # (3, n) dx/dq
    gravity: sp.Matrix    # (n, 1) holding torque dV/dq, N m (or N for a slide)

    def lambdify(self, expr: sp.Matrix):
        """Numeric function q (n,) -> ndarray, for checks against MuJoCo."""
        f = sp.lambdify([self.q], expr, modules="numpy")
        return lambda q: np.asarray(f(np.asarray(q, dtype=float)), dtype=float)


def derive(robot: RobotModel) -> SymbolicModel:
    """Walk the MJCF body tree of `robot` and build x(q), J(q) and Gamma_g(q).

    Gamma_g is the gradient of the potential energy V(q) = -sum_i m_i g . c_i(q), which equals
    -sum_i m_i J_com_i^T g (the paper's form) and MuJoCo's bias force at rest in q coordinates.
    """
    m = robot.model
    q = coord_symbols(robot.n)
    Ainv = robot.Ainv
    qpos = [sp.Add(*[num(Ainv[r, c]) * q[c] for c in range(robot.n)]) for r in range(m.nq)]
    frames = body_frames(m, qpos)

    sid = robot.site_id
    x = point_in_body(frames[int(m.site_bodyid[sid])], m.site_pos[sid])
    J = x.jacobian(sp.Matrix(q))

    g = [num(v) for v in m.opt.gravity]
    V = sp.Integer(0)
    for b in range(1, m.nbody):
        mass = float(m.body_mass[b])
        if mass == 0.0:
            continue
        c = point_in_body(frames[b], m.body_ipos[b])
        V -= num(mass) * sum((g[k] * c[k] for k in range(3)), sp.Integer(0))
    gravity = sp.Matrix([sp.expand(sp.diff(V, qi)) for qi in q])
    return SymbolicModel(name=robot.name, q=q, x=x, J=J, gravity=gravity)
