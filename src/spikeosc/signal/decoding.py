"""Decoder FPGA: weighting neuron spikes into one output spike stream per decoded sub-function.

Neurogrid's decoder FPGA stores each pool's decoding matrix W as 8-bit fixed point. When neuron i
spikes it looks up row i and, for every output j, draws an 8-bit random number r_j and emits a
spike addressed to j, carrying the sign of w_ij, if r_j < |w_ij|. Output j's spike rate is then
sum_i a_i |w_ij| / 256 (signed), in expectation, and the host multiplies the filtered rate by a
per-output scale to get back to the decoder's units.

Three modes, so each stage's cost can be measured separately:

``exact``
    every spike adds the float decoder weight d_ij; host scale 1.
``quantized``
    every spike adds the signed 8-bit integer m_ij = round(255 |d_ij| / max_i |d_ij|);
    host scale max_i |d_ij| / 255. Costs only the 8-bit rounding.
``probabilistic``
    the hardware: an output spike of +-1 with probability m_ij / 256;
    host scale 256 max_i |d_ij| / 255. Costs rounding plus Bernoulli sampling noise.

The per-output scaling ("the largest magnitude fills 8 bits") is what the hardware does to use
the full 8-bit range of every stream; an all-zero column keeps scale 0 and never fires.

The random numbers come from a per-robot splitmix64 stream held in a uint64 array, not from
numpy's global generator, so that robots stepped in parallel threads stay reproducible: the same
seed gives the same spikes whatever the thread schedule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

DECODE_MODES = ("probabilistic", "quantized", "exact")
MODE_CODE = {name: i for i, name in enumerate(DECODE_MODES)}
EXACT, QUANTIZED, PROBABILISTIC = MODE_CODE["exact"], MODE_CODE["quantized"], MODE_CODE["probabilistic"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_S8 = np.uint64(8)
_BYTE = np.uint64(0xFF)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@numba.njit(inline="always")
def rng_next(state, b):
    """Next 64-bit output of robot b's splitmix64 stream (state: uint64 (B,), advanced in place)."""
    s = state[b] + _GOLDEN
    state[b] = s
    z = (s ^ (s >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@numba.njit(inline="always")
def rng_uniform(state, b):
    """Uniform float in [0, 1) from the top 53 bits of robot b's stream."""
    return float(rng_next(state, b) >> _S11) * _INV53


def seed_streams(seed: int, batch: int) -> np.ndarray:
    """Independent per-robot stream states derived from one seed (numpy's SeedSequence spawning)."""
    ss = np.random.SeedSequence(seed)
    return np.array([c.generate_state(1, np.uint64)[0] for c in ss.spawn(batch)], dtype=np.uint64)


@dataclass(frozen=True)
class DecoderTable:
    """Decoders of all pools laid out for the kernel.

    Neurons of all pools are concatenated along one axis (N_total); pool p's outputs are the
    contiguous streams ``stream_start[p] : stream_start[p] + n_out[p]``. ``weight[i, k]`` is what a
    spike of neuron i adds to its pool's k-th stream (exact: d_ik; quantized: +-m_ik;
    probabilistic: the sign +-1 or 0), ``mag[i, k]`` the 8-bit magnitude m_ik, and ``scale[j]`` the
    host's multiplier turning stream j's filtered rate (Hz) back into decoder units.
    """

    mode: int
    neuron_pool: np.ndarray  # (N_total,) int64
    stream_start: np.ndarray  # (P,) int64
    n_out: np.ndarray  # (P,) int64
    weight: np.ndarray  # (N_total, K) float64
    mag: np.ndarray  # (N_total, K) int64, 0..255
    scale: np.ndarray  # (M,) float64

    @property
    def n_streams(self) -> int:
        return int(self.scale.shape[0])


def quantize(decoders: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(weight, mag, scale) for one pool's decoders (N, n_out) in the given mode (see module doc)."""
    if mode not in MODE_CODE:
        raise ValueError(f"decode mode {mode!r}; expected one of {', '.join(DECODE_MODES)}")
    d = np.asarray(decoders, dtype=np.float64)
    if d.ndim != 2 or not np.all(np.isfinite(d)):
        raise ValueError(f"decoders must be a finite (N, n_out) array; got shape {d.shape}")
    peak = np.abs(d).max(axis=0)
    safe = np.where(peak > 0, peak, 1.0)
    mag = np.rint(255.0 * np.abs(d) / safe).astype(np.int64)
    sign = np.sign(d)
    if mode == "exact":
        return d.copy(), mag, np.ones(d.shape[1])
    if mode == "quantized":
        return sign * mag, mag, peak / 255.0
    return sign * (mag > 0), mag, peak * 256.0 / 255.0


def build_table(pool_decoders: list[np.ndarray], mode: str) -> DecoderTable:
    """Concatenate per-pool decoders (each (N_p, n_out_p)) into one kernel table."""
    sizes = [d.shape[0] for d in pool_decoders]
    n_out = np.array([d.shape[1] for d in pool_decoders], dtype=np.int64)
    K = int(n_out.max()) if len(n_out) else 0
    N = int(sum(sizes))
    weight = np.zeros((N, K))
    mag = np.zeros((N, K), dtype=np.int64)
    scales = []
    neuron_pool = np.repeat(np.arange(len(sizes), dtype=np.int64), sizes)
    row = 0
    for d in pool_decoders:
        w, m, s = quantize(d, mode)
        weight[row : row + d.shape[0], : d.shape[1]] = w
        mag[row : row + d.shape[0], : d.shape[1]] = m
        scales.append(s)
        row += d.shape[0]
    stream_start = np.concatenate([[0], np.cumsum(n_out)[:-1]]).astype(np.int64)
    scale = np.concatenate(scales) if scales else np.zeros(0)
    return DecoderTable(MODE_CODE[mode], neuron_pool, stream_start, n_out, weight, mag, scale)


@numba.njit(inline="always")
def decode_spikes(spiked, mode, neuron_pool, stream_start, n_out, weight, mag, rng, b, out):
    """Add the decoder FPGA's output for one step's spike counts (N_total,) of robot b into out (M,).

    out receives signed spike counts per stream (exact: weighted sums). A neuron that spiked c
    times in the step (possible only when dt is coarse) is looked up c times, as the FPGA would.
    """
    decode_listed(spiked, _arange(spiked.shape[0]), spiked.shape[0], mode, neuron_pool,
                  stream_start, n_out, weight, mag, rng, b, out)


@numba.njit(inline="always")
def _arange(n):
    return np.arange(n)


@numba.njit(inline="always")
def decode_listed(spiked, idx, count, mode, neuron_pool, stream_start, n_out, weight, mag, rng,
                  b, out):
    """`decode_spikes` over the neurons idx[:count] only (the ones that spiked), in that order."""
    for q in range(count):
        i = idx[q]
        c = spiked[i]
        if c <= 0.0:
            continue
        p = neuron_pool[i]
        j0 = stream_start[p]
        K = n_out[p]
        if mode == PROBABILISTIC:
            reps = int(c + 0.5)
            for _ in range(reps):
                bits = np.uint64(0)
                left = 0
                for k in range(K):
                    if left == 0:
                        bits = rng_next(rng, b)
                        left = 8
                    r = np.int64(bits & _BYTE)
                    bits = bits >> _S8
                    left -= 1
                    if r < mag[i, k]:
                        out[j0 + k] += weight[i, k]
        else:
            for k in range(K):
                out[j0 + k] += c * weight[i, k]


@numba.njit(nogil=True, fastmath={"reassoc", "contract"})
def decode_dense(spiked, weight_t, pool_start, stream_start, n_out, out):
    """Exact and quantized modes as one dense product: out[j0 + k] += sum over pool p's neurons
    of spiked[i] weight_t[k, i] (weight_t: the table's weight transposed, (K, N_total)).

    The fast runtime path's decoder (docs/precision.md): no spike list is needed, and with the
    sum's reassociation allowed it vectorizes. The same sum as `decode_listed` in another order,
    so it differs from it by rounding only (relative ~1e-16 per step). The probabilistic mode
    draws per spike in index order and has no dense form."""
    for p in range(n_out.shape[0]):
        i0, i1 = pool_start[p], pool_start[p + 1]
        sp = spiked[i0:i1]
        j0 = stream_start[p]
        for k in range(n_out[p]):
            w = weight_t[k, i0:i1]
            acc = 0.0
            for i in range(i1 - i0):
                acc += sp[i] * w[i]
            out[j0 + k] += acc


@numba.njit
def decode_batch(spiked, table_mode, neuron_pool, stream_start, n_out, weight, mag, rng, out):
    """decode_spikes for each robot of a (B, N_total) spike array into out (B, M); for tests."""
    for b in range(spiked.shape[0]):
        decode_spikes(spiked[b], table_mode, neuron_pool, stream_start, n_out, weight, mag, rng, b,
                      out[b])


def decode(table: DecoderTable, spiked: np.ndarray, rng: np.ndarray) -> np.ndarray:
    """Signed output spike counts (B, M) for spike counts (B, N_total); rng (B,) uint64 advanced."""
    spiked = np.ascontiguousarray(spiked, dtype=np.float64)
    out = np.zeros((spiked.shape[0], table.n_streams))
    decode_batch(spiked, table.mode, table.neuron_pool, table.stream_start, table.n_out,
                 table.weight, table.mag, rng, out)
    return out
