"""Stage 7, beyond the paper: the adaptive spiking pool (issue 16) on Neurobot with friction and
with an unmodeled payload and heavier links, learning curves with and without adaptation.

The study itself is `spikeosc.experiments.adaptation` (`spikeosc adapt-bench` runs the issue's
full plan); this stage runs the configuration's plan (`ReproduceConfig.adaptation`) on the
controller stage's network when it is the paper's (QIF, seed 0), else on one built here.
"""

from __future__ import annotations

from spikeosc.experiments.report.common import Run


def beyond(run: Run) -> dict:
    from spikeosc.experiments.adaptation import report_section

    plan = run.cfg.adaptation
    if plan == "none":
        return {"title": "Beyond the paper: adaptive spiking control", "status": "ok",
                "text": "Not part of this configuration; `spikeosc adapt-bench` runs the study.",
                "command": "spikeosc adapt-bench --out out/adaptation"}
    out = run.out / "adaptation"
    paper_net = run.cfg.neural.neuron == "qif" and run.cfg.main_seed == 0
    given = run.controller_path if paper_net and run.controller_path.is_file() else None
    return report_section(out, quick=plan, root=run.out, controller_file=given, workers=run.workers)
