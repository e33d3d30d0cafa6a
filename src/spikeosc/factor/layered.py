"""layered_factorization(): a serial arm's J^T f + Gamma_g as a graph of pools of <= k inputs.

A 6- or 7-joint arm's torque law has terms over up to n + 1 inputs (a product of a sine or cosine
of every joint and a force component), so no one-layer split into pools of <= 3 inputs exists. It
is computed here by pools in layers: some pools decode intermediate *signals* (named s0, s1, ...)
that later pools take as inputs, through the same spiking signal path as the torques.

Where the layers go: the force f enters only the last layer. The deeper layers compute q-only
kinematic quantities (the end effector's and the links' mass moments' positions in each joint's
frame, turned into world axes joint by joint), so the delay the task-space PD loop sees between
f* and the torque is one hop, as on Neurobot; the deeper hops only make kinematic quantities lag
the (slowly moving) joint angles. Putting f into the first layer instead (rotating the force into
each link frame, the recursive Newton-Euler pattern) puts every hop on the feedback path.

Steps, in order:
  1. Walk the chain from the world to the end-effector site (`chain_ops`): fixed rigid
     transforms, joint rotations about axes through the current frame's origin, and point masses
     (every body's centre of mass, attached to the nearest body of the chain).
  2. From the tip back to the base, build E_k, the end effector's position in joint k's frame,
     and H_k, the mass moment sum m_b c_b of everything joint k moves, in that frame
     (`_backward`), as sums of terms over at most k inputs (the invariant, see `_Graph`).
  3. Per joint k: w_k = a_k x E_k and h_k = a_k x H_k, rotated into world axes through the joints
     before k (`_to_world`): the Jacobian column J_k = O_k w_k and the gravity torque
     9.81 (O_k h_k)_z (V = -sum m_b g.c_b, g = -9.81 z).
     For the pose task (f = force f0..f2 and moment f3..f5) also the angular column O_k a_k.
  4. tau_theta = J^T f + Gamma_g over the joint angles, mapped to the controller's q by
     tau_q = A^-T tau_theta (`RobotModel` coordinates); one last `factorize()` turns the terms into
     the output pools. The inertia law replaces J^T f by J^T Lambda S^-1 f (`_inertia_terms`).
  5. Evaluate the graph exactly (every pool's sub-function, layer by layer) at random points of
     the domain and compare it with MuJoCo's J^T f + gravity, or J^T Lambda S^-1 f + gravity
     (`check_graph`).

The inertia law. Lambda(q) = (J M^-1 J^T)^-1 is rational in the sines and cosines, not a product
of rotations, so its entries are not built from the chain: a *sampled term* (`_sampled`), a
sympy function whose values are MuJoCo's (mj_fullM and the site Jacobian, `control.osc.
inertia_map`), is decoded by a pool over the joints it depends on, as any sub-function is (the
compiler only needs its values on the mesh). Which joints: rotating the whole arm about its
first joint's axis rotates J and Lambda with it, J^T Lambda S^-1 f = W0(q') f^(0), where
f^(0) = Rot(a_0, -theta_0) R_pre^T f is the command in the frame after the first joint and W0 is
J^T Lambda S^-1 R_pre at theta_0 = 0, a function of the other joints q' only (Neurobot: q1, q2).
So layer 1 decodes W0's entries from q' (pools over <= max_dim joints), and the last layer
multiplies each by the rotated command (terms w_ij cos(q0) f0: three inputs), so f still crosses
one hop. An arm whose q' has more than max_dim joints is refused (one line).

The invariant that keeps every pool at <= k inputs: each expression is a sum of terms whose
supports (the inputs they depend on) have at most k elements. An operation that would break it
(rotating by one more joint, multiplying by a force) first *materializes* its operands: the
operand becomes a new signal, decoded by pools from `factorize()` over the operand's terms.
Terms that are a plain multiple of an existing signal cost nothing: the pools that decode that
signal also decode the multiple into the new one (decoders are linear), so no extra hop.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import mujoco
import numpy as np
import sympy as sp

from spikeosc.factor.core import factorize
from spikeosc.factor.errors import FactorizationError
from spikeosc.factor.pools import Factorization, Pool
from spikeosc.factor.ranges import function_range
from spikeosc.symbolic.kinematics import num as _num

SNAP = 1e-12
# Sampled points per signal for its range; signals are smooth in q, so a few thousand uniform
# samples of the joint box find their extremes to well within the margin below.
RANGE_SAMPLES = 4000
# Margin added on each side of a signal's sampled range (fraction of its span): decode error and
# spike noise of upstream pools move a signal a few % off its exact value, and an input outside
# its pool's box is clipped.
RANGE_MARGIN = 0.08
CHECK_POINTS = 200
GRAVITY = 9.81


# --------------------------------------------------------------------------------- 1. the chain
@dataclass(frozen=True)
class Fixed:
    R: np.ndarray  # x_parent = R x_child + t
    t: np.ndarray


@dataclass(frozen=True)
class Joint:
    axis: np.ndarray  # unit, in the current frame; the rotation is about the frame origin
    index: int        # which of the robot's joints (0..n-1)


@dataclass(frozen=True)
class Mass:
    m: float
    c: np.ndarray     # centre of mass in the current frame


def _quat_mat(quat) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


def chain_ops(robot) -> list:
    """The arm as a list of Fixed / Joint / Mass operations from the world to the site.

    Raises FactorizationError if a robot joint is off the site's chain or is a slide.
    """
    m = robot.model
    site_body = int(m.site_bodyid[robot.site_id])
    path = []
    b = site_body
    while b != 0:
        path.append(b)
        b = int(m.body_parentid[b])
    path.reverse()
    on_chain = set(path)
    robot_joint = {int(j): i for i, j in enumerate(robot.joint_ids)}
    seen = set()

    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    # Every body's mass goes to the nearest body of the chain above it (itself if on it).
    masses: dict[int, list[Mass]] = {b: [] for b in path}
    for body in range(1, m.nbody):
        if m.body_mass[body] <= 0:
            continue
        anc = body
        while anc != 0 and anc not in on_chain:
            anc = int(m.body_parentid[anc])
        if anc == 0:
            continue  # a body of the world (a table, a target), not moved by the arm
        R = d.xmat[anc].reshape(3, 3)
        c = R.T @ (d.xipos[body] - d.xpos[anc])
        masses[anc].append(Mass(float(m.body_mass[body]), c))

    ops: list = []
    for body in path:
        ops.append(Fixed(_quat_mat(m.body_quat[body]), np.array(m.body_pos[body], dtype=float)))
        for j in range(int(m.body_jntadr[body]), int(m.body_jntadr[body]) + int(m.body_jntnum[body])):
            if j not in robot_joint:
                continue
            if int(m.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_HINGE):
                raise FactorizationError(
                    f"joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r} is a slide; the "
                    "layered compiler handles hinge chains")
            p = np.array(m.jnt_pos[j], dtype=float)
            a = np.array(m.jnt_axis[j], dtype=float)
            ops += [Fixed(np.eye(3), p), Joint(a / np.linalg.norm(a), robot_joint[j]), Fixed(np.eye(3), -p)]
            seen.add(j)
        ops += masses[body]
    missing = [int(j) for j in robot.joint_ids if int(j) not in seen]
    if missing:
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in missing]
        raise FactorizationError(f"joints {names} are not on the chain from the world to site "
                                 f"{robot.site!r}; the layered compiler needs a serial arm")
    ops.append(Fixed(np.eye(3), np.array(m.site_pos[robot.site_id], dtype=float)))
    return ops


# --------------------------------------------------------------------------------- the graph
def _clean(expr: sp.Expr) -> sp.Expr:
    """Expanded, with coefficients below SNAP dropped (rounding leftovers of exact zeros)."""
    out = []
    for t in sp.Add.make_args(sp.expand(expr)):
        c, rest = t.as_coeff_Mul()
        if abs(float(c)) < SNAP:
            continue
        out.append(_num(c) * rest)
    return sp.Add(*out)


@dataclass
class _PoolSpec:
    domain: tuple[str, ...]
    functions: dict[str, sp.Expr]
    layer: int


@dataclass
class _Graph:
    """Pools and signals under construction, with every symbol's values at sample points."""

    ranges: dict[str, tuple[float, float]]       # every input and signal symbol -> box
    values: dict[str, np.ndarray]                # symbol -> values at the sample points
    max_dim: int
    n_mesh: int
    pools: list[_PoolSpec] = field(default_factory=list)
    layer: dict[str, int] = field(default_factory=dict)   # signal -> layer (inputs: 0)
    sources: dict[str, list[int]] = field(default_factory=dict)  # signal -> pools decoding it
    signals: list[str] = field(default_factory=list)

    def support(self, term: sp.Expr) -> set[str]:
        return {s.name for s in term.free_symbols}

    def widest(self, expr: sp.Expr) -> int:
        return max((len(self.support(t)) for t in sp.Add.make_args(expr)), default=0)

    def evaluate(self, expr: sp.Expr) -> np.ndarray:
        names = sorted(self.support(expr))
        n = len(next(iter(self.values.values())))
        if not names:
            return np.full(n, float(expr))
        f = sp.lambdify([sp.Symbol(s) for s in names], expr, modules="numpy", docstring_limit=0)
        return np.broadcast_to(np.asarray(f(*[self.values[s] for s in names]), float), (n,)).copy()

    def _signal_of(self, term: sp.Expr) -> tuple[str, sp.Expr] | None:
        """(signal, coefficient) if term is a number times one signal, else None."""
        c, rest = term.as_coeff_Mul()
        if isinstance(rest, sp.Symbol) and rest.name in self.sources:
            return rest.name, c
        return None

    def _add_pool(self, domain, functions) -> int:
        layer = 1 + max((self.layer.get(s, 0) for s in domain), default=0)
        self.pools.append(_PoolSpec(tuple(domain), dict(functions), layer))
        return len(self.pools) - 1

    def emit(self, targets: dict[str, sp.Expr], new_signals: bool) -> None:
        """Pools that decode each target name as its expression (every term <= max_dim inputs).

        Multiples of existing signals are added to those signals' pools; the rest goes through
        factorize(). With new_signals, the targets become signals (ranges, values, layers).
        """
        rest: dict[str, sp.Expr] = {}
        passthrough: dict[str, list[tuple[str, sp.Expr]]] = {}
        for name, expr in targets.items():
            expr = _clean(expr)
            linear, other = [], []
            for t in sp.Add.make_args(expr):
                sig = self._signal_of(t)
                (linear if sig else other).append(sig if sig else t)
            passthrough[name] = linear
            rest[name] = sp.Add(*other)
        # The non-linear terms: pools from factorize (constants ride along with them).
        fac_targets = {k: v for k, v in rest.items() if not v.is_number}
        made: dict[str, list[int]] = {k: [] for k in targets}
        if fac_targets:
            used = sorted(set().union(*(self.support(e) for e in fac_targets.values())))
            fz = factorize(fac_targets, {s: self.ranges[s] for s in used}, max_dim=self.max_dim,
                           n_mesh=self.n_mesh)
            for p in fz.pools:
                i = self._add_pool(p.domain, {k: sp.sympify(v) for k, v in p.functions.items()})
                for k in p.functions:
                    made[k].append(i)
        for name in targets:
            const = rest[name] if rest[name].is_number else sp.Integer(0)
            for sig, c in passthrough[name]:
                for i in self.sources[sig]:
                    fn = self.pools[i].functions
                    fn[name] = fn.get(name, sp.Integer(0)) + c * fn[sig]
                    if i not in made[name]:
                        made[name].append(i)
            if const != 0:
                if not made[name]:
                    raise FactorizationError(f"internal error: {name} is a constant")
                fn = self.pools[made[name][0]].functions
                fn[name] = fn.get(name, sp.Integer(0)) + const
            if new_signals:
                self.sources[name] = made[name]
                self.layer[name] = max(self.pools[i].layer for i in made[name])
                self.signals.append(name)

    def materialize(self, exprs: list[sp.Expr]) -> list[sp.Expr]:
        """Each expression as one new signal symbol (numbers and lone signals stay as they are)."""
        out: list[sp.Expr] = []
        todo: dict[str, sp.Expr] = {}
        for e in exprs:
            e = _clean(e)
            if e.is_number or (isinstance(e, sp.Symbol) and e.name in self.sources):
                out.append(e)
                continue
            name = f"s{len(self.signals) + len(todo)}"
            todo[name] = e
            out.append(sp.Symbol(name))
        if todo:
            self.emit(todo, new_signals=True)
            for name, e in todo.items():
                v = self.evaluate(e)
                self.values[name] = v
                lo, hi = float(v.min()), float(v.max())
                pad = RANGE_MARGIN * (hi - lo) + 1e-6 * max(1.0, abs(lo), abs(hi))
                self.ranges[name] = (lo - pad, hi + pad)
        return out


