"""Numba kernels: one fused call advances B robots' networks by one control period.

The network as data. Everything the kernels read or write is one `Network`: a named tuple of
six groups, each a named tuple of arrays, declared once in `LAYOUT` below (name, numba type and
shape). A kernel takes the network whole (``robot_period(b, net, k)``) and reads
``net.inputs.u``, ``net.neurons.S``, ...; adding an array is one line in `LAYOUT` plus the line
in `NeuralController` that computes it.

  inputs     the pools' inputs: raw robot inputs then the signals, their scaling, counters
  neurons    all pools' neurons concatenated (N = sum of pool sizes): encoders, drive g, c, the
             model's runtime state S, drive rows D, step constants P, the feed's random streams
  decoder    the decoder FPGA's table and its random streams
  transport  USB batching + host playout ring
  filter     the host's exponential filters and the sum of streams into targets (the torques,
             then a layered network's signals)
  graph      a layered network's edges: which target feeds which input in the next period

The neuron model is data too: ``neurons.kind`` selects the model's branch in
`spikeosc.nef.neurons.hold_drive` / `runtime_step`, and ``S``, ``D``, ``P`` have the rows that
model declares (`runtime_rows`, `FEED.n_drive`, `step_constants`), so one compiled kernel serves
every model and caches to disk. ``neurons.precision`` picks the step's arithmetic: 0 exact
(bitwise the NEF kernels), 1 fast (LIF's vectorized step, QIF's `qif_block_fast`, and, for
exact and quantized weights, the dense decoder; docs/precision.md). Per-neuron constants
(encoders, drive gains, model parameters) are shared by the B robots (one compiled file);
per-robot state is (B, ...), batch first.

Per robot and control period:
  1. scale the pool inputs to [-1, 1]; a NaN keeps the last valid scaled value (the pool centre
     before any), an out-of-range value is clipped; both are counted per pool input;
  2. drive u_i = g_i (e_i . s_pool(i)) + c_i, held for the period as the host's update to the
     encoder FPGA is (LIF: the input current, g = gain, c = bias; QIF: the signed input spike
     rate in Hz, g = r_max / sqrt(d), c = 0);
  3. n_sub = control_period / dt neural steps of: the model's step (with its feed: the encoder
     FPGA for QIF), decoder FPGA, USB transport + host playout buffer, exponential filter;
  4. target_t = sum over streams j feeding target t of scale_j * filtered_j;
  5. each signal (a target) becomes the input it feeds for the next period: one control period
     of hold per hop, as a host relaying decoded values to the encoder FPGA would add.

Parallelism: ``prange`` over robots. Every random number comes from the robot's own stream, so
results are the same serial or parallel, whatever the thread schedule.

GPU port: the same layout maps to one CUDA block per robot with threads over neurons; the only
cross-neuron step is the decoder's scatter into a handful of streams (a block reduction), and the
splitmix64 streams port as they are.
"""

from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np
from numba import types
from numba.experimental import jitclass

from spikeosc.nef.neurons import hold_drive, runtime_step
from spikeosc.signal.decoding import PROBABILISTIC, decode_dense, decode_listed
from spikeosc.signal.filters import lowpass_step
from spikeosc.signal.transport import transport_pop, transport_push

INPUT_CODE = {"deterministic": 0, "poisson": 1}

_f1, _f2, _f3 = numba.float64[::1], numba.float64[:, ::1], numba.float64[:, :, ::1]
_i1, _i2, _i3 = numba.int64[::1], numba.int64[:, ::1], numba.int64[:, :, ::1]
_u1, _u2 = numba.uint64[::1], numba.uint64[:, ::1]
_int, _float, _bool = numba.int64, numba.float64, numba.boolean

