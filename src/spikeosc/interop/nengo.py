"""Nengo interop: a compiled controller as a `nengo.Network`, and a controller that runs on Nengo.

    net = to_network(compiled)                 # one Ensemble per pool, our encoders/gains/biases
    ctrl = NengoController(compiled)           # tau = ctrl(q, f), as NeuralController
    spec = controller_spec(compiled)           # plain arrays: what `spikeosc export` embeds

Nengo is optional: it is imported inside these functions only, and a missing install is one
line, ``nengo is not installed; pip install spikeosc[nengo]``.

What is carried over exactly, and what differs from spikeosc's runtime (`NeuralController`):
  - encoders, per-neuron drive gain and bias (LIF: J = gain (e.s) + bias; QIF: the encoder FPGA
    rate u = r_max (e.s)/sqrt(d), i.e. gain = r_max/sqrt(d), bias = 0), neuron parameters and
    decoders are the compiled file's, unchanged; LIF pools are nengo.LIF, Neurogrid QIF pools a
    custom `nengo_parts.NeurogridQIF` built by Nengo's generic neuron builder;
  - decoding is the float decoders (the runtime's decode="exact"); the 8-bit probabilistic
    decoder FPGA and the USB transport are hardware effects with no Nengo counterpart;
  - Nengo's synapse adds one dt between spikes and the filtered output, so the runtime with
    latency = dt, usb_period = 0, decode = "exact" is the like-for-like comparison
    (`matching_runtime_kwargs`);
  - QIF input spikes use the deterministic encoder FPGA only (input_mode "deterministic").
"""

from __future__ import annotations

import math

import numpy as np

# The Ensembles must get exactly the drive the runtime's kernel computes: share its helpers.
from spikeosc.atomic import atomic_write
from spikeosc.nef.neurons import MODELS
from spikeosc.runtime.controller import affine_drive, torque_index

NENGO_MISSING = "nengo is not installed; pip install spikeosc[nengo]"
DEFAULT_FILTER_TAU = 0.02  # the runtime's host filter (spikeosc.runtime.controller)


class NengoUnavailable(ImportError):
    """nengo is not installed."""


def _parts():
    """The nengo-side module, importing nengo on first use."""
    try:
        import nengo  # noqa: F401
    except ImportError:
        raise NengoUnavailable(NENGO_MISSING) from None
    from spikeosc.interop import nengo_parts

    return nengo_parts




def runtime_initial_states(compiled, seed: int) -> list[dict[str, np.ndarray]]:
    """Per pool, the initial neuron state NeuralController(compiled, seed=seed) gives robot 0,
    under the Nengo state names, so both simulators can start spike-for-spike alike.

    Both draw the model's `runtime_state`; its `NENGO_STATE` names the rows Nengo's way
    (tests/test_interop_nengo.py checks they agree).
    """
    child = np.random.SeedSequence([int(seed), 1]).spawn(1)[0]
    rng = np.random.default_rng(child)
    out = []
    for p, pool in enumerate(compiled.pools):
        model = compiled.neuron_model(p)
        n = pool.encoders.shape[0]
        rows, _ = model.runtime_state(n, rng)
        out.append({model.NENGO_STATE[k]: rows[k] for k in model.runtime_rows if k in model.NENGO_STATE})
    return out


def _targets(pool, model) -> np.ndarray:
    """The true sub-functions on the tuning mesh; the decoded ones where they cannot be evaluated."""
    mesh = np.asarray(pool.mesh, dtype=float)
    try:
        from spikeosc.nef.compile import pool_function

        raw = pool.lo + (mesh + 1.0) * 0.5 * (pool.hi - pool.lo)
        return pool_function(tuple(pool.domain), list(pool.functions))(raw)
    except Exception:  # a function string sympy cannot read: the decoded values stand in
        rates = getattr(pool, "rates", None)
        if rates is None:
            rates = model.rates(model.drive(mesh @ pool.encoders.T, len(pool.domain)), pool.params)
        return np.asarray(rates, dtype=float) @ pool.decoders


