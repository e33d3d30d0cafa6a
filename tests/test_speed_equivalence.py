"""Fast paths give the reference's numbers: the two-pass LIF step the kernels use for speed.

(The compiled closed loop's equality with the Python loop is tests/test_engine.py.)"""

import numpy as np

from spikeosc.nef.neurons import LIF


def test_two_pass_lif_step_equals_the_reference_at_1ms_with_changing_input():
    """lif_step_fast's two-pass form against the NEF one-pass `lif_step` where it is used for
    speed (dt = 1 ms, so whole-step and partial refractory steps both occur), input changing."""
    from spikeosc.nef import neurons

    rng = np.random.default_rng(5)
    N, dt = 500, 1e-3
    m = LIF()
    params = m.sample(N, rng)
    kp = m.kernel_params(params)
    a = m.state_init(N, rng)
    b = {k: v.copy() for k, v in a.items()}
    sa, sb, idx = np.zeros(N), np.zeros(N), np.zeros(N, dtype=np.int64)
    C = m.step_constants(np.vstack(kp), dt)
    spikes = 0
    for k in range(1500):
        if k % 50 == 0:
            J = m.current(rng.uniform(-1, 1, N), params)
        neurons.lif_step(a["v"], a["refr"], J, *kp, dt, sa)
        cnt = neurons.lif_step_fast(b["v"], b["refr"], J, C[0], C[1], C[2], dt, sb, idx)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(idx[:cnt], np.flatnonzero(sb))
        spikes += cnt
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert spikes > 1000
