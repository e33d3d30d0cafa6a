"""Task-space control: the PD law that makes f* (paper eq. 4) and the analytical law (eq. 1-2).

The host computes f* = kp (x_des - x) - kv xdot from measured state; a controller maps (q, f*) to
joint torques. `AnalyticalController` does it exactly, Gamma = J(q)^T f* + Gamma_g(q); the neural
controller approximates the same map with spiking pools and has the same call shape.

The full operational-space law (issue 17, the paper's Section V future work):
- law "inertia": Gamma = J^T Lambda(q) S^-1 f* + Gamma_g, Lambda = (J M^-1 J^T)^-1 (Khatib 1987)
  with a damped inverse near singularities (`damped_inverse`, `LAMBDA_DAMPING`) and S the
  nominal task mass (`nominal_task_mass`: the same gains mean the same stiffness);
- task "pose": J is 6 x n (linear rows, then angular), f* = (force, moment) from `PosePD`, the
  orientation error the rotation vector of R_des R^T (`orientation_error`), the orientation
  gains `OrientationGains` (robots.profile.derived_orientation_gains sizes them);
- the null-space posture task (control.nullspace.PostureTask) filtered with the same Lambda.
"""

from __future__ import annotations

import math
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
    """xdot = J dq for one robot (J (m, n): 3 position rows, or 6 pose rows), summed over joints
    in order."""
    for i in range(J.shape[0]):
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


# The integral's rate relative to the PD's bandwidth (`Tracking`): ki = kp omega / INTEGRAL_RATIO
# with omega = 2 kp / kv (the bandwidth of the direction the gains damp critically, the profile's
# rule), an integral time of INTEGRAL_RATIO / omega (0.5 s at the FR3's 10 rad/s). The PID on a
# mass m with kp = m omega^2, kv = 2 m omega has s^3 + 2 omega s^2 + omega^2 s + ki / m, stable
# (Routh) for ki < 2 kp omega: 5 keeps a factor of 10 below that for the critically damped
# direction, and lighter directions (kv / m larger) have more margin; fast enough to take a
# friction offset out within a 3 s hold (~1 s), slow enough not to chase the ramp.
INTEGRAL_RATIO = 5.0
# Largest share of the force (moment) clip the integral may hold (anti-windup): the FR3's
# Coulomb friction of 1.1 N m per joint needs a few N at the hand against a 6-cm clip of
# kp 0.06 = 3.3 x that; a half leaves the PD the other half to act on new errors.
INTEGRAL_SHARE = 0.5


@dataclass(frozen=True)
class Tracking:
    """What the host adds to the PD's f* to track a moving target (`TrackingTerms` computes it;
    off by default, the paper's f* = kp (x_des - x) - kv xdot).

    velocity_ff: + kv xdot_des (xdot_des from the target's consecutive samples, `TrackingTerms`):
      the damping acts on the velocity error, so a ramp is followed without the PD's steady lag
      kv / kp v (0.2 s times the reach speed at 10 rad/s). With the damping on the host
      (TaskDamping) the feedforward still enters f*, with the host's kv.
    integral: + ki int(x_des - x) dt (and ko / kp times the same for the orientation error of the
      pose task), ki = kp omega / INTEGRAL_RATIO, omega = 2 kp / kv (INTEGRAL_RATIO says why),
      with anti-windup: each component's integral is held to INTEGRAL_SHARE of its clip and
      stops growing while the output is clipped in the error's direction. It takes out the
      static offsets that joint friction (and a network's static torque error) leave in the
      holds. It needs no friction model, so it serves any arm."""

    velocity_ff: bool = False
    integral: bool = False

    @property
    def active(self) -> bool:
        return self.velocity_ff or self.integral

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def parse(spec: str) -> "Tracking":
        """From a comma list of "velocity-ff", "integral" ("" or "none": off); one-line ValueError."""
        names = [s for s in (spec or "").split(",") if s and s != "none"]
        bad = [s for s in names if s not in ("velocity-ff", "integral")]
        if bad:
            raise ValueError(f"unknown tracking term(s) {bad}; expected velocity-ff and/or integral")
        return Tracking(velocity_ff="velocity-ff" in names, integral="integral" in names)


