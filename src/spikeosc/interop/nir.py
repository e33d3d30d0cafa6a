"""NIR interop: a compiled controller as a `nir.NIRGraph` (Neuromorphic Intermediate Representation).

    graph = to_nir(compiled)                  # robot inputs (q..., f...) -> torques
    write(compiled, "net.nir")                # nir.write; `spikeosc export FILE --to nir`
    y = simulate(graph, u, dt)                # a small reference stepper for these graphs
    chain = spyx_chain(compiled, dt)          # the one-layer network as the chain Spyx imports

NIR (Pedersen et al., Nature Communications 2024) is read by Lava-DL (Loihi), SpiNNaker2,
Rockpool (Xylo), Sinabs (Speck), snnTorch, Norse, Spyx and jaxsnn. `nir` is optional: imported
inside these functions; a missing install is one line (`pip install spikeosc[nir]`).

Units (declared in ``graph.metadata``): time in SECONDS, inputs in the robot's raw units (rad,
N), outputs in N m. Spikes are unit-area impulses (a discrete simulator's spike of 1 in a step
of dt stands for 1/dt), so a decoded value is sum over spikes of the decoder weight, [Hz x
decoder] as in spikeosc (y = sum_i a_i decoders[i, j]).

Graph (node names; multiple edges into a node are summed, NIR's convention):
  input                 Input(n_in): the robot inputs, `compiled.inputs` order
  pool{p}.encode        Affine (N_p x n_in): the input scaling s = 2 (x - lo)/(hi - lo) - 1
                        folded with encoders and the LIF gain/bias: J = gain (e.s) + bias
  pool{p}.encode_sig    Linear (N_p x n_targets), layered networks only: the same for the
                        pool's signal inputs, read from `filter` (bias stays on pool{p}.encode,
                        or the pool's only Affine if it reads no robot input)
  pool{p}.lif           LIF: tau = tau_rc [s], r = 1, v_leak = 0, v_threshold = 1, reset to 0
  pool{p}.decode        Linear (n_targets x N_p): the float decoders (the runtime's
                        decode="exact"), routed to the targets (torques, then signals)
  filter                LI(n_targets): tau = filter_tau [s], r = 1, v_leak = 0: the host's
                        exponential filter per stream (linear, so summing streams first is the
                        same), its state the decoded value in raw units
  select                Linear (n x n_targets) picking the torques, layered networks only
  output                Output(n): the torques

What does not map, said here and in the metadata:
  - the clip of scaled inputs to [-1, 1] has no NIR primitive: the graph is exact inside each
    pool's input domain [lo, hi] and extrapolates the affine scaling outside it;
  - the runtime clamps LIF voltages below 0 at 0 (NIR's LIF does not): no effect on spikes for
    inputs held constant from a state in [0, 1), a small one on neurons whose current dips
    below 0 and rises again;
  - the 8-bit probabilistic decoder FPGA and the USB transport latency are hardware effects
    with no NIR counterpart (as for Nengo); the graph is the decode="exact", zero-latency path;
  - a layered network's signals reach the next layer continuously here, one control period
    later in the runtime;
  - refused (one-line `NIRExportError`): Neurogrid QIF pools (NIR has no quadratic neuron) and
    LIF pools with tau_ref > 0 (NIR's LIF has no refractory period). Build with
    ``spikeosc build --neuron lif --tau-ref 0``.
"""

from __future__ import annotations

import math

import numpy as np

from spikeosc.runtime.controller import affine_drive, torque_index

NIR_MISSING = "nir is not installed; pip install spikeosc[nir]"
DEFAULT_FILTER_TAU = 0.02  # the runtime's host filter (spikeosc.runtime.controller)


class NIRUnavailable(ImportError):
    """nir is not installed."""


class NIRExportError(ValueError):
    """A compiled controller that has no exact NIR graph (one line saying why)."""


def _nir():
    try:
        import nir
    except ImportError:
        raise NIRUnavailable(NIR_MISSING) from None
    return nir


def check_exportable(compiled) -> None:
    """Raise NIRExportError (one line) unless every pool is LIF with tau_ref = 0."""
    for p, pool in enumerate(compiled.pools):
        if pool.neuron != "lif":
            raise NIRExportError(
                f"pool {p} is {pool.neuron!r} (Neurogrid silicon neuron); NIR has no quadratic "
                f"integrate-and-fire primitive: build with --neuron lif --tau-ref 0")
        tr = np.asarray(pool.params["tau_ref"], dtype=float)
        if np.any(tr != 0.0):
            raise NIRExportError(
                f"pool {p} has LIF tau_ref = {float(tr.max()):g} s; NIR's LIF has no refractory "
                f"period, so only tau_ref = 0 maps exactly: build with --neuron lif --tau-ref 0")