# B robots, P pools of dimension <= dmax, N neurons, M decoded streams, T targets (torques, then
# signals), n_in robot inputs, n_sig signals.
LAYOUT = {
    "inputs": (
        ("u", _f2),              # (B, n_in + n_sig) raw robot inputs (q, f), then the signals
        ("in_idx", _i2),         # (P, dmax) column of u each pool input reads
        ("in_dim", _i1),         # (P,) pool dimensions
        ("lo", _f2),             # (P, dmax) input range low end
        ("inv_half_span", _f2),  # (P, dmax) 2 / (hi - lo)
        ("s", _f3),              # (B, P, dmax) scaled inputs (the last valid ones)
        ("sat", _i3),            # (B, P, dmax) clipped-input counts
        ("nan", _i3),            # (B, P, dmax) NaN-input counts
        ("bad_steps", _i1),      # (B,) periods with any input clipped or NaN
    ),
    "neurons": (
        ("kind", _int),          # the neuron model's KIND (spikeosc.nef.neurons)
        ("precision", _int),     # index in the model's PRECISIONS: 0 exact (docs/precision.md)
        ("input_mode", _int),    # encoder FPGA spike generation, INPUT_CODE
        ("dt", _float),          # neural step [s]
        ("n_sub", _int),         # neural steps per control period
        ("enc", _f2),            # (dmax, N) encoders, transposed so the drive loop is unit-stride
        ("pool_start", _i1),     # (P + 1,) first neuron of each pool
        ("g", _f1),              # (N,) drive = g (e.s) + c
        ("c", _f1),              # (N,)
        ("S", _f3),              # (rows, B, N) the model's runtime state, model.runtime_rows
        ("D", _f3),              # (model.FEED.n_drive, B, N) held drive and the feed's scratch
        ("P", _f2),              # (n_const, N) model.step_constants at dt
        ("rng", _u2),            # (B, N) the feed's random streams ((B, 1) if it has none)
        ("spiked", _f2),         # (B, N) this step's spikes
        ("idx", _i2),            # (B, N) who spiked this step (idx[:count])
        ("spike_count", _f1),    # (B,) spikes since reset
        ("record", _bool),       # keep the period's spikes in raster
        ("raster", _f3),         # (B, n_sub, N), or (1, 1, 1) without record
    ),
    "decoder": (
        ("mode", _int),          # spikeosc.signal.decoding.MODE_CODE
        ("neuron_pool", _i1),    # (N,) pool of each neuron
        ("stream_start", _i1),   # (P,) first stream of each pool
        ("n_out", _i1),          # (P,) streams of each pool
        ("weight", _f2),         # (N, max n_out) weight per spike
        ("weight_t", _f2),       # (max n_out, N) weight transposed (the fast path's dense decode)
        ("mag", _i2),            # (N, max n_out) 8-bit magnitudes (probabilistic)
        ("rng", _u1),            # (B,) splitmix64 streams
    ),
    "transport": (
        ("ring", _f3),           # (B, R, M) playout ring
        ("delays", _i1),         # (usb_steps,) delay in steps by step phase
        ("play", _f2),           # (B, M) this step's played-out counts (scratch)
    ),
    "filter": (
        ("a", _float),           # exponential filter coefficient per step
        ("xf", _f2),             # (B, M) filtered stream rates [Hz]
        ("scale", _f1),          # (M,) host scale per stream
        ("target", _i1),         # (M,) target each stream adds into
        ("out", _f2),            # (B, T) targets: the torques, then the signals
    ),
    "graph": (
        ("signal_from", _i1),    # (n_sig,) column of filter.out holding each signal
        ("signal_to", _i1),      # (n_sig,) column of inputs.u it feeds next period
    ),
}


def _tuple_class(name: str, fields) -> type:
    cls = namedtuple(name, [f for f, _ in fields])
    cls.__module__ = __name__  # importable by name: the kernels' disk cache pickles it
    return cls


GROUPS = {g: _tuple_class(g.capitalize(), fields) for g, fields in LAYOUT.items()}
globals().update({cls.__name__: cls for cls in GROUPS.values()})
Network = _tuple_class("Network", [(g, None) for g in LAYOUT])


def _tuple_type(member_types, cls):
    # what numba.typeof gives a namedtuple instance: the Uni form when all members agree
    if len(set(member_types)) == 1:
        return types.NamedUniTuple(member_types[0], len(member_types), cls)
    return types.NamedTuple(member_types, cls)


GROUP_TYPES = {g: _tuple_type([t for _, t in LAYOUT[g]], GROUPS[g]) for g in LAYOUT}
NETWORK_TYPE = _tuple_type([GROUP_TYPES[g] for g in LAYOUT], Network)


