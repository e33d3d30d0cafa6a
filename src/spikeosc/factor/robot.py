"""factor_robot(): a RobotModel's task-force law J^T f + Gamma_g, derived and factorized."""

from __future__ import annotations

import math

import numpy as np

from spikeosc.factor.core import factorize
from spikeosc.factor.errors import FactorizationError
from spikeosc.factor.pools import Factorization
from spikeosc.robots.model import RobotModel
from spikeosc.symbolic import derive, task_force_law

# Arms with more joints than this go straight to the layered compiler: a one-layer split needs
# terms over <= max_dim inputs, which a serial chain of 6 or more joints never has, and
# expanding its law symbolically to find that out takes minutes.
ONE_LAYER_MAX_JOINTS = 5


def law_ranges(n: int, joint_range_deg: float, force_range: float,
               domain: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, tuple[float, float]]:
    """Input box: each q in its `domain` (lo, hi) in rad, else +-joint_range_deg degrees around
    q = 0; each f in +-force_range N.

    A slide coordinate gets the same number, read as metres; pass explicit ranges to factorize()
    for robots where that is wrong.
    """
    r = math.radians(float(joint_range_deg))
    F = float(force_range)
    if domain is None:
        out = {f"q{i}": (-r, r) for i in range(n)}
    else:
        out = {f"q{i}": (float(domain[0][i]), float(domain[1][i])) for i in range(n)}
    out.update({f"f{i}": (-F, F) for i in range(3)})
    return out


def factor_robot(
    robot: RobotModel,
    max_dim: int = 3,
    joint_range_deg: float = 30.0,
    force_range: float = 5.5,
    n_mesh: int = 10,
    domain: tuple[np.ndarray, np.ndarray] | None = None,
    gravity: bool = True,
    pattern: str = "force-last",
    law: str = "jt",
    task: str = "position",
    moment_range: float | None = None,
    scale=None,
) -> Factorization:
    """One layer of pools (the paper's Table I for Neurobot) where the law's terms allow, else
    a layered network (`spikeosc.factor.layered`) over the same input box. gravity=False: the
    law J^T f alone (a robot that compensates gravity itself). law "inertia" (J^T Lambda S^-1 f,
    S = `scale`) and task "pose" (f = force and moment, |moment| <= moment_range) are layered."""
    ranges = law_ranges(robot.n, joint_range_deg, force_range, domain)
    if robot.n <= ONE_LAYER_MAX_JOINTS and law == "jt" and task == "position":
        sym = task_force_law(derive(robot), gravity=gravity)
        try:
            return factorize(dict(zip(sym.outputs, sym.exprs)), ranges, max_dim=max_dim,
                             n_mesh=n_mesh, robot=robot.name)
        except FactorizationError as exc:
            if "maximum pool dimension" not in str(exc):
                raise
    from spikeosc.factor.layered import layered_factorization

    lo = np.array([ranges[f"q{i}"][0] for i in range(robot.n)])
    hi = np.array([ranges[f"q{i}"][1] for i in range(robot.n)])
    return layered_factorization(robot, lo, hi, float(force_range), max_dim=max_dim, n_mesh=n_mesh,
                                 gravity=gravity, pattern=pattern, law=law, task=task,
                                 moment_range=moment_range, scale=scale)
