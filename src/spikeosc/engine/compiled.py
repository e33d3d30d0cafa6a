"""The compiled backend: whole chunks of an episode's control steps in one Numba call.

`run_loop` (the Python backend) spends ~100 us of Python per control step on microseconds of
arithmetic. Here the same steps run in Numba and MuJoCo's C functions are called from the
compiled code (`spikeosc.engine.mujoco_c`), so nothing returns to Python until a chunk ends
(`progress_every` steps; the progress callback runs between chunks).

Robots on threads (`run(parallel=...)`, default from PARALLEL_MIN_B robots): steps 2 and 4
below run as a Numba parfor over robots (`_control_parallel`, `_plant_parallel`), the other
steps stay serial, so a stop happens at the same step for all robots as on one thread. A
parfor takes only flat named tuples into its threads, so what the robot loop reads is flat: a
controller as six slots (a network's six groups, or one named tuple and five Off), the host
terms as MAX_TERMS slots, per-robot scratch (`Scratch`) and one host MjData per robot. Each
robot's step is a called function, not inlined into the parfor (inlined, its writes were
lost). Every robot's arithmetic and random streams are its own, so the log is the same bit for
bit on threads or on one (tests/test_engine.py).

Each component of the episode gives this backend a named tuple (`compiled_params()`, or the
neural controller's `network`, a `kernels.Network`), and the compiled loop picks the law for it
by its class (`controller_torque`, `host_torque`, `record`, `target_step` below: one line per
component kind).
The laws themselves are the ones the Python components call: `control.osc.task_force`,
`pose_force`, `tracking_force`, `analytical_torque`, `damping_torque`,
`control.nullspace.posture_torque`, the network kernels, the adaptive pool's
`runtime.adaptive.adaptive_robot`, and the plant's `spikeosc.sim.physics`. So the two backends
give the same numbers bit for bit wherever the host kinematics agree (tests/test_engine.py,
tests/test_pose_compiled.py, tests/test_adaptive_compiled.py).

One control step k, for the B robots (the order of `run_loop`):
  1. screen the readings (`physics.screen_readings`); stop if one coordinate was unreadable for
     more than MAX_FAULT_RUN steps in a row; an online target's x_des and xdot_des per robot
     from the plant's MjData (`target_step`: the drawing's `control.drawing.surface_targets`);
  2. per robot: host kinematics at the measured q (x, J, and Gamma_g or M where a component needs
     them; J m x n, m the PD's task dimension, with R for the pose task), xdot = J qdot and f*
     (`control.osc.task_force`, TaskPD's law, or `pose_force`, PosePD's, with the orientation
     error logged; with the Tracking terms unclipped, then `control.osc.tracking_force` on the
     robot's rows of the terms' state, State.x_prev, z, started), the controller's
     torque (timed), the host terms' torques added, the reference torque, the log (its true x,
     `Plant.site_x`, is read in step 4 from the first substep's forward pass, `x_in_step`);
  3. the recorders (the spike raster; the drawing's scene recorder, which also sets the pen
     friction and moves the shaker for the next period); stop on a non-finite command;
  4. per robot: the plant (delivered torque, asymmetric friction, MuJoCo substeps, sensing,
     sensor faults from the plant's own random stream, drawn up front in its order);
  5. the divergence guard on the new state (`sim.loop.DivergenceGuard`'s bounds); its reason
     is then worded by the guard itself from the stopped plant, so both backends say the same.
"""

from __future__ import annotations

import functools
from collections import namedtuple

import mujoco
import numba
import numpy as np
from numba.extending import overload

from spikeosc.control.nullspace import PostureParams, posture_torque
from spikeosc.control.osc import (AnalyticalParams, DampingParams, PDParams, analytical_torque,
                                  damping_torque, inertia_torque, pd_force, pose_force, task_force,
                                  task_velocity, tracking_force, vector_norm)
from spikeosc.engine import mujoco_c as C
from spikeosc.engine.borrow import borrow
from spikeosc.engine.recorders import RasterParams
from spikeosc.runtime import kernels
from spikeosc.runtime.adaptive import AdaptiveParams, adaptive_robot
from spikeosc.sim import physics


def _tuple(name: str, fields: str) -> type:
    cls = namedtuple(name, fields.split())
    cls.__module__ = __name__  # importable by name: the disk cache pickles the type
    return cls


# The episode as data, a few named groups (fields documented where they are filled, `_groups`).
Mj = _tuple("Mj", "fn m_plant m_host plant host qpos_adr dof_adr act A AT Ainv AinvT exact site nv "
                  "nq nu gear substeps want_g want_m x_in_step")
PlantParams = _tuple("PlantParams", "limit_on limit motor_on tau_lin friction_on any_delta delta "
                                    "v_scale quantize_on res filter_on alpha period fault_on fault_u")
Task = _tuple("Task", "kp kv force_limit x_des n_sub k_net0 has_terms has_ref track kv_ff ki cap limit "
                      "integral dt dim ko kw R_des online own_law")
Guard = _tuple("Guard", "lo hi max_speed max_error max_fault_run")
State = _tuple("State", "qm qd qd_est q_prev q_true qd_true last_q last_qd run faults readings "
                        "clipped clip_comp x ctrl_time counts stop x_prev z started")
Log = _tuple("Log", "q q_meas x f tau tau_ctrl tau_ref orientation_error")
Scratch = _tuple("Scratch", "J G M jacp full bias x part acc td v xdot ts tau zero3 fric err R v_des")  # per robot
Off = _tuple("Off", "off")  # an absent reference, no host terms, no recorders

MAX_TERMS = 3  # host-term slots: PostureTask, TaskDamping and an AdaptiveTerm (any kinds, in order)
# stop codes (State.stop = [step, code, robot, coordinate])
BLIND, BAD_COMMAND, BAD_STATE = 1, 2, 3
# State.counts: controller calls, plant steps
CALLS, PLANT_STEPS = 0, 1


