"""MuJoCo's C functions (and a monotonic clock) callable from compiled code.

The engine's compiled backend calls mj_step, mj_kinematics, mj_comPos, mj_comVel, mj_jacSite,
mj_rne, mj_tendon, mj_makeM and mj_fullM from Numba through ctypes addresses, on the raw
mjModel* / mjData* addresses the bindings expose (`_address`), so nothing returns to Python
inside a chunk of control steps. The addresses travel as data (`FN`): a ctypes function object
referenced as a global would keep Numba from caching the compiled loop to disk.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


def _libmujoco() -> ctypes.CDLL:
    # the library the bindings already loaded; dlopen of the same file returns the same handle
    here = os.path.dirname(mujoco.__file__)
    found = sorted(glob.glob(os.path.join(here, "libmujoco.so*"))) or sorted(
        glob.glob(os.path.join(here, "libmujoco*.dylib")))
    if not found:
        raise ImportError("the compiled engine needs MuJoCo's shared library next to the Python bindings")
    return ctypes.CDLL(found[0])


_lib = _libmujoco()
_libc = ctypes.CDLL(ctypes.util.find_library("c") or None)


def _addr(lib, name: str) -> int:
    return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value


NAMES = ("mj_step", "mj_kinematics", "mj_comPos", "mj_comVel", "mj_jacSite", "mj_rne",
         "mj_tendon", "mj_makeM", "mj_fullM")
FN = np.array([_addr(_lib, n) for n in NAMES] + [_addr(_libc, "clock_gettime")], dtype=np.int64)
STEP, KIN, COMPOS, COMVEL, JACSITE, RNE, TENDON, MAKEM, FULLM, CLOCK = range(10)
CLOCK_MONOTONIC = 1  # Linux and macOS

# address table columns per MjData
QPOS, QVEL, CTRL, QFRC, XPOS, WARN_BADQACC, DATA, XMAT = range(8)


def addresses(ds) -> np.ndarray:
    """(len(ds), 8) int64 addresses of each MjData's arrays the compiled code reads or writes."""
    w = int(mujoco.mjtWarning.mjWARN_BADQACC)
    rows = []
    for d in ds:
        number = d.warning.number  # a view into mjData (checked: its address is stable)
        rows.append([d.qpos.ctypes.data, d.qvel.ctypes.data, d.ctrl.ctypes.data,
                     d.qfrc_applied.ctypes.data, d.site_xpos.ctypes.data,
                     number.ctypes.data + w * number.strides[0], d._address, d.site_xmat.ctypes.data])
    return np.array(rows, dtype=np.int64).reshape(len(rows), 8)


@intrinsic
def call_md(typingctx, fn, m, d):
    """void f(const mjModel*, mjData*) at address fn."""
    def codegen(context, builder, sig, args):
        vp = ir.IntType(8).as_pointer()
        fty = ir.FunctionType(ir.VoidType(), [vp, vp])
        f = builder.inttoptr(args[0], fty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return context.get_dummy_value()
    return types.none(fn, m, d), codegen


@intrinsic
def call_mdp(typingctx, fn, m, d, p):
    """void f(const mjModel*, const mjData*, mjtNum*) at address fn (mj_fullM)."""
    def codegen(context, builder, sig, args):
        vp = ir.IntType(8).as_pointer()
        fty = ir.FunctionType(ir.VoidType(), [vp, vp, vp])
        f = builder.inttoptr(args[0], fty.as_pointer())
        builder.call(f, [builder.inttoptr(a, vp) for a in args[1:]])
        return context.get_dummy_value()
    return types.none(fn, m, d, p), codegen


@intrinsic
def call_jacsite(typingctx, fn, m, d, jacp, jacr, site):
    """mj_jacSite(m, d, jacp, jacr, site); jacr 0: NULL (the translational rows alone)."""
    def codegen(context, builder, sig, args):
        vp = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fty = ir.FunctionType(ir.VoidType(), [vp, vp, vp, vp, i32])
        f = builder.inttoptr(args[0], fty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                         builder.inttoptr(args[3], vp), builder.inttoptr(args[4], vp),
                         builder.trunc(args[5], i32)])
        return context.get_dummy_value()
    return types.none(fn, m, d, jacp, jacr, site), codegen


@intrinsic
def call_rne(typingctx, fn, m, d, out):
    """mj_rne(m, d, 0, out)."""
    def codegen(context, builder, sig, args):
        vp = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fty = ir.FunctionType(ir.VoidType(), [vp, vp, i32, vp])
        f = builder.inttoptr(args[0], fty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                         ir.Constant(i32, 0), builder.inttoptr(args[3], vp)])
        return context.get_dummy_value()
    return types.none(fn, m, d, out), codegen


@intrinsic
def call_clock(typingctx, fn, ts):
    """clock_gettime(CLOCK_MONOTONIC, ts) at address fn; ts points at two int64 (s, ns)."""
    def codegen(context, builder, sig, args):
        vp = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fty = ir.FunctionType(i32, [i32, vp])
        f = builder.inttoptr(args[0], fty.as_pointer())
        builder.call(f, [ir.Constant(i32, CLOCK_MONOTONIC), builder.inttoptr(args[1], vp)])
        return context.get_dummy_value()
    return types.none(fn, ts), codegen


@intrinsic
def _f64p(typingctx, addr):
    ptr = types.CPointer(types.float64)

    def codegen(context, builder, sig, args):
        return builder.inttoptr(args[0], context.get_value_type(ptr))
    return ptr(addr), codegen


@intrinsic
def _i32p(typingctx, addr):
    ptr = types.CPointer(types.int32)

    def codegen(context, builder, sig, args):
        return builder.inttoptr(args[0], context.get_value_type(ptr))
    return ptr(addr), codegen


@numba.njit(inline="always")
def f64(addr, n):
    """The n doubles at addr as an array (a view, no copy)."""
    return numba.carray(_f64p(addr), (n,))


@numba.njit(inline="always")
def i32(addr, n):
    return numba.carray(_i32p(addr), (n,))


@numba.njit(inline="always")
def now(fn, ts):
    """Seconds on the monotonic clock (ts: scratch int64 (2,))."""
    call_clock(fn[CLOCK], ts.ctypes.data)
    return ts[0] + 1e-9 * ts[1]
