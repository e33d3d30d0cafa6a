"""MuJoCo's C functions (and a monotonic clock) callable from compiled code.

The engine's compiled backend calls mj_step, mj_kinematics, mj_comPos, mj_comVel, mj_jacSite,
mj_rne, mj_tendon, mj_makeM, mj_fullM, mj_objectVelocity and mj_contactForce from Numba through
ctypes addresses, on the raw mjModel* / mjData* addresses the bindings expose (`_address`), so
nothing returns to Python inside a chunk of control steps. The addresses travel as data (`FN`):
a ctypes function object referenced as a global would keep Numba from caching the compiled loop
to disk.

The contacts (d->ncon, d->contact and each mjContact's geom ids and efc_address) are read from
the structs' memory at offsets computed at run time from the bindings' own declarations
(`mujoco.introspect`) and checked against the bindings' values on a model with a contact
(`contact_layout`): another MuJoCo's layout gives other offsets, or a loud error, never a
silent misread.

`timers_off()`: MuJoCo's profiling timers off while the compiled loop runs (see there).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import glob
import os
import threading
import weakref
from collections import namedtuple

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

# MuJoCo's profiling timers: mj_step and the stages inside it read a clock through the global
# callback mjcb_time, which the Python bindings set, to fill mjData.timer. For a small arm the
# reads are a large part of a step: Neurobot's 2 s of physics alone (4000 mj_step, compiled
# replay) took 10.1 ms with them and 6.3 ms without (2026-12-21, load 2). Nothing in spikeosc
# reads mjData.timer, so the compiled loop runs with the callback NULL (mj_step then adds 0 to
# each timer's duration and still counts its calls) and puts it back afterwards.
_MJCB_TIME = ctypes.c_void_p.in_dll(_lib, "mjcb_time")
_TIMERS_LOCK = threading.Lock()
_timers_off_depth = 0
_timers_saved = None


@contextlib.contextmanager
def timers_off():
    """MuJoCo's profiling timers off (mjcb_time NULL) inside the block, the callback restored
    when the last such block in the process ends. Process-wide: MuJoCo run elsewhere in the
    process meanwhile (another thread) gets no timings either."""
    global _timers_off_depth, _timers_saved
    with _TIMERS_LOCK:
        if _timers_off_depth == 0:
            _timers_saved = _MJCB_TIME.value
            _MJCB_TIME.value = None
        _timers_off_depth += 1
    try:
        yield
    finally:
        with _TIMERS_LOCK:
            _timers_off_depth -= 1
            if _timers_off_depth == 0:
                _MJCB_TIME.value = _timers_saved


def timers_on() -> bool:
    """Whether MuJoCo's profiling timers run now (mjcb_time set)."""
    return _MJCB_TIME.value is not None


def _addr(lib, name: str) -> int:
    return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value


NAMES = ("mj_step", "mj_kinematics", "mj_comPos", "mj_comVel", "mj_jacSite", "mj_rne",
         "mj_tendon", "mj_makeM", "mj_fullM", "mj_objectVelocity", "mj_contactForce")
FN = np.array([_addr(_lib, n) for n in NAMES] + [_addr(_libc, "clock_gettime")], dtype=np.int64)
STEP, KIN, COMPOS, COMVEL, JACSITE, RNE, TENDON, MAKEM, FULLM, OBJVEL, CONFORCE, CLOCK = range(12)
CLOCK_MONOTONIC = 1  # Linux and macOS

# address table columns per MjData
QPOS, QVEL, CTRL, QFRC, XPOS, WARN_BADQACC, DATA, XMAT = range(8)


# An MjData's arrays live in the buffers MuJoCo allocated with it (mj_resetData and stepping
# write into them, nothing moves them), so each one's address row is read once: the bindings'
# attribute reads cost ~20 us a row, ~1 % of a 2 s Neurobot episode's compiled run.
_ROWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _row(d) -> list[int]:
    row = _ROWS.get(d)
    if row is None:
        number = d.warning.number  # a view into mjData (checked: its address is stable)
        w = int(mujoco.mjtWarning.mjWARN_BADQACC)
        row = _ROWS[d] = [d.qpos.ctypes.data, d.qvel.ctypes.data, d.ctrl.ctypes.data,
                          d.qfrc_applied.ctypes.data, d.site_xpos.ctypes.data,
                          number.ctypes.data + w * number.strides[0], d._address,
                          d.site_xmat.ctypes.data]
    return row


