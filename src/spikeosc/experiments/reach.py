"""The reaching experiment (paper IV): consecutive reaches to random goals, each with a hold."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

import spikeosc
from spikeosc.control.nullspace import PostureTask
from spikeosc.control.osc import (Gains, OrientationGains, PosePD,
                                  TaskDamping, TaskPD, Tracking, check_law)
from spikeosc.control.trajectory import ReachConfig, ReachTrajectory, make_reach_trajectory
from spikeosc.experiments import figures
from spikeosc.experiments.io import write_json, write_npz
from spikeosc.experiments.metrics import EpisodeParts, episode_metrics, path_deviation, reach_metrics
from spikeosc.robots.model import RobotModel
from spikeosc import engine
from spikeosc.sim.loop import Controller
from spikeosc.sim.plant import Plant, PlantConfig

NON_IDEALITIES = {
    "damping": "damping_on",
    "friction": "friction_on",
    "motor": "motor_nonlinearity_on",
    "limit": "torque_limit_on",
    "quantize": "quantize_on",
}


def plant_config(ideal: bool = False, disable: tuple[str, ...] = (),
                 base: PlantConfig | None = None) -> PlantConfig:
    """The robot's plant (`base`, from its profile; default Neurobot's), the ideal one, or the
    plant with some non-idealities switched off."""
    base = PlantConfig() if base is None else base
    if ideal:
        return PlantConfig.ideal(damping=base.damping, friction_pos=base.friction_pos,
                                 friction_neg=base.friction_neg, torque_limit=base.torque_limit,
                                 control_period=base.control_period)
    unknown = [d for d in disable if d not in NON_IDEALITIES]
    if unknown:
        raise ValueError(f"unknown plant feature(s) {unknown}; expected some of {sorted(NON_IDEALITIES)}")
    return replace(base, **{NON_IDEALITIES[d]: False for d in disable})


@dataclass
class ReachResult:
    log: dict[str, np.ndarray]
    traj: ReachTrajectory
    metrics: dict
    params: dict = field(default_factory=dict)


def run_reach(
    robot: RobotModel,
    controller: Controller,
    controller_name: str,
    seed: int,
    reach: ReachConfig = ReachConfig(),
    gains: Gains = Gains(),
    plant: PlantConfig = PlantConfig(),
    reference: Controller | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    on_step: Callable[[int], None] | None = None,
    extra_params: dict | None = None,
    posture=None,
    damping_on_host: bool = False,
    profile=None,
    recorders=(),
    backend: str = "auto",
    host=(),
    task: str = "position",
    orientation: OrientationGains | None = None,
    tracking: Tracking | None = None,
) -> ReachResult:
    """Run the reaching task. Goals come from `np.random.default_rng(seed)`; the run is deterministic.

    `profile` (spikeosc.robots.profile.RobotProfile) supplies the gains, the posture task and
    where the damping is computed, in place of those three arguments (and the orientation gains).
    `host` adds host terms of the caller's (an adaptive pool, `spikeosc.runtime.adaptive.
    AdaptiveTerm`) after those. The episode runs on the engine (`spikeosc.engine.run`): compiled
    unless a component has no compiled form (an on_step hook, a Nengo controller), which
    `log["python_because"]` names.

    task "pose": the end effector also holds the orientation it has at the start pose (the
    nominal posture) through every reach (control.osc.PosePD, a 6-D f*), and its goals are drawn
    so that each path can be followed with that orientation held (control.trajectory's module
    docstring); the controller must
    take (q, f*) with f* of 6 (force, moment), and the posture task acts in the pose task's null
    space. The log gains `orientation_error` (rad) and the metrics its RMSE.

    `tracking` (control.osc.Tracking; default the profile's, else off) adds the host's velocity
    feedforward and/or integral to f*, for the analytical and the neural controller alike (the
    position task's TaskPD and the pose task's PosePD, on either backend)."""
    if profile is not None:
        gains, posture, damping_on_host = profile.gains, profile.posture, profile.damping_on_host
        orientation = profile.orientation if orientation is None else orientation
        tracking = profile.tracking if tracking is None else tracking
    tracking = Tracking() if tracking is None else tracking
    check_law("jt", task, robot.n)
    if task == "pose" and orientation is None:
        raise ValueError("the pose task needs orientation gains (the robot profile's)")
    centre = np.zeros(robot.n) if reach.centre_q is None else np.asarray(reach.centre_q, float)
    q_start = centre if reach.start_q is None else np.asarray(reach.start_q, float)
    # The pose task holds the start orientation, so its goals are drawn reachable with it held.
    R_des = robot.pose_terms(q_start)[1] if task == "pose" else None
    traj = make_reach_trajectory(robot, reach, np.random.default_rng(seed), R_des=R_des)
    p = Plant(robot, plant)
    # The host's own joint torques beside the controller's: the posture task of a redundant arm
    # and, where the profile says so, the PD law's damping (TaskDamping explains why).
    terms = [] if posture is None else [PostureTask(robot, posture, task=task)]
    if task == "pose":
        if damping_on_host:
            terms.append(TaskDamping(robot, tuple(gains.kv) + (orientation.kw,) * 3))
        pd = PosePD(robot, replace(gains, kv=(0.0, 0.0, 0.0)) if damping_on_host else gains,
                    replace(orientation, kw=0.0) if damping_on_host else orientation,
                    R_des=R_des, tracking=tracking,
                    dt=plant.control_period, kv_ff=tuple(gains.kv) + (orientation.kw,) * 3)
    else:
        if damping_on_host:
            terms.append(TaskDamping(robot, gains.kv))
        pd = TaskPD(replace(gains, kv=(0.0, 0.0, 0.0)) if damping_on_host else gains,
                    tracking=tracking, dt=plant.control_period, kv_ff=gains.kv)
    terms.extend(host)
    t0 = time.perf_counter()
    ep = engine.Episode(p, controller, pd, traj.duration, q_start, target=traj, host=terms,
                        reference=reference, recorders=tuple(recorders),
                        hooks=() if on_step is None else (on_step,))
    log = engine.run(ep, backend=backend, on_progress=on_progress)
    wall = time.perf_counter() - t0
    m = episode_metrics(log, reach_metrics(log, traj),
                        EpisodeParts(controller=controller, pd=pd, name=controller_name, seed=seed,
                                     sim_time_s=traj.duration, wall_s=wall, n_joints=robot.n))
    m["path_deviation_max_m"] = path_deviation(log, traj)
    if "orientation_error" in log:
        oe = log["orientation_error"][:, 0]
        m["orientation_rmse_rad"] = float(np.sqrt(np.mean(oe**2)))
        m["orientation_max_rad"] = float(np.max(oe))
    params = {
        "robot": robot.name,
        "model_path": str(robot.path) if robot.path else None,
        "site": robot.site,
        "reach": reach.to_dict(),
        "gains": gains.to_dict(),
        "posture": None if posture is None else posture.to_dict(),
        "task": task,
        "orientation": None if task != "pose" else orientation.to_dict(),
        "damping_on_host": bool(damping_on_host),
        "tracking": tracking.to_dict(),
        "plant": plant.to_dict(),
        "goals_m": traj.goals,
        "start_m": traj.start,
        "version": spikeosc.__version__,
        **(extra_params or {}),
    }
    return ReachResult(log, traj, m, params)


def write_reach_outputs(result: ReachResult, out: Path, title: str) -> dict[str, list[str]]:
    """metrics.json, log.npz and the figures; returns the written paths by kind."""
    out = Path(out)
    doc = {"metrics": result.metrics, "params": result.params}
    written = {"metrics": [str(write_json(out / "metrics.json", doc))]}
    log = result.log
    written["log"] = [str(write_npz(out / "log.npz", **{k: np.asarray(v) for k, v in log.items()}))]
    figs = figures.trajectory_figure(log, out, title) + figures.paths_3d_figure(log, out, title)
    written["figures"] = [str(p) for p in figs]
    return written
