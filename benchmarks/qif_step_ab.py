"""The exact QIF network step, two source trees side by side in ONE process (issue 13's QIF row).

    python benchmarks/qif_step_ab.py --old REV [--chunks 25] [--loops 7] [--B 100]
        [--controller FILE]

The tree at git revision REV is exported to a temporary folder and imported as the package
`spikeosc_old` (every `spikeosc` name in it renamed), beside this checkout's `spikeosc`; both
run the same compiled controller (the paper's Neurobot network, 5 x 256 QIF, seed 0).

Steps:
  1. Build (or load --controller) the Neurobot QIF controller and load it into both trees.
  2. Network alone: a NeuralController per tree (B robots, dt 0.5 ms, 1 ms control period,
     probabilistic decode, one thread), each robot's (q, f) held at a random value as in
     `spikeosc bench --only network`; chunks of 10 control periods, the trees taking turns
     (each first in every other round, so neither always runs second), timed by thread
     CPU time. Median us per robot-step (one robot, one 1 ms period) of
     `--chunks` chunks per tree, and the two trees' torques compared bit for bit at the end.
  3. Closed loop on the engine's compiled backend (MuJoCo plant, TaskPD, the network; B robots
     on one thread, 0.05 s per run), the trees taking turns as in 2, thread CPU time; median of --loops
     runs per tree, and the runs' logged torques compared bit for bit.
  4. Print the medians, the new / old ratios and the load averages seen.
Numbers, not pass/fail.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def export_old(rev: str, into: Path) -> Path:
    """The tree at rev as package spikeosc_old under into/src."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src"], check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    src = into / "src"
    (src / "spikeosc").rename(src / "spikeosc_old")
    word = re.compile(r"\bspikeosc\b")
    for p in (src / "spikeosc_old").rglob("*.py"):
        text = word.sub("spikeosc_old", p.read_text())
        # the compiled file's format name is data, not a module name
        text = text.replace('"spikeosc_old-compiled-controller"', '"spikeosc-compiled-controller"')
        p.write_text(text)
    return src


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="git revision of the old tree")
    ap.add_argument("--chunks", type=int, default=25)
    ap.add_argument("--loops", type=int, default=7)
    ap.add_argument("--B", type=int, default=100)
    ap.add_argument("--controller", default=None, help="a compiled Neurobot QIF file (else built)")
    a = ap.parse_args()
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", a.old], check=True,
                         capture_output=True, text=True).stdout.strip()
    # one folder per revision, kept: Numba's disk cache is keyed by source path, so a fresh
    # folder would recompile the old tree's kernels every run (~2 minutes)
    tmp = Path(tempfile.gettempdir()) / f"qif_ab_{sha[:12]}"
    if not (tmp / "src" / "spikeosc_old").is_dir():
        tmp.mkdir(exist_ok=True)
        export_old(sha, tmp)
    sys.path.insert(0, str(tmp / "src"))
    sys.path.insert(0, str(ROOT / "src"))
    trees = {name: importlib.import_module(name) for name in ("spikeosc_old", "spikeosc")}
    loads = [os.getloadavg()[0]]

    # 1.
    path = a.controller
    if path is None:
        from spikeosc.nef.compile import build_neurobot
        path = str(tmp / "neurobot_qif.npz")
        build_neurobot(neurons=256, neuron="qif", seed=0).save(path)
    comp = {n: importlib.import_module(f"{n}.nef.compiled").CompiledController.load(path)
            for n in trees}

    # 2.
    B, per_chunk = a.B, 10
    rng = np.random.default_rng(1)
    q, f = rng.uniform(-0.4, 0.4, (B, 3)), rng.uniform(-4, 4, (B, 3))
    ctrl = {}
    for n in trees:
        NC = importlib.import_module(f"{n}.runtime").NeuralController
        ctrl[n] = NC(comp[n], batch=B, dt=5e-4, control_period=1e-3, decode="probabilistic", seed=0)
        for _ in range(20):  # compile (or load the cache), leave the start transient
            ctrl[n](q, f)
    net = {n: [] for n in trees}
    names = list(trees)
    for c in range(a.chunks):
        for n in names[:: 1 if c % 2 == 0 else -1]:  # each tree first in every other round
            t0 = time.thread_time()
            for _ in range(per_chunk):
                ctrl[n](q, f)
            net[n].append((time.thread_time() - t0) / (per_chunk * B) * 1e6)
    loads.append(os.getloadavg()[0])
    tau = {n: ctrl[n](q, f) for n in trees}
    same_net = np.array_equal(tau["spikeosc_old"], tau["spikeosc"])

    # 3.
    loop = {n: [] for n in trees}
    logs = {}
    runs = {}
    for n in trees:
        engine = importlib.import_module(f"{n}.engine")
        osc = importlib.import_module(f"{n}.control.osc")
        robot = importlib.import_module(f"{n}.robots.model").RobotModel.builtin("neurobot")
        Plant = importlib.import_module(f"{n}.sim.plant").Plant
        NC = importlib.import_module(f"{n}.runtime").NeuralController
        x0 = robot.fk(np.zeros(robot.n))
        goal = x0 + np.array([0.04, -0.03, 0.05])
        c = NC(comp[n], batch=B, dt=5e-4, seed=0)
        plant = Plant(robot, batch=B)

        def once(duration, engine=engine, osc=osc, robot=robot, plant=plant, c=c, x0=x0, goal=goal):
            target = lambda t: x0 + (goal - x0) * np.minimum(t, 0.5)[:, None] / 0.5  # noqa: E731
            ep = engine.Episode(plant, c, osc.TaskPD(osc.Gains()), duration, np.zeros(robot.n),
                                target=target)
            return engine.run(ep, backend="compiled", progress_every=10**9, parallel=False)

        once(0.02)
        runs[n] = once
    for c in range(a.loops):
        for n in names[:: 1 if c % 2 == 0 else -1]:
            t0 = time.thread_time()
            logs[n] = runs[n](0.05)
            loop[n].append((time.thread_time() - t0) / (50 * B) * 1e6)
    loads.append(os.getloadavg()[0])
    same_loop = np.array_equal(logs["spikeosc_old"]["tau"], logs["spikeosc"]["tau"])

    # 4.
    med = lambda xs: float(np.median(xs))  # noqa: E731
    print(f"B = {B}, one thread, thread CPU time; load average (1 min) seen: "
          + " ".join(f"{x:.2f}" for x in loads))
    for what, d, k in (("network alone", net, a.chunks), ("closed loop", loop, a.loops)):
        o, m = med(d["spikeosc_old"]), med(d["spikeosc"])
        print(f"{what}: old {o:.2f}  new {m:.2f} us per robot-step (medians of {k}); new / old "
              f"{m / o:.3f}")
    print(f"same torques: network {same_net}, closed loop {same_loop}")


if __name__ == "__main__":
    main()
