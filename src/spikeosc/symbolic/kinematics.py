"""Closed-form forward kinematics and gravity of a MuJoCo body tree, in the controller's q.

The tree is walked in body order (MuJoCo numbers a parent before its children). Each body's frame is
its parent's frame times Trans(body_pos) Rot(body_quat) and then its joints in order: a hinge is
Trans(p) Rot(axis, theta) Trans(-p) about its anchor p, a slide is Trans(axis * s). Joint positions
are written in q through qpos = A^-1 q, so a tendon-driven coordinate such as Neurobot's forearm
angle q2 = q1 + e enters directly.

Orientations are kept in a normal form R = Rot(a1, t1) ... Rot(am, tm) F with F a fixed numeric
rotation: a joint rotation that follows F is moved in front of it as Rot(F b, t) F. Consecutive
rotations about the same axis are then merged by adding their angles, which is what turns
Neurobot's cos(q1) cos(q2 - q1) - sin(q1) sin(q2 - q1) into cos(q2) without any trigonometric
simplification (slow and unreliable in sympy), and a planar arm's chain into cos(q0 + q1).

Numbers are taken from the compiled model as floats; values within 1e-12 of an integer become exact
integers so that aligned axes and identity rotations give clean expressions.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import sympy as sp

SNAP = 1e-12
AXIS_TOL = 1e-9


def num(v: float) -> sp.Expr:
    r = round(float(v))
    if abs(float(v) - r) < SNAP:
        return sp.Integer(r)
    return sp.Float(float(v))


def _snap(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    r = np.round(a)
    close = np.abs(a - r) < SNAP
    a[close] = r[close]
    return a


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return _snap(out.reshape(3, 3))


def _axis_rotation(axis: np.ndarray, angle: sp.Expr) -> sp.Matrix:
    """Rodrigues' formula; for a coordinate axis the entries come out exact (cos, sin, 0, 1)."""
    a = [num(v) for v in axis]
    c, s = sp.cos(angle), sp.sin(angle)
    K = sp.Matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    av = sp.Matrix(a)
    return c * sp.eye(3) + s * K + (1 - c) * (av * av.T)


@dataclass
class _Frame:
    """A body frame: world point = t + R(local), R in the normal form (joint rotations, fixed)."""

    t: sp.Matrix
    joints: tuple[tuple[np.ndarray, sp.Expr], ...]
    fixed: np.ndarray

    def matrix(self) -> sp.Matrix:
        R = sp.eye(3)
        for axis, angle in self.joints:
            R = R * _axis_rotation(axis, angle)
        return R * sp.Matrix(3, 3, [num(v) for v in self.fixed.ravel()])

    def translate(self, d: np.ndarray, scale: sp.Expr = sp.Integer(1)) -> "_Frame":
        d = _snap(d)
        if not np.any(d):
            return self
        step = self.matrix() * sp.Matrix([num(v) for v in d]) * scale
        return _Frame(self.t + step, self.joints, self.fixed)

    def rotate_fixed(self, F: np.ndarray) -> "_Frame":
        return _Frame(self.t, self.joints, _snap(self.fixed @ F))

    def rotate_joint(self, axis: np.ndarray, angle: sp.Expr) -> "_Frame":
        a = _snap(self.fixed @ (np.asarray(axis, float) / np.linalg.norm(axis)))
        joints = list(self.joints)
        if joints:
            last_axis, last_angle = joints[-1]
            if np.allclose(a, last_axis, atol=AXIS_TOL):
                joints[-1] = (last_axis, last_angle + angle)
                return _Frame(self.t, tuple(joints), self.fixed)
            if np.allclose(a, -last_axis, atol=AXIS_TOL):
                joints[-1] = (last_axis, last_angle - angle)
                return _Frame(self.t, tuple(joints), self.fixed)
        joints.append((a, angle))
        return _Frame(self.t, tuple(joints), self.fixed)


def body_frames(m: mujoco.MjModel, qpos: list[sp.Expr]) -> list[_Frame]:
    """Symbolic frame of every body (index = body id), given qpos as expressions."""
    frames = [_Frame(sp.zeros(3, 1), (), np.eye(3))]
    for b in range(1, m.nbody):
        fr = frames[int(m.body_parentid[b])]
        fr = fr.translate(m.body_pos[b]).rotate_fixed(_quat_to_mat(m.body_quat[b]))
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
            theta = qpos[int(m.jnt_qposadr[j])]
            if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE):
                p = m.jnt_pos[j]
                fr = fr.translate(p).rotate_joint(m.jnt_axis[j], theta).translate(-p)
            else:  # slide (RobotModel admits only hinge and slide)
                fr = fr.translate(m.jnt_axis[j], theta)
        frames.append(fr)
    return frames


def point_in_body(frame: _Frame, local: np.ndarray) -> sp.Matrix:
    return frame.translate(local).t