# ------------------------------------------------------------------ component laws, by kind
# A controller travels as six slots: a neural controller's six network groups (kernels.Network
# unpacked), or its one named tuple and five Off. A parfor takes flat named tuples into its
# threads, not nested ones (a Network is a tuple of tuples), so nothing the robots' parallel
# loop reads is nested: controllers as slots, host terms as MAX_TERMS slots.
def controller_torque(c, b, k_net, q, f, J, G, M, out):
    """Robot b's controller torque (n,) into out; c: the controller's six slots (resolved at
    compile time by the class of c[0])."""


@overload(controller_torque)
def _controller_torque(c, b, k_net, q, f, J, G, M, out):
    cls = getattr(c[0], "instance_class", None)
    if cls is kernels.Inputs:
        def neural(c, b, k_net, q, f, J, G, M, out):
            kernels.set_robot_inputs(c[0].u, b, q, f)
            kernels.period_of_groups(b, c[0], c[1], c[2], c[3], c[4], c[5], k_net)
            o = c[4].out
            for i in range(out.shape[0]):
                out[i] = o[b, i]
        return neural
    if cls is AnalyticalParams:
        def analytical(c, b, k_net, q, f, J, G, M, out):
            if c[0].inertia:
                inertia_torque(J, M, G, c[0].scale, f, out)
            else:
                analytical_torque(J, G, f, out)
        return analytical
    if cls is Off:
        return lambda c, b, k_net, q, f, J, G, M, out: None
    return None


def host_torque(term, b, k, J, M, q, qd, f, out):
    """A host term's torque (n,) for robot b at control step k into out."""


@overload(host_torque)
def _host_torque(term, b, k, J, M, q, qd, f, out):
    cls = getattr(term, "instance_class", None)
    if cls is PostureParams:
        def posture(term, b, k, J, M, q, qd, f, out):
            posture_torque(J, M, q, qd, term.rest, term.kp, term.kd, out)
        return posture
    if cls is DampingParams:
        def damping(term, b, k, J, M, q, qd, f, out):
            damping_torque(J, qd, term.kv, out)
        return damping
    if cls is AdaptiveParams:  # its period k runs the transport's steps from k0 + k n_sub
        def adaptive(term, b, k, J, M, q, qd, f, out):
            adaptive_robot(term, b, term.k0 + k * term.n_sub, q, qd, J, f, out)
        return adaptive
    if cls is Off:
        return lambda term, b, k, J, M, q, qd, f, out: None
    return None


def record(rec, k, ctrl):
    """A recorder's work after control step k."""


@overload(record)
def _record(rec, k, ctrl):
    from spikeosc.robots.drawing_scene import SceneParams, scene_record  # (drawing_scene imports the engine)

    cls = getattr(rec, "instance_class", None)
    if cls is SceneParams:
        def scene(rec, k, ctrl):
            scene_record(rec, k)
        return scene
    if cls is RasterParams:
        def raster(rec, k, ctrl):
            if rec.k0 <= k < rec.k1:
                src = ctrl[1].raster  # the network's neurons group
                dst = rec.out[k - rec.k0]
                for s in range(dst.shape[0]):
                    for i in range(dst.shape[1]):
                        c = src[0, s, i]
                        dst[s, i] = 255 if c > 255.0 else np.uint8(c)
        return raster
    if cls is Off:
        return lambda rec, k, ctrl: None
    return None


def target_step(tg, k, x_des, v_des):
    """An online target's x_des, v_des (B, 3) at control step k; nothing for a target given up
    front (x_des filled before the run, v_des zero)."""


@overload(target_step)
def _target_step(tg, k, x_des, v_des):
    from spikeosc.control.drawing import SurfaceParams, surface_targets  # (drawing imports the engine)

    cls = getattr(tg, "instance_class", None)
    if cls is SurfaceParams:
        def surface(tg, k, x_des, v_des):
            surface_targets(tg, k, x_des, v_des)
        return surface
    if cls is Off:
        return lambda tg, k, x_des, v_des: None
    return None


def _unrolled(name: str, head: str, body: str, count: int):
    """A function `name(seq, <head>)` that runs `body` for seq[0], seq[1], ... in order (the
    component tuples are heterogeneous, one named-tuple type per kind, so the loop over them is
    written out per length at compile time; `{i}` in body is the index, `{first}` whether it is
    the first one written)."""
    lines = [f"def {name}(seq, {head}):"]
    for j, i in enumerate(count):
        lines.append(body.format(i=i, first=j == 0))
    lines.append("    return None")
    scope = {"host_torque": host_torque, "record": record}
    exec("\n".join(lines), scope)
    return scope[name]


def _present(seq) -> list[int]:
    """The indices of seq's members that are not Off (the empty slots), at compile time."""
    return [i for i, t in enumerate(seq.types) if getattr(t, "instance_class", None) is not Off]


def host_sum(seq, b, k, J, M, q, qd, f, td, acc):
    """acc = the sum of the host terms' torques (seq, Off slots skipped) for robot b at control
    step k, in the episode's order (as run_loop's); acc is left alone without terms."""


@overload(host_sum)
def _host_sum(seq, b, k, J, M, q, qd, f, td, acc):
    body = ("    host_torque(seq[{i}], b, k, J, M, q, qd, f, td)\n"
            "    for j in range(acc.shape[0]):\n"
            "        acc[j] = td[j] if {first} else acc[j] + td[j]")
    return _unrolled("host_sum", "b, k, J, M, q, qd, f, td, acc", body, _present(seq))


def record_all(seq, k, ctrl):
    """Every recorder's (seq) work after control step k, in the episode's order."""


@overload(record_all)
def _record_all(seq, k, ctrl):
    return _unrolled("record_all", "k, ctrl", "    record(seq[{i}], k, ctrl)", _present(seq))


# ------------------------------------------------------------------ the loop
@numba.njit(inline="always")
def _map(M, v, out, exact):
    """out = M v. exact (`exact_map`): in order, the same bits as BLAS's product, which RobotModel's
    NumPy uses (each output sums at most two exact +-1 terms, so no order or FMA can differ), at a
    tenth of a BLAS call's cost; otherwise through BLAS (np.dot) as RobotModel does."""
    if exact:
        for i in range(M.shape[0]):
            acc = 0.0
            for j in range(M.shape[1]):
                acc += M[i, j] * v[j]
            out[i] = acc
    else:
        out[:] = np.dot(M, v)


