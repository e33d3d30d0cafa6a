"""Speed experiments (issue 7, issue 13's speed targets): the spiking runtime against Nengo and
Brian2, the closed loop, the build, many robots at once, and scaling. Numbers, not pass/fail;
`spikeosc bench` (commands/bench.py) parses its options, calls `run_sections` and prints.

Every timing is a median over repeats; peers are interleaved with our runs in the same process
(Nengo) or between two blocks of ours (Brian2, in its own venv, see benchmarks/brian2_venv.sh),
and each ratio is taken against our median from the same run. The load average is recorded
with each section because the 2-core machine is shared.

Sections (each a function returning a JSON-ready dict with its rows and the load average):
  1. `bench_network`  the 5 x 256 network alone (no physics) vs nengo.Simulator and Brian2;
  2. `bench_loop`     the closed loop (MuJoCo + plant + full signal path), 1 and B robots;
  3. `bench_build`    compile_controller for Neurobot, measured tuning;
  4. `bench_scaling`  cost per step vs neurons per pool and vs robots B (and scaling.png).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
INPUTS = ("q0", "q1", "q2", "f0", "f1", "f2")
OUTPUTS = ("tau0", "tau1", "tau2")
DOMAINS = [(("q1", "q2", "f0"), ("tau0", "tau1")), (("q0", "q1", "f1"), ("tau0", "tau1")),
           (("q0", "q2", "f2"), ("tau0", "tau2")), (("q1", "q2", "f2"), ("tau1", "tau2")),
           (("q0", "q1", "q2"), ("tau1", "tau2"))]


# ------------------------------------------------------------------ a network of any pool size
@dataclass
class _Pool:
    domain: tuple
    lo: np.ndarray
    hi: np.ndarray
    outputs: tuple
    encoders: np.ndarray
    neuron: str
    params: dict
    decoders: np.ndarray
    neuron_config: dict = field(default_factory=dict)


@dataclass
class _Compiled:
    pools: list
    model: object
    inputs: tuple = INPUTS
    outputs: tuple = OUTPUTS

    def neuron_model(self, p):
        return self.model


def synthetic(model, n=256, seed=0):
    """Neurobot's shape (5 pools, 3-D, 2 decoded outputs) at any pool size, ridge decoders on
    the rate curves so spike and decode traffic is realistic; for the scaling sweep."""
    rng = np.random.default_rng(seed)
    pools = []
    for domain, outs in DOMAINS:
        lim = np.array([np.deg2rad(30) if d[0] == "q" else 5.5 for d in domain])
        enc = rng.normal(size=(n, 3))
        enc /= np.linalg.norm(enc, axis=1, keepdims=True)
        params = model.sample(n, rng)
        s = rng.uniform(-1, 1, (1000, 3))
        A = model.rates(model.drive(s @ enc.T, 3), params)
        Y = np.stack([np.sin(s[:, 0]) * s[:, 2], np.cos(s[:, 1]) * s[:, 0]], 1) * 0.3
        dec = np.linalg.solve(A.T @ A + (0.1 * A.max()) ** 2 * len(s) * np.eye(n), A.T @ Y)
        pools.append(_Pool(domain, -lim, lim, outs, enc, model.name, params, dec))
    return _Compiled(pools, model)


def machine() -> dict:
    import mujoco
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    out = {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
           "numpy": np.__version__, "numba": numba.__version__, "mujoco": mujoco.__version__,
           "numba_threads": numba.config.NUMBA_NUM_THREADS, "platform": platform.platform(),
           "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE")}
    try:
        import nengo

        out["nengo"] = nengo.__version__
    except ImportError:
        pass
    return out


def _med(xs):
    return float(np.median(xs))


# ------------------------------------------------------------------ 1. network alone
def _network_inputs(B):
    """The held inputs (q, f), each (B, 3), every network-alone run gets: the firing, and so the
    cost of a step, depends on them."""
    rng = np.random.default_rng(1)
    return rng.uniform(-0.4, 0.4, (B, 3)), rng.uniform(-4, 4, (B, 3))


def _ours_network(compiled, dt, decode, B=1, precision="exact"):
    from spikeosc.runtime import NeuralController

    ctrl = NeuralController(compiled, batch=B, dt=dt, control_period=1e-3, decode=decode, seed=0,
                            precision=precision)
    q, f = _network_inputs(B)
    for _ in range(50):
        ctrl(q, f)

    def run(sim_s):
        n = int(round(sim_s / 1e-3))
        t0 = time.perf_counter()
        for _ in range(n):
            ctrl(q, f)
        return (time.perf_counter() - t0) / n * 1e6  # us per simulated ms

    return run, ctrl


def _ours_in_numba(compiled, dt, decode, precision="exact"):
    """Control periods looped inside Numba: no Python call per step, as Brian2's standalone
    main loop and the compiled closed loop run (the per-call cost is the difference: same
    network, same inputs)."""
    import numba

    from spikeosc.runtime import kernels

    _, ctrl = _ours_network(compiled, dt, decode, precision=precision)
    q, f = _network_inputs(1)

    @numba.njit
    def periods(net, q, f, n):
        for _ in range(n):
            kernels.run_period(net, q, f)

    periods(ctrl._net, q, f, 10)

    def run(sim_s):
        n = int(round(sim_s / 1e-3))
        t0 = time.perf_counter()
        periods(ctrl._net, q, f, n)
        return (time.perf_counter() - t0) / n * 1e6

    return run


def _nengo_network(n=256, pools=5):
    """nengo.Simulator on the equivalent LIF network: 3-D node input, 2 decoded outputs per
    ensemble through 10 ms synapses, dt = 1 ms, no probes (probing is not part of our runs)."""
    import nengo

    with nengo.Network(seed=0) as net:
        inp = nengo.Node([0.3, -0.2, 0.5])
        out = nengo.Node(size_in=2 * pools)
        for p in range(pools):
            ens = nengo.Ensemble(n, 3, neuron_type=nengo.LIF(tau_rc=0.02, tau_ref=0.002),
                                 max_rates=nengo.dists.Uniform(200, 400))
            nengo.Connection(inp, ens, synapse=None)
            nengo.Connection(ens, out[2 * p: 2 * p + 2], synapse=0.01,
                             function=lambda x: [x[0] * x[1], x[2]])
    t0 = time.perf_counter()
    sim = nengo.Simulator(net, dt=1e-3, progress_bar=False)
    build = time.perf_counter() - t0
    sim.run_steps(50)

    def run(sim_s):
        n = int(round(sim_s / 1e-3))
        t0 = time.perf_counter()
        for _ in range(n):
            sim.step()
        return (time.perf_counter() - t0) / n * 1e6

    return run, sim, build


BRIAN2_MODES = ("numpy", "cython", "cpp_standalone")
# Brian2 runs in its own venv (it needs numpy < 2); SPIKEOSC_BRIAN2_VENV points at one kept outside
# the checkout (a venv inside it is what `--setup-peers` creates, and only then)
BRIAN2_VENV = Path(os.environ.get("SPIKEOSC_BRIAN2_VENV") or REPO / ".venv-brian2")


def setup_brian2(log) -> None:
    """Create .venv-brian2 (benchmarks/brian2_venv.sh): only on `spikeosc bench --setup-peers`."""
    log("creating the Brian2 venv (benchmarks/brian2_venv.sh) ...")
    r = subprocess.run(["bash", str(REPO / "benchmarks" / "brian2_venv.sh")], check=False,
                       capture_output=True, text=True,
                       env={**os.environ, "BRIAN2_VENV": str(BRIAN2_VENV)})
    if r.returncode != 0 or not (BRIAN2_VENV / "bin" / "python").exists():
        last = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
        raise OSError(f"benchmarks/brian2_venv.sh failed (exit {r.returncode}): {last[0]}")


def _brian2(modes, sim_s, repeats, log):
    venv = BRIAN2_VENV
    script = REPO / "benchmarks" / "peer_brian2.py"
    if not (venv / "bin" / "python").exists():  # never created here: see --setup-peers
        return {m: {"error": "no Brian2 venv (spikeosc bench --setup-peers creates it)"} for m in modes}
    out = {}
    for m in modes:
        log(f"  brian2 {m} ...")
        r = subprocess.run([str(venv / "bin" / "python"), str(script), m, str(sim_s), str(repeats)],
                           capture_output=True, text=True, timeout=900)
        try:
            out[m] = json.loads(r.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            out[m] = {"error": (r.stderr or r.stdout).strip().splitlines()[-1:]}
    return out


def bench_network(quick, log, brian2_modes):
    from spikeosc.nef.neurons import LIF, NeurogridQIF

    R = 3 if quick else 7
    sim = 0.3 if quick else 1.0
    lif = synthetic(LIF())
    rows = []
    # ours: (engine label, decode, run) for both runtime precisions (docs/precision.md), side by side
    ours = []
    for precision in ("exact", "fast"):
        tag = "" if precision == "exact" else ", precision fast"
        run_p, ctrl = _ours_network(lif, 1e-3, "probabilistic", precision=precision)
        if precision == "exact":
            ctrl_p = ctrl  # its mean rate is reported
        ours += [(f"spikeosc{tag}", "exact", _ours_network(lif, 1e-3, "exact", precision=precision)[0]),
                 (f"spikeosc{tag}", "probabilistic", run_p),
                 (f"spikeosc{tag}, loop in Numba", "exact",
                  _ours_in_numba(lif, 1e-3, "exact", precision=precision))]
    nengo_run, _, nengo_build = _nengo_network()
    walls = {k: [] for k in range(len(ours))}
    b = []
    for _ in range(R):  # interleaved: each repeat of ours sits next to one of Nengo's
        for k, (_, _, run) in enumerate(ours):
            walls[k].append(run(sim))
        b.append(nengo_run(sim))
    b2 = _brian2(brian2_modes, sim, R, log) if brian2_modes else {}
    for _ in range(R):
        for k, (_, _, run) in enumerate(ours):
            walls[k].append(run(sim))
    nen = _med(b)
    load = os.getloadavg()
    for k, (engine, decode, _) in enumerate(ours):
        rows.append(dict(engine=engine, model="lif", dt_ms=1.0, decode=decode,
                         us_per_sim_ms=_med(walls[k])))
    ours_ex, ours_fast = rows[0]["us_per_sim_ms"], rows[3]["us_per_sim_ms"]
    rows.append(dict(engine="nengo.Simulator", model="lif", dt_ms=1.0, decode="float",
                     us_per_sim_ms=nen, build_s=nengo_build))
    for m, r in b2.items():
        if "us_per_sim_ms" in r:
            rows.append(dict(engine=f"brian2 {m}", model="lif", dt_ms=1.0, decode="float",
                             us_per_sim_ms=_med(r["us_per_sim_ms"]), build_s=r["build_s"]))
        else:
            rows.append(dict(engine=f"brian2 {m}", model="lif", error=str(r.get("error"))))
    for r in rows:
        if "us_per_sim_ms" in r:
            r["real_time_factor"] = 1e3 / r["us_per_sim_ms"]
            r["ours_exact_speedup"] = r["us_per_sim_ms"] / ours_ex
            r["ours_fast_speedup"] = r["us_per_sim_ms"] / ours_fast
    # the other neuron model and decoder modes, ours only
    qif = synthetic(NeurogridQIF())
    for dt in (5e-4, 1e-3):
        for dec in ("probabilistic", "exact"):
            run, _ = _ours_network(qif, dt, dec)
            us = _med([run(sim) for _ in range(R)])
            rows.append(dict(engine="spikeosc", model="qif", dt_ms=dt * 1e3, decode=dec,
                             us_per_sim_ms=us, real_time_factor=1e3 / us))
    return {"rows": rows, "load_avg": load, "repeats": R, "sim_s": sim, "brian2_raw": b2,
            "ours_mean_rate_hz": float(ctrl_p.mean_rate().mean())}


# ------------------------------------------------------------------ 2 + 4. closed loop, B robots
def _neurobot_compiled(robot, neuron, cache, log):
    """The paper's Neurobot network (256 neurons per pool, seed 0) from the one controller cache
    (`experiments.neural.controller_for`), built once per settings."""
    from spikeosc.experiments.neural import NeuralOptions, controller_for

    src = controller_for(robot, NeuralOptions(neuron=neuron), 0, cache_dir=cache)
    if src.built:
        log(f"  built neurobot {neuron} in {src.build_s:.1f} s")
    return src.compiled


def _loop_case(robot, compiled, neuron_dt, B, sim_s, R, analytical=False, parallel=False,
               precision="exact"):
    """Median wall time of R closed-loop runs of sim_s on the engine's compiled backend (one
    Numba call per run: MuJoCo, plant, host PD, network), B robots stepped together, on one
    thread or (parallel) on Numba's threads; precision: the network's (docs/precision.md)."""
    from spikeosc import engine
    from spikeosc.control.osc import AnalyticalController, Gains, TaskPD
    from spikeosc.runtime import NeuralController
    from spikeosc.sim.plant import Plant

    x0 = robot.fk(np.zeros(robot.n))
    goal = x0 + np.array([0.04, -0.03, 0.05])
    target = lambda t: x0 + (goal - x0) * np.minimum(t, 0.5)[:, None] / 0.5  # noqa: E731
    ctrl = AnalyticalController(robot) if analytical else NeuralController(
        compiled, batch=B, dt=neuron_dt, seed=0, precision=precision)
    plant = Plant(robot, batch=B)

    def once(duration):
        ep = engine.Episode(plant, ctrl, TaskPD(Gains()), duration, np.zeros(robot.n), target=target)
        engine.run(ep, backend="compiled", progress_every=10**9, parallel=parallel)  # one Numba call

    once(0.02)  # compile (or load Numba's cache)
    walls = []
    for _ in range(R):
        t0 = time.perf_counter()
        once(sim_s)
        walls.append(time.perf_counter() - t0)
    w = _med(walls)
    return {"B": B, "us_per_robot_step": w / (sim_s * 1e3) / B * 1e6,
            "robot_real_time_factor": B * sim_s / w, "real_time_factor": sim_s / w}


def _rss_mb():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


# the threaded B = 100 closed-loop cases that also get a precision "fast" row
FAST_LOOP_CASES = (("lif", 1e-3), ("qif", 5e-4))


def bench_loop(quick, log, cache):
    import numba

    from spikeosc.control.osc import AnalyticalController, Gains, TaskPD
    from spikeosc.robots.model import RobotModel
    from spikeosc.sim.loop import run_loop
    from spikeosc.sim.plant import Plant

    robot = RobotModel.builtin("neurobot")
    R = 3 if quick else 5
    rows = []
    comp = {n: _neurobot_compiled(robot, n, cache, log) for n in ("lif", "qif")}
    # the reference Python loop, for the speedup
    x0 = robot.fk(np.zeros(3))

    def python_loop(sim_s):
        run_loop(Plant(robot), AnalyticalController(robot), TaskPD(Gains()), lambda t: x0 + 0 * t[:, None],
                 sim_s, np.zeros(3))

    python_loop(0.01)  # first call: imports and the plant's compiled functions (0.1x real time if timed)
    t0 = time.perf_counter()
    python_loop(0.3)
    rows.append({"loop": "run_loop (Python)", "controller": "analytical", "B": 1,
                 "real_time_factor": 0.3 / (time.perf_counter() - t0)})
    r = _loop_case(robot, None, None, 1, 1.0, R, analytical=True)
    rows.append({"loop": "engine (compiled)", "controller": "analytical", **r})
    for neuron, dt in (("lif", 1e-3), ("lif", 5e-4), ("qif", 5e-4)):
        for B in ((1, 100) if quick else (1, 10, 100)):
            sim = 1.0 if B == 1 else (0.2 if quick else 0.5)
            rss0 = _rss_mb()
            r = _loop_case(robot, comp[neuron], dt, B, sim, R)
            row = {"loop": "engine (compiled)", "controller": f"neural {neuron}", "dt_ms": dt * 1e3, **r}
            if B == 100:
                row["rss_mb_per_robot"] = max(_rss_mb() - rss0, 0.0) / B
            rows.append(row)
            log(f"  loop {neuron} dt={dt*1e3:g} ms B={B}: {r['us_per_robot_step']:.1f} us/robot-step")
            if B == 100 and numba.get_num_threads() > 1:
                # the same robots on all of Numba's threads: robots in real time measured, not
                # one core's count doubled; both runtime precisions where the case has a fast
                # step (QIF dt 0.5 ms, LIF dt 1 ms; docs/precision.md), exact first
                for precision in ("exact", "fast") if (neuron, dt) in FAST_LOOP_CASES else ("exact",):
                    r = _loop_case(robot, comp[neuron], dt, B, sim, R, parallel=True,
                                   precision=precision)
                    rows.append({"loop": "engine (compiled, robots on threads)",
                                 "controller": f"neural {neuron}", "dt_ms": dt * 1e3,
                                 "precision": precision, "threads": numba.get_num_threads(), **r,
                                 "B_real_time": r["robot_real_time_factor"]})
                    log(f"  loop {neuron} dt={dt*1e3:g} ms B={B} on {numba.get_num_threads()} threads, "
                        f"precision {precision}: {r['us_per_robot_step']:.1f} us/robot-step (wall)")
    # issue 13: the analytical closed loop against MuJoCo alone replaying the loop's torques
    from spikeosc.engine.timing import physics_vs_loop
    pv = physics_vs_loop(robot, sim_s=1.0 if quick else 2.0, repeats=R)
    rows.append({"loop": "engine (compiled) / MuJoCo alone", "controller": "analytical", "B": 1,
                 "physics_only_ratio": pv["ratio"], "ratio_of_minima": pv["ratio_of_minima"],
                 "physics_s": pv["physics_s"], "loop_s": pv["loop_s"], "setup_s": pv["setup_s"],
                 "real_time_factor": pv["sim_s"] / pv["loop_s"]})
    log(f"  loop / physics alone: {pv['ratio']:.2f} (median of {R}; loop {pv['loop_s'] * 1e3:.1f} ms, of it "
        f"~{pv['setup_s'] * 1e3:.2f} ms the run's setup: a two-step episode's wall)")
    for row in rows:
        if "us_per_robot_step" in row and "threads" not in row:
            # robots one core keeps in real time, and two if the second core were free
            row["B_real_time_1core"] = 1e3 / row["us_per_robot_step"]
    return {"rows": rows, "load_avg": os.getloadavg(), "repeats": R}


# ------------------------------------------------------------------ 3. build
def bench_build(quick, log):
    from spikeosc.nef.compile import build_neurobot

    rows = []
    for neuron in ("qif", "lif"):
        walls, tuning = [], []
        for _ in range(1 if quick else 3):
            t0 = time.perf_counter()
            c = build_neurobot(neurons=256, neuron=neuron, seed=0)
            walls.append(time.perf_counter() - t0)
            # the measured rates, mesh and held-out points (nef/tuning.py), the bulk of a build
            tuning.append(sum(p.info["time_tuning_s"] + p.info["time_test_s"] for p in c.pools))
        rows.append({"what": f"build_neurobot({neuron}, measured tuning)", "s": _med(walls),
                     "s_min": min(walls), "s_tuning": _med(tuning)})
        log(f"  build {neuron}: {_med(walls):.1f} s (measuring rates {_med(tuning):.1f} s)")
    _, _, nb = _nengo_network()
    rows.append({"what": "nengo.Simulator build, equivalent LIF network", "s": nb, "s_min": nb})
    rows.append({"what": "Neurogrid hardware sampling (paper)", "s": 150.0, "s_min": 120.0})
    return {"rows": rows, "load_avg": os.getloadavg()}


# ------------------------------------------------------------------ 5. scaling
def bench_scaling(quick, log, out):
    from spikeosc.nef.neurons import LIF

    R = 3 if quick else 5
    rows = []
    sizes = (64, 256, 1024, 4096) if quick else (64, 128, 256, 512, 1024, 2048, 4096)
    for n in sizes:
        run, ctrl = _ours_network(synthetic(LIF(), n), 1e-3, "probabilistic")
        walls = [run(0.2) for _ in range(R)]
        us = _med(walls)
        rows.append({"axis": "neurons_per_pool", "n": n, "B": 1, "us_per_step": us,
                     "us_per_step_min": min(walls),
                     "ns_per_neuron_step": us * 1e3 / (5 * n)})
    lif = synthetic(LIF())
    for B in ((1, 10, 100) if quick else (1, 4, 16, 64, 256)):
        run, ctrl = _ours_network(lif, 1e-3, "probabilistic", B=B)
        walls = [run(0.05) for _ in range(R)]
        us = _med(walls)
        rows.append({"axis": "B", "n": 256, "B": B, "us_per_step": us, "us_per_step_min": min(walls),
                     "us_per_robot_step": us / B})
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        rn = [r for r in rows if r["axis"] == "neurons_per_pool"]
        a1.loglog([r["n"] for r in rn], [r["us_per_step"] for r in rn], "o-", label="median")
        a1.loglog([r["n"] for r in rn], [r["us_per_step_min"] for r in rn], "s--", label="min")
        a1.legend()
        a1.set_xlabel("neurons per pool (5 pools)")
        a1.set_ylabel("us per 1 ms step (LIF, B = 1)")
        a1.axhline(1000, color="k", ls=":", lw=0.8)
        rb = [r for r in rows if r["axis"] == "B"]
        a2.loglog([r["B"] for r in rb], [r["us_per_step"] for r in rb], "o-", label="median")
        a2.loglog([r["B"] for r in rb], [r["us_per_step_min"] for r in rb], "s--", label="min")
        a2.set_xlabel("robots B (5 x 256 LIF each)")
        a2.set_ylabel("us per 1 ms step, all robots")
        a2.axhline(1000, color="k", ls=":", lw=0.8, label="real time, one core")
        a2.legend()
        fig.suptitle(f"network cost per step (load avg {os.getloadavg()[0]:.1f})")
        fig.tight_layout()
        from spikeosc.experiments.io import save_figure

        save_figure(fig, out / "scaling.png", dpi=110)
        plt.close(fig)
    except Exception as e:  # a plot failure must not lose the numbers
        log(f"  scaling plot failed: {e}")
    return {"rows": rows, "load_avg": os.getloadavg()}


SECTIONS = ("network", "loop", "build", "scaling")


def peer_failures(res: dict, brian2_modes: list[str]) -> list[str]:
    """Requested peers that did not run: 'brian2 MODE: why'."""
    raw = res.get("network", {}).get("brian2_raw", {})
    bad = []
    for m in brian2_modes:
        r = raw.get(m, {"error": "did not run"})
        if "us_per_sim_ms" not in r:
            err = r.get("error")
            err = " ".join(err) if isinstance(err, list) else str(err)
            bad.append(f"brian2 {m}: {err}")
    return bad


def targets(res: dict) -> list[dict]:
    """Issue 13's speed targets from the sections that ran, each a ratio of medians measured in
    this run: {what, value, target, met}. A target whose sections did not run is left out."""
    out = []

    def row(what, value, target, ok):
        if value is not None:
            out.append({"what": what, "value": float(value), "target": target, "met": bool(ok(value))})

    net = {(r.get("engine"), r.get("model"), r.get("decode")): r
           for r in res.get("network", {}).get("rows", []) if "us_per_sim_ms" in r}
    loop = res.get("loop", {}).get("rows", [])

    def loop_row(controller, B, dt_ms=None):
        for r in loop:
            if (r["controller"] == controller and r.get("B") == B and r["loop"] == "engine (compiled)"
                    and (dt_ms is None or r.get("dt_ms") == dt_ms)):
                return r
        return None

    nengo = net.get(("nengo.Simulator", "lif", "float"))
    qif1 = loop_row("neural qif", 1, 0.5)
    if nengo and qif1:
        row("closed loop, neural QIF 256 (dt 0.5 ms, plant, full signal path) x real time / Nengo's "
            "network-only x real time", qif1["real_time_factor"] / nengo["real_time_factor"], ">= 10",
            lambda v: v >= 10)
    # the network rows for both runtime precisions, exact first (docs/precision.md)
    for key, tag in (("ours_exact_speedup", "precision exact"), ("ours_fast_speedup", "precision fast")):
        if nengo and key in nengo:
            row(f"network alone, 5 x 256 LIF dt 1 ms: nengo.Simulator time / ours ({tag})",
                nengo[key], ">= 20", lambda v: v >= 20)
    b2 = net.get(("brian2 cpp_standalone", "lif", "float"))
    for key, tag in (("ours_exact_speedup", "precision exact"), ("ours_fast_speedup", "precision fast")):
        if b2 and key in b2:
            row(f"network alone: Brian2 cpp_standalone time / ours ({tag})", b2[key], ">= 1.5",
                lambda v: v >= 1.5)
    pv = [r for r in loop if "physics_only_ratio" in r]
    if pv:
        row("analytical closed loop time / MuJoCo alone (same plant, same torques)",
            pv[0]["physics_only_ratio"], "<= 1.3", lambda v: v <= 1.3)
    for controller, dt, goal in (("neural lif", 1.0, 150), ("neural qif", 0.5, 60)):
        # rows from before the precision setting are exact
        threaded = [r for r in loop if r["loop"] == "engine (compiled, robots on threads)"
                    and r["controller"] == controller and r.get("B") == 100 and r.get("dt_ms") == dt]
        r = loop_row(controller, 100, dt)
        if threaded:  # measured with the robots on the threads (2 on the 2-core machine)
            for precision in ("exact", "fast"):  # each precision a row, as the network rows
                for t in [t for t in threaded if t.get("precision", "exact") == precision][:1]:
                    row(f"Neurobots in real time on {t['threads']} threads, {controller[7:].upper()} "
                        f"(B = 100, dt {dt:g} ms, precision {precision}; measured)", t["B_real_time"],
                        f">= {goal}", lambda v, g=goal: v >= g)
        elif r and r.get("B_real_time_1core"):
            row(f"Neurobots in real time on 2 cores, {controller[7:].upper()} (B = 100, dt {dt:g} ms; "
                "2 x one core's)", 2 * r["B_real_time_1core"], f">= {goal}", lambda v, g=goal: v >= g)
    for r in res.get("build", {}).get("rows", []):
        if r["what"].startswith("build_neurobot(qif"):
            row("build, 5 x 256 QIF, measured tuning [s]", r["s"], "<= 1.5", lambda v: v <= 1.5)
    return out


def run_sections(sections, quick: bool, log, brian2_modes, out: Path, *, keep_going: bool = False,
                 on_section=None) -> dict:
    """Run `sections` (of SECTIONS) in order; the result `spikeosc bench` writes to bench.json.

    keep_going: a section that raises is recorded in res["errors"] and the others still run (the
    report keeps the numbers it got); otherwise the exception propagates.
    on_section(i, n, name): called before section i of n and once more with i = n at the end.
    """
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown bench section {unknown[0]!r}; expected one of {', '.join(SECTIONS)}")
    run = {"network": lambda: bench_network(quick, log, brian2_modes),
           "loop": lambda: bench_loop(quick, log, out),
           "build": lambda: bench_build(quick, log),
           "scaling": lambda: bench_scaling(quick, log, out)}
    res = {"machine": machine(), "load_avg_start": os.getloadavg(), "quick": quick}
    errors = {}
    t0 = time.perf_counter()
    for i, s in enumerate(sections):
        if on_section:
            on_section(i, len(sections), s)
        log(f"[bold]{s}[/bold] ...")
        try:
            res[s] = run[s]()
        except Exception as exc:
            if not keep_going:
                raise
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            errors[s] = f"{type(exc).__name__}: {first}"[:300]
            log(f"  bench {s} failed: {errors[s]}")
    if on_section:
        on_section(len(sections), len(sections), "done")
    if errors:
        res["errors"] = errors
    res["wall_s"] = time.perf_counter() - t0
    res["load_avg_end"] = os.getloadavg()
    res["targets"] = targets(res)
    failures = peer_failures(res, brian2_modes)
    if failures:
        res["peer_failures"] = failures
    return res
