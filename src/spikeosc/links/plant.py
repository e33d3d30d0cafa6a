"""Links to the in-process MuJoCo plant: stepped as fast as it runs, or paced to wall-clock time."""

from __future__ import annotations

import time

import numpy as np

from spikeosc.links.base import LinkState
from spikeosc.robots.model import RobotModel
from spikeosc.sim.plant import Plant, PlantConfig


class PlantLink:
    """The `spikeosc.sim.Plant` (one robot) as a link: each `write` steps one control period.

    The state `read` returns is the plant's measurement (encoder reading, velocity estimate) after
    the last step; `time` is the plant's clock. The plant applies exactly the torque it is sent,
    so it does not compensate gravity.
    """

    compensates_gravity = False
    realtime = False
    name = "plant"

    def __init__(self, robot: RobotModel, config: PlantConfig | None = None, q_start: np.ndarray | None = None):
        self.robot = robot
        self.plant = Plant(robot, config, batch=1)
        self.n = robot.n
        self.control_period = self.plant.config.control_period
        cfg = self.plant.config
        self.torque_limit = np.asarray(cfg.torque_limit, float) if cfg.torque_limit_on else None
        self.q_start = np.zeros(self.n) if q_start is None else np.asarray(q_start, float)
        self._state = LinkState.zeros(self.n)
        self._tau = np.zeros((1, self.n))
        self.stopped_reason: str | None = None
        self._open = False

    def __enter__(self) -> "PlantLink":
        # One step at the start, then the reset (which restores every part of the plant's state):
        # the first step loads the plant's compiled functions (0.1-0.6 s on a 2-core machine),
        # which must not land in the first cycle of a paced link (the driver then ran hundreds of
        # late cycles back to back to catch up).
        self.plant.reset(self.q_start)
        self.plant.step(np.zeros((1, self.n)))
        meas = self.plant.reset(self.q_start)
        self._store(meas)
        self._open = True
        return self

    def __exit__(self, *exc) -> None:
        self.stop(None)

    def _store(self, meas) -> None:
        self._state.q[:] = meas.q[0]
        self._state.dq[:] = meas.qdot[0]
        self._state.time = self.plant.time

    def read(self) -> LinkState:
        return self._state

    def write(self, tau: np.ndarray) -> None:
        self._tau[0] = tau
        self._store(self.plant.step(self._tau))

    def true_q(self) -> np.ndarray:
        return self.plant.q[0]

    def stop(self, reason: str | None) -> None:
        if self._open:
            self._open = False
            self.stopped_reason = reason


class PacedPlantLink(PlantLink):
    """The plant run "live": `read` returns state k no earlier than k control periods of wall
    clock after the start, as a robot's state stream does, so any model (Neurobot too) runs in
    real time against the driver's watchdog. If the driver falls behind, the plant does not skip
    ahead: the next state comes at once and the driver sees the late cycle."""

    realtime = True
    name = "paced"

    def __enter__(self) -> "PacedPlantLink":
        super().__enter__()
        self._t0 = time.perf_counter()
        self._k = 0
        return self

    def read(self) -> LinkState:
        left = self._t0 + self._k * self.control_period - time.perf_counter()
        if left > 0:
            time.sleep(left)  # Linux wakes ~50-100 us late: inside the cycle's jitter
        return self._state

    def write(self, tau: np.ndarray) -> None:
        super().write(tau)
        self._k += 1