@numba.njit(inline="always")
def _host(mj, hb, q, x, J, G, M, jacp, full, bias, sc, R):
    """x, J (and Gamma_g, M) at measured q, as RobotModel.task_terms / mass_matrix compute them,
    on host scratch data hb (row of mj.host); sc: (n,) scratch. With J 6 x n (the pose task) as
    RobotModel.pose_terms: mj_jacSite's jacr rows after jacp's (jacp (6 nv,)), and R the site's
    orientation (site_xmat)."""
    n = mj.qpos_adr.shape[0]
    h = mj.host[hb]
    hp = C.f64(h[C.QPOS], mj.nq)
    hv = C.f64(h[C.QVEL], mj.nv)
    _map(mj.Ainv, q, sc, mj.exact)
    for i in range(n):
        hp[mj.qpos_adr[i]] = sc[i]
    for i in range(mj.nv):
        hv[i] = 0.0
    C.call_md(mj.fn[C.KIN], mj.m_host, h[C.DATA])
    C.call_md(mj.fn[C.COMPOS], mj.m_host, h[C.DATA])
    rows = J.shape[0]
    jacr = jacp.ctypes.data + 24 * mj.nv if rows == 6 else 0
    C.call_jacsite(mj.fn[C.JACSITE], mj.m_host, h[C.DATA], jacp.ctypes.data, jacr, mj.site)
    xs = C.f64(h[C.XPOS] + 24 * mj.site, 3)
    for i in range(3):
        x[i] = xs[i]
    if rows == 6:
        xm = C.f64(h[C.XMAT] + 72 * mj.site, 9)
        for i in range(3):
            for j in range(3):
                R[i, j] = xm[3 * i + j]
    if mj.exact:  # J = jacp[:, dof_adr] Ainv, row by row (rows of J: Ainv^T jacp_row)
        for r in range(rows):
            for c in range(n):
                acc = 0.0
                for i in range(n):
                    acc += jacp[r * mj.nv + mj.dof_adr[i]] * mj.Ainv[i, c]
                J[r, c] = acc
    else:
        Jd = np.empty((rows, n))
        for r in range(rows):
            for i in range(n):
                Jd[r, i] = jacp[r * mj.nv + mj.dof_adr[i]]
        J[:, :] = np.dot(Jd, mj.Ainv)
    if mj.want_g:  # (cvel and cdof_dot are zero on host data, mj_comVel ran once: `_host_data`)
        C.call_rne(mj.fn[C.RNE], mj.m_host, h[C.DATA], bias.ctypes.data)
        for i in range(n):
            sc[i] = bias[mj.dof_adr[i]]
        _map(mj.AinvT, sc, G, mj.exact)
    if mj.want_m:
        C.call_md(mj.fn[C.TENDON], mj.m_host, h[C.DATA])
        C.call_md(mj.fn[C.MAKEM], mj.m_host, h[C.DATA])
        C.call_mdp(mj.fn[C.FULLM], mj.m_host, h[C.DATA], full.ctypes.data)
        Md = np.empty((n, n))
        for r in range(n):
            for c in range(n):
                Md[r, c] = full[mj.dof_adr[r], mj.dof_adr[c]]
        M[:, :] = np.dot(np.dot(mj.AinvT, Md), mj.Ainv)


@numba.njit(inline="always")
def _plant_x(mj, b, out):
    """Robot b's end-effector position at the plant's present state into out: MuJoCo's
    kinematics on the plant's own MjData (`Plant.site_x`; what its next mj_step computes)."""
    p = mj.plant[b]
    C.call_md(mj.fn[C.KIN], mj.m_plant, p[C.DATA])
    xs = C.f64(p[C.XPOS] + 24 * mj.site, 3)
    for i in range(3):
        out[i] = xs[i]


@numba.njit(cache=True, nogil=True)  # a call, not inlined: a parfor body must not see its writes (they were lost)
def _control_robot(b, k, k_net, mj, task, st, log, sc, c, ref, t0, t1, t2, lm, ls):
    """Step 2 for robot b: host kinematics, f*, the controller (timed), host terms, reference, log.
    Touches only robot b's rows (and its host scratch data), so robots may run on threads. With
    task.own_law the analytical laws' J and Gamma_g come from their own robot model (lm, its
    scratch ls), as the Python AnalyticalController computes them, not from the plant's."""
    n = st.qm.shape[1]
    hb = np.int64(b) if mj.host.shape[0] > 1 else np.int64(0)  # typed: a prange index may be unsigned
    J, G, M, xb, part, acc, td, v = sc.J[b], sc.G[b], sc.M[b], sc.x[b], sc.part[b], sc.acc[b], sc.td[b], sc.v[b]
    _host(mj, hb, st.qm[b], xb, J, G, M, sc.jacp[b], sc.full[b], sc.bias[b], v, sc.R[b])
    Jl, Gl, Ml = J, G, M
    if task.own_law:
        Jl, Gl, Ml = ls.J[b], ls.G[b], ls.M[b]
        _host(lm, hb, st.qm[b], ls.x[b], Jl, Gl, Ml, ls.jacp[b], ls.full[b], ls.bias[b], v, ls.R[b])
    for i in range(3):
        st.x[b, i] = xb[i]
    fb = log.f[k, b]
    x_des = task.x_des[k, b]
    if task.dim == 6:  # PosePD: clipped here, or unclipped for its Tracking terms to clip
        mask = pose_force(xb, sc.R[b], J, st.qd[b], x_des, task.R_des, task.kp, task.kv,
                          task.ko, task.kw, task.limit, not task.track, sc.xdot[b], sc.err[b], fb)
        log.orientation_error[k, b] = vector_norm(sc.err[b][3:])
    if task.track:  # with its Tracking terms: the PD unclipped, then the terms clip
        xd, err = sc.xdot[b], sc.err[b]
        if task.dim == 3:
            task_velocity(J, st.qd[b], xd)
            pd_force(xb, xd, x_des, sc.zero3, task.kp, task.kv, np.inf, fb)
            for i in range(3):
                err[i] = x_des[i] - xb[i]
        mask = tracking_force(fb, x_des, err, sc.v_des[b], task.online, st.started[b] == 0, st.x_prev[b],
                              st.z[b], task.kv_ff, task.ki, task.cap, task.limit, task.integral,
                              task.dt)
        st.started[b] = 1
    elif task.dim == 3:
        mask = task_force(xb, J, st.qd[b], x_des, sc.v_des[b], task.kp, task.kv,
                          task.force_limit, sc.xdot[b], fb)
    if mask:
        st.clipped[b] += 1
        for i in range(fb.shape[0]):
            if mask >> i & 1:
                st.clip_comp[b, i] += 1
    t_start = C.now(mj.fn, sc.ts[b])
    controller_torque(c, b, k_net, st.qm[b], fb, Jl, Gl, Ml, part)
    st.ctrl_time[b] += C.now(mj.fn, sc.ts[b]) - t_start
    if task.has_terms:
        for i in range(n):
            log.tau_ctrl[k, b, i] = part[i]
            acc[i] = 0.0
        host_sum((t0, t1, t2), np.int64(b), k, J, M, st.qm[b], st.qd[b], fb, td, acc)
        for i in range(n):
            part[i] = part[i] + acc[i]
    for i in range(n):
        sc.tau[b, i] = part[i]
        log.tau[k, b, i] = part[i]
        log.q_meas[k, b, i] = st.qm[b, i]
    for i in range(n):
        log.q[k, b, i] = st.q_true[b, i]
    if not mj.x_in_step:  # else the plant's first substep gives it (`_plant_step`)
        _plant_x(mj, b, log.x[k, b])
    if task.has_ref:
        controller_torque((ref,), b, k_net, st.qm[b], fb, Jl, Gl, Ml, log.tau_ref[k, b])


