"""RobotModel: a MuJoCo model plus the linear map between MuJoCo's qpos and the controller's q.

The controller's coordinates are the actuators' transmission lengths: an actuator acting on a
hinge/slide joint measures that joint's position, one acting on a fixed tendon measures the
tendon's length sum_k coef_k qpos_k. Stacking one row per actuator gives q = A qpos. For Neurobot
this is (q0, q1, q2 = q1 + e). Torques in q are transmission forces (actuator force before the
gear), so generalized forces map as qfrc = A^T tau and, conversely, tau = A^-T qfrc; velocities and
Jacobians map with A^-1 (qvel = A^-1 qdot, J_q = J_qvel A^-1).

Which joints are the robot's: the arm is the chain of hinge and slide joints from the world to the
end-effector site's body. Every other joint is part of the world, not of q: free or ball joints of
objects in the scene (a drawing surface), and joints that hang off the chain (a gripper's finger
slides). The arm's actuators are those whose transmission acts on the arm's joints (a joint, or a
fixed tendon over arm joints only); actuators on other joints or tendons are left out of q, so the
Plant never sets their control (it stays 0) and their joints move passively. A model without
actuators is controlled in its arm-joint coordinates (A = I). `qpos_adr` and `dof_adr` index the
arm's entries of MuJoCo's qpos and qvel, `actuator_ids` the arm's actuators, and A is square over
them.

The arm's actuators must be torque sources (MuJoCo <motor>: gain 1, no bias, no dynamics), since the
controller commands torques. Position or velocity servos (Menagerie's arms ship with them) are
refused with a one-line error, or rewritten into motors on loading with
``from_file(..., torque_actuators=True)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

BUILTIN_ROBOTS = ("neurobot", "fr3", "ur5e")

# Coordinates, lengths, masses and inertias larger than this are typos or unit mistakes (mm for m,
# g for kg); no articulated arm has a link of a thousand kilometres.
ABSURD = 1e6

_HINGE_SLIDE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


class ModelError(ValueError):
    """A robot model file that cannot be used (unparsable, unsupported joints, missing site)."""


def builtin_path(name: str) -> Path:
    if name not in BUILTIN_ROBOTS:
        raise ModelError(f"unknown robot {name!r}; expected one of {', '.join(BUILTIN_ROBOTS)}")
    return Path(str(resources.files("spikeosc.robots").joinpath(f"{name}.xml")))


def _name(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int, label: str) -> str:
    """`label 'name'` for messages, or `label #i` for an unnamed element."""
    nm = mujoco.mj_id2name(m, kind, int(i))
    return f"{label} {nm!r}" if nm else f"{label} #{int(i)}"


def _body(m, b):
    return _name(m, mujoco.mjtObj.mjOBJ_BODY, b, "body")


def _joint(m, j):
    return _name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint")


def _actuator(m, i):
    return _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i, "actuator")


def _chain_bodies(m: mujoco.MjModel, body: int) -> list[int]:
    """Bodies from the world's child down to `body` (root first), world excluded."""
    chain = []
    b = int(body)
    while b != 0:
        chain.append(b)
        b = int(m.body_parentid[b])
    return chain[::-1]


def _arm_joints(m: mujoco.MjModel, site_id: int) -> list[int]:
    """Hinge and slide joints on the chain from the world to the site's body, root first.

    Raises ModelError for a site on the world body, a ball or free joint inside the chain, and a
    site that no joint moves.
    """
    site = _name(m, mujoco.mjtObj.mjOBJ_SITE, site_id, "site")
    body = int(m.site_bodyid[site_id])
    if body == 0:
        raise ModelError(f"{site} is on the world body; expected a site on a body the robot's joints move")
    joints = []
    for b in _chain_bodies(m, body):
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
            if int(m.jnt_type[j]) not in _HINGE_SLIDE:
                kind = "free" if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE) else "ball"
                raise ModelError(
                    f"{_joint(m, j)} of {_body(m, b)} is a {kind} joint inside the arm's chain to {site}; "
                    "expected hinge or slide joints only"
                )
            joints.append(j)
    if not joints:
        raise ModelError(
            f"{site} is on {_body(m, body)}, which no hinge or slide joint moves; "
            "expected a site on a link of the arm"
        )
    return joints


