"""How fast the adaptive pool may learn: the stability bound on its rate kappa, from a linear
model of one task axis at a hold, for the robot's profile (issue 16).

    PYTHONPATH=src python benchmarks/adaptation_margin.py [ROBOT] [OUT.json]

At a held state the pool's PES rule moves the learned torque as d tau_I/dt = kappa u, u the
PD's command (runtime.adaptive, step 5): an integral of the PD command, which carries both the
position and the damping term. Per task axis, a mass m (an eigenvalue of the task inertia
Lambda(q)) under

    m x'' = F_net + F_host + tau_I,     tau_I' = kappa u,     u = -(kp x + kv v_est)

  F_net   the part of the PD computed by the network: kp x (and kv v_est unless the profile
          computes the damping on the host), through the network's delay: the host filter's
          20 ms first-order lag (runtime.controller.DEFAULT_FILTER_TAU) and the transport's
          latency (signal.transport.DEFAULT_LATENCY, 2 ms);
  F_host  the damping -kv v_est where the profile puts it on the host (undelayed);
  v_est   the velocity estimate: the plant's first-order filter (PlantConfig.velocity_filter_tau);
  tau_I   undelayed: at a held state the activities are steady, PES changes the decoders, and
          the decoded torque moves with them.

Without delays the loop is third order, m s^3 + kv s^2 + (kp + kappa kv) s + kappa kp, and
Routh's test gives stability for kappa (m kp - kv^2) < kv kp: for every kappa where kv^2 >= m kp
(damping ratio >= 1/2, every Neurobot direction), else below kv kp / (m kp - kv^2). So delays set
the bound. Steps:
  1. the profile's gains per axis; the task inertia's eigenvalues (robots.profile.
     task_inertia_eigenvalues) at 500 postures drawn uniformly in the profile's neural domain,
     their 1st, 50th and 99th percentiles (the extremes sit at the domain's corners, near a
     singularity on a redundant arm);
  2. for each mass, the model above integrated at 0.1 ms with the 1 ms control period (zero-order
     hold on u), from a 1 mm offset, for 30 s;
  3. kappa_crit by bisection: the largest kappa whose offset has not grown past its start by the
     last 2 s. Printed per mass, with the ratio to AdaptiveConfig's default.
What the model leaves out (so the measured bound is the one to trust, docs/adaptation.md): the
pool's spike noise, the joint friction's hysteresis (an integrator against Coulomb friction can
hunt), the motor's attenuation below 0.2 N m, the network's decode error, the coupling of axes.
"""

import json
import sys

import numpy as np

from spikeosc.robots.model import RobotModel
from spikeosc.robots.profile import robot_profile, task_inertia_eigenvalues
from spikeosc.runtime.adaptive import AdaptiveConfig
from spikeosc.runtime.controller import DEFAULT_FILTER_TAU
from spikeosc.signal.transport import DEFAULT_LATENCY


def grows(m: float, kappas: np.ndarray, kp: float, kv: float, damping_on_host: bool,
          v_tau: float, T: float = 30.0, dt: float = 1e-4, period: float = 1e-3) -> np.ndarray:
    """Step 2 for every kappa at once: True where the offset ends above its 1 mm start."""
    k = np.asarray(kappas, dtype=float)
    x = np.full(k.shape, 1e-3)
    v = np.zeros_like(x)
    vf = np.zeros_like(x)
    integ = np.zeros_like(x)
    net = np.zeros_like(x)
    u = np.zeros_like(x)
    net_in = np.zeros_like(x)
    lat = int(round(DEFAULT_LATENCY / dt))
    buf = [np.zeros_like(x) for _ in range(lat + 1)]
    hold = int(round(period / dt))
    peak = np.zeros_like(x)
    n = int(round(T / dt))
    tail = n - int(round(2.0 / dt))
    with np.errstate(over="ignore", invalid="ignore"):  # a growing run overflows: it counts as growing
        for i in range(n):
            if i % hold == 0:
                u = -(kp * x + kv * vf)
                integ = integ + k * u * period
                net_in = -kp * x if damping_on_host else u
            buf.append(net_in)
            delayed = buf.pop(0)
            net += dt / DEFAULT_FILTER_TAU * (delayed - net)
            F = net + integ + (-kv * vf if damping_on_host else 0.0)
            v = v + F / m * dt
            x = x + v * dt
            vf = vf + dt / v_tau * (v - vf) if v_tau > 0 else v
            if i >= tail:
                peak = np.maximum(peak, np.abs(x))
    return ~(peak <= 1e-3)  # NaN (overflow) counts as growing


def kappa_crit(m: float, kp: float, kv: float, damping_on_host: bool, v_tau: float,
               lo: float = 0.5, hi: float = 400.0, rounds: int = 4) -> float:
    """Step 3: the stability bound, bracketed on a grid of 16 kappas per round."""
    for _ in range(rounds):
        grid = np.geomspace(lo, hi, 16)
        g = grows(m, grid, kp, kv, damping_on_host, v_tau)
        if not g.any():
            return float(hi)
        j = int(np.argmax(g))
        if j == 0:
            return float(lo)
        lo, hi = grid[j - 1], grid[j]
    return float(lo)


def main(robot_name: str = "neurobot", out: str | None = None) -> dict:
    robot = RobotModel.builtin(robot_name)
    prof = robot_profile(robot)
    rng = np.random.default_rng(0)
    qs = rng.uniform(prof.domain_lo, prof.domain_hi, (500, robot.n))
    lam = np.concatenate([task_inertia_eigenvalues(robot, q) for q in qs])
    lam_lo, lam_mid, lam_hi = (float(v) for v in np.percentile(lam, [1, 50, 99]))
    default = AdaptiveConfig().learning_rate
    rows, seen = [], {}
    for axis, (kp, kv) in enumerate(zip(prof.gains.kp, prof.gains.kv)):
        for m in (lam_lo, lam_mid, lam_hi):
            key = (kp, kv, m)  # axes with the same gains have the same bound
            if key not in seen:
                seen[key] = kappa_crit(m, kp, kv, prof.damping_on_host, prof.plant.velocity_filter_tau)
            kc = seen[key]
            rows.append({"axis": axis, "mass_kg": m, "kp": kp, "kv": kv, "kappa_crit": kc,
                         "margin_over_default": kc / default})
            print(f"axis {axis}  m {m:5.2f} kg  kp {kp:7.1f}  kv {kv:6.1f}  "
                  f"kappa_crit {kc:6.1f}/s  = {kc / default:4.1f} x the default {default:g}/s")
    doc = {"robot": robot_name, "task_inertia_kg_p1_p50_p99": [lam_lo, lam_mid, lam_hi], "default_kappa": default,
           "damping_on_host": prof.damping_on_host, "filter_tau_s": DEFAULT_FILTER_TAU,
           "latency_s": DEFAULT_LATENCY, "velocity_filter_tau_s": prof.plant.velocity_filter_tau,
           "rows": rows, "kappa_crit_min": min(r["kappa_crit"] for r in rows)}
    print(f"smallest bound {doc['kappa_crit_min']:.1f}/s")
    if out:
        with open(out, "w") as f:
            json.dump(doc, f, indent=1)
    return doc


if __name__ == "__main__":
    main(*sys.argv[1:3])
