"""How much the closed loop costs beside the physics it drives, measured side by side.

`physics_vs_loop(robot, plant_config, sim_s)`:
  1. builds one plant with the robot profile's settings (its configured MuJoCo model: damping,
     friction, actuators, timestep) and the analytical episode `reach` would run, holding the
     profile's home posture, on the compiled backend;
  2. runs both once to compile and warm the caches;
  3. alternates, `repeats` times: MuJoCo physics alone and the episode, each timed with
     perf_counter. Physics alone replays the episode's own torque commands (so MuJoCo meets the
     same states, joint limits and constraints as in the loop) from the same start: per control
     step the command into ctrl (or qfrc_applied), then the substeps of mj_step, in one compiled
     call (`replay`): no host kinematics, controller, motor model, friction term, sensing or
     log. Both sides run MuJoCo with its profiling timers off, as the engine's compiled loop
     does (`mujoco_c.timers_off`; until 2026-12-21 both ran with them on, the bindings' default,
     which made MuJoCo's own time ~1.6x longer for Neurobot and so the ratio smaller). The episode is everything: host kinematics, f*, Gamma = J^T f* + Gamma_g, the plant's
     motor response, friction and sensing, the guard, the log;
  4. returns the medians and loop / physics (issue 13's target: <= 1.3), and the median wall of
     a two-step episode (`setup_s`: the run's fixed cost, the setup before and after its steps,
     which the loop's time includes).
Alternating the two keeps a loaded machine's slow spells from landing on one side only.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from spikeosc.engine import mujoco_c as C


@numba.njit(cache=True, nogil=True)
def replay(fn, m, d, ctrl_addr, qfrc_addr, nu, nv, act, gear, dof_adr, AT, tau, substeps):
    """MuJoCo alone: each control step's torques tau[k] (n,) into ctrl (act, / gear) or, without
    actuators, A^T tau into qfrc_applied (dof_adr); then `substeps` mj_step calls."""
    for k in range(tau.shape[0]):
        if nu > 0:
            c = C.f64(ctrl_addr, nu)
            for i in range(act.shape[0]):
                c[act[i]] = tau[k, i] / gear[i]
        else:
            qf = C.f64(qfrc_addr, nv)
            t = np.dot(AT, tau[k])
            for i in range(dof_adr.shape[0]):
                qf[dof_adr[i]] = t[i]
        for s in range(substeps):
            C.call_md(fn[C.STEP], m, d)


def physics_vs_loop(robot, plant_config=None, sim_s: float = 2.0, repeats: int = 5, profile=None) -> dict:
    """Median wall time of MuJoCo alone and of the compiled analytical loop for sim_s seconds of
    one robot holding its profile's home posture with its profile's gains, host terms (posture
    task, damping on the host) and plant (`plant_config` overrides the plant);
    {"physics_s", "loop_s", "ratio", "ratio_of_minima", "setup_s", "sim_s", "repeats",
    "substeps", "backend"}."""
    from dataclasses import replace

    from spikeosc.control.nullspace import PostureTask
    from spikeosc.control.osc import AnalyticalController, TaskDamping, TaskPD
    from spikeosc.engine import Episode, run
    from spikeosc.robots.profile import robot_profile
    from spikeosc.sim.plant import Plant

    if not (sim_s > 0 and np.isfinite(sim_s)):
        raise ValueError(f"sim_s {sim_s!r} is not a positive number of seconds")
    if int(repeats) < 1:
        raise ValueError(f"repeats {repeats!r}: need at least one")
    prof = robot_profile(robot) if profile is None else profile
    cfg = prof.plant if plant_config is None else plant_config
    q0 = np.asarray(prof.home, dtype=float)
    x0 = robot.fk(q0)
    plant = Plant(robot, cfg)
    steps = int(round(sim_s / cfg.control_period))
    substeps = steps * plant.substeps
    gains = replace(prof.gains, kv=(0.0, 0.0, 0.0)) if prof.damping_on_host else prof.gains

    def episode(duration):
        terms = [] if prof.posture is None else [PostureTask(robot, prof.posture)]
        if prof.damping_on_host:
            terms.append(TaskDamping(robot, prof.gains.kv))
        return Episode(plant, AnalyticalController(robot), TaskPD(gains), duration, q0, host=terms,
                       target=lambda t: np.broadcast_to(x0, (len(t), 3)))

    n, m = robot.n, plant.model
    act = np.ascontiguousarray(robot.actuator_ids if m.nu else np.arange(n), dtype=np.int64)
    gear = np.ascontiguousarray(m.actuator_gear[act, 0] if m.nu else np.ones(n), dtype=float)
    AT = np.ascontiguousarray(np.asarray(robot.A, dtype=float).T)
    dof_adr = np.ascontiguousarray(robot.dof_adr, dtype=np.int64)
    tau = np.zeros((steps, n))

    def physics() -> float:
        plant.reset(q0)
        d = plant.data[0]
        d.qfrc_applied[:] = 0.0  # no friction term left over from the loop
        with C.timers_off():  # as the loop's chunks run MuJoCo (`mujoco_c.timers_off`)
            t0 = time.perf_counter()
            replay(C.FN, m._address, d._address, d.ctrl.ctypes.data, d.qfrc_applied.ctypes.data, int(m.nu),
                   int(m.nv), act, gear, dof_adr, AT, tau, int(plant.substeps))
            return time.perf_counter() - t0

    def loop(duration=sim_s) -> float:
        ep = episode(duration)
        t0 = time.perf_counter()
        log = run(ep, backend="compiled", progress_every=max(steps, 1))
        wall = time.perf_counter() - t0
        if "stop_reason" in log:
            raise RuntimeError(f"the timing episode stopped: {log['stop_reason']}")
        if duration == sim_s:
            tau[:] = log["tau"][:, 0]  # what physics alone replays
        return wall

    loop()  # compile (or load from the disk cache); its torques are the replay's
    physics()
    phys, lp, setup = [], [], []
    for _ in range(int(repeats)):
        phys.append(physics())
        lp.append(loop())
        setup.append(loop(2 * cfg.control_period))  # two steps: the run's fixed cost, for the reader
    p, l = float(np.median(phys)), float(np.median(lp))
    # the fastest of each side too: on a loaded machine the minimum is the least disturbed run
    return {"physics_s": p, "loop_s": l, "ratio": l / p, "ratio_of_minima": min(lp) / min(phys),
            "setup_s": float(np.median(setup)), "sim_s": float(sim_s),
            "repeats": int(repeats), "substeps": int(substeps), "backend": "compiled"}