def controller_spec(compiled, filter_tau: float = DEFAULT_FILTER_TAU,
                    initial_state_seed: int | None = None) -> dict:
    """The plain-array description `nengo_parts.build_network` builds from (no nengo needed).

    initial_state_seed: start every neuron where NeuralController(seed=initial_state_seed) starts
    robot 0; None lets Nengo draw initial states from the network's seed.
    """
    if not (filter_tau >= 0 and math.isfinite(filter_tau)):
        raise ValueError(f"filter_tau = {filter_tau!r}; expected a non-negative number of seconds")
    inputs, outputs = tuple(compiled.inputs), tuple(compiled.outputs)
    init = runtime_initial_states(compiled, initial_state_seed) if initial_state_seed is not None else None
    pools = []
    for p, pool in enumerate(compiled.pools):
        model = compiled.neuron_model(p)
        enc = np.asarray(pool.encoders, dtype=float)
        n, d = enc.shape
        for name in pool.domain:
            if name not in inputs:
                raise ValueError(f"pool {p} input {name!r} is not one of {inputs}")
        gain, bias = affine_drive(model, pool.params, d, n)
        entry = {
            "label": f"pool{p} ({', '.join(pool.domain)})",
            "input_index": np.array([inputs.index(v) for v in pool.domain], dtype=np.int64),
            "lo": np.asarray(pool.lo, dtype=float), "hi": np.asarray(pool.hi, dtype=float),
            "encoders": enc, "gain": gain, "bias": bias, "neuron": model.name,
            "neuron_type": model.NENGO_TYPE,
            "decoders": np.asarray(pool.decoders, dtype=float),
            "output_index": np.array([torque_index(o, outputs) for o in pool.outputs], dtype=np.int64),
            "eval_points": np.asarray(pool.mesh, dtype=float),
            "targets": _targets(pool, model),
            "initial_state": init[p] if init is not None else {},
        }
        if not hasattr(model, "nengo_args"):
            raise ValueError(f"pool {p}: neuron model {model.name!r} has no Nengo counterpart")
        try:
            entry["neuron_args"] = model.nengo_args(pool.params)
        except ValueError as e:
            raise ValueError(f"pool {p} has {e}") from None
        pools.append(entry)
    return {"label": f"spikeosc controller ({compiled.robot})" if hasattr(compiled, "robot") else
            "spikeosc controller", "inputs": list(inputs), "outputs": list(outputs),
            "filter_tau": float(filter_tau), "pools": pools}


def to_network(compiled, filter_tau: float = DEFAULT_FILTER_TAU, seed: int | None = None,
               initial_state_seed: int | None = None, label: str | None = None):
    """A nengo.Network computing `compiled`'s torques from raw (q, f*).

    Attributes for wiring and probing: ``net.input`` (Node, size len(inputs), raw q then f*),
    ``net.output`` (Node, the torques), ``net.ensembles`` (one per pool), ``net.subfunctions``
    (a Node per pool of its filtered decoded sub-functions), ``net.scaled`` (per pool, its inputs
    scaled to [-1, 1]), ``net.decode_connections``, ``net.inputs`` / ``net.outputs`` (names).
    The steps are those of `nengo_parts.build_network`.
    """
    parts = _parts()
    spec = controller_spec(compiled, filter_tau=filter_tau, initial_state_seed=initial_state_seed)
    return parts.build_network(spec, seed=seed, label=label)


def matching_runtime_kwargs(dt: float) -> dict:
    """NeuralController settings whose signal path is the Nengo network's: float decoders, no
    USB batching, and one step of latency for Nengo's update-phase synapse."""
    return {"decode": "exact", "latency": float(dt), "usb_period": 0.0}