@numba.njit(cache=True, nogil=True)  # a call, not inlined: a parfor body must not see its writes (they were lost)
def _plant_step(mj, pl, st, log, k, b, tau, td, v, fr):
    """Plant.step for robot b, then Plant._measure (with the pre-drawn sensor faults of step k);
    td, v: (n,) and fr: (3, n) scratch. Touches only robot b's rows and MjData. With mj.x_in_step the log's
    true x of step k is read after the first substep: its forward pass has just run MuJoCo's
    kinematics at the state the step started from, the state logged at step k."""
    n = mj.qpos_adr.shape[0]
    p = mj.plant[b]
    physics.delivered_torque(tau, pl.limit_on, pl.limit, pl.motor_on, pl.tau_lin, td)
    qf = C.f64(p[C.QFRC], mj.nv)
    pv = C.f64(p[C.QVEL], mj.nv)
    if mj.nu > 0:
        c = C.f64(p[C.CTRL], mj.nu)
        for i in range(n):
            c[mj.act[i]] = td[i] / mj.gear[i]
    else:
        physics.matvec(mj.AT, td, v)  # physics.joint_force, into scratch
        for i in range(n):
            qf[mj.dof_adr[i]] = v[i]
    if pl.friction_on and pl.any_delta:
        vd, w, extra = fr[0], fr[1], fr[2]
        for i in range(n):
            vd[i] = pv[mj.dof_adr[i]]
        physics.asymmetric_friction_into(mj.A, mj.AT, vd, pl.delta, pl.v_scale, w, extra)
        for i in range(n):
            qf[mj.dof_adr[i]] = extra[i] if mj.nu > 0 else v[i] + extra[i]
    for s in range(mj.substeps):
        C.call_md(mj.fn[C.STEP], mj.m_plant, p[C.DATA])
        if s == 0 and mj.x_in_step:
            xs = C.f64(p[C.XPOS] + 24 * mj.site, 3)
            for i in range(3):
                log.x[k, b, i] = xs[i]
    # the true state (Plant.q, Plant.qdot): sensed now, read by the guard and the next step's log
    q_true, qdot_true = st.q_true[b], st.qd_true[b]
    physics.coordinates_into(mj.A, C.f64(p[C.QPOS], mj.nq), mj.qpos_adr, q_true)
    physics.coordinates_into(mj.A, pv, mj.dof_adr, qdot_true)
    physics.sense(q_true, qdot_true, pl.quantize_on, pl.res, pl.filter_on, pl.alpha, pl.period,
                  st.q_prev[b], st.qd_est[b], st.qm[b])
    for i in range(n):
        st.qd[b, i] = st.qd_est[b, i]
    if pl.fault_on:
        for i in range(n):
            if pl.fault_u[k, b, i] < 0.0:  # pre-drawn: negative marks a fault
                st.qm[b, i] = np.nan
                st.qd[b, i] = np.nan


# The same two functions inlined, for the robots on one thread (run_chunk's serial path): a call
# passes the ~60 arrays of its named tuples as ~500 words on the stack, ~0.8 us per control step
# of a Neurobot (measured: loop / physics 1.51 -> 1.33 with borrowed arrays). One source, two
# compilations; the parfor needs the called form.
_control_robot_inline = numba.njit(inline="always")(_control_robot.py_func)
_plant_step_inline = numba.njit(inline="always")(_plant_step.py_func)


@numba.njit(cache=True, nogil=True, parallel=True)
def _control_parallel(k, k_net, mj, task, st, log, sc, c0, c1, c2, c3, c4, c5, ref, t0, t1, t2, lm, ls):
    # every argument a flat named tuple (what a parfor takes into its threads); the slots are
    # tupled again inside each robot's iteration
    for b in numba.prange(st.qm.shape[0]):
        _control_robot(b, k, k_net, mj, task, st, log, sc, (c0, c1, c2, c3, c4, c5), ref, t0, t1, t2, lm, ls)


@numba.njit(cache=True, nogil=True, parallel=True)
def _plant_parallel(mj, pl, st, log, k, sc):
    for b in numba.prange(st.qm.shape[0]):
        _plant_step(mj, pl, st, log, k, b, sc.tau[b], sc.td[b], sc.v[b], sc.fric[b])