def _actuator_joints(m: mujoco.MjModel, i: int) -> list[int]:
    """Joints that actuator i's transmission acts on (joint or fixed tendon)."""
    trn = int(m.actuator_trntype[i])
    obj = int(m.actuator_trnid[i, 0])
    if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
        return [obj]
    if trn == int(mujoco.mjtTrn.mjTRN_TENDON):
        adr, num = int(m.tendon_adr[obj]), int(m.tendon_num[obj])
        out = []
        for w in range(adr, adr + num):
            if int(m.wrap_type[w]) != int(mujoco.mjtWrap.mjWRAP_JOINT):
                raise ModelError(f"{_actuator(m, i)} drives a spatial tendon; only fixed tendons are supported")
            out.append(int(m.wrap_objid[w]))
        return out
    raise ModelError(
        f"{_actuator(m, i)} has transmission type {mujoco.mjtTrn(trn).name}; expected a joint or a fixed tendon"
    )


def _arm_actuators(m: mujoco.MjModel, joints: list[int]) -> list[int]:
    """Actuators whose transmission acts on the arm's joints only; others are the world's."""
    arm = set(joints)
    out = []
    for i in range(m.nu):
        acts = set(_actuator_joints(m, i))
        if acts <= arm:
            out.append(i)
        elif acts & arm:
            raise ModelError(
                f"{_actuator(m, i)} acts on arm joints and on joints off the arm's chain together; "
                "expected each actuator to act on the arm or off it"
            )
    return out


def _transmission_matrix(m: mujoco.MjModel, actuators: list[int]) -> np.ndarray:
    """Rows of A (q = A qpos, over all of qpos), one per arm actuator, from joint and fixed-tendon
    transmissions."""
    A = np.zeros((len(actuators), m.nq))
    for r, i in enumerate(actuators):
        obj = m.actuator_trnid[i, 0]
        if int(m.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            A[r, m.jnt_qposadr[obj]] = 1.0
        else:
            for w in range(m.tendon_adr[obj], m.tendon_adr[obj] + m.tendon_num[obj]):
                A[r, m.jnt_qposadr[m.wrap_objid[w]]] += m.wrap_prm[w]
    return A


def _is_torque_motor(m: mujoco.MjModel, i: int) -> bool:
    """True for an actuator whose force is gain 1 times its control: MuJoCo's <motor>."""
    return (int(m.actuator_dyntype[i]) == int(mujoco.mjtDyn.mjDYN_NONE)
            and int(m.actuator_gaintype[i]) == int(mujoco.mjtGain.mjGAIN_FIXED)
            and m.actuator_gainprm[i, 0] == 1.0
            and (int(m.actuator_biastype[i]) == int(mujoco.mjtBias.mjBIAS_NONE)
                 or not np.any(m.actuator_biasprm[i, :3])))


# The numbers that place and weigh the bodies; (model attribute, element kind, label).
_NUMBER_FIELDS = (
    ("body_pos", mujoco.mjtObj.mjOBJ_BODY, "pos"),
    ("body_quat", mujoco.mjtObj.mjOBJ_BODY, "quat"),
    ("body_ipos", mujoco.mjtObj.mjOBJ_BODY, "inertial pos"),
    ("body_iquat", mujoco.mjtObj.mjOBJ_BODY, "inertial quat"),
    ("body_mass", mujoco.mjtObj.mjOBJ_BODY, "mass"),
    ("body_inertia", mujoco.mjtObj.mjOBJ_BODY, "inertia"),
    ("jnt_pos", mujoco.mjtObj.mjOBJ_JOINT, "pos"),
    ("jnt_axis", mujoco.mjtObj.mjOBJ_JOINT, "axis"),
    ("site_pos", mujoco.mjtObj.mjOBJ_SITE, "pos"),
)
_KIND_LABEL = {mujoco.mjtObj.mjOBJ_BODY: "body", mujoco.mjtObj.mjOBJ_JOINT: "joint",
               mujoco.mjtObj.mjOBJ_SITE: "site"}


def _check_numbers(m: mujoco.MjModel) -> None:
    """Non-finite or absurd numbers in the model's geometry and inertia (MuJoCo accepts NaN)."""
    for attr, kind, label in _NUMBER_FIELDS:
        a = np.asarray(getattr(m, attr), dtype=float)
        rows = a.reshape(a.shape[0], -1)
        bad = ~np.isfinite(rows) | (np.abs(np.nan_to_num(rows, nan=0.0)) > ABSURD)
        for r in np.flatnonzero(bad.any(axis=1)):
            vals = " ".join(f"{v:g}" for v in rows[r])
            raise ModelError(
                f"{_name(m, kind, r, _KIND_LABEL[kind])} has {label} {vals}; "
                f"expected finite numbers with |v| <= {ABSURD:g}"
            )


def validate_model(robot: "RobotModel") -> None:
    """Refuse a model that would give wrong numbers downstream, before any costly work.

    Checks (each failure is a one-line ModelError naming the element): non-finite or absurd
    (|v| > 1e6) body pos/quat/inertial/mass/inertia, joint pos/axis and site pos; an end-effector
    site on the world body or on a body that no arm joint moves; a ball or free joint inside the
    arm's chain; a zero gear on an arm actuator; and a `home` keyframe that puts a limited arm
    joint outside its range.
    """
    m = robot.model
    _check_numbers(m)
    _arm_joints(m, robot.site_id)
    for i in robot.actuator_ids:
        if m.actuator_gear[i, 0] == 0.0:
            raise ModelError(f"{_actuator(m, i)} has gear 0; expected a nonzero gear")
    k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    if k >= 0:
        qpos = m.key_qpos[k]
        for j, adr in zip(robot.joint_ids, robot.qpos_adr):
            v = qpos[adr]
            lo, hi = m.jnt_range[j]
            if not np.isfinite(v) or (m.jnt_limited[j] and not lo - 1e-9 <= v <= hi + 1e-9):
                raise ModelError(
                    f"keyframe 'home' puts {_joint(m, j)} at {v:g}, outside its range [{lo:g}, {hi:g}]"
                )


def _load_spec(path: Path) -> mujoco.MjSpec:
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        detail = " ".join(str(exc).split())[:240] or type(exc).__name__
        raise ModelError(f"cannot parse model file {str(path)!r}: {detail}") from None


def _compile(spec: mujoco.MjSpec, path: Path) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as exc:
        detail = " ".join(str(exc).split())[:240] or type(exc).__name__
        raise ModelError(f"cannot compile the edited model of {str(path)!r}: {detail}") from None


def _motorize(spec: mujoco.MjSpec, m: mujoco.MjModel, actuators: list[int]) -> list[str]:
    """Rewrite the given actuators of `spec` (ids in the compiled `m`) as <motor>s; their names.

    The torque limit becomes the motor's ctrlrange: the actuator's forcerange where it has one,
    else its joint's actuatorfrcrange (over |gear|), else none. The servo's ctrlrange was a
    position range and means nothing for a motor.
    """
    names = []
    for i in actuators:
        act = spec.actuators[i]
        gear = abs(float(m.actuator_gear[i, 0])) or 1.0
        act.dyntype = mujoco.mjtDyn.mjDYN_NONE
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_NONE
        gain = np.zeros(len(act.gainprm))
        gain[0] = 1.0
        act.gainprm = gain
        act.biasprm = np.zeros(len(act.biasprm))
        act.inheritrange = 0.0
        j = int(m.actuator_trnid[i, 0])
        if m.actuator_forcelimited[i]:
            act.ctrlrange = np.array(m.actuator_forcerange[i], dtype=float)
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        elif (int(m.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_JOINT) and m.jnt_actfrclimited[j]):
            act.ctrlrange = np.array(m.jnt_actfrcrange[j], dtype=float) / gear
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        else:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"#{i}")
    return names


