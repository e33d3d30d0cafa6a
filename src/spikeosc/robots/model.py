"""RobotModel: a MuJoCo model plus the linear map between MuJoCo's qpos and the controller's q.

The controller's coordinates are the actuators' transmission lengths: an actuator acting on a
hinge/slide joint measures that joint's position, one acting on a fixed tendon measures the
tendon's length sum_k coef_k qpos_k. Stacking one row per actuator gives q = A qpos. For Neurobot
this is (q0, q1, q2 = q1 + e). Torques in q are transmission forces (actuator force before the
gear), so generalized forces map as qfrc = A^T tau and, conversely, tau = A^-T qfrc; velocities and
Jacobians map with A^-1 (qvel = A^-1 qdot, J_q = J_qvel A^-1).

A model without actuators is controlled in its joint coordinates (A = I).

The robot is the model's hinge and slide joints; other joints (free or ball joints of objects in
the scene, such as a drawing surface) are part of the world, not of q. `qpos_adr` and `dof_adr`
index the robot's entries of MuJoCo's qpos and qvel, and A is square over them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

BUILTIN_ROBOTS = ("neurobot",)


class ModelError(ValueError):
    """A robot model file that cannot be used (unparsable, unsupported joints, missing site)."""


def builtin_path(name: str) -> Path:
    if name not in BUILTIN_ROBOTS:
        raise ModelError(f"unknown robot {name!r}; expected one of {', '.join(BUILTIN_ROBOTS)}")
    return Path(str(resources.files("spikeosc.robots").joinpath(f"{name}.xml")))


def _transmission_matrix(m: mujoco.MjModel) -> np.ndarray:
    """Rows of A (q = A qpos, over all of qpos), one per actuator, from joint and fixed-tendon
    transmissions."""
    A = np.zeros((m.nu, m.nq))
    for i in range(m.nu):
        trn = int(m.actuator_trntype[i])
        obj = m.actuator_trnid[i, 0]
        if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
            A[i, m.jnt_qposadr[obj]] = 1.0
        elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
            adr, num = m.tendon_adr[obj], m.tendon_num[obj]
            for w in range(adr, adr + num):
                if int(m.wrap_type[w]) != int(mujoco.mjtWrap.mjWRAP_JOINT):
                    raise ModelError(
                        f"actuator {i} drives a spatial tendon; only fixed tendons are supported"
                    )
                A[i, m.jnt_qposadr[m.wrap_objid[w]]] += m.wrap_prm[w]
        else:
            raise ModelError(
                f"actuator {i} has transmission type {int(trn)}; expected a joint or a fixed tendon"
            )
    return A


@dataclass
class RobotModel:
    """A serial robot for task-space control: MuJoCo model, end-effector site and q <-> qpos map."""

    model: mujoco.MjModel
    site: str
    name: str = "robot"
    path: Path | None = None
    A: np.ndarray = field(init=False)
    Ainv: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        m = self.model
        robot_joints = [
            j for j in range(m.njnt)
            if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        ]
        if not robot_joints:
            raise ModelError("the model has no hinge or slide joints to control")
        self.joint_ids = np.array(robot_joints, dtype=np.int64)
        self.qpos_adr = np.array([m.jnt_qposadr[j] for j in robot_joints], dtype=np.int64)
        self.dof_adr = np.array([m.jnt_dofadr[j] for j in robot_joints], dtype=np.int64)
        self.site_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, self.site)
        if self.site_id < 0:
            sites = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in range(m.nsite)]
            raise ModelError(f"site {self.site!r} not found in the model; sites are {sites}")
        full = _transmission_matrix(m) if m.nu else np.eye(m.nq)[self.qpos_adr]
        others = np.setdiff1d(np.arange(m.nq), self.qpos_adr)
        if m.nu and np.any(full[:, others]):
            raise ModelError("an actuator drives a free or ball joint; only hinge and slide joints are supported")
        self.A = full[:, self.qpos_adr]
        if self.A.shape[0] != self.A.shape[1] or abs(np.linalg.det(self.A)) < 1e-12:
            raise ModelError(
                f"the actuators' transmissions give a {self.A.shape[0]}x{self.A.shape[1]} map "
                "q = A qpos that is not invertible; need one actuator per degree of freedom"
            )
        self.Ainv = np.linalg.inv(self.A)
        self._data = mujoco.MjData(m)

    # ----------------------------------------------------------------------------- construction
    @classmethod
    def from_file(cls, path: str | Path, site: str | None = None, name: str | None = None) -> "RobotModel":
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"model file {str(path)!r} does not exist")
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as exc:  # mujoco raises ValueError with a multi-line message
            detail = " ".join(str(exc).split())[:240] or type(exc).__name__
            raise ModelError(f"cannot parse model file {str(path)!r}: {detail}") from None
        if site is None:
            if model.nsite == 0:
                raise ModelError(f"model file {str(path)!r} has no site to use as end effector")
            site = "ee" if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee") >= 0 else (
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite - 1)
            )
        return cls(model=model, site=site, name=name or path.stem, path=path)

    @classmethod
    def builtin(cls, name: str = "neurobot") -> "RobotModel":
        return cls.from_file(builtin_path(name), site="ee", name=name)

    # ----------------------------------------------------------------------------- coordinates
    @property
    def n(self) -> int:
        """Number of controlled coordinates (= actuators = degrees of freedom)."""
        return self.A.shape[0]

    @property
    def coord_names(self) -> list[str]:
        return [f"q{i}" for i in range(self.n)]

    # These map between q and the robot's entries of qpos / qvel (qpos[qpos_adr], qfrc[dof_adr]).
    def q_to_qpos(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, dtype=float) @ self.Ainv.T

    def qpos_to_q(self, qpos: np.ndarray) -> np.ndarray:
        return np.asarray(qpos, dtype=float) @ self.A.T

    def tau_to_qfrc(self, tau: np.ndarray) -> np.ndarray:
        return np.asarray(tau, dtype=float) @ self.A

    def qfrc_to_tau(self, qfrc: np.ndarray) -> np.ndarray:
        return np.asarray(qfrc, dtype=float) @ self.Ainv

    # ----------------------------------------------------------------------------- batched queries
    def _batch(self, q: np.ndarray) -> tuple[np.ndarray, bool]:
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        if q.shape[-1] != self.n:
            raise ValueError(f"expected q with {self.n} coordinates, got shape {q.shape}")
        return q, single

    def _at(self, q_row: np.ndarray) -> mujoco.MjData:
        d = self._data
        d.qpos[self.qpos_adr] = self.Ainv @ q_row
        d.qvel[:] = 0.0
        return d

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector position, (B, 3) for q of shape (B, n); (3,) for (n,)."""
        q, single = self._batch(q)
        out = np.empty((q.shape[0], 3))
        for b, row in enumerate(q):
            d = self._at(row)
            mujoco.mj_kinematics(self.model, d)
            out[b] = d.site_xpos[self.site_id]
        return out[0] if single else out

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian dx/dq, (B, 3, n)."""
        q, single = self._batch(q)
        out = np.empty((q.shape[0], 3, self.n))
        jacp = np.empty((3, self.model.nv))
        for b, row in enumerate(q):
            d = self._at(row)
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_comPos(self.model, d)
            mujoco.mj_jacSite(self.model, d, jacp, None, self.site_id)
            out[b] = jacp[:, self.dof_adr] @ self.Ainv
        return out[0] if single else out

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Torque that holds the robot still against gravity (MuJoCo bias force at rest), (B, n)."""
        q, single = self._batch(q)
        out = np.empty((q.shape[0], self.n))
        for b, row in enumerate(q):
            d = self._at(row)
            mujoco.mj_forward(self.model, d)
            out[b] = self.Ainv.T @ d.qfrc_bias[self.dof_adr]
        return out[0] if single else out

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia in q coordinates (armature included), (B, n, n)."""
        q, single = self._batch(q)
        out = np.empty((q.shape[0], self.n, self.n))
        full = np.empty((self.model.nv, self.model.nv))
        for b, row in enumerate(q):
            d = self._at(row)
            mujoco.mj_forward(self.model, d)
            mujoco.mj_fullM(self.model, d, full)
            out[b] = self.Ainv.T @ full[np.ix_(self.dof_adr, self.dof_adr)] @ self.Ainv
        return out[0] if single else out

    def task_terms(self, q_row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, J, Gamma_g) at one configuration in one pass: the host's per-control-step query.

        Cheaper than calling fk, jacobian and gravity separately: one kinematics pass, and the
        gravity torque from recursive Newton-Euler at zero velocity (no full mj_forward).
        """
        m, d = self.model, self._data
        d.qpos[self.qpos_adr] = self.Ainv @ q_row
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        jacp = np.empty((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, None, self.site_id)
        bias = np.empty(m.nv)
        mujoco.mj_rne(m, d, 0, bias)
        return (d.site_xpos[self.site_id].copy(), jacp[:, self.dof_adr] @ self.Ainv,
                self.Ainv.T @ bias[self.dof_adr])
