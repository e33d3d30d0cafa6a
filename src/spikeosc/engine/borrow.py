"""Borrowed views: the compiled loop's arrays without reference counting.

Numba counts references to every array it holds: each call of a compiled function increments
and decrements the count of every array inside every tuple it is passed (an atomic memory
operation each), and the engine's per-robot step functions take the episode as named tuples
of ~60 arrays. Per control step that was ~300 atomic operations, 14 % of a Neurobot loop's
time (perf, 2026-12-18), more than the host's MuJoCo calls.

`borrow(x)` returns x with every array in it (recursively through tuples and named tuples)
replaced by a view of the same memory that owns no reference (meminfo and parent NULL), for
which Numba's increments and decrements are a test and a return. The caller keeps the
original alive for as long as the views are used: `run_chunk` borrows its arguments, which its
caller holds for the whole call. The arrays' data, shape and strides are untouched, so every
read and write goes to the same memory as before and the results are the same bit for bit.
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from llvmlite import ir


def _borrowed(context, builder, typ, value):
    if isinstance(typ, types.Array):
        ary = context.make_array(typ)(context, builder, value)
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()
    if isinstance(typ, types.BaseTuple) and len(typ) > 0:
        out = value
        for i, t in enumerate(typ):
            out = builder.insert_value(out, _borrowed(context, builder, t, builder.extract_value(value, i)), i)
        return out
    return value


@intrinsic
def borrow(typingctx, x):
    """x, its arrays as views that own no reference (see the module docstring)."""
    def codegen(context, builder, sig, args):
        return _borrowed(context, builder, sig.args[0], args[0])
    return x(x), codegen
