"""`reproduce`: every stage in order into one folder, then report.json and index.html; and
`load_report`, which reads report.json back for the page (refusing anything else).

A stage that fails records its error and the page says so; the other stages still run. A
ReportError (an output folder that holds results made with other settings) stops the run before
any work.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path

from spikeosc.experiments.io import write_json
from spikeosc.experiments.report import beyond, controller, draw, factorization, reach, speed, sweep
from spikeosc.experiments.report.common import Run, load_avg, machine_info, shell_path
from spikeosc.experiments.report.config import (NORMALIZATION, PAPER_CLAIMS, REPORT_VERSION, Progress,
                                                ReportError, ReproduceConfig)


def check_report(run: Run) -> None:
    """Refuse a DIR holding the report of a run with another configuration."""
    from spikeosc.experiments.io import first_difference, jsonable

    path = run.out / "report.json"
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return  # unreadable: this run rewrites it
    have = old.get("config") if isinstance(old, dict) else None
    want = jsonable(run.cfg.to_dict())
    if isinstance(have, dict) and have != want:
        raise ReportError(f"{run.out} holds a report made with other settings "
                          f"({first_difference(have, want)}); use another --out or remove it")


STAGES = ("factorization", "controller", "sweep", "reach", "draw", "speed", "beyond")
STAGE_FUNCTIONS = {"factorization": factorization.factorization, "controller": controller.controller,
                   "sweep": sweep.sweep, "reach": reach.reach, "draw": draw.draw, "speed": speed.speed,
                   "beyond": beyond.beyond}


def reproduce(out: str | os.PathLike, cfg: ReproduceConfig, progress: Progress | None = None,
              argv: str = "", workers: int = 1) -> dict:
    """Run every stage into `out`, write out/report.json and out/index.html; returns the report.

    `workers` > 1 runs the sweep stage's runs on that many local processes (the same results)."""
    from spikeosc.experiments.io import ensure_writable_dir
    from spikeosc.experiments.report.html import write_html

    out = ensure_writable_dir(out)
    p = progress or Progress()
    run = Run(out, cfg, p, argv, workers=workers)
    from spikeosc.experiments.sweep import SweepPlan

    check_report(run)  # before any work
    sweep.check_sweep_dir(run, SweepPlan(tuple(cfg.neurons), cfg.reaches, tuple(cfg.seeds)))
    started = datetime.now(timezone.utc)
    t0 = time.perf_counter()
    load0 = load_avg()
    machine = machine_info()
    for i, name in enumerate(STAGES):
        p.stage(i, len(STAGES), name)
        ts = time.perf_counter()
        try:
            sec = STAGE_FUNCTIONS[name](run)
            sec.setdefault("status", "ok")
        except ReportError:
            raise
        except Exception as exc:
            sec = {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(limit=8)}
            p.log(f"  {name} FAILED: {sec['error']}")
        sec.setdefault("title", name)
        sec["wall_s"] = time.perf_counter() - ts
        run.sections[name] = sec
        p.log(f"{name}: {sec['status']} in {sec['wall_s']:.1f} s")
    p.stage(len(STAGES), len(STAGES), "report")
    report = {
        "report_version": REPORT_VERSION,
        "title": "spikeosc reproduces Menon et al., Controlling Articulated Robots in Task-Space with Spiking "
                 "Silicon Neurons (BioRob 2014)",
        "config": cfg.to_dict(),
        "command": argv or f"spikeosc reproduce{' --quick' if cfg.name == 'quick' else ''} --out {shell_path(out)}",
        "seeds": list(cfg.seeds),
        "started_utc": started.isoformat(timespec="seconds"),
        "finished_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_s": time.perf_counter() - t0,
        "load_avg_start": load0,
        "load_avg_end": load_avg(),
        "machine": machine,
        "normalization": NORMALIZATION,
        "paper_claims": PAPER_CLAIMS,
        "stages": list(STAGES),
        "sections": run.sections,
    }
    write_json(out / "report.json", report)
    write_html(out)
    return report


def check_report_layout(report, path) -> None:
    """ReportError unless `report` has the layout report.html renders (version, sections, claims)."""
    def bad(why: str):
        return ReportError(f"{path} is not a spikeosc report ({why}); run `spikeosc reproduce` to make one")

    if not isinstance(report, dict):
        raise bad(f"a JSON {type(report).__name__}, expected an object")
    if report.get("report_version") != REPORT_VERSION:
        raise bad(f"report_version {report.get('report_version')!r}, expected {REPORT_VERSION}")
    for key, kind in (("sections", dict), ("paper_claims", dict), ("stages", list), ("title", str)):
        if not isinstance(report.get(key), kind):
            raise bad(f"{key!r} is missing or not a JSON {'object' if kind is dict else kind.__name__}")
    for name, sec in report["sections"].items():
        if not isinstance(sec, dict) or not isinstance(sec.get("status"), str):
            raise bad(f"section {name!r} has no status")


def load_report(out: str | os.PathLike) -> dict:
    path = Path(out) / "report.json"
    def reject(token: str):
        raise ValueError(f"non-standard number {token}")

    try:
        report = json.loads(path.read_text(), parse_constant=reject)
    except FileNotFoundError:
        raise ReportError(f"no report at {path}; run `spikeosc reproduce --out {out}` first") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path} is not valid JSON: {exc}") from None
    except OSError as exc:
        raise ReportError(f"{path} cannot be read: {exc.strerror or exc}") from None
    check_report_layout(report, path)
    return report
