"""Tuning: the response matrix A (points x neurons) of a pool, measured or in closed form.

`measured` does what the paper did on the chip: hold the pool's input at one point and measure
each neuron's firing rate. Every (point, neuron) pair is an independent copy of the neuron, so
all points and neurons of a pool run at once in one compiled, thread-parallel loop over points.
The QIF copies are fed through the encoder-FPGA spike generator (`spikeosc.signal.encoding`) and
the same per-neuron dynamics as the runtime kernel (`qif_block`), so the measured rates carry
the input spike noise and the conductance fluctuations the runtime will see. The LIF takes its
current directly, as in Nengo.

How a rate is measured (the models' `measure`, kernels in `spikeosc.nef.neurons`):
  0. Copies that provably never reach threshold get rate 0 without being stepped: a LIF whose
     current is below threshold, a QIF with inhibition alone whose voltage stays under its
     upper fixed point even at the least inhibition the feed can leave it (`qif_cannot_fire`
     says why that is exact). On Neurobot's mesh (seeds 0-2) that is 24-32 % of a pool's
     copies (40-50 % read silent), and the measurement takes 0.79-0.83 of the time of stepping
     every copy (one thread, pools 0-4 of seed 0). The rest run packed, each on its own, so no
     rate changes by a bit.
  1. Every copy starts in the state just after a spike at t = 0: reset voltage, a full
     refractory period, synaptic conductances at their mean for the point (what a preceding
     point of a slow sweep would leave behind), input phases at random.
  2. It runs n_settle + n_count steps. The step times each threshold crossing exactly (it
     leaves refr = tau_ref - the time since the crossing), so every spike time is known to
     floating point, not to a step.
  3. From the spikes in the window (after the settle): the mean interval is
     (t_last - t_first) / (n - 1) for n >= 2 spikes, and for one spike its time since the
     previous spike (or since the reset at t = 0); the rate is 1 / that interval. Where the
     window's open end (no spike since t_last) is longer than that interval, the neuron has
     slowed (it sits near threshold, or the spike was a transient), and the rate is the count
     n / window instead. No spike gives 0 (the neuron is below 1 / window).
A spike count over a window T quantizes rates to 1 / T (12.5 Hz for 80 ms); the intervals have
no such steps, which is what lets the window be short.

Defaults: dt = 0.5 ms, no settle, 25 ms window: 50 steps per point (the former 10 ms settle +
80 ms spike count took 180). Measured on Neurobot seed 0, 256 QIF per pool, against rates over
0.5 s as the truth (`python benchmarks/tuning_window.py --controller-file BEFORE.npz AFTER.npz
--pools 0 1 2 3 4 --truth 0.5`): the decoders as built decode the true rates at 300 held-out
points with 1.19 / 1.83 / 1.75 / 1.36 / 0.80 % error (pools 0-4, mean over outputs) against
1.19 / 1.88 / 1.76 / 1.29 / 0.81 % for the 80 ms count (mean 1.386 vs 1.385 %; decoders fit on
the truth itself: 1.15 / 1.82 / 1.71 / 1.28 / 0.78 %). Refit on 30 ms rates: 1.16 / 1.84 / 1.72 /
1.32; on 20 ms: 1.25 / 1.88 / 1.83 / 1.41. The build's own held-out score measures the test points
with 25 ms rates too, so their noise adds to it: 1.46 % vs 1.39 % before (mean of 10 outputs).
The price: a neuron whose rate stays below 1 / 25 ms = 40 Hz over the whole mesh reads silent
(1-2 of 256 per Neurobot pool; they get zero decoders). On the chip the points are sequential,
so a 10^3 mesh at 25 ms per point would take 25 s; the paper took 2-3 min.
"""

from __future__ import annotations

import numpy as np

DEFAULT_DT = 5e-4
DEFAULT_SETTLE = 0.0
DEFAULT_WINDOW = 0.025


def pool_drive(model, encoders: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Drive u (points x neurons) of a pool with unit `encoders` (N, d) at scaled inputs S (P, d)."""
    S = np.atleast_2d(np.asarray(S, dtype=float))
    return model.drive(S @ np.asarray(encoders, dtype=float).T, S.shape[1])


def analytic_rates(model, params: dict[str, np.ndarray], U: np.ndarray) -> np.ndarray:
    """Closed-form steady-state rates [Hz] for drive U (..., N)."""
    return model.rates(U, params)


def measured_rates(model, params: dict[str, np.ndarray], U: np.ndarray, *, dt: float = DEFAULT_DT,
                   t_settle: float = DEFAULT_SETTLE, t_window: float = DEFAULT_WINDOW,
                   input_mode: str | int = "deterministic", seed: int = 0,
                   prune: bool = True) -> np.ndarray:
    """Measured rates [Hz] of every neuron at every point of drive U (P, N), simulated.

    Each point is held for t_settle + t_window; the rates come from the exact spike times in
    the window (see the module docstring). `seed` fixes the input phases and, in Poisson mode,
    the input spikes (the LIF, fed a constant current from reset, needs none). `prune` (step 0
    of the module docstring) gives the same rates; False steps every copy.
    """
    U = np.ascontiguousarray(np.atleast_2d(U), dtype=np.float64)
    n_settle = int(round(t_settle / dt))
    n_count = int(round(t_window / dt))
    if n_count < 1:
        raise ValueError(f"measuring window {t_window!r} s is shorter than the step {dt!r} s")
    out = np.empty_like(U)
    seed = int(seed) % (2**63)
    # the model's own step on independent copies, fed as the runtime feeds it (neurons.py)
    model.measure(U, params, float(dt), n_settle, n_count, input_mode, seed, out, prune=prune)
    return out


def response_matrix(model, params, encoders, S, tuning: str = "measured", seed: int = 0,
                    **kwargs) -> np.ndarray:
    """A (points x neurons) at scaled inputs S, by `tuning` in {'measured', 'analytic'}."""
    U = pool_drive(model, encoders, S)
    if tuning == "analytic":
        return analytic_rates(model, params, U)
    if tuning == "measured":
        return measured_rates(model, params, U, seed=seed, **kwargs)
    raise ValueError(f"unknown tuning {tuning!r}; expected 'measured' or 'analytic'")


def mesh(d: int, n: int = 10) -> np.ndarray:
    """The n^d grid over [-1, 1]^d in scaled units, (n^d, d), last axis varying fastest."""
    g = np.linspace(-1.0, 1.0, n)
    return np.stack(np.meshgrid(*([g] * d), indexing="ij"), axis=-1).reshape(-1, d)
