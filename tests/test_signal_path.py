"""Each stage of the Neurogrid signal path on its own: decoder FPGA, transport, host filter."""

import numpy as np
import pytest

from spikeosc.signal import decoding, filters, transport


def _regular_spikes(rates, dt, steps):
    """(steps, N) 0/1 spike counts of perfectly regular trains: each neuron fires rate*T times."""
    phase = np.zeros(len(rates))
    out = np.zeros((steps, len(rates)))
    for k in range(steps):
        phase += rates * dt
        fired = phase >= 1.0
        out[k, fired] = 1.0
        phase[fired] -= 1.0
    return out


def test_quantize_fills_8_bits_per_output():
    d = np.array([[0.5, -2.0], [-1.0, 1.0], [0.25, 0.0]])
    w, m, s = decoding.quantize(d, "quantized")
    assert m[:, 0].max() == 255 and m[:, 1].max() == 255
    assert np.all(np.abs(w * s - d) <= np.abs(d).max(axis=0) / 255 / 2 + 1e-15)
    w, m, s = decoding.quantize(d, "probabilistic")
    assert set(np.unique(w)) <= {-1.0, 0.0, 1.0}
    np.testing.assert_allclose(s, np.abs(d).max(axis=0) * 256 / 255)


def test_probabilistic_decoder_mean_rate_matches_weighted_rates():
    rng = np.random.default_rng(1)
    N, M, dt, steps = 64, 3, 1e-3, 4000
    rates = rng.uniform(20, 200, N)
    d = rng.normal(0, 1e-3, (N, M))
    table = decoding.build_table([d], "probabilistic")
    spikes = _regular_spikes(rates, dt, steps)
    counts = spikes.sum(axis=0)
    streams = decoding.seed_streams(7, 1)
    total = np.zeros(M)
    for k in range(steps):
        total += decoding.decode(table, spikes[k : k + 1], streams)[0]
    # Expected signed count and its Bernoulli variance, both in 8-bit units.
    p = table.mag[:, :M] / 256.0
    sign = np.sign(d)
    expect = (counts[:, None] * p * sign).sum(axis=0)
    sd = np.sqrt((counts[:, None] * p * (1 - p)).sum(axis=0))
    z = (total - expect) / sd
    assert np.all(np.abs(z) < 4.5), z
    # And in decoder units: the rate estimate is sum_i a_i d_ij up to 8-bit rounding and noise.
    decoded = total / (steps * dt) * table.scale
    target = counts / (steps * dt) @ d
    rounding = counts.sum() / (steps * dt) * np.abs(d).max(axis=0) / 255 / 2
    tol = 4.5 * sd / (steps * dt) * table.scale + rounding
    assert np.all(np.abs(decoded - target) < tol)


@pytest.mark.parametrize("mode", ["exact", "quantized"])
def test_deterministic_modes(mode):
    rng = np.random.default_rng(2)
    d = rng.normal(0, 1.0, (10, 2))
    table = decoding.build_table([d, d[:, :1] * 2], mode)
    spikes = (rng.random((1, 20)) < 0.5).astype(float)
    out = decoding.decode(table, spikes, decoding.seed_streams(0, 1))[0]
    got = out * table.scale
    want = np.concatenate([spikes[0, :10] @ d, spikes[0, 10:] @ (2 * d[:, :1])])
    atol = 0 if mode == "exact" else spikes.sum() * np.abs(d).max() * 2 / 255
    np.testing.assert_allclose(got, want, atol=atol + 1e-12)


def test_decoder_same_seed_same_output():
    d = np.random.default_rng(3).normal(0, 1.0, (50, 3))
    table = decoding.build_table([d], "probabilistic")
    spikes = np.ones((2, 50))
    a = decoding.decode(table, spikes, decoding.seed_streams(5, 2))
    b = decoding.decode(table, spikes, decoding.seed_streams(5, 2))
    c = decoding.decode(table, spikes, decoding.seed_streams(6, 2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a[0], a[1])  # robots draw independent numbers


def test_filter_step_response_matches_tau():
    dt, tau, rate = 1e-4, 5e-3, 1.0 / 1e-4  # one spike per step: a 10 kHz stream
    f = filters.ExponentialFilter(1, 1, dt, tau)
    ks = np.arange(1, 1001)
    y = np.array([f.step(np.ones((1, 1)))[0, 0] for _ in ks])
    np.testing.assert_allclose(y, rate * (1 - np.exp(-ks * dt / tau)), rtol=1e-9)
    # 63 % of the final value at t = tau
    assert abs(y[int(round(tau / dt)) - 1] / rate - (1 - np.exp(-1))) < 1e-9


def test_filter_zero_tau_passes_rate():
    f = filters.ExponentialFilter(2, 1, 1e-3, 0.0)
    np.testing.assert_allclose(f.step(np.array([[1.0], [3.0]])), [[1e3], [3e3]])


@pytest.mark.parametrize("latency_steps", [0, 1, 7])
def test_latency_delays_by_exactly_its_value(latency_steps):
    dt = 2.5e-4
    tr = transport.Transport(dt=dt, usb_period=0.0, latency=latency_steps * dt)
    buf = transport.TransportBuffer(1, 2, tr)
    x = np.zeros((40, 2))
    x[3, 0], x[10, 1], x[11, 0] = 1.0, -2.0, 5.0
    y = np.array([buf.step(x[k : k + 1])[0] for k in range(40)])
    np.testing.assert_array_equal(y[latency_steps:], x[: 40 - latency_steps])
    assert not y[:latency_steps].any()


def test_usb_batching_without_buffer_bunches_spikes_at_transfers():
    dt = 2.5e-4
    tr = transport.Transport(dt=dt, usb_period=1e-3, latency=0.0)  # 4 steps per transfer
    buf = transport.TransportBuffer(1, 1, tr)
    x = np.ones((12, 1))
    y = np.array([buf.step(x[k : k + 1])[0, 0] for k in range(12)])
    np.testing.assert_array_equal(y, [0, 0, 0, 4] * 3)


def test_usb_with_deep_buffer_is_pure_delay():
    dt = 2.5e-4
    tr = transport.Transport(dt=dt, usb_period=1e-3, latency=2e-3)
    assert tr.ring_length == 9 and set(tr.delays()) == {8}
    buf = transport.TransportBuffer(1, 1, tr)
    x = np.random.default_rng(0).integers(0, 3, (30, 1)).astype(float)
    y = np.array([buf.step(x[k : k + 1])[0] for k in range(30)])
    np.testing.assert_array_equal(y[8:], x[:-8])


def test_transport_rejects_fractional_steps():
    with pytest.raises(ValueError, match="whole number"):
        transport.Transport(dt=1e-3, latency=1.5e-3).latency_steps
