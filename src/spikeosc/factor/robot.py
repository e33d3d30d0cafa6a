"""factor_robot(): a RobotModel's task-force law J^T f + Gamma_g, derived and factorized."""

from __future__ import annotations

import math

from spikeosc.factor.core import factorize
from spikeosc.factor.pools import Factorization
from spikeosc.robots.model import RobotModel
from spikeosc.symbolic import derive, task_force_law


def law_ranges(n: int, joint_range_deg: float, force_range: float) -> dict[str, tuple[float, float]]:
    """Input box centred on q = 0: each q in +-joint_range_deg degrees (in rad), each f in +-force_range N.

    A slide coordinate gets the same number, read as metres; pass explicit ranges to factorize()
    for robots where that is wrong.
    """
    r = math.radians(float(joint_range_deg))
    F = float(force_range)
    out = {f"q{i}": (-r, r) for i in range(n)}
    out.update({f"f{i}": (-F, F) for i in range(3)})
    return out


def factor_robot(
    robot: RobotModel,
    max_dim: int = 3,
    joint_range_deg: float = 30.0,
    force_range: float = 5.5,
    n_mesh: int = 10,
) -> Factorization:
    law = task_force_law(derive(robot))
    ranges = law_ranges(robot.n, joint_range_deg, force_range)
    return factorize(
        dict(zip(law.outputs, law.exprs)), ranges, max_dim=max_dim, n_mesh=n_mesh, robot=robot.name
    )
