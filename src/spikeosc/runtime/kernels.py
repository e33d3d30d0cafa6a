"""Numba kernels: one fused call advances B robots' networks by one control period.

Layout. The neurons of all pools are concatenated along one axis (N = sum of pool sizes), so a
neuron model's step kernel runs once per robot per neural step over all pools together.
Per-neuron constants (encoders, drive gains, model parameters) are shared by the B robots (one
compiled file); per-robot state is (B, ...), batch first. The model's parameters travel as one
(n_params, N) array whose rows are passed to the step kernel in its documented order, so a single
compiled kernel serves both neuron models (``model`` selects the branch) and caches to disk.

Per robot and control period:
  1. scale the pool inputs to [-1, 1]; a NaN keeps the last valid scaled value (the pool centre
     before any), an out-of-range value is clipped; both are counted per pool input;
  2. drive u_i = g_i (e_i . s_pool(i)) + c_i, held for the period as the host's update to the
     encoder FPGA is (LIF: the input current, g = gain, c = bias; QIF: the signed input spike
     rate in Hz, g = r_max / sqrt(d), c = 0);
  3. n_sub = control_period / dt neural steps of: encoder FPGA (QIF only), neuron step, decoder
     FPGA, USB transport + host playout buffer, exponential filter;
  4. torque_t = sum over streams j feeding torque t of scale_j * filtered_j.

Parallelism: ``prange`` over robots. Every random number comes from the robot's own stream in
``rng`` (B,), so results are the same serial or parallel, whatever the thread schedule.

GPU port: the same layout maps to one CUDA block per robot with threads over neurons; the only
cross-neuron step is the decoder's scatter into a handful of streams (a block reduction), and the
splitmix64 streams port as they are.
"""

from __future__ import annotations

import numba
import numpy as np

from spikeosc.nef.neurons import lif_step, qif_step
from spikeosc.signal.decoding import decode_spikes
from spikeosc.signal.encoding import encode_step, split_drive
from spikeosc.signal.filters import lowpass_step
from spikeosc.signal.transport import transport_pop, transport_push

MODEL_CODE = {"lif": 0, "qif": 1}
INPUT_CODE = {"deterministic": 0, "poisson": 1}
# state rows per model: LIF (v, refr); QIF (x, ge, gi, refr, phase_e, phase_i)
N_STATE = {"lif": 2, "qif": 6}
# drive rows: 0 the held drive u; QIF also 1, 2 its excitatory / inhibitory input rates [Hz]
# and 3, 4 the step's input spike counts
N_DRIVE = {"lif": 1, "qif": 5}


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


@numba.njit(cache=True, nogil=True)
def robot_period(b, model, input_mode, u, in_idx, in_dim, lo, inv_half_span, s, sat, nan,
                 bad_steps, enc, neuron_pool, g, c, S, D, P, enc_rng, dt, n_sub, spiked,
                 dec_mode, stream_start, n_out, weight, mag, rng,
                 ring, delays, k0, play, a_filt, xf, scale, stream_torque, torque,
                 record, raster, spike_count):
    if scale_inputs(u, b, in_idx, in_dim, lo, inv_half_span, s, sat, nan):
        bad_steps[b] += 1
    drv = D[0, b]
    d = enc.shape[1]
    for i in range(enc.shape[0]):
        p = neuron_pool[i]
        acc = 0.0
        for k in range(d):
            acc += enc[i, k] * s[b, p, k]
        drv[i] = g[i] * acc + c[i]
    if model == 1:
        split_drive(drv, D[1, b], D[2, b])
    inv_dt = 1.0 / dt
    row = spiked[b]
    pb = play[b]
    for m in range(n_sub):
        k = k0 + m
        if model == 0:
            lif_step(S[0, b], S[1, b], drv, P[0], P[1], dt, row)
        else:
            encode_step(D[1, b], D[2, b], S[4, b], S[5, b], enc_rng[b], dt, input_mode,
                        D[3, b], D[4, b])
            qif_step(S[0, b], S[1, b], S[2, b], S[3, b], D[3, b], D[4, b],
                     P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10],
                     dt, row)
        n_spk = 0.0
        for i in range(row.shape[0]):
            n_spk += row[i]
        spike_count[b] += n_spk
        if record:
            for i in range(row.shape[0]):
                raster[b, m, i] = row[i]
        for j in range(pb.shape[0]):
            pb[j] = 0.0
        if n_spk > 0.0:
            decode_spikes(row, dec_mode, neuron_pool, stream_start, n_out, weight, mag, rng, b, pb)
        transport_push(ring[b], k, pb, delays)
        transport_pop(ring[b], k, pb)
        lowpass_step(xf[b], pb, a_filt, inv_dt)
    for t in range(torque.shape[1]):
        torque[b, t] = 0.0
    for j in range(scale.shape[0]):
        torque[b, stream_torque[j]] += scale[j] * xf[b, j]


@numba.njit(cache=True, nogil=True)
def control_period_serial(model, input_mode, u, in_idx, in_dim, lo, inv_half_span, s, sat, nan,
                          bad_steps, enc, neuron_pool, g, c, S, D, P, enc_rng, dt, n_sub, spiked,
                          dec_mode, stream_start, n_out, weight, mag, rng,
                          ring, delays, k0, play, a_filt, xf, scale, stream_torque, torque,
                          record, raster, spike_count):
    for b in range(u.shape[0]):
        robot_period(b, model, input_mode, u, in_idx, in_dim, lo, inv_half_span, s, sat, nan,
                     bad_steps, enc, neuron_pool, g, c, S, D, P, enc_rng, dt, n_sub, spiked,
                     dec_mode, stream_start, n_out, weight, mag, rng,
                     ring, delays, k0, play, a_filt, xf, scale, stream_torque, torque,
                     record, raster, spike_count)


@numba.njit(cache=True, nogil=True, parallel=True)
def control_period_parallel(model, input_mode, u, in_idx, in_dim, lo, inv_half_span, s, sat, nan,
                            bad_steps, enc, neuron_pool, g, c, S, D, P, enc_rng, dt, n_sub, spiked,
                            dec_mode, stream_start, n_out, weight, mag, rng,
                            ring, delays, k0, play, a_filt, xf, scale, stream_torque, torque,
                            record, raster, spike_count):
    for b in numba.prange(u.shape[0]):
        robot_period(b, model, input_mode, u, in_idx, in_dim, lo, inv_half_span, s, sat, nan,
                     bad_steps, enc, neuron_pool, g, c, S, D, P, enc_rng, dt, n_sub, spiked,
                     dec_mode, stream_start, n_out, weight, mag, rng,
                     ring, delays, k0, play, a_filt, xf, scale, stream_torque, torque,
                     record, raster, spike_count)