@numba.njit(cache=True, nogil=True)
def tracking_force(f, x_des, err, v_des, given, first, x_prev, z, kv_ff, ki, cap, limit, integral, dt):
    """The `Tracking` terms for one robot, in place: f (m,) the PD's unclipped f* in, the clipped
    f* out; returns the clipped components as a bit mask (bit i: component i). The one
    implementation of the terms: `TrackingTerms.finish` (the Python backend, TaskPD and PosePD)
    and the engine's compiled backend call it.

    x_des (3,) the target sample of this step, err (m,) the error the integral integrates,
    v_des (3,) the target's velocity where `given` (it replaces step 1's estimate); state: first
    (no earlier sample: xdot_des = 0), x_prev (3,) the last sample (overwritten with x_des), z (m,)
    the integrals; kv_ff, ki, cap (the integrals' bound, INTEGRAL_SHARE limit / ki), limit: (m,).
      1. xdot_des = (x_des - x_prev) / dt; f += kv_ff xdot_des on the position rows;
      2. f += ki z;
      3. clip to +-limit; the clipped components as a bit mask;
      4. with `integral`: z += err dt on the components not clipped in the direction of their
         error, then z held to +-cap."""
    mask = 0
    for i in range(3):                                                            # step 1
        v = v_des[i] if given else (0.0 if first else (x_des[i] - x_prev[i]) / dt)
        x_prev[i] = x_des[i]
        f[i] = f[i] + kv_ff[i] * v
    for i in range(f.shape[0]):
        fi = f[i] + ki[i] * z[i]                                                  # step 2
        over = abs(fi) > limit[i]                                                 # step 3
        f[i] = fi
        if over:
            mask |= 1 << i
            f[i] = limit[i] if fi > 0.0 else -limit[i]
        if integral:                                                              # step 4
            e = err[i]
            if not (over and ((fi > 0.0 and e > 0.0) or (fi < 0.0 and e < 0.0))):
                z[i] = z[i] + e * dt
            if z[i] < -cap[i]:
                z[i] = -cap[i]
            elif z[i] > cap[i]:
                z[i] = cap[i]
    return mask


