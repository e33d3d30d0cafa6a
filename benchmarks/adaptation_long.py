"""The adaptive pool's long run, read block by block (issue 16's 10 minutes of robot time).

    PYTHONPATH=src python benchmarks/adaptation_long.py DECAY REACHES BLOCK OUT.json \
        [CONTROLLER.npz] ['{"still_speed": 0.05}']

Neurobot, its profile's plant (friction, motor, encoders), the neural controller of
CONTROLLER.npz (default /tmp/adapt/neurobot.npz, `spikeosc build --robot neurobot --seed 0`) and
one adaptive pool (seed 0, AdaptiveConfig defaults, decoder leak DECAY 1/s, the JSON's other
fields; its "disable": plant features switched off, e.g. ["friction"]), learning throughout, REACHES reaches in blocks of BLOCK (goals of seed 7000 + block).
After each block it appends to OUT.json (so a stopped run keeps its blocks):
  decoder_norm      ||D|| (Frobenius, N m / Hz)
  function_rms_nm   RMS of the learned torque over 300 uniform states of the pool's input box
                    (steady-state rates), per joint: what the decoders compute, not their size
  hold_true_mm      mean |hold offset| per axis over the block (the true end effector, the
                    metric of `experiments.metrics.reach_metrics`)
  hold_sensed_mm    the same from the encoder readings (fk of q_meas): what the controller sees
  max_torque        the pool's largest |torque| so far, per joint (N m)

    python benchmarks/adaptation_long.py plot OUT.png A.json [B.json ...]

draws the runs side by side: decoder norm, learned-function RMS and hold offsets per block.

    python benchmarks/adaptation_long.py fixed OUT.json [CONTROLLER.npz]

runs the fixed controllers (the file's network, the analytical law) on blocks 1-9's goals.

    python benchmarks/adaptation_long.py hold OUT.json [CONTROLLER.npz]

the hold's time course: 6 reaches to block 0's goals with the neural controller + a fresh
adaptive pool (defaults), the neural alone and the analytical law; per reach and axis the mean
and the standard deviation of the end-effector error over the hold's last second (the hold
offset is that mean's |.|).
"""

import json
import sys
import time
from dataclasses import replace

import numpy as np

from spikeosc.experiments.metrics import reach_metrics
from spikeosc.experiments.neural import NeuralOptions, load_compiled, make_runtime
from spikeosc.experiments.reach import run_reach
from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile
from spikeosc.runtime.adaptive import AdaptiveConfig, make_adaptive_term


def plot(png: str, files: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    for i, f in enumerate(files):
        doc = json.load(open(f))
        b = doc["blocks"]
        t = [x["t_s"] for x in b]
        cfg = doc["config"]
        label = f"kappa {cfg.get('learning_rate', 5.0):g}/s, decay {cfg['decay']:g}/s" + (f", still_speed {cfg['still_speed']:g}" if cfg.get("still_speed") else "")
        c = f"C{i}"
        axs[0].plot(t, [x["decoder_norm"] for x in b], "o-", color=c, ms=3, label=label)
        axs[1].plot(t, [np.linalg.norm(x["function_rms_nm"]) for x in b], "o-", color=c, ms=3, label=label)
        axs[2].plot(t, [np.mean(x["hold_true_mm"]) for x in b], "o-", color=c, ms=3, label=label + ", true")
        axs[2].plot(t, [np.mean(x["hold_sensed_mm"]) for x in b], "x--", color=c, ms=4, label=label + ", sensed")
    for ax, yl in zip(axs, ("decoder norm ||D|| (N m / Hz)", "learned torque RMS over the input box (N m)",
                            "hold offset, mean over x/y/z and the block (mm)")):
        ax.set_xlabel("robot time, learning on (s)")
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8)
    fig.suptitle("Neurobot, friction plant, neural controller + adaptive pool (seed 0), blocks of reaches", fontsize=11)
    fig.tight_layout()
    fig.savefig(png, dpi=120)


def fixed(out: str, cfile: str) -> None:
    from spikeosc.control.osc import AnalyticalController

    robot = RobotModel.builtin("neurobot")
    prof = robot_profile(robot)
    pcfg = prof.plant
    compiled = load_compiled(cfile)
    res = []
    for kind in ("neural", "analytical"):
        for b in range(1, 10):
            t0 = time.time()
            ctrl = (make_runtime(compiled, NeuralOptions(neurons=prof.neurons, decode=prof.decode), 0,
                                 control_period=pcfg.control_period) if kind == "neural" else AnalyticalController(robot))
            r = run_reach(robot, ctrl, kind, 7000 + b, reach=prof.reach_config(10), plant=pcfg, profile=prof)
            res.append({"controller": kind, "block": b,
                        "hold_true_mm": (1e3 * np.asarray(r.metrics["hold_offset_m"])).tolist(),
                        "per_reach_hold_axis_mm": (1e3 * np.asarray(r.metrics["per_reach_hold_offset_m"])).tolist(),
                        "wall": time.time() - t0})
            with open(out, "w") as fh:
                json.dump({"goals": "seed 7000 + block, 10 reaches each, blocks 1-9 of the long run", "runs": res}, fh)


