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
that the inertia law uses (`control.osc.damped_inverse`), so the filter stays consistent with
either law and bounded where the arm nears a singularity.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from spikeosc.control.osc import damped_inverse, task_jacobian


@dataclass(frozen=True)
class PostureGains:
    """Joint-space posture PD (N m/rad, N m s/rad per joint) and the posture it pulls to (rad)."""

    kp: tuple[float, ...]
    kd: tuple[float, ...]
    rest: tuple[float, ...]

    def to_dict(self) -> dict:
        return asdict(self)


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
        q = np.atleast_2d(q)
        qdot = np.atleast_2d(qdot)
        out = np.empty_like(q)
        n = q.shape[1]
        for b in range(q.shape[0]):
            M = self.robot.mass_matrix(q[b])
            J = task_jacobian(self.robot, q[b], self.task)
            Minv_Jt = np.linalg.solve(M, J.T)
            Lam = damped_inverse(J @ Minv_Jt)  # damped: an arm that cannot move along every axis
            Jbar = Minv_Jt @ Lam
            tau0 = self.kp * (self.rest - q[b]) - self.kd * qdot[b]
            out[b] = (np.eye(n) - J.T @ Jbar.T) @ tau0
        return out
