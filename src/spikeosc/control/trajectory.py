"""Reaching trajectories: consecutive straight-line reaches to random goals, each followed by a hold.

Goals are drawn uniformly over the workspace image of the joint box |q_i| <= goal_limit: q is
drawn uniformly in the box and accepted with probability |det J(q)| / max |det J| (the change of
variables from joint to task space), so accepted goals are uniform in the task-space region. A
goal is also rejected when the straight segment from the previous goal would leave the joint box
|q_i| <= path_limit (checked by inverse kinematics along the segment), so the whole desired path
stays inside the neural domain. Each reach interpolates the target linearly from the previous
goal (the first from the start pose) over `reach_time`, then holds for `hold_time`; the robot
does not return home between reaches.

With a held orientation (the pose task: `R_des`, the start pose's orientation) the check along
the segment is the pose's inverse kinematics, position on the segment and orientation R_des: a
goal is accepted only if every point of its path can be reached with the orientation held
(residual under `POSE_IK_TOL`) inside the path box. Position goals drawn without it can lie where
the hand reaches the point only by turning (measured: seed 1's third FR3 goal, z = 0.738 m, left
the hand 3-4 cm short for the whole hold with f_z at its clip), which is a failure of the task,
not of the controller.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from spikeosc.robots.model import RobotModel

# A pose IK solution counts as reached below 0.1 mm and 1 mrad: two orders under the pose task's
# tracking errors (cm, hundredths of a rad), far above the solver's converged residual (~1e-10).
POSE_IK_TOL = (1e-4, 1e-3)


@dataclass(frozen=True)
class ReachConfig:
    n_reaches: int = 10
    reach_time: float = 3.0
    hold_time: float = 3.0
    # The neural domain is |q_i| <= 30 deg (paper III.B). Goals and paths keep 6-10 deg inside
    # it: tracking errors and spike noise move the arm a few degrees off the desired path, and
    # beyond the domain the pools saturate while Neurobot's counterweighted upper arm (an
    # inverted pendulum: Gamma_g1 = -1.026 sin q1) keeps pulling outward.
    goal_limit_deg: float = 20.0
    path_limit_deg: float = 24.0
    start_q: tuple[float, ...] | None = None  # defaults to centre_q
    # Centre of the goal and path boxes (the robot profile's nominal posture; None: q = 0, the
    # centre of Neurobot's domain). Boxes are centre_q +- goal_limit_deg / path_limit_deg.
    centre_q: tuple[float, ...] | None = None
    # Smallest distance between consecutive goals (m); 0 accepts any.
    min_goal_distance: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def ik(robot: RobotModel, x: np.ndarray, q_init: np.ndarray, iters: int = 50, tol: float = 1e-10,
       q_rest: np.ndarray | None = None) -> np.ndarray:
    """Damped least-squares inverse kinematics for the end-effector site.

    For a redundant arm, q_rest adds a null-space pull towards that posture at each iteration, so
    the joint path follows what a posture term in the controller's null space does.
    """
    q = np.array(q_init, dtype=float)
    for _ in range(iters):
        xc, J, _ = robot.task_terms(q)
        err = x - xc
        if q_rest is None:
            if err @ err < tol**2:
                break
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(3), err)
            continue
        Jp = J.T @ np.linalg.inv(J @ J.T + 1e-8 * np.eye(3))
        step = Jp @ err + 0.5 * (np.eye(len(q)) - Jp @ J) @ (np.asarray(q_rest) - q)
        if err @ err < tol**2 and step @ step < tol**2:
            break
        q = q + step
    return q


def pose_ik(robot: RobotModel, x: np.ndarray, R_des: np.ndarray, q_init: np.ndarray, iters: int = 50,
            tol: float = 1e-10, q_rest: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
    """Damped least-squares inverse kinematics for the site's pose (position x, orientation
    R_des), the 6-D analogue of `ik` (same damping, same null-space pull to q_rest for n > 6).
    Returns (q, position residual m, orientation residual rad)."""
    from spikeosc.control.osc import orientation_error

    q = np.array(q_init, dtype=float)
    n = len(q)

    def residual(q):
        xc, R, J = robot.pose_terms(q)
        return np.concatenate([x - xc, orientation_error(R_des, R)]), J

    err, J = residual(q)
    for _ in range(iters):
        Jp = J.T @ np.linalg.inv(J @ J.T + 1e-8 * np.eye(6))
        step = Jp @ err
        if q_rest is not None and n > 6:
            step = step + 0.5 * (np.eye(n) - Jp @ J) @ (np.asarray(q_rest) - q)
        if err @ err < tol**2 and step @ step < tol**2:
            break
        q = q + step
        err, J = residual(q)
    return q, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))


def _abs_det(robot: RobotModel, q: np.ndarray) -> float:
    J = robot.jacobian(q)
    return float(np.sqrt(abs(np.linalg.det(J @ J.T))))


@dataclass
class ReachTrajectory:
    start: np.ndarray  # (3,)
    goals: np.ndarray  # (R, 3)
    reach_time: float
    hold_time: float
    centre_q: np.ndarray | None = None  # the posture the goals were drawn around, if not q = 0

    @property
    def segment_time(self) -> float:
        return self.reach_time + self.hold_time

    @property
    def duration(self) -> float:
        return self.segment_time * len(self.goals)

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        """Desired end-effector position at time(s) t, shape t.shape + (3,)."""
        t = np.asarray(t, dtype=float)
        k = np.clip((t // self.segment_time).astype(int), 0, len(self.goals) - 1)
        tau = t - k * self.segment_time
        prev = np.where(k[..., None] == 0, self.start, self.goals[np.maximum(k - 1, 0)])
        s = np.clip(tau / self.reach_time, 0.0, 1.0)[..., None]
        return prev + s * (self.goals[k] - prev)

    def reach_index(self, t: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(t) // self.segment_time).astype(int), 0, len(self.goals) - 1)


def make_reach_trajectory(robot: RobotModel, cfg: ReachConfig, rng: np.random.Generator,
                          R_des: np.ndarray | None = None) -> ReachTrajectory:
    """The goals of the module docstring; with `R_des` (3x3) each path is checked with that
    orientation held (`pose_ik`), as the pose task asks."""
    n = robot.n
    centre = np.zeros(n) if cfg.centre_q is None else np.asarray(cfg.centre_q, dtype=float)
    q_start = centre if cfg.start_q is None else np.asarray(cfg.start_q, dtype=float)
    goal_lim = np.deg2rad(cfg.goal_limit_deg)
    path_lim = np.deg2rad(cfg.path_limit_deg)
    # Redundant arms: the path check follows the posture term's null-space pull to the centre.
    rest = centre if n > 3 else None
    # Bound on |det J| over the box for the acceptance test (sampled, with headroom).
    probe = centre + rng.uniform(-goal_lim, goal_lim, (256, n))
    det_max = 1.05 * max(_abs_det(robot, q) for q in probe)

    goals, q_prev = [], q_start
    x_prev = robot.fk(q_start)
    for _ in range(1000 * cfg.n_reaches):
        if len(goals) == cfg.n_reaches:
            break
        q = centre + rng.uniform(-goal_lim, goal_lim, n)
        if rng.uniform() * det_max > _abs_det(robot, q):
            continue
        x_goal = robot.fk(q)
        if np.linalg.norm(x_goal - x_prev) < cfg.min_goal_distance:
            continue
        qs, ok = q_prev, True
        # A start pose outside the box (e.g. a robustness test) may leave it on the first path.
        lim = np.maximum(path_lim, np.abs(q_prev - centre)) if not goals else path_lim
        for s in np.linspace(0.0, 1.0, 21)[1:]:
            if R_des is None:
                qs = ik(robot, x_prev + s * (x_goal - x_prev), qs, q_rest=rest)
            else:
                qs, e_pos, e_rot = pose_ik(robot, x_prev + s * (x_goal - x_prev), R_des, qs, q_rest=rest)
                if e_pos > POSE_IK_TOL[0] or e_rot > POSE_IK_TOL[1]:
                    ok = False
                    break
            if np.any(np.abs(qs - centre) > lim):
                ok = False
                break
        if not ok:
            continue
        goals.append(x_goal)
        q_prev, x_prev = (qs if rest is not None else q), x_goal
    if len(goals) < cfg.n_reaches:
        raise RuntimeError("could not draw reachable goals; widen goal_limit_deg/path_limit_deg")
    return ReachTrajectory(robot.fk(q_start), np.array(goals), cfg.reach_time, cfg.hold_time,
                           centre_q=None if cfg.centre_q is None else centre)