@numba.njit(inline="always")
def _state_bad(mj, guard, st, x_des_k):
    """True where DivergenceGuard.check_state would give a reason (x_des_k: (B, 3))."""
    B, n = st.qm.shape
    for b in range(B):
        if C.i32(mj.plant[b, C.WARN_BADQACC], 1)[0] > 0:
            return True
    for b in range(B):
        q, qd = st.q_true[b], st.qd_true[b]
        for i in range(n):
            if not (np.isfinite(q[i]) and np.isfinite(qd[i])):
                return True
            if q[i] < guard.lo[i] or q[i] > guard.hi[i] or abs(qd[i]) > guard.max_speed:
                return True
        e = 0.0
        for i in range(3):
            d = st.x[b, i] - x_des_k[b, i]
            e += d * d
        if np.sqrt(e) > guard.max_error:
            return True
    return False


@numba.njit(inline="always")
def _chunk(k_begin, k_end, parallel, mj, pl, task, guard, st, log, sc, c, ref, t, recs, tg, lm, ls):
    """Control steps k_begin..k_end-1 of the episode; returns the next step to run (k_end, or
    the step after a stop, with State.stop filled). c: the controller's six slots, t: the host
    terms' MAX_TERMS slots, tg: the online target (or Off); lm, ls: the analytical laws' own robot
    model and its scratch (task.own_law; else mj and sc, unused); parallel: steps 2 and 4 with the
    robots on Numba's threads."""
    # views without reference counts (`borrow`: the caller holds the arrays for this call)
    mj, pl, task, guard, st, log, sc, c, ref, t, recs, tg, lm, ls = borrow((mj, pl, task, guard, st, log, sc,
                                                                            c, ref, t, recs, tg, lm, ls))
    B, n = st.qm.shape
    for k in range(k_begin, k_end):
        worst = physics.screen_readings(st.qm, st.qd, st.last_q, st.last_qd, st.run, st.faults,
                                        st.readings)
        if worst >= 0 and st.run[worst // n, worst % n] > guard.max_fault_run:
            st.stop[0], st.stop[1], st.stop[2], st.stop[3] = k, BLIND, worst // n, worst % n
            return k
        target_step(tg, k, task.x_des[k], sc.v_des)
        k_net = task.k_net0 + k * task.n_sub
        if parallel:
            _control_parallel(k, k_net, mj, task, st, log, sc, c[0], c[1], c[2], c[3], c[4], c[5],
                              ref, t[0], t[1], t[2], lm, ls)
        else:
            for b in range(B):
                _control_robot_inline(b, k, k_net, mj, task, st, log, sc, c, ref, t[0], t[1], t[2], lm, ls)
        st.counts[CALLS] += 1
        record_all(recs, k, c)
        for b in range(B):
            for i in range(n):
                if not np.isfinite(sc.tau[b, i]):
                    st.stop[0], st.stop[1], st.stop[2], st.stop[3] = k + 1, BAD_COMMAND, b, i
                    if mj.x_in_step:  # no plant step follows to give step k's x
                        for r in range(B):
                            _plant_x(mj, r, log.x[k, r])
                    return k + 1
        if parallel:
            _plant_parallel(mj, pl, st, log, k, sc)
        else:
            for b in range(B):
                _plant_step_inline(mj, pl, st, log, k, b, sc.tau[b], sc.td[b], sc.v[b], sc.fric[b])
        st.counts[PLANT_STEPS] += 1
        if _state_bad(mj, guard, st, task.x_des[k]):
            st.stop[0], st.stop[1], st.stop[2], st.stop[3] = k + 1, BAD_STATE, -1, -1
            return k + 1
    return k_end


# The two entry points: `_chunk` inlined with `parallel` a constant, so each compiles only its own
# path of steps 2 and 4 (Numba prunes the other branch before typing it). A one-thread episode
# then never compiles the parfors, which were ~half of a cold compile (Neurobot analytical, cold
# cache, load ~2: 99 s with both paths in one function, 54 s with the serial path alone).
@numba.njit(cache=True, nogil=True)
def run_chunk(k_begin, k_end, mj, pl, task, guard, st, log, sc, c, ref, t, recs, tg, lm, ls):
    """`_chunk` with the robots on one thread."""
    return _chunk(k_begin, k_end, False, mj, pl, task, guard, st, log, sc, c, ref, t, recs, tg, lm, ls)


@numba.njit(cache=True, nogil=True)
def run_chunk_threads(k_begin, k_end, mj, pl, task, guard, st, log, sc, c, ref, t, recs, tg, lm, ls):
    """`_chunk` with steps 2 and 4 as parfors over the robots."""
    return _chunk(k_begin, k_end, True, mj, pl, task, guard, st, log, sc, c, ref, t, recs, tg, lm, ls)


# ------------------------------------------------------------------ Python side
class NotCompiled(Exception):
    """An episode component the compiled backend has no implementation for (the message says
    which); `engine.run(backend="auto")` then uses the Python backend."""


def controller_params(ctrl, what: str = "controller"):
    """The compiled form of a controller: a neural controller's `network`, or `compiled_params()`."""
    net = getattr(ctrl, "network", None)
    if isinstance(net, kernels.Network) and hasattr(ctrl, "advanced") and hasattr(ctrl, "transport_step"):
        return net
    fn = getattr(ctrl, "compiled_params", None)
    if fn is not None:
        p = fn()
        if isinstance(p, AnalyticalParams):
            return p
    raise NotCompiled(f"the {what} {type(ctrl).__name__} has no compiled implementation")


def term_params(term):
    fn = getattr(term, "compiled_params", None)
    p = fn() if fn is not None else None
    if not isinstance(p, (PostureParams, DampingParams, AdaptiveParams)):
        raise NotCompiled(f"the host term {type(term).__name__} has no compiled implementation")
    return p


def pd_params(pd) -> PDParams:
    fn = getattr(pd, "compiled_params", None)
    p = fn() if fn is not None else None
    if not isinstance(p, PDParams):
        raise NotCompiled(f"the task PD {type(pd).__name__} has no compiled implementation")
    return p


def recorder_params(rec):
    from spikeosc.robots.drawing_scene import SceneParams

    fn = getattr(rec, "compiled_params", None)
    p = fn() if fn is not None else None
    if not isinstance(p, (RasterParams, SceneParams)):
        raise NotCompiled(f"the recorder {type(rec).__name__} has no compiled implementation")
    return p


def target_params(target):
    """The compiled form of an online target (`control.drawing.SurfaceParams`)."""
    from spikeosc.control.drawing import SurfaceParams

    fn = getattr(target, "compiled_params", None)
    p = fn() if fn is not None else None
    if not isinstance(p, SurfaceParams):
        raise NotCompiled("the episode's online target has no compiled implementation (a Python callable)")
    return p


def check(episode):
    """Raise NotCompiled naming the first component of `episode` this backend cannot run;
    returns `law_robot(episode)`."""
    if episode.hooks:
        raise NotCompiled("the episode has on_step hooks (Python callables)")
    if episode.target_online is not None:
        target_params(episode.target_online)
    pd_params(episode.pd)
    ctrl = controller_params(episode.controller)
    if episode.reference is not None:
        ref = controller_params(episode.reference, "reference")
        if not isinstance(ref, AnalyticalParams):
            raise NotCompiled("a neural reference controller has no compiled implementation")
    law = law_robot(episode)
    for term in episode.host:
        term_params(term)
    if len(episode.host) > MAX_TERMS:
        raise NotCompiled(f"{len(episode.host)} host terms; the compiled backend takes at most {MAX_TERMS}")
    for rec in episode.recorders:
        if isinstance(recorder_params(rec), RasterParams) and not isinstance(ctrl, kernels.Network):
            raise NotCompiled("a spike raster needs a neural controller")
    return law


_HOST_POOL: dict = {}  # id(mjModel) -> (mjModel, [MjData, ...]) idle host scratch


def _host_data(model, count: int) -> list:
    """count MjData of model for the host's kinematics, taken from the pool (an MjData costs
    ~0.4 ms to make, its 13 MB arena zeroed: a few per cent of a 2 s episode). Every per-step
    use writes qpos and zeroes qvel before computing, so a used one gives the same numbers as a
    fresh one. mj_comVel has run on each at zero velocity: cvel and cdof_dot are zero there and
    stay zero (qvel is always zero on host data), so the loop's mj_rne needs no mj_comVel call."""
    _, idle = _HOST_POOL.setdefault(id(model), (model, []))
    out = []
    while len(out) < count:
        try:
            out.append(idle.pop())
        except IndexError:
            d = mujoco.MjData(model)
            mujoco.mj_comVel(model, d)
            out.append(d)
    return out


def _return_host_data(model, datas: list) -> None:
    _HOST_POOL[id(model)][1].extend(datas)


def exact_map(Ainv: np.ndarray) -> bool:
    """True when every product by Ainv or Ainv^T sums at most two terms, each an exact +-1 times
    its operand (entries in {-1, 0, 1}, at most two nonzero per row and per column: joint-angle
    coordinates, differential couplings): then any order of the sum, with or without FMA, gives
    the same bits, and the loop skips BLAS's call overhead."""
    A = np.ascontiguousarray(Ainv, dtype=float)
    return _exact_map(A.tobytes(), A.shape)


@functools.lru_cache(maxsize=64)  # asked per run, of the few maps a process meets
def _exact_map(data: bytes, shape: tuple) -> bool:
    A = np.frombuffer(data).reshape(shape)
    nz = A != 0.0
    return bool(((A == 1.0) | (A == -1.0) | ~nz).all() and nz.sum(axis=0).max(initial=0) <= 2
                and nz.sum(axis=1).max(initial=0) <= 2)


def x_in_step(model) -> bool:
    """Whether mj_step leaves the site positions of the state it started from (after its first
    substep: the log's true x without a kinematics pass of its own). mj_step runs mj_forward at
    the start state, then integrates: Euler and the implicit integrators compute no kinematics
    after that; RK4 evaluates its later stages' states, which overwrite them."""
    return int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4)


