"""`spikeosc reproduce`: every result of the paper, ours beside it, as DIR/index.html + DIR/report.json."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from spikeosc.cli import RunFailed, UserError, app
from spikeosc.commands.common import stderr, stdout


class RichProgress:
    """Two bars on stderr: the stages, and the steps of the current one."""

    def __init__(self, prog: Progress):
        self.prog = prog
        self.stages = prog.add_task("stages", total=1)
        self.steps = prog.add_task("", total=1, visible=False)
        self._label = ""

    def stage(self, index: int, total: int, name: str) -> None:
        self.prog.update(self.stages, completed=index, total=total,
                         description=f"stage {min(index + 1, total)}/{total}: {name}")
        self.prog.update(self.steps, visible=False, completed=0)
        self._label = ""

    def step(self, label: str, done: int, total: int) -> None:
        if label != self._label:  # a new piece of work: restart the bar's clock
            self._label = label
            self.prog.reset(self.steps, total=max(total, 1), description=f"  {label}", visible=True)
        self.prog.update(self.steps, completed=done, total=max(total, 1), visible=True)

    def log(self, text: str) -> None:
        self.prog.console.print(text, highlight=False)


@app.command()
def reproduce(
    out: Path = typer.Option(Path("out/report"), help="directory for index.html, report.json and every figure"),
    quick: bool = typer.Option(False, "--quick", help="fewer seeds and reaches, a short drawing, the quick "
                                                      "benchmark (1-2 minutes instead of 6-9)"),
    render_only: bool = typer.Option(False, "--render-only", help="only re-render DIR/index.html from DIR/report.json"),
    workers: int = typer.Option(None, help="local worker processes for the sweep stage's runs (default: the "
                                           "number of cores; 1 = one after another)"),
) -> None:
    """Reproduce the paper: Table I, Fig. 3, Fig. 4A-C, Fig. 1B, drawing, speed; one HTML page."""
    from spikeosc.experiments.io import OutputError, ensure_writable_dir, output_lock
    from spikeosc.experiments.report import ReportError, ReproduceConfig, load_report
    from spikeosc.experiments.report.html import write_html

    if render_only:
        if quick:
            raise UserError("--render-only re-renders an existing report; --quick does not apply to it")
        if out.exists() and not out.is_dir():
            raise UserError(f"--out {str(out)!r} is a file; expected the folder of a reproduce run")
        try:
            load_report(out)
            with output_lock(out):
                path = write_html(out)
        except ReportError as exc:
            raise UserError(str(exc)) from None
        stderr.print(f"wrote {path}")
        return
    from spikeosc.commands.common import check_count
    from spikeosc.experiments.parallel import default_workers

    if workers is None:
        workers = default_workers()
    check_count(workers, "--workers", 1, 1024, why="local worker processes")
    try:
        out = ensure_writable_dir(out)
    except OutputError as exc:
        raise UserError(str(exc)) from None
    with output_lock(out):
        _reproduce(out, quick, workers)


def _reproduce(out: Path, quick: bool, workers: int = 1) -> None:
    from spikeosc.experiments.report import ReportError, ReproduceConfig
    from spikeosc.experiments.report import reproduce as run

    cfg = ReproduceConfig.quick() if quick else ReproduceConfig.full()
    argv = "spikeosc reproduce" + (" --quick" if quick else "") + f" --out {shlex.quote(str(out))}"
    t0 = time.perf_counter()
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=stderr, transient=True, disable=not stderr.is_terminal) as prog:
        p = RichProgress(prog)
        if not stderr.is_terminal:  # no live bars in a log file: the stage lines still show progress
            p.log = lambda text: print(text, file=sys.stderr, flush=True)  # type: ignore[method-assign]
        try:
            report = run(out, cfg, p, argv=argv, workers=workers)
        except ReportError as exc:
            raise UserError(str(exc)) from None
    stdout.print(summary_table(report))
    failed = [k for k, s in report["sections"].items() if s.get("status") != "ok"]
    stderr.print(f"wrote {out / 'index.html'} and {out / 'report.json'} in {time.perf_counter() - t0:.0f} s"
                 + (f"; missing: {', '.join(failed)} (see the page)" if failed else ""))
    broken = [k for k in failed if report["sections"][k].get("status") == "failed"]
    if broken:  # the run completed, some stages did not: exit 1, as the README says
        raise RunFailed(f"{len(broken)} stage(s) failed: {', '.join(broken)}; see {out / 'index.html'}")


def summary_table(report: dict):
    """The page's paper-vs-ours rows as a terminal table, so the first command shows results."""
    from rich.table import Table

    from spikeosc.experiments.report.html import fmt

    table = Table(title="spikeosc reproduces Menon et al. (2014): the paper's numbers beside ours")
    for col in ("result", "paper", "where", "ours"):
        table.add_column(col, justify="right" if col in ("paper", "ours") else "left")
    for name, sec in report["sections"].items():
        for c in sec.get("comparisons", []):
            paper = c.get("paper_text") or fmt(c.get("paper"))
            ours = fmt(c.get("ours")) + (f" {c['unit']}" if c.get("unit") and c.get("ours") is not None else "")
            table.add_row(c["quantity"], paper, c.get("cite", ""), ours)
    return table
