"""How much the closed loop costs beside the physics it drives, measured side by side.

`physics_vs_loop(robot, plant_config, sim_s)`:
  1. builds one plant with the given settings (its configured MuJoCo model: damping, friction,
     actuators, timestep) and a hold-still analytical episode on the compiled backend;
  2. runs both once to compile and warm the caches;
  3. alternates, `repeats` times: MuJoCo physics alone (`mj_step` for the same number of
     substeps, from the same start, in one C call: no controller, no sensing, no logging) and
     the episode (host kinematics, f*, Gamma = J^T f* + Gamma_g, the plant's motor response,
     friction and sensing, the log), each timed with perf_counter;
  4. returns the medians and loop / physics (issue 13's target: <= 1.3).
Alternating the two keeps a loaded machine's slow spells from landing on one side only.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np


def physics_vs_loop(robot, plant_config=None, sim_s: float = 2.0, repeats: int = 5) -> dict:
    """Median wall time of MuJoCo alone and of the compiled analytical loop for sim_s seconds of
    one robot; {"physics_s", "loop_s", "ratio", "sim_s", "repeats", "substeps", "backend"}."""
    from spikeosc.control.osc import AnalyticalController, Gains, TaskPD
    from spikeosc.engine import Episode, run
    from spikeosc.sim.plant import Plant, PlantConfig

    if not (sim_s > 0 and np.isfinite(sim_s)):
        raise ValueError(f"sim_s {sim_s!r} is not a positive number of seconds")
    if int(repeats) < 1:
        raise ValueError(f"repeats {repeats!r}: need at least one")
    cfg = PlantConfig() if plant_config is None else plant_config
    q0 = np.zeros(robot.n)
    x0 = robot.fk(q0)
    plant = Plant(robot, cfg)
    steps = int(round(sim_s / cfg.control_period))
    substeps = steps * plant.substeps

    def episode(duration):
        return Episode(plant, AnalyticalController(robot), TaskPD(Gains()), duration, q0,
                       target=lambda t: np.broadcast_to(x0, (len(t), 3)))

    def physics() -> float:
        plant.reset(q0)
        d = plant.data[0]
        t0 = time.perf_counter()
        mujoco.mj_step(plant.model, d, substeps)
        return time.perf_counter() - t0

    def loop() -> float:
        ep = episode(sim_s)
        t0 = time.perf_counter()
        log = run(ep, backend="compiled", progress_every=max(steps, 1))
        wall = time.perf_counter() - t0
        if "stop_reason" in log:
            raise RuntimeError(f"the timing episode stopped: {log['stop_reason']}")
        return wall

    run(episode(0.02), backend="compiled")  # compile (or load from the disk cache)
    physics()
    phys, lp = [], []
    for _ in range(int(repeats)):
        phys.append(physics())
        lp.append(loop())
    p, l = float(np.median(phys)), float(np.median(lp))
    return {"physics_s": p, "loop_s": l, "ratio": l / p, "sim_s": float(sim_s),
            "repeats": int(repeats), "substeps": int(substeps), "backend": "compiled"}