def slots(ctrl) -> tuple:
    """A controller's compiled form as the six slots the loop takes (see `controller_torque`)."""
    if isinstance(ctrl, kernels.Network):
        return tuple(ctrl)
    return (ctrl,) + (Off(0),) * 5


def recs_of(episode) -> tuple:
    return tuple(recorder_params(r) for r in episode.recorders)


def _check_rows(tg, recs, steps: int, B: int) -> None:
    """The online target's and the scene recorders' arrays cover the episode (the compiled laws
    index them without bounds checks): a clear error instead of a read or write past them."""
    from spikeosc.control.drawing import SurfaceParams
    from spikeosc.robots.drawing_scene import SceneParams

    for what, p, rows in [("online target", tg, getattr(tg, "local", None))] + [
            ("scene recorder", r, getattr(r, "shaker", None)) for r in recs]:
        if isinstance(p, (SurfaceParams, SceneParams)) and (len(rows) < steps or len(p.adr) != B):
            raise ValueError(f"the {what} covers {len(rows)} steps of {len(p.adr)} robots; the episode "
                             f"runs {steps} steps of {B}")


def _scratch(B: int, n: int, nv: int, dim: int) -> Scratch:
    """Per-robot scratch for n coordinates on a model of nv dofs, a task of dim (3 or 6)."""
    return Scratch(np.empty((B, dim, n)), np.zeros((B, n)), np.zeros((B, n, n)), np.empty((B, dim * nv)),
                   np.empty((B, nv, nv)), np.empty((B, nv)), np.empty((B, 3)), np.empty((B, n)),
                   np.empty((B, n)), np.empty((B, n)), np.empty((B, n)), np.empty((B, dim)),
                   np.zeros((B, 2), dtype=np.int64), np.empty((B, n)), np.zeros(3), np.empty((B, 3, n)),
                   np.empty((B, dim)), np.zeros((B, 3, 3)), np.zeros((B, 3)))


