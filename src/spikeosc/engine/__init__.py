"""The one closed-loop engine: an `Episode` of declared components, run by `run`.

    episode = Episode(plant, controller, pd, duration, q_start, target=traj,
                      host=[PostureTask(...), TaskDamping(...)], reference=AnalyticalController(robot),
                      recorders=[SpikeRaster(ctrl, k0, k1)])
    log = run(episode, backend="auto", on_progress=update)

1. `run` picks the backend: "compiled" (`spikeosc.engine.compiled`, whole chunks of control
   steps in one Numba call) when every component has a compiled implementation, else "python"
   (`spikeosc.sim.loop.run_loop`). User hooks have none: `hooks` (on_step callables), a
   `target_online`, host term, controller or recorder without `compiled_params()` (declared
   ones: the drawing's `SurfaceTarget` and `SceneRecorder`, `SpikeRaster`).
   backend="compiled" raises `NotCompiled` naming the component instead of falling back.
2. Both backends return the same log: t, q, q_meas, x, x_des, f, tau (time first, then robots),
   tau_ctrl with host terms, tau_ref with a reference, sensor_faults, sensor_fault_readings,
   controller_time_s, and on a stop (DivergenceGuard, or a sensor unreadable too long) the log
   truncated at the stop with stopped_at_s and stop_reason; `log["backend"]` says which ran.
3. The plant's physics (`spikeosc.sim.physics`) and the control laws (`control.osc`,
   `control.nullspace`) are single compiled functions that both backends call, so the backends
   agree bit for bit (tests/test_engine.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from spikeosc.engine.compiled import NotCompiled
from spikeosc.engine.recorders import SpikeRaster

BACKENDS = ("auto", "compiled", "python")

__all__ = ["BACKENDS", "Episode", "NotCompiled", "SpikeRaster", "backend_for", "run"]


@dataclass
class Episode:
    """One closed-loop run: the components and how long.

    plant : spikeosc.sim.plant.Plant (B robots).
    controller : anything with __call__(q, f) -> tau and reset(); compiled: a NeuralController
        (its `network`) or an AnalyticalController.
    pd : spikeosc.control.osc.TaskPD (or PosePD, the pose task's 6-D f*), the host's f* law
        (its clip counters are updated); its dimension is the task's on both backends.
    duration : s of robot time. q_start : (n,) or (B, n) start coordinates.
    target : x_des(t) for t (steps,) -> (steps, 3), e.g. a ReachTrajectory; or
    target_online : (k, t, plant) -> x_des or (x_des, xdot_des) asked each step; compiled with
        a `compiled_params()` (`control.drawing.SurfaceParams`, the drawing's SurfaceTarget).
    host : host terms term(q, qdot, f) -> (B, n) added to the controller's torque.
    reference : a controller evaluated on the same (q_meas, f*) into log["tau_ref"].
    recorders : declared recorders (`SpikeRaster`, the drawing's `SceneRecorder`), run by either
        backend after the step's log, before the plant step.
    hooks : on_step(k) callables, Python backend only.
    """

    plant: Any
    controller: Any
    pd: Any
    duration: float
    q_start: np.ndarray
    target: Callable[[np.ndarray], np.ndarray] | None = None
    target_online: Callable | None = None
    host: Sequence[Any] = ()
    reference: Any = None
    recorders: Sequence[Any] = ()
    hooks: Sequence[Callable[[int], None]] = field(default_factory=tuple)

    def __post_init__(self):
        self.host, self.recorders, self.hooks = tuple(self.host), tuple(self.recorders), tuple(self.hooks)
        if self.target is None and self.target_online is None:
            raise ValueError("an episode needs a target (x_des(t)) or a target_online callable")
        if not (self.duration > 0 and np.isfinite(self.duration)):
            raise ValueError(f"episode duration {self.duration!r} is not a positive number of seconds")


def backend_for(episode: Episode) -> tuple[str, str]:
    """("compiled", "") or ("python", why): the backend "auto" uses for this episode."""
    from spikeosc.engine import compiled

    try:
        compiled.check(episode)
    except NotCompiled as e:
        return "python", str(e)
    return "compiled", ""


def run(episode: Episode, backend: str = "auto", on_progress: Callable[[int, int], None] | None = None,
        progress_every: int = 500, parallel: bool | None = None) -> dict[str, np.ndarray]:
    """Run the episode; returns its log with log["backend"] (and log["python_because"] when
    "auto" chose Python). on_progress(k, steps) is called every `progress_every` steps.
    parallel (compiled backend): the robots on Numba's threads; None picks by the batch size
    (`compiled.run`); the log is the same bit for bit either way."""
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    why = ""
    if backend == "auto":
        backend, why = backend_for(episode)
    if backend == "compiled":
        from spikeosc.engine import compiled

        log = compiled.run(episode, on_progress=on_progress, progress_every=progress_every,
                           parallel=parallel)
    else:
        log = _run_python(episode, on_progress, progress_every)
    log["backend"] = np.array(backend)
    if why:
        log["python_because"] = np.array(why)
    return log


def _run_python(ep: Episode, on_progress, progress_every: int) -> dict[str, np.ndarray]:
    from spikeosc.sim.loop import run_loop

    calls = (*ep.recorders, *ep.hooks)
    for rec in (*ep.recorders, ep.target_online):
        if hasattr(rec, "reset"):
            rec.reset()

    def on_step(k: int) -> None:
        for c in calls:
            c(k)

    return run_loop(ep.plant, ep.controller, ep.pd, ep.target, ep.duration, ep.q_start,
                    reference=ep.reference, on_progress=on_progress, progress_every=progress_every,
                    on_step=on_step if calls else None, target_online=ep.target_online, host=ep.host)
