"""Reaching metrics.

Normalization used everywhere a percentage appears: an axis's RMSE divided by the span
(max - min) of the DESIRED end-effector trajectory along that axis over the whole run, times 100.
It is the normalized RMSE of tracking; the paper's percentages (IV.B) are read the same way.
"""

from __future__ import annotations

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
        out["torque_error"] = np.sqrt(np.mean(d**2, axis=0)) / ref_rms
        out["per_reach_torque_error"] = np.array(
            [np.sqrt(np.mean(d[idx == r] ** 2, axis=0)) / ref_rms for r in done]
        )
    if "q" in log and getattr(traj, "centre_q", None) is not None:
        out["max_joint_offset_deg"] = np.rad2deg(
            np.abs(log["q"][:, b] - np.asarray(traj.centre_q)).max(axis=0))
    return out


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
