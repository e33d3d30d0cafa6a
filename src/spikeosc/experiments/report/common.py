"""What the stages of `spikeosc reproduce` share: the run's state (`Run`), the page's building
blocks (tables, figures, paper-vs-ours rows), shell-quoted commands, and the machine's description."""

from __future__ import annotations

import os
import platform
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np

import spikeosc
from spikeosc.experiments.neural import NeuralOptions
from spikeosc.experiments.report.config import PAPER_CLAIMS, Progress, ReproduceConfig

REPO_ROOT = Path(__file__).resolve().parents[4]  # src/spikeosc/experiments/report/common.py

def table(title: str, columns: list[str], rows: list[list], formats: list[str] | None = None,
          note: str = "") -> dict:
    """A page table: cells are numbers or strings; `formats` (per column, Python format specs)
    say how the page prints each number."""
    return {"title": title, "columns": columns, "rows": rows, "formats": formats or [""] * len(columns),
            "note": note}


def fig(path: Path, root: Path, caption: str) -> dict:
    return {"file": Path(path).relative_to(root).as_posix(), "caption": caption}


def cmp(quantity: str, claim: str, ours, unit: str, note: str = "", paper=None) -> dict:
    """One paper-vs-ours row; `paper` overrides the claim's value (e.g. a derived ratio)."""
    c = PAPER_CLAIMS[claim]
    return {"quantity": quantity, "claim": claim, "paper": c["value"] if paper is None else paper,
            "paper_text": c["display"] if paper is None else None,
            "paper_unit": c["unit"] if paper is None else unit, "cite": c["cite"],
            "ours": ours, "unit": unit, "note": note}


def shell_path(p: Path) -> str:
    s = str(p)
    return s if all(ch.isalnum() or ch in "/._-+:=," for ch in s) else "'" + s.replace("'", "'\\''") + "'"


def opts_flags(opts: NeuralOptions, allowed: tuple[str, ...]) -> str:
    """CLI flags for the options that differ from the defaults (only those the command has)."""
    default = NeuralOptions()
    flags = []
    for name in allowed:
        v = getattr(opts, name)
        if v != getattr(default, name):
            flags.append(f"--{name.replace('_', '-')} {v}")
    return (" " + " ".join(flags)) if flags else ""


def _git_commit() -> dict:
    root = REPO_ROOT
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return {}
    if head.returncode != 0:
        return {}
    return {"commit": head.stdout.strip(), "modified_tracked_files": len(dirty.stdout.splitlines())}


def machine_info() -> dict:
    import matplotlib
    import mujoco
    import numba
    import scipy
    import sympy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {"spikeosc": spikeosc.__version__, "python": platform.python_version(), "numpy": np.__version__,
                "scipy": scipy.__version__, "sympy": sympy.__version__, "mujoco": mujoco.__version__,
                "numba": numba.__version__, "matplotlib": matplotlib.__version__}
    try:
        import nengo

        versions["nengo"] = nengo.__version__
    except ImportError:
        pass
    mem = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal"):
                    mem = float(line.split()[1]) / 2**20
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": mem, "platform": platform.platform(),
            "numba_threads": numba.config.NUMBA_NUM_THREADS, "versions": versions, "git": _git_commit()}


def load_avg() -> list[float] | None:
    try:
        return list(os.getloadavg())
    except OSError:
        return None


class Run:
    """State shared by the stages of one reproduce run: where it writes, its configuration, the
    progress sink, the robot, and what earlier stages left for later ones (the factorization, the
    compiled controller, the sections written so far)."""

    def __init__(self, out: Path, cfg: ReproduceConfig, progress: Progress, argv: str, workers: int = 1):
        from spikeosc.experiments.sweep import controller_path
        from spikeosc.robots.model import RobotModel

        self.out, self.cfg, self.p, self.argv = out, cfg, progress, argv
        self.workers = workers  # the sweep stage's local worker processes (1: serial); not a setting
        self.robot = RobotModel.builtin("neurobot")
        self.fz = None
        self.compiled = None
        self.sweep_dir = out / "sweep"
        # Where the sweep caches this controller (the name carries the hash of its build settings).
        self.controller_path = controller_path(self.sweep_dir, self.robot, self.opts(), cfg.main_neurons,
                                               cfg.main_seed)
        self.sections: dict[str, dict] = {}

    def opts(self, n: int | None = None) -> NeuralOptions:
        return replace(self.cfg.neural, neurons=n or self.cfg.main_neurons)