def make_network(groups: dict[str, dict]) -> Network:
    """A `Network` from {group: {field: value}}; every field of `LAYOUT`, each of its type."""
    out = []
    for g, fields in LAYOUT.items():
        given = dict(groups.get(g, {}))
        vals = []
        for name, typ in fields:
            if name not in given:
                raise ValueError(f"network field {g}.{name} is missing")
            v = given.pop(name)
            if isinstance(typ, types.Array):
                if numba.typeof(v) != typ:
                    raise ValueError(f"network field {g}.{name} is {numba.typeof(v)}, expected {typ}")
            vals.append(v)
        if given:
            raise ValueError(f"network group {g} has no field(s) {', '.join(sorted(given))}")
        out.append(GROUPS[g](*vals))
    extra = set(groups) - set(LAYOUT)
    if extra:
        raise ValueError(f"no network group(s) {', '.join(sorted(extra))}")
    net = Network(*out)
    if numba.typeof(net) != NETWORK_TYPE:  # a scalar of the wrong kind (an int for a float, ...)
        bad = [f"{g}.{name}" for g, grp in zip(LAYOUT, net) for (name, t), v in zip(LAYOUT[g], grp)
               if numba.typeof(v) != t]
        raise ValueError(f"network field(s) {', '.join(bad)} not of their LAYOUT type")
    return net


@numba.njit(inline="always")
def scale_inputs(u, b, in_idx, in_dim, lo, inv_half_span, s, sat, nan):
    """Scaled pool inputs s[b] (P, dmax) from raw inputs u[b]; counts into sat[b], nan[b]."""
    any_bad = False
    for p in range(in_idx.shape[0]):
        for k in range(in_dim[p]):
            x = u[b, in_idx[p, k]]
            if np.isnan(x):
                nan[b, p, k] += 1
                any_bad = True
                continue
            y = (x - lo[p, k]) * inv_half_span[p, k] - 1.0
            if y > 1.0:
                y = 1.0
                sat[b, p, k] += 1
                any_bad = True
            elif y < -1.0:
                y = -1.0
                sat[b, p, k] += 1
                any_bad = True
            s[b, p, k] = y
    return any_bad


@numba.njit(inline="always")
def _drive(sb, in_dim, encT, pool_start, g, c, drv):
    """drv_i = g_i (e_i . s_pool(i)) + c_i; encoders stored (dmax, N) so the loop is unit-stride.

    Each pool's loop runs over slices indexed from 0: an index that numba cannot prove
    non-negative (range(i0, i1) with i0 read from an array) gets a wraparound check per access,
    which kept LLVM from vectorizing the loop (2.4 us of a 5 x 256 LIF period, now ~0.5)."""
    for p in range(pool_start.shape[0] - 1):
        i0, i1 = pool_start[p], pool_start[p + 1]
        gp, cp, dp = g[i0:i1], c[i0:i1], drv[i0:i1]
        if in_dim[p] == 3:
            e0, e1, e2 = encT[0, i0:i1], encT[1, i0:i1], encT[2, i0:i1]
            s0, s1, s2 = sb[p, 0], sb[p, 1], sb[p, 2]
            for n in range(i1 - i0):
                dp[n] = gp[n] * (e0[n] * s0 + e1[n] * s1 + e2[n] * s2) + cp[n]
        else:
            for n in range(i1 - i0):
                acc = 0.0
                for k in range(in_dim[p]):
                    acc += encT[k, i0 + n] * sb[p, k]
                dp[n] = gp[n] * acc + cp[n]


@numba.njit(inline="always")
def set_robot_inputs(u, b, q, f):
    """Robot b's raw inputs: q (n_q,) then f (n_f,) into the first columns of inputs.u."""
    nq = q.shape[0]
    for i in range(nq):
        u[b, i] = q[i]
    for i in range(f.shape[0]):
        u[b, nq + i] = f[i]


