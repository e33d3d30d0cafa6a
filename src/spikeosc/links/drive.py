"""The real-time driver: one robot, one link, once per robot cycle.

    state = link.read()                         blocks until the robot's next state
    watchdog(state)                             stale, non-finite, joint limits, workspace
    x, J, G, M = host(q)                        host kinematics and inertia (MuJoCo, one pass)
    f = clip(kp (x_des - x) - kv J dq)          task-space PD (paper eq. 4), compiled kernel
    tau_c = controller(q, f)                    analytical (J^T f + G) or spiking (J^T f [+ G])
    tau = rate_limit(tau_c - [G] + tau_null) [+ G if the robot does not compensate gravity],
          clipped to the torque limits                                 compiled kernel
    watchdog(tau)                               non-finite, torque-rate violation
    link.write(tau)

Gravity: `controller_gravity` says whether the controller's output contains the gravity torque
(the analytical controller's does; a network compiled with gravity=False, for a robot that
compensates gravity itself, computes J^T f alone). The driver subtracts the host model's G only
from an output that contains it, and adds the host model's G after the limiter only for a link
that does not compensate gravity (the in-process plant). So a gravity-free network on a Franka
is sent as it is (plus the null-space term); a network with gravity on a Franka sends its own
gravity error (its G minus the model's).

tau_null is the profile's posture PD projected into the dynamically consistent null space of J
(`spikeosc.control.nullspace.posture_torque`, the law `PostureTask` runs), on the host; f* is
`spikeosc.control.osc.task_force`, the law `TaskPD` runs.

Every way out of the loop is a `Stop` with a code (`stopped_by`) and a one-line reason; the
driver then calls `link.stop(reason)` (the protocol's proper finish) and returns the log up to that
cycle. Nothing raises through the loop: link exceptions are `connection_lost`, controller
exceptions `controller_error`, KeyboardInterrupt `interrupted`.

Per-cycle work allocates only small temporaries (3- and n-vectors inside the controllers, the
kernels' small solves and MuJoCo's bindings); the log is preallocated for the whole run.

Timing, recorded per cycle: `period` is the wall-clock time between successive states' arrival
(read returns); `compute` is from the state's arrival to the command being handed to the link
(watchdog, kinematics, PD, controller, null space, limiter), and `controller_ms` the controller
call alone (for the neural controller: the network step, NeuralController.__call__). A deadline
miss is a cycle whose period exceeds `deadline_ms` (default 2.0 ms = the 1 ms cycle plus one whole
cycle of margin: the robot had to go a cycle without a fresh command from us; franky-sim's own
sleep-paced server loop has a p50 of 1.1 ms and a p99 of ~2 ms on a loaded machine, so a tighter
deadline would count the server's jitter, not ours). Compute over the cycle budget is reported
separately as `compute_over_budget`.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numba
import numpy as np

from spikeosc.control.nullspace import posture_torque
from spikeosc.control.osc import task_force
from spikeosc.links.base import Link, LinkState, one_line
from spikeosc.robots.model import RobotModel

STOP_CODES = {
    "stale_state": 1,
    "nonfinite_state": 1,
    "nonfinite_command": 1,
    "joint_limit": 1,
    "workspace": 1,
    "torque_rate": 1,
    "connection_lost": 1,
    "controller_error": 1,
    "interrupted": 130,
}


@dataclass(frozen=True)
class DriveConfig:
    """Host-side gains and safety limits (SI units; see docs/drive.md for the FR3's choices)."""

    kp: tuple[float, float, float] = (300.0, 300.0, 300.0)
    kv: tuple[float, float, float] = (96.0, 96.0, 96.0)
    force_limit: float = 30.0
    # Null-space posture PD toward q_home (per joint, N m/rad and N m s/rad; the robot profile's
    # `posture`), on the host, only for arms with n > 3 joints; None: no posture term.
    posture_kp: tuple[float, ...] | None = None
    posture_kd: tuple[float, ...] | None = None
    # Franka's torque-rate limit, 1000 N m/s: 1 N m per 1 ms cycle.
    max_torque_rate: float = 1000.0
    # Rate limiting that lasts more than this many consecutive cycles is a violation: a step in
    # the command (a new reach's velocity feedforward, ~10-20 N m) passes the limiter within
    # ~10-20 cycles, while a controller that diverges or oscillates keeps asking for more.
    rate_violation_cycles: int = 30
    # ... while the limiter still holds back more than this (N m). A spiking network's torque
    # noise moves the command by ~1 N m from one 1 ms cycle to the next; the limiter then acts as
    # a low-pass filter on the noise, holding back a fraction of a N m, sometimes for 30 cycles in
    # a row (a 16-neuron-per-pool FR3 network: 0.6 N m): safe, and not what this stop is for.
    rate_violation_nm: float = 2.0
    stale_ms: float = 20.0
    deadline_ms: float = 2.0
    joint_margin_deg: float = 5.0
    workspace: tuple[float, float, float, float, float, float] | None = None  # xmin,xmax,ymin,...
    # Damp the velocity error xdot - xdot_des instead of xdot (the path is known in advance):
    # removes the kv/kp lag behind a moving target. Off: the paper's f* = kp (x_des - x) - kv xdot.
    velocity_ff: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


class Stop(Exception):
    def __init__(self, code: str, reason: str):
        super().__init__(reason)
        self.code = code
        self.reason = reason


# ------------------------------------------------------------------------------ compiled kernels
@numba.njit(cache=True, nogil=True)
def limit_torque(tau_des, tau_prev, max_step, g, tau_limit, out):
    """Rate-limit the command's non-gravity part, then add g and clip the sum to +-tau_limit.

    tau_des is the torque without gravity (what a Franka is sent); tau_prev, the limiter's state,
    is updated in place to the limited value (|tau_prev_new - tau_prev| <= max_step, within the
    limits). g is added after the limiter: zero for a robot that compensates gravity itself, the
    host model's gravity torque otherwise, so holding the arm up is never rate-limited.
    Returns (limited, deficit): whether any joint was rate-limited, and the largest |tau_des - v|
    the limiter held back (N m)."""
    limited = False
    deficit = 0.0
    for j in range(tau_des.shape[0]):
        d = tau_des[j] - tau_prev[j]
        if d > max_step:
            d = max_step
            limited = True
        elif d < -max_step:
            d = -max_step
            limited = True
        v = tau_prev[j] + d
        if v > tau_limit[j]:
            v = tau_limit[j]
        elif v < -tau_limit[j]:
            v = -tau_limit[j]
        held = abs(tau_des[j] - v)
        if held > deficit:
            deficit = held
        tau_prev[j] = v
        w = v + g[j]
        if w > tau_limit[j]:
            w = tau_limit[j]
        elif w < -tau_limit[j]:
            w = -tau_limit[j]
        out[j] = w
    return limited, deficit


def warm_kernels(n: int) -> None:
    """Compile (or load from cache) the kernels before motion starts."""
    J = np.ones((3, n))
    v = np.zeros(n)
    x = np.zeros(3)
    task_force(x, J, v, x, x, x + 1, x + 1, 1.0, np.zeros(3), np.zeros(3))
    posture_torque(J + np.eye(3, n), np.eye(n), v, v, v, v + 1, v + 1, np.zeros(n))
    limit_torque(v, v.copy(), 1.0, v, v + 1, np.zeros(n))


# ------------------------------------------------------------------------------ host model
class HostModel:
    """The host's per-cycle query of the robot model: x, J, G and M at one q in one MuJoCo pass
    (kinematics, com, recursive Newton-Euler at zero velocity for G, composite rigid body for M),
    into preallocated arrays that the next call overwrites. `RobotModel.task_terms` plus
    `mass_matrix` without a second full `mj_forward`; ~20-30 us for the FR3."""

    def __init__(self, robot: RobotModel):
        import mujoco

        self._mj = mujoco
        self.robot = robot
        self.model = robot.model
        self.data = mujoco.MjData(robot.model)
        nv = robot.model.nv
        self._jacp = np.zeros((3, nv))
        self._bias = np.zeros(nv)
        self._full = np.zeros((nv, nv))
        self._ix = np.ix_(robot.dof_adr, robot.dof_adr)
        self.identity = bool(np.allclose(robot.A, np.eye(robot.n)))

    def __call__(self, q: np.ndarray):
        mj, m, d, r = self._mj, self.model, self.data, self.robot
        d.qpos[r.qpos_adr] = q if self.identity else r.Ainv @ q
        d.qvel[:] = 0.0
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_comVel(m, d)
        mj.mj_jacSite(m, d, self._jacp, None, r.site_id)
        mj.mj_rne(m, d, 0, self._bias)
        mj.mj_crb(m, d)
        mj.mj_fullM(m, d, self._full)
        x = d.site_xpos[r.site_id]
        J = self._jacp[:, r.dof_adr]
        G = self._bias[r.dof_adr]
        M = self._full[self._ix]
        if not self.identity:
            J = J @ r.Ainv
            G = r.Ainv.T @ G
            M = r.Ainv.T @ M @ r.Ainv
        # C order for the kernels (fancy indexing returns F-ordered copies: another signature,
        # which numba would compile inside the loop)
        return x, np.ascontiguousarray(J), G, np.ascontiguousarray(M)


# ------------------------------------------------------------------------------ the loop
@dataclass
class DriveResult:
    log: dict[str, np.ndarray]
    cycles: int
    stopped_by: str | None
    reason: str | None
    counters: dict = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return 0 if self.stopped_by is None else STOP_CODES.get(self.stopped_by, 1)


def joint_bounds(ranges: np.ndarray | None, n: int, margin_deg: float) -> tuple[np.ndarray, np.ndarray]:
    if ranges is None:
        return np.full(n, -np.inf), np.full(n, np.inf)
    m = math.radians(margin_deg)
    return ranges[:, 0] + m, ranges[:, 1] - m


def drive(
    link: Link,
    robot: RobotModel,
    controller: Callable[[np.ndarray, np.ndarray], np.ndarray],
    x_des: np.ndarray,
    q_home: np.ndarray,
    cfg: DriveConfig = DriveConfig(),
    joint_ranges: np.ndarray | None = None,
    on_cycle: Callable[[int], None] | None = None,
    xdot_des: np.ndarray | None = None,
    controller_gravity: bool = True,
) -> DriveResult:
    """Run `len(x_des)` robot cycles (x_des: (steps, 3), one row per control period of robot
    time; `xdot_des` its velocity, used when cfg.velocity_ff) on an open link.
    `controller_gravity`: the controller's output contains the gravity torque (the analytical
    controller, a network compiled with gravity); False for a network compiled without it.
    Returns the log up to the last cycle and how the run ended; the caller owns the link's
    context (and so its final `stop`)."""
    n = robot.n
    steps = len(x_des)
    dt = link.control_period
    null_on = n > 3 and cfg.posture_kp is not None
    pkp = np.asarray(cfg.posture_kp if null_on else np.zeros(n), float)
    pkd = np.asarray(cfg.posture_kd if null_on and cfg.posture_kd is not None else np.zeros(n), float)
    if null_on and (pkp.shape != (n,) or pkd.shape != (n,)):
        raise ValueError(f"posture gains need {n} values each, got {pkp.shape} and {pkd.shape}")
    host = HostModel(robot)
    # the kernels once with this loop's very arrays, so that no signature compiles in the loop
    _x, _J, _G, _M = host(np.asarray(q_home, float))
    task_force(_x, _J, np.zeros(n), _x, np.zeros(3), np.asarray(cfg.kp, float), np.asarray(cfg.kv, float),
               1.0, np.zeros(3), np.zeros(3))
    posture_torque(_J, _M, np.asarray(q_home, float), np.zeros(n), np.asarray(q_home, float), pkp, pkd, np.zeros(n))
    kp = np.asarray(cfg.kp, float)
    kv = np.asarray(cfg.kv, float)
    lo, hi = joint_bounds(joint_ranges, n, cfg.joint_margin_deg)
    box = None if cfg.workspace is None else np.asarray(cfg.workspace, float).reshape(3, 2)
    tau_limit = np.full(n, np.inf) if link.torque_limit is None else np.asarray(link.torque_limit, float)
    max_step = cfg.max_torque_rate * dt
    stale_s = cfg.stale_ms * 1e-3
    sub_g = bool(link.compensates_gravity)
    q_home = np.asarray(q_home, float)
    zero3 = np.zeros(3)
    v_des = xdot_des if (cfg.velocity_ff and xdot_des is not None) else None

    log = {
        "t": np.full(steps, np.nan),
        "q": np.zeros((steps, n)),
        "dq": np.zeros((steps, n)),
        "x": np.zeros((steps, 3)),
        "x_des": np.zeros((steps, 3)),
        "f": np.zeros((steps, 3)),
        "tau": np.zeros((steps, n)),
        "tau_ctrl": np.zeros((steps, n)),
        "period_ms": np.full(steps, np.nan),
        "compute_ms": np.zeros(steps),
        "controller_ms": np.zeros(steps),
        "rate_limited": np.zeros(steps, dtype=bool),
        "rate_deficit_nm": np.zeros(steps),
    }
    L_t, L_q, L_dq, L_x, L_xd, L_rd = log["t"], log["q"], log["dq"], log["x"], log["x_des"], log["rate_deficit_nm"]
    L_f, L_tau, L_tc, L_p, L_c, L_cc, L_rl = (log[k] for k in ("f", "tau", "tau_ctrl", "period_ms", "compute_ms",
                                                                "controller_ms", "rate_limited"))
    q2 = np.zeros((1, n))
    f2 = np.zeros((1, 3))
    xdot = np.zeros(3)
    tau_null = np.zeros(n)
    tau_des = np.zeros(n)
    tau = np.zeros(n)
    tau_prev = np.zeros(n)  # limiter state (without gravity): the robot's command at start is zero
    zero_n = np.zeros(n)
    clipped = rate_limited = run = 0

    k = 0
    t_prev = None
    time_prev = None
    t0_robot = None
    stop: Stop | None = None
    perf = time.perf_counter
    # No garbage collection inside the cycles: in a long-lived process (a test session, a
    # notebook) one full collection walks every tracked object and can stall a cycle for tens of
    # milliseconds, after which a paced link hands the late states over back to back. The loop
    # makes no reference cycles; the caller collects before opening the link (`run_session`).
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        while True:
            try:
                s: LinkState = link.read()
            except Exception as exc:
                raise Stop("connection_lost", f"lost connection reading state: {one_line(exc)}") from None
            t_read = perf()
            # ---- watchdog on the state
            period = math.nan
            if t_prev is not None:
                period = t_read - t_prev
                if link.realtime and period > stale_s:
                    raise Stop("stale_state", f"no new state for {period * 1e3:.1f} ms (limit {cfg.stale_ms:g} ms)")
            t_prev = t_read
            if not (math.isfinite(s.time) and np.isfinite(s.q).all() and np.isfinite(s.dq).all()):
                bad = [i for i in range(n) if not (math.isfinite(s.q[i]) and math.isfinite(s.dq[i]))]
                raise Stop("nonfinite_state", f"non-finite state (joints {bad}, time {s.time})")
            if t0_robot is None:
                t0_robot = s.time
            elif s.time - time_prev > stale_s or s.time <= time_prev:
                raise Stop("stale_state", f"robot clock went from {time_prev:.4f} s to {s.time:.4f} s")
            time_prev = s.time
            idx = int(round((s.time - t0_robot) / dt))
            if idx >= steps or k >= steps:
                break
            if (s.q < lo).any() or (s.q > hi).any():
                j = int(np.argmax(np.maximum(lo - s.q, s.q - hi)))
                raise Stop("joint_limit", f"joint {j + 1} at {math.degrees(s.q[j]):.1f} deg, outside "
                           f"[{math.degrees(lo[j]):.1f}, {math.degrees(hi[j]):.1f}] deg (range minus "
                           f"{cfg.joint_margin_deg:g} deg)")
            # ---- host terms
            x, J, G, M = host(s.q)
            if box is not None and ((x < box[:, 0]).any() or (x > box[:, 1]).any()):
                raise Stop("workspace", f"end effector at {np.round(x, 3).tolist()} m left the workspace box "
                           f"{box.ravel().tolist()}")
            xd = x_des[idx]
            vd = zero3 if v_des is None else v_des[idx]
            clipped += bin(task_force(x, J, s.dq, xd, vd, kp, kv, cfg.force_limit, xdot, f2[0])).count("1")
            q2[0] = s.q
            t_c = perf()
            try:
                tau_c = controller(q2, f2)[0]
            except Exception as exc:
                raise Stop("controller_error", f"controller failed: {one_line(exc)}") from None
            if not np.isfinite(tau_c).all():
                raise Stop("nonfinite_command", f"non-finite torque command {np.asarray(tau_c).tolist()}")
            t_c = perf() - t_c
            if controller_gravity:
                np.subtract(tau_c, G, out=tau_des)  # the controller's gravity term (exact or neural) out
            else:
                tau_des[:] = tau_c  # J^T f alone: nothing to subtract
            if null_on:
                posture_torque(J, M, s.q, s.dq, q_home, pkp, pkd, tau_null)
                tau_des += tau_null
            limited, deficit = limit_torque(tau_des, tau_prev, max_step, zero_n if sub_g else G, tau_limit, tau)
            run = run + 1 if (limited and deficit > cfg.rate_violation_nm) else 0
            if run > cfg.rate_violation_cycles:
                raise Stop("torque_rate", f"torque rate limited for {run} cycles in a row ({cfg.max_torque_rate:g} "
                           f"N m/s, each time more than {cfg.rate_violation_nm:g} N m held back; the command is "
                           f"still {deficit:.1f} N m away)")
            t_done = perf()
            try:
                link.write(tau)
            except Exception as exc:
                raise Stop("connection_lost", f"lost connection writing command: {one_line(exc)}") from None
            rate_limited += limited
            # ---- log
            L_t[k] = s.time - t0_robot
            L_q[k] = s.q
            L_dq[k] = s.dq
            L_x[k] = x
            L_xd[k] = xd
            L_f[k] = f2[0]
            L_tau[k] = tau
            L_tc[k] = tau_c
            L_c[k] = (t_done - t_read) * 1e3
            L_cc[k] = t_c * 1e3
            L_p[k] = period * 1e3
            L_rl[k] = limited
            L_rd[k] = deficit
            k += 1
            if on_cycle is not None:
                on_cycle(k)
    except Stop as exc:
        stop = exc
    except KeyboardInterrupt:
        stop = Stop("interrupted", "interrupted (Ctrl-C)")
    except Exception as exc:  # anything else in the loop is still a clean stop
        stop = Stop("controller_error", f"unexpected error in the control loop: {one_line(exc)}")
    finally:
        if gc_was_on:
            gc.enable()
        link.stop(None if stop is None else stop.reason)
    out = {key: v[:k] for key, v in log.items()}
    counters = {"force_clipped_axes": int(clipped), "rate_limited_cycles": int(rate_limited)}
    return DriveResult(out, k, None if stop is None else stop.code, None if stop is None else stop.reason,
                       counters)


def timing_stats(a: np.ndarray) -> dict:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}
