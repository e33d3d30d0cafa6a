"""RobotProfile: what the controller, the reaches and the plant need to know about one robot.

Every number comes from the model itself or from a profile file beside it
(`<model>.profile.json`, e.g. neurobot.profile.json), never from another robot's numbers:

- nominal posture: the file's `home`, else the model's keyframe `home`, else q = 0 where that is
  inside every joint range, else the middle of the ranges;
- joint ranges, torque limits, joint damping and friction: the model's (see `RobotModel`);
- neural domain: home +- `domain_deg` (30 deg, the paper's Neurobot domain) in every coordinate,
  moved inside the joint ranges; reach goals and their paths stay within home +- `goal_deg` and
  +- `path_deg` (2/3 and 4/5 of the domain, Neurobot's 20 and 24 of 30 deg: the arm strays a few
  degrees from the desired path, and beyond the domain the pools saturate);
- task gains (when the file gives none) from the task-space inertia Lambda = (J M^-1 J^T)^-1 at
  the nominal posture, the rule the `Gains` docstring applies to Neurobot: kp puts the heaviest
  direction (largest eigenvalue of Lambda) at `bandwidth` rad/s, kv = 2 sqrt(kp lambda_max)
  damps it critically and every lighter direction more; the force limit lets the PD push
  through `FORCE_SPAN_M` of position error before it clips;
- orientation gains for arms with 6 or more joints (the pose task, `OrientationGains`): the
  same rule on the rotational block of the 6-D task inertia, the moment clip admitting
  `ORIENT_SPAN_RAD` of orientation error;
- posture gains for arms with more joints than task dimensions (null-space PD, `PostureTask`):
  per joint, kp_i = M_ii omega_n^2 and kd_i = 2 M_ii omega_n at the nominal posture;
- the plant: the model's own damping, Coulomb friction and torque limits, a linear motor (the
  EC60 response below 0.2 N m is Neurobot's), and fine encoders (`ENCODER_CPR`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from spikeosc.control.nullspace import PostureGains
from spikeosc.control.osc import Gains, OrientationGains, Tracking, task_inertia
from spikeosc.control.trajectory import ReachConfig
from spikeosc.robots.model import ModelError, RobotModel
from spikeosc.sim.plant import PlantConfig

DEFAULT_DOMAIN_DEG = 30.0
# Heaviest task direction at 10 rad/s: a 3 s reach of 15-30 cm moves at 5-10 cm/s, and the
# PD's lag behind a ramp is 2 zeta v / omega, so 10 rad/s keeps it near a centimetre. Neurobot's
# paper gains sit at 5 rad/s (its profile file keeps them).
DEFAULT_BANDWIDTH = 10.0
# Position error (m) that the force limit admits before clipping: the reaches' lag is 1-2 cm
# and the first instants of a reach add the damping term; 6 cm leaves clips rare.
FORCE_SPAN_M = 0.06
# Orientation error (rad) that the moment limit admits before clipping: the pose task holds an
# orientation while the arm reaches, so its error stays a few hundredths of a radian; 0.2 rad
# (11 deg) leaves clips to the first instants of a reach.
ORIENT_SPAN_RAD = 0.2
# Null-space posture bandwidth (rad/s): slower than the task so it never fights it visibly,
# fast enough to hold the redundant joints within a few degrees through 10 reaches.
POSTURE_BANDWIDTH = 5.0
# Largest posture error that Coulomb friction or an unmodeled torque may hold against the
# posture spring (rad, 3 deg).
POSTURE_STICTION_RAD = 0.05
# Unmodeled joint torque the posture spring must hold within POSTURE_STICTION_RAD (N m): the
# neural controller's static torque error on a wrist joint is about 0.5 N m (FR3 and UR5e
# networks, 256 neurons per pool). Without it a light wrist with no friction (the UR5e model:
# 0.02 kg m^2, no damping) gets a spring of 0.2 N m/rad and spun 166 deg under the analytical
# controller over 10 reaches.
POSTURE_MIN_TORQUE = 0.5
# Industrial arms' joint encoders: 17-20 bit absolute encoders on the output side; 2^19 counts
# per turn is 12 urad, far below the neural controller's error.
ENCODER_CPR = 2**19
# Joint-range margin kept between the neural domain and the joint limits (rad).
RANGE_MARGIN = np.deg2rad(2.0)
MIN_GOAL_DISTANCE = 0.15


@dataclass(frozen=True)
class RobotProfile:
    """The robot-specific settings of every experiment; see the module docstring."""

    name: str
    home: tuple[float, ...]
    domain_lo: tuple[float, ...]
    domain_hi: tuple[float, ...]
    goal_deg: float
    path_deg: float
    gains: Gains
    posture: PostureGains | None
    plant: PlantConfig
    # The pose task's orientation PD (arms with >= 6 joints; None otherwise).
    orientation: OrientationGains | None = None
    max_dim: int = 3
    min_goal_distance: float = 0.0
    # Decoder mode of the neural controller (spikeosc.signal.decoding). Neurobot's file keeps
    # the Neurogrid decoder FPGA's probabilistic decoding. A layered arm sums 100+ pools into each
    # torque, and that decoder's shot noise grows with every pool's largest decoder: on the FR3
    # (135 pools x 256) the torque noise SD at a fixed input was 8-10 N m, against 0.8-1.4 N m
    # with deterministic 8-bit weights ("quantized", the synapses of Loihi-class chips), which is
    # therefore the default for arms without a profile file.
    decode: str = "quantized"
    # Where the PD law's damping -kv xdot is computed: in the network's force input (the
    # paper's law, Neurobot's file) or on the host (control.osc.TaskDamping says why layered
    # arms need it).
    damping_on_host: bool = True
    # Neurons per pool when a controller is built. Neurobot's file keeps the paper's 256. A
    # layered arm has 50-135 pools; on the FR3, 128 per pool tracked as well as 256 (neural /
    # analytical RMSE 1.00/0.92/1.01 against 0.97/0.90/0.96, seed 0, 10 reaches) at half the
    # build time (62 s against ~130 s on the loaded 2-core machine) and half the runtime.
    neurons: int = 128
    # How a law too wide for one layer is layered (spikeosc.factor.layered.PATTERNS): the force
    # in the last layer only, or rotated into the link frames (recursive Newton-Euler).
    layering: str = "force-last"
    # The host's velocity feedforward and integral in f* (control.osc.Tracking): off, the
    # paper's f* = kp (x_des - x) - kv xdot, unless the profile file or the command line says so.
    tracking: Tracking = Tracking()
    source: str = "derived from the model"

    @property
    def n(self) -> int:
        return len(self.home)

    def reach_config(self, n_reaches: int, **overrides) -> ReachConfig:
        """Reaches around the nominal posture, as the profile's boxes say."""
        centre = None if not np.any(self.home) else self.home
        return ReachConfig(n_reaches=n_reaches, goal_limit_deg=self.goal_deg,
                           path_limit_deg=self.path_deg, centre_q=centre,
                           min_goal_distance=self.min_goal_distance, **overrides)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["gains"] = self.gains.to_dict()
        d["plant"] = self.plant.to_dict()
        d["orientation"] = None if self.orientation is None else self.orientation.to_dict()
        return d