def pool_affine(pool, model, sources: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(W, b): J = W x + b for the pool's neurons from the source vector x (raw units), the
    unclipped input scaling folded with encoders, gains and biases."""
    d, n = len(pool.domain), pool.encoders.shape[0]
    g, c = affine_drive(model, pool.params, d, n)   # J = g (e.s) + c
    lo, hi = np.asarray(pool.lo, float), np.asarray(pool.hi, float)
    k = 2.0 / (hi - lo)                               # s = k x - (k lo + 1)
    E = np.asarray(pool.encoders, float)              # (n, d)
    W = np.zeros((n, len(sources)))
    for j, name in enumerate(pool.domain):
        W[:, sources.index(name)] += g * E[:, j] * k[j]
    b = c - g * (E @ (k * lo + 1.0))
    return W, b


def _decoder_matrix(pool, targets: tuple[str, ...]) -> np.ndarray:
    """(n_targets, N): the float decoders routed to their targets."""
    D = np.zeros((len(targets), pool.encoders.shape[0]))
    for j, o in enumerate(pool.outputs):
        D[torque_index(o, targets), :] += np.asarray(pool.decoders, float)[:, j]
    return D


def to_nir(compiled, filter_tau: float = DEFAULT_FILTER_TAU, source: str | None = None):
    """The compiled controller as a nir.NIRGraph from robot inputs to torques (module docstring)."""
    nir = _nir()
    check_exportable(compiled)
    if not (filter_tau > 0 and math.isfinite(filter_tau)):
        raise NIRExportError(f"filter_tau = {filter_tau!r}; NIR's LI needs a positive time constant (s)")
    inputs = tuple(compiled.inputs)
    signals = tuple(getattr(compiled, "signals", ()))
    targets = tuple(compiled.outputs) + signals
    n_in, n_t, n = len(inputs), len(targets), len(compiled.outputs)
    f32 = lambda a: np.asarray(a, dtype=np.float64)  # noqa: E731  (float64: exact agreement)
    nodes = {"input": nir.Input(input_type=np.array([n_in]))}
    edges = []
    for p, pool in enumerate(compiled.pools):
        model = compiled.neuron_model(p)
        N = pool.encoders.shape[0]
        W, b = pool_affine(pool, model, inputs + signals)
        W_in, W_sig = W[:, :n_in], W[:, n_in:]
        uses_in = any(x in inputs for x in pool.domain)
        uses_sig = any(x in signals for x in pool.domain)
        if uses_in or not uses_sig:
            nodes[f"pool{p}.encode"] = nir.Affine(weight=f32(W_in), bias=f32(b))
            edges += [("input", f"pool{p}.encode"), (f"pool{p}.encode", f"pool{p}.lif")]
        if uses_sig:
            Wt = np.zeros((N, n_t))
            Wt[:, n:] = W_sig
            if uses_in:
                nodes[f"pool{p}.encode_sig"] = nir.Linear(weight=f32(Wt))
            else:
                nodes[f"pool{p}.encode_sig"] = nir.Affine(weight=f32(Wt), bias=f32(b))
            edges += [("filter", f"pool{p}.encode_sig"), (f"pool{p}.encode_sig", f"pool{p}.lif")]
        tau = np.asarray(pool.params["tau_rc"], float)
        nodes[f"pool{p}.lif"] = nir.LIF(tau=f32(tau), r=f32(np.ones(N)), v_leak=f32(np.zeros(N)),
                                        v_threshold=f32(np.ones(N)))
        nodes[f"pool{p}.decode"] = nir.Linear(weight=f32(_decoder_matrix(pool, targets)))
        edges += [(f"pool{p}.lif", f"pool{p}.decode"), (f"pool{p}.decode", "filter")]
    nodes["filter"] = nir.LI(tau=f32(np.full(n_t, filter_tau)), r=f32(np.ones(n_t)),
                             v_leak=f32(np.zeros(n_t)))
    nodes["output"] = nir.Output(output_type=np.array([n]))
    if signals:
        sel = np.zeros((n, n_t))
        sel[np.arange(n), np.arange(n)] = 1.0
        nodes["select"] = nir.Linear(weight=f32(sel))
        edges += [("filter", "select"), ("select", "output")]
    else:
        edges.append(("filter", "output"))
    meta = {
        "producer": "spikeosc",
        "spikeosc_version": str(compiled.version),
        "robot": compiled.robot,
        "source": source or "",
        "time_unit": "s",
        "units": "time constants in seconds; inputs raw (rad, N); outputs N m; spikes are "
                 "unit-area impulses (1/dt per spiking step of a discrete simulator)",
        "inputs": ",".join(inputs),
        "outputs": ",".join(compiled.outputs),
        "signals": ",".join(signals),
        "filter_tau_s": float(filter_tau),
        "lif": "tau dv/dt = v_leak - v + r I, spike and reset to 0 at v_threshold; no refractory "
               "period (pools exported only with tau_ref = 0)",
        "not_represented": "the clip of scaled inputs to [-1, 1] (exact inside each pool's "
                           "domain [lo, hi] only); the runtime's clamp of LIF voltage at 0; the "
                           "8-bit probabilistic decoder and USB transport (float decoders, no "
                           "latency)",
        "layered": "signals pass continuously from 'filter' to the next pools' encode_sig "
                   "(the runtime passes them once per control period)" if signals else "",
    }
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata=meta)


def write(compiled, path, filter_tau: float = DEFAULT_FILTER_TAU, source: str | None = None):
    """Write the graph with nir.write (HDF5); returns the path."""
    from pathlib import Path

    nir = _nir()
    graph = to_nir(compiled, filter_tau=filter_tau, source=source)
    path = Path(path)
    from spikeosc.atomic import atomic_write

    return atomic_write(path, lambda tmp: nir.write(tmp, graph))


# ------------------------------------------------------------------------------ reference stepper


def _order(graph) -> list[str]:
    """Nodes in an order where every node follows its inputs, except edges out of stateful
    nodes (LIF, LI), which read the state of the previous step (what breaks loops)."""
    nir = _nir()
    stateful = {k for k, v in graph.nodes.items() if isinstance(v, (nir.LIF, nir.LI))}
    preds = {k: [a for a, b in graph.edges if b == k and a not in stateful] for k in graph.nodes}
    done, out = set(), []
    while len(out) < len(graph.nodes):
        ready = [k for k in graph.nodes if k not in done and all(p in done for p in preds[k])]
        if not ready:
            raise ValueError("the graph has a loop without a stateful node")
        for k in ready:
            done.add(k)
            out.append(k)
    return out


def simulate(graph, u: np.ndarray, dt: float, v0: dict | None = None) -> np.ndarray:
    """Outputs (T, n_out) of one of these graphs for inputs u (T, n_in), stepping at dt.

    A reference stepper for the node types `to_nir` writes (Input, Affine, Linear, LIF, LI,
    Output), with the discretization of spikeosc's runtime: each step, every stateful node
    first emits from its state of the previous step, then the stateless nodes are evaluated,
    then the states advance with their inputs held over the step (exact exponential: LIF
    v <- I + (v - I) exp(-dt/tau), a spike and reset to 0 when v >= v_threshold; LI likewise
    with spikes entering as impulses of area 1, i.e. 1/dt held over the step, the runtime's
    filter x <- a x + (1 - a) s / dt). Row t is the output after step t. v0: initial LIF
    voltages per node name (default 0). The spikes of step t reach the filter in step t + 1:
    NeuralController(decode="exact", latency=dt, usb_period=0) from the same initial voltages
    (`runtime_initial_voltages`) computes the same torques to rounding (tests: < 1e-12).
    """
    nir = _nir()
    order = _order(graph)
    u = np.asarray(u, dtype=float)
    state, emit = {}, {}
    for k, node in graph.nodes.items():
        if isinstance(node, nir.LIF):
            v = np.zeros(np.asarray(node.tau).shape) if v0 is None or k not in v0 else np.array(v0[k], float)
            state[k] = v
            emit[k] = np.zeros_like(v)
        elif isinstance(node, nir.LI):
            state[k] = np.zeros(np.asarray(node.tau).shape)
            emit[k] = state[k].copy()
    ins = {k: [a for a, b in graph.edges if b == k] for k in graph.nodes}
    out_key = next(k for k, v in graph.nodes.items() if isinstance(v, nir.Output))
    ys = []
    u = np.concatenate([u, u[-1:]], axis=0) if len(u) else u
    for t in range(u.shape[0]):
        val = dict(emit)
        total = {}
        for k in order:
            node = graph.nodes[k]
            if isinstance(node, nir.Input):
                val[k] = u[t]
                continue
            x = sum(val[a] for a in ins[k]) if ins[k] else 0.0
            if isinstance(node, (nir.LIF, nir.LI)):
                total[k] = x
            elif isinstance(node, nir.Affine):
                val[k] = np.asarray(node.weight, float) @ x + np.asarray(node.bias, float)
            elif isinstance(node, nir.Linear):
                val[k] = np.asarray(node.weight, float) @ x
            elif isinstance(node, nir.Output):
                val[k] = x
            else:
                raise ValueError(f"node {k!r} is a {type(node).__name__}; simulate steps only "
                                 "Input, Affine, Linear, LIF, LI, Output")
        ys.append(np.array(val[out_key], dtype=float))
        for k in state:  # advance the states with their inputs of this step
            node = graph.nodes[k]
            tau = np.asarray(node.tau, float)
            a = np.exp(-dt / tau)
            I = np.asarray(node.r, float) * total.get(k, 0.0) + np.asarray(node.v_leak, float)
            if isinstance(node, nir.LIF):
                v = I + (state[k] - I) * a
                s = v >= np.asarray(node.v_threshold, float)
                v[s] = 0.0
                state[k] = v
                emit[k] = s / dt  # unit-area impulses
            else:
                # spikes arrived as impulses (1/dt held over the step): tau dv/dt = -v + I
                state[k] = I + (state[k] - I) * a
                emit[k] = state[k].copy()
    # ys[t] read the states before step t advanced them: report them after, as the runtime does
    return np.array(ys[1:])


def spyx_chain(compiled, dt: float):
    """The one-layer network as the chain Spyx's importer reads, in Spyx's discrete convention.

    spyx.nir.from_nir imports only a chain input -> ... -> output (no sums of edges, no LI
    without a Threshold) and reads a LIF as V <- beta V + x with beta = 1 - dt/tau, ignoring r
    and v_leak, and a subtractive reset. This graph is equivalent to `to_nir`'s without the
    filter: all pools stacked into one Affine -> LIF -> Linear (the decoders routed to the
    torques), with tau' = dt / (1 - exp(-dt/tau)) so that Spyx's beta is the exact decay
    exp(-dt/tau), and the Affine scaled by 1 - exp(-dt/tau) (the exact zero-order-hold input
    gain). Its output per step is the sum of the spiking neurons' decoder weights: multiply
    by 1/dt and apply the host filter to get torques. For use with Spyx only: the tau' and
    weights are dt-specific, not the NIR semantics of `to_nir`.
    """
    nir = _nir()
    check_exportable(compiled)
    if compiled.signals:
        raise NIRExportError("a layered network is a DAG with summed edges; Spyx's importer "
                             "reads chains only (use to_nir and another NIR importer)")
    inputs = tuple(compiled.inputs)
    Ws, bs, taus, Ds = [], [], [], []
    for p, pool in enumerate(compiled.pools):
        W, b = pool_affine(pool, compiled.neuron_model(p), inputs)
        Ws.append(W)
        bs.append(b)
        taus.append(np.asarray(pool.params["tau_rc"], float))
        Ds.append(_decoder_matrix(pool, tuple(compiled.outputs)))
    W, b, tau, D = np.vstack(Ws), np.concatenate(bs), np.concatenate(taus), np.hstack(Ds)
    g = 1.0 - np.exp(-dt / tau)
    N = W.shape[0]
    nodes = {
        "input": nir.Input(input_type=np.array([len(inputs)])),
        "encode": nir.Affine(weight=(g[:, None] * W).astype(np.float32), bias=(g * b).astype(np.float32)),
        "lif": nir.LIF(tau=(dt / g).astype(np.float32), r=np.ones(N, np.float32),
                       v_leak=np.zeros(N, np.float32), v_threshold=np.ones(N, np.float32)),
        "decode": nir.Linear(weight=D.astype(np.float32)),
        "output": nir.Output(output_type=np.array([D.shape[0]])),
    }
    edges = [("input", "encode"), ("encode", "lif"), ("lif", "decode"), ("decode", "output")]
    return nir.NIRGraph(nodes=nodes, edges=edges,
                        metadata={"producer": "spikeosc", "time_unit": "s", "spyx_dt_s": float(dt),
                                  "note": "Spyx discrete convention; see spikeosc.interop.nir.spyx_chain"})


def runtime_initial_voltages(compiled, seed: int) -> list[np.ndarray]:
    """Per pool, the LIF voltages NeuralController(compiled, seed=seed) starts robot 0 with."""
    from spikeosc.interop.nengo import runtime_initial_states

    return [s["voltage"] for s in runtime_initial_states(compiled, seed)]
