"""What a `spikeosc reproduce` run does (ReproduceConfig), and the paper's numbers it compares with.

PAPER_CLAIMS: each paper number with the words quoted from the paper and the section or figure it
is from; TABLE1_PRINTED: Table I exactly as printed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from spikeosc.experiments.neural import NeuralOptions

REPORT_VERSION = 1
NORMALIZATION = ("RMSE along each axis divided by the span (max - min) of the desired end-effector path "
                 "along that axis over the whole run, in % (spikeosc.experiments.metrics). The paper "
                 "reports percentages without defining them (IV.B); we read them the same way.")

# The paper's numbers, quoted. `value` is what the page compares against; `quote` is from the
# reference text (verbatim, or the `verbatim` fragments joined with their places); `cite` is
# where in the paper it is. tests/test_report.py checks the fragments against the paper's text.
PAPER_CLAIMS: dict[str, dict] = {
    "rmse_neural_256": {
        "display": "5.6 / 8.5 / 5.2 % (x / y / z)", "value": [5.6, 8.5, 5.2], "unit": "% (x, y, z)", "cite": "Sec. IV.B; Fig. 4B",
        "quote": "With 256 neurons per pool, the Neurogrid controller tracked end-effector trajectories "
                 "with 5.6, 8.5, and 5.2% position error (x, y, z)"},
    "rmse_analytical": {
        "display": "5.0 / 3.4 / 4.8 % (x / y / z)", "value": [5.0, 3.4, 4.8], "unit": "% (x, y, z)", "cite": "Sec. IV.B; Fig. 4B",
        "quote": "which were similar to the analytical controller's 5.0, 3.4, and 4.8% errors"},
    "neuron_counts": {
        "display": "64, 128, 256 neurons per pool", "value": [64, 128, 256], "unit": "neurons per pool", "cite": "Sec. IV.B",
        "quote": "we exponentially increased the number of neurons in each neuron pool (64, 128, and 256 "
                 "neurons per pool)"},
    "torque_error_trend": {
        "display": "decreases with neuron count", "value": "decreases with neuron count", "unit": "", "cite": "Fig. 4C",
        "quote": "Neurogrid's torque error, computed using the analytical controller's torques as a "
                 "reference, also decreased with neuron count."},
    "tracking_cm": {
        "display": "< 2 cm RMS", "value": 2.0, "unit": "cm RMS (upper bound)", "cite": "Abstract",
        "quote": "performed reaches to arbitrary locations in space with less than 2 cm root-mean-square "
                 "trajectory tracking error (of an analytical controller)",
        # the reference text lost the hyphen of "mean-square" at a line break
        "verbatim": ["performed reaches to arbitrary locations in space with less than 2 cm root-mean",
                     "trajectory tracking error (of an analytical controller)"]},
    "total_neurons": {
        "display": "1280 neurons (5 pools × 256)", "value": 1280, "unit": "neurons (5 pools x 256)", "cite": "Abstract; Fig. 1B; Fig. 4B",
        "quote": "enabled reliable trajectory tracking with only 1280 neurons (Abstract); Five 256 "
                 "spiking-neuron pools (Fig. 1B); With 256 neurons/pool (1280 neurons total) (Fig. 4B)",
        "verbatim": ["enabled reliable trajectory tracking with only 1280 neurons", "Five 256 spiking-neuron pools",
                     "With 256 neurons/pool (1280 neurons total)"]},
    "sampling_time": {
        "display": "~2-3 min", "value": [2.0, 3.0], "unit": "min", "cite": "Abstract",
        "quote": "Doing so made acquiring spiking responses for regression tractable in time (~2-3 min)"},
    "mesh": {
        "display": "10 × 10 × 10 mesh", "value": [10, 10, 10], "unit": "mesh points per input", "cite": "Sec. III.B; Fig. 3",
        "quote": "at points on a 10 × 10 × 10 mesh (Fig. 3)"},
    "ranges": {
        "display": "±30°, ±5.5 N", "value": [30.0, 5.5], "unit": "deg, N (half ranges)", "cite": "Sec. III.B",
        "quote": "We restricted joint angles to ±30° and the commanded forces to ±5.5 N"},
    "pools": {
        "display": "5 pools × 3 inputs", "value": [5, 3], "unit": "pools, inputs per pool", "cite": "Sec. III.A; Table I",
        "quote": "The resulting network contains five pools that each represent three variables"},
    "table1_misprint": {
        "display": "cos(q1)*(-0.35*f2 - 1.612) (printed)", "value": "cos(q1)*(-0.35*f2 - 1.612)", "unit": "", "cite": "Table I (pool 4, Gamma_2) vs Appendix",
        "quote": "Table I, pool 4, Gamma_2: cos(q_1)(-0.35 f_2* - 1.612); the Appendix's J_x,2 (z row "
                 "-0.35 cos(q_2)) and gravity term (1.612 cos(q_2)) give cos(q_2)",
        "verbatim": []},  # a reading of the table, not a quote
    "reach_task": {
        "display": "3 s reach, 3 s hold", "value": [3.0, 3.0], "unit": "s reach, s hold", "cite": "Sec. IV; Sec. IV.A",
        "quote": "A single reach lasted three seconds (IV); We required each reach to be followed by a "
                 "three-second hold at the goal position (IV.A)",
        "verbatim": ["A single reach lasted three seconds",
                     "We required each reach to be followed by a three-second hold at the goal position"]},
    "perturbation_cm": {
        "display": "~5 cm", "value": 5.0, "unit": "cm (approximate)", "cite": "Sec. IV.A",
        "quote": "Remaining stable while the user applied large (∼5 cm) perturbations to the drawing surface"},
    "control_rate_hz": {
        "display": "> 500 Hz", "value": 500.0, "unit": "Hz (lower bound)", "cite": "Appendix (Neurobot)",
        "quote": "The nodes receive torque commands and return joint angles over Ethercat at a control "
                 "rate of > 500Hz"},
    "robots_per_chip": {
        "display": "800 robots per chip, 3.75 mW per robot", "value": [800, 3.75], "unit": "robots, mW per robot", "cite": "Sec. V",
        "quote": "Neurogrid can potentially control eight hundred Neurobots simultaneously in "
                 "real-time—achieving 3.75 mW/robot"},
}

# Table I exactly as printed (pool numbers are the paper's), misprint included.
TABLE1_PRINTED = [
    (("q0", "q2", "f0"), {"tau0": "-0.35*sin(q0)*cos(q2)*f0", "tau2": "-0.35*cos(q0)*sin(q2)*f0"}),
    (("q0", "q1", "f0"), {"tau0": "0.225*sin(q0)*sin(q1)*f0", "tau1": "-0.225*cos(q0)*cos(q1)*f0"}),
    (("q0", "q1", "f1"), {"tau0": "-0.225*cos(q0)*sin(q1)*f1", "tau1": "-0.225*sin(q0)*cos(q1)*f1"}),
    (("q0", "q2", "f1"), {"tau0": "0.35*cos(q0)*cos(q2)*f1", "tau2": "-0.35*sin(q0)*sin(q2)*f1"}),
    (("q1", "q2", "f2"), {"tau1": "sin(q1)*(0.225*f2 - 1.026)", "tau2": "cos(q1)*(-0.35*f2 - 1.612)"}),
]
MATCH_TOL = 0.01  # a printed entry matches ours when they differ by < 1 % of our function's range


@dataclass(frozen=True)
class ReproduceConfig:
    """What one `spikeosc reproduce` run does; quick(), full() and tiny() (tests only)."""

    name: str = "full"
    neurons: tuple[int, ...] = (64, 128, 256)
    seeds: tuple[int, ...] = (0, 1)
    reaches: int = 20
    raster_reaches: int = 4
    draw_duration: float = 12.0
    draw_shape: str = "circle"
    draw_perturb: str = "random:0.05"
    video: bool = True
    bench_sections: tuple[str, ...] = ("network", "loop", "build", "scaling")
    bench_quick: bool = False
    neural: NeuralOptions = field(default_factory=NeuralOptions)
    # the "beyond the paper" stage's adaptation study (experiments.adaptation): "report" (1 seed,
    # friction and model error, minutes), "quick" (1 seed, friction, 3 reaches) or "none"; the
    # issue's full study (3 seeds x 20 reaches, hours here) is `spikeosc adapt-bench`
    adaptation: str = "report"

    @classmethod
    def full(cls) -> "ReproduceConfig":
        return cls()

    @classmethod
    def quick(cls) -> "ReproduceConfig":
        return cls(name="quick", seeds=(0,), reaches=3, raster_reaches=2, draw_duration=7.0, video=True,
                   bench_sections=("network", "scaling"), bench_quick=True, adaptation="quick")

    @classmethod
    def tiny(cls) -> "ReproduceConfig":
        """Seconds, not minutes: small LIF pools with closed-form tuning; for the report's tests."""
        return cls(name="tiny", neurons=(16, 32), seeds=(0,), reaches=1, raster_reaches=1, draw_duration=2.0,
                   video=False, bench_sections=(), bench_quick=True, adaptation="none",
                   neural=NeuralOptions(neuron="lif", encoders="random", tuning="analytic", decode="quantized"))

    @property
    def main_neurons(self) -> int:
        return max(self.neurons)

    @property
    def main_seed(self) -> int:
        return self.seeds[0]

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("name", "neurons", "seeds", "reaches", "raster_reaches",
                                           "draw_duration", "draw_shape", "draw_perturb", "video",
                                           "bench_sections", "bench_quick")}
        d["neural"] = self.neural.to_dict()
        return d


class ReportError(ValueError):
    """An output directory that cannot hold this run (e.g. a sweep made with another plan)."""


class Progress:
    """What the stages report to; the CLI supplies a Rich one. Default: silent."""

    def stage(self, index: int, total: int, name: str) -> None: ...

    def step(self, label: str, done: int, total: int) -> None: ...

    def log(self, text: str) -> None: ...
