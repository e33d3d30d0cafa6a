"""The plant's non-idealities as small compiled functions, written once.

`Plant.step` (Python, one robot row at a time) and the engine's compiled backend
(`spikeosc.engine.compiled`, inside one Numba call per chunk of steps) call these same
functions, so the two backends run the same arithmetic: the same libm pow/exp for the motor
response and the asymmetric friction (NumPy's SIMD loops differ from libm in the last bit for a
few per cent of arguments), the same in-order sums for the coordinate maps (`matvec`, no BLAS:
a 3 x 3 product through BLAS costs ~0.2 us of call overhead in the compiled loop).

Per robot and control period, in the order the plant applies them:
  1. `delivered_torque`: the torque limit, then the motor's response (linear beyond tau_lin,
     attenuated below by h(u) = 2u^2 - u^3, u = |tau| / tau_lin);
  2. `joint_force` (a robot without MuJoCo actuators) and `asymmetric_friction`: the direction-dependent part of Coulomb friction as a generalized
     force, -(F+ - F-)/2 (1 - exp(-|v| / v_scale)), mapped from q to MuJoCo's dofs;
  3. (MuJoCo steps the physics)
  4. `coordinates`: the true q (or qdot) from MuJoCo's qpos (qvel) through the transmission map A;
  5. `sense`: encoder quantization and the filtered finite-difference velocity estimate;
  6. `screen_readings` (the host, at the next control step): a NaN reading is replaced by the
     coordinate's last good one and counted; the longest run of consecutive bad readings is
     returned for the loop's stop rule.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def motor_response(ti: float, tau_lin: float) -> float:
    """Delivered torque for a commanded torque ti: linear beyond tau_lin, attenuated below.

    Below tau_lin the delivered fraction follows the cubic h(u) = 2u^2 - u^3 (u = |tau|/tau_lin):
    zero slope at zero (small commands barely move the rotor: cogging, driver dead band), and
    value and slope matched at tau_lin so the response is C1 and monotonic.
    """
    if tau_lin <= 0.0:
        return ti
    u = abs(ti) / tau_lin
    if u < 1.0:
        return np.sign(ti) * tau_lin * (2.0 * u * u - u ** 3.0)
    return ti


@numba.njit(cache=True, nogil=True)
def delivered_torque(tau, limit_on, limit, motor_on, tau_lin, out):
    """One robot's delivered torques (n,) into out: clip to +-limit, then the motor response."""
    for i in range(tau.shape[0]):
        ti = tau[i]
        if limit_on:
            ti = min(max(ti, -limit[i]), limit[i])
        if motor_on:
            ti = motor_response(ti, tau_lin)
        out[i] = ti


@numba.njit(cache=True, nogil=True)
def motor_response_array(tau, tau_lin):
    """`motor_response` elementwise on any array (for plots and tests)."""
    flat = np.ascontiguousarray(tau).ravel()
    out = np.empty_like(flat)
    for i in range(flat.shape[0]):
        out[i] = motor_response(flat[i], tau_lin)
    return out.reshape(tau.shape)


@numba.njit(cache=True, nogil=True)
def matvec(M, v, out):
    """out = M v, each row summed over its columns in order (no BLAS: the same bits wherever
    it is called, inlined in the compiled loop or alone)."""
    for i in range(M.shape[0]):
        s = 0.0
        for j in range(M.shape[1]):
            s += M[i, j] * v[j]
        out[i] = s


@numba.njit(cache=True, nogil=True)
def joint_force(AT, tau):
    """The generalized force on the robot's dofs (n,) of coordinate torques tau: A^T tau (AT is
    A.T, contiguous), for a robot driven through qfrc_applied (no MuJoCo actuators)."""
    out = np.empty(AT.shape[0])
    matvec(AT, tau, out)
    return out


@numba.njit(cache=True, nogil=True)
def asymmetric_friction_into(A, AT, qvel_dof, delta, v_scale, v, out):
    """Generalized force on the robot's dofs (n,) of the direction-dependent friction part, into
    out (v: (n,) scratch; the engine's compiled loop passes its own, allocating nothing).

    v = A qvel (the q velocities); w_i = -delta_i (1 - exp(-|v_i| / v_scale)), delta = (F+ - F-)/2;
    the force on the dofs is A^T w (AT is A.T, contiguous)."""
    matvec(A, qvel_dof, v)
    for i in range(A.shape[0]):
        v[i] = -delta[i] * (1.0 - np.exp(-abs(v[i]) / v_scale))
    matvec(AT, v, out)


@numba.njit(cache=True, nogil=True)
def asymmetric_friction(A, AT, qvel_dof, delta, v_scale):
    """`asymmetric_friction_into` as a new array (Plant.step)."""
    n = A.shape[0]
    out = np.empty(n)
    asymmetric_friction_into(A, AT, qvel_dof, delta, v_scale, np.empty(n), out)
    return out


@numba.njit(cache=True, nogil=True)
def coordinates_into(A, full, adr, out):
    """out = A @ full[adr]: q from qpos (qpos_adr) or qdot from qvel (dof_adr) of one robot."""
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(adr.shape[0]):
            s += A[i, j] * full[adr[j]]
        out[i] = s


@numba.njit(cache=True, nogil=True)
def coordinates(A, full, adr):
    """`coordinates_into` as a new array."""
    out = np.empty(A.shape[0])
    coordinates_into(A, full, adr, out)
    return out


@numba.njit(cache=True, nogil=True)
def sense(q_true, qdot_true, quantize_on, res, filter_on, alpha, period, q_prev, qdot_est, q_meas):
    """Encoder reading q_meas (n,) and velocity estimate (in qdot_est, updated in place) of one robot.

    Quantization rounds to whole counts of res rad. With quantization or a velocity filter the
    estimate is the low-pass (coefficient alpha) of the finite difference of readings over the
    control period; otherwise it is the true velocity. q_prev becomes this reading."""
    n = q_true.shape[0]
    for i in range(n):
        q_meas[i] = np.rint(q_true[i] / res) * res if quantize_on else q_true[i]
    if quantize_on or filter_on:
        for i in range(n):
            raw = (q_meas[i] - q_prev[i]) / period
            qdot_est[i] = qdot_est[i] + alpha * (raw - qdot_est[i])
    else:
        for i in range(n):
            qdot_est[i] = qdot_true[i]
    for i in range(n):
        q_prev[i] = q_meas[i]


@numba.njit(cache=True, nogil=True)
def screen_readings(q, qdot, last_q, last_qdot, run, faults, readings):
    """Replace non-finite readings (B, n) by the last good ones, in place; count them.

    faults[b] counts the control steps with any bad reading of robot b, readings[b] the bad
    coordinates; run[b, i] is the number of consecutive bad readings of coordinate i. last_q and
    last_qdot become this step's (screened) readings. Returns the flat index b * n + i of the
    longest run (-1 if no reading is bad now)."""
    B, n = q.shape
    worst, worst_run = -1, 0
    for b in range(B):
        bad_b = 0
        for i in range(n):
            if np.isfinite(q[b, i]) and np.isfinite(qdot[b, i]):
                run[b, i] = 0
            else:
                run[b, i] += 1
                bad_b += 1
                q[b, i] = last_q[b, i]
                qdot[b, i] = last_qdot[b, i]
        if bad_b:
            faults[b] += 1
            readings[b] += bad_b
    for b in range(B):
        for i in range(n):
            if run[b, i] > worst_run:
                worst, worst_run = b * n + i, run[b, i]
            last_q[b, i] = q[b, i]
            last_qdot[b, i] = qdot[b, i]
    return worst