class NengoController:
    """A compiled controller stepped by nengo.Simulator, with NeuralController's call shape.

    ``tau = ctrl(q, f)``: q (1, n) measured joint coordinates, f (1, 3) desired task force;
    each call runs control_period / dt Nengo steps with the inputs held (as abr_control steps
    a Nengo network once per control step) and returns the filtered torques (1, n).

    Parameters (SI units)
    ----------
    compiled : CompiledController
    dt : float, default 1 ms
        Nengo's step. LIF pools are exact at any dt (nengo.LIF integrates the voltage exactly and
        interpolates spike times); for QIF pools keep dt <= the shortest refractory period
        (one spike per step), e.g. 0.25 ms as in the runtime.
    control_period : float, default 1 ms
        time per call; a whole number of dt.
    filter_tau : float, default 10 ms
        the output synapse (Lowpass), the runtime's host filter.
    seed : int, default 0
        Nengo network seed; also, with ``match_runtime_state=True``, the initial neuron states
        are those NeuralController(seed=seed) gives robot 0.
    batch : int, default 1
        only 1: one Nengo simulator runs one robot's network.
    match_runtime_state : bool, default False
        start the neurons exactly where NeuralController(compiled, seed=seed) starts robot 0.
    record : bool, default False
        keep the last control period's spikes for `last_spikes` (a raster).

    Also offers the NeuralController readouts a reaching experiment reads: ``pool_sizes``,
    ``pool_offsets``, ``n_neurons``, ``stream_rates``, ``mean_rate()``, ``last_spikes()``,
    ``input_saturation_fraction``, and ``latency`` / ``usb_period`` / ``decode_mode`` describing
    its signal path (one step, none, "exact").
    """

    def __init__(self, compiled, dt: float = 1e-3, control_period: float = 1e-3,
                 filter_tau: float = DEFAULT_FILTER_TAU, seed: int = 0, batch: int = 1,
                 match_runtime_state: bool = False, record: bool = False, optimize: bool = True):
        parts = _parts()
        import nengo

        if batch != 1:
            raise ValueError(f"batch = {batch!r}; the Nengo backend runs one robot (batch 1)")
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt = {dt!r}; expected a positive number of seconds")
        n_sub = control_period / dt
        self.n_sub = int(round(n_sub))
        if self.n_sub < 1 or abs(n_sub - self.n_sub) > 1e-6 * max(1.0, n_sub):
            raise ValueError(f"control_period = {control_period!r} s is not a whole number (>= 1) "
                             f"of Nengo steps (dt = {dt!r} s)")
        self.compiled = compiled
        self.batch = 1
        self.dt = float(dt)
        self.control_period = self.n_sub * self.dt
        self.filter_tau = float(filter_tau)
        self.seed = int(seed)
        self.inputs = tuple(compiled.inputs)
        self.outputs = tuple(compiled.outputs)
        self.n = len(self.outputs)
        self._n_q = sum(1 for name in self.inputs if not name.startswith("f"))
        self._u = np.zeros(len(self.inputs))
        self._torque = np.zeros(self.n)
        self.net = to_network(compiled, filter_tau=filter_tau, seed=self.seed,
                              initial_state_seed=self.seed if match_runtime_state else None)
        sizes = [sub.size_in for sub in self.net.subfunctions]
        self.pool_sizes = tuple(int(e.n_neurons) for e in self.net.ensembles)
        self.pool_offsets = tuple(int(x) for x in np.concatenate([[0], np.cumsum(self.pool_sizes)]))
        self.n_neurons = int(sum(self.pool_sizes))
        self.n_pools = len(self.pool_sizes)
        self.record = bool(record)
        M = int(sum(sizes))
        self._streams = np.zeros(M)
        self._spikes = np.zeros(self.n_neurons)
        self._raster = np.zeros((1, self.n_sub, self.n_neurons))
        self._sub_k = 0
        with self.net:
            src = nengo.Node(lambda t: self._u, label="controller inputs")
            nengo.Connection(src, self.net.input, synapse=None)
            # one readout Node per step (Python calls dominate a small network's step):
            # [torques | sub-functions in the runtime's stream order | spike counts]
            sink = nengo.Node(self._read, size_in=self.n + M + self.n_neurons,
                              label="controller readout")
            nengo.Connection(self.net.output, sink[: self.n], synapse=None)
            start = self.n
            for sub, m in zip(self.net.subfunctions, sizes):
                nengo.Connection(sub, sink[start : start + m], synapse=None)
                start += m
            for p, ens in enumerate(self.net.ensembles):
                a, b = start + self.pool_offsets[p], start + self.pool_offsets[p + 1]
                nengo.Connection(ens.neurons, sink[a:b], transform=self.dt, synapse=None)
        self._parts = parts
        self._lo = [np.asarray(p.lo, float) for p in compiled.pools]
        self._hi = [np.asarray(p.hi, float) for p in compiled.pools]
        self._idx = [np.array([self.inputs.index(v) for v in p.domain]) for p in compiled.pools]
        self.sim = nengo.Simulator(self.net, dt=self.dt, progress_bar=False, optimize=optimize,
                                   seed=self.seed)
        self._reset_counters()

    def _read(self, t, x):
        n, M = self.n, self._streams.shape[0]
        self._torque[:] = x[:n]
        self._streams[:] = x[n : n + M]
        counts = x[n + M :]
        self._spikes += counts
        if self.record:
            self._raster[0, self._sub_k % self.n_sub] = counts
        self._sub_k += 1

    def _reset_counters(self):
        self.steps = 0
        self.bad_input_steps = 0
        self._torque[:] = 0.0
        self._streams[:] = 0.0
        self._spikes[:] = 0.0
        self._raster[:] = 0.0
        self._sub_k = 0

    def reset(self) -> None:
        """Back to the initial state: same seed, same spikes after reset."""
        self.sim.reset(seed=self.seed)
        self._parts.reset_network(self.net)
        self._u[:] = 0.0
        self._reset_counters()

    def __call__(self, q: np.ndarray, f: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        f = np.asarray(f, dtype=float).reshape(-1)
        n_f = len(self.inputs) - self._n_q
        if q.shape != (self._n_q,) or f.shape != (n_f,):
            raise ValueError(f"q has {q.size} and f {f.size} values; expected {self._n_q} and {n_f} "
                             "(one robot)")
        self._u[: self._n_q] = q
        self._u[self._n_q:] = f
        bad = False
        for idx, lo, hi in zip(self._idx, self._lo, self._hi):
            x = self._u[idx]
            bad |= bool(np.any(np.isnan(x) | (x < lo) | (x > hi)))
        self.bad_input_steps += bad
        self.sim.run_steps(self.n_sub)
        self.steps += 1
        return self._torque[None].copy()

    step = __call__

    @property
    def time(self) -> float:
        return float(self.sim.time)

    @property
    def input_saturation_fraction(self) -> float:
        """Fraction of control steps with any pool input clipped or NaN."""
        return self.bad_input_steps / self.steps if self.steps else 0.0

    @property
    def latency(self) -> float:
        """Nengo's update-phase synapse delays the output by one step."""
        return self.dt

    usb_period = 0.0
    decode_mode = "exact"

    def mean_rate(self) -> np.ndarray:
        """Mean firing rate since reset [Hz per neuron], (1,)."""
        t = self.steps * self.control_period
        return np.array([self._spikes.sum() / (self.n_neurons * t) if t > 0 else 0.0])

    def last_spikes(self, pool: int | None = None) -> np.ndarray:
        """Spike counts of the last control period, (1, n_sub, N_pool) (needs record=True)."""
        if not self.record:
            raise RuntimeError("construct the controller with record=True to keep spikes")
        if pool is None:
            return self._raster.copy()
        return self._raster[:, :, self.pool_offsets[pool] : self.pool_offsets[pool + 1]].copy()

    @property
    def stream_rates(self) -> np.ndarray:
        """Filtered decoded sub-functions (1, M), in NeuralController.stream_rates' order (with
        its decode="exact" they are the same quantity: the host scale is 1)."""
        return self._streams[None].copy()

    def rates_decode(self, q: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Steady-state torques (B, n) from Nengo's built model: its encoders, gains, biases,
        neuron-type rates and decoders (no spikes, no filter)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        f = np.atleast_2d(np.asarray(f, dtype=float))
        return rates_decode(self.sim, self.net, np.concatenate([q, f], axis=1))

    def close(self) -> None:
        self.sim.close()


def rates_decode(sim, net, u: np.ndarray) -> np.ndarray:
    """Torques (B, n) from a built network's rate curves for raw inputs u (B, n_in)."""
    u = np.atleast_2d(np.asarray(u, dtype=float))
    out = np.zeros((u.shape[0], len(net.outputs)))
    for p, ens in enumerate(net.ensembles):
        sc = net.scalers[p]
        raw = u[:, sc.index]
        s = np.clip((raw - sc.lo) * sc.inv_half - 1.0, -1.0, 1.0)
        built = sim.data[ens]
        a = ens.neuron_type.rates(s @ built.encoders.T / ens.radius, built.gain, built.bias)
        y = a @ sim.data[net.decode_connections[p]].weights.T
        out += y @ _output_matrix(net, p).T
    return out


def _output_matrix(net, p: int) -> np.ndarray:
    conn = [c for c in net.all_connections if c.pre_obj is net.subfunctions[p] and c.post_obj is net.output]
    return np.asarray(conn[0].transform.init)


# ------------------------------------------------------------------------------ export
EXPORT_FORMATS = (".py", ".pkl")

_SCRIPT_HEAD = '''"""A spikeosc controller as a Nengo network: {title}.

Generated by spikeosc {version} (`spikeosc export`) from {source}.
Needs numpy and nengo only (no spikeosc). The Nengo-side code below is spikeosc's
`interop/nengo_parts.py`, copied verbatim; the controller's arrays are embedded after it.

    import importlib.util
    spec = importlib.util.spec_from_file_location("controller_net", "{name}")
    mod = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod)
    net = mod.build()              # a nengo.Network; net.input takes raw (q, f*),
                                   # net.output gives the torques, net.ensembles are the pools
    python {name}                  # builds it, runs 0.1 s at q = 0, f* = 0, prints the torques

Inputs:  {inputs}
Outputs: {outputs}
Pools:   {pools}
Output synapse: Lowpass({filter_tau!r} s); Simulator dt: {dt_hint}.
"""
'''

_SCRIPT_TAIL = '''

# ------------------------------------------------------------------------------ embedded controller
_HEADER = {header!r}

_ARRAYS = base64.b64decode(
{b64}
)


def load_spec():
    """The controller spec (plain lists and numpy arrays) that `build` builds from."""
    return spec_from_payload(_HEADER, _ARRAYS)


def build(synapse_tau=None, seed={seed!r}, label=None):
    """The controller as a nengo.Network (see `build_network` for its parts)."""
    return build_network(load_spec(), synapse_tau=synapse_tau, seed=seed, label=label)


if __name__ == "__main__":
    net = build()
    with net:
        zero = nengo.Node(np.zeros(len(net.inputs)))
        nengo.Connection(zero, net.input, synapse=None)
        probe = nengo.Probe(net.output, synapse=None)
    with nengo.Simulator(net, dt={dt!r}, progress_bar=False) as sim:
        sim.run(0.1)
    print(dict(zip(net.outputs, sim.data[probe][-1].tolist())))
'''


def _script(spec: dict, source: str, name: str, dt: float, seed) -> str:
    import base64
    import inspect
    import textwrap

    from spikeosc import __version__
    from spikeosc.interop import nengo_parts

    header, npz = spec_to_payload_checked(spec)
    b64 = base64.b64encode(npz).decode("ascii")
    lines = "\n".join(f'    "{chunk}"' for chunk in textwrap.wrap(b64, 96))
    neuron = spec["pools"][0]["neuron"] if spec["pools"] else "-"
    dt_note = MODELS[neuron].NENGO_DT_NOTE if neuron in MODELS else "any"
    head = _SCRIPT_HEAD.format(
        title=spec["label"], version=__version__, source=source, name=name,
        inputs=", ".join(spec["inputs"]), outputs=", ".join(spec["outputs"]),
        pools=f"{len(spec['pools'])} x " + "/".join(str(p["encoders"].shape[0]) for p in spec["pools"])
        + f" {neuron} neurons", filter_tau=spec["filter_tau"],
        dt_hint=dt_note)
    body = inspect.getsource(nengo_parts)
    # the script needs base64 for its payload; the future import is meaningless at its top
    body = body.replace("from __future__ import annotations\n", "import base64\n", 1)
    return head + "\n" + body + _SCRIPT_TAIL.format(header=header, b64=lines, seed=seed, dt=dt)


def spec_to_payload_checked(spec: dict) -> tuple[str, bytes]:
    """spec_to_payload, verified to read back to the same arrays."""
    parts = _parts()
    header, npz = parts.spec_to_payload(spec)
    back = parts.spec_from_payload(header, npz)
    for a, b in zip(spec["pools"], back["pools"]):
        for k in ("encoders", "gain", "bias", "decoders"):
            if not np.array_equal(a[k], b[k]):
                raise RuntimeError(f"export round trip changed {k}; please report this")
    return header, npz


def export(compiled, path, filter_tau: float = DEFAULT_FILTER_TAU, seed: int | None = None,
           initial_state_seed: int | None = None, source: str = "a compiled controller",
           dt: float | None = None):
    """Write `compiled` for Nengo, atomically (temp file, then rename).

    FILE.py: a self-contained script (nengo + numpy only): the Nengo-side code plus the arrays,
    `build()` returns the network. FILE.pkl: the pickled nengo.Network; unpickling needs
    `spikeosc.interop.nengo_parts` importable (spikeosc installed) and a compatible nengo.
    dt is only the demo step of the script's __main__ (1 ms LIF, 0.25 ms QIF by default).
    """
    import pickle
    from pathlib import Path

    path = Path(path)
    if path.suffix not in EXPORT_FORMATS:
        raise ValueError(f"output {str(path)!r} must end in .py (self-contained script) or .pkl (pickle)")
    parts = _parts()
    spec = controller_spec(compiled, filter_tau=filter_tau, initial_state_seed=initial_state_seed)
    model = compiled.neuron_model(0) if spec["pools"] else None
    dt = float(dt if dt is not None else (model.NENGO_DT if model is not None else 1e-3))
    if path.suffix == ".py":
        data = _script(spec, source, path.name, dt, seed).encode("utf-8")
    else:
        data = pickle.dumps(parts.build_network(spec, seed=seed), protocol=pickle.HIGHEST_PROTOCOL)
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


__all__ = ["EXPORT_FORMATS", "NENGO_MISSING", "NengoController", "export", "NengoUnavailable", "controller_spec",
           "matching_runtime_kwargs", "rates_decode", "runtime_initial_states", "to_network"]