# --------------------------------------------------------------------------------- 2-3. vectors
def _basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the axis a to a right-handed orthonormal basis (u1, u2, a)."""
    trial = np.eye(3)[int(np.argmin(np.abs(a)))]
    u1 = np.cross(a, trial)
    u1 /= np.linalg.norm(u1)
    u2 = np.cross(a, u1)
    return u1, u2


def _dot(u: np.ndarray, v: list[sp.Expr]) -> sp.Expr:
    return _clean(sum((_num(u[i]) * v[i] for i in range(3) if abs(u[i]) > SNAP), sp.Integer(0)))


def _linear(R: np.ndarray, v: list[sp.Expr], t: np.ndarray | None = None) -> list[sp.Expr]:
    out = [_dot(R[r], v) for r in range(3)]
    if t is not None:
        out = [_clean(out[r] + _num(t[r])) for r in range(3)]
    return out


def _cross(a: np.ndarray, v: list[sp.Expr]) -> list[sp.Expr]:
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return _linear(K, v)


def _rotate(g: _Graph, v: list[sp.Expr], axis: np.ndarray, theta: sp.Expr) -> list[sp.Expr]:
    """Rot(axis, theta) v, materializing the rotated components first if a term would get wider
    than max_dim inputs."""
    u1, u2 = _basis(axis)
    al, be, ga = _dot(u1, v), _dot(u2, v), _dot(axis, v)
    th = {s.name for s in theta.free_symbols}
    wide = max((len(g.support(t) | th) for e in (al, be) for t in sp.Add.make_args(e) if t != 0),
               default=0)
    if wide > g.max_dim:
        al, be = g.materialize([al, be])
    c, s = sp.cos(theta), sp.sin(theta)
    al2, be2 = c * al - s * be, s * al + c * be
    return [_clean(al2 * _num(u1[i]) + be2 * _num(u2[i]) + ga * _num(axis[i])) for i in range(3)]


def _fits(g: _Graph, exprs: list[sp.Expr]) -> list[sp.Expr]:
    """Materialize any expression with a term wider than max_dim (cannot happen by construction,
    kept as the invariant's guard)."""
    return [g.materialize([e])[0] if g.widest(e) > g.max_dim else e for e in exprs]


def _backward(g: _Graph, ops: list, theta: list[sp.Expr]) -> dict[int, tuple[list, list]]:
    """E_k and H_k (in joint k's frame, just after its rotation) for every joint k."""
    E = [sp.Integer(0)] * 3
    H = [sp.Integer(0)] * 3
    M = 0.0
    out: dict[int, tuple[list, list]] = {}
    for op in reversed(ops):
        if isinstance(op, Fixed):
            E = _linear(op.R, E, op.t)
            H = _linear(op.R, H, M * op.t)
        elif isinstance(op, Mass):
            H = [_clean(H[i] + _num(op.m * op.c[i])) for i in range(3)]
            M += op.m
        else:
            out[op.index] = (E, H)
            E = _rotate(g, E, op.axis, theta[op.index])
            H = _rotate(g, H, op.axis, theta[op.index])
    return out


def _to_world(g: _Graph, ops: list, upto: int, v: list[sp.Expr], theta) -> list[sp.Expr]:
    """O v: v from the frame just after joint op `upto` into world axes (rotations only)."""
    for op in reversed(ops[: upto + 1]):
        if isinstance(op, Fixed):
            v = _linear(op.R, v)
        elif isinstance(op, Joint):
            v = _rotate(g, v, op.axis, theta[op.index])
    return v


# --------------------------------------------------------------------------------- entry point
PATTERNS = ("force-last", "rne")


def _product(g: _Graph, u: list[sp.Expr], v: list[sp.Expr]) -> sp.Expr:
    """u . v with every term within max_dim inputs (components materialized where needed)."""
    out = []
    for a, b in zip(u, v):
        if a == 0 or b == 0:
            continue
        if max((len(g.support(t) | g.support(b)) for t in sp.Add.make_args(a)), default=0) > g.max_dim:
            (a,) = g.materialize([a])
        if max((len(g.support(a) | g.support(t)) for t in sp.Add.make_args(b)), default=0) > g.max_dim:
            (b,) = g.materialize([b])
        if g.widest(_clean(a * b)) > g.max_dim:
            a, b = g.materialize([a, b])
        out.append(a * b)
    return _clean(sp.Add(*out))


def _rne_torques(g: _Graph, ops: list, theta, EH, fs, gravity: bool) -> list[sp.Expr]:
    """The recursive Newton-Euler pattern: the force (and gravity) rotated into each joint's
    frame from the base, f^(k) = O_k^T f, then tau_k = (a_k x E_k) . f^(k) - (a_k x H_k) . g^(k).
    Fewer pools than force-last, but f crosses one hop per materialized rotation."""
    f = list(fs)
    gv = [sp.Integer(0), sp.Integer(0), _num(-GRAVITY)]
    frames: dict[int, tuple[list, list]] = {}
    for op in ops:
        if isinstance(op, Fixed):
            f = _linear(op.R.T, f)
            gv = _linear(op.R.T, gv)
        elif isinstance(op, Joint):
            f = _rotate(g, f, op.axis, -theta[op.index])
            gv = _rotate(g, gv, op.axis, -theta[op.index])
            frames[op.index] = (f, gv)
    out = []
    for k in sorted(frames):
        E, H = EH[k]
        a = next(op.axis for op in ops if isinstance(op, Joint) and op.index == k)
        fk, gk = frames[k]
        tau = _product(g, _cross(a, E), fk)
        if gravity:
            tau = tau - _product(g, _cross(a, H), gk)
        out.append(_clean(tau))
    return out


def _sampled(name: str, fn, args: list[sp.Symbol]) -> sp.Expr:
    """A sympy term whose values come from fn(*arrays) (vectorized here, point by point), for a
    sub-function with no closed form; lambdify (the compiler, the range finder, the graph's
    evaluation) calls fn, and the printed name in a compiled file is name(args)."""
    from sympy.utilities.lambdify import implemented_function

    def vec(*cols):
        cols = np.broadcast_arrays(*[np.asarray(c, dtype=float) for c in cols])
        flat = [c.ravel() for c in cols]
        out = np.array([fn(*[c[i] for c in flat]) for i in range(flat[0].size)], dtype=float)
        return out.reshape(cols[0].shape) if cols[0].ndim else float(out[0])

    return implemented_function(sp.Function(name), vec)(*args)


def _inertia_terms(g: _Graph, robot, ops: list, theta, qs, fs, task: str, scale,
                   Q: np.ndarray) -> list[sp.Expr]:
    """J^T Lambda S^-1 f in q coordinates as terms w_ij(q') * f^(0)_j (module docstring)."""
    from spikeosc.control.osc import inertia_map

    n, m = robot.n, len(fs)
    first = next(i for i, op in enumerate(ops) if isinstance(op, Joint))
    k0 = ops[first].index
    A_inv = robot.Ainv
    col = [c for c in range(n) if abs(A_inv[k0, c]) > SNAP]
    # theta_k0 must be one coordinate q_c0 that no other joint angle involves
    c0 = col[0] if len(col) == 1 and all(abs(A_inv[j, col[0]]) <= SNAP for j in range(n) if j != k0) else None
    R_pre = np.eye(3)
    for op in ops[:first]:
        R_pre = R_pre @ op.R
    if c0 is None:  # no rotational structure to use: W over every joint, f in world axes
        rest, f0, R_blk = list(range(n)), list(fs), np.eye(m)
    else:
        rest = [c for c in range(n) if c != c0]
        f0 = []
        for blk in range(m // 3):
            v = _linear(R_pre.T, list(fs[3 * blk:3 * blk + 3]))
            f0 += _rotate(g, v, ops[first].axis, -theta[k0])
        R_blk = np.kron(np.eye(m // 3), R_pre)
    if len(rest) > g.max_dim:
        raise FactorizationError(
            f"the inertia law's J^T Lambda(q) depends on {len(rest)} joint coordinates of this arm "
            f"(all but the first joint's) but pools take at most {g.max_dim} inputs; it is "
            f"compiled for arms with at most {g.max_dim + 1} joints")

    @functools.lru_cache(maxsize=1 << 16)
    def W0(*qr):  # every entry's pool asks at the same points: one MuJoCo evaluation per point
        q = np.zeros(n)
        q[rest] = qr
        return inertia_map(robot, q, task, scale) @ R_blk

    samples = np.stack([W0(*(float(v) for v in row)) for row in Q[:400, rest]])
    big = float(np.max(np.abs(samples))) + 1e-300
    terms: list[list[sp.Expr]] = [[] for _ in range(n)]
    names, exprs = [], []
    for i in range(n):
        for j in range(m):
            if float(np.max(np.abs(samples[:, i, j]))) <= 1e-9 * big:
                continue  # zero at every sample: a structural zero (the check would catch a mistake)
            names.append((i, j))
            exprs.append(_sampled(f"lam{i}_{j}", lambda *qr, i=i, j=j: W0(*(float(v) for v in qr))[i, j],
                                  [qs[c] for c in rest]))
    sigs = g.materialize(exprs)
    for (i, j), w in zip(names, sigs):
        terms[i].append(w * f0[j])
    return [_clean(sp.Add(*t)) for t in terms]


def layered_factorization(robot, q_lo, q_hi, force_range: float, max_dim: int = 3,
                          n_mesh: int = 10, seed: int = 0, gravity: bool = True,
                          pattern: str = "force-last", law: str = "jt", task: str = "position",
                          moment_range: float | None = None, scale=None) -> Factorization:
    """The robot's Gamma(q, f) = J^T f + Gamma_g as pools in layers over q in [q_lo, q_hi] and
    |f_i| <= force_range (module docstring for the steps). gravity=False leaves Gamma_g out, for a
    robot that compensates gravity itself (a Franka arm). pattern "rne" rotates the force into the
    link frames instead (see `_rne_torques`), for comparison.

    task "pose": f is (force, moment), f3..f5 within +-moment_range (N m), and J is 6 x n.
    law "inertia": J^T Lambda S^-1 f + Gamma_g with S = `scale` (per f component, see
    control.osc.nominal_task_mass)."""
    from spikeosc.control.osc import check_law

    if pattern not in PATTERNS:
        raise FactorizationError(f"unknown layering pattern {pattern!r}; expected one of {', '.join(PATTERNS)}")
    if max_dim < 2:
        raise FactorizationError(f"layered compilation needs --max-dim >= 2, got {max_dim}")
    try:
        check_law(law, task, robot.n)
    except ValueError as exc:
        raise FactorizationError(str(exc)) from None
    if task == "pose" and moment_range is None:
        raise FactorizationError("the pose task needs a moment range (N m) for f3..f5")
    if (law != "jt" or task != "position") and pattern != "force-last":
        raise FactorizationError(f"the {law} law / {task} task is layered force-last only")
    n = robot.n
    m = 6 if task == "pose" else 3
    if law == "inertia":
        scale = np.ones(m) if scale is None else np.asarray(scale, dtype=float)
        if scale.shape != (m,) or not np.all(scale > 0):
            raise FactorizationError(f"the inertia law's scale needs {m} positive values")
    q_lo, q_hi = np.asarray(q_lo, float), np.asarray(q_hi, float)
    if q_lo.shape != (n,) or q_hi.shape != (n,) or not np.all(q_hi > q_lo):
        raise FactorizationError(f"joint domain needs lo < hi for each of {n} coordinates")
    ops = chain_ops(robot)                                               # step 1
    rng = np.random.default_rng(seed)
    Q = q_lo + (q_hi - q_lo) * rng.random((RANGE_SAMPLES, n))
    f_lim = np.array([float(force_range)] * 3 + ([float(moment_range)] * 3 if m == 6 else []))
    F = f_lim * (2.0 * rng.random((RANGE_SAMPLES, m)) - 1.0)
    qs = [sp.Symbol(f"q{i}") for i in range(n)]
    fs = [sp.Symbol(f"f{i}") for i in range(m)]
    ranges = {f"q{i}": (float(q_lo[i]), float(q_hi[i])) for i in range(n)}
    ranges.update({f"f{i}": (-float(f_lim[i]), float(f_lim[i])) for i in range(m)})
    values = {f"q{i}": Q[:, i] for i in range(n)}
    values.update({f"f{i}": F[:, i] for i in range(m)})
    g = _Graph(ranges=ranges, values=values, max_dim=int(max_dim), n_mesh=int(n_mesh))
    # joint angles in q (q = A qpos): theta_j = sum_c Ainv[j, c] q_c
    theta = [_clean(sum((_num(robot.Ainv[j, c]) * qs[c] for c in range(n)
                         if abs(robot.Ainv[j, c]) > SNAP), sp.Integer(0))) for j in range(n)]

    EH = _backward(g, ops, theta)                                        # step 2
    joint_op = {op.index: i for i, op in enumerate(ops) if isinstance(op, Joint)}
    if pattern == "rne":
        tau_theta = _rne_torques(g, ops, theta, EH, fs, gravity)
    else:
        tau_theta = []
    for k in range(n if pattern == "force-last" else 0):                # step 3
        E, H = EH[k]
        a = ops[joint_op[k]].axis
        Gk = (_to_world(g, ops, joint_op[k], _cross(a, H), theta)[2] * GRAVITY if gravity
              else sp.Integer(0))
        (Gk,) = _fits(g, [Gk])
        terms = []
        if law == "jt":
            cols = _to_world(g, ops, joint_op[k], _cross(a, E), theta)
            if m == 6:  # the angular column: the joint's axis in world axes
                cols = cols + _to_world(g, ops, joint_op[k], [_num(v) for v in a], theta)
            for c in range(m):
                Jc = cols[c]
                if Jc == 0:
                    continue
                if g.widest(Jc) + 1 > g.max_dim:
                    (Jc,) = g.materialize([Jc])
                terms.append(Jc * fs[c])
        tau_theta.append(_clean(sp.Add(*terms) + Gk))
    tau = [_clean(sum((_num(robot.Ainv[j, i]) * tau_theta[j] for j in range(n)
                       if abs(robot.Ainv[j, i]) > SNAP), sp.Integer(0))) for i in range(n)]
    if law == "inertia":  # already in q coordinates (J^T Lambda from the RobotModel)
        W = _inertia_terms(g, robot, ops, theta, qs, fs, task, scale, Q)
        tau = [_clean(tau[i] + W[i]) for i in range(n)]
    outputs = tuple(f"tau{i}" for i in range(n))                         # step 4
    g.emit(dict(zip(outputs, tau)), new_signals=False)

    pools = []
    for spec in g.pools:
        syms = [sp.Symbol(s) for s in spec.domain]
        box = [g.ranges[s] for s in spec.domain]
        pools.append(Pool(
            domain=spec.domain, ranges={s: g.ranges[s] for s in spec.domain},
            functions=dict(spec.functions),
            function_ranges={k: function_range(v, syms, box) for k, v in spec.functions.items()},
            layer=spec.layer))
    fz = Factorization(robot=robot.name, inputs=tuple(f"q{i}" for i in range(n)) + tuple(
        f"f{i}" for i in range(m)), outputs=outputs, max_dim=int(max_dim), pools=tuple(pools),
        signals=tuple(g.signals))
    check_graph(fz, robot, Q[:CHECK_POINTS], F[:CHECK_POINTS], gravity, law, task, scale)  # step 5
    return fz


def evaluate_graph(fz: Factorization, u: np.ndarray) -> np.ndarray:
    """Exact outputs (P, n_out) of the pools' sub-functions for inputs u (P, n_inputs), layer by
    layer (signals from earlier layers feed later ones)."""
    vals = {name: u[:, i] for i, name in enumerate(fz.inputs)}
    acc = {name: np.zeros(len(u)) for name in tuple(fz.signals) + tuple(fz.outputs)}
    for layer in sorted({p.layer for p in fz.pools}):
        for name in fz.signals:
            if name not in vals and all(fz.pools[i].layer < layer for i in fz.sources(name)):
                vals[name] = acc[name]
        for p in fz.pools:
            if p.layer != layer:
                continue
            syms = [sp.Symbol(s) for s in p.domain]
            cols = [vals[s] for s in p.domain]
            for k, e in p.functions.items():
                f = sp.lambdify(syms, sp.sympify(e), modules="numpy", docstring_limit=0)
                acc[k] = acc[k] + np.broadcast_to(np.asarray(f(*cols), float), (len(u),))
    return np.stack([acc[o] for o in fz.outputs], axis=1)


def _want(robot, q: np.ndarray, f: np.ndarray, gravity: bool, law: str, task: str, scale) -> np.ndarray:
    """MuJoCo's torque law at one point: J^T f (3- or 6-D J) or J^T Lambda S^-1 f, + gravity."""
    from spikeosc.control.osc import inertia_map, task_jacobian

    _, J, G = robot.task_terms(q)
    if law == "inertia":
        tau = inertia_map(robot, q, task, scale) @ f
    else:
        tau = (task_jacobian(robot, q, task) if task == "pose" else J).T @ f
    return tau + (G if gravity else 0.0)


def check_graph(fz: Factorization, robot, Q: np.ndarray, F: np.ndarray, gravity: bool = True,
                law: str = "jt", task: str = "position", scale=None) -> float:
    """Largest |graph - MuJoCo| over the points, N m; raises if it is not at rounding level."""
    got = evaluate_graph(fz, np.concatenate([Q, F], axis=1))
    want = np.stack([_want(robot, Q[b], F[b], gravity, law, task, scale) for b in range(len(Q))])
    err = float(np.max(np.abs(got - want)))
    scale_ = float(np.max(np.abs(want))) + 1e-9
    if err > 1e-6 * scale_:
        raise FactorizationError(f"internal error: the layered graph differs from MuJoCo's "
                                 f"{'J^T Lambda f' if law == 'inertia' else 'J^T f'} + gravity by "
                                 f"{err:.3g} N m")
    return err
