"""Figures for reaching runs (PNG and SVG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from spikeosc.experiments.io import save_figure  # noqa: E402

AXES = ("x", "y", "z")


def _save(fig, out: Path, stem: str) -> list[Path]:
    paths = [save_figure(fig, out / f"{stem}.png", dpi=130), save_figure(fig, out / f"{stem}.svg")]
    plt.close(fig)
    return paths


def trajectory_figure(log: dict, out: Path, title: str, b: int = 0) -> list[Path]:
    t, x, xd = log["t"], log["x"][:, b], log["x_des"][:, b]
    fig, axs = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(t, xd[:, i] * 100, "--", color="0.3", lw=1.2, label="desired")
        ax.plot(t, x[:, i] * 100, color="C0", lw=1.2, label="actual")
        ax.set_ylabel(f"{AXES[i]} (cm)")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", ncol=2, fontsize=8)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, out, "trajectory")


def paths_3d_figure(log: dict, out: Path, title: str, b: int = 0) -> list[Path]:
    x, xd = log["x"][:, b] * 100, log["x_des"][:, b] * 100
    fig = plt.figure(figsize=(6.5, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*xd.T, "--", color="0.3", lw=1, label="desired")
    ax.plot(*x.T, color="C0", lw=1, label="actual")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_zlabel("z (cm)")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, out, "paths3d")
