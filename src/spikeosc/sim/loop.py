"""The closed loop: plant measurement -> host PD (f*) -> controller (q, f*) -> torques -> plant.

The loop does not know what kind of controller it drives; anything with `__call__(q, f) -> tau`
on (B, n) and (B, 3) arrays and a `reset()` works. The host side (forward kinematics and the
Jacobian for x and xdot, the PD law) uses the measured encoder angles and estimated velocity, as
the paper's computer did.
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence

import time

import mujoco
import numpy as np

from spikeosc.control.osc import TaskPD, task_velocity
from spikeosc.sim import physics
from spikeosc.sim.plant import Plant


class Controller(Protocol):
    def __call__(self, q: np.ndarray, f: np.ndarray) -> np.ndarray: ...
    def reset(self) -> None: ...


class HostTerm(Protocol):
    """Joint torques the host adds beside the controller's, from the measured state (B, n) and
    the task command f* (B, m) of the same control step: a null-space posture task, the PD's
    damping on the host, an adaptive term that learns from f*. `reset()`, where a term has one,
    is called at the start of each episode."""
    def __call__(self, q: np.ndarray, qdot: np.ndarray, f: np.ndarray | None = None) -> np.ndarray: ...


def run_loop(
    plant: Plant,
    controller: Controller,
    pd: TaskPD,
    target: Callable[[np.ndarray], np.ndarray] | None,
    duration: float,
    q_start: np.ndarray,
    reference: Controller | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    progress_every: int = 500,
    on_step: Callable[[int], None] | None = None,
    target_online: Callable[[int, float, Plant], np.ndarray | tuple[np.ndarray, np.ndarray]] | None = None,
    host: Sequence[HostTerm] = (),
) -> dict[str, np.ndarray]:
    """Run one episode; returns the log (time first axis, then batch): t, q, q_meas, x, x_des, f, tau.

    With `reference`, the reference controller's torques on the same (q_meas, f*) are logged as
    `tau_ref` (how the neural controller's torque error is measured against the analytical one).
    `on_step(k)` is called after the controller's k-th call (e.g. to record spikes).

    A non-finite sensor reading is replaced by that coordinate's last good reading (what a
    driver does with a dropped frame) and counted in `log["sensor_faults"]` (per robot).

    With `target_online(k, t, plant)` the target is asked for at each control step instead of
    up front (`target` is then ignored and may be None): for targets that depend on the world as
    it evolves, such as a point on a surface that is being moved, read by a motion tracker. It
    returns x_des (B, 3), or (x_des, xdot_des) to track a moving target: the PD's damping then
    acts on the velocity error, f* = kp (x_des - x) - kv (xdot - xdot_des).

    Each of the `host` terms, `term(q_meas, qdot_est, f*)`, adds the host's own joint torques to
    the controller's (a redundant arm's null-space posture task, `spikeosc.control.nullspace`;
    the PD's damping, `TaskDamping`); `tau` logs the sum, `tau_ref` the reference controller's
    part alone, to compare with the controller's part in `tau_ctrl`.

    A controller with `prime(q, f)` (a layered network) is run on the start state before the
    loop, as a controller's network runs before the robot's brakes are released.
    """
    robot = plant.robot
    # A pose task's PD (control.osc.PosePD, dim 6) measures its own pose from q and returns f*
    # of its dimension, with the orientation error logged; the position path is unchanged.
    dim = getattr(pd, "dim", 3)
    if dim != 3 and target_online is not None:
        raise ValueError("online targets are positions; a pose task takes its target up front")
    dt = plant.config.control_period
    steps = int(round(duration / dt))
    B, n = plant.batch, robot.n
    t = np.arange(steps) * dt
    if target_online is None:
        x_des = target(t)  # (steps, 3)
        x_des_log = np.broadcast_to(x_des[:, None, :], (steps, B, 3)).copy()
    else:
        x_des_log = np.empty((steps, B, 3))
    log = {
        "t": t,
        "q": np.empty((steps, B, n)),
        "q_meas": np.empty((steps, B, n)),
        "x_des": x_des_log,
        "f": np.empty((steps, B, dim)),
        "tau": np.empty((steps, B, n)),
        "x": np.empty((steps, B, 3)),  # the true end-effector position, `Plant.site_x`
    }
    if dim != 3:
        log["orientation_error"] = np.empty((steps, B))
    if reference is not None:
        log["tau_ref"] = np.empty((steps, B, n))
    controller.reset()
    meas = plant.reset(q_start)
    if hasattr(controller, "prime"):
        controller.prime(meas.q, np.zeros((B, dim)))
    host = tuple(host)
    for term in host:
        if hasattr(term, "reset"):
            term.reset()
    if host:
        log["tau_ctrl"] = np.empty((steps, B, n))
    last_q, last_qdot = meas.q.copy(), meas.qdot.copy()
    faults = np.zeros(B, dtype=np.int64)
    fault_readings = np.zeros(B, dtype=np.int64)
    run_of_faults = np.zeros((B, n), dtype=np.int64)
    guard = DivergenceGuard(robot)
    stop = None
    controller_time = 0.0
    x = np.empty((B, 3))
    xdot = np.empty((B, 3))
    for k in range(steps):
        worst = physics.screen_readings(meas.q, meas.qdot, last_q, last_qdot, run_of_faults, faults,
                                        fault_readings)
        if worst >= 0 and run_of_faults.flat[worst] > MAX_FAULT_RUN:
            stop = (k, blind_reason(*divmod(worst, n), dt))
            break
        for b in range(B):
            xb, J, _ = robot.task_terms(meas.q[b])
            x[b] = xb
            task_velocity(J, meas.qdot[b], xdot[b])
        if dim != 3:
            f = pd.command(meas.q, meas.qdot, x_des[k])
            log["orientation_error"][k] = pd.last_orientation_error
        elif target_online is None:
            f = pd(x, xdot, x_des[k])
        else:
            want = target_online(k, t[k], plant)
            if isinstance(want, tuple):
                xd_k, vd_k = (np.broadcast_to(np.asarray(a, dtype=float), (B, 3)) for a in want)
                f = pd(x, xdot, xd_k, vd_k)
            else:
                xd_k = np.broadcast_to(np.asarray(want, dtype=float), (B, 3))
                f = pd(x, xdot, xd_k)
            log["x_des"][k] = xd_k
        t0 = time.perf_counter()
        tau = controller(meas.q, f)
        controller_time += time.perf_counter() - t0
        if host:
            log["tau_ctrl"][k] = tau
            tau = tau + sum(term(meas.q, meas.qdot, f) for term in host)
        log["q"][k] = plant.q
        log["x"][k] = plant.site_x()
        log["q_meas"][k] = meas.q
        log["f"][k] = f
        log["tau"][k] = tau
        if reference is not None:
            log["tau_ref"][k] = reference(meas.q, f)
        if on_step is not None:
            on_step(k)
        why = guard.check_command(tau)
        if why is None:
            meas = plant.step(tau)
            why = guard.check_state(plant, x, log["x_des"][k])
        if why is not None:
            stop = (k + 1, why)
            break
        if on_progress is not None and (k + 1) % progress_every == 0:
            on_progress(k + 1, steps)
    finish_log(log, stop, dt, faults, fault_readings, controller_time)
    return log


def finish_log(log: dict, stop: tuple[int, str] | None, dt: float, faults, fault_readings,
               controller_time: float) -> None:
    """The end of a run's log, for either engine backend: on a stop (steps kept, reason) every
    array is cut there and stopped_at_s / stop_reason are added; then the fault counters and the
    controller's time."""
    if stop is not None:  # the log ends where the run was stopped
        kept = stop[0]
        for key in list(log):
            log[key] = log[key][:kept]
        log["stopped_at_s"] = np.array(kept * dt)
        log["stop_reason"] = np.array(stop[1])
    log["sensor_faults"] = faults
    log["sensor_fault_readings"] = fault_readings
    log["controller_time_s"] = np.array(float(controller_time))


