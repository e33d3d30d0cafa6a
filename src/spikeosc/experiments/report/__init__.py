"""`spikeosc reproduce`: the paper's results, ours beside them, in DIR/report.json and DIR/index.html.

Stages, in order (each writes its own files under DIR and one section of report.json):
  1. factorization  Table I, derived from the robot model, compared term by term with the table
                    as printed (pool 4's misprint, cos(q1) for cos(q2) in Gamma_2, flagged);
  2. controller     the largest network of the sweep compiled once (saved where the sweep looks
                    for it, so the sweep reuses it), per-pool decode errors, and Fig. 3;
  3. sweep          Fig. 4A-C: analytical vs neural at each neuron count on the same goals;
  4. reach          a neural reaching run with the Fig. 1B spike raster;
  5. draw           drawing a circle on a randomly shaken surface (trace image, video if GL works);
  6. speed          the quick speed benchmark, and the real-time factors of the runs above.

Modules: config (ReproduceConfig, the paper's quoted claims), common (the state the stages share,
page-table helpers, machine info), one module per stage (factorization, controller, sweep, reach,
draw, speed), run (`reproduce`: the stages in order, report.json; `load_report`), html (the page).

Every number the page shows is in report.json: the page is rendered from the JSON (html),
never from live objects. A stage that fails (or whose module is missing) records its error and
the page says so; the other stages still run. Paper numbers live in config.PAPER_CLAIMS, each with
the words quoted from the paper and the section or figure it is from.

Percentages of tracking error use the normalization of spikeosc.experiments.metrics: an axis's
RMSE divided by the span (max - min) of the desired end-effector path along that axis, x 100.
"""

from spikeosc.experiments.report.common import machine_info
from spikeosc.experiments.report.config import (PAPER_CLAIMS, REPORT_VERSION, Progress, ReportError,
                                                ReproduceConfig)
from spikeosc.experiments.report.run import STAGES, check_report_layout, load_report, reproduce

__all__ = ["PAPER_CLAIMS", "REPORT_VERSION", "ReproduceConfig", "Progress", "ReportError", "reproduce",
           "load_report", "check_report_layout", "machine_info", "STAGES"]
