"""Pieces shared by subcommands: robot selection, progress bars, metric tables."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from spikeosc.cli import UserError
from spikeosc.robots.model import RobotModel

# Piped output gets a wide console so tables keep one row per line.
stdout = Console(width=None if sys.stdout.isatty() else 160)
stderr = Console(stderr=True)


def load_robot(robot: str | None, model: Path | None, site: str | None = None) -> RobotModel:
    if robot and model:
        raise UserError("give either --robot or --model, not both")
    if model is not None:
        return RobotModel.from_file(model, site=site)
    rm = RobotModel.builtin(robot or "neurobot")
    if site is not None and site != rm.site:
        rm = RobotModel.from_file(rm.path, site=site, name=rm.name)
    return rm


@contextmanager
def progress_bar(description: str, total: int, enabled: bool = True) -> Iterator:
    """A Rich progress bar on stderr; yields update(done, total)."""
    if not enabled:
        yield lambda done, total: None
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=stderr,
        transient=True,
    ) as prog:
        task = prog.add_task(description, total=total)
        yield lambda done, total_: prog.update(task, completed=done, total=total_)