def law_robot(episode):
    """The robot model of the episode's analytical controller and reference where it is not the
    plant's (None where it is, or where neither is analytical): the Python AnalyticalController
    computes J and Gamma_g on its own model, so the compiled backend does too (the drawing's
    controller is derived for Neurobot, its plant is the scene built from it, whose MJCF round
    trip rounds the robot's numbers at ~1e-7). Raises NotCompiled for two different ones."""
    plant_robot = episode.plant.robot
    own = []
    for obj, what in ((episode.controller, "controller"), (episode.reference, "reference")):
        if obj is not None and isinstance(controller_params(obj, what), AnalyticalParams):
            r = getattr(obj, "robot", None)
            if r is not None and r is not plant_robot and r.model is not plant_robot.model:
                own.append(r)
    if len({id(r) for r in own}) > 1:
        raise NotCompiled("the analytical controller and reference use two different robot models")
    if own and own[0].n != plant_robot.n:
        raise NotCompiled(f"the analytical law's robot has {own[0].n} coordinates, the plant's {plant_robot.n}")
    return own[0] if own else None


def _law_mj(mj, robot, host_data) -> Mj:
    """mj with the host side (model, scratch data, addresses, coordinate map, site) of robot's own
    model, for the analytical laws' J and Gamma_g (`_host`; the plant's fields are unused there)."""
    Ainv = np.ascontiguousarray(robot.Ainv, dtype=float)
    return mj._replace(m_host=robot.model._address, host=C.addresses(host_data),
                       qpos_adr=np.ascontiguousarray(robot.qpos_adr, dtype=np.int64),
                       dof_adr=np.ascontiguousarray(robot.dof_adr, dtype=np.int64), Ainv=Ainv,
                       AinvT=np.ascontiguousarray(Ainv.T), exact=exact_map(Ainv), site=int(robot.site_id),
                       nv=int(robot.model.nv), nq=int(robot.model.nq), want_g=True)


PARALLEL_MIN_B = 8  # robots below which threads cost more than they give (two parfor launches a step)


