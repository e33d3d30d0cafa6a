"""Pinned short runs: the network's spikes, states and torques, digested, must not change.

Refactors of the runtime (the network's data layout, the neuron-model description, the kernels)
must keep every run bit for bit: same spikes, same neuron states, same torques, same counters.
Each case below runs a few control periods of a small real network and hashes what came out;
the digests were recorded before the network-as-data refactor (issue 13) on this project's
machine (numba 0.68, numpy 2.4, x86-64). A change of arithmetic that is meant (a new kernel, a
different libm) regenerates them with

    PYTHONPATH=src python tests/test_network_pin.py

and says why in its commit.
"""

import hashlib
from dataclasses import dataclass, field

import numpy as np
import pytest

from spikeosc.nef.neurons import LIF, NeurogridQIF
from spikeosc.runtime import NeuralController

from test_runtime import INPUTS, OUTPUTS, FakeCompiled, FakePool, make_compiled


@dataclass
class LayeredCompiled(FakeCompiled):
    signals: tuple = ()


def _layered(model, n=64, seed=1):
    """Two layers: pool 0 decodes signal s0 from (q0, q1); pools 1, 2 read s0 with f and q."""
    rng = np.random.default_rng(seed)
    spec = [(("q0", "q1"), ("s0",), 2), (("s0", "f0"), ("tau0", "tau1"), 2),
            (("q2", "s0", "f2"), ("tau2",), 3)]
    pools, models = [], []
    for domain, outs, d in spec:
        lo = np.array([-0.5 if x[0] in "qs" else -5.0 for x in domain])
        enc = rng.normal(size=(n, d))
        enc /= np.linalg.norm(enc, axis=1, keepdims=True)
        params = model.sample(n, rng)
        s = rng.uniform(-1, 1, (800, d))
        A = model.rates(model.drive(s @ enc.T, d), params)
        Y = np.stack([0.3 * np.sin(s[:, 0] + k) * s[:, -1] for k in range(len(outs))], axis=1)
        dec = np.linalg.solve(A.T @ A + (0.1 * A.max()) ** 2 * len(s) * np.eye(n), A.T @ Y)
        pools.append(FakePool(domain, lo, -lo, outs, enc, model.name, params, dec))
        models.append(model)
    return LayeredCompiled(pools, models, INPUTS, OUTPUTS, signals=("s0",))


def _inputs(B, k):
    rng = np.random.default_rng(100 + k)
    q = rng.uniform(-0.6, 0.6, (B, 3))
    f = rng.uniform(-6.0, 6.0, (B, 3))
    if k == 7:
        q[0, 1] = np.nan  # a dropped reading
    if k == 9:
        f[-1, 2] = 40.0  # out of range
    return q, f


def _run(comp, periods=30, B=2, **kw):
    ctrl = NeuralController(comp, batch=B, record=True, **kw)
    h = hashlib.sha256()
    for k in range(periods):
        q, f = _inputs(B, k)
        tau = ctrl(q, f)
        h.update(np.ascontiguousarray(tau).tobytes())
        h.update(ctrl.last_spikes().tobytes())
        h.update(ctrl.stream_rates.tobytes())
    for a in (ctrl._S, ctrl.spike_counts, ctrl.saturation_counts, ctrl.nan_counts,
              ctrl.bad_input_steps):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:24]


_CACHE = {}


def _comp(which):
    if which not in _CACHE:
        _CACHE[which] = {
            "lif": lambda: make_compiled(LIF(), n=96, seed=3),
            "qif": lambda: make_compiled(NeurogridQIF(), n=96, seed=3),
            "layered-lif": lambda: _layered(LIF()),
            "layered-qif": lambda: _layered(NeurogridQIF()),
        }[which]()
    return _CACHE[which]


CASES = {
    "lif-prob-0.5ms": ("lif", dict(dt=5e-4, decode="probabilistic", seed=4)),
    "lif-exact-1ms": ("lif", dict(dt=1e-3, decode="exact", seed=5, latency=1e-3, usb_period=0.0)),
    "lif-quant-0.25ms": ("lif", dict(dt=2.5e-4, decode="quantized", seed=6)),
    "qif-prob-0.5ms": ("qif", dict(dt=5e-4, decode="probabilistic", seed=4)),
    "qif-poisson-exact": ("qif", dict(dt=2.5e-4, decode="exact", input_mode="poisson", seed=7)),
    "qif-parallel": ("qif", dict(dt=5e-4, decode="probabilistic", seed=8, parallel=True)),
    "layered-lif": ("layered-lif", dict(dt=5e-4, decode="probabilistic", seed=9)),
    "layered-qif": ("layered-qif", dict(dt=5e-4, decode="quantized", seed=10)),
}