class TrackingTerms:
    """The `Tracking` terms of one episode's PD: their gains and their state (the last target
    sample, the integrals), the law itself `tracking_force` (its numbered steps).

    State, per robot: x_prev (B, 3) the last target sample, z (B, m) the integrals, `started`
    whether a sample has been seen; made at the first call (the batch is the PD's input's). The
    engine's compiled backend runs on copies (`state`) and hands the result back (`set_state`),
    so a PD used again goes on from where either backend left it."""

    def __init__(self, tracking: Tracking, kp, kv_ff, limit, dt: float):
        kp, kv_ff = np.asarray(kp, dtype=float), np.asarray(kv_ff, dtype=float)
        self.limit = np.ascontiguousarray(limit, dtype=float)
        self.tracking = tracking
        self.dt = float(dt)
        if not self.dt > 0:
            raise ValueError(f"the tracking terms need a positive control period, got {dt!r}")
        self.kv_ff = np.ascontiguousarray(kv_ff if tracking.velocity_ff else np.zeros_like(kv_ff))
        # omega = 2 kp / kv of the position rows (one bandwidth for the whole task)
        kv_pos = float(np.max(kv_ff[:3]))
        if tracking.integral and not kv_pos > 0:
            raise ValueError("the integral term's rate comes from the bandwidth 2 kp / kv; kv is 0")
        omega = 2.0 * float(np.max(kp[:3])) / kv_pos if kv_pos > 0 else 0.0
        ki = kp * omega / INTEGRAL_RATIO if tracking.integral else np.zeros_like(kp)
        self.ki = np.ascontiguousarray(ki)
        # the integrals' bound: |ki z| <= INTEGRAL_SHARE limit (none where ki is 0)
        self.cap = np.ascontiguousarray(INTEGRAL_SHARE * self.limit / np.where(self.ki > 0, self.ki, np.inf))
        self.x_prev = None
        self.z = None
        self.started = False

    def state(self, batch: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """Copies of (x_prev (batch, 3), z (batch, m), started), zeros before the first call."""
        if self.z is None:
            return np.zeros((batch, 3)), np.zeros((batch, self.limit.shape[0])), False
        if self.z.shape[0] != batch:
            raise ValueError(f"the tracking terms hold {self.z.shape[0]} robots' state, not {batch}")
        return self.x_prev.copy(), self.z.copy(), self.started

    def set_state(self, x_prev: np.ndarray, z: np.ndarray, started: bool) -> None:
        self.x_prev, self.z, self.started = x_prev, z, bool(started)

    def finish(self, f: np.ndarray, x_des: np.ndarray, err: np.ndarray,
               v_des: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(f clipped, clip masks (B,) int) for unclipped f (B, m), x_des (B, 3), err (B, m);
        `v_des` (B, 3), where the caller knows the target's velocity, replaces step 1's estimate."""
        B = f.shape[0]
        if self.z is None or self.z.shape[0] != B:
            self.set_state(*self.state(B))  # zeros before the first call; another batch refused
        first = not self.started
        x_des = np.ascontiguousarray(np.broadcast_to(np.asarray(x_des, dtype=float), (B, 3)))
        err = np.ascontiguousarray(err, dtype=float)
        given = v_des is not None
        v = np.ascontiguousarray(np.broadcast_to(np.asarray(v_des, dtype=float), (B, 3))) if given \
            else np.zeros((B, 3))
        out = np.array(f, dtype=float, order="C")
        masks = np.empty(B, dtype=np.int64)
        for b in range(B):
            masks[b] = tracking_force(out[b], x_des[b], err[b], v[b], given, first, self.x_prev[b],
                                      self.z[b], self.kv_ff, self.ki, self.cap, self.limit,
                                      self.tracking.integral, self.dt)  # the state in place
        self.started = True
        return out, masks


# What the engine's compiled backend needs of a TaskPD or PosePD: the PD's gains and clip
# (`task_force`), with `tracking` the terms' gains (`tracking_force`; zeros and dt 0 without);
# dim the task's (3, or 6 for PosePD: `pose_force` with the orientation gains ko, kw, the
# clip per component `limit` and the held orientation R_des; 0, 0 and I for TaskPD).
PDParams = namedtuple("PDParams", ["kp", "kv", "force_limit", "tracking", "kv_ff", "ki", "cap",
                                   "limit", "integral", "dt", "dim", "ko", "kw", "R_des"])


class TaskPD:
    """f* = kp (x_des - x) - kv xdot, clipped to |f_i| <= force_limit (`pd_force`); clips are
    counted. With `tracking` (and the control period `dt`) the `Tracking` terms are added before
    the clip; `kv_ff` is the damping the feedforward uses (default gains.kv; the host's kv when
    the damping is computed on the host and gains.kv is 0 here)."""

    def __init__(self, gains: Gains, tracking: Tracking | None = None, dt: float | None = None,
                 kv_ff=None):
        self.gains = gains
        self.kp = np.asarray(gains.kp, dtype=float)
        self.kv = np.asarray(gains.kv, dtype=float)
        self.steps = 0
        self.clipped_steps = 0
        self.clipped_components = np.zeros(3, dtype=np.int64)
        self.tracking = tracking if (tracking is not None and tracking.active) else None
        self.terms = None if self.tracking is None else TrackingTerms(
            self.tracking, self.kp, self.kv if kv_ff is None else kv_ff,
            [gains.force_limit] * 3, dt if dt is not None else 0.0)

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
        if self.terms is None:
            lim = float(self.gains.force_limit)
            for b in range(x2.shape[0]):
                self.count(pd_force(x2[b], xd2[b], des[b], vd[b], self.kp, self.kv, lim, f[b]))
            return f[0] if single else f
        # the tracking terms: the clip comes after them, and they own the feedforward (a given
        # v_des replaces the one from the target's samples)
        zero = np.zeros(3)
        for b in range(x2.shape[0]):
            pd_force(x2[b], xd2[b], des[b], zero, self.kp, self.kv, np.inf, f[b])
        f, masks = self.terms.finish(f, des, des - x2, None if v_des is None else vd)
        for m in masks:
            self.count(int(m))
        return f[0] if single else f

    def compiled_params(self) -> PDParams:
        """This PD for the engine's compiled backend (`spikeosc.engine.compiled`), which calls
        `task_force` (no tracking terms) or `pd_force` unclipped and `tracking_force` with it,
        as `__call__` does; the terms' state travels through `TrackingTerms.state`."""
        t = self.terms
        if t is None:
            zero = np.zeros(3)
            return PDParams(self.kp, self.kv, float(self.gains.force_limit), False, zero, zero, zero,
                            zero, False, 0.0, 3, 0.0, 0.0, np.eye(3))
        return PDParams(self.kp, self.kv, float(self.gains.force_limit), True, t.kv_ff, t.ki, t.cap,
                        t.limit, bool(t.tracking.integral), t.dt, 3, 0.0, 0.0, np.eye(3))

    def count(self, mask: int) -> None:
        """Count one robot's control step with clipped-axes bit mask `mask` (`pd_force`)."""
        self.steps += 1
        if mask:
            self.clipped_steps += 1
            for i in range(self.clipped_components.shape[0]):
                if mask >> i & 1:
                    self.clipped_components[i] += 1

    @property
    def clip_fraction(self) -> float:
        return self.clipped_steps / self.steps if self.steps else 0.0


@numba.njit(cache=True, nogil=True)
def analytical_torque(J, G, f, out):
    """Gamma = J^T f + Gamma_g for one robot into out (J (m, n), f (m,): the position task's 3
    rows or the pose task's 6): `AnalyticalController`'s J^T law, called by it and by the
    engine's compiled backend."""
    for j in range(out.shape[0]):
        t = 0.0
        for i in range(J.shape[0]):
            t += J[i, j] * f[i]
        out[j] = t + G[j]


@numba.njit(cache=True, nogil=True)
def damping_torque(J, qdot, kv, out):
    """tau = -J^T diag(kv) J qdot for one robot into out (J (m, n), kv (m,)): `TaskDamping`'s law."""
    m = J.shape[0]
    v = np.empty(m)
    task_velocity(J, qdot, v)
    for i in range(m):
        v[i] = kv[i] * v[i]
    for j in range(out.shape[0]):
        t = 0.0
        for i in range(m):
            t += J[i, j] * v[i]
        out[j] = -t


# What the engine's compiled backend needs of TaskDamping and of AnalyticalController; it calls
# `damping_torque` and `analytical_torque` with them at the measured state.
DampingParams = namedtuple("DampingParams", ["kv"])
# AnalyticalParams: inertia, whether the law is "inertia" (`inertia_torque`, with M and the scale
# S) rather than "jt" (`analytical_torque`); scale (3,) S, ones for the jt law.
AnalyticalParams = namedtuple("AnalyticalParams", ["gravity", "inertia", "scale"])


@dataclass(frozen=True)
class OrientationGains:
    """Orientation PD of the pose task: stiffness (N m/rad), damping (N m s/rad), moment clip (N m).

    Sized from the rotational block of the 6-D task inertia at the nominal posture by the same
    rule as the position gains (robots.profile.derived_orientation_gains): the heaviest
    rotational direction at the position task's bandwidth, critically damped, and the clip
    admitting ORIENT_SPAN_RAD of error; one stiffness for all three axes, so the commanded
    moment is parallel to the rotation error and the error decays about a fixed axis."""

    ko: float
    kw: float
    moment_limit: float

    def to_dict(self) -> dict:
        return asdict(self)


# Below this cosine of the rotation angle (~171.9 deg, within 8.1 deg of a half turn) the skew
# part of E = R_des R^T, 2 sin(angle) axis, is too small to give the axis to full precision (its
# rounding is divided by sin(angle) < 0.14), and `orientation_error_into` reads the axis from E's
# symmetric part instead.
HALF_TURN_COS = -0.99


@numba.njit(cache=True, nogil=True)
def orientation_error_into(R_des, R, e):
    """e = the rotation vector (world axes, rad) of E = R_des R^T for one robot (3 x 3 rotations,
    e (3,)): `orientation_error`'s law, called by `PosePD` (both engine backends) and by it.

    Steps: 1. E = R_des R^T (in-order sums); its trace gives c = cos(angle) = (tr E - 1) / 2
    and its skew part w = (E32 - E23, E13 - E31, E21 - E12) = 2 sin(angle) axis, s = |w| / 2;
    2. where c >= HALF_TURN_COS: e = angle w / (2 s), angle = atan2(s, c) (w / 2 below s = 1e-12,
    where angle / sin(angle) is 1 to rounding); 3. near a half turn (c < HALF_TURN_COS): E's
    symmetric part is S = c I + (1 - c) a a^T (Rodrigues), so the column i of S - c I with the
    largest diagonal entry is a_i (1 - c) a, normalised to the axis a; its sign is the one that
    makes a . w >= 0 (w is 2 sin(angle) a with sin(angle) >= 0), and e = atan2(s, c) a. At
    exactly a half turn (w = 0) either sign is the same rotation; this gives a_i > 0."""
    E = np.empty((3, 3))
    for i in range(3):                                                            # step 1
        for j in range(3):
            v = 0.0
            for k in range(3):
                v += R_des[i, k] * R[j, k]
            E[i, j] = v
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    w0, w1, w2 = E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]
    s = 0.5 * math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if c >= HALF_TURN_COS:                                                        # step 2
        g = 0.5 if s < 1e-12 else 0.5 * math.atan2(s, c) / s
        e[0], e[1], e[2] = w0 * g, w1 * g, w2 * g
        return
    i = 0                                                                         # step 3
    for r in range(1, 3):
        if E[r, r] > E[i, i]:
            i = r
    a = np.empty(3)
    for r in range(3):
        a[r] = 0.5 * (E[r, i] + E[i, r]) - (c if r == i else 0.0)
    norm = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if a[0] * w0 + a[1] * w1 + a[2] * w2 < 0.0:
        norm = -norm
    g = math.atan2(s, c) / norm
    for r in range(3):
        e[r] = a[r] * g


@numba.njit(cache=True, nogil=True)
def vector_norm(v):
    """|v|, the squares summed in order (both backends' orientation-error magnitude)."""
    t = 0.0
    for i in range(v.shape[0]):
        t += v[i] * v[i]
    return math.sqrt(t)


def orientation_error(R_des: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The rotation vector (world axes, rad) of R_des R^T: the axis-angle rotation that takes the
    current orientation R to the desired one, angle in [0, pi] (the matrix logarithm).

    A moment k e about it (with the damping) turns the end effector toward R_des along the
    shortest rotation; |e| is the orientation error reported (rad). Unlike a quaternion's vector
    part (sin(angle/2) axis) it stays proportional to the angle for large errors.

    Read from E = R_des R^T itself (`orientation_error_into`, its steps): from the skew part and
    the trace at any angle where sin(angle) is not small, from the symmetric part within 8 deg of
    a half turn (HALF_TURN_COS); tested against scipy's matrix logarithm at random rotations."""
    e = np.empty(3)
    orientation_error_into(np.ascontiguousarray(R_des, dtype=float),
                           np.ascontiguousarray(R, dtype=float), e)
    return e


@numba.njit(cache=True, nogil=True)
def pose_force(x, R, J, dq, x_des, R_des, kp, kv, ko, kw, limit, clip, xdot, err, f):
    """The pose task's f* (6,) for one robot into f: [kp (x_des - x) - kv xdot, ko e - kw omega],
    each component clipped to +-limit (6,) where `clip`; returns the clipped components as a bit
    mask (bit i: component i; 0 unclipped). The one implementation of `PosePD`'s law, which it
    and the engine's compiled backend call.

    x (3,), R (3, 3) the measured pose, J (6, n) [linear; angular] and dq (n,) the measured
    velocity; kp, kv (3,), ko, kw scalars. Out: xdot (6,) = J dq (velocity, angular velocity),
    err (6,) = (x_des - x, e), e = `orientation_error_into`(R_des, R) (what the `Tracking`
    integral integrates), f."""
    task_velocity(J, dq, xdot)
    for i in range(3):
        err[i] = x_des[i] - x[i]
    orientation_error_into(R_des, R, err[3:])
    for i in range(3):
        f[i] = kp[i] * err[i] - kv[i] * xdot[i]
        f[3 + i] = ko * err[3 + i] - kw * xdot[3 + i]
    mask = 0
    if clip:
        for i in range(6):
            if f[i] > limit[i]:
                f[i] = limit[i]
                mask |= 1 << i
            elif f[i] < -limit[i]:
                f[i] = -limit[i]
                mask |= 1 << i
    return mask


class PosePD:
    """The pose task's f* (B, 6): [kp (x_des - x) - kv xdot, ko e - kw omega], each half clipped
    to its limit; e = orientation_error(R_des, R). It measures x, R, xdot and omega itself from
    the measured q and qdot (the loop asks it through `command`), and keeps the last step's
    orientation error |e| (B,) for the log. R_des is one orientation held through the episode
    (the trajectory's)."""

    dim = 6

    def __init__(self, robot: RobotModel, gains: Gains, orientation: OrientationGains,
                 R_des: np.ndarray, tracking: Tracking | None = None, dt: float | None = None,
                 kv_ff=None):
        self.robot = robot
        self.gains = gains
        self.orientation = orientation
        self.R_des = np.ascontiguousarray(R_des, dtype=float)
        if self.R_des.shape != (3, 3):
            raise ValueError(f"the pose task's R_des is a 3 x 3 rotation, got shape {self.R_des.shape}")
        self.kp = np.asarray(gains.kp, dtype=float)
        self.kv = np.asarray(gains.kv, dtype=float)
        self.limit = np.array([gains.force_limit] * 3 + [orientation.moment_limit] * 3)
        self.steps = 0
        self.clipped_steps = 0
        self.clipped_components = np.zeros(6, dtype=np.int64)
        self.last_orientation_error = np.zeros(1)
        # `Tracking` terms (TaskPD's docstring): kv_ff the position and rotation damping the
        # feedforward uses; the orientation target is fixed, so only the position rows get one.
        self.tracking = tracking if (tracking is not None and tracking.active) else None
        kv6 = (tuple(gains.kv) + (orientation.kw,) * 3) if kv_ff is None else tuple(kv_ff)
        self.terms = None if self.tracking is None else TrackingTerms(
            self.tracking, np.r_[self.kp, [orientation.ko] * 3], kv6, self.limit,
            dt if dt is not None else 0.0)

    def command(self, q: np.ndarray, qdot: np.ndarray, x_des: np.ndarray) -> np.ndarray:
        """f* (B, 6) at the measured (B, n) q and qdot: `pose_force` per robot at the pose
        RobotModel.pose_terms gives; with the `Tracking` terms unclipped, then the terms clip."""
        q, qdot = np.atleast_2d(q), np.atleast_2d(qdot)
        B = q.shape[0]
        x_des = np.ascontiguousarray(np.broadcast_to(np.asarray(x_des, dtype=float), (B, 3)))
        f = np.empty((B, 6))
        err = np.empty(B)
        e6 = np.empty((B, 6))
        xdot = np.empty(6)
        masks = np.empty(B, dtype=np.int64)
        o, clip = self.orientation, self.terms is None
        for b in range(B):
            x, R, J6 = self.robot.pose_terms(q[b])
            masks[b] = pose_force(x, R, J6, np.ascontiguousarray(qdot[b], dtype=float), x_des[b],
                                  self.R_des, self.kp, self.kv, float(o.ko), float(o.kw), self.limit,
                                  clip, xdot, e6[b], f[b])
            err[b] = vector_norm(e6[b, 3:])
        if not clip:
            f, masks = self.terms.finish(f, x_des, e6)
        for m in masks:
            self.count(int(m))
        self.last_orientation_error = err
        return f

    def compiled_params(self) -> PDParams:
        """This PD for the engine's compiled backend: `pose_force` (clipped, or unclipped and then
        `tracking_force` on its 6 rows), as `command` calls them; the host kinematics there give
        x, R and the 6 x n J at the measured q, and the terms' state travels as TaskPD's does."""
        t, o = self.terms, self.orientation
        zero = np.zeros(6)
        tr = (True, t.kv_ff, t.ki, t.cap) if t is not None else (False, zero, zero, zero)
        return PDParams(self.kp, self.kv, float(self.gains.force_limit), *tr, self.limit,
                        bool(t is not None and t.tracking.integral), t.dt if t is not None else 0.0,
                        6, float(o.ko), float(o.kw), np.ascontiguousarray(self.R_des))

    count = TaskPD.count

    @property
    def clip_fraction(self) -> float:
        return self.clipped_steps / self.steps if self.steps else 0.0


class TaskDamping:
    """The PD law's damping computed on the host: tau = -J(q)^T kv J(q) qdot.

    With it the network gets f* = kp (x_des - x) alone, so the damping never passes through the
    network's delay. A layered arm needs that: its task inertia spans a wider range than
    Neurobot's (UR5e at home: 0.63-5.1 kg), kv is set critical for the heaviest direction, and
    the lightest direction then closes a damping loop at kv / lambda_min = 163 rad/s, which 20-25
    ms of filter and transport delay turn into torque oscillation (UR5e neural y RMSE 1.75 cm
    against 0.60 cm analytical with the damping in the network). Neurobot's paper law keeps it
    in the network (kv / lambda_min = 47 rad/s).

    With 6 damping values (kv for x, y, z, then kw for the rotation) it damps the pose task:
    tau = -J6^T diag(kv, kw) J6 qdot.
    """

    def __init__(self, robot: RobotModel, kv: tuple[float, ...]):
        self.robot = robot
        self.kv = np.asarray(kv, dtype=float)
        if self.kv.shape not in ((3,), (6,)):
            raise ValueError(f"task damping needs 3 or 6 values, got {len(self.kv)}")
        self.task = "pose" if self.kv.shape == (6,) else "position"

    def __call__(self, q: np.ndarray, qdot: np.ndarray, f: np.ndarray | None = None) -> np.ndarray:
        q = np.atleast_2d(q)
        qdot = np.atleast_2d(qdot)
        out = np.empty_like(q)
        for b in range(q.shape[0]):
            damping_torque(task_jacobian(self.robot, q[b], self.task),
                           np.ascontiguousarray(qdot[b], dtype=float), self.kv, out[b])
        return out

    def compiled_params(self) -> DampingParams:
        """This term for the engine's compiled backend (`spikeosc.engine.compiled`), which calls
        `damping_torque` with the host's J of the episode's task (3 x n, or 6 x n for the pose)."""
        return DampingParams(self.kv)


# The two torque laws and the two tasks (module docstring of `AnalyticalController`).
LAWS = ("jt", "inertia")
TASKS = ("position", "pose")


def check_law(law: str, task: str, n: int | None = None) -> None:
    """One-line ValueError for an unknown law or task, or a pose task on an arm with fewer than 6
    joints (an orientation and a position are 6 constraints; 3 joints cannot meet them)."""
    if law not in LAWS:
        raise ValueError(f"unknown law {law!r}; expected one of {', '.join(LAWS)}")
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    if task == "pose" and n is not None and n < 6:
        raise ValueError(f"the pose task (position and orientation, 6 constraints) needs an arm "
                         f"with at least 6 joints; this one has {n}")


def task_dim(task: str) -> int:
    return 6 if task == "pose" else 3


def task_jacobian(robot: RobotModel, q: np.ndarray, task: str = "position") -> np.ndarray:
    """The task Jacobian at one q: 3 x n (position) or 6 x n (pose: linear rows, then angular)."""
    if task == "pose":
        return robot.pose_terms(q)[2]
    return robot.jacobian(q)


# Damping of the task inertia's inverse (dimensionless, on J M^-1 J^T scaled to a mean diagonal
# of 1 per block, `damped_inverse`): eigen-directions with scaled inverse mass s get s / (s^2 + rho^2) instead of
# 1 / s, a relative change of rho^2 / s^2 (1 % at s = 10 rho = 0.03). Over the reach domains the
# smallest s is 0.21 on Neurobot, 0.33 on the FR3's position task and 0.021 on its 6-D pose task
# (position and orientation couple; largest entry of Lambda off by 1.9 % there), measured at 200
# random postures of each profile's domain. As the arm nears a singularity (s -> 0) the mass along the lost direction
# peaks at 1 / (2 rho) = 167 times the diagonal's scale and then falls to zero, so the inertia law
# never commands an unbounded force along a direction the arm can no longer move in, and Lambda
# stays continuous (a pseudo-inverse jumps there).
LAMBDA_DAMPING = 0.003


def damped_inverse(A: np.ndarray, rho: float = LAMBDA_DAMPING) -> np.ndarray:
    """The damped inverse of a symmetric positive semi-definite A, 3 x 3 or 6 x 6 (a position, or
    a position and an orientation block; LAMBDA_DAMPING says why): `damped_inverse_law`, the
    compiled function both engine backends and the compiler's samples use."""
    A = np.asarray(A, dtype=float)
    if A.shape not in ((3, 3), (6, 6)):
        raise ValueError(f"the task inertia's inverse is 3 x 3 or 6 x 6, got {A.shape}")
    return damped_inverse_law(np.ascontiguousarray(A), float(rho))


@numba.njit(cache=True, nogil=True)
def damped_inverse_law(A, rho):
    """`damped_inverse` of A (m x m, m a multiple of 3), in steps:
    1. D = c^-1/2 per 3 x 3 diagonal block, c the block's mean diagonal (trace / 3), so that
       D A D is dimensionless and one rho serves force and moment rows of any units; a scalar
       per block keeps the result rotation-equivariant (R A R^T -> R X R^T for a rotation R of
       the task axes), which the layered compiler's first-joint symmetry relies on;
    2. the eigen-decomposition D A D = V diag(s) V^T (s clipped at 0);
    3. D V diag(s / (s^2 + rho^2)) V^T D."""
    m = A.shape[0]
    d = np.empty(m)
    for blk in range(0, m, 3):                                                  # step 1
        c = (A[blk, blk] + A[blk + 1, blk + 1] + A[blk + 2, blk + 2]) / 3.0
        v = 1.0 / np.sqrt(abs(c) + 1e-300) if c > 1e-300 else 0.0
        for i in range(3):
            d[blk + i] = v
    S = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            S[i, j] = d[i] * A[i, j] * d[j]
    s, V = np.linalg.eigh(S)                                                    # step 2
    out = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(m):
                sk = s[k] if s[k] > 0.0 else 0.0
                acc += V[i, k] * (sk / (sk * sk + rho * rho)) * V[j, k]       # step 3
            out[i, j] = d[i] * acc * d[j]
    return out


@numba.njit(cache=True, nogil=True)
def task_inertia_law(J, M):
    """Lambda = damped (J M^-1 J^T)^-1 for one robot: J (m, n), M (n, n)."""
    MiJt = np.linalg.solve(M, np.ascontiguousarray(J.T))
    return damped_inverse_law(np.dot(J, MiJt), LAMBDA_DAMPING)


@numba.njit(cache=True, nogil=True)
def inertia_weights(J, M, scale, W):
    """W = J^T Lambda S^-1 (n, m) for one robot into W: the inertia law's torque per unit of f*
    (`inertia_map`), Lambda from `task_inertia_law`, S the law's scale (m,)."""
    lam = task_inertia_law(J, M)
    m, n = J.shape
    for j in range(n):
        for i in range(m):
            acc = 0.0
            for k in range(m):
                acc += J[k, j] * lam[k, i]
            W[j, i] = acc / scale[i]


@numba.njit(cache=True, nogil=True)
def inertia_torque(J, M, G, scale, f, out):
    """Gamma = J^T Lambda S^-1 f* + Gamma_g for one robot into out: `AnalyticalController`'s
    inertia law, called by it and by the engine's compiled backend."""
    m, n = J.shape
    W = np.empty((n, m))
    inertia_weights(J, M, scale, W)
    for j in range(n):
        t = 0.0
        for i in range(m):
            t += W[j, i] * f[i]
        out[j] = t + G[j]


def task_inertia(robot: RobotModel, q: np.ndarray, task: str = "position") -> np.ndarray:
    """Lambda(q) = (J M^-1 J^T)^-1 at one q, M from MuJoCo (mj_fullM), the inverse damped near
    singularities (`damped_inverse`, LAMBDA_DAMPING: within 2 % of the exact inverse over the
    reach domains)."""
    J = np.ascontiguousarray(task_jacobian(robot, q, task))
    return task_inertia_law(J, np.ascontiguousarray(robot.mass_matrix(q)))


def nominal_task_mass(robot: RobotModel, q: np.ndarray, task: str = "position") -> np.ndarray:
    """The inertia law's scale S (per task component): the geometric mean of Lambda's translational
    eigenvalues at q (kg), and for a pose task of its rotational ones (kg m^2) too.

    Why: the inertia law Gamma = J^T Lambda S^-1 f* takes the same f* (N, N m) from the same PD
    gains as the J^T law; S^-1 turns it into a desired acceleration and Lambda into the force
    that produces it. With S the geometric mean, the closed-loop stiffness kp Lambda S^-1 has the
    same determinant as the J^T law's kp at the nominal posture: the laws are compared at equal
    gains (same kp, kv, force clip, neural force domain); only the direction of the acceleration
    changes (along f* for the inertia law, along Lambda^-1 f* for the J^T law)."""
    lam = task_inertia(robot, q, task)
    d = task_dim(task)
    out = np.empty(d)
    for blk in range(d // 3):
        e = np.linalg.eigvalsh(lam[3 * blk:3 * blk + 3, 3 * blk:3 * blk + 3])
        e = e[e > 1e-9 * e.max()]
        out[3 * blk:3 * blk + 3] = float(np.exp(np.mean(np.log(e))))
    return out


def inertia_map(robot: RobotModel, q: np.ndarray, task: str, scale: np.ndarray) -> np.ndarray:
    """W(q) = J^T Lambda S^-1 (n x m): the inertia law's torque per unit of f* (`inertia_weights`)."""
    J = np.ascontiguousarray(task_jacobian(robot, q, task))
    W = np.empty((J.shape[1], J.shape[0]))
    inertia_weights(J, np.ascontiguousarray(robot.mass_matrix(q)), np.ascontiguousarray(scale, dtype=float), W)
    return W


class AnalyticalController:
    """The exact torque law from the robot model, on (B, n) q and (B, m) f*:

    law "jt":      Gamma = J(q)^T f* + Gamma_g(q)                       (paper eq. 1 and 2)
    law "inertia": Gamma = J(q)^T Lambda(q) S^-1 f* + Gamma_g(q),  Lambda = (J M^-1 J^T)^-1

    The inertia law (Khatib 1987) makes the task dynamics x'' = S^-1 f* (less friction and
    damping): decoupled, the same in every direction, so a straight desired path is followed
    straight. S is `nominal_task_mass` at `home` (default q = 0): equal gains for both laws.
    task "position": J is 3 x n and f* a force; "pose": J is 6 x n (linear, angular) and f* a
    force and a moment (m = 6)."""

    name = "analytical"

    def __init__(self, robot: RobotModel, law: str = "jt", task: str = "position",
                 home: np.ndarray | None = None):
        check_law(law, task, robot.n)
        self.robot = robot
        self.law = law
        self.task = task
        self.dim = task_dim(task)
        home = np.zeros(robot.n) if home is None else np.asarray(home, dtype=float)
        self.scale = nominal_task_mass(robot, home, task) if law == "inertia" else None

    def __call__(self, q: np.ndarray, f: np.ndarray) -> np.ndarray:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        f = np.atleast_2d(np.asarray(f, dtype=float))
        out = np.empty_like(q)
        for b in range(q.shape[0]):
            if self.task == "position":
                _, J, G = self.robot.task_terms(q[b])
                fb = np.ascontiguousarray(f[b])
                if self.law == "jt":
                    analytical_torque(J, G, fb, out[b])
                else:
                    inertia_torque(J, np.ascontiguousarray(self.robot.mass_matrix(q[b])), G, self.scale,
                                   fb, out[b])
                continue
            G = self.robot.task_terms(q[b])[2]
            J = task_jacobian(self.robot, q[b], self.task)
            if self.law == "jt":
                analytical_torque(J, G, np.ascontiguousarray(f[b]), out[b])
            else:
                inertia_torque(np.ascontiguousarray(J), np.ascontiguousarray(self.robot.mass_matrix(q[b])), G,
                               self.scale, np.ascontiguousarray(f[b]), out[b])
        return out

    def reset(self) -> None:
        pass

    def compiled_params(self) -> AnalyticalParams:
        """This controller for the engine's compiled backend: its laws need only the host's J (of
        the episode's task, 3 x n or 6 x n), G (and for the inertia law M) at the measured state,
        which the backend computes."""
        inertia = self.law == "inertia"
        return AnalyticalParams(True, inertia, self.scale if inertia else np.ones(self.dim))


def task_inertia_range(robot: RobotModel, joint_limit: float, n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Smallest and largest eigenvalue of Lambda(q) over random q in |q_i| <= joint_limit (kg)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-joint_limit, joint_limit, (n, robot.n))
    M = robot.mass_matrix(q)
    J = robot.jacobian(q)
    lam = np.linalg.inv(J @ np.linalg.solve(M, np.swapaxes(J, 1, 2)))
    eig = np.linalg.eigvalsh(lam)
    return float(eig.min()), float(eig.max())