def run(episode, on_progress=None, progress_every: int = 500, parallel: bool | None = None) -> dict[str, np.ndarray]:
    """The episode on the compiled backend; `run_loop`'s log (see `spikeosc.engine.run`).

    parallel: the robots on Numba's threads (steps 2 and 4 of each control step); None: when
    there are at least PARALLEL_MIN_B robots and more than one thread. The log is the same bit
    for bit either way (every robot's arithmetic and random streams are its own)."""
    from spikeosc.sim.loop import MAX_FAULT_RUN, DivergenceGuard, blind_reason, finish_log

    law = check(episode)  # the analytical laws' own robot model, where it is not the plant's
    plant, pd, robot, cfg = episode.plant, episode.pd, episode.plant.robot, episode.plant.config
    ctrl_obj, ref_obj = episode.controller, episode.reference
    dt = cfg.control_period
    steps = int(round(episode.duration / dt))
    B, n = plant.batch, robot.n
    neural = isinstance(controller_params(ctrl_obj), kernels.Network)
    if neural:
        if getattr(ctrl_obj, "batch", B) != B:
            raise ValueError(f"controller batch {ctrl_obj.batch} != plant batch {B}")
        if abs(ctrl_obj.control_period - dt) > 1e-12:
            raise ValueError(f"controller control period {ctrl_obj.control_period} != plant's {dt}")
    t = np.arange(steps) * dt
    pp = pd_params(pd)
    dim = int(pp.dim)  # the task's: f* (B, dim), J dim x n (3, or 6 for the pose)
    for c in (ctrl_obj, ref_obj):  # the compiled loop writes f* of dim into each: refuse a mismatch
        takes = (sum(1 for s in c.inputs if s.startswith("f")) if hasattr(c, "inputs")
                 else getattr(c, "dim", dim)) if c is not None else dim
        if takes != dim:
            raise ValueError(f"the {type(c).__name__} takes f* of {takes}; the task PD gives {dim}")
    online = episode.target_online is not None
    if online:  # filled step by step (`target_step`)
        x_des = np.empty((steps, B, 3))
    else:
        x_des = np.broadcast_to(np.broadcast_to(episode.target(t), (steps, 3))[:, None, :],
                                (steps, B, 3)).astype(float)
    log = {"t": t, "q": np.empty((steps, B, n)), "q_meas": np.empty((steps, B, n)), "x_des": x_des,
           "f": np.empty((steps, B, dim)), "tau": np.empty((steps, B, n))}
    if dim == 6:
        log["orientation_error"] = np.empty((steps, B))
    if ref_obj is not None:
        log["tau_ref"] = np.empty((steps, B, n))
    if episode.host:
        log["tau_ctrl"] = np.empty((steps, B, n))
    # 1. reset every component, as run_loop does
    ctrl_obj.reset()
    meas = plant.reset(episode.q_start)
    if hasattr(ctrl_obj, "prime"):
        ctrl_obj.prime(meas.q, np.zeros((B, dim)))
    for c in (*episode.host, *episode.recorders, episode.target_online):
        if hasattr(c, "reset"):
            c.reset()
    tg = target_params(episode.target_online) if online else Off(0)
    recs = recs_of(episode)
    _check_rows(tg, recs, steps, B)
    recs = recs or (Off(0),)
    ctrl = controller_params(ctrl_obj)
    ref = controller_params(ref_obj, "reference") if ref_obj is not None else Off(0)
    terms = tuple(term_params(h) for h in episode.host)
    terms = terms + (Off(0),) * (MAX_TERMS - len(terms))
    # 2. the episode's groups
    m = plant.model
    want_m = any(isinstance(p, PostureParams) for p in terms) or any(
        isinstance(p, AnalyticalParams) and p.inertia for p in (ctrl, ref))
    want_g = isinstance(ctrl, AnalyticalParams) or isinstance(ref, AnalyticalParams)
    if parallel is None:
        parallel = B >= PARALLEL_MIN_B and numba.get_num_threads() > 1
    parallel = bool(parallel) and B > 1
    # the host's scratch, like RobotModel.task_terms: one per robot when robots run on threads
    host_data = _host_data(robot.model, B if parallel else 1)
    A = np.ascontiguousarray(robot.A, dtype=float)
    Ainv = np.ascontiguousarray(robot.Ainv, dtype=float)
    mj = Mj(C.FN, m._address, robot.model._address, C.addresses(plant.data), C.addresses(host_data),
            np.ascontiguousarray(robot.qpos_adr, dtype=np.int64),
            np.ascontiguousarray(robot.dof_adr, dtype=np.int64),
            np.ascontiguousarray(robot.actuator_ids if m.nu else np.arange(n), dtype=np.int64),
            A, np.ascontiguousarray(A.T), Ainv,
            np.ascontiguousarray(Ainv.T), exact_map(Ainv), int(robot.site_id), int(m.nv), int(m.nq), int(m.nu),
            np.ascontiguousarray(m.actuator_gear[robot.actuator_ids, 0] if m.nu else np.ones(n), dtype=float),
            int(plant.substeps), bool(want_g), bool(want_m), x_in_step(m))
    fault_on = cfg.sensor_fault_rate > 0
    fault_u = np.zeros((1, 1, 1))
    if fault_on:  # the plant's own stream, drawn in its order: one (B, n) uniform per step
        u = np.stack([plant.fault_rng.uniform(size=(B, n)) for _ in range(steps)])
        fault_u = np.where(u < cfg.sensor_fault_rate, -1.0, 1.0)
    delta = np.asarray(plant.friction_delta, dtype=float)
    pl = PlantParams(bool(cfg.torque_limit_on), np.asarray(cfg.torque_limit, dtype=float),
                     bool(cfg.motor_nonlinearity_on), float(cfg.motor_linear_torque),
                     bool(cfg.friction_on), bool(np.any(delta != 0.0)), delta,
                     float(cfg.friction_v_scale), bool(cfg.quantize_on), float(plant.encoder_resolution),
                     bool(cfg.velocity_filter_tau > 0), float(plant.velocity_alpha), float(dt),
                     bool(fault_on), fault_u)
    task = Task(np.ascontiguousarray(pp.kp, dtype=float), np.ascontiguousarray(pp.kv, dtype=float),
                float(pp.force_limit), x_des, int(getattr(ctrl_obj, "n_sub", 1)),
                int(ctrl_obj.transport_step) if neural else 0, bool(episode.host), ref_obj is not None,
                bool(pp.tracking),
                *(np.ascontiguousarray(a, dtype=float) for a in (pp.kv_ff, pp.ki, pp.cap, pp.limit)),
                bool(pp.integral), float(pp.dt), dim, float(pp.ko), float(pp.kw),
                np.ascontiguousarray(pp.R_des, dtype=float), online, law is not None)
    # the tracking terms' state (last target sample, integrals): the engine's copies, handed
    # back to the PD after the run (step 4)
    x_prev, z, started = pd.terms.state(B) if pp.tracking else (np.zeros((B, 3)), np.zeros((B, dim)), False)
    guard_obj = DivergenceGuard(robot)
    guard = Guard(np.asarray(guard_obj.lo, dtype=float), np.asarray(guard_obj.hi, dtype=float),
                  float(guard_obj.MAX_SPEED), float(guard_obj.MAX_ERROR), int(MAX_FAULT_RUN))
    qm = np.ascontiguousarray(meas.q, dtype=float)
    qd = np.ascontiguousarray(meas.qdot, dtype=float)
    st = State(qm, qd, plant.qdot_est, plant.q_meas_prev, plant.q, plant.qdot, qm.copy(), qd.copy(),
               np.zeros((B, n), dtype=np.int64), np.zeros(B, dtype=np.int64), np.zeros(B, dtype=np.int64),
               np.zeros(B, dtype=np.int64), np.zeros((B, dim), dtype=np.int64), np.zeros((B, 3)),
               np.zeros(B), np.zeros(2, dtype=np.int64), np.full(4, -1, dtype=np.int64), x_prev, z,
               np.full(B, int(started), dtype=np.int64))
    sc = _scratch(B, n, int(m.nv), dim)
    law_data = _host_data(law.model, B if parallel else 1) if law is not None else []
    lm, ls = (mj, sc) if law is None else (_law_mj(mj, law, law_data), _scratch(B, n, int(law.model.nv), dim))
    empty = np.zeros((1, 1, 1))
    log["x"] = np.empty((steps, B, 3))
    lg = Log(log["q"], log["q_meas"], log["x"], log["f"], log["tau"], log.get("tau_ctrl", empty),
             log.get("tau_ref", empty), log.get("orientation_error", empty[0]))
    # 3. chunks, with the progress callback between them (at run_loop's cadence)
    k = 0
    try:
        while k < steps:
            end = min(steps, (k // progress_every + 1) * progress_every)
            with C.timers_off():  # MuJoCo's profiling timers, a third of a small arm's mj_step
                k = (run_chunk_threads if parallel else run_chunk)(k, end, mj, pl, task, guard, st, lg, sc, slots(ctrl), ref,
                                                                   terms, recs, tg, lm, ls)
            if st.stop[0] >= 0:
                break
            if on_progress is not None and k % progress_every == 0:
                on_progress(k, steps)
    finally:
        _return_host_data(robot.model, host_data)
        if law is not None:
            _return_host_data(law.model, law_data)
    # 4. the components' own bookkeeping, as if they had been called step by step
    calls, plant_steps = int(st.counts[CALLS]), int(st.counts[PLANT_STEPS])
    pd.steps += calls * B
    pd.clipped_steps += int(st.clipped.sum())
    pd.clipped_components += st.clip_comp.sum(axis=0)
    if pp.tracking:
        pd.terms.set_state(st.x_prev, st.z, bool(st.started.all()))
    for _ in range(plant_steps):  # summed as Plant.step sums it, to the same last bit
        plant.time += dt
    if neural:
        ctrl_obj.advanced(calls)
    for h in episode.host:  # a term with state of its own (the adaptive pool's clocks)
        if hasattr(h, "advanced"):
            h.advanced(calls)
    stop = None
    if st.stop[0] >= 0:
        kept, code, b, i = (int(v) for v in st.stop)
        if code == BLIND:
            why = blind_reason(b, i, dt)
        elif code == BAD_COMMAND:
            why = guard_obj.check_command(log["tau"][kept - 1])
        else:
            why = guard_obj.check_state(plant, st.x, log["x_des"][kept - 1])
            if why is None:  # a bound met exactly at rounding level: say what the compiled guard saw
                why = "the compiled divergence guard stopped the run (state at a bound)"
        stop = (kept, why)
    finish_log(log, stop, dt, st.faults, st.readings, float(st.ctrl_time.sum()))
    return log