def blind_reason(b: int, i: int, dt: float) -> str:
    """Why a run stopped on sensor faults: coordinate i of robot b unreadable too long."""
    return (f"q{i} of robot {b} unreadable for {MAX_FAULT_RUN + 1} consecutive readings "
            f"({(MAX_FAULT_RUN + 1) * dt * 1e3:.0f} ms): the controller would run blind")


# Consecutive unreadable readings of one coordinate after which the run stops (50 ms at 1 kHz):
# the last good reading stands in for a dropped frame, but beyond a few tens of ms the arm would
# be driven blind (at a 100 % fault rate a joint went to 257 rad).
MAX_FAULT_RUN = 49


class DivergenceGuard:
    """Stops a run whose state or command has left what the robot can physically do.

    Checked every control step: a non-finite torque command; a non-finite state; a joint past
    its range by more than RANGE_MARGIN (limited joints); a joint faster than MAX_SPEED; the end
    effector more than MAX_ERROR from its target; MuJoCo's own instability warning. Each returns
    a one-line reason (None while the run is healthy).
    """

    RANGE_MARGIN = np.deg2rad(10.0)
    # rad/s (m/s for a slide): 3-5x the fastest arm joints (the FR3's 2.6 rad/s wrist limit is
    # 2.6; Neurobot reaches at < 1 rad/s); a diverging simulation passes it within milliseconds.
    MAX_SPEED = 15.0
    # m: several times any reach here; a controller this far off its target has lost the arm.
    MAX_ERROR = 0.5

    def __init__(self, robot):
        self.robot = robot
        lo, hi = robot.joint_ranges()
        self.lo = lo - self.RANGE_MARGIN
        self.hi = hi + self.RANGE_MARGIN

    def check_command(self, tau: np.ndarray) -> str | None:
        if not np.all(np.isfinite(tau)):
            return f"non-finite torque command {np.asarray(tau).ravel()[:8].tolist()}"
        return None

    def check_state(self, plant, x_meas: np.ndarray, x_des: np.ndarray) -> str | None:
        for d in plant.data:
            if d.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number > 0:
                return "MuJoCo reported an unstable simulation (bad accelerations)"
        q, qd = plant.q, plant.qdot
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            return "the robot's state became non-finite"
        out = (q < self.lo) | (q > self.hi)
        if out.any():
            b, i = np.argwhere(out)[0]
            return (f"q{i} = {q[b, i]:.3g} left its range [{self.lo[i] + self.RANGE_MARGIN:.3g}, "
                    f"{self.hi[i] - self.RANGE_MARGIN:.3g}] by more than {np.rad2deg(self.RANGE_MARGIN):.0f} deg")
        fast = np.abs(qd) > self.MAX_SPEED
        if fast.any():
            b, i = np.argwhere(fast)[0]
            return f"q{i} moves at {qd[b, i]:.3g}/s, past the {self.MAX_SPEED:g}/s bound"
        err = np.linalg.norm(x_meas - x_des, axis=-1)
        if np.any(err > self.MAX_ERROR):
            return f"the end effector is {err.max():.3g} m from its target (bound {self.MAX_ERROR:g} m)"
        return None