@numba.njit(inline="always")
def robot_period(b, net, k0):
    """One control period of robot b; k0 is the transport step at its start."""
    period_of_groups(b, net.inputs, net.neurons, net.decoder, net.transport, net.filter,
                     net.graph, k0)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def period_of_groups(b, inp, neu, dec, tr, fl, gr, k0):
    """`robot_period` on the network's groups (a parfor passes flat tuples, not nested ones).

    error_model="numpy": the neuron steps inlined here (`runtime_step`) take this function's
    error model, and Python's checks each float division for a zero divisor, a branch that kept
    LLVM from vectorizing the QIF block (5 x 256 QIF, B = 100: 66 -> 39 us per robot-step, the
    same bits). No division here can meet a zero divisor (dt > 0, ring and table lengths >= 1)."""
    if scale_inputs(inp.u, b, inp.in_idx, inp.in_dim, inp.lo, inp.inv_half_span, inp.s, inp.sat,
                    inp.nan):
        inp.bad_steps[b] += 1
    _drive(inp.s[b], inp.in_dim, neu.enc, neu.pool_start, neu.g, neu.c, neu.D[0, b])
    hold_drive(neu.kind, neu.D, b)
    dt = neu.dt
    inv_dt = 1.0 / dt
    row = neu.spiked[b]
    idx = neu.idx[b]  # who spiked this step, for the decoder (kept, so its address is fixed)
    pb = tr.play[b]
    raster = neu.raster
    # the fast path decodes exact and quantized weights as one dense product, without a spike list
    dense = neu.precision != 0 and dec.mode != PROBABILISTIC
    for m in range(neu.n_sub):
        k = k0 + m
        cnt = runtime_step(neu.kind, neu.precision, neu.S, neu.D, neu.P, neu.rng, b, dt,
                           neu.input_mode, row, idx, not dense)
        neu.spike_count[b] += cnt
        if neu.record:
            for i in range(row.shape[0]):
                raster[b, m, i] = row[i]
        for j in range(pb.shape[0]):
            pb[j] = 0.0
        if cnt > 0:
            if dense:
                decode_dense(row, dec.weight_t, neu.pool_start, dec.stream_start, dec.n_out, pb)
            else:
                decode_listed(row, idx, cnt, dec.mode, dec.neuron_pool, dec.stream_start,
                              dec.n_out, dec.weight, dec.mag, dec.rng, b, pb)
        transport_push(tr.ring[b], k, pb, tr.delays)
        transport_pop(tr.ring[b], k, pb)
        lowpass_step(fl.xf[b], pb, fl.a, inv_dt)
    out = fl.out
    for t in range(out.shape[1]):
        out[b, t] = 0.0
    for j in range(fl.scale.shape[0]):
        out[b, fl.target[j]] += fl.scale[j] * fl.xf[b, j]
    for s in range(gr.signal_from.shape[0]):
        inp.u[b, gr.signal_to[s]] = out[b, gr.signal_from[s]]


@numba.njit(cache=True, nogil=True)
def control_period_serial(net, k0):
    for b in range(net.inputs.u.shape[0]):
        robot_period(b, net, k0)


@numba.njit(cache=True, nogil=True, parallel=True)
def control_period_parallel(inputs, neurons, decoder, transport, filter_, graph, k0):
    # the network's groups as arguments: a parfor takes a function's named-tuple arguments
    # into its threads, not nested or unpacked ones
    for b in numba.prange(inputs.u.shape[0]):
        period_of_groups(b, inputs, neurons, decoder, transport, filter_, graph, k0)


# One Python -> numba call per control period: unboxing ~45 arrays costs ~6 us, more than the
# network's own work at dt = 1 ms, so the network lives in a jitclass and crosses the boundary
# as one object. (jitclass code is not disk-cached; the wrapper is tiny, the kernels above are.)
@jitclass([("net", NETWORK_TYPE), ("k", numba.int64), ("parallel", numba.boolean)])
class Net:
    """B robots' `Network` and its transport step k (advanced by n_sub per period)."""

    def __init__(self, net, k, parallel):
        self.net = net
        self.k = k
        self.parallel = parallel


@numba.njit(nogil=True)
def run_period(n, q, f):
    """Advance every robot of n by one control period with inputs (q, f); targets in
    n.net.filter.out (the torques first)."""
    net = n.net
    for b in range(q.shape[0]):
        set_robot_inputs(net.inputs.u, b, q[b], f[b])
    if n.parallel:
        control_period_parallel(net.inputs, net.neurons, net.decoder, net.transport, net.filter,
                                net.graph, n.k)
    else:
        control_period_serial(net, n.k)
    n.k += net.neurons.n_sub


_QF_TYPE = numba.float64[:, ::1]


def period_entry(n: Net):
    """`run_period` compiled for n's type and C-contiguous float64 (B, .) inputs, as a callable
    that skips the dispatcher's matching of argument types to compiled versions: ~1 us of the
    ~1.4 us a Python call to run_period costs (measured at 5 x 256 LIF). The caller passes only
    arrays of that type (NeuralController.__call__ checks dtype, shape and contiguity)."""
    return run_period.compile((numba.typeof(n), _QF_TYPE, _QF_TYPE))
