"""Host filter: an exponential low-pass per output spike stream, turning spikes into rates.

The filter is the impulse response h(t) = exp(-t/tau)/tau applied to the spike train
sum_k delta(t - t_k), so its output is in Hz and a stream firing steadily at rate r settles at r.
It is discretized exactly for spikes binned at the neural step dt: with a = exp(-dt/tau),

    x[k+1] = a x[k] + (1 - a) s[k] / dt,

where s[k] is the (signed) spike count of step k. A constant input then gives
x[k] = r (1 - exp(-k dt / tau)), the continuous step response sampled without error; forward Euler
would instead put the time constant off by O(dt/tau).
"""

from __future__ import annotations

import math

import numba
import numpy as np


def filter_coefficient(dt: float, tau: float) -> float:
    """a = exp(-dt/tau); tau = 0 means no filtering (x = s/dt each step)."""
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt = {dt!r}; expected a positive number of seconds")
    if not (tau >= 0 and math.isfinite(tau)):
        raise ValueError(f"filter tau = {tau!r}; expected a non-negative number of seconds")
    return math.exp(-dt / tau) if tau > 0 else 0.0


@numba.njit(inline="always")
def lowpass_step(x, s, a, inv_dt):
    """Advance the filter state x (M,) by one step with spike counts s (M,), in place."""
    g = (1.0 - a) * inv_dt
    for j in range(x.shape[0]):
        x[j] = a * x[j] + g * s[j]


class ExponentialFilter:
    """Batched filter state (B, M) for use outside the fused runtime kernel (tests, tools)."""

    def __init__(self, batch: int, n_streams: int, dt: float, tau: float):
        self.dt = float(dt)
        self.tau = float(tau)
        self.a = filter_coefficient(dt, tau)
        self.x = np.zeros((batch, n_streams))

    def reset(self) -> None:
        self.x[:] = 0.0

    def step(self, spikes: np.ndarray) -> np.ndarray:
        """Filter one step of spike counts (B, M); returns the rates (B, M) in Hz (a view)."""
        s = np.asarray(spikes, dtype=np.float64)
        self.x *= self.a
        self.x += (1.0 - self.a) / self.dt * s
        return self.x
