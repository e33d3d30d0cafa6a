"""compile_controller interleaves its steps across pools (nef/compile.py `_build_pools`): the
pools must come out the same bits whatever the number of workers."""

import numpy as np
import pytest

from spikeosc.factor import factor_robot
from spikeosc.nef.compile import compile_controller
from spikeosc.robots import RobotModel


def _arrays(c):
    for p in c.pools:
        yield from (p.decoders, p.rates, p.encoders, p.mesh, p.decode_error,
                    *[p.params[k] for k in sorted(p.params)])


def test_workers_change_no_bit_and_bad_workers_are_rejected():
    fac = factor_robot(RobotModel.builtin("neurobot"))
    kw = dict(neurons=24, n_mesh=4, n_test=20, candidates=3, seed=5)
    done = []
    one = compile_controller(fac, workers=1, **kw)
    three = compile_controller(fac, workers=3, progress=lambda d, t: done.append((d, t)), **kw)
    assert done == [(i + 1, len(fac.pools)) for i in range(len(fac.pools))]
    for a, b in zip(_arrays(one), _arrays(three)):
        np.testing.assert_array_equal(a, b)
    assert [p.info["reg"] for p in one.pools] == [p.info["reg"] for p in three.pools]
    assert [p.info["reg_validation"] for p in one.pools] == [p.info["reg_validation"] for p in three.pools]
    with pytest.raises(ValueError, match="workers must be at least 1"):
        compile_controller(fac, workers=0, **kw)
