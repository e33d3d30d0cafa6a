"""NeuralController: a compiled controller run as B robots' spiking networks, batch axis first.

Same call shape as `spikeosc.control.AnalyticalController`: ``tau = ctrl(q, f)`` with q (B, n)
measured joint coordinates and f (B, 3) the desired task force from the host's PD law; each call
advances the networks by one control period and returns the torques the host sends (B, n).

Every robot runs the same compiled network (one set of mismatch draws, from the file) with its own
state and its own random streams (decoder FPGA bytes, Poisson input), seeded from one seed.
The controller builds the network as data, ``ctrl.network`` (`kernels.Network`: the groups
inputs, neurons, decoder, transport, filter, graph of `kernels.LAYOUT`), from the compiled file
and the neuron model's description (`spikeosc.nef.neurons.NeuronModel`), and steps it with
`kernels.run_period`. Per-robot mismatch would be added by giving the per-neuron constant arrays
(``neurons.enc``, ``g``, ``c``, ``P``, ``decoder.weight``/``mag``, ``filter.scale``) a leading
batch axis in `kernels.LAYOUT` and indexing them with b in the kernel; nothing else changes.
"""

from __future__ import annotations

import math
import re

import numpy as np

from spikeosc.runtime import kernels
from spikeosc.signal import decoding, filters, transport

# Defaults (seconds). See the NeuralController docstring for why.
DEFAULT_DT = 5e-4
DEFAULT_CONTROL_PERIOD = 1e-3
DEFAULT_FILTER_TAU = 0.02
_F64 = np.dtype(np.float64)


def _staggered(arr: np.ndarray, k: int) -> np.ndarray:
    """A copy of arr whose data starts at k * 448 bytes past a 4 KiB boundary.

    The neuron step streams ~8 per-neuron arrays, loading some and storing others. When a load
    address sits a few hundred bytes above an in-flight store's address modulo 4 KiB, the CPU
    assumes a dependency (4K aliasing) and the loop ran 2x slower (18 vs 38 us for 5 x 256 LIF),
    depending only on where malloc happened to put the arrays. Fixed offsets 448 bytes apart
    (56 elements, more iterations than the store buffer holds) rule that out.
    """
    raw = np.empty(arr.nbytes + 8192, dtype=np.uint8)
    start = (-raw.ctypes.data) % 4096 + (k * 448) % 4096
    out = raw[start:start + arr.nbytes].view(arr.dtype).reshape(arr.shape)
    out[...] = arr
    return out


def _pool_layers(pools, signals: tuple[str, ...]) -> tuple[int, ...]:
    """Each pool's layer: 1 + the largest layer among the signals it encodes (robot inputs are
    layer 0); a signal's layer is the largest among the pools that decode it."""
    sig = set(signals)
    layer = [1] * len(pools)
    for _ in range(len(pools) + 1):
        s_layer = {name: 0 for name in signals}
        for p, pool in enumerate(pools):
            for o in pool.outputs:
                if o in sig:
                    s_layer[o] = max(s_layer[o], layer[p])
        new = [1 + max((s_layer[x] for x in pool.domain if x in sig), default=0) for pool in pools]
        if new == layer:
            return tuple(layer)
        layer = new
    raise ControllerConfigError("the network's signals form a cycle; a layered network is a DAG")


class ControllerConfigError(ValueError):
    """A NeuralController parameter that cannot be used."""


def torque_index(name: str, outputs: tuple[str, ...]) -> int:
    """Index of a pool output in the network's outputs; "tauK" names the K-th joint torque."""
    if name in outputs:
        return outputs.index(name)
    m = re.fullmatch(r"tau(\d+)", name)
    if m is None:
        raise ControllerConfigError(f"pool output {name!r} is not one of the torques {outputs}")
    return int(m.group(1))


