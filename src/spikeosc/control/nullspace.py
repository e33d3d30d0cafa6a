"""The posture task of a redundant arm, run on the host in the null space of the position task.

A 7-joint arm has four joint-space directions that do not move the end effector; with the task
force alone they drift (40-64 deg measured on a Panda-class arm over 10 reaches) until a joint
limit or the edge of the neural domain. The host adds

    tau_null = N^T (kp (q_rest - q) - kd qdot),   N^T = I - J^T Jbar^T,   Jbar = M^-1 J^T Lambda,
    Lambda = (J M^-1 J^T)^-1,

the dynamically consistent null-space filter (Khatib 1987): it produces no end-effector
acceleration, so it leaves the position task untouched whatever its gains. It runs on the host,
not in neurons: it needs M(q) and J(q) at the measured state, which the host's model has (the
host already evaluates J for the PD law's xdot), and its damping must not pass through the
network's delay. The spiking network computes the position task's torques.

With the pose task (`task="pose"`) the filter uses the 6 x n Jacobian and the 6-D Lambda: on a
7-joint arm one joint-space direction is left (the elbow's swivel about the shoulder-wrist
line), and the posture PD acts in it alone. Lambda here is the same damped (J M^-1 J^T)^-1
that the inertia law uses (`control.osc.damped_inverse`, compiled: `damped_inverse_law`), so
the filter stays consistent with either law and bounded where the arm nears a singularity.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import asdict, dataclass

import numba
import numpy as np

from spikeosc.control.osc import LAMBDA_DAMPING, damped_inverse_law, task_jacobian


@dataclass(frozen=True)
class PostureGains:
    """Joint-space posture PD (N m/rad, N m s/rad per joint) and the posture it pulls to (rad)."""

    kp: tuple[float, ...]
    kd: tuple[float, ...]
    rest: tuple[float, ...]

    def to_dict(self) -> dict:
        return asdict(self)


@numba.njit(cache=True, nogil=True)
def posture_torque(J, M, q, dq, q_rest, kp, kd, out):
    """tau_null = N^T (kp (q_rest - q) - kd dq), N^T = I - J^T Jbar^T, Jbar = M^-1 J^T Lambda,
    Lambda = (J M^-1 J^T)^-1, for one robot (J (m, n), M (n, n), the rest (n,)) into out.

    The one implementation of the law: `PostureTask` (both engine backends) and the real-time
    driver (`spikeosc.links.drive`) call it. The position task's 3 x 3 Lambda^-1 gets 1e-9 on
    its diagonal, so an arm at a singularity (a direction it cannot move along) gets a bounded
    projection; the pose task's 6 x 6, whose smallest scaled inverse mass is far smaller (0.021
    on the FR3: position and orientation couple), is inverted damped (`damped_inverse_law`,
    the inertia law's LAMBDA_DAMPING), and Jbar^T u = Lambda^T y."""
    n = q.shape[0]
    m = J.shape[0]
    u = np.empty(n)
    for j in range(n):
        u[j] = kp[j] * (q_rest[j] - q[j]) - kd[j] * dq[j]
    MiJt = np.linalg.solve(M, np.ascontiguousarray(J.T))  # (n, m)
    Lam_inv = J @ MiJt
    # Jbar^T u = Lambda (M^-1 J^T)^T u = Lambda y, y = MiJt^T u
    y = MiJt.T @ u
    if m == 3:
        for i in range(3):
            Lam_inv[i, i] += 1e-9
        w = np.linalg.solve(Lam_inv, y)
    else:
        Lam = damped_inverse_law(Lam_inv, LAMBDA_DAMPING)
        w = np.empty(m)
        for i in range(m):
            t = 0.0
            for r in range(m):
                t += Lam[r, i] * y[r]
            w[i] = t
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += J[i, j] * w[i]
        out[j] = u[j] - s


# What the engine's compiled backend needs of a PostureTask (its gains as arrays); the backend
# calls `posture_torque` with them at the measured state.
PostureParams = namedtuple("PostureParams", ["kp", "kd", "rest"])


class PostureTask:
    """tau_null for B robots: __call__(q, qdot) -> (B, n), the projected posture PD."""

    def __init__(self, robot, gains: PostureGains, task: str = "position"):
        self.robot = robot
        self.task = task
        self.gains = gains
        self.kp = np.asarray(gains.kp, dtype=float)
        self.kd = np.asarray(gains.kd, dtype=float)
        self.rest = np.asarray(gains.rest, dtype=float)
        n = robot.n
        if not (self.kp.shape == self.kd.shape == self.rest.shape == (n,)):
            raise ValueError(f"posture gains need {n} values each")

    def __call__(self, q: np.ndarray, qdot: np.ndarray, f: np.ndarray | None = None) -> np.ndarray:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        qdot = np.atleast_2d(np.asarray(qdot, dtype=float))
        out = np.empty_like(q)
        for b in range(q.shape[0]):
            M = self.robot.mass_matrix(q[b])
            J = task_jacobian(self.robot, q[b], self.task)
            posture_torque(J, M, np.ascontiguousarray(q[b]), np.ascontiguousarray(qdot[b]),
                           self.rest, self.kp, self.kd, out[b])
        return out

    def compiled_params(self) -> PostureParams:
        """This term for the engine's compiled backend (`spikeosc.engine.compiled`), which calls
        `posture_torque` with the host's J of the episode's task (3 x n, or 6 x n for the pose)."""
        return PostureParams(self.kp, self.kd, self.rest)
