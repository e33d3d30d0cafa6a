"""The encoder FPGA: turns per-neuron input rates into input spike counts, one step at a time.

Two generators, both compiled with numba and callable from other @njit code:

- deterministic accumulate-and-fire (mode DETERMINISTIC = 0), what an FPGA rate generator does:
  a phase accumulates rate * dt and a spike is emitted each time it passes 1. The spike train is
  regular, so the only input noise is the phase quantization of the spike times.
- Poisson (mode POISSON = 1): counts are Poisson(rate * dt) drawn by inversion from a per-neuron
  xorshift64* stream. Each neuron's stream lives in a uint64 state array seeded from a
  numpy Generator (`encoder_state`), so results do not depend on numba threads or on the global
  numpy/numba random state, and the same seed gives the same spikes.

encode_step(rate_exc, rate_inh, phase_exc, phase_inh, rng_state, dt, mode, n_exc, n_inh)
  rate_exc, rate_inh   (N,) float64 input spike rates [Hz], >= 0 (negative is read as 0)
  phase_exc, phase_inh (N,) float64 accumulator phases in [0, 1), updated (deterministic mode)
  rng_state            (N,) uint64 xorshift64* states, nonzero, updated (Poisson mode)
  dt                   float step [s]
  mode                 int, DETERMINISTIC (0) or POISSON (1)
  n_exc, n_inh         out (N,) float64 spike counts in this step
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

DETERMINISTIC = 0
POISSON = 1
MODES = {"deterministic": DETERMINISTIC, "poisson": POISSON}


@njit(cache=True, inline="always")
def uniform_draw(rng_state, i):
    # xorshift64* (Vigna 2016): one 64-bit word of state per neuron, 53-bit uniform in (0, 1)
    s = rng_state[i]
    s ^= s >> np.uint64(12)
    s ^= s << np.uint64(25)
    s ^= s >> np.uint64(27)
    rng_state[i] = s
    r = s * np.uint64(2685821657736338717)
    return ((r >> np.uint64(11)) + np.uint64(1)) * (1.0 / 9007199254740993.0)


@njit(cache=True, inline="always")
def poisson_draw(lam, rng_state, i):
    if lam <= 0.0:
        return 0.0
    # inversion: rates * dt are small (well below 1) in this path, so this loop is short
    u = uniform_draw(rng_state, i)
    p = math.exp(-lam)
    c = p
    k = 0
    while u > c and k < 1000:
        k += 1
        p *= lam / k
        c += p
    return float(k)


@njit(cache=True, nogil=True)
def encode_step(rate_exc, rate_inh, phase_exc, phase_inh, rng_state, dt, mode, n_exc, n_inh):
    """One step of the encoder FPGA for one pool; see the module docstring for the arguments.

    One loop per mode: with the Poisson draws' calls in the same loop body the deterministic
    branch ran scalar (2.5 us per step of 1280 neurons); on its own it vectorizes."""
    if mode == POISSON:
        for i in range(rate_exc.shape[0]):
            re = rate_exc[i] if rate_exc[i] > 0.0 else 0.0
            ri = rate_inh[i] if rate_inh[i] > 0.0 else 0.0
            n_exc[i] = poisson_draw(re * dt, rng_state, i)
            n_inh[i] = poisson_draw(ri * dt, rng_state, i)
        return
    for i in range(rate_exc.shape[0]):
        re = rate_exc[i] if rate_exc[i] > 0.0 else 0.0
        ri = rate_inh[i] if rate_inh[i] > 0.0 else 0.0
        pe = phase_exc[i] + re * dt
        ke = np.floor(pe)  # a float: math.floor returns an int64, a conversion AVX2 cannot vectorize
        phase_exc[i] = pe - ke
        n_exc[i] = ke
        pi = phase_inh[i] + ri * dt
        ki = np.floor(pi)
        phase_inh[i] = pi - ki
        n_inh[i] = ki


@njit(cache=True, nogil=True)
def split_drive(u, rate_exc, rate_inh):
    """Signed drive u [Hz] (N,) -> excitatory and inhibitory input rates, written in place."""
    for i in range(u.shape[0]):
        if u[i] >= 0.0:
            rate_exc[i] = u[i]
            rate_inh[i] = 0.0
        else:
            rate_exc[i] = 0.0
            rate_inh[i] = -u[i]


def encoder_state(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random initial phases (so inputs to different neurons are not in lock step) and seeds."""
    seeds = rng.integers(1, np.iinfo(np.uint64).max, size=n, dtype=np.uint64, endpoint=True)
    return {
        "phase_exc": rng.uniform(0.0, 1.0, size=n),
        "phase_inh": rng.uniform(0.0, 1.0, size=n),
        "rng_state": seeds,
    }


def mode_code(mode: str | int) -> int:
    if isinstance(mode, (int, np.integer)) and int(mode) in MODES.values():
        return int(mode)
    if mode not in MODES:
        raise ValueError(f"unknown input spike mode {mode!r}; expected one of {', '.join(MODES)}")
    return MODES[mode]