# ------------------------------------------------------------------------------ model readouts
def nominal_posture(robot: RobotModel) -> np.ndarray:
    lo, hi = robot.joint_ranges()
    home = robot.keyframe("home")
    if home is not None:
        bad = (home < lo - 1e-9) | (home > hi + 1e-9)
        if bad.any():
            i = int(np.argmax(bad))
            raise ModelError(f"keyframe 'home' puts q{i} = {home[i]:.4g} outside its range "
                             f"[{lo[i]:.4g}, {hi[i]:.4g}]")
        return home
    zero_ok = (lo <= 0) & (hi >= 0)
    finite = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(finite, 0.5 * (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)), 0.0)
    return np.where(zero_ok, 0.0, mid)


def task_inertia_eigenvalues(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """Eigenvalues (kg) of Lambda = (J M^-1 J^T)^-1 in the directions the arm can move: a planar
    arm has only two, and the third direction (J M^-1 J^T singular there) is left out."""
    M = robot.mass_matrix(q)
    J = robot.jacobian(q)
    inv = np.linalg.eigvalsh(J @ np.linalg.solve(M, J.T))
    moving = inv > 1e-9 * max(float(inv.max()), 1e-300)
    if not moving.any():
        raise ModelError("the end effector cannot move at the nominal posture (J is zero there)")
    return 1.0 / inv[moving]


def derived_gains(robot: RobotModel, home: np.ndarray, bandwidth: float = DEFAULT_BANDWIDTH) -> Gains:
    """The rule of the module docstring, with the heaviest direction capped at the mass the arm
    moves: near a kinematic singularity (a planar arm stretched out at q = 0) Lambda grows without
    bound along the arm, and gains sized for it (kp = 45 kN/m on a 2 kg test arm) diverge."""
    m = robot.model
    moved = sum(float(m.body_mass[b]) for b in range(1, m.nbody)
                if any(int(m.body_rootid[b]) == int(m.body_rootid[m.jnt_bodyid[j]]) for j in robot.joint_ids))
    lam_max = float(task_inertia_eigenvalues(robot, home).max())
    lam_max = min(lam_max, moved) if moved > 0 else lam_max
    kp = lam_max * bandwidth**2
    kv = 2.0 * np.sqrt(kp * lam_max)
    kp, kv = float(np.round(kp, 1)), float(np.round(kv, 1))
    return Gains(kp=(kp,) * 3, kv=(kv,) * 3, force_limit=float(np.round(kp * FORCE_SPAN_M, 1)))


def derived_orientation_gains(robot: RobotModel, home: np.ndarray,
                              bandwidth: float = DEFAULT_BANDWIDTH) -> OrientationGains:
    """ko = I_max bandwidth^2 and kw = 2 sqrt(ko I_max), I_max the largest eigenvalue (kg m^2)
    of the rotational block of the 6-D task inertia at the nominal posture; moment clip
    ko ORIENT_SPAN_RAD."""
    lam = task_inertia(robot, home, "pose")
    i_max = float(np.linalg.eigvalsh(lam[3:, 3:]).max())
    ko = i_max * bandwidth**2
    kw = 2.0 * np.sqrt(ko * i_max)
    return OrientationGains(ko=float(np.round(ko, 3)), kw=float(np.round(kw, 3)),
                            moment_limit=float(np.round(ko * ORIENT_SPAN_RAD, 3)))


def derived_posture(robot: RobotModel, home: np.ndarray) -> PostureGains:
    """kp_i = max(M_ii omega_n^2, (frictionloss_i + POSTURE_MIN_TORQUE) / POSTURE_STICTION_RAD),
    kd_i = 2 sqrt(kp_i M_ii).

    The friction floor: a wrist joint's inertia is small (0.1 kg m^2 on the FR3) while its
    Coulomb friction is not (0.76 N m), and M_ii omega_n^2 alone would leave it stuck up to
    15 deg away from its posture."""
    Mii = np.diag(robot.mass_matrix(home))
    fric = robot.joint_frictionloss()
    kp = np.maximum(Mii * POSTURE_BANDWIDTH**2, (fric + POSTURE_MIN_TORQUE) / POSTURE_STICTION_RAD)
    kd = 2.0 * np.sqrt(kp * Mii)
    return PostureGains(kp=tuple(float(v) for v in kp), kd=tuple(float(v) for v in kd),
                        rest=tuple(float(v) for v in home))


def derived_plant(robot: RobotModel) -> PlantConfig:
    damping = tuple(float(v) for v in robot.joint_damping())
    friction = tuple(float(v) for v in robot.joint_frictionloss())
    limits = robot.torque_limits()
    return PlantConfig(
        damping=damping, friction_pos=friction, friction_neg=friction,
        motor_nonlinearity_on=False,
        torque_limit_on=bool(np.all(np.isfinite(limits))),
        torque_limit=tuple(float(v) if np.isfinite(v) else 1e9 for v in limits),
        encoder_cpr=ENCODER_CPR,
    )


def _from_file(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"robot profile {str(path)!r} is not readable JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ModelError(f"robot profile {str(path)!r} must hold a JSON object")
    return doc


def profile_path(robot: RobotModel) -> Path | None:
    if robot.path is None:
        return None
    p = Path(robot.path).with_suffix(".profile.json")
    return p if p.is_file() else None


def robot_profile(robot: RobotModel, *, domain_deg: float | None = None,
                  home: np.ndarray | None = None, gains: Gains | None = None,
                  bandwidth: float | None = None, max_dim: int | None = None) -> RobotProfile:
    """The robot's profile: its profile file where there is one, else derived from the model;
    keyword arguments (the command line's options) override both."""
    path = profile_path(robot)
    doc = _from_file(path) if path else {}
    n = robot.n
    lo, hi = robot.joint_ranges()
    q_home = np.asarray(home if home is not None else doc.get("home", nominal_posture(robot)),
                        dtype=float)
    if q_home.shape != (n,) or not np.all(np.isfinite(q_home)):
        raise ModelError(f"nominal posture needs {n} finite values, got {q_home.tolist()}")
    if np.any(q_home < lo) or np.any(q_home > hi):
        raise ModelError(f"nominal posture {np.round(q_home, 4).tolist()} is outside the joint ranges")
    dom = np.deg2rad(float(domain_deg if domain_deg is not None else doc.get("domain_deg", DEFAULT_DOMAIN_DEG)))
    d_lo = np.maximum(q_home - dom, lo + RANGE_MARGIN)
    d_hi = np.minimum(q_home + dom, hi - RANGE_MARGIN)
    if np.any(d_hi <= q_home) or np.any(d_lo >= q_home):
        raise ModelError("the nominal posture sits on a joint limit; the neural domain around it is empty")
    half = np.rad2deg(np.minimum(q_home - d_lo, d_hi - q_home)).min()
    goal_deg = float(doc.get("goal_deg", round(2.0 / 3.0 * half, 2)))
    path_deg = float(doc.get("path_deg", round(0.8 * half, 2)))
    if gains is None:
        if "gains" in doc:
            g = doc["gains"]
            gains = Gains(kp=tuple(g["kp"]), kv=tuple(g["kv"]), force_limit=float(g["force_limit"]))
        else:
            gains = derived_gains(robot, q_home, bandwidth or DEFAULT_BANDWIDTH)
    posture = None
    if n > 3 and doc.get("posture", True) is not None:
        posture = derived_posture(robot, q_home)
    plant = PlantConfig() if doc.get("plant") == "defaults" else derived_plant(robot)
    return RobotProfile(
        name=robot.name, home=tuple(float(v) for v in q_home),
        domain_lo=tuple(float(v) for v in d_lo), domain_hi=tuple(float(v) for v in d_hi),
        goal_deg=goal_deg, path_deg=path_deg, gains=gains, posture=posture, plant=plant,
        max_dim=int(max_dim if max_dim is not None else doc.get("max_dim", 3)),
        min_goal_distance=float(doc.get("min_goal_distance", MIN_GOAL_DISTANCE if n > 3 else 0.0)),
        decode=str(doc.get("decode", "quantized")),
        damping_on_host=bool(doc.get("damping_on_host", True)),
        neurons=int(doc.get("neurons", 128)),
        layering=str(doc.get("layering", "force-last")),
        tracking=Tracking.parse(str(doc.get("tracking", ""))),
        source=f"profile file {path.name}" if path else "derived from the model",
        orientation=derived_orientation_gains(robot, q_home, bandwidth or DEFAULT_BANDWIDTH) if n >= 6 else None,
    )