# Digests depend on the CPU Numba and OpenBLAS compile for (vector width, FMA contraction, libm
# paths): one set per host CPU (llvmlite's name for it). The set recorded on 2026-12-15 came from
# a machine whose CPU name was not recorded and is not kept; on a CPU with no set the pins skip,
# saying so, and `PYTHONPATH=src python tests/test_network_pin.py` prints the set to add.
HOST_CPU = __import__("llvmlite.binding", fromlist=["get_host_cpu_name"]).get_host_cpu_name()
PINS_BY_CPU = {
    # AMD EPYC (Zen 3), numba 0.68.1, numpy 2.4.6, mujoco 4.1.0; recorded 2026-12-18. The
    # runtime digests are the ones f35f895 (before the engine) gives here; tuning and build
    # re-recorded at stop 22, when measured tuning moved to exact spike times over 25 ms.
    "znver3": {
        "runtime": {'layered-lif': 'ea83ec78967286f0a7c2e94a', 'layered-qif': '49b8b706ca3fcbb5b38637a1',
                    'lif-exact-1ms': '4941c035f6fd5b34e1fd7cbb', 'lif-prob-0.5ms': 'bef1ab5be601233d1c830fd6',
                    'lif-quant-0.25ms': '97a1cb3c7dbb47bbb1a2e8bf', 'qif-parallel': '7a072e25444b2c7329593308',
                    'qif-poisson-exact': '1e62ee1d2401587f51221ab1', 'qif-prob-0.5ms': 'dbbfaafbc93cb885348035a3'},
        "engine": {'lif': '23ef167ce88d1abf51fd5f1d', 'qif': '17f2a95011063e4f7285b60a'},
        "tuning": {'lif': '8f5fbd0b3b119c7228f596ce', 'qif': '4d41167bb2a0bd45d15f6fed',
                   'qif-poisson': 'be69df0f223fec3d70af4f7d'},
        "build": {'lif': '453ecb6a8b325d5db073c0ad', 'qif': '4ca796db89d2560bfe93f7b4'},
    },
}


def _pinned(kind, case):
    pins = PINS_BY_CPU.get(HOST_CPU)
    if not pins:
        pytest.skip(f"no pinned digests for CPU {HOST_CPU!r} (they depend on the CPU the kernels are "
                    "compiled for); record them with PYTHONPATH=src python tests/test_network_pin.py")
    return pins[kind][case]


@pytest.mark.parametrize("case", sorted(CASES))
def test_pinned_run_is_bit_for_bit(case):
    which, kw = CASES[case]
    assert _run(_comp(which), **kw) == _pinned("runtime", case)


def _engine_digest(model):
    from spikeosc import engine
    from spikeosc.control.osc import Gains, TaskPD
    from spikeosc.robots.model import RobotModel
    from spikeosc.sim.plant import Plant, PlantConfig

    robot = RobotModel.builtin("neurobot")
    comp = _comp(model)
    ctrl = NeuralController(comp, batch=2, seed=4, record=True)
    plant = Plant(robot, PlantConfig(), batch=2)
    x0 = robot.fk(np.zeros(robot.n))
    target = lambda t: x0 + np.array([0.03, -0.02, 0.04]) * np.minimum(t, 0.1)[:, None] / 0.1  # noqa: E731
    ep = engine.Episode(plant, ctrl, TaskPD(Gains()), 0.1, np.deg2rad([5.0, -4.0, 6.0]), target=target)
    log = engine.run(ep, backend="compiled")
    h = hashlib.sha256()
    for key in ("q", "f", "tau"):
        h.update(np.ascontiguousarray(log[key]).tobytes())
    h.update(ctrl._S.tobytes())
    h.update(ctrl.last_spikes().tobytes())
    return h.hexdigest()[:24]


# The closed loop on the compiled engine (tests/test_engine.py: the Python backend gives the
# same). Regenerated when the plant's motor response and friction moved from NumPy's SIMD
# pow/exp to the compiled functions of sim/physics.py that both backends call, and the coordinate
# maps and J qdot from BLAS to in-order sums (issue 13): the old loop and run_loop differed in
# the last bit there, so the old pins held neither exactly.


@pytest.mark.parametrize("model", ["lif", "qif"])
def test_pinned_closed_loop_is_bit_for_bit(model):
    assert _engine_digest(model) == _pinned("engine", model)


def _tuning_digest(which):
    from spikeosc.nef.encoders import random_encoders
    from spikeosc.nef.tuning import mesh, response_matrix

    m = LIF() if which == "lif" else NeurogridQIF()
    kw = {"input_mode": "poisson"} if which == "qif-poisson" else {}
    rng = np.random.default_rng(3)
    p = m.sample(40, rng)
    E = random_encoders(40, 2, rng)
    A = response_matrix(m, p, E, mesh(2, 5), tuning="measured", seed=11, t_window=0.04, **kw)
    return hashlib.sha256(A.tobytes()).hexdigest()[:24]


def _build_digest(neuron):
    from spikeosc.nef.compile import build_neurobot

    c = build_neurobot(neurons=16, neuron=neuron, n_mesh=4, n_test=20, candidates=2, seed=2)
    h = hashlib.sha256()
    for p in c.pools:
        for a in (p.decoders, p.rates, p.encoders):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:24]


TUNING_CASES = ("lif", "qif", "qif-poisson")


@pytest.mark.parametrize("which", TUNING_CASES)
def test_pinned_measured_tuning_is_bit_for_bit(which):
    assert _tuning_digest(which) == _pinned("tuning", which)


@pytest.mark.parametrize("neuron", ["lif", "qif"])
def test_pinned_build_is_bit_for_bit(neuron):
    assert _build_digest(neuron) == _pinned("build", neuron)


if __name__ == "__main__":
    sets = {"runtime": {c: _run(_comp(CASES[c][0]), **CASES[c][1]) for c in sorted(CASES)},
            "engine": {m: _engine_digest(m) for m in ("lif", "qif")},
            "tuning": {w: _tuning_digest(w) for w in TUNING_CASES},
            "build": {n: _build_digest(n) for n in ("lif", "qif")}}
    print(f"    {HOST_CPU!r}: {{")
    for kind, d in sets.items():
        print(f"        {kind!r}: {d!r},")
    print("    },")