def affine_drive(model, params: dict, d: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(g, c) with drive = g * (e.s) + c: what the kernel holds for the model's step each period
    (`model.step_input`: LIF the input current J = gain * u + bias of u = e.s; QIF the signed
    encoder rate u [Hz])."""

    def f(es: float) -> np.ndarray:
        return model.step_input(model.drive(np.full(n, es), d), params)

    c = f(0.0)
    g = f(1.0) - c
    if not np.allclose(f(-0.5), c - 0.5 * g, rtol=1e-9, atol=1e-9):
        raise ControllerConfigError(f"neuron model {model.name!r} has a drive that is not affine in e.s")
    return np.ascontiguousarray(g), np.ascontiguousarray(c)


class NeuralController:
    """Spiking controller for B robots built from a `CompiledController`.

    Parameters (SI units)
    ----------
    compiled : CompiledController
        pools with encoders, neuron parameters and decoders (from `spikeosc.nef`).
    batch : int, default 1
        number of robots B stepped together; B = 1 is not special.
    dt : float, default 0.5 ms
        neural time step. The neuron kernels integrate each step in closed form (LIF exactly, QIF
        at the step's conductances to ~1e-6), so dt sets how finely input spikes and conductance
        changes are sampled, not a stability limit. 0.5 ms is the NEF build's tuning step
        (`spikeosc.nef.tuning.DEFAULT_DT`), so the network runs as its decoders were measured;
        it is 1/10 of the QIF synaptic time constant (5 ms) and 1/8 of tau_m (4 ms), below the
        shortest drawn refractory period (~0.6 ms), so no neuron needs two spikes in a step, and
        a 1 ms control period is 2 steps. With Neurobot's compiled file, 0.25 ms changes the
        mean decoded torque by < 0.5 % of its RMS (exact decode); the lead's reaching study is
        the deciding test.
    control_period : float, default 1 ms
        time advanced per call; the paper's loop runs above 500 Hz, Neurobot's EtherCAT at
        1 kHz. Must be a whole number of dt.
    decode : "probabilistic" | "quantized" | "exact", default "probabilistic"
        decoder FPGA mode (`spikeosc.signal.decoding`); probabilistic is the hardware.
    latency : float, default 2 ms
        host playout-buffer latency added to the output spike streams
        (`spikeosc.signal.transport`); 0 allowed.
    usb_period : float, default 1 ms
        USB bulk-transfer period; 0 means every step is delivered at once.
    filter_tau : float, default 20 ms
        host exponential filter per output stream. The paper does not give it. Its cost is
        noise: on the compiled Neurobot (5 x 256, constant input, 10 ms) the torque noise SD is
        ~0.1 N m per joint with exact decoding but ~0.7-1.2 N m (QIF) and ~0.3 N m (LIF) with
        probabilistic decoding, as shot noise predicts (`spikeosc.nef.solvers.spike_noise_var`);
        SD goes as 1/sqrt(tau). The reaching sweep (3 seeds x 20 reaches, 256 QIF/pool) chose
        20 ms: tracking RMSE 0.91/0.98/0.94 of the analytical controller's and torque error
        1.22/1.10/0.34, against 1.01/0.86/0.91 and 1.42/1.37/0.40 at 10 ms; the ~20 ms of
        filter delay is far inside the PD loop's 0.5-1 s closed-loop periods.
    input_mode : "deterministic" | "poisson", default "deterministic"
        encoder FPGA spike generation for QIF pools (LIF pools take their current directly).
    seed : int, default 0
        seeds the initial neuron states and every robot's random stream; same seed, same spikes.
    record : bool, default False
        keep the last control period's spikes, (B, n_sub, N), for a raster (`last_spikes`).
    precision : "exact" | "fast", default "exact"
        the neuron step's arithmetic (docs/precision.md). "exact" is bitwise the NEF module's
        kernels (`lif_step`, `qif_step`), which tuning, tests and the pinned digests use; "fast"
        is, for LIF, `spikeosc.nef.neurons.lif_step_vec`, a branch-free vectorized step with
        polynomial exp/log (spike times within ~1e-12 of exact; needs dt <= tau_rc / 8), 2-3x
        faster per neuron; for QIF, `qif_block_fast`: exact's first pass and a vectorized
        series for the spikes' crossing times in place of libm's atan (within ~1e-15 s).
        Exact stays the default: a bit-exact run reproduces across machines' pins and the
        fast path's gain is a benchmark's, not a reach's (the loop is MuJoCo-bound).
    parallel : bool, default False
        numba threads over robots (prange). Opt-in: on this shared 2-core machine, with other
        jobs holding the cores, threads made B = 100 2-5x slower than one thread; on idle cores
        they should give close to one core per thread. Results are identical either way.
    """

    def __init__(self, compiled, batch: int = 1, dt: float = DEFAULT_DT,
                 control_period: float = DEFAULT_CONTROL_PERIOD, decode: str = "probabilistic",
                 latency: float = transport.DEFAULT_LATENCY,
                 usb_period: float = transport.DEFAULT_USB_PERIOD,
                 filter_tau: float = DEFAULT_FILTER_TAU, input_mode: str = "deterministic",
                 seed: int = 0, record: bool = False, parallel: bool = False,
                 precision: str = "exact"):
        if not (isinstance(batch, (int, np.integer)) and batch >= 1):
            raise ControllerConfigError(f"batch = {batch!r}; expected an integer >= 1")
        if not (dt > 0 and math.isfinite(dt)):
            raise ControllerConfigError(f"dt = {dt!r}; expected a positive number of seconds")
        if decode not in decoding.MODE_CODE:
            raise ControllerConfigError(
                f"decode = {decode!r}; expected one of {', '.join(decoding.DECODE_MODES)}")
        if input_mode not in kernels.INPUT_CODE:
            raise ControllerConfigError(
                f"input_mode = {input_mode!r}; expected one of {', '.join(kernels.INPUT_CODE)}")
        try:
            self.n_sub = transport.steps_of(control_period, dt, "control_period")
            self.transport = transport.Transport(dt=dt, usb_period=usb_period, latency=latency)
            self.transport.latency_steps, self.transport.usb_steps  # validate now
            a_filt = filters.filter_coefficient(dt, filter_tau)
        except ValueError as e:
            raise ControllerConfigError(str(e)) from None
        if self.n_sub < 1:
            raise ControllerConfigError(f"control_period = {control_period!r} is shorter than dt = {dt!r}")

        self.compiled = compiled
        self.batch = int(batch)
        self.dt = float(dt)
        self.control_period = self.n_sub * self.dt
        self.decode_mode = decode
        self.latency = float(latency)
        self.usb_period = float(usb_period)
        self.filter_tau = float(filter_tau)
        self.input_mode = input_mode
        self.seed = int(seed)
        self.record = bool(record)
        self.parallel = bool(parallel)
        self.precision = precision
        self._a_filt = a_filt
        self._build(compiled)
        self.reset()

    # ------------------------------------------------------------------------------ build
    def _build(self, compiled) -> None:
        self.inputs = tuple(compiled.inputs)
        self.outputs = tuple(compiled.outputs)
        self.n = len(self.outputs)
        # A layered network's intermediate signals: each is a target that pools decode into,
        # like a torque, and from the next control period on an input that later pools encode
        # (u = robot inputs, then signals; targets = torques, then signals).
        self.signals = tuple(getattr(compiled, "signals", ()))
        sources = self.inputs + self.signals
        targets = self.outputs + self.signals
        pools = list(compiled.pools)
        models = [compiled.neuron_model(p) for p in range(len(pools))]
        names = {m.name for m in models}
        if len(names) != 1:
            raise ControllerConfigError(f"pools mix neuron models {sorted(names)}; one model per controller")
        self.model = models[0]
        self.model_name = self.model.name
        if not isinstance(getattr(type(self.model), "KIND", None), int):
            raise ControllerConfigError(f"neuron model {self.model_name!r} has no runtime kernel")

        P = len(pools)
        dims = [len(pool.domain) for pool in pools]
        dmax = max(dims)
        sizes = [pool.encoders.shape[0] for pool in pools]
        self.pool_sizes = tuple(sizes)
        self.pool_offsets = tuple(int(x) for x in np.concatenate([[0], np.cumsum(sizes)]))
        self.n_neurons = int(sum(sizes))
        in_idx = np.zeros((P, dmax), dtype=np.int64)
        lo = np.zeros((P, dmax))
        inv_half = np.ones((P, dmax))
        enc = np.zeros((self.n_neurons, dmax))
        g = np.zeros(self.n_neurons)
        c = np.zeros(self.n_neurons)
        kp_rows = []
        stream_torque = []
        for p, pool in enumerate(pools):
            for k, name in enumerate(pool.domain):
                if name not in sources:
                    raise ControllerConfigError(f"pool {p} input {name!r} is not one of {sources}")
                in_idx[p, k] = sources.index(name)
            plo = np.asarray(pool.lo, dtype=float)
            phi = np.asarray(pool.hi, dtype=float)
            if np.any(phi <= plo):
                raise ControllerConfigError(f"pool {p} has an empty input range lo={plo}, hi={phi}")
            lo[p, : dims[p]] = plo
            inv_half[p, : dims[p]] = 2.0 / (phi - plo)
            sl = slice(self.pool_offsets[p], self.pool_offsets[p + 1])
            enc[sl, : dims[p]] = pool.encoders
            g[sl], c[sl] = affine_drive(models[p], pool.params, dims[p], sizes[p])
            kp_rows.append(np.vstack(models[p].kernel_params(pool.params)))
            stream_torque += [torque_index(o, targets) for o in pool.outputs]
        self._in_idx, self._in_dim = in_idx, np.array(dims, dtype=np.int64)
        self._lo, self._inv_half = lo, inv_half
        self._enc, self._g, self._c = np.ascontiguousarray(enc.T), g, c  # (dmax, N)
        kp = np.ascontiguousarray(np.hstack(kp_rows))
        self._P = self.model.step_constants(kp, self.dt)
        try:
            self._precision_code = self.model.check_precision(self.precision, kp, self.dt)
        except ValueError as e:
            raise ControllerConfigError(str(e)) from None
        self.table = decoding.build_table([np.asarray(pl.decoders, dtype=float) for pl in pools],
                                          self.decode_mode)
        self._stream_torque = np.array(stream_torque, dtype=np.int64)
        self._delays = self.transport.delays()
        self.n_pools = P
        self.pool_layers = _pool_layers(pools, self.signals)
        self.n_layers = max(self.pool_layers, default=0)
        # inputs are (q..., f...): the leading names that are not forces are joint coordinates
        self._n_q = sum(1 for name in self.inputs if not name.startswith("f"))
        self._q_shape = (self.batch, self._n_q)
        self._f_shape = (self.batch, len(self.inputs) - self._n_q)
        self.pool_dims = tuple(dims)

    def _initial_states(self) -> tuple[np.ndarray, np.ndarray]:
        """(S, rng): every robot's runtime rows (the model's `runtime_rows`) and feed streams."""
        B, N, model = self.batch, self.n_neurons, self.model
        rows = model.runtime_rows
        S = np.zeros((len(rows), B, N))
        feed_rng = np.ones((B, N) if model.FEED.rng else (B, 1), dtype=np.uint64)
        ss = np.random.SeedSequence([self.seed, 1])
        for b, child in enumerate(ss.spawn(B)):
            rng = np.random.default_rng(child)
            for p in range(self.n_pools):
                sl = slice(self.pool_offsets[p], self.pool_offsets[p + 1])
                st, seeds = model.runtime_state(self.pool_sizes[p], rng)
                for r, name in enumerate(rows):
                    S[r, b, sl] = st[name]
                if seeds is not None:
                    feed_rng[b, sl] = seeds
        return S, feed_rng

    def reset(self) -> None:
        """Back to the initial state of this seed: same seed, same spikes after reset."""
        B, N, M = self.batch, self.n_neurons, self.table.n_streams
        P, dmax = self._in_idx.shape
        S, self._enc_rng = self._initial_states()
        self._S = _staggered(S, 0)
        self._D = _staggered(np.zeros((self.model.FEED.n_drive, B, N)), 2)
        self._s = np.zeros((B, P, dmax))
        self._spiked = _staggered(np.zeros((B, N)), 4)
        self._idx = _staggered(np.zeros((B, N), dtype=np.int64), 5)
        self._P = _staggered(self._P, 6)
        self._rng = decoding.seed_streams(self.seed, B)
        self._ring = np.zeros((B, self.transport.ring_length, M))
        self._play = np.zeros((B, M))
        self._xf = np.zeros((B, M))
        self._torque = np.zeros((B, self.n + len(self.signals)))
        self._torque_out = self._torque[:, : self.n]  # the torques, ahead of any signals
        self._raster = np.zeros((B, self.n_sub, N) if self.record else (1, 1, 1))
        n_in, n_sig = len(self.inputs), len(self.signals)
        self._u = np.zeros((B, n_in + n_sig))
        self.saturation_counts = np.zeros((B, P, dmax), dtype=np.int64)
        self.nan_counts = np.zeros((B, P, dmax), dtype=np.int64)
        self.bad_input_steps = np.zeros(B, dtype=np.int64)
        self.spike_counts = np.zeros(B)
        self.steps = 0
        self._k = 0
        t = self.table
        # the network as data: kernels.LAYOUT documents every field
        self.network = kernels.make_network(dict(
            inputs=dict(u=self._u, in_idx=self._in_idx, in_dim=self._in_dim, lo=self._lo,
                        inv_half_span=self._inv_half, s=self._s, sat=self.saturation_counts,
                        nan=self.nan_counts, bad_steps=self.bad_input_steps),
            neurons=dict(kind=type(self.model).KIND, precision=self._precision_code,
                         input_mode=kernels.INPUT_CODE[self.input_mode],
                         dt=self.dt, n_sub=self.n_sub, enc=self._enc,
                         pool_start=np.array(self.pool_offsets, dtype=np.int64), g=self._g,
                         c=self._c, S=self._S, D=self._D, P=self._P, rng=self._enc_rng,
                         spiked=self._spiked, idx=self._idx, spike_count=self.spike_counts,
                         record=self.record, raster=self._raster),
            decoder=dict(mode=t.mode, neuron_pool=t.neuron_pool, stream_start=t.stream_start,
                         n_out=t.n_out, weight=t.weight,
                         weight_t=np.ascontiguousarray(t.weight.T), mag=t.mag, rng=self._rng),
            transport=dict(ring=self._ring, delays=self._delays, play=self._play),
            filter=dict(a=self._a_filt, xf=self._xf, scale=t.scale, target=self._stream_torque,
                        out=self._torque),
            graph=dict(signal_from=np.arange(self.n, self.n + n_sig, dtype=np.int64),
                       signal_to=np.arange(n_in, n_in + n_sig, dtype=np.int64)),
        ))
        self._net = kernels.Net(self.network, 0, self.parallel)
        self._run_period = kernels.period_entry(self._net)

    @property
    def transport_step(self) -> int:
        """Neural steps the transport ring has advanced since reset (its slot index)."""
        return int(self._net.k)

    def advanced(self, periods: int) -> None:
        """Record that an outside loop (the engine's compiled backend, `spikeosc.engine.compiled`)
        ran `periods` control periods on `network` through `kernels.period_of_groups`, starting
        at `transport_step`."""
        self._k += periods * self.n_sub
        self._net.k = self._net.k + periods * self.n_sub
        self.steps += periods

    # ------------------------------------------------------------------------------ step
    def __call__(self, q: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Torques (B, n) after one control period with measured q (B, n) and desired f (B, 3)."""
        # C-contiguous float64 arrays of the right shapes go straight to the compiled entry
        # (`kernels.period_entry`, which trusts their type): at 5 x 256 LIF neurons the checks
        # below cost ~10 % of a control period
        if not (type(q) is np.ndarray and type(f) is np.ndarray and q.dtype is _F64
                and f.dtype is _F64 and q.shape == self._q_shape and f.shape == self._f_shape
                and q.flags.c_contiguous and f.flags.c_contiguous):
            q, f = self._checked_inputs(q, f)
        self._run_period(self._net, q, f)
        self._k += self.n_sub
        self.steps += 1
        return self._torque_out.copy()

    def _checked_inputs(self, q, f) -> tuple[np.ndarray, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=np.float64)
        f = np.ascontiguousarray(f, dtype=np.float64)
        if q.ndim == 1:
            q = q[None]
        if f.ndim == 1:
            f = f[None]
        if q.shape != self._q_shape or f.shape != self._f_shape:
            raise ControllerConfigError(
                f"q has shape {q.shape} and f {f.shape}; expected {self._q_shape} and {self._f_shape}")
        return q, f

    step = __call__

    def prime(self, q: np.ndarray, f: np.ndarray, duration: float | None = None) -> None:
        """Run a layered network on the robot's resting inputs before the loop starts.

        Each layer's signals start at zero and reach their values only after the layers below
        them have (a few filter time constants per hop); a network on a chip runs before the
        robot's brakes are released. Counters (saturation, spikes, steps) restart afterwards.
        One-layer networks (Neurobot) are left as they are.
        """
        if not self.signals:
            return
        if duration is None:
            duration = 5.0 * self.n_layers * (self.filter_tau + self.latency + self.control_period)
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        f = np.atleast_2d(np.asarray(f, dtype=np.float64))
        for _ in range(int(np.ceil(duration / self.control_period))):
            kernels.run_period(self._net, q, f)
        for a in (self.saturation_counts, self.nan_counts, self.bad_input_steps, self.spike_counts):
            a[...] = 0
        self._k = 0
        self.steps = 0

    # ------------------------------------------------------------------------------ readouts
    @property
    def time(self) -> float:
        return self._k * self.dt

    @property
    def input_saturation_fraction(self) -> float:
        """Fraction of (robot, control step) pairs with any input clipped or NaN-replaced."""
        return float(self.bad_input_steps.sum()) / (self.steps * self.batch) if self.steps else 0.0

    @property
    def signal_values(self) -> np.ndarray:
        """A layered network's decoded intermediate signals now, (B, n_signals), in raw units."""
        return self._torque[:, self.n:].copy()

    @property
    def stream_rates(self) -> np.ndarray:
        """Filtered output stream rates (B, M) [Hz], before the host's per-stream scale."""
        return self._xf.copy()

    def last_spikes(self, pool: int | None = None) -> np.ndarray:
        """Spike counts of the last control period, (B, n_sub, N_pool) (needs record=True)."""
        if not self.record:
            raise RuntimeError("construct the controller with record=True to keep spikes")
        if pool is None:
            return self._raster.copy()
        return self._raster[:, :, self.pool_offsets[pool] : self.pool_offsets[pool + 1]].copy()

    def mean_rate(self) -> np.ndarray:
        """Mean firing rate per robot since reset [Hz per neuron]."""
        t = self._k * self.dt
        return self.spike_counts / (self.n_neurons * t) if t > 0 else np.zeros(self.batch)

    def rates_decode(self, q: np.ndarray, f: np.ndarray, decode: str | None = None) -> np.ndarray:
        """Steady-state torques (B, n) from the neurons' rate curves, no spikes, no filter.

        decode: None uses the expected value of this controller's decoder mode (8-bit weights for
        quantized and probabilistic), "exact" the float decoders.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        f = np.atleast_2d(np.asarray(f, dtype=float))
        n_in = q.shape[1] + f.shape[1]
        u = np.concatenate([q, f, np.zeros((q.shape[0], len(self.signals)))], axis=1)
        table = self.table if decode is None else decoding.build_table(
            [np.asarray(pl.decoders, dtype=float) for pl in self.compiled.pools], decode)
        out = np.zeros((u.shape[0], self.n + len(self.signals)))
        order = sorted(range(self.n_pools), key=lambda p: self.pool_layers[p])
        for i, p in enumerate(order):
            pool = self.compiled.pools[p]
            if i > 0 and self.pool_layers[p] > self.pool_layers[order[i - 1]]:
                u[:, n_in:] = out[:, self.n:]  # every signal of the layers below is complete
            d = self.pool_dims[p]
            x = u[:, self._in_idx[p, :d]]
            x = np.where(np.isnan(x), 0.5 * (np.asarray(pool.lo) + np.asarray(pool.hi)), x)
            s = np.clip((x - self._lo[p, :d]) * self._inv_half[p, :d] - 1.0, -1.0, 1.0)
            model = self.compiled.neuron_model(p)
            rates = model.rates(model.drive(s @ np.asarray(pool.encoders).T, d), pool.params)
            sl = slice(self.pool_offsets[p], self.pool_offsets[p + 1])
            j0, nj = table.stream_start[p], table.n_out[p]
            w = table.weight[sl, :nj] * table.scale[j0 : j0 + nj]
            if table.mode == decoding.PROBABILISTIC:
                w = w * table.mag[sl, :nj] / 256.0
            y = rates @ w
            for k in range(nj):
                out[:, self._stream_torque[j0 + k]] += y[:, k]
        return out[:, : self.n]
