"""Adaptation benchmark (issue 16): learning curves of the adaptive spiking pool.

    python benchmarks/adaptation.py --controller-file neurobot.npz --seeds 0,1,2 \
        --reaches 20 --train-reaches 10 --out out/adaptation --workers 2

Runs, per seed, the analytical and the neural controller and the neural controller with the
adaptive pool (trained first for --train-reaches reaches to other goals), on the plant with
friction and on the plant with the unmodelled payload and link masses
(`spikeosc.experiments.adaptation` lists the steps). Writes adaptation.json (every run's
per-reach RMSE and hold offset, the summary with bootstrapped CIs, the targets) and
adaptation.png/svg (the learning curves). Builds the controller (seed 0) if no file is given.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rich.progress import Progress

from spikeosc.experiments.adaptation import (CONTROLLERS, AdaptationPlan, learning_curve_figure,
                                             run_adaptation)
from spikeosc.experiments.io import to_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="neurobot")
    ap.add_argument("--controller-file", type=Path, default=None)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--reaches", type=int, default=20)
    ap.add_argument("--train-reaches", type=int, default=10)
    ap.add_argument("--payload", type=float, default=0.3)
    ap.add_argument("--mass-scale", type=float, default=1.2)
    ap.add_argument("--conditions", default="friction,error")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--rate", type=float, default=None, help="learning rate kappa (1/s)")
    ap.add_argument("--neurons", type=int, default=None, help="adaptive pool neurons")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("out/adaptation"))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    cfile = a.controller_file
    if cfile is None:
        from spikeosc.experiments.neural import NeuralOptions, compile_for
        from spikeosc.robots.model import RobotModel

        cfile = a.out / f"controller_{a.robot}.npz"
        if not cfile.is_file():
            compile_for(RobotModel.builtin(a.robot), NeuralOptions(), 0).save(cfile)
    adapt = {k: v for k, v in (("learning_rate", a.rate), ("neurons", a.neurons)) if v is not None}
    plan = AdaptationPlan(robot=a.robot, seeds=tuple(int(s) for s in a.seeds.split(",")),
                          test_reaches=a.reaches, train_reaches=a.train_reaches, payload_kg=a.payload,
                          mass_scale=a.mass_scale, conditions=tuple(a.conditions.split(",")),
                          controllers=tuple(a.controllers.split(",")), controller_file=str(cfile),
                          adapt=adapt)
    t0 = time.perf_counter()
    with Progress() as prog:
        n = len(plan.conditions) * len(plan.controllers) * len(plan.seeds)
        task = prog.add_task("adaptation cases", total=n)
        doc = run_adaptation(plan, workers=a.workers,
                             on_done=lambda key, k, total: prog.update(task, completed=k, description=key))
    doc["wall_s"] = time.perf_counter() - t0
    (a.out / "adaptation.json").write_text(to_json(doc))
    learning_curve_figure(doc, a.out)
    for key, e in doc["summary"].items():
        print(f"{key:24s} RMSE x/y/z mm {[round(v * 1e3, 2) for v in e['rmse_axis_m']]} "
              f"hold x/y/z mm {[round(v * 1e3, 2) for v in e['hold_offset_axis_m']]} "
              f"per-reach hold median {e['hold_m']['median'] * 1e3:.2f} mm "
              f"[{e['hold_m']['ci'][0] * 1e3:.2f}, {e['hold_m']['ci'][1] * 1e3:.2f}]")
    print(json.dumps(doc["targets"], indent=1))
    if doc["failures"]:
        print("failures:", doc["failures"])
    print(f"wrote {a.out}/adaptation.json, adaptation.png ({doc['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