def hold(out: str, cfile: str) -> None:
    from spikeosc.control.osc import AnalyticalController

    robot = RobotModel.builtin("neurobot")
    prof = robot_profile(robot)
    pcfg = prof.plant
    compiled = load_compiled(cfile)
    res = {}
    for kind in ("neural+adapt", "neural", "analytical"):
        host = [make_adaptive_term(robot, prof, AdaptiveConfig(seed=0), compiled=compiled,
                                   control_period=pcfg.control_period)] if kind == "neural+adapt" else []
        ctrl = AnalyticalController(robot) if kind == "analytical" else make_runtime(
            compiled, NeuralOptions(neurons=prof.neurons, decode=prof.decode), 0, control_period=pcfg.control_period)
        r = run_reach(robot, ctrl, kind, 7000, reach=prof.reach_config(6), plant=pcfg, profile=prof, host=host)
        t, err = r.log["t"], (r.log["x"][:, 0] - r.log["x_des"][:, 0]) * 1e3
        seg, hold_t = r.traj.segment_time, r.traj.hold_time
        rows = []
        for k in range(len(r.traj.goals)):
            w = (t >= (k + 1) * seg - min(1.0, hold_t)) & (t < (k + 1) * seg)
            rows.append({"mean_mm": err[w].mean(0).tolist(), "std_mm": err[w].std(0).tolist()})
        res[kind] = rows
        print(kind, "std over the last 1 s (mm):", [np.round(x["std_mm"], 2).tolist() for x in rows], flush=True)
    with open(out, "w") as fh:
        json.dump({"goals": "seed 7000, 6 reaches", "runs": res}, fh, indent=1)


def main(argv: list[str]) -> None:
    if argv[0] == "plot":
        return plot(argv[1], argv[2:])
    if argv[0] == "hold":
        return hold(argv[1], argv[2] if len(argv) > 2 else "/tmp/adapt/neurobot.npz")
    if argv[0] == "fixed":
        return fixed(argv[1], argv[2] if len(argv) > 2 else "/tmp/adapt/neurobot.npz")
    decay, reaches, block, out = float(argv[0]), int(argv[1]), int(argv[2]), argv[3]
    cfile = argv[4] if len(argv) > 4 else "/tmp/adapt/neurobot.npz"
    extra = json.loads(argv[5]) if len(argv) > 5 else {}
    robot = RobotModel.builtin("neurobot")
    prof = robot_profile(robot)
    pcfg = prof.plant
    for feature in extra.pop("disable", []):
        pcfg = replace(pcfg, **{f"{feature}_on": False})
    compiled = load_compiled(cfile)
    cfg = replace(AdaptiveConfig(seed=0, decay=decay), **extra)
    term = make_adaptive_term(robot, prof, cfg, compiled=compiled, control_period=pcfg.control_period)
    pool, model = term.pool, term.model
    d = pool.encoders.shape[1]
    S = np.random.default_rng(5).uniform(-1, 1, size=(300, d))
    R = model.rates(model.drive(S @ pool.encoders.T, d), pool.params)
    res, t0 = [], time.time()
    for b in range(reaches // block):
        ctrl = make_runtime(compiled, NeuralOptions(neurons=prof.neurons, decode=prof.decode), 0,
                            control_period=pcfg.control_period)
        r = run_reach(robot, ctrl, "neural+adapt", 7000 + b, reach=prof.reach_config(block), plant=pcfg,
                      profile=prof, host=[term])
        log = r.log
        xs = robot.fk(log["q_meas"].reshape(-1, robot.n)).reshape(len(log["t"]), -1, 3)
        sensed = reach_metrics({**log, "x": xs}, r.traj)
        D = term.decoders[0]
        res.append({"block": b, "reaches": (b + 1) * block, "t_s": term.trained_s,
                    "decoder_norm": float(np.linalg.norm(D)),
                    "function_rms_nm": np.sqrt(((R @ D) ** 2).mean(0)).tolist(),
                    "hold_true_mm": (1e3 * np.asarray(r.metrics["hold_offset_m"])).tolist(),
                    "hold_sensed_mm": (1e3 * np.asarray(sensed["hold_offset_m"])).tolist(),
                    "per_reach_hold_mm": (1e3 * np.linalg.norm(r.metrics["per_reach_hold_offset_m"], axis=1)).tolist(),
                    "max_torque": term.stats()["max_abs_torque_nm"], "wall": time.time() - t0,
                    "diverged": bool(r.metrics.get("diverged"))})
        print(json.dumps(res[-1]), flush=True)
        with open(out, "w") as fh:
            json.dump({"config": cfg.to_dict(), "controller_file": cfile, "plant": pcfg.to_dict(), "blocks": res}, fh)
        if res[-1]["diverged"]:
            break


if __name__ == "__main__":
    main(sys.argv[1:])
