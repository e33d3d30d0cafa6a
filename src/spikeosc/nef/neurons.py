"""Neuron models: one description per model that the kernels, the compiler, the tuning and the
Nengo export all read.

`NeuronModel` is that description (Nengo's idea: a neuron type declares its state, its
steady-state `rates` and its dynamic `step`, and every simulator reads it). A model declares

  STATE          its state variables by name, in kernel row order; `state_init` draws them
  KERNEL_PARAMS  its per-neuron parameter arrays, in the step kernels' argument order
  FEED           how the runtime feeds it: `CURRENT` (the drive g (e.s) + c is the input current,
                 LIF) or `ENCODER_SPIKES` (the drive is a signed input spike rate that the encoder
                 FPGA turns into spikes at two synapses, the Neurogrid QIF); the feed's own state
                 (`FEED.state`, the encoder phases, and a per-neuron random stream) follows the
                 model's rows in the runtime
  rates          the steady state, `rates(u, params)` for drive u
  step           the dynamic step (numpy face; the kernels below are what it runs)
  step_constants the per-neuron constants of the runtime step at a fixed dt
  measure        measured tuning: the same dynamics on independent copies held at each point,
                 rates from exact spike times (`spikeosc.nef.tuning` says how)
  NENGO_TYPE     its Nengo counterpart (`nengo_args`, `NENGO_STATE` name the arguments and state)

and `KIND`, its branch number in the compiled kernels (`hold_drive`, `runtime_step`): the one
place where code differs per model. Adding a model is a class here, one branch in each of those
two functions and one line in `MODELS`.

``LIF`` -- the reference leaky integrate-and-fire neuron driven by a continuous current, as in
Nengo. Drive u = e.s (dimensionless, the encoder projection of the scaled input); the input
current is J = gain * u + bias (in units of the threshold current), and

    tau_rc dv/dt = J - v,   spike at v = 1, reset to 0, refractory for tau_ref,
    rate(J) = 1 / (tau_ref + tau_rc * log1p(1 / (J - 1)))   for J > 1, else 0.

Gains and biases follow from a maximum rate and an intercept per neuron (drawn uniformly).
x_reset for tau_ref. g_e, g_i are the conductances (in units of the leak) of the neuron's two
shared synapses. Each input spike adds a conductance pulse w * exp(-t/tau_syn) * (1/tau_syn)
whose time integral is w [s], so a steady input spike rate r [Hz] gives a mean conductance
g = w * r. The encoder FPGA sends the neuron spikes at rate |u| where the drive is

    u = r_max * (e.s) / sqrt(d)  [Hz]   (d: pool dimension, so |u| <= r_max on the cube [-1, 1]^d)

positive u to the excitatory synapse, negative u to the inhibitory one. Encoders are programmable;
every other parameter (x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref) is a per-neuron lognormal
mismatch draw and is fixed once sampled, as on silicon.

Closed-form steady state (`NeurogridQIF.rates`). With constant conductances the right-hand side
is still quadratic in x. Completing the square with b = 1 + g_e + g_i, c = x0 + g_e e_e + g_i e_i
and y = x - b gives

    tau_m dy/dt = (y^2 + 2 D) / 2,        D = c - b^2 / 2.

The time T to go from the reset y_r = x_reset - b to the threshold y_t = x_th - b is

    D > 0 (no fixed point), a = sqrt(2 D):    T = tau_m (2/a) [atan(y_t/a) - atan(y_r/a)]
    D = 0:                                    T = tau_m  2  [1/y_r - 1/y_t]         (y_r > 0)
    D < 0, k = sqrt(-2 D), y_r > k:           T = tau_m (2/k) [atanh(k/y_r) - atanh(k/y_t)]
    D < 0, y_r <= k:                          the voltage settles at a fixed point, no spikes

and the rate is 1 / (tau_ref + T). `rates` uses the mean conductances g = w * r; the measured
rates (spiking input, fluctuating conductances) differ from it, which is why measured tuning is
the default for this model. The step kernel integrates the same closed form over each step
(conductances held for the step; the flow is a Moebius map evaluated with a Pade approximant of
tan, relative error below 1.2e-6), so its spike times do not depend on dt beyond the conductance
sampling and the one-spike-per-step limit (keep dt <= tau_ref): decoders fit at dt = 0.5 ms
score the same at 0.25 and 0.1 ms (benchmarks/bench_encoders.py --robustness).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit, prange

from spikeosc.signal.encoding import (POISSON, poisson_draw, uniform_draw, encode_step, encoder_state,
                                      mode_code, split_drive)


# ------------------------------------------------------------------------------------------ base
@dataclass(frozen=True)
class Feed:
    """How the runtime turns a neuron's drive u = g (e.s) + c into the model's step input.

    name     what the step takes
    state    float state of the feed per neuron, kernel rows after the model's `STATE`
    rng      whether the feed keeps a per-neuron uint64 random stream (Poisson input spikes)
    n_drive  rows of per-robot drive scratch the runtime step uses (row 0 is the held drive)
    """

    name: str
    state: tuple[str, ...] = ()
    rng: bool = False
    n_drive: int = 1


# the drive is the input current J, stepped directly
CURRENT = Feed("current")
# the drive is a signed rate [Hz]; the encoder FPGA (`spikeosc.signal.encoding`) sends spikes to
# the excitatory (u > 0) or inhibitory (u < 0) synapse. Drive rows: 0 u, 1-2 the two input
# rates, 3-4 the step's input spike counts, 5-7 `qif_block`'s scratch (5-9 `qif_block_fast`'s)
ENCODER_SPIKES = Feed("encoder spikes", state=("phase_exc", "phase_inh"), rng=True, n_drive=10)


class NeuronModel:
    """The description of a neuron model; see the module docstring for what each part means.

    Subclasses are frozen dataclasses whose fields are the model's scalar settings (`config`).
    """

    name: str
    KIND: int
    STATE: tuple[str, ...]
    KERNEL_PARAMS: tuple[str, ...]
    FEED: Feed = CURRENT
    NENGO_TYPE: str
    NENGO_STATE: dict
    NENGO_DT: float  # a Simulator step the Nengo counterpart runs this model well at [s]
    NENGO_DT_NOTE: str  # why, for the exported script's header

    # the runtime step's arithmetic: "exact" (bitwise the model's NEF kernel) and any faster
    # variants the model offers with a stated tolerance (docs/precision.md)
    PRECISIONS: tuple[str, ...] = ("exact",)

    def config(self) -> dict:
        return asdict(self)

    def check_precision(self, precision: str, kernel_params: np.ndarray, dt: float) -> int:
        """The runtime's code for `precision` (its index in `PRECISIONS`); ValueError if this
        model has no such step or its bounds do not hold at dt."""
        if precision not in self.PRECISIONS:
            raise ValueError(f"precision {precision!r} is not available for the {self.name} neuron "
                             f"(it has {', '.join(self.PRECISIONS)})")
        return self.PRECISIONS.index(precision)

    def drive(self, es: np.ndarray, d: int) -> np.ndarray:
        """Drive u from the encoder projection e.s of a d-dim pool."""
        return np.asarray(es, dtype=float)

    def step_input(self, u: np.ndarray, params: dict[str, np.ndarray]) -> np.ndarray:
        """What the runtime holds for the step each control period, from the drive u: the input
        current for a `CURRENT` feed, the drive itself (a rate) for `ENCODER_SPIKES`."""
        return np.asarray(u, dtype=float)

    def kernel_params(self, params: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        return tuple(np.ascontiguousarray(params[k], dtype=np.float64) for k in self.KERNEL_PARAMS)

    def runtime_state(self, n: int, rng: np.random.Generator) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        """Initial runtime rows (`STATE` then `FEED.state`, by name) and the feed's random
        streams (None without), drawn from rng in that order."""
        rows = dict(self.state_init(n, rng))
        seeds = None
        if self.FEED.state or self.FEED.rng:
            es = encoder_state(n, rng)
            rows.update({k: es[k] for k in self.FEED.state})
            seeds = es["rng_state"] if self.FEED.rng else None
        return rows, seeds

    @property
    def runtime_rows(self) -> tuple[str, ...]:
        return tuple(self.STATE) + tuple(self.FEED.state)


# ------------------------------------------------------------------------------------------ LIF


@njit(cache=True, fastmath=False, nogil=True)
def lif_step(v, refr, J, tau_rc, tau_ref, dt, spiked):
    """Advance one LIF pool by dt, in place.

    lif_step(v, refr, J, tau_rc, tau_ref, dt, spiked)
      v       (N,) float64  membrane voltage (threshold 1, reset 0), updated
      refr    (N,) float64  refractory time left [s], updated
      J       (N,) float64  input current (threshold units), J = gain * (e.s) + bias
      tau_rc  (N,) float64  membrane time constant [s]
      tau_ref (N,) float64  refractory period [s]
      dt      float         step [s]
      spiked  (N,) float64  out: spikes emitted in this step (0 or 1)

    The voltage relaxes exactly towards J over the non-refractory part of the step; the spike
    time is interpolated inside the step so the refractory period carries over correctly.
    """
    for i in range(v.shape[0]):
        t = dt - refr[i]
        if t > dt:
            t = dt
        if t < 0.0:
            t = 0.0
        refr[i] -= dt
        if refr[i] < 0.0:
            refr[i] = 0.0
        vi = v[i]
        vn = J[i] + (vi - J[i]) * math.exp(-t / tau_rc[i])
        spiked[i] = 0.0
        if vn >= 1.0:
            # time since the crossing, from the exact exponential trajectory
            r = (J[i] - 1.0) / (J[i] - vi)
            t_after = t + tau_rc[i] * math.log(r) if r > 0.0 else 0.0
            if t_after < 0.0:
                t_after = 0.0
            spiked[i] = 1.0
            vn = 0.0
            refr[i] = tau_ref[i] - t_after
            if refr[i] < 0.0:
                refr[i] = 0.0
        elif vn < 0.0:
            vn = 0.0
        v[i] = vn



@njit(cache=True)
def _decay(dt, tau):
    # numba's exp, not Python's: the two may differ in the last bit, and equality is the point
    out = np.empty_like(tau)
    for i in range(tau.shape[0]):
        out[i] = math.exp(-dt / tau[i])
    return out


@njit(cache=True, nogil=True, inline="always")
def lif_step_fast(v, refr, J, tau_rc, tau_ref, decay, dt, spiked, idx):
    """`lif_step` with decay = exp(-dt/tau_rc) precomputed (`LIF.step_constants`); same
    arguments otherwise. The runtime's LIF step: bitwise `lif_step`'s spikes and states.

    Also lists the neurons that spiked in idx[:count] and returns count, so the decoder visits
    only those instead of scanning every neuron.

    Two passes, because most neurons on most steps only decay toward J: the first does that
    branch-free for every neuron (so it vectorizes) and marks the "special" ones -- refractory
    or crossing threshold -- in idx; the second runs `lif_step`'s full arithmetic on those
    alone, in index order (the decoder's random draws follow that order). A special neuron's
    state is left untouched by the first pass, so both passes together compute exactly what
    the one-pass loop did. idx doubles as the mark array: pass two writes idx[count] with
    count <= i only after reading mark i.
    """
    n = v.shape[0]
    for i in range(n):
        vi = v[i]
        Ji = J[i]
        vn = Ji + (vi - Ji) * decay[i]
        special = (refr[i] > 0.0) | (vn >= 1.0)
        vc = vn if vn >= 0.0 else 0.0
        v[i] = vi if special else vc
        spiked[i] = 0.0
        idx[i] = 1 if special else 0
    count = 0
    for i in range(n):
        if idx[i] == 0:
            continue
        vi = v[i]
        Ji = J[i]
        if refr[i] <= 0.0:
            t = dt
            vn = Ji + (vi - Ji) * decay[i]
        elif refr[i] >= dt:
            # refractory all step: t = 0, exp(0) = 1 exactly, same arithmetic without the exp
            t = 0.0
            refr[i] -= dt
            vn = Ji + (vi - Ji)
        else:
            t = dt - refr[i]
            if t < 0.0:
                t = 0.0
            refr[i] -= dt
            if refr[i] < 0.0:
                refr[i] = 0.0
            vn = Ji + (vi - Ji) * math.exp(-t / tau_rc[i])
        if vn >= 1.0:
            r = (Ji - 1.0) / (Ji - vi)
            t_after = t + tau_rc[i] * math.log(r) if r > 0.0 else 0.0
            if t_after < 0.0:
                t_after = 0.0
            spiked[i] = 1.0
            idx[count] = i
            count += 1
            vn = 0.0
            refr[i] = tau_ref[i] - t_after
            if refr[i] < 0.0:
                refr[i] = 0.0
        elif vn < 0.0:
            vn = 0.0
        v[i] = vn
    return count


# Bounds of the fast LIF step's polynomials (see `lif_step_vec`): valid while dt <= tau_rc / 8.
FAST_LIF_MAX_DT_OVER_TAU = 0.125


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _exp_short(x):
    """exp(x) for -1/8 <= x <= 0: Taylor to degree 7, relative error < 1.7e-12
    (x^8 / 8! / exp(x))."""
    return 1.0 + x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (
        1.0 / 120.0 + x * (1.0 / 720.0 + x * (1.0 / 5040.0)))))))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _log_ratio(z):
    """log((1 + z) / (1 - z)) = 2 atanh(z) for |z| <= tanh(1/16) = 0.0624: the series to z^9,
    absolute error < 2 |z|^11 / 11 / (1 - z^2) < 1.1e-14."""
    z2 = z * z
    return 2.0 * z * (1.0 + z2 * (1.0 / 3.0 + z2 * (1.0 / 5.0 + z2 * (1.0 / 7.0 + z2 * (1.0 / 9.0)))))


@njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def lif_step_vec(v, refr, J, tau_rc, tau_ref, decay, inv_tau, dt, spiked, idx, list_spikes):
    """The runtime's fast LIF step (precision "fast"): `lif_step`'s arithmetic in one branch-free
    pass that LLVM vectorizes, libm's exp and log replaced by short polynomials; arguments as in
    `lif_step_fast`, plus inv_tau = 1 / tau_rc and list_spikes (fill idx, or only count).
    Needs dt <= tau_rc / 8 (`FAST_LIF_MAX_DT_OVER_TAU`, checked by `LIF.check_precision`).
    Compiled with fused multiply-adds (fastmath "contract", nothing else: no reassociation, so
    NaN and the selects keep their meaning); returns the number of spikes.

    Per neuron, every branch computed and the result selected:
      1. t = the non-refractory part of the step, clamp(dt - refr, 0, dt); refr -= dt (>= 0);
      2. the decay over t: decay (exactly `lif_step_fast`'s) for a free neuron, else
         exp(-t / tau_rc) by `_exp_short` (-t / tau_rc in [-1/8, 0]);
      3. vn = J + (v - J) decay_t; a spike if vn >= 1;
      4. the crossing: lif_step's t_after = t + tau_rc log((J - 1) / (J - v)) with the ratio
         written (1 + z) / (1 - z), z = (v - 1) / (2 J - 1 - v), so one division and
         `_log_ratio` (for a spike, log of the ratio lies in [-t / tau_rc, 0], |z| <=
         tanh(1/16)); refr = max(tau_ref - max(t_after, 0), 0), v = 0;
      5. otherwise v = max(vn, 0).
    Then, with list_spikes, idx[:count] lists the spiking neurons in index order (the
    probabilistic decoder's draws follow it).

    Error against `lif_step_fast` (which is bitwise `lif_step`): the polynomials' bounds (exp
    relative 1.7e-12, log absolute 1.1e-14, so spike times within 1.1e-14 tau_rc + 1.7e-12 t)
    plus a few ulps of rounding (fused multiply-adds) per step. A spike moves to the neighbouring
    step only when the exact crossing lies that close to a step boundary; docs/precision.md
    gives the measured effect on real networks.
    """
    n = v.shape[0]
    count = 0
    for i in range(n):
        r0 = refr[i]
        vi = v[i]
        Ji = J[i]
        t = dt - r0
        t = t if t < dt else dt
        t = t if t > 0.0 else 0.0
        rn = r0 - dt
        rn = rn if rn > 0.0 else 0.0
        e = decay[i] if r0 <= 0.0 else _exp_short(-t * inv_tau[i])
        vn = Ji + (vi - Ji) * e
        spk = vn >= 1.0
        ta = t + tau_rc[i] * _log_ratio((vi - 1.0) / (2.0 * Ji - 1.0 - vi))
        ta = ta if ta > 0.0 else 0.0
        rs = tau_ref[i] - ta
        rs = rs if rs > 0.0 else 0.0
        vc = vn if vn >= 0.0 else 0.0
        v[i] = 0.0 if spk else vc
        refr[i] = rs if spk else rn
        spiked[i] = 1.0 if spk else 0.0
        count += 1 if spk else 0
    if list_spikes:
        k = 0
        for i in range(n):  # branch-free compaction: idx[k] is overwritten until a spike keeps it
            idx[k] = i
            k += spiked[i] > 0.0
    return count


@njit(cache=True, inline="always")
def _splitmix(z):
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    if z == np.uint64(0):
        z = np.uint64(1)
    return z


@njit(cache=True, inline="always")
def _interval_rate(n, t_first, t_last, t_before, t_end, t_window):
    """Rate [Hz] of one measured copy (`spikeosc.nef.tuning`, step 3): n spikes in the window
    (t_end - t_window, t_end], the first and last at t_first, t_last; t_before is the spike (or
    the reset at t = 0) before the window's first spike."""
    if n == 0:
        return 0.0
    isi = (t_last - t_first) / (n - 1) if n >= 2 else t_first - t_before
    if t_end - t_last > isi:
        return n / t_window
    return 1.0 / isi


@njit(cache=True, inline="always")
def _note_spike(i, ts, k, n_settle, cnt, t_first, t_last, t_prev):
    """Book a spike of copy i at time ts [s] of step k (spike-time rate bookkeeping)."""
    if k < n_settle:
        t_prev[i] = ts
        return
    if cnt[i] == 0:
        t_first[i] = ts
    t_last[i] = ts
    cnt[i] += 1


# a current below threshold by more than rounding: v relaxes towards it from the reset (0) and
# stays below it, so the copy never spikes (`_measure_lif`)
_LIF_SILENT_J = 1.0 - 1e-9


@njit(cache=True, parallel=True, nogil=True)
def _measure_lif(J, tau_rc, tau_ref, dt, n_settle, n_count, seed, out, prune=True):
    """Measured rates into out (M, N) at currents J (M, N). With `prune`, copies whose current
    stays below threshold (`_LIF_SILENT_J`) get rate 0 and are not stepped; the others run
    packed, each on its own, so every rate is the same bits as without."""
    M, N = J.shape
    t_end = (n_settle + n_count) * dt
    for m in prange(M):
        live = np.empty(N, dtype=np.int64)
        n = 0
        for i in range(N):
            if prune and J[m, i] < _LIF_SILENT_J:
                out[m, i] = 0.0
            else:
                live[n] = i
                n += 1
        c_J, c_tau_rc, c_tau_ref = np.empty(n), np.empty(n), np.empty(n)
        for j in range(n):
            i = live[j]
            c_J[j], c_tau_rc[j], c_tau_ref[j] = J[m, i], tau_rc[i], tau_ref[i]
        v = np.zeros(n)
        refr = c_tau_ref.copy()  # the state just after a spike at t = 0
        spk = np.zeros(n)
        cnt = np.zeros(n, dtype=np.int64)
        t_first = np.zeros(n)
        t_last = np.zeros(n)
        t_prev = np.zeros(n)
        for k in range(n_settle + n_count):
            lif_step(v, refr, c_J, c_tau_rc, c_tau_ref, dt, spk)
            for j in range(n):
                if spk[j] > 0.0:
                    # lif_step leaves refr = tau_ref - (time since the crossing), clipped at 0
                    _note_spike(j, (k + 1) * dt - c_tau_ref[j] + refr[j], k, n_settle, cnt,
                                t_first, t_last, t_prev)
        for j in range(n):
            out[m, live[j]] = _interval_rate(cnt[j], t_first[j], t_last[j], t_prev[j], t_end,
                                             n_count * dt)


@dataclass(frozen=True)
class LIF(NeuronModel):
    """Leaky integrate-and-fire reference neuron (continuous current input, as in Nengo).

    tau_rc   membrane time constant [s], default 20 ms
    tau_ref  refractory period [s], default 2 ms
    max_rates  (lo, hi) uniform range of the rate at drive u = 1 [Hz], default 200-400 Hz
    intercepts (lo, hi) uniform range of the drive u at which the neuron starts firing [1]
    """

    tau_rc: float = 0.02
    tau_ref: float = 0.002
    max_rates: tuple[float, float] = (200.0, 400.0)
    intercepts: tuple[float, float] = (-1.0, 0.9)
    name: str = "lif"

    KIND = 0
    PRECISIONS = ("exact", "fast")  # fast: `lif_step_vec`
    STATE = ("v", "refr")  # voltage (threshold 1, reset 0) [1], refractory time left [s]
    KERNEL_PARAMS = ("tau_rc", "tau_ref")
    FEED = CURRENT
    STEP_INPUTS = ("J",)  # `step(state, J, params, dt)`
    NENGO_TYPE = "LIF"
    NENGO_STATE = {"v": "voltage", "refr": "refractory_time"}
    NENGO_DT = 1e-3
    NENGO_DT_NOTE = "any (nengo.LIF is exact per step); 1 ms as in abr_control"

    def config(self) -> dict:
        d = asdict(self)
        d["max_rates"] = list(self.max_rates)
        d["intercepts"] = list(self.intercepts)
        return d

    def drive(self, es: np.ndarray, d: int) -> np.ndarray:
        """Drive u from the encoder projection e.s: the LIF takes u = e.s directly."""
        return np.asarray(es, dtype=float)

    def gain_bias(self, max_rates: np.ndarray, intercepts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gain and bias giving rate `max_rates` at u = 1 and threshold J = 1 at u = intercept."""
        max_rates = np.asarray(max_rates, dtype=float)
        intercepts = np.asarray(intercepts, dtype=float)
        if np.any(max_rates * self.tau_ref >= 1.0):
            raise ValueError(f"max rate must stay below 1/tau_ref = {1 / self.tau_ref:g} Hz")
        j_max = 1.0 / (1.0 - np.exp((self.tau_ref - 1.0 / max_rates) / self.tau_rc))
        gain = (j_max - 1.0) / (1.0 - intercepts)
        bias = 1.0 - gain * intercepts
        return gain, bias

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        mr = rng.uniform(*self.max_rates, size=n)
        ic = rng.uniform(*self.intercepts, size=n)
        gain, bias = self.gain_bias(mr, ic)
        return {
            "gain": gain,
            "bias": bias,
            "max_rate": mr,
            "intercept": ic,
            "tau_rc": np.full(n, self.tau_rc),
            "tau_ref": np.full(n, self.tau_ref),
        }

    def rates_from_current(self, J: np.ndarray, tau_rc, tau_ref) -> np.ndarray:
        J = np.asarray(J, dtype=float)
        out = np.zeros_like(J)
        on = J > 1.0
        tr = np.broadcast_to(tau_rc, J.shape)[on]
        tf = np.broadcast_to(tau_ref, J.shape)[on]
        out[on] = 1.0 / (tf + tr * np.log1p(1.0 / (J[on] - 1.0)))
        return out

    def current(self, u: np.ndarray, params: dict[str, np.ndarray]) -> np.ndarray:
        return params["gain"] * np.asarray(u, dtype=float) + params["bias"]

    def step_input(self, u: np.ndarray, params: dict[str, np.ndarray]) -> np.ndarray:
        return self.current(u, params)

    def rates(self, u: np.ndarray, params: dict[str, np.ndarray]) -> np.ndarray:
        """Steady-state rate [Hz] for drive u of shape (..., N)."""
        return self.rates_from_current(self.current(u, params), params["tau_rc"], params["tau_ref"])

    def state_init(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        # random initial voltages avoid a synchronous first volley that would bias short counts
        return {"v": rng.uniform(0.0, 1.0, size=n), "refr": np.zeros(n)}

    def step_constants(self, kernel_params: np.ndarray, dt: float) -> np.ndarray:
        """(4, N) rows of `lif_step_fast` / `lif_step_vec`: tau_rc, tau_ref, the free-running
        decay exp(-dt/tau_rc), and 1/tau_rc (the fast step's)."""
        tau_rc, tau_ref = kernel_params[0], kernel_params[1]
        decay = _decay(float(dt), np.ascontiguousarray(tau_rc))
        return np.ascontiguousarray(np.vstack([tau_rc, tau_ref, decay, 1.0 / tau_rc]))

    def check_precision(self, precision: str, kernel_params: np.ndarray, dt: float) -> int:
        code = super().check_precision(precision, kernel_params, dt)
        worst = float(dt / np.min(kernel_params[0]))
        if precision == "fast" and worst > FAST_LIF_MAX_DT_OVER_TAU:
            raise ValueError(f"precision 'fast' needs dt <= tau_rc / 8 (its polynomials' range); "
                             f"dt / tau_rc = {worst:g}")
        return code

    def measure(self, U, params, dt, n_settle, n_count, mode, seed, out, prune=True) -> None:
        """Measured rates into out (P, N) at drives U (P, N), from exact spike times (exact
        intervals where tau_ref >= dt; with a shorter one, lif_step clips refr at 0 and a spike
        is timed to within a step). mode and seed are unused: a current feed from reset is
        deterministic. `prune` skips the copies below threshold (same rates, see `_measure_lif`)."""
        J = np.ascontiguousarray(self.current(U, params))
        _measure_lif(J, *self.kernel_params(params), float(dt), n_settle, n_count, seed, out,
                     bool(prune))

    def nengo_args(self, params: dict[str, np.ndarray]) -> dict:
        """nengo.LIF's arguments: one tau_rc and tau_ref per ensemble."""
        out = {}
        for k in self.KERNEL_PARAMS:
            v = np.asarray(params[k], dtype=float)
            if np.ptp(v) > 1e-12 * abs(v[0]):
                raise ValueError(f"per-neuron {k} values; nengo.LIF takes one per ensemble")
            out[k] = float(v[0])
        return out

    def step(self, state: dict[str, np.ndarray], J: np.ndarray, params: dict[str, np.ndarray], dt: float) -> np.ndarray:
        """Numpy face of `lif_step` for one pool: updates `state` in place, returns spikes (N,)."""
        spiked = np.zeros(state["v"].shape[0])
        lif_step(state["v"], state["refr"], np.ascontiguousarray(J, dtype=np.float64),
                 *self.kernel_params(params), float(dt), spiked)
        return spiked



# ------------------------------------------------------------------------------------------ QIF


@njit(cache=True, inline="always")
def _qif_time_to_threshold(y, yt, D, tau):
    """Time for tau dy/dt = (y^2 + 2D)/2 to go from y to yt (> y); inf if it never gets there."""
    if D > 1e-12:
        a = math.sqrt(2.0 * D)
        return tau * (2.0 / a) * (math.atan(yt / a) - math.atan(y / a))
    if D < -1e-12:
        k = math.sqrt(-2.0 * D)
        if y <= k:
            return math.inf
        return tau * (2.0 / k) * (math.atanh(k / y) - math.atanh(k / yt))
    if y <= 0.0:
        return math.inf
    return tau * 2.0 * (1.0 / y - 1.0 / yt)


@njit(cache=True, inline="always")
def _qif_advance(y, D, t, tau):
    """y after time t of tau dy/dt = (y^2 + 2D)/2, for t shorter than the time to blow up."""
    h = t / (2.0 * tau)
    if D > 1e-12:
        a = math.sqrt(2.0 * D)
        return a * math.tan(math.atan(y / a) + a * h)
    if D < -1e-12:
        k = math.sqrt(-2.0 * D)
        if y == k or y == -k:
            return y
        if abs(y) < k:
            return -k * math.tanh(math.atanh(-y / k) + k * h)
        return -k / math.tanh(math.atanh(-k / y) + k * h)
    den = 1.0 - y * h
    return y / den


_POLE = 2.4674011002723395  # (pi/2)^2, the first pole of tan(sqrt(w)) / sqrt(w)


@njit(cache=True, inline="always")
def _qif_step_start(r, xo, xr, g_e, g_i, x0, e_e, e_i, dt):
    """One neuron's step setup from its refractory time r, voltage xo, reset xr and the step's
    conductances: (the refractory time served this step tr, the free time t = dt - tr, the
    shift b, the discriminant D, the shifted start y). Both loops of `qif_block` call this, so a
    special neuron's redo starts from the very bits of the first pass."""
    tr = r if r < dt else dt
    t = dt - tr
    xs = xr if r > 0.0 else xo
    b = 1.0 + g_e + g_i
    D = x0 + g_e * e_e + g_i * e_i - 0.5 * b * b
    return tr, t, b, D, xs - b


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _qif_pass_one(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, x_reset,
                  x_th, dt, spiked, s_y):
    """Steps 1 and 2 of `qif_block` (shared by `qif_block_fast`): the branch-free pass over every
    neuron and the list of the special ones in s_y.view(np.int64)[:count]; returns count."""
    n = x.shape[0]
    special = 0
    for i in range(n):  # 1.
        # A conductance that gets no input spikes decays geometrically into subnormal floats
        # after a few seconds, and subnormal arithmetic made the step 4x slower (0.15 -> 0.6 ms
        # for the FR3 network after 3 s). Below 1e-200 it is flushed to zero: added to the O(1)
        # terms it multiplies, it changes no bit of any result.
        # Every load comes before every store, and each operand is loaded before any select:
        #  - `x_reset[i] if r > 0.0 else x[i]` compiled to one load through a selected pointer,
        #    an indirect access that kept LLVM from vectorizing this loop (vectorizing also
        #    needs the caller's error_model="numpy": an inlined block takes its caller's model,
        #    and Python's checks every division for zero);
        #  - the runtime's state rows sit a multiple of 4 KiB apart (S is (rows, B, N)), so a
        #    load issued after a store to another row at the same index waits on a false
        #    dependency (4K aliasing): stores first made the in-kernel step ~25 % slower.
        r = refr[i]
        xr = x_reset[i]
        xo = x[i]
        g_e = ge[i] * ae[i] + n_exc[i] * je[i]
        g_i = gi[i] * ai[i] + n_inh[i] * ji[i]
        g_e = g_e * (g_e > 1e-200)
        g_i = g_i * (g_i > 1e-200)
        tr, t, b, D, y = _qif_step_start(r, xo, xr, g_e, g_i, x0[i], e_e[i], e_i[i], dt)
        h = t * inv2tau[i]
        xt = x_th[i]
        w = 2.0 * D * h * h
        hp = h * (135135.0 + w * (-17325.0 + w * (378.0 - w)))
        q = 135135.0 + w * (-62370.0 + w * (3150.0 - 28.0 * w))
        num = y * q + 2.0 * D * hp
        den = q - y * hp
        odd = (w >= _POLE) | (w <= -9.0) | (den <= 0.0) | (num >= (xt - b) * den)
        xn = (num / den + b) if t > 0.0 else xr
        ge[i] = g_e
        gi[i] = g_i
        x[i] = xo if odd else xn
        refr[i] = r if odd else r - tr
        spiked[i] = 1.0 if odd else 0.0
        special += 1 if odd else 0
    if special == 0:
        return 0
    listed = s_y.view(np.int64)  # 2.
    cnt = 0
    for i in range(n):
        listed[cnt] = i
        cnt += spiked[i] > 0.0
    return cnt


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _qif_redo(i, x, ge, gi, refr, x0, e_e, e_i, inv2tau, tau_m, tau_ref, x_reset, x_th, dt,
              spiked):
    """Step 3 of `qif_block` for special neuron i (left untouched by step 1): the tanh form
    deep in inhibition, else the exact crossing time, the reset and the refractory period."""
    r = refr[i]
    tr, t, b, D, y = _qif_step_start(r, x[i], x_reset[i], ge[i], gi[i], x0[i], e_e[i],
                                     e_i[i], dt)
    refr[i] = r - tr
    yt = x_th[i] - b
    h = t * inv2tau[i]
    if 2.0 * D * h * h <= -9.0:
        kk = math.sqrt(-2.0 * D)
        hp = math.tanh(kk * h) / kk
        num = y + 2.0 * D * hp
        den = 1.0 - y * hp
        if den > 0.0 and num < yt * den:
            x[i] = num / den + b
            spiked[i] = 0.0
            return
    t_hit = _qif_time_to_threshold(y, yt, D, tau_m[i])
    if t_hit > t:
        t_hit = t
    x[i] = x_reset[i]
    left = tau_ref[i] - (t - t_hit)
    refr[i] = left if left > 0.0 else 0.0


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def qif_block(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
              tau_ref, x_reset, x_th, dt, spiked, s_y, s_D, s_t):
    """The QIF pool update with the per-neuron step constants precomputed (for a fixed dt).

    qif_block(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
              tau_ref, x_reset, x_th, dt, spiked, s_y, s_D, s_t) -> n_special, the number of
              special neurons
      ae, ai   exp(-dt / tau_e), exp(-dt / tau_i)
      je, ji   w_e (1 - ae) / dt, w_i (1 - ai) / dt: conductance jump per input spike
      inv2tau  1 / (2 tau_m)
      s_y, s_D, s_t   (N,) float64 scratch; on return s_y.view(np.int64)[:n_special] lists the
                      special neurons in index order (`runtime_step` finds the spikes there)
    Other arguments as in `qif_step`. `qif_step` and the tuning measurement both run this, so
    tuning and runtime share the dynamics bit for bit.

    The flow of tau dy/dt = (y^2 + 2D)/2 over time t is the Moebius map
      y -> (y + 2D phi) / (1 - y phi),  phi = tan(sqrt(2D) h) / sqrt(2D),  h = t / (2 tau)
    for either sign of D (tanh for D < 0). phi = hP(w)/Q(w) is the [7/6] Pade approximant of
    tan, a function of w = 2D h^2 alone: no sqrt, no transcendental, relative error < 1.2e-6
    for -9 < w < (pi/2)^2 (tests check it against tan/tanh). With it the map is
    (yQ + 2D hP) / (Q - y hP), Q > 0 below the pole, so the spike test needs no division. A
    spike is a pole (Q - y hP <= 0, or w past the first pole of tan) or reaching y_t; only then
    is the exact crossing time computed.

    Steps:
      1. every neuron, branch-free so LLVM vectorizes it: the conductances decay and take the
         step's input spikes; the Pade map advances the voltage. A "special" neuron -- one that
         spikes, or sits so deep in inhibition (w <= -9) that the Pade form is not used -- keeps
         its voltage and refractory time for step 3 and is marked in spiked;
      2. the special neurons are listed in index order (a branch-free compaction: scanning for
         them with a branch per neuron cost more than their whole exact redo);
      3. each listed neuron is redone from the same start (`_qif_step_start`): the tanh form
         deep in inhibition, else the exact crossing time, the reset and the refractory period.
    """
    cnt = _qif_pass_one(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau,
                        x_reset, x_th, dt, spiked, s_y)
    special = cnt
    listed = s_y.view(np.int64)
    for k in range(cnt):  # 3.
        _qif_redo(listed[k], x, ge, gi, refr, x0, e_e, e_i, inv2tau, tau_m, tau_ref, x_reset,
                  x_th, dt, spiked)
    return special


# ------------------------------------------------------------------- the fast QIF step (precision "fast")
_TAN_PI_8 = 0.41421356237309503  # tan(pi / 8) = sqrt(2) - 1
_PI = 3.141592653589793
_PI_4 = 0.7853981633974483
_PI_2 = 1.5707963267948966


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _odd_series(w):
    """F(w) = sum over n = 0..18 of (-w)^n / (2n + 1), so that atan(z) = z F(z^2) and
    atanh(z) = z F(-z^2). For |w| <= tan(pi/8)^2 = 0.1716 the truncation is below
    |w|^19 / 39 / (1 - |w|) < 8.9e-17 relative (of atan(z) / z >= 0.948, atanh(z) / z >= 1)."""
    p = 1.0 / 37.0
    p = -1.0 / 35.0 + w * p
    p = 1.0 / 33.0 + w * p
    p = -1.0 / 31.0 + w * p
    p = 1.0 / 29.0 + w * p
    p = -1.0 / 27.0 + w * p
    p = 1.0 / 25.0 + w * p
    p = -1.0 / 23.0 + w * p
    p = 1.0 / 21.0 + w * p
    p = -1.0 / 19.0 + w * p
    p = 1.0 / 17.0 + w * p
    p = -1.0 / 15.0 + w * p
    p = 1.0 / 13.0 + w * p
    p = -1.0 / 11.0 + w * p
    p = 1.0 / 9.0 + w * p
    p = -1.0 / 7.0 + w * p
    p = 1.0 / 5.0 + w * p
    p = -1.0 / 3.0 + w * p
    p = 1.0 + w * p
    return p


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _qif_time_fast(y, yt, D, w):
    """`_qif_time_to_threshold(y, yt, D, tau) / (2 tau)` without libm (one sqrt, four divisions,
    one polynomial, branch-free), and whether it applies (ok): else the caller takes the exact
    one. w = 2 D h^2, the step's Pade argument, marks deep inhibition.

    With s = 2D, a = sqrt(|s|), u = a (yt - y) and v = y yt + s, the two arctangents' (or
    area tangents') difference is one:
      D > 0:  atan(yt/a) - atan(y/a) = atan2(u, v), in (0, pi) since u > 0; reduced to
              z = min(u, |v|) / max(u, |v|) in [0, 1], then z -> (z - 1) / (z + 1) above
              tan(pi/8), so the series runs on |z| <= tan(pi/8): atan(z) = z F(z^2);
      D < 0:  atanh(k/y) - atanh(k/yt) = atanh(u / v) (k = a; 0 < u < v when y > k), taken
              as z F(-z^2) for z = u / v <= tan(pi/8) only;
    T / (2 tau) = angle / a. Relative error: the series' < 8.9e-17 plus a few ulps of rounding.
    Not ok (the caller's exact fallback): |D| <= 1e-12, yt <= y, and for D < 0 y <= k (no
    crossing), u / v > tan(pi/8) (atanh near its pole) or w <= -9 (deep inhibition)."""
    s = 2.0 * D
    a = math.sqrt(abs(s))
    du = yt - y
    u = a * du
    v = y * yt + s
    av = abs(v)
    swap = u > av
    mn = av if swap else u
    mx = u if swap else av
    z = mn / mx
    big = z > _TAN_PI_8
    z = (z - 1.0) / (z + 1.0) if big else z
    zh = u / v
    pos = D > 0.0
    za = z if pos else zh
    zz = za * za
    f = za * _odd_series(zz if pos else -zz)
    at = f + _PI_4 if big else f
    at = _PI_2 - at if swap else at
    at = _PI - at if v < 0.0 else at
    ang = at if pos else f
    g = ang / a
    ok = (du > 0.0) & ((D > 1e-12) | ((D < -1e-12) & (y > a) & (zh <= _TAN_PI_8) & (w > -9.0)))
    return g, ok


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _qif_fast_redo(cnt, x, ge, gi, refr, x0, e_e, e_i, inv2tau, tau_m, tau_ref, x_reset, x_th,
                   dt, spiked, s_y, s_D, s_t, s_u, s_v):
    """Step 3 of `qif_block_fast` on the cnt special neurons listed in s_y (see there)."""
    listed = s_y.view(np.int64)
    for k in range(cnt):  # 3a.
        i = listed[k]
        tr, t, b, D, y = _qif_step_start(refr[i], x[i], x_reset[i], ge[i], gi[i], x0[i],
                                         e_e[i], e_i[i], dt)
        h = t * inv2tau[i]
        s_t[k] = y
        s_u[k] = x_th[i] - b
        s_D[k] = D
        s_v[k] = 2.0 * D * h * h
    for k in range(cnt):  # 3b.
        g, ok = _qif_time_fast(s_t[k], s_u[k], s_D[k], s_v[k])
        s_t[k] = g if ok else -1.0
    later = s_D.view(np.int64)
    nf = 0
    for k in range(cnt):  # 3c.
        i = listed[k]
        g = s_t[k]
        if g < 0.0:
            later[nf] = i
            nf += 1
            continue
        r = refr[i]
        tr = r if r < dt else dt
        t = dt - tr
        T = 2.0 * tau_m[i] * g
        t_hit = T if T < t else t
        left = tau_ref[i] - (t - t_hit)
        refr[i] = left if left > 0.0 else 0.0
        x[i] = x_reset[i]
    for k in range(nf):  # 3d.
        _qif_redo(later[k], x, ge, gi, refr, x0, e_e, e_i, inv2tau, tau_m, tau_ref, x_reset,
                  x_th, dt, spiked)


@njit(cache=True, nogil=True, error_model="numpy")
def qif_block_fast(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
                   tau_ref, x_reset, x_th, dt, spiked, s_y, s_D, s_t, s_u, s_v):
    """The runtime's fast QIF step (precision "fast"): `qif_block`'s arguments and result, plus
    two more (N,) scratch rows s_u, s_v. Steps 1 and 2 are `qif_block`'s code (`_qif_pass_one`,
    the same bits); step 3's exact crossing time (two libm atan and a sqrt per spike, a serial
    chain per neuron) becomes `_qif_time_fast` on contiguous scratch, so LLVM vectorizes it:
      3a. gather each listed neuron's start (y, yt, D, 2 D h^2) into s_t, s_u, s_D, s_v;
      3b. one branch-free loop over the listed neurons: T / (2 tau_m), or -1 where
          `_qif_time_fast` does not apply;
      3c. scatter: the reset and the refractory period left after the crossing, as in
          `_qif_redo`; the neurons 3b did not cover (deep inhibition, |D| <= 1e-12, D < 0 with
          atanh's argument above tan(pi/8): none in the Neurobot network at the bench's
          inputs, D < 0 spikes are ~1 % of all and all had it below 0.35) are listed in s_D;
      3d. those are redone exactly (`_qif_redo`).
    So a spike's crossing time is all that differs from `qif_block`; docs/precision.md states
    the bounds. Not inlined: one compiled body for the runtime's kernels and the tests."""
    cnt = _qif_pass_one(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau,
                        x_reset, x_th, dt, spiked, s_y)
    _qif_fast_redo(cnt, x, ge, gi, refr, x0, e_e, e_i, inv2tau, tau_m, tau_ref, x_reset, x_th,
                   dt, spiked, s_y, s_D, s_t, s_u, s_v)
    return cnt


@njit(cache=True, nogil=True, error_model="numpy")
def qif_step(x, ge, gi, refr, n_exc, n_inh,
             x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th,
             dt, spiked):
    """Advance one Neurogrid QIF pool by dt, in place.

    qif_step(x, ge, gi, refr, n_exc, n_inh,
             x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th,
             dt, spiked)
      state (updated):  x soma voltage [1], ge / gi synaptic conductances [leak units],
                        refr refractory time left [s]                               -- (N,) float64
      input:            n_exc, n_inh input spike counts arriving in this step at the
                        excitatory / inhibitory synapse (float64, fractional allowed) -- (N,)
      parameters (N,) float64 each, the order of `NeurogridQIF.kernel_params`:
                        x0 bias [1], w_e / w_i synaptic weights (conductance integral per
                        spike) [s], tau_e / tau_i synaptic time constants [s], tau_m membrane
                        time constant [s], tau_ref refractory period [s], e_e / e_i reversal
                        potentials [1], x_reset reset voltage [1], x_th spike threshold [1]
      dt                float step [s] (<= tau_ref: at most one spike per step)
      spiked            out (N,) float64, spikes emitted in this step (0 or 1)

    Each synapse decays exactly and receives its counts at the start of the step, scaled so a
    spike's conductance integrates to w whatever dt is. The voltage is then integrated in closed
    form with the conductances held for the step (see `qif_block`); a threshold crossing inside
    the step is timed exactly, and the refractory period starts there. At a fixed dt, compute
    the constants once (`qif_constants`) and call `qif_block` instead: same numbers, no exp.
    """
    ae, je, ai, ji, inv2tau = qif_constants(w_e, w_i, tau_e, tau_i, tau_m, dt)
    n = x.shape[0]
    qif_block(x, ge, gi, refr, n_exc, n_inh, ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
              tau_ref, x_reset, x_th, dt, spiked, np.empty(n), np.empty(n), np.empty(n))


@njit(cache=True, nogil=True, error_model="numpy")
def qif_constants(w_e, w_i, tau_e, tau_i, tau_m, dt):
    """(ae, je, ai, ji, inv2tau) of `qif_block` for step dt, each (N,)."""
    ae = np.exp(-dt / tau_e)
    ai = np.exp(-dt / tau_i)
    return ae, w_e * (1.0 - ae) / dt, ai, w_i * (1.0 - ai) / dt, 1.0 / (2.0 * tau_m)


@njit(cache=True, nogil=True)
def qif_rate_closed_form(x0, ge, gi, tau_m, tau_ref, e_e, e_i, x_reset, x_th):
    """Scalar steady-state rate [Hz] at constant conductances (see the module docstring)."""
    b = 1.0 + ge + gi
    D = x0 + ge * e_e + gi * e_i - 0.5 * b * b
    T = _qif_time_to_threshold(x_reset - b, x_th - b, D, tau_m)
    if not math.isfinite(T):
        return 0.0
    return 1.0 / (tau_ref + T)


@njit(cache=True, nogil=True, parallel=True)
def _qif_rates_flat(u, x0, w_e, w_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th, out):
    # each entry on its own, so the threads change no bit; the build's encoder screening asks
    # for 5 x 1000 x 1024 of these (0.2 s on one core)
    n = x0.shape[0]
    for k in prange(u.shape[0]):
        i = k % n
        r = u[k]
        ge = w_e[i] * r if r > 0.0 else 0.0
        gi = -w_i[i] * r if r < 0.0 else 0.0
        out[k] = qif_rate_closed_form(x0[i], ge, gi, tau_m[i], tau_ref[i], e_e[i], e_i[i],
                                      x_reset[i], x_th[i])


@njit(cache=True, inline="always")
def qif_cannot_fire(u, dt, x0, ai, ji, w_i, e_i, x_reset, x_th):
    """True when a measured copy held at drive u with the deterministic feed provably never
    reaches threshold, so its rate is 0 without stepping it (`_measure_qif`). Exact, not a
    cut-off; it holds for copies with inhibition alone (u <= 0, so g_e stays exactly 0):

      1. A lower bound g on g_i over every step: the accumulate-and-fire feed at rate r = -u
         spikes at least once every ceil(1 / (r dt)) steps, each spike adds ji and g_i decays
         by ai per step, so g_i >= min(w_i r, ji) ai^L with L one step more than that gap
         (times 1 - 1e-9 for rounding; 0 where r dt < 1e-6).
      2. With g_i held for a step, tau_m dx/dt = x^2/2 - b x + c (b = 1 + g_i, c = x0 + g_i e_i)
         has fixed points b -+ sqrt(b^2 - 2c). For e_i <= 0 <= x0 the upper one rises and the
         lower one falls as g_i grows, so at every step they lie outside those at the bound g.
      3. The step is the exact flow's Moebius map (`qif_block`; its fixed points are the flow's
         whatever the Pade approximant), increasing below the upper fixed point. So x, which
         starts at x_reset, stays below max(x_reset, lower point at g) and never passes the
         upper point at g when that is above both (margin 1e-6) and below x_th.
    """
    if not (u <= 0.0) or e_i > 0.0 or x0 < 0.0:
        return False
    r = -u
    g = 0.0
    if r * dt >= 1e-6:
        gaps = math.ceil(1.0 / (r * dt)) + 1.0
        g = min(w_i * r, ji) * ai ** gaps * (1.0 - 1e-9)
        if g < 1e-150:
            g = 0.0
    b = 1.0 + g
    disc = b * b - 2.0 * (x0 + g * e_i)
    if not (disc > 0.0):
        return False
    s = math.sqrt(disc)
    tol = 1e-6 * (1.0 + b + s)
    return max(x_reset, b - s) < b + s - tol and b + s + tol < x_th


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _measure_qif(U, x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th,
                 dt, n_settle, n_count, mode, seed, out, prune=True):
    """Measured rates into out (M, N) (`spikeosc.nef.tuning` says how). With `prune`, the copies
    `qif_cannot_fire` proves silent get rate 0 and are not stepped; the others run packed, each
    with its own constants and random stream, so every rate is the same bits as without."""
    M, N = U.shape
    t_end = (n_settle + n_count) * dt
    ae_a, je_a, ai_a, ji_a, inv2tau_a = qif_constants(w_e, w_i, tau_e, tau_i, tau_m, dt)
    for m in prange(M):
        live = np.empty(N, dtype=np.int64)
        n = 0
        for i in range(N):
            if (prune and mode != POISSON
                    and qif_cannot_fire(U[m, i], dt, x0[i], ai_a[i], ji_a[i], w_i[i], e_i[i],
                                         x_reset[i], x_th[i])):
                out[m, i] = 0.0
            else:
                live[n] = i
                n += 1
        # the live copies' constants, packed
        ae, je, ai, ji, inv2tau = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        c_x0, c_e_e, c_e_i, c_tau_m = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        c_tau_ref, c_x_reset, c_x_th = np.empty(n), np.empty(n), np.empty(n)
        x = np.empty(n)
        ge = np.empty(n)
        gi = np.empty(n)
        refr = np.zeros(n)
        pe = np.empty(n)
        pi = np.empty(n)
        rs = np.empty(n, dtype=np.uint64)
        re = np.empty(n)
        ri = np.empty(n)
        ne = np.empty(n)
        ni = np.empty(n)
        spk = np.empty(n)
        s_y = np.empty(n)
        s_D = np.empty(n)
        s_t = np.empty(n)
        cnt = np.zeros(n, dtype=np.int64)
        t_first = np.zeros(n)
        t_last = np.zeros(n)
        t_prev = np.zeros(n)
        base = np.uint64(seed) * np.uint64(0x100000001B3) + np.uint64(m) * np.uint64(N)
        for j in range(n):
            i = live[j]
            ae[j], je[j], ai[j], ji[j], inv2tau[j] = ae_a[i], je_a[i], ai_a[i], ji_a[i], inv2tau_a[i]
            c_x0[j], c_e_e[j], c_e_i[j], c_tau_m[j] = x0[i], e_e[i], e_i[i], tau_m[i]
            c_tau_ref[j], c_x_reset[j], c_x_th[j] = tau_ref[i], x_reset[i], x_th[i]
            rs[j] = _splitmix(base + np.uint64(i))  # the stream of copy (m, i), packed or not
            u = U[m, i]
            re[j] = u if u > 0.0 else 0.0
            ri[j] = -u if u < 0.0 else 0.0
            ge[j] = w_e[i] * re[j]
            gi[j] = w_i[i] * ri[j]
            pe[j] = uniform_draw(rs, j)
            pi[j] = uniform_draw(rs, j)
            # the state just after a spike at t = 0: reset voltage, a full refractory period
            x[j] = x_reset[i]
            refr[j] = tau_ref[i]
        for k in range(n_settle + n_count):
            if mode == POISSON:
                for j in range(n):
                    ne[j] = poisson_draw(re[j] * dt, rs, j)
                    ni[j] = poisson_draw(ri[j] * dt, rs, j)
            else:
                # the FPGA's accumulate-and-fire generator, as in encode_step
                for j in range(n):
                    p = pe[j] + re[j] * dt
                    f = math.floor(p)
                    pe[j] = p - f
                    ne[j] = f
                    p = pi[j] + ri[j] * dt
                    f = math.floor(p)
                    pi[j] = p - f
                    ni[j] = f
            qif_block(x, ge, gi, refr, ne, ni, ae, je, ai, ji, c_x0, c_e_e, c_e_i, inv2tau,
                      c_tau_m, c_tau_ref, c_x_reset, c_x_th, dt, spk, s_y, s_D, s_t)
            for j in range(n):
                if spk[j] > 0.0:
                    # qif_block leaves refr = tau_ref - (time since the crossing)
                    _note_spike(j, (k + 1) * dt - c_tau_ref[j] + refr[j], k, n_settle, cnt,
                                t_first, t_last, t_prev)
        for j in range(n):
            out[m, live[j]] = _interval_rate(cnt[j], t_first[j], t_last[j], t_prev[j], t_end,
                                             n_count * dt)


@dataclass(frozen=True)
class NeurogridQIF(NeuronModel):
    """Neurogrid's quadratic integrate-and-fire silicon neuron with conductance synapses.

    Scalars (medians of the per-neuron lognormal mismatch draws where a sigma is given; sigmas
    are of log values):
      tau_m     membrane time constant [s], default 1.5 ms, sigma_tau
      tau_ref   refractory period [s], default 1 ms, sigma_tau; draws below TAU_REF_FLOOR =
                0.5 ms are raised to it: the network and its tuning step at dt = 0.5 ms, and a
                step holds at most one spike, so tau_ref >= dt (`measure` refuses a shorter
                one). The floor is 4.6 sigma below the median: 1.9e-6 of the draws, about one
                neuron in 500,000 (the FR3's 171 x 256-neuron pose network met one at seed 1)
      tau_e, tau_i  synaptic time constants [s], default 5 ms, sigma_tau
      x0        bias [1] (rheobase is 0.5), default median 0.6, sigma_x0 = 1.3, so about a
                third of the neurons are below rheobase at zero drive
      g_e_max, g_i_max  mean conductance at input rate r_max [leak units], default 0.5 and
                1.5, sigma_g = 0.8; the weights are w = g_max / r_max [s]
      e_e, e_i  reversal potentials [1], default 6 and -1 (same for every neuron). Excitation
                saturates (and, for conductances far above the defaults, blocks) as a
                conductance does; at these values tuning stays monotone for > 99% of neurons
      x_reset, x_th  reset and spike threshold [1], default 0 and 20
      r_max     the encoder FPGA's maximum input spike rate [Hz], default 1000 Hz

    Lognormal biases leave some neurons silent over the whole domain (the paper's Fig. 3C).
    """

    tau_m: float = 0.0015
    tau_ref: float = 0.001
    tau_e: float = 0.005
    tau_i: float = 0.005
    x0: float = 0.6
    g_e_max: float = 0.5
    g_i_max: float = 1.5
    e_e: float = 6.0
    e_i: float = -1.0
    x_reset: float = 0.0
    x_th: float = 20.0
    r_max: float = 1000.0
    sigma_x0: float = 1.3
    sigma_g: float = 0.8
    sigma_tau: float = 0.15
    name: str = "qif"

    KIND = 1
    TAU_REF_FLOOR = 5e-4  # [s], the class docstring's tau_ref
    # soma voltage [1], excitatory / inhibitory conductances [leak units], refractory time [s]
    STATE = ("x", "ge", "gi", "refr")
    KERNEL_PARAMS = ("x0", "w_e", "w_i", "tau_e", "tau_i", "tau_m", "tau_ref",
                     "e_e", "e_i", "x_reset", "x_th")
    FEED = ENCODER_SPIKES
    PRECISIONS = ("exact", "fast")  # fast: `qif_block_fast`
    STEP_INPUTS = ("n_exc", "n_inh")  # `step(state, n_exc, n_inh, params, dt)`
    NENGO_TYPE = "NeurogridQIF"  # `spikeosc.interop.nengo_parts.NeurogridQIF`
    NENGO_STATE = {"x": "voltage", "ge": "g_exc", "gi": "g_inh", "refr": "refractory_time",
                   "phase_exc": "phase_exc", "phase_inh": "phase_inh"}
    NENGO_DT = 2.5e-4
    NENGO_DT_NOTE = "keep dt <= 0.25 ms (one spike per step at the shortest refractory period)"

    def config(self) -> dict:
        return asdict(self)

    def drive(self, es: np.ndarray, d: int) -> np.ndarray:
        """Signed input spike rate u [Hz] from the encoder projection e.s of a d-dim pool."""
        return self.r_max * np.asarray(es, dtype=float) / math.sqrt(d)

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        def logn(median, sigma):
            return median * np.exp(sigma * rng.standard_normal(n))

        return {
            "x0": logn(self.x0, self.sigma_x0),
            "w_e": logn(self.g_e_max / self.r_max, self.sigma_g),
            "w_i": logn(self.g_i_max / self.r_max, self.sigma_g),
            "tau_e": logn(self.tau_e, self.sigma_tau),
            "tau_i": logn(self.tau_i, self.sigma_tau),
            "tau_m": logn(self.tau_m, self.sigma_tau),
            "tau_ref": np.maximum(logn(self.tau_ref, self.sigma_tau), self.TAU_REF_FLOOR),
            "e_e": np.full(n, self.e_e),
            "e_i": np.full(n, self.e_i),
            "x_reset": np.full(n, self.x_reset),
            "x_th": np.full(n, self.x_th),
        }

    def rates(self, u: np.ndarray, params: dict[str, np.ndarray]) -> np.ndarray:
        """Closed-form steady-state rate [Hz] at the mean conductances, u [Hz] of shape (..., N)."""
        u = np.asarray(u, dtype=float)
        n = params["x0"].shape[0]
        if u.shape[-1] != n:
            raise ValueError(f"drive has {u.shape[-1]} neurons on its last axis, params have {n}")
        flat = np.ascontiguousarray(u).reshape(-1)
        out = np.empty_like(flat)
        p = params
        _qif_rates_flat(flat, p["x0"], p["w_e"], p["w_i"], p["tau_m"], p["tau_ref"], p["e_e"],
                        p["e_i"], p["x_reset"], p["x_th"], out)
        return out.reshape(u.shape)

    def state_init(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        # start between reset and the unstable region so the first spikes are not synchronous
        return {
            "x": self.x_reset + rng.uniform(0.0, 2.0, size=n),
            "ge": np.zeros(n),
            "gi": np.zeros(n),
            "refr": np.zeros(n),
        }

    def step_constants(self, kernel_params: np.ndarray, dt: float) -> np.ndarray:
        """(12, N) rows in `qif_block`'s order: ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
        tau_ref, x_reset, x_th, from the 11 `KERNEL_PARAMS` rows, for step dt."""
        k = [np.ascontiguousarray(r) for r in kernel_params]
        x0, w_e, w_i, tau_e, tau_i, tau_m, tau_ref, e_e, e_i, x_reset, x_th = k
        ae, je, ai, ji, inv2tau = qif_constants(w_e, w_i, tau_e, tau_i, tau_m, float(dt))
        return np.ascontiguousarray(np.vstack([ae, je, ai, ji, x0, e_e, e_i, inv2tau, tau_m,
                                               tau_ref, x_reset, x_th]))

    def measure(self, U, params, dt, n_settle, n_count, mode, seed, out, prune=True) -> None:
        """Measured rates into out (P, N) at signed input rates U (P, N), from exact spike
        times, through the encoder FPGA in `mode` (deterministic or Poisson). `prune` skips
        the copies that provably never fire (same rates, see `qif_cannot_fire`)."""
        if dt > float(np.min(params["tau_ref"])):
            raise ValueError(f"tuning step {dt} s exceeds the shortest refractory period")
        _measure_qif(U, *self.kernel_params(params), float(dt), n_settle, n_count,
                     mode_code(mode), seed, out, bool(prune))

    def nengo_args(self, params: dict[str, np.ndarray]) -> dict:
        """`nengo_parts.NeurogridQIF`'s arguments: every parameter per neuron."""
        return {k: np.asarray(params[k], dtype=float) for k in self.KERNEL_PARAMS}

    def step(self, state: dict[str, np.ndarray], n_exc: np.ndarray, n_inh: np.ndarray,
             params: dict[str, np.ndarray], dt: float) -> np.ndarray:
        """Numpy face of `qif_step` for one pool: updates `state` in place, returns spikes (N,)."""
        spiked = np.zeros(state["x"].shape[0])
        qif_step(state["x"], state["ge"], state["gi"], state["refr"],
                 np.ascontiguousarray(n_exc, dtype=np.float64),
                 np.ascontiguousarray(n_inh, dtype=np.float64),
                 *self.kernel_params(params), float(dt), spiked)
        return spiked


# ---------------------------------------------------------------------- the runtime's model branch
# The compiled runtime (`spikeosc.runtime.kernels`) steps every model through these two
# functions, on its (rows, B, N) arrays: S the runtime state (`runtime_rows`), D the drive rows
# (`FEED.n_drive`), P the `step_constants` rows, rng the feed's random streams. They are the only
# code that differs per model; each branch is the model's own kernel, so spikes are bitwise the
# NEF module's (`lif_step`, `qif_step`).
_LIF, _QIF = LIF.KIND, NeurogridQIF.KIND  # numba reads module-level ints as constants


@njit(inline="always")
def hold_drive(kind, D, b):
    """Once per control period, after the held drive D[0, b] is set."""
    if kind == _QIF:
        split_drive(D[0, b], D[1, b], D[2, b])


@njit(inline="always")
def runtime_step(kind, precision, S, D, P, rng, b, dt, input_mode, row, idx, list_spikes=True):
    """One neural step of robot b's neurons; spikes into row (N,), their indices into idx[:count]
    (a fast step may skip the list when list_spikes is False); returns count. precision: the
    index in the model's `PRECISIONS` (0 exact)."""
    if kind == _LIF:
        if precision == 1:
            return lif_step_vec(S[0, b], S[1, b], D[0, b], P[0], P[1], P[2], P[3], dt, row, idx,
                                list_spikes)
        return lif_step_fast(S[0, b], S[1, b], D[0, b], P[0], P[1], P[2], dt, row, idx)
    encode_step(D[1, b], D[2, b], S[4, b], S[5, b], rng[b], dt, input_mode, D[3, b], D[4, b])
    if precision == 1:
        special = qif_block_fast(S[0, b], S[1, b], S[2, b], S[3, b], D[3, b], D[4, b],
                                 P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9],
                                 P[10], P[11], dt, row, D[5, b], D[6, b], D[7, b], D[8, b],
                                 D[9, b])
    else:
        special = qif_block(S[0, b], S[1, b], S[2, b], S[3, b], D[3, b], D[4, b],
                            P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9],
                            P[10], P[11], dt, row, D[5, b], D[6, b], D[7, b])
    # Only special neurons can have spiked, and qif_block leaves them listed in index order
    # in D[5, b]: the spike list (index order, the decoder's draw order) is compacted from
    # those ~6 % of N, not from a second scan of all N (0.5 us of a 1280-neuron step).
    listed = D[5, b].view(np.int64)
    cnt = 0
    for k in range(special):  # branch-free compaction, as in `lif_step_vec`
        i = listed[k]
        idx[cnt] = i
        cnt += row[i] > 0.0
    return cnt


MODELS = {m.name: m for m in (LIF, NeurogridQIF)}
assert len({m.KIND for m in MODELS.values()}) == len(MODELS), "each model needs its own KIND"


def model_from_config(name: str, config: dict | None = None):
    """Rebuild a neuron model object from its name and `config()` dict."""
    if name not in MODELS:
        raise ValueError(f"unknown neuron model {name!r}; expected one of {', '.join(MODELS)}")
    cfg = dict(config or {})
    cfg.pop("name", None)
    for k in ("max_rates", "intercepts"):
        if k in cfg:
            cfg[k] = tuple(cfg[k])
    return MODELS[name](**cfg)
