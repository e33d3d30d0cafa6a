"""Brian2 peer for `spikeosc bench`: the 5 x 256 LIF network, run in Brian2's own venv.

Same network as the spikeosc and Nengo runs: 5 groups of 256 LIF neurons (tau_rc 20 ms,
tau_ref 2 ms, threshold 1, reset 0), each driven by J = gain * (e . s) + bias from a 3-D input
s, and 2 decoded outputs per group (spike-triggered decoder weights into first-order 10 ms
filters, as a decoded connection is). dt = 1 ms. Prints one JSON line:
{"mode": ..., "us_per_sim_ms": [one per repeat], "build_s": ...}.

    .venv-brian2/bin/python benchmarks/peer_brian2.py MODE SIM_SECONDS REPEATS
    MODE: numpy | cython | cpp_standalone
"""

import json
import sys
import tempfile
import time

import numpy as np


def network(b2, rng, pools=5, n=256):
    ns = b2.defaultclock.dt  # noqa: F841 (set by the caller)
    eqs = """
    dv/dt = (J - v) / tau_rc : 1 (unless refractory)
    J = gain * (e0 * s0 + e1 * s1 + e2 * s2) + bias : 1
    gain : 1 (constant)
    bias : 1 (constant)
    e0 : 1 (constant)
    e1 : 1 (constant)
    e2 : 1 (constant)
    s0 : 1 (shared)
    s1 : 1 (shared)
    s2 : 1 (shared)
    """
    tau_rc = 20 * b2.ms  # noqa: F841 (read by the equations' namespace)
    objs = []
    out = b2.NeuronGroup(2 * pools, "dy/dt = -y / (10*ms) : 1", method="exact")
    objs.append(out)
    for p in range(pools):
        g = b2.NeuronGroup(n, eqs, threshold="v > 1", reset="v = 0", refractory=2 * b2.ms,
                           method="exact", namespace={"tau_rc": tau_rc})
        e = rng.normal(size=(n, 3))
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        # rates 200-400 Hz at the preferred direction, intercepts in (-1, 1), like the builds
        maxr = rng.uniform(200, 400, n)
        icpt = rng.uniform(-0.95, 0.95, n)
        jmax = 1.0 / (1.0 - np.exp((0.002 - 1.0 / maxr) / 0.02))
        gain = (jmax - 1.0) / (1.0 - icpt)
        g.gain, g.bias = gain, 1.0 - gain * icpt
        g.e0, g.e1, g.e2 = e[:, 0], e[:, 1], e[:, 2]
        g.s0, g.s1, g.s2 = 0.3, -0.2, 0.5
        g.v = rng.uniform(0, 1, n)
        syn = b2.Synapses(g, out, "w : 1", on_pre="y_post += w / 0.01")
        syn.connect(i=np.repeat(np.arange(n), 2), j=np.tile([2 * p, 2 * p + 1], n))
        syn.w = rng.normal(0, 1e-3, 2 * n)
        objs += [g, syn]
    return b2.Network(*objs)


def main():
    mode, sim_s, repeats = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    import brian2 as b2

    b2.prefs.logging.console_log_level = "ERROR"
    b2.defaultclock.dt = 1 * b2.ms
    rng = np.random.default_rng(0)
    walls = []
    if mode == "cpp_standalone":
        d = tempfile.mkdtemp(prefix="b2sa_")
        b2.set_device("cpp_standalone", directory=d, build_on_run=False)
        # Brian2 compiles with an unbounded make -j; two jobs keep the shared machine usable
        b2.prefs.devices.cpp_standalone.extra_make_args_unix = ["-j2"]
        net = network(b2, rng)
        net.run(sim_s * b2.second)
        t0 = time.perf_counter()
        b2.device.build(directory=d, compile=True, run=False)
        build = time.perf_counter() - t0
        for _ in range(repeats):
            b2.device.run(directory=d, with_output=False)
            walls.append(b2.device._last_run_time)  # the C++ main loop's own clock
    else:
        b2.prefs.codegen.target = mode
        net = network(b2, rng)
        t0 = time.perf_counter()
        net.run(10 * b2.ms)  # code generation and compilation happen on the first run
        build = time.perf_counter() - t0
        for _ in range(repeats):
            t0 = time.perf_counter()
            net.run(sim_s * b2.second)
            walls.append(time.perf_counter() - t0)
    print(json.dumps({"mode": mode, "brian2": b2.__version__, "numpy": np.__version__,
                      "us_per_sim_ms": [w / (sim_s * 1e3) * 1e6 for w in walls], "build_s": build}))


if __name__ == "__main__":
    main()