def addresses(ds) -> np.ndarray:
    """(len(ds), 8) int64 addresses of each MjData's arrays the compiled code reads or writes."""
    return np.array([_row(d) for d in ds], dtype=np.int64).reshape(len(ds), 8)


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
def call_objvel(typingctx, fn, m, d, objtype, objid, res, flg_local):
    """mj_objectVelocity(m, d, objtype, objid, res, flg_local): res (6,) (angular, linear)."""
    def codegen(context, builder, sig, args):
        vp = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fty = ir.FunctionType(ir.VoidType(), [vp, vp, i32, i32, vp, i32])
        f = builder.inttoptr(args[0], fty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                         builder.trunc(args[3], i32), builder.trunc(args[4], i32),
                         builder.inttoptr(args[5], vp), builder.trunc(args[6], i32)])
        return context.get_dummy_value()
    return types.none(fn, m, d, objtype, objid, res, flg_local), codegen


@intrinsic
def call_contactforce(typingctx, fn, m, d, i, res):
    """mj_contactForce(m, d, i, res): contact i's force (6,) in its frame, normal first."""
    def codegen(context, builder, sig, args):
        vp = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fty = ir.FunctionType(ir.VoidType(), [vp, vp, i32, vp])
        f = builder.inttoptr(args[0], fty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                         builder.trunc(args[3], i32), builder.inttoptr(args[4], vp)])
        return context.get_dummy_value()
    return types.none(fn, m, d, i, res), codegen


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


@intrinsic
def _i64p(typingctx, addr):
    ptr = types.CPointer(types.int64)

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
def i64(addr, n):
    return numba.carray(_i64p(addr), (n,))


@numba.njit(inline="always")
def now(fn, ts):
    """Seconds on the monotonic clock (ts: scratch int64 (2,))."""
    call_clock(fn[CLOCK], ts.ctypes.data)
    return ts[0] + 1e-9 * ts[1]


# ------------------------------------------------------------------ contacts
# byte offsets: in mjData of ncon and of the contact pointer; in mjContact of geom[0], geom[1],
# efc_address; and sizeof(mjContact)
ContactLayout = namedtuple("ContactLayout", "ncon contact size geom0 geom1 efc")
ContactLayout.__module__ = __name__  # importable by name: the disk cache pickles the type

_CTYPES = {"mjtNum": ctypes.c_double, "int": ctypes.c_int, "size_t": ctypes.c_size_t,
           "mjtSize": ctypes.c_int64, "uint64_t": ctypes.c_uint64, "uintptr_t": ctypes.c_size_t,
           "mjtByte": ctypes.c_ubyte, "mjtBool": ctypes.c_bool, "float": ctypes.c_float}
# a ball sunk into a plane, welded in place: one contact, its geoms 1 and 2 (a mark without
# collisions is geom 0), its rows after the weld's six (efc_address 6)
_CHECK_XML = """<mujoco><worldbody><geom name="mark" size="0.01" contype="0" conaffinity="0"/>
<geom name="floor" type="plane" size="1 1 0.1"/>
<body name="ball" pos="0 0 0.05"><freejoint/><geom type="sphere" size="0.1"/></body>
</worldbody><equality><weld body1="ball"/></equality></mujoco>"""


