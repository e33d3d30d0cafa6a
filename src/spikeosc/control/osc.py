"""Task-space control: the PD law that makes f* (paper eq. 4) and the analytical law (eq. 1-2).

The host computes f* = kp (x_des - x) - kv xdot from measured state; a controller maps (q, f*) to
joint torques. `AnalyticalController` does it exactly, Gamma = J(q)^T f* + Gamma_g(q); the neural
controller approximates the same map with spiking pools and has the same call shape.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import asdict, dataclass

import numba
import numpy as np

from spikeosc.robots.model import RobotModel


@dataclass(frozen=True)
class Gains:
    """Task-space PD gains (N/m, N s/m) and the force domain of the controller (N).

    There is no inertia model (as in the paper), so one set of gains must be stable over every
    configuration. For Neurobot the task-space inertia Lambda(q) = (J M^-1 J^T)^-1 has eigenvalues
    from 0.51 kg up to 2.8 kg over 95 % of |q_i| <= 30 deg (4.5 kg only at the folded corner
    q1 = +30, q2 = -30 deg); `task_inertia_range` computes this. kp = 60 N/m puts the lightest
    direction at 11 rad/s, far below what a 1 kHz loop with a few ms of filtering and neural
    latency tolerates; kv = 24 N s/m = 2 sqrt(kp * 2.4 kg) is critical damping for a 2.4 kg
    direction, so nearly every direction everywhere is overdamped (zeta >= 0.92 up to the 95th
    percentile, 0.73 at the worst corner): the paper's "marginally overdamped" (IV.B). Higher kp
    tracks better on the analytical controller but amplifies encoder and spike noise through kv.
    The force clip of 5.5 N is the neural domain (paper III.B).
    """

    kp: tuple[float, float, float] = (60.0, 60.0, 60.0)
    kv: tuple[float, float, float] = (24.0, 24.0, 24.0)
    force_limit: float = 5.5

    def to_dict(self) -> dict:
        return asdict(self)


@numba.njit(cache=True, nogil=True)
def task_velocity(J, dq, xdot):
    """xdot = J dq for one robot (J (3, n)), summed over joints in order."""
    for i in range(3):
        v = 0.0
        for j in range(dq.shape[0]):
            v += J[i, j] * dq[j]
        xdot[i] = v


@numba.njit(cache=True, nogil=True)
def pd_force(x, xdot, x_des, v_des, kp, kv, force_limit, f):
    """f = clip(kp (x_des - x) - kv (xdot - v_des), +-force_limit) for one robot (paper eq. 4
    with v_des = 0); returns the clipped axes as a bit mask (bit i: axis i).

    The one implementation of the task PD law: `TaskPD` (the Python backend), the engine's
    compiled backend and the real-time driver (`task_force`) call it."""
    mask = 0
    for i in range(3):
        fi = kp[i] * (x_des[i] - x[i]) - kv[i] * (xdot[i] - v_des[i])
        if fi > force_limit:
            fi = force_limit
            mask |= 1 << i
        elif fi < -force_limit:
            fi = -force_limit
            mask |= 1 << i
        f[i] = fi
    return mask


@numba.njit(cache=True, nogil=True)
def task_force(x, J, dq, x_des, v_des, kp, kv, force_limit, xdot, f):
    """xdot = J dq and f = `pd_force` for one robot; returns the clipped-axes bit mask."""
    task_velocity(J, dq, xdot)
    return pd_force(x, xdot, x_des, v_des, kp, kv, force_limit, f)


class TaskPD:
    """f* = kp (x_des - x) - kv xdot, clipped to |f_i| <= force_limit (`pd_force`); clips are
    counted."""

    def __init__(self, gains: Gains):
        self.gains = gains
        self.kp = np.asarray(gains.kp, dtype=float)
        self.kv = np.asarray(gains.kv, dtype=float)
        self.steps = 0
        self.clipped_steps = 0
        self.clipped_components = np.zeros(3, dtype=np.int64)

    def __call__(self, x: np.ndarray, xdot: np.ndarray, x_des: np.ndarray,
                 v_des: np.ndarray | None = None) -> np.ndarray:
        """f* for (B, 3) or (3,) x and xdot (x_des, v_des broadcast to them)."""
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        x2 = np.atleast_2d(x)
        xd2 = np.ascontiguousarray(np.broadcast_to(np.asarray(xdot, dtype=float), x2.shape))
        des = np.ascontiguousarray(np.broadcast_to(np.asarray(x_des, dtype=float), x2.shape))
        vd = np.zeros_like(x2) if v_des is None else np.ascontiguousarray(
            np.broadcast_to(np.asarray(v_des, dtype=float), x2.shape))
        x2 = np.ascontiguousarray(x2)
        f = np.empty_like(x2)
        lim = float(self.gains.force_limit)
        for b in range(x2.shape[0]):
            self.count(pd_force(x2[b], xd2[b], des[b], vd[b], self.kp, self.kv, lim, f[b]))
        return f[0] if single else f

    def count(self, mask: int) -> None:
        """Count one robot's control step with clipped-axes bit mask `mask` (`pd_force`)."""
        self.steps += 1
        if mask:
            self.clipped_steps += 1
            for i in range(3):
                if mask >> i & 1:
                    self.clipped_components[i] += 1

    @property
    def clip_fraction(self) -> float:
        return self.clipped_steps / self.steps if self.steps else 0.0


