"""Transport from the decoder FPGA to the host: USB bulk transfers plus a host playout buffer.

Neurogrid's output spikes reach the computer in USB bulk transfers. The host keeps a buffer deep
enough never to be starved between transfers and plays spikes out to its filter at their original
times delayed by a fixed latency L (the paper's "worst-case USB latency").

Model, in neural steps of dt: a transfer leaves after every ``usb_steps`` = T_usb/dt steps
(counted from reset), carrying every spike emitted since the previous one, so a spike of step k
reaches the host after ``wait(k) = usb_steps - 1 - (k mod usb_steps)`` steps. The host plays it at
step ``k + max(L/dt, wait(k))``: with L >= T_usb - dt the stream is delayed by exactly L and never
starved; with a shorter buffer spikes come out late, bunched at transfer times, which is what an
under-sized buffer does. T_usb = 0 (or dt) means every step is transferred at once, L = 0 no
buffer; both zero is a direct wire.

Defaults: T_usb = 1 ms, the USB full-speed frame period at which the host controller schedules
bulk transfers (high-speed microframes are 125 us, but a host application polling bulk endpoints
typically sees ~1 ms granularity); L = 2 ms, a buffer two transfers deep, so one late transfer
still does not starve it. Both are parameters; the paper gives no numbers.

Periods and latencies must be whole multiples of dt, so that "delays by exactly L" holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

DEFAULT_USB_PERIOD = 1e-3
DEFAULT_LATENCY = 2e-3


def steps_of(value: float, dt: float, what: str) -> int:
    """value / dt as an integer, or a clear error if value is not a whole number of steps."""
    if not (value >= 0 and math.isfinite(value)):
        raise ValueError(f"{what} = {value!r}; expected a non-negative number of seconds")
    n = value / dt
    k = int(round(n))
    if abs(n - k) > 1e-6 * max(1.0, n):
        raise ValueError(f"{what} = {value!r} s is not a whole number of neural steps (dt = {dt!r} s)")
    return k


@dataclass(frozen=True)
class Transport:
    """Delay table for the ring buffer the runtime kernel keeps per robot."""

    dt: float
    usb_period: float = DEFAULT_USB_PERIOD
    latency: float = DEFAULT_LATENCY

    @property
    def usb_steps(self) -> int:
        return max(1, steps_of(self.usb_period, self.dt, "usb_period"))

    @property
    def latency_steps(self) -> int:
        return steps_of(self.latency, self.dt, "latency")

    def delays(self) -> np.ndarray:
        """delay[k mod usb_steps] in steps for a spike emitted at step k."""
        U, L = self.usb_steps, self.latency_steps
        wait = U - 1 - np.arange(U)
        return np.maximum(L, wait).astype(np.int64)

    @property
    def ring_length(self) -> int:
        return int(self.delays().max()) + 1


@numba.njit(inline="always")
def transport_push(ring, k, s, delays):
    """Queue step k's output spike counts s (M,) into ring (R, M) at their playout slot."""
    R = ring.shape[0]
    slot = (k + delays[k % delays.shape[0]]) % R
    for j in range(s.shape[0]):
        ring[slot, j] += s[j]


@numba.njit(inline="always")
def transport_pop(ring, k, out):
    """Move what the host plays at step k from ring (R, M) into out (M,) and free the slot."""
    slot = k % ring.shape[0]
    for j in range(out.shape[0]):
        out[j] = ring[slot, j]
        ring[slot, j] = 0.0


class TransportBuffer:
    """Batched ring buffers (B, R, M) for use outside the fused runtime kernel (tests, tools)."""

    def __init__(self, batch: int, n_streams: int, transport: Transport):
        self.transport = transport
        self.delays = transport.delays()
        self.ring = np.zeros((batch, transport.ring_length, n_streams))
        self.k = 0

    def reset(self) -> None:
        self.ring[:] = 0.0
        self.k = 0

    def step(self, spikes: np.ndarray) -> np.ndarray:
        """Push step k's spikes (B, M), return what the host plays at step k (B, M)."""
        s = np.asarray(spikes, dtype=np.float64)
        out = np.empty_like(s)
        for b in range(s.shape[0]):
            transport_push(self.ring[b], self.k, s[b], self.delays)
            transport_pop(self.ring[b], self.k, out[b])
        self.k += 1
        return out