def _struct(name: str, done: dict):
    """A ctypes.Structure of the bindings' declaration of struct `name` (mujoco.introspect)."""
    from mujoco.introspect import ast_nodes, structs

    if name in done:
        return done[name]

    def ctype(t):
        if isinstance(t, ast_nodes.PointerType):
            return ctypes.c_void_p
        if isinstance(t, ast_nodes.ArrayType):
            inner = ctype(t.inner_type)
            for e in reversed(t.extents):
                inner = inner * int(e)
            return inner
        if isinstance(t, ast_nodes.ValueType):
            if t.name in _CTYPES:
                return _CTYPES[t.name]
            if t.name in structs.STRUCTS:
                return _struct(t.name, done)
        raise ImportError(f"the contact layout needs the C type {t} of {name}, not known here")

    fields = []
    for f in structs.STRUCTS[name].fields:
        if not isinstance(f, ast_nodes.StructFieldDecl):
            raise ImportError(f"{name} has a field this layout does not read ({type(f).__name__})")
        fields.append((f.name, ctype(f.type)))
    done[name] = type(name, (ctypes.Structure,), {"_fields_": fields})
    return done[name]


_LAYOUT: list = []


def contact_layout() -> ContactLayout:
    """The contacts' offsets for this MuJoCo, from the bindings' declarations, checked on a
    ball resting on a plane (one contact) against what the bindings read: ncon and its
    neighbours, the data arrays' pointers, the contact's address, ids and efc_address. Raises
    RuntimeError if any differs."""
    if _LAYOUT:
        return _LAYOUT[0]
    done: dict = {}
    D, Con = _struct("mjData", done), _struct("mjContact", done)
    lay = ContactLayout(D.ncon.offset, D.contact.offset, ctypes.sizeof(Con), Con.geom.offset,
                        Con.geom.offset + ctypes.sizeof(ctypes.c_int), Con.efc_address.offset)
    m = mujoco.MjModel.from_xml_string(_CHECK_XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    base = d._address

    def word(off, ct):
        return ct.from_address(base + off).value

    con = d.contact
    seen = {"ncon": (word(lay.ncon, ctypes.c_int), d.ncon),
            "nefc": (word(D.nefc.offset, ctypes.c_int), d.nefc),
            "qpos": (word(D.qpos.offset, ctypes.c_size_t), d.qpos.ctypes.data),
            "efc_force": (word(D.efc_force.offset, ctypes.c_size_t), d.efc_force.ctypes.data),
            "contact": (word(lay.contact, ctypes.c_size_t), con.dist.ctypes.data - Con.dist.offset)}
    if d.ncon >= 1:
        at = seen["contact"][0]
        seen.update({"geom[0]": (ctypes.c_int.from_address(at + lay.geom0).value, int(con.geom[0, 0])),
                     "geom[1]": (ctypes.c_int.from_address(at + lay.geom1).value, int(con.geom[0, 1])),
                     "efc_address": (ctypes.c_int.from_address(at + lay.efc).value, int(con.efc_address[0])),
                     "sizeof": (lay.size, con.geom.strides[0])})
    bad = [f"{k} {a} != {b}" for k, (a, b) in seen.items() if a != b]
    if d.ncon != 1 or seen["efc_address"][1] != 6 or bad:
        raise RuntimeError(f"MuJoCo {mujoco.__version__}: the contact layout read from the bindings' "
                           f"declarations does not match the bindings ({'; '.join(bad) or 'no contact'})")
    _LAYOUT.append(lay)
    return lay


@numba.njit(cache=True, nogil=True)
def pair_normal_force(fn, m, d, lay, g0, g1, wrench) -> float:
    """The summed normal force (N) of d's contacts between geoms g0 and g1 that are in the
    constraint set (efc_address >= 0), as mj_contactForce gives it; 0 without one. m, d: the
    mjModel* and mjData* addresses; lay: `contact_layout()`; wrench: (6,) scratch."""
    ncon = i32(d + lay.ncon, 1)[0]
    base = i64(d + lay.contact, 1)[0]
    total = 0.0
    for i in range(ncon):
        c = base + i * lay.size
        a, b, efc = i32(c + lay.geom0, 1)[0], i32(c + lay.geom1, 1)[0], i32(c + lay.efc, 1)[0]
        if ((a == g0 and b == g1) or (a == g1 and b == g0)) and efc >= 0:
            call_contactforce(fn[CONFORCE], m, d, i, wrench.ctypes.data)
            total += wrench[0]
    return total
