"""End-of-run metrics: the one path every episode's metrics take (`episode_metrics`), and the
reaching task's own (`reach_metrics`; the drawing task's are spikeosc.experiments.draw.draw_metrics).

`episode_metrics(log, task, parts)`, in order:
  1. the task's own metrics (tracking, contact, ...), as given;
  2. the task-space PD's force clipping (fraction of steps, and per axis);
  3. sensor faults: control steps with a lost reading, and lost readings, per step run;
  4. whether the run was stopped early (divergence guard, blind sensors), when and why;
  5. the torque error against the reference controller on the same states, where the log has
     one (RMS difference over the RMS reference torque, per joint; the controller's own torque,
     without the host's terms), unless the task scored it already;
  6. the network's size and activity, for a neural controller: neurons per pool, total neurons,
     pools, layers, mean firing rate, and the fraction of inputs outside its domain;
  7. timing (real-time factor of the whole loop and of the controller alone) and identity
     (seed, controller name).

Reaching normalization used everywhere a percentage appears: an axis's RMSE divided by the span
(max - min) of the DESIRED end-effector trajectory along that axis over the whole run, times 100.
It is the normalized RMSE of tracking; the paper's percentages (IV.B) are read the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from spikeosc.control.trajectory import ReachTrajectory


def reach_metrics(log: dict[str, np.ndarray], traj: ReachTrajectory, b: int = 0) -> dict:
    t = log["t"]
    x, x_des = log["x"][:, b], log["x_des"][:, b]
    err = x - x_des
    span = np.ptp(x_des, axis=0)
    span = np.where(span > 0, span, np.nan)
    rmse = np.sqrt(np.mean(err**2, axis=0))
    idx = traj.reach_index(t)
    # A run stopped early (divergence) has data for its first reaches only: those are scored.
    done = [r for r in range(len(traj.goals)) if np.any(idx == r)]
    per_reach = np.array([np.sqrt(np.mean(err[idx == r] ** 2, axis=0)) for r in done]).reshape(-1, 3)
    hold = []
    for r in done:
        end = (r + 1) * traj.segment_time
        window = (t >= end - min(1.0, traj.hold_time)) & (t < end)
        hold.append(err[window].mean(axis=0) if window.any() else np.full(3, np.nan))
    hold = np.array(hold).reshape(-1, 3)
    out = {
        "rmse_m": rmse,
        "rmse_pct": 100.0 * rmse / span,
        "trajectory_span_m": span,
        "rmse_norm_m": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
        "per_reach_rmse_m": per_reach,
        "per_reach_rmse_pct": 100.0 * per_reach / span,
        "hold_offset_m": np.mean(np.abs(hold), axis=0),
        "hold_offset_norm_m": float(np.mean(np.linalg.norm(hold, axis=1))),
        "per_reach_hold_offset_m": hold,
        "max_error_m": float(np.max(np.linalg.norm(err, axis=1))),
    }
    if "tau_ref" in log:
        tau = log["tau_ctrl"] if "tau_ctrl" in log else log["tau"]  # without the host's terms
        d = tau[:, b] - log["tau_ref"][:, b]
        ref_rms = np.sqrt(np.mean(log["tau_ref"][:, b] ** 2, axis=0))
        out["torque_error"] = torque_error(log, b)
        out["per_reach_torque_error"] = np.array(
            [np.sqrt(np.mean(d[idx == r] ** 2, axis=0)) / ref_rms for r in done]
        )
    if "q" in log and getattr(traj, "centre_q", None) is not None:
        out["max_joint_offset_deg"] = np.rad2deg(
            np.abs(log["q"][:, b] - np.asarray(traj.centre_q)).max(axis=0))
    return out


@dataclass(frozen=True)
class EpisodeParts:
    """The parts of one finished episode that its metrics read besides the log."""

    controller: Any  # the controller that ran (a neural one adds its network's numbers)
    pd: Any  # the task-space PD (TaskPD: its clip counters)
    name: str  # "analytical", "neural", ...
    seed: int
    sim_time_s: float  # robot time the episode was planned for
    wall_s: float  # wall time of the loop
    n_joints: int


def network_metrics(controller) -> dict:
    """Size and activity of a spiking controller (empty for any other controller)."""
    if not hasattr(controller, "pool_sizes"):
        return {}
    return {"neurons_per_pool": int(controller.pool_sizes[0]), "total_neurons": int(controller.n_neurons),
            "pools": int(controller.n_pools), "layers": int(getattr(controller, "n_layers", 1)),
            "mean_rate_hz": float(controller.mean_rate()[0])}


def torque_error(log: dict[str, np.ndarray], b: int = 0) -> np.ndarray:
    """Per joint: RMS of (controller torque - reference torque) over the RMS reference torque."""
    tau = log["tau_ctrl"] if "tau_ctrl" in log else log["tau"]  # without the host's terms
    d = tau[:, b] - log["tau_ref"][:, b]
    return np.sqrt(np.mean(d**2, axis=0)) / np.sqrt(np.mean(log["tau_ref"][:, b] ** 2, axis=0))


def episode_metrics(log: dict[str, np.ndarray], task: dict, parts: EpisodeParts) -> dict:
    """The metrics of one finished episode (steps in the module docstring)."""
    m = dict(task)  # 1
    pd = parts.pd  # 2
    m["force_clip_fraction"] = pd.clip_fraction
    m["force_clip_fraction_per_axis"] = pd.clipped_components / max(pd.steps, 1)
    steps = max(len(log["t"]), 1)  # 3
    m["sensor_fault_fraction"] = float(log["sensor_faults"][0]) / steps
    m["sensor_fault_reading_fraction"] = float(log["sensor_fault_readings"][0]) / (steps * parts.n_joints)
    m["diverged"] = "stop_reason" in log  # 4
    m["diverged_at_s"] = float(log["stopped_at_s"]) if m["diverged"] else None
    m["diverged_reason"] = str(log["stop_reason"]) if m["diverged"] else None
    if "tau_ref" in log and "torque_error" not in m:  # 5
        m["torque_error"] = torque_error(log)
    m.update(network_metrics(parts.controller))  # 6
    if hasattr(parts.controller, "input_saturation_fraction"):
        m["input_saturation_fraction"] = float(parts.controller.input_saturation_fraction)
    m["real_time_factor"] = parts.sim_time_s / parts.wall_s  # 7
    m["controller_real_time_factor"] = parts.sim_time_s / max(float(log["controller_time_s"]), 1e-12)
    m["wall_time_s"] = parts.wall_s
    if "backend" in log:  # which engine backend ran the episode, and why not the compiled one
        m["engine_backend"] = str(log["backend"])
        if "python_because" in log:
            m["engine_python_because"] = str(log["python_because"])
    m["sim_time_s"] = parts.sim_time_s
    m["seed"] = parts.seed
    m["controller"] = parts.name
    return m


def path_deviation(log: dict, traj, b: int = 0) -> np.ndarray:
    """Per reach, the largest distance (m) of the end effector from the straight segment between
    the reach's start and goal, over the reach and its hold."""
    t, x = log["t"], log["x"][:, b]
    idx = traj.reach_index(t)
    out = []
    for r in range(len(traj.goals)):
        sel = idx == r
        if not sel.any():
            break
        a = traj.start if r == 0 else traj.goals[r - 1]
        d = traj.goals[r] - a
        s = np.clip((x[sel] - a) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
        out.append(float(np.max(np.linalg.norm(x[sel] - (a + s[:, None] * d), axis=1))))
    return np.array(out)
