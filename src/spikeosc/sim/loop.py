"""The closed loop: plant measurement -> host PD (f*) -> controller (q, f*) -> torques -> plant.

The loop does not know what kind of controller it drives; anything with `__call__(q, f) -> tau`
on (B, n) and (B, 3) arrays and a `reset()` works. The host side (forward kinematics and the
Jacobian for x and xdot, the PD law) uses the measured encoder angles and estimated velocity, as
the paper's computer did.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from spikeosc.control.osc import TaskPD
from spikeosc.sim.plant import Plant


class Controller(Protocol):
    def __call__(self, q: np.ndarray, f: np.ndarray) -> np.ndarray: ...
    def reset(self) -> None: ...


def run_loop(
    plant: Plant,
    controller: Controller,
    pd: TaskPD,
    target: Callable[[np.ndarray], np.ndarray],
    duration: float,
    q_start: np.ndarray,
    reference: Controller | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    progress_every: int = 500,
) -> dict[str, np.ndarray]:
    """Run one episode; returns the log (time first axis, then batch): t, q, q_meas, x, x_des, f, tau.

    With `reference`, the reference controller's torques on the same (q_meas, f*) are logged as
    `tau_ref` (how the neural controller's torque error is measured against the analytical one).
    """
    robot = plant.robot
    dt = plant.config.control_period
    steps = int(round(duration / dt))
    B, n = plant.batch, robot.n
    t = np.arange(steps) * dt
    x_des = target(t)  # (steps, 3)
    log = {
        "t": t,
        "q": np.empty((steps, B, n)),
        "q_meas": np.empty((steps, B, n)),
        "x_des": np.broadcast_to(x_des[:, None, :], (steps, B, 3)).copy(),
        "f": np.empty((steps, B, 3)),
        "tau": np.empty((steps, B, n)),
    }
    if reference is not None:
        log["tau_ref"] = np.empty((steps, B, n))
    controller.reset()
    meas = plant.reset(q_start)
    x = np.empty((B, 3))
    xdot = np.empty((B, 3))
    for k in range(steps):
        for b in range(B):
            xb, J, _ = robot.task_terms(meas.q[b])
            x[b] = xb
            xdot[b] = J @ meas.qdot[b]
        f = pd(x, xdot, x_des[k])
        tau = controller(meas.q, f)
        log["q"][k] = plant.q
        log["q_meas"][k] = meas.q
        log["f"][k] = f
        log["tau"][k] = tau
        if reference is not None:
            log["tau_ref"][k] = reference(meas.q, f)
        meas = plant.step(tau)
        if on_progress is not None and (k + 1) % progress_every == 0:
            on_progress(k + 1, steps)
    log["x"] = robot.fk(log["q"].reshape(-1, n)).reshape(steps, B, 3)
    return log