@numba.njit(cache=True, nogil=True)
def analytical_torque(J, G, f, out):
    """Gamma = J^T f + Gamma_g for one robot into out: `AnalyticalController`'s law, called by it
    and by the engine's compiled backend."""
    for j in range(out.shape[0]):
        t = 0.0
        for i in range(3):
            t += J[i, j] * f[i]
        out[j] = t + G[j]


@numba.njit(cache=True, nogil=True)
def damping_torque(J, qdot, kv, out):
    """tau = -J^T kv J qdot for one robot into out: `TaskDamping`'s law."""
    v = np.empty(3)
    task_velocity(J, qdot, v)
    for i in range(3):
        v[i] = kv[i] * v[i]
    for j in range(out.shape[0]):
        t = 0.0
        for i in range(3):
            t += J[i, j] * v[i]
        out[j] = -t


# What the engine's compiled backend needs of TaskDamping and of AnalyticalController; it calls
# `damping_torque` and `analytical_torque` with them at the measured state.
DampingParams = namedtuple("DampingParams", ["kv"])
AnalyticalParams = namedtuple("AnalyticalParams", ["gravity"])


class TaskDamping:
    """The PD law's damping computed on the host: tau = -J(q)^T kv J(q) qdot.

    With it the network gets f* = kp (x_des - x) alone, so the damping never passes through the
    network's delay. A layered arm needs that: its task inertia spans a wider range than
    Neurobot's (UR5e at home: 0.63-5.1 kg), kv is set critical for the heaviest direction, and
    the lightest direction then closes a damping loop at kv / lambda_min = 163 rad/s, which 20-25
    ms of filter and transport delay turn into torque oscillation (UR5e neural y RMSE 1.75 cm
    against 0.60 cm analytical with the damping in the network). Neurobot's paper law keeps it
    in the network (kv / lambda_min = 47 rad/s).
    """

    def __init__(self, robot: RobotModel, kv: tuple[float, float, float]):
        self.robot = robot
        self.kv = np.asarray(kv, dtype=float)

    def __call__(self, q: np.ndarray, qdot: np.ndarray, f: np.ndarray | None = None) -> np.ndarray:
        q = np.atleast_2d(q)
        qdot = np.atleast_2d(qdot)
        out = np.empty_like(q)
        for b in range(q.shape[0]):
            damping_torque(self.robot.jacobian(q[b]), np.ascontiguousarray(qdot[b], dtype=float),
                           self.kv, out[b])
        return out

    def compiled_params(self) -> DampingParams:
        """This term for the engine's compiled backend (`spikeosc.engine.compiled`)."""
        return DampingParams(self.kv)


class AnalyticalController:
    """Gamma = J(q)^T f + Gamma_g(q), exact, from the robot model (paper eq. 1 and 2)."""

    name = "analytical"

    def __init__(self, robot: RobotModel):
        self.robot = robot

    def __call__(self, q: np.ndarray, f: np.ndarray) -> np.ndarray:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        f = np.atleast_2d(np.asarray(f, dtype=float))
        out = np.empty_like(q)
        for b in range(q.shape[0]):
            _, J, G = self.robot.task_terms(q[b])
            analytical_torque(J, G, np.ascontiguousarray(f[b]), out[b])
        return out

    def reset(self) -> None:
        pass

    def compiled_params(self) -> AnalyticalParams:
        """This controller for the engine's compiled backend: the law needs only the host's J and
        G at the measured state, which the backend computes."""
        return AnalyticalParams(True)


def task_inertia_range(robot: RobotModel, joint_limit: float, n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Smallest and largest eigenvalue of Lambda(q) over random q in |q_i| <= joint_limit (kg)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-joint_limit, joint_limit, (n, robot.n))
    M = robot.mass_matrix(q)
    J = robot.jacobian(q)
    lam = np.linalg.inv(J @ np.linalg.solve(M, np.swapaxes(J, 1, 2)))
    eig = np.linalg.eigvalsh(lam)
    return float(eig.min()), float(eig.max())
