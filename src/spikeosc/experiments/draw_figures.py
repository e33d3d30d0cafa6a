"""drawing.png: the ink left on the surface over the desired shape, the surface's motion, the
normal force."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spikeosc.experiments.figures import _save, plt


def ink_segments(log: dict, b: int = 0, threshold: float = 1e-3) -> np.ndarray:
    """The pen's (u, v) in the surface frame (T, 2), NaN where the pen is off the surface."""
    uv = np.array(log["pen_local"][:, b, :2], dtype=float)
    uv[~(log["normal_force"][:, b] > threshold)] = np.nan
    return uv


def drawing_figure(log: dict, metrics: dict, out: Path, title: str, b: int = 0) -> list[Path]:
    t = log["t"]
    t_draw = float(log["t_draw"])
    ink = ink_segments(log, b)
    ink[t < t_draw] = np.nan  # the landing is not part of the drawing
    shape = np.asarray(log["shape_points"])
    fig = plt.figure(figsize=(13, 6.2))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.0, 1.25])
    ax = fig.add_subplot(gs[:, 0])
    ax.plot(shape[:, 0] * 100, shape[:, 1] * 100, "--", color="0.45", lw=1.3, label="desired shape")
    ax.plot(ink[:, 0] * 100, ink[:, 1] * 100, color="#1f3b99", lw=0.9, label="ink (pen on surface)")
    lift = (log["normal_force"][:, b] <= 1e-3) & (t >= t_draw)
    if lift.any():
        uv = log["pen_local"][lift, b, :2] * 100
        ax.plot(uv[:, 0], uv[:, 1], ".", color="C3", ms=1.5, label="pen lifted")
    ax.set_aspect("equal")
    pad = 0.25 * np.ptp(shape, axis=0).max() * 100
    ax.set_xlim(shape[:, 0].min() * 100 - pad, shape[:, 0].max() * 100 + pad)
    ax.set_ylim(shape[:, 1].min() * 100 - pad, shape[:, 1].max() * 100 + pad)
    ax.set_xlabel("u, surface frame (cm)")
    ax.set_ylabel("v, surface frame (cm)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"in-plane RMSE {metrics['inplane_rmse_m'] * 1e3:.1f} mm, max {metrics['inplane_max_error_m'] * 1e3:.1f} mm",
                 fontsize=10)

    ax_s = fig.add_subplot(gs[0, 1])
    disp = (log["surface_origin"][:, b] - log["surface_origin"][0, b]) * 100
    for i, name in enumerate("xyz"):
        ax_s.plot(t, disp[:, i], color=f"C{i}", lw=1.0, label=name)
    ax_s.axvline(t_draw, color="0.6", lw=0.8, ls=":")
    ax_s.set_ylabel("surface displacement (cm)")
    ax_s.grid(alpha=0.3)
    ax_s.legend(loc="upper right", ncol=3, fontsize=8)
    ax_s.set_title(f"surface motion: {metrics.get('perturbation', '')}, peak "
                   f"{metrics['surface_peak_displacement_m'] * 100:.1f} cm", fontsize=10)

    ax_f = fig.add_subplot(gs[1, 1], sharex=ax_s)
    ax_f.plot(t, log["normal_force"][:, b], color="C4", lw=0.7, label="normal force")
    ax_f.axhline(metrics["normal_force_commanded_n"], color="k", lw=0.8, ls="--", label="commanded press")
    ax_f.axvline(t_draw, color="0.6", lw=0.8, ls=":", label="drawing starts")
    ax_f.set_ylabel("pen normal force (N)")
    ax_f.set_xlabel("time (s)")
    ax_f.grid(alpha=0.3)
    ax_f.legend(loc="upper right", fontsize=8, ncol=3)
    top = max(3 * metrics["normal_force_commanded_n"], np.percentile(log["normal_force"][:, b], 99.5) * 1.2)
    ax_f.set_ylim(0, top)
    ax_f.set_title(f"in contact {100 * metrics['contact_fraction']:.1f} % of the drawing; "
                   f"mean {metrics['normal_force_mean_n']:.2f} N, std {metrics['normal_force_std_n']:.2f} N, "
                   f"max {metrics['normal_force_max_n']:.2f} N", fontsize=10)
    verdict = "stable" if metrics["stable"] else "UNSTABLE"
    fig.suptitle(f"{title}  [{verdict}]")
    fig.tight_layout()
    return _save(fig, out, "drawing")
