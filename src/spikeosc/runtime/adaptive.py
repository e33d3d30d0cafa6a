"""The adaptive pool: spiking neurons whose decoders learn online (PES) to cancel what the
controller's model lacks -- friction, a payload, wrong link masses.

A host term of the closed loop (`spikeosc.engine.Episode(..., host=[term])`):
``tau_adapt = term(q, qdot, f)`` each control step, added to the controller's joint torques.
Both engine backends run it through one compiled function, `adaptive_robot` (one robot, one
period): the Python backend's call (`run_loop`) for each robot, the compiled backend per robot
inside its loop (`compiled_params`; `engine.compiled.host_torque`), so they give the same bits.
It is the dynamics adaptation of DeWolf et al. 2016 (Proc. R. Soc. B 283: 20162134) on this
project's emulated substrate. Per robot and control period:

  1. Scale the pool's inputs x = q (or (q, qdot), `AdaptiveConfig.velocity`) into [-1, 1]: q
     by the neural domain of the robot's profile (the compiled pools' box), qdot by
     +-`AdaptiveConfig.speed_range`; out-of-range
     values are clipped (the same scaling as `runtime.kernels.scale_inputs`).
  2. Drive u_i = g_i (e_i . s) + c_i, held for the period: the same neuron model, mismatch draws
     and encoder feed (for the Neurogrid QIF the encoder FPGA's input spikes) as the compiled
     pools, stepped by the model's own runtime step (`spikeosc.nef.neurons.runtime_step`) at
     the network's dt.
  3. The pool's spikes travel to the host as the compiled network's do (USB transfers plus the
     playout latency, `spikeosc.signal.transport`), one stream per neuron: learning needs every
     neuron's activity, so this pool bypasses the decoder FPGA and is decoded on the host.
  4. The host filters each neuron's spike train (`spikeosc.signal.filters`, the network's
     filter) into its activity a_i [Hz] and decodes tau_adapt_j = sum_i a_i d_ij.
  5. PES (MacNeil & Eliasmith 2011) on the host, from the training signal u_pd = J(q)^T f*,
     the PD law's joint-space command of the same step (the error the controller still has to
     push against): d_ij += kappa T a_i u_pd_j / (N <a^2>), T the control period, <a^2> the
     pool's mean squared rate over its input box (from the model's steady-state rates, fixed
     when the pool is drawn). The normalization makes `learning_rate` kappa a rate in 1/s: at
     a held state the learned torque moves as d tau_adapt / dt ~= kappa u_pd, an integrator of
     what the PD still has to push, local to the states whose neurons are active. The term grows
     until the PD no longer pushes; frozen, step 5 is skipped.

The decoders are one set per robot (B robots each learn their own arm) and persist across
episodes: `reset()` (called by the loop at an episode start) restarts the neurons, transport
and filters, not what was learned. `section()` returns robot 0's learned pool as a
`spikeosc.nef.compiled.CompiledAdaptive`, the controller file's optional adaptive section;
`AdaptiveTerm(..., pool=section)` starts from it again. After a compiled run the term's
clocks (call count, training time, the transport's step) are handed back (`advanced`); its
arrays (neurons, transport, filters, decoders, per-robot counters) were updated in place.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass, replace

import numpy as np
from numba import njit

from spikeosc.nef.compiled import CompiledAdaptive
from spikeosc.nef.encoders import random_encoders
from spikeosc.nef.neurons import MODELS, hold_drive, runtime_step
from spikeosc.runtime.controller import DEFAULT_DT, DEFAULT_FILTER_TAU, affine_drive
from spikeosc.runtime.kernels import INPUT_CODE
from spikeosc.signal import filters, transport
from spikeosc.signal.filters import lowpass_step
from spikeosc.signal.transport import transport_pop, transport_push


@dataclass(frozen=True)
class AdaptiveConfig:
    """Settings of the adaptive pool. Units: s, rad/s, 1/s.

    neurons       1000: DeWolf et al. (2016) used 1000 neurons for the (q, qdot) input of an
                  arm; PES is normalized by N <a^2>, so N sets the resolution of what is learned
                  over the input box (and the host's cost, O(N n) per control step), not the rate.
    neuron        the neuron model's name; None: the robot's controller model (the compiled
                  file's), or "qif" (Neurogrid's) where there is no file.
    learning_rate kappa [1/s], the rate at which the learned torque follows the PD's residual
                  command (module docstring, step 5): at a held state PES integrates the PD's
                  command u = J^T (kp e - kv xdot), an integral term beside the PD. Without
                  delays that loop is stable at any kappa on Neurobot (Routh: kv^2 >= Lambda kp
                  in every direction, Lambda <= 4.5 kg); the network's 20 ms filter and 2 ms
                  latency bound it: a linear model of one task axis at a hold
                  (`benchmarks/adaptation_margin.py`) puts the bound at 34/s at the lightest task
                  inertia (0.51 kg), 68-72/s from 1.5 kg up. Measured (Neurobot, friction plant,
                  seed 0, 20 test reaches after 60 s, docs/adaptation.md round 4), hold x/y/z:
                  kappa 5: 0.60/0.47/0.57 mm, 10: 0.26/0.36/0.41, 15: 0.33/0.18/0.22, 20:
                  0.17/0.20/0.34; 30: 0.30/0.42/0.81 (the per-reach median doubles, 1.03 mm
                  against 0.45-0.47 at 15 and 20); 40 diverges. 15/s is half the smallest rate
                  that degraded and 2.2x under the model's bound. (A static offset is learned
                  within ~1/kappa at any of these rates; what a faster integrator removes as
                  well is the slow part of the network's torque noise, which is what sets the
                  hold offset with the pool on: docs/adaptation.md, round 2.) On 3 seeds x 20 it
                  holds 5.8/8.4/7.3x below the fixed neural controller. (Issue 16's first runs, with a pool over q and qdot and no leak,
                  grew oscillations at 7 and 10/s: that pool learned the velocity estimate's
                  noise, `velocity` below, not a rate limit.)
    filter_tau    host filter of each neuron's spikes [s]: the network's 20 ms
                  (`runtime.controller.DEFAULT_FILTER_TAU`), chosen by its reaching sweep; the
                  activities then carry the same delay as the controller's torques.
    speed_range   |qdot| [rad/s] mapped to the edge of the pool's box. Neurobot's reaches move
                  its joints at up to 0.12/0.19/0.29 rad/s (99th percentile 0.11/0.18/0.22;
                  measured, analytical controller, 4 reaches, 0.3 kg payload); 0.5 rad/s keeps
                  those inside the box with room for overshoot and the velocity estimate's
                  encoder noise; 0.25 (measured as for `learning_rate`, kappa 5) clipped 15 % of
                  the inputs and held at 0.96/0.50/1.24 mm against 0.72/0.50/0.40.
    decay         decoder leak [1/s]: d -= decay T d each step (0: none). PES moves the decoders
                  only within the span of the activities it has seen, and pulls each direction of
                  that span back at a rate set by its share of the pool's activity covariance;
                  what of the training signal no function of q can follow (friction's
                  hysteresis, spike and encoder noise, the motion's own terms) walks the weakly
                  pulled directions without bound, while the torque they decode at the visited
                  states stays about the same. The leak pulls every direction back at >= decay,
                  so the decoders settle within a few 1/decay (their steady state is the ridge-
                  regularized least-squares fit of the training signal), and at a held state
                  the PD is left decay / kappa of the learned torque to push (0.13 % at 15/s).
                  Measured (Neurobot, friction, seed 0, `benchmarks/adaptation_long.py`, blocks
                  of 10 reaches = 60 s, docs/adaptation.md): decay 0, ||D|| 7.2e-5, 9.9e-5,
                  1.31e-4, 1.63e-4, 1.83e-4, 2.16e-4 N m/Hz after 1-6 blocks (+3e-5 a block),
                  the largest torque applied 0.44/0.27/0.43 N m throughout, the torque decoded
                  over the whole input box (most of it never visited) 0.17 to 0.42 N m RMS;
                  decay 0.02, 10 blocks (10 minutes), ||D|| between 3.7e-5 and 6.4e-5 (means
                  of the two halves 4.7e-5 and 5.2e-5), largest torque 0.40/0.30/0.46 N m,
                  holds 0.63/0.53/0.61 mm per axis over blocks 2-6 against 0.70/0.64/0.62 with
                  decay 0 (all at kappa 5); at kappa 15, 10 minutes, ||D|| 2.9e-4 to 3.8e-4
                  (halves 3.33 / 3.51e-4: the weaker ridge, decay / kappa, lets it settle 6-7x
                  larger), largest torque 1.08/0.62/1.24 N m, block holds 0.20-0.35 mm.
                  1/0.02 = 50 s, 8 reaches: long against the 0.07-0.2 s in which the PD's
                  residual is learned, short against 10 minutes. (The first design, pool over
                  q and qdot, kappa 5, decay 0.05, grew as well: there the pool learned the
                  velocity estimate's noise, `velocity` below.)
    velocity      qdot among the pool's inputs; False (q alone): the pool learns torques of the
                  posture only (gravity, payload, the friction a hold needs). With qdot the pool
                  also learned from the PD's damping term -kv xdot, whose velocity estimate
                  carries the encoders' quantization noise, correlated with the pool's own qdot
                  input: on Neurobot with friction (kappa 5, 3 seeds, adapt-bench) its decoder
                  norm grew linearly (0.0036 to 0.030 N m/Hz over 48 reaches), the holds came
                  back to the fixed controller's after ~10 reaches and the 10-minute run
                  diverged at 286 s. q alone, same goals (seed 0, 10 reaches): decoder norm
                  3e-5 then 5e-5, against 2.9e-4 then 5.6e-4 with qdot (kappa 2) and 3.3e-4 then
                  5.1e-4 (kappa 5, decay 0.05/s).
    still_speed   learn only while the arm is near rest [rad/s] (0: always): the training
                  signal of a robot is weighted by exp(-(|qdot| / still_speed)^2), |qdot| the
                  norm of the measured joint speed. A pool over q alone can learn only torques
                  of the posture; in motion the PD's command also carries what depends on qdot
                  and qddot (the network's inertial and velocity decode errors, the tracking
                  lag), which no function of q can cancel. Off by default, measured: 0.05
                  rad/s (Neurobot, friction, seed 0, the first 10 reaches of the long run
                  above) held at 3.08/2.53/2.57 mm against 0.62/0.69/0.64 ungated: a hold is
                  seldom at rest for the gate (one encoder count, 1.5 mrad, through the 1 ms
                  finite difference and its 5 ms filter reads as ~0.27 rad/s, computed), so it
                  starves the learning where the hold offset is made.
    seed          draws of the pool's neurons and encoders, and their initial states.
    frozen        no learning (the decoders stay as loaded).
    input_mode    the encoder FPGA's spike generation (QIF), as the network's.
    """

    neurons: int = 1000
    neuron: str | None = None
    learning_rate: float = 15.0
    filter_tau: float = DEFAULT_FILTER_TAU
    speed_range: float = 0.5
    decay: float = 0.02
    velocity: bool = False
    still_speed: float = 0.0
    seed: int = 0
    frozen: bool = False
    input_mode: str = "deterministic"

    def to_dict(self) -> dict:
        return asdict(self)

    def validate(self) -> None:
        if not (isinstance(self.neurons, (int, np.integer)) and self.neurons >= 1):
            raise ValueError(f"adaptive neurons {self.neurons!r}: expected an integer >= 1")
        if self.neuron is not None and self.neuron not in MODELS:
            raise ValueError(f"adaptive neuron model {self.neuron!r}: expected one of {', '.join(MODELS)}")
        for name in ("learning_rate", "decay", "still_speed"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"adaptive {name} {v!r}: expected a finite number >= 0")
        for name in ("filter_tau", "speed_range"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"adaptive {name} {v!r}: expected a positive number")
        if self.input_mode not in INPUT_CODE:
            raise ValueError(f"adaptive input_mode {self.input_mode!r}: expected one of {', '.join(INPUT_CODE)}")


def draw_pool(n: int, lo, hi, cfg: AdaptiveConfig, neuron: str = "qif",
              neuron_config: dict | None = None) -> CompiledAdaptive:
    """A fresh adaptive pool over inputs (q_0..q_{n-1}, then dq_0..dq_{n-1} if lo has 2n
    entries) in the box [lo, hi]:
    mismatch draws and random unit encoders as the compiled pools draw them (`model.sample`,
    `nef.encoders.random_encoders`), zero decoders, and <a^2> from the model's steady-state
    rates at 500 uniform points of the box."""
    cfg.validate()
    model = MODELS[neuron](**(neuron_config or {}))
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    d = lo.shape[0]
    rng = np.random.default_rng([int(cfg.seed), 16])
    params = model.sample(int(cfg.neurons), rng)
    enc = random_encoders(int(cfg.neurons), d, rng)
    S = rng.uniform(-1.0, 1.0, size=(500, d))
    rates = model.rates(model.drive(S @ enc.T, d), params)
    mean_sq = float(np.mean(rates**2))
    if not mean_sq > 0:
        raise ValueError("the adaptive pool is silent over its whole input box")
    names = tuple(f"q{i}" for i in range(n)) + tuple(f"dq{i}" for i in range(d - n))
    return CompiledAdaptive(
        inputs=names, outputs=tuple(f"tau{i}" for i in range(n)), lo=lo, hi=hi, encoders=enc,
        neuron=neuron, neuron_config=model.config(), params=params,
        decoders=np.zeros((int(cfg.neurons), n)),
        info={"mean_sq_rate": mean_sq, "silent": int(np.sum(~np.any(rates > 0, axis=0))),
              "trained_s": 0.0, "config": cfg.to_dict()},
    )


# What the engine's compiled backend needs of an AdaptiveTerm (`AdaptiveTerm.compiled_params`),
# and what the term's own call passes to `adaptive_robot`: the pool's constants, each robot's
# neuron, transport and filter state, decoders and counters (views of the term's arrays, so
# both backends leave the term in the same state).
#   kind, input_mode  the neuron model's kernel code, the encoder feed's (`INPUT_CODE`)
#   dt, n_sub         the neural step [s] and steps per control period
#   lo, inv_half (d,) the input scaling; enc (N, d); g, c (N,) the affine drive
#   S, D, P, rng, spiked, idx   the model's runtime rows (`runtime.kernels.LAYOUT`)
#   s (B, d)          the last scaled inputs; ring (B, R, N), delays, play (B, N) the transport
#   k0                the transport clock at the episode's first control step (the engine's
#                     period k starts at k0 + k n_sub)
#   a_filt            the host filter's coefficient; act (B, N) activities [Hz]
#   dec (B, N, n)     decoders; out (B, n) decoded torques; train (B, n) the training signal
#   gain, leak        kappa T / (N <a^2>) and decay T (both 0: frozen, no learning)
#   still_speed       the training signal's rest weighting [rad/s] (0: none)
#   clipped (B,), max_abs (B, n)  input values clipped, largest |torque| decoded, per robot
AdaptiveParams = namedtuple("AdaptiveParams", "kind input_mode dt n_sub lo inv_half enc g c S D P rng "
                                              "spiked idx s ring delays play k0 a_filt act dec out "
                                              "train gain leak still_speed clipped max_abs")


@njit(cache=True, nogil=True)
def adaptive_robot(p, b, k0, q, qd, J, f, out):
    """Steps 1-5 of the module docstring for robot b over one control period, the transport's
    steps k0..k0+n_sub-1; p an `AdaptiveParams`. q, qd (n,) the measured state (the inputs: q,
    then qd where the pool has 2n); J (m, n), f (m,) the task Jacobian and f* of the same step
    (read only while learning); out (n,) the decoded torque. Both backends call this: the term's
    `__call__` through `adaptive_period`, the engine's compiled loop per robot.

    0. The training signal u_pd = J^T f* (through BLAS, as NumPy's J.T @ f), weighted by
       exp(-(|qd| / still_speed)^2) with `still_speed`; only while learning (p.gain > 0)."""
    N, d = p.enc.shape
    n_out = p.dec.shape[2]
    n = q.shape[0]
    inv_dt = 1.0 / p.dt
    learn = p.gain > 0.0
    train = p.train[b]
    if learn:  # 0.
        train[:] = np.dot(J.T, f)
        if p.still_speed > 0.0:
            acc = 0.0
            for i in range(n):
                acc += qd[i] * qd[i]
            speed = math.sqrt(acc) / p.still_speed
            w = math.exp(-(speed * speed))
            for j in range(n_out):
                train[j] *= w
    clipped = 0
    s = p.s[b]
    for k in range(d):  # 1.
        y = ((q[k] if k < n else qd[k - n]) - p.lo[k]) * p.inv_half[k] - 1.0
        if y > 1.0:
            y = 1.0
            clipped += 1
        elif y < -1.0:
            y = -1.0
            clipped += 1
        elif y != y:  # NaN: keep the last scaled value
            continue
        s[k] = y
    drv = p.D[0, b]
    for i in range(N):  # 2.
        acc = 0.0
        for k in range(d):
            acc += p.enc[i, k] * s[k]
        drv[i] = p.g[i] * acc + p.c[i]
    hold_drive(p.kind, p.D, b)
    ring, play, act = p.ring[b], p.play[b], p.act[b]
    for m in range(p.n_sub):  # 2.-4.
        k = k0 + m
        runtime_step(p.kind, 0, p.S, p.D, p.P, p.rng, b, p.dt, p.input_mode, p.spiked[b], p.idx[b])
        transport_push(ring, k, p.spiked[b], p.delays)
        transport_pop(ring, k, play)
        lowpass_step(act, play, p.a_filt, inv_dt)
    dec, top = p.dec[b], p.max_abs[b]
    for j in range(n_out):  # 4.
        acc = 0.0
        for i in range(N):
            acc += act[i] * dec[i, j]
        out[j] = acc
        v = abs(acc)
        if v > top[j] or v != v:  # as np.maximum: a NaN stays
            top[j] = v
    if learn or p.leak > 0.0:  # 5.
        for i in range(N):
            ga = p.gain * act[i]
            for j in range(n_out):
                dec[i, j] += ga * train[j] - p.leak * dec[i, j]
    p.clipped[b] += clipped


@njit(cache=True, nogil=True)
def adaptive_period(p, k0, q, qd, J, f):
    """`adaptive_robot` for each of the B robots (rows of q, qd (B, n), J (B, m, n), f (B, m)),
    their torques into p.out."""
    for b in range(q.shape[0]):
        adaptive_robot(p, b, k0, q[b], qd[b], J[b], f[b], p.out[b])


def input_box(profile, n: int, speed_range: float, velocity: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the pool's inputs (q, and qdot with `velocity`): the profile's neural
    domain, +-speed_range."""
    k = n if velocity else 0
    lo = np.concatenate([np.asarray(profile.domain_lo, dtype=float), np.full(k, -speed_range)])
    hi = np.concatenate([np.asarray(profile.domain_hi, dtype=float), np.full(k, speed_range)])
    return lo, hi


class AdaptiveTerm:
    """The adaptive pool as a host term: ``tau = term(q, qdot, f)``, (B, n) each step.

    robot           the host's (nominal) RobotModel: J(q) for the training signal J^T f*
    pool            a `CompiledAdaptive` (`draw_pool`, or a controller file's adaptive section)
    config          `AdaptiveConfig` (learning rate, filter, frozen, ...); the pool's neurons,
                    encoders and input box come from `pool`
    batch           robots B; every robot starts from the pool's decoders
    control_period  s per call; dt the neural step (the network's 0.5 ms by default)
    """

    def __init__(self, robot, pool: CompiledAdaptive, config: AdaptiveConfig = AdaptiveConfig(),
                 batch: int = 1, control_period: float = 1e-3, dt: float = DEFAULT_DT,
                 latency: float = transport.DEFAULT_LATENCY,
                 usb_period: float = transport.DEFAULT_USB_PERIOD):
        config.validate()
        self.robot = robot
        self.pool = pool
        self.config = config
        self.batch = int(batch)
        self.n = len(pool.outputs)
        if self.n != robot.n or len(pool.inputs) not in (robot.n, 2 * robot.n):
            raise ValueError(f"the adaptive pool has {len(pool.inputs)} inputs and {self.n} outputs; "
                             f"robot {robot.name!r} needs {robot.n} or {2 * robot.n} and {robot.n}")
        self.velocity = len(pool.inputs) == 2 * robot.n  # the pool's own inputs decide
        self.model = pool.model()
        self.dt = float(dt)
        self.n_sub = transport.steps_of(control_period, dt, "control_period")
        if self.n_sub < 1:
            raise ValueError(f"control_period {control_period} is shorter than dt {dt}")
        self.control_period = self.n_sub * self.dt
        self.transport = transport.Transport(dt=dt, usb_period=usb_period, latency=latency)
        self._delays = self.transport.delays()
        self._a = filters.filter_coefficient(dt, config.filter_tau)
        N, d = pool.encoders.shape
        self.n_neurons = N
        self._enc = np.ascontiguousarray(pool.encoders, dtype=np.float64)
        self._g, self._c = affine_drive(self.model, pool.params, d, N)
        self._lo = np.ascontiguousarray(pool.lo, dtype=np.float64)
        self._inv_half = 2.0 / (np.asarray(pool.hi, dtype=float) - self._lo)
        kp = np.vstack(self.model.kernel_params(pool.params))
        self._P = self.model.step_constants(np.ascontiguousarray(kp), self.dt)
        self.mean_sq_rate = float(pool.info.get("mean_sq_rate") or self._mean_sq_rate())
        self.decoders = np.ascontiguousarray(
            np.broadcast_to(np.asarray(pool.decoders, dtype=float), (self.batch, N, self.n))).copy()
        self.trained_s = float(pool.info.get("trained_s", 0.0))
        self._clipped = np.zeros(self.batch, dtype=np.int64)  # per robot (`adaptive_robot` counts)
        self._max_abs = np.zeros((self.batch, self.n))
        self.steps = 0
        self.reset()

    def _mean_sq_rate(self) -> float:
        rng = np.random.default_rng(0)
        d = self._enc.shape[1]
        S = rng.uniform(-1.0, 1.0, size=(500, d))
        return float(np.mean(self.model.rates(self.model.drive(S @ self._enc.T, d), self.pool.params) ** 2))

    @property
    def clipped_inputs(self) -> int:
        """Input values clipped to the pool's box, over every call and robot."""
        return int(self._clipped.sum())

    @property
    def max_abs_torque(self) -> np.ndarray:
        """The largest |torque| the pool has decoded, per joint, over every call and robot."""
        return self._max_abs.max(axis=0)

    @property
    def learning(self) -> bool:
        return not self.config.frozen and self.config.learning_rate > 0

    def freeze(self) -> None:
        """Stop learning; the decoders stay as they are."""
        self.config = replace(self.config, frozen=True)

    def reset(self) -> None:
        """Neurons, transport and filters back to their initial state; decoders are kept."""
        B, N, model = self.batch, self.n_neurons, self.model
        rows = model.runtime_rows
        S = np.zeros((len(rows), B, N))
        feed_rng = np.ones((B, N) if model.FEED.rng else (B, 1), dtype=np.uint64)
        for b, child in enumerate(np.random.SeedSequence([int(self.config.seed), 17]).spawn(B)):
            st, seeds = model.runtime_state(N, np.random.default_rng(child))
            for r, name in enumerate(rows):
                S[r, b] = st[name]
            if seeds is not None:
                feed_rng[b] = seeds
        self._S, self._rng = S, feed_rng
        self._D = np.zeros((model.FEED.n_drive, B, N))
        self._spiked = np.zeros((B, N))
        self._idx = np.zeros((B, N), dtype=np.int64)
        self._s = np.zeros((B, self._enc.shape[1]))
        self._ring = np.zeros((B, self.transport.ring_length, N))
        self._play = np.zeros((B, N))
        self.activities = np.zeros((B, N))
        self._out = np.zeros((B, self.n))
        self._train = np.zeros((B, self.n))
        self._k = 0

    def _params(self, learn: bool) -> AdaptiveParams:
        T = self.control_period
        gain = self.config.learning_rate * T / (self.n_neurons * self.mean_sq_rate) if learn else 0.0
        leak = self.config.decay * T if learn else 0.0
        return AdaptiveParams(
            type(self.model).KIND, INPUT_CODE[self.config.input_mode], self.dt, self.n_sub, self._lo,
            self._inv_half, self._enc, self._g, self._c, self._S, self._D, self._P, self._rng,
            self._spiked, self._idx, self._s, self._ring, self._delays, self._play, self._k, self._a,
            self.activities, self.decoders, self._out, self._train, gain, leak,
            float(self.config.still_speed), self._clipped, self._max_abs)

    def compiled_params(self) -> AdaptiveParams:
        """The term for the engine's compiled backend: its arrays as views (the run updates the
        neurons, transport, filters, decoders and counters in place) and the learning scalars
        as they are now; `advanced` hands the clocks and training time back after the run."""
        return self._params(self.learning)

    def advanced(self, calls: int) -> None:
        """The bookkeeping of `calls` control periods run by the compiled backend: the transport
        clock, the call count and the training time (summed call by call, as `__call__` sums it,
        to the same last bit)."""
        self._k += calls * self.n_sub
        self.steps += calls
        if self.learning:
            for _ in range(calls):
                self.trained_s += self.control_period

    def __call__(self, q: np.ndarray, qdot: np.ndarray, f: np.ndarray | None = None) -> np.ndarray:
        """The decoded torques (B, n) of one control period at the measured q, qdot (B, n),
        learning from f* (B, 3), or (B, 6) for the pose task: the training signal is then
        J(q)^T f* with the pose Jacobian (linear rows, then angular)."""
        from spikeosc.control.osc import task_jacobian

        q = np.ascontiguousarray(np.atleast_2d(q), dtype=np.float64)
        qdot = np.ascontiguousarray(np.atleast_2d(qdot), dtype=np.float64)
        learn = self.learning and f is not None
        if learn:
            f = np.ascontiguousarray(np.atleast_2d(f), dtype=np.float64)
            task = "pose" if f.shape[1] == 6 else "position"
            J = np.stack([task_jacobian(self.robot, q[b], task) for b in range(q.shape[0])])
        else:  # not read
            f, J = np.zeros((q.shape[0], 3)), np.zeros((q.shape[0], 3, self.n))
        adaptive_period(self._params(learn), self._k, q, qdot, J, f)
        self._k += self.n_sub
        self.steps += 1
        if learn:
            self.trained_s += self.control_period
        return self._out.copy()

    def section(self, robot_index: int = 0) -> CompiledAdaptive:
        """The pool with robot `robot_index`'s learned decoders, for the controller file."""
        info = dict(self.pool.info, trained_s=self.trained_s, config=self.config.to_dict(),
                    mean_sq_rate=self.mean_sq_rate)
        return replace(self.pool, decoders=self.decoders[robot_index].copy(), info=info)

    def stats(self) -> dict:
        """JSON-able readouts: decoder size, the largest torque, training time."""
        return {"trained_s": self.trained_s, "max_abs_decoder": float(np.abs(self.decoders).max()),
                "decoder_norm": [float(v) for v in np.linalg.norm(self.decoders, axis=(1, 2))],
                "max_abs_torque_nm": [float(v) for v in self.max_abs_torque],
                "clipped_input_fraction": self.clipped_inputs / max(self.steps * self.batch * 2 * self.n, 1),
                "neurons": self.n_neurons, "neuron": self.pool.neuron, "config": self.config.to_dict()}


def make_adaptive_term(robot, profile, config: AdaptiveConfig, *, compiled=None, batch: int = 1,
                       control_period: float = 1e-3, **runtime) -> AdaptiveTerm:
    """The adaptive term for a run: the compiled file's adaptive section if it has one (learned
    decoders, loaded again), else a fresh pool of the controller's neuron model over the
    profile's domain."""
    section = getattr(compiled, "adaptive", None) if compiled is not None else None
    if section is None:
        neuron = config.neuron or (compiled.pools[0].neuron if compiled is not None else "qif")
        ncfg = compiled.pools[0].neuron_config if (compiled is not None and neuron == compiled.pools[0].neuron) else None
        lo, hi = input_box(profile, robot.n, config.speed_range, config.velocity)
        section = draw_pool(robot.n, lo, hi, config, neuron=neuron, neuron_config=ncfg)
    return AdaptiveTerm(robot, section, config, batch=batch, control_period=control_period, **runtime)