@dataclass
class RobotModel:
    """A serial robot for task-space control: MuJoCo model, end-effector site and q <-> qpos map.

    Parameters
    ----------
    model : mujoco.MjModel
        The compiled model (robot and any scene objects).
    site : str
        Name of the end-effector site.
    name : str
        Human name, for logs and file headers.
    path : Path or None
        The file the model was read from. When `edits` is not empty, the file alone does not
        reproduce `model` (a site was added, servos were made motors): use `model` itself, as
        the Plant does.
    edits : tuple of str
        What `from_file` changed relative to the file, one line each; empty for an unedited file.
    """

    model: mujoco.MjModel
    site: str
    name: str = "robot"
    path: Path | None = None
    edits: tuple[str, ...] = ()
    A: np.ndarray = field(init=False)
    Ainv: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        m = self.model
        _check_numbers(m)
        self.site_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, self.site)
        if self.site_id < 0:
            sites = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in range(m.nsite)]
            raise ModelError(f"site {self.site!r} not found in the model; sites are {sites}")
        robot_joints = _arm_joints(m, self.site_id)
        self.joint_ids = np.array(robot_joints, dtype=np.int64)
        self.qpos_adr = np.array([m.jnt_qposadr[j] for j in robot_joints], dtype=np.int64)
        self.dof_adr = np.array([m.jnt_dofadr[j] for j in robot_joints], dtype=np.int64)
        actuators = _arm_actuators(m, robot_joints)
        if m.nu and not actuators:
            names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot_joints]
            raise ModelError(
                f"no actuator acts on the arm's joints {names}; expected one motor per arm degree of freedom"
            )
        self.actuator_ids = np.array(actuators, dtype=np.int64)
        for i in actuators:
            if not _is_torque_motor(m, i):
                raise ModelError(
                    f"{_actuator(m, i)} is not a torque motor (gain {m.actuator_gainprm[i, 0]:g}, "
                    f"bias {' '.join(f'{v:g}' for v in m.actuator_biasprm[i, :3])}); expected <motor> "
                    "actuators on the arm, or load with torque_actuators=True to convert them"
                )
        full = _transmission_matrix(m, actuators) if m.nu else np.eye(m.nq)[self.qpos_adr]
        self.A = full[:, self.qpos_adr]
        if self.A.shape[0] != self.A.shape[1] or abs(np.linalg.det(self.A)) < 1e-12:
            raise ModelError(
                f"the actuators' transmissions give a {self.A.shape[0]}x{self.A.shape[1]} map "
                "q = A qpos that is not invertible; need one actuator per degree of freedom"
            )
        self.Ainv = np.linalg.inv(self.A)
        validate_model(self)
        self._data = mujoco.MjData(m)

    # ----------------------------------------------------------------------------- construction
    @classmethod
    def from_file(cls, path: str | Path, site: str | None = None, name: str | None = None, *,
                  body: str | None = None, offset=None, torque_actuators: bool = False) -> "RobotModel":
        """Load an MJCF (or URDF) file as a robot.

        Parameters
        ----------
        path : str or Path
            Model file.
        site : str, optional
            End-effector site. Without `body`: an existing site (default "ee" if present, else
            the last site). With `body`: the name of the site to add (default "ee").
        name : str, optional
            Human name (default: the file's stem).
        body : str, optional
            For models without a suitable site (a URDF): the end-effector body; a site is added
            to it at `offset` with mujoco.MjSpec, so everything downstream sees an ordinary site.
        offset : sequence of 3 floats, optional
            The site's position (x, y, z) in the body's frame, m; default the body's origin.
        torque_actuators : bool
            Rewrite the arm's position/velocity servos as torque motors (see `_motorize`) instead
            of refusing them. Recorded in `edits`.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"model file {str(path)!r} does not exist")
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as exc:  # mujoco raises ValueError with a multi-line message
            detail = " ".join(str(exc).split())[:240] or type(exc).__name__
            raise ModelError(f"cannot parse model file {str(path)!r}: {detail}") from None
        edits: list[str] = []
        spec = None
        if offset is not None and body is None:
            raise ModelError("an end-effector offset needs the body it is measured in (body=...)")
        if body is not None:
            spec = _load_spec(path)
            target = spec.body(body)
            if target is None or body == "world":
                bodies = [b.name for b in spec.bodies if b.name and b.name != "world"]
                raise ModelError(f"body {body!r} not found in {str(path)!r}; bodies are {bodies}")
            site = site or "ee"
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0:
                raise ModelError(f"site {site!r} already exists in {str(path)!r}; name the new site otherwise")
            pos = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
            if pos.shape != (3,) or not np.all(np.isfinite(pos)):
                raise ModelError(f"end-effector offset {offset!r} is not three finite numbers (x, y, z)")
            target.add_site(name=site, pos=pos)
            model = _compile(spec, path)
            edits.append(f"site {site!r} added to body {body!r} at {pos.tolist()}")
        if site is None:
            if model.nsite == 0:
                raise ModelError(f"model file {str(path)!r} has no site to use as end effector; give body= and offset=")
            site = "ee" if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee") >= 0 else (
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite - 1)
            )
        if torque_actuators:
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
            if sid >= 0:
                servos = [i for i in _arm_actuators(model, _arm_joints(model, sid))
                          if not _is_torque_motor(model, i)]
                if servos:
                    spec = spec or _load_spec(path)
                    names = _motorize(spec, model, servos)
                    model = _compile(spec, path)
                    edits.append(f"actuators {names} converted to torque motors")
        return cls(model=model, site=site, name=name or path.stem, path=path, edits=tuple(edits))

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

    # ----------------------------------------------------------------------------- model data in q
    def _transmission(self, i: int) -> tuple[str, int]:
        """Coordinate i's own transmission: ("dof", dof index) or ("tendon", tendon index)."""
        m = self.model
        if m.nu == 0:
            return "dof", int(self.dof_adr[i])
        a = int(self.actuator_ids[i])
        obj = int(m.actuator_trnid[a, 0])
        if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            return "dof", int(m.jnt_dofadr[obj])
        return "tendon", obj

    def _per_coordinate(self, dof_field: str, tendon_field: str) -> np.ndarray:
        m = self.model
        out = np.empty(self.n)
        for i in range(self.n):
            kind, k = self._transmission(i)
            out[i] = getattr(m, dof_field if kind == "dof" else tendon_field)[k]
        return out

    def joint_damping(self) -> np.ndarray:
        """Viscous damping on each coordinate's own joint or tendon, (n,), N m s/rad.

        Values the model puts on other dofs (a passive joint inside a tendon) are not shown.
        """
        return self._per_coordinate("dof_damping", "tendon_damping")

    def joint_frictionloss(self) -> np.ndarray:
        """Coulomb friction (MuJoCo frictionloss) on each coordinate's joint or tendon, (n,), N m."""
        return self._per_coordinate("dof_frictionloss", "tendon_frictionloss")

    def armature(self) -> np.ndarray:
        """Rotor inertia on each coordinate's joint or tendon, (n,), kg m^2."""
        return self._per_coordinate("dof_armature", "tendon_armature")

    def joint_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (n,), in q coordinates; -inf/+inf where unlimited (copies: the caller
        may change them).

        A coordinate that is a sum of joints (a fixed tendon) gets the interval sum of its joints'
        ranges, narrowed by the tendon's own range where it has one. Read from the model once
        (every engine run's divergence guard asks; ~30 us a time): the ranges are part of the
        robot's definition, not changed after it is built.
        """
        if getattr(self, "_ranges", None) is None:
            self._ranges = self._read_joint_ranges()
        return self._ranges[0].copy(), self._ranges[1].copy()

    def _read_joint_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        m = self.model
        jlo = np.where(m.jnt_limited[self.joint_ids], m.jnt_range[self.joint_ids, 0], -np.inf)
        jhi = np.where(m.jnt_limited[self.joint_ids], m.jnt_range[self.joint_ids, 1], np.inf)
        lo, hi = np.zeros(self.n), np.zeros(self.n)
        for i in range(self.n):
            for c, a, b in zip(self.A[i], jlo, jhi):
                if c == 0.0:
                    continue
                lo[i] += c * (a if c > 0 else b)
                hi[i] += c * (b if c > 0 else a)
            kind, k = self._transmission(i)
            if kind == "tendon" and m.tendon_limited[k]:
                lo[i] = max(lo[i], m.tendon_range[k, 0])
                hi[i] = min(hi[i], m.tendon_range[k, 1])
        return lo, hi

    def torque_limits(self) -> np.ndarray:
        """Largest torque each coordinate's actuator can apply in both directions, (n,), N m.

        The smallest of: |gear| times the actuator's ctrlrange (a motor's force is its control)
        and forcerange, and the joint's actuatorfrcrange; +inf where none of these is set. An
        asymmetric range counts with its smaller side.
        """
        m = self.model
        out = np.full(self.n, np.inf)
        if m.nu == 0:
            return out
        for r, a in enumerate(self.actuator_ids):
            gear = abs(float(m.actuator_gear[a, 0]))
            if m.actuator_ctrllimited[a]:
                lo, hi = m.actuator_ctrlrange[a]
                out[r] = min(out[r], gear * min(-lo, hi))
            if m.actuator_forcelimited[a]:
                lo, hi = m.actuator_forcerange[a]
                out[r] = min(out[r], gear * min(-lo, hi))
            kind, _ = self._transmission(r)
            j = int(m.actuator_trnid[a, 0])
            if kind == "dof" and m.jnt_actfrclimited[j]:
                lo, hi = m.jnt_actfrcrange[j]
                out[r] = min(out[r], min(-lo, hi))
        return np.maximum(out, 0.0)

    def keyframe(self, name: str = "home") -> np.ndarray | None:
        """The named keyframe's posture in q coordinates, (n,); None if the model has no such key."""
        k = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, name)
        if k < 0:
            return None
        return self.qpos_to_q(self.model.key_qpos[k][self.qpos_adr])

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

    def pose_terms(self, q_row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, R, J6) at one configuration: the site's position, its orientation (3x3, world
        from site) and the 6 x n Jacobian [linear; angular] in world axes (angular rows: the
        site frame's angular velocity, omega = J6[3:] qdot)."""
        m, d = self.model, self._data
        d.qpos[self.qpos_adr] = self.Ainv @ np.asarray(q_row, dtype=float)
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp = np.empty((3, m.nv))
        jacr = np.empty((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, self.site_id)
        J6 = np.vstack([jacp[:, self.dof_adr], jacr[:, self.dof_adr]]) @ self.Ainv
        return (d.site_xpos[self.site_id].copy(), d.site_xmat[self.site_id].reshape(3, 3).copy(), J6)
