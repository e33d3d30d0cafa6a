"""Timing and tracking of `spikeosc drive` on the FR3 through franky-sim (libfranka's protocol on
loopback), and the compute per cycle of the FR3's spiking network by size.

    PYTHONPATH=src python benchmarks/drive_timing.py [--reaches 3] [--seed 0] [--out DIR]
        [--networks lif:64,lif:128,lif:256,qif:64,qif:128,qif:256] [--drive-networks lif:64]
        [--skip-drive] [--skip-compute]

1. Network compute (`--networks`): each FR3 network (gravity off, 79 pools in 4 layers, built
   around franky-sim's start posture, cached in DIR/nets) stepped at batch 1 for 3000 control
   periods with a slowly turning force input: NeuralController.__call__ p50/p99/max, and the
   numba part alone (`kernels.run_period`, one jitted call per period); the difference is the
   Python around it (__call__'s checks and output copy).
2. Drive runs on franka-sim: analytical and, for each of `--drive-networks`, neural, each with
   the paper's law and with `--velocity-ff`: cycle period and compute p50/p99/max, the network's
   own share (`controller_ms`), deadline misses, rate-limited cycles, RMSE and the worst
   per-reach axis RMSE.

Numbers, not pass/fail: they depend on the machine's load (franky-sim's server loop is paced by
sleep() and shares the cores with the client); the load average is printed with each table.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from spikeosc.experiments.drive import DEFAULT_NEURON, DEFAULT_NEURONS, DEFAULT_TUNING, DriveOptions, run_session


def load() -> str:
    a = os.getloadavg()
    return f"load average {a[0]:.2f} / {a[1]:.2f} / {a[2]:.2f} (1/5/15 min) on {os.cpu_count()} cores"


def franky_sim_start() -> np.ndarray:
    from spikeosc.links.franka import FrankaLink, franky_sim_server

    with franky_sim_server() as srv:
        return FrankaLink(srv.host).initial_state().q.copy()


def network(spec: str, q_start: np.ndarray, nets: Path, seed: int):
    """(compiled, build_s, path) for 'neuron:neurons[:tuning]', in experiments.neural.controller_for's
    cache in nets (keyed by every build setting and the model)."""
    from spikeosc.experiments.neural import NeuralOptions, controller_for
    from spikeosc.robots.model import RobotModel
    from spikeosc.robots.profile import robot_profile

    parts = spec.split(":")
    neuron, neurons = parts[0], int(parts[1])
    tuning = parts[2] if len(parts) > 2 else DEFAULT_TUNING
    robot = RobotModel.builtin("fr3")
    prof = robot_profile(robot, home=q_start)
    src = controller_for(robot, NeuralOptions(neurons=neurons, neuron=neuron, tuning=tuning), seed,
                         cache_dir=nets, profile=prof, gravity=False)
    return src.compiled, (src.build_s if src.built else src.compiled.build_time_s), src.path


def time_network(compiled, q_start: np.ndarray, calls: int = 3000) -> dict:
    from spikeosc.experiments.neural import NeuralOptions, make_runtime
    from spikeosc.runtime import kernels

    ctrl = make_runtime(compiled, NeuralOptions(decode="quantized"), 0)
    q = np.asarray(q_start, float)[None].copy()
    ctrl.prime(q, np.zeros((1, 3)))
    t = np.arange(calls) * 1e-3
    F = 15.0 * np.stack([np.cos(t), np.sin(t), np.cos(0.5 * t)], axis=1)[:, None, :]
    for k in range(300):
        ctrl(q, F[k])
    # __call__ and the numba part alone (`kernels.run_period`, one jitted call per period:
    # inputs in, the period's neuron steps, decoding, transport, filters, the layers' signal
    # relay) alternate, period by period, so both see the same network state and time; their
    # difference is the Python around the kernel (__call__'s checks and output copy)
    call = np.empty(calls)
    kern = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        ctrl(q, F[k])
        t1 = time.perf_counter()
        kernels.run_period(ctrl._net, q, F[k])
        t2 = time.perf_counter()
        call[k], kern[k] = t1 - t0, t2 - t1
    def st(a):
        a = a * 1e3
        return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}

    # a network that slows down as it runs (QIF: silent neurons' synaptic conductances decay into
    # subnormal floats after ~3 s, which the FPU handles ~100x slower) shows in first vs last
    early, late = np.median(call[:1000]) * 1e3, np.median(call[-1000:]) * 1e3
    return {"call": st(call), "kernel": st(kern), "pools": ctrl.n_pools, "neurons": ctrl.n_neurons,
            "layers": ctrl.n_layers, "early_late": (early, late)}


def compute_table(specs: list[str], q_start: np.ndarray, nets: Path, seed: int) -> None:
    rows = []
    for spec in specs:
        c, build_s, _ = network(spec, q_start, nets, seed)
        r = time_network(c, q_start)
        rows.append((spec, build_s, r))
        print(f"timed {spec}", flush=True)
    print(f"\nFR3 network compute per 1 ms control period, batch 1 (gravity off; quantized decode); {load()}")
    print("| network | pools / layers / neurons | build s | __call__ p50/p99/max ms | numba run_period p50/p99 ms "
          "| Python around it, p50 ms | __call__ p50, network time 0.8-2.8 s / 4.8-6.8 s | p99 <= 0.3 ms |")
    print("|---|---|---|---|---|---|---|---|")
    for spec, build_s, r in rows:
        c, k = r["call"], r["kernel"]
        print(f"| {spec} | {r['pools']} / {r['layers']} / {r['neurons']} | {build_s:.0f} | {c['p50']:.3f}/{c['p99']:.3f}/"
              f"{c['max']:.2f} | {k['p50']:.3f}/{k['p99']:.3f} | {c['p50'] - k['p50']:.3f} | "
              f"{r['early_late'][0]:.3f} / {r['early_late'][1]:.3f} | "
              f"{'yes' if c['p99'] <= 0.3 else 'no'} |")


def drive_table(reaches: int, seed: int, base: Path, nets: Path, drive_specs: list[str], q_start) -> None:
    runs = [("analytical", None, False), ("analytical", None, True)]
    for spec in drive_specs:
        _, _, path = network(spec, q_start, nets, seed)
        runs += [(f"neural {spec}", path, False), (f"neural {spec}", path, True)]
    rows = []
    for name, path, ff in runs:
        label = f"{name}{' +vff' if ff else ''}"
        out = base / label.replace(" ", "_").replace(":", "").replace("+", "")
        out.mkdir(parents=True, exist_ok=True)
        opts = DriveOptions(link="franka-sim", controller="neural" if path else "analytical", controller_file=path,
                            reaches=reaches, seed=seed, velocity_ff=ff)
        m = run_session(opts, out)["metrics"]
        rows.append((label, m, os.getloadavg()[0]))
        print(f"done {label}: stopped_by={m['stopped_by']}", flush=True)
    print(f"\nFR3 via franky-sim, {reaches} reaches (3 s + 3 s), seed {seed}; {load()}; "
          f"deadline = cycle period > {rows[0][1]['deadline_ms']:g} ms")
    hdr = ("controller", "load (1 min)", "period p50/p99/max ms", "compute p50/p99/max ms", "network p50/p99 ms",
           "misses", "rate-lim", "RMSE x/y/z mm", "worst reach-axis mm", "stopped_by")
    print("| " + " | ".join(hdr) + " |")
    print("|" + "---|" * len(hdr))
    for name, m, ld in rows:
        p, c, nc = m["cycle_period_ms"], m["compute_ms"], m["controller_ms"]
        n = max(m["cycles"] - 1, 1)
        worst = max((max(r) for r in m["per_reach_rmse_m"] if r), default=float("nan"))
        rmse = "/".join(f"{v * 1e3:.1f}" for v in m["rmse_m"]) if m["rmse_m"] else "-"
        net = f"{nc['p50']:.3f}/{nc['p99']:.3f}" if name.startswith("neural") else "-"
        print(f"| {name} | {ld:.1f} | {p['p50']:.2f}/{p['p99']:.2f}/{p['max']:.1f} | {c['p50']:.3f}/{c['p99']:.3f}/"
              f"{c['max']:.2f} | {net} | {m['deadline_misses']} ({100 * m['deadline_misses'] / n:.2f} %) | "
              f"{m['rate_limited_cycles']} | {rmse} | {worst * 1e3:.1f} | {m['stopped_by']} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reaches", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--networks", default="lif:64,lif:128,lif:256,qif:64,qif:128,qif:256")
    ap.add_argument("--drive-networks", default=f"{DEFAULT_NEURON}:{DEFAULT_NEURONS}")
    ap.add_argument("--skip-drive", action="store_true")
    ap.add_argument("--skip-compute", action="store_true")
    args = ap.parse_args()
    base = args.out or Path(tempfile.mkdtemp(prefix="drive-timing-"))
    nets = base / "nets"
    nets.mkdir(parents=True, exist_ok=True)
    q_start = franky_sim_start()
    print(f"franky-sim start posture {np.round(q_start, 4).tolist()}; networks cached in {nets}", flush=True)
    if not args.skip_compute:
        compute_table([s for s in args.networks.split(",") if s], q_start, nets, args.seed)
    if not args.skip_drive:
        drive_table(args.reaches, args.seed, base, nets, [s for s in args.drive_networks.split(",") if s], q_start)


if __name__ == "__main__":
    main()
