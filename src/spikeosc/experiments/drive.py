"""One `spikeosc drive` session: robot model, link, profile, controller, task, the driver, the outputs.

Robot model: the built-in FR3 (`RobotModel.builtin("fr3")`, site `ee` at the Franka Hand's TCP,
joints fr3_joint1..7 in the robot state's order; checked against franky-sim's O_T_EE to 1 um) for
the franka links and `--robot fr3`; Neurobot otherwise.

Profile (`spikeosc.robots.profile.robot_profile`) around the posture the robot starts in: the
state the link reports before motion (franka links) or the profile's nominal posture (plant
links). Gains, the force limit, the posture (null-space) gains and, for a network built here, the
neural domain all come from it. The FR3's start on franky-sim is Franka's home with joint 7 at
+pi/4, 90 deg from Menagerie's `home` keyframe (-pi/4): centring the profile on the keyframe would
put joint 7 outside the network's +-30 deg domain and make the posture term turn the hand by
90 deg at the start of the command, so the profile's home is the start posture.

FR3 task (the franka links, and `--robot fr3` on the plant links):
- Goals: forward kinematics (TCP) of the start posture plus uniform random joint offsets of
  +- the profile's goal_deg (20 deg) on all seven joints, accepted when the TCP lies in the safe
  box `FR3_GOAL_BOX`, at least 15 cm from the previous goal (the first from the start), and the
  straight path to it stays inside the joint ranges minus 10 deg and inside the profile's path
  box (start +- path_deg, 24 deg: the network's domain minus a margin), checked by damped
  least-squares IK along the segment with the posture pull. The box is convex, so the straight
  paths stay in it too. Each reach is a straight line over 3 s, then a 3 s hold
  (`ReachTrajectory`). The watchdog's workspace box is the goal box plus 10 cm.
- Gains: the profile's (derived from the task-space inertia at the start posture: heaviest
  direction at 10 rad/s, critically damped; the force limit admits 6 cm of error), the posture
  PD the profile's per-joint gains, dynamically consistent null space, on the host.
Neurobot keeps the reach experiment's goals (`make_reach_trajectory`) and its profile file's
(the paper's) gains.

Neural controller: `--controller-file F` (refused before any link starts when it was built for
another model, and before motion when the start posture is outside its domain), or else built
here over the profile (gravity off for a link that compensates gravity itself) and cached in
--out by `experiments.neural.controller_for` (its key holds the model, the options, the gravity
flag and the profile's domain, so a start posture with another domain builds another network).
"""

from __future__ import annotations

import gc
import math
import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

import spikeosc
from spikeosc.control.trajectory import ReachConfig, ReachTrajectory, ik, make_reach_trajectory
from spikeosc.links.base import LinkError, one_line
from spikeosc.links.drive import DriveConfig, DriveResult, drive, timing_stats, warm_kernels
from spikeosc.links.faults import FaultSpec, FaultyLink
from spikeosc.robots.model import RobotModel

LINKS = ("plant", "paced", "franka", "franka-sim")
CONTROLLERS = ("analytical", "neural")
TASKS = ("reach", "hold")
NEURONS = ("lif", "qif")
TUNINGS = ("analytic", "measured")
FR3_GOAL_BOX = ((0.30, 0.75), (-0.35, 0.35), (0.25, 0.75))  # m, robot base frame (TCP)
WORKSPACE_MARGIN = 0.10
MIN_GOAL_DISTANCE = 0.15
NEURAL_WARMUP_CYCLES = 300  # network time (s * 1e3) run at the start posture before motion
# The neural build's defaults for the drive command (see docs/drive.md: the smallest FR3 network
# that meets the real-time target and still reaches through franky-sim).
DEFAULT_NEURON = "lif"
DEFAULT_NEURONS = 64
DEFAULT_TUNING = "measured"


class SessionError(ValueError):
    """An input that turns out unusable once loaded (a controller file for another robot)."""


@dataclass(frozen=True)
class DriveOptions:
    link: str = "plant"
    host: str | None = None
    controller: str = "analytical"
    controller_file: Path | None = None
    task: str = "reach"
    reaches: int = 3
    seed: int = 0
    reach_time: float = 3.0
    hold_time: float = 3.0
    robot: str | None = None  # plant links: neurobot (default) or fr3; franka links: fr3
    stale_ms: float = 20.0
    deadline_ms: float = 2.0
    realtime_config: str = "ignore"
    workspace: tuple[float, ...] | None = None
    inject_fault: str | None = None
    velocity_ff: bool = True  # damp the velocity error; the paper's law trails a moving target
    server_timeout: float = 30.0
    # neural build (when no --controller-file)
    neuron: str = DEFAULT_NEURON
    neurons: int = DEFAULT_NEURONS
    tuning: str = DEFAULT_TUNING

    def validate(self) -> None:
        """Raise ValueError (one line) for a bad option, before anything starts."""
        if self.link not in LINKS:
            raise ValueError(f"unknown link {self.link!r}; expected one of {', '.join(LINKS)}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}; expected one of {', '.join(CONTROLLERS)}")
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; expected one of {', '.join(TASKS)}")
        if self.reaches <= 0:
            raise ValueError(f"--reaches must be a positive number, got {self.reaches}")
        if self.reach_time <= 0 or self.hold_time < 0:
            raise ValueError(f"--reach-time must be > 0 and --hold-time >= 0, got {self.reach_time}, {self.hold_time}")
        if self.link == "franka" and not self.host:
            raise ValueError("--link franka needs --host (the robot's FCI address)")
        if self.link != "franka" and self.host:
            raise ValueError(f"--host is only for --link franka (got --link {self.link})")
        if self.neuron not in NEURONS:
            raise ValueError(f"--neuron {self.neuron!r}; expected one of {', '.join(NEURONS)}")
        if self.tuning not in TUNINGS:
            raise ValueError(f"--tuning {self.tuning!r}; expected one of {', '.join(TUNINGS)}")
        if not (isinstance(self.neurons, int) and 1 <= self.neurons <= 4096):
            raise ValueError(f"--neurons must be an integer in [1, 4096], got {self.neurons}")
        if self.controller_file is not None and not Path(self.controller_file).is_file():
            raise ValueError(f"controller file {str(self.controller_file)!r} does not exist")
        if self.robot not in (None, "neurobot", "fr3"):
            raise ValueError(f"unknown robot {self.robot!r}; expected neurobot or fr3")
        if self.link.startswith("franka") and self.robot not in (None, "fr3"):
            raise ValueError(f"--link {self.link} drives the FR3, not {self.robot}")
        if not (0 < self.stale_ms <= 1000) or not (0 < self.deadline_ms <= 1000):
            raise ValueError("--stale-ms and --deadline-ms must be in (0, 1000] ms")
        if self.realtime_config not in ("ignore", "enforce"):
            raise ValueError(f"--realtime {self.realtime_config!r}; expected ignore or enforce")
        if self.workspace is not None:
            w = self.workspace
            if len(w) != 6 or not all(math.isfinite(v) for v in w) or any(w[2 * i] >= w[2 * i + 1] for i in range(3)):
                raise ValueError(f"--workspace needs xmin,xmax,ymin,ymax,zmin,zmax with min < max, got {w}")
        if self.inject_fault is not None:
            spec = FaultSpec.parse(self.inject_fault)
            if spec.needs_server and self.link != "franka-sim":
                raise ValueError(f"fault {self.inject_fault!r} needs --link franka-sim (a server to pause or kill)")

    def to_dict(self) -> dict:
        return asdict(self)


# ------------------------------------------------------------------------------ robot and task
def robot_for(opts: DriveOptions) -> RobotModel:
    if opts.link.startswith("franka") or opts.robot == "fr3":
        return RobotModel.builtin("fr3")
    return RobotModel.builtin("neurobot")


def joint_ranges(robot: RobotModel) -> np.ndarray | None:
    """(n, 2) joint ranges in q, +-inf where unlimited; None when no coordinate is limited."""
    lo, hi = robot.joint_ranges()
    if not (np.isfinite(lo).any() or np.isfinite(hi).any()):
        return None
    return np.column_stack([lo, hi])


def session_profile(robot: RobotModel, q_start: np.ndarray):
    """The robot's profile centred on the start posture (see the module docstring)."""
    from spikeosc.robots.model import ModelError
    from spikeosc.robots.profile import robot_profile

    try:
        return robot_profile(robot, home=np.asarray(q_start, float))
    except ModelError as exc:
        raise SessionError(f"no profile for {robot.name} at the start posture "
                           f"{np.round(np.rad2deg(q_start), 1).tolist()} deg: {exc}") from None


def drive_config(profile, **over) -> DriveConfig:
    g, post = profile.gains, profile.posture
    return DriveConfig(kp=tuple(g.kp), kv=tuple(g.kv), force_limit=float(g.force_limit),
                       posture_kp=None if post is None else tuple(post.kp),
                       posture_kd=None if post is None else tuple(post.kd), **over)


def sample_home_goals(robot: RobotModel, q_home: np.ndarray, n_goals: int, rng: np.random.Generator,
                      box=FR3_GOAL_BOX, offset_deg: float = 20.0, min_distance: float = MIN_GOAL_DISTANCE,
                      ranges: np.ndarray | None = None, path_margin_deg: float = 10.0,
                      path_deg: float | None = None) -> np.ndarray:
    """Goals as the module docstring describes: (n_goals, 3)."""
    box = np.asarray(box, float)
    lo, hi = np.full(robot.n, -np.inf), np.full(robot.n, np.inf)
    if ranges is not None:
        lo, hi = ranges[:, 0] + math.radians(path_margin_deg), ranges[:, 1] - math.radians(path_margin_deg)
    if path_deg is not None:
        lo = np.maximum(lo, q_home - math.radians(path_deg))
        hi = np.minimum(hi, q_home + math.radians(path_deg))
    off = math.radians(offset_deg)
    goals, x_prev, q_prev = [], robot.fk(q_home), np.array(q_home, float)
    for _ in range(2000 * n_goals):
        if len(goals) == n_goals:
            break
        q = q_home + rng.uniform(-off, off, robot.n)
        x = robot.fk(q)
        if (x < box[:, 0]).any() or (x > box[:, 1]).any() or np.linalg.norm(x - x_prev) < min_distance:
            continue
        qs, ok = q_prev, True
        for s in np.linspace(0.0, 1.0, 11)[1:]:
            qs = ik(robot, x_prev + s * (x - x_prev), qs, q_rest=q_home)
            if (qs < lo).any() or (qs > hi).any():
                ok = False
                break
        if not ok:
            continue
        goals.append(x)
        x_prev, q_prev = x, qs
    if len(goals) < n_goals:
        raise RuntimeError(f"drew only {len(goals)} of {n_goals} goals inside the box {box.tolist()}")
    return np.array(goals)


def make_task(opts: DriveOptions, robot: RobotModel, q_home: np.ndarray, profile=None) -> ReachTrajectory:
    rng = np.random.default_rng(opts.seed)
    x0 = robot.fk(q_home)
    if opts.task == "hold":
        return ReachTrajectory(x0, np.repeat(x0[None], opts.reaches, axis=0), opts.reach_time, opts.hold_time)
    if robot.name == "neurobot":
        cfg = ReachConfig(n_reaches=opts.reaches, reach_time=opts.reach_time, hold_time=opts.hold_time,
                          start_q=tuple(q_home))
        return make_reach_trajectory(robot, cfg, rng)
    goals = sample_home_goals(robot, q_home, opts.reaches, rng, ranges=joint_ranges(robot),
                              offset_deg=profile.goal_deg if profile else 20.0,
                              path_deg=profile.path_deg if profile else None)
    return ReachTrajectory(x0, goals, opts.reach_time, opts.hold_time)


def workspace_box(opts: DriveOptions, traj: ReachTrajectory) -> tuple[float, ...]:
    if opts.workspace is not None:
        return tuple(opts.workspace)
    pts = np.vstack([traj.start[None], traj.goals])
    lo, hi = pts.min(axis=0) - WORKSPACE_MARGIN, pts.max(axis=0) + WORKSPACE_MARGIN
    return tuple(float(v) for pair in zip(lo, hi) for v in pair)


# ------------------------------------------------------------------------------ controller
def load_controller_file(opts: DriveOptions, robot: RobotModel):
    """The compiled controller of --controller-file, refused (SessionError, one line) when it was
    built for another model than `robot`: checked before any link or server starts."""
    from spikeosc.experiments.neural import load_compiled
    from spikeosc.robots.fingerprint import fingerprint

    try:
        compiled = load_compiled(opts.controller_file)
        compiled.check_model(fingerprint(robot))
    except Exception as exc:
        raise SessionError(f"controller file {str(opts.controller_file)!r} cannot drive {robot.name}: "
                           f"{' '.join(str(exc).split())}") from None
    return compiled


def compiled_gravity(compiled) -> bool:
    """Whether a compiled network's torques contain gravity (files from before the flag: yes)."""
    return bool(compiled.settings.get("gravity", True))


def domain_miss(compiled, q: np.ndarray) -> str | None:
    """None when q lies inside the network's joint domain, else a one-line description."""
    lo, hi = compiled.settings.get("domain_lo"), compiled.settings.get("domain_hi")
    if lo is None or hi is None:
        return None
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    bad = np.nonzero((q < lo) | (q > hi))[0]
    if bad.size == 0:
        return None
    j = int(bad[0])
    return (f"joint {j + 1} starts at {math.degrees(q[j]):.1f} deg, outside the network's domain "
            f"[{math.degrees(lo[j]):.1f}, {math.degrees(hi[j]):.1f}] deg")


def neural_compiled(opts: DriveOptions, robot: RobotModel, profile, gravity: bool, out: Path,
                    say: Callable[[str], None]):
    """The network for this session from the one controller cache (`controller_for`, in `out`):
    reused when it was built for the same model, options, gravity and profile (its domain is
    centred on the start posture), else built over the profile and saved. Returns (compiled, info)."""
    from spikeosc.experiments.neural import NeuralOptions, controller_for

    nopts = NeuralOptions(neurons=opts.neurons, neuron=opts.neuron, tuning=opts.tuning)
    say(f"the {robot.name} network ({opts.neurons} {opts.neuron} neurons per pool, {opts.tuning} "
        f"tuning, gravity {'on' if gravity else 'off'})")
    src = controller_for(robot, nopts, opts.seed, cache_dir=out, profile=profile, gravity=gravity)
    c = src.compiled
    if src.built:
        say(f"built {len(c.pools)} pools ({c.n_neurons} neurons) in {src.build_s:.1f} s, saved as {src.path}")
        return c, {"file": str(src.path), "built": True, "build_s": src.build_s}
    say(f"using the cached controller {src.path}")
    return c, {"file": str(src.path), "built": False}


def warm_controller(controller, robot: RobotModel, q_home: np.ndarray, cycles: int) -> np.ndarray:
    """Run the controller at the start posture with f = 0 before motion: compiles its kernels
    and lets a network's filters settle (a layered network is primed first, layer by layer), so
    the first command is not a jump from zero."""
    q2 = np.asarray(q_home, float)[None]
    f2 = np.zeros((1, 3))
    tau = np.zeros((1, robot.n))
    if cycles > 1 and hasattr(controller, "prime"):
        controller.prime(q2, f2)
    for _ in range(cycles):
        tau = controller(q2, f2)
    tau = np.asarray(tau)
    if tau.shape != (1, robot.n):
        raise ValueError(f"the controller returns torques of shape {tau.shape}; the robot has {robot.n} joints")
    return tau[0]


def gravity_handling(controller_gravity: bool, link_compensates: bool) -> dict:
    """What the driver does with gravity, in words, for metrics.json."""
    if controller_gravity and link_compensates:
        how = ("the controller's output contains gravity and the robot compensates it: the host model's G "
               "is subtracted (a network's own gravity error is sent)")
    elif controller_gravity:
        how = ("the controller's output contains gravity: the host model's G is taken out before the rate "
               "limiter and added back after it, so the controller's own gravity torque is sent")
    elif link_compensates:
        how = "the controller computes J^T f alone and the robot compensates gravity: sent as it is"
    else:
        how = "the controller computes J^T f alone: the host model's G is added after the rate limiter"
    return {"controller_includes_gravity": bool(controller_gravity), "link_compensates_gravity": bool(link_compensates),
            "model_gravity_subtracted": bool(controller_gravity), "model_gravity_added": not link_compensates,
            "handling": how}


# ------------------------------------------------------------------------------ metrics
def drive_metrics(res: DriveResult, traj: ReachTrajectory, cfg: DriveConfig) -> dict:
    log = res.log
    err = log["x"] - log["x_des"]
    n_cyc = res.cycles
    per_reach = []
    if n_cyc:
        idx = traj.reach_index(log["t"])
        for r in range(len(traj.goals)):
            sel = idx == r
            per_reach.append(np.sqrt(np.mean(err[sel] ** 2, axis=0)).tolist() if sel.any() else None)
    rmse = np.sqrt(np.mean(err**2, axis=0)).tolist() if n_cyc else None
    period = log["period_ms"]
    misses = int(np.count_nonzero(period[np.isfinite(period)] > cfg.deadline_ms))
    return {
        "stopped_by": res.stopped_by,
        "stop_reason": res.reason,
        "cycles": n_cyc,
        "robot_time_s": float(log["t"][-1]) if n_cyc else 0.0,
        "rmse_m": rmse,
        "rmse_norm_m": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if n_cyc else None,
        "per_reach_rmse_m": per_reach,
        "max_error_m": float(np.max(np.linalg.norm(err, axis=1))) if n_cyc else None,
        "cycle_period_ms": timing_stats(period),
        "compute_ms": timing_stats(log["compute_ms"]),
        "controller_ms": timing_stats(log["controller_ms"]),
        "deadline_ms": cfg.deadline_ms,
        "deadline_misses": misses,
        "deadline_miss_fraction": misses / max(n_cyc - 1, 1),
        "rate_limited_cycles": res.counters.get("rate_limited_cycles", 0),
        "force_clipped_axes": res.counters.get("force_clipped_axes", 0),
        "max_abs_torque_nm": np.abs(log["tau"]).max(axis=0).tolist() if n_cyc else None,
        "max_joint_offset_deg": (float(np.rad2deg(np.abs(log["q"] - log["q"][0]).max())) if n_cyc else None),
    }


# ------------------------------------------------------------------------------ the session
def run_session(opts: DriveOptions, out: Path, say: Callable[[str], None] = lambda s: None) -> dict:
    """Run one drive session and write metrics.json and log.npz into `out`; returns the document.

    Errors before motion (a controller file for another model, cannot connect, server does not
    start, a start posture outside the network's domain) raise SessionError or LinkError;
    everything after motion starts ends as `stopped_by` in the document."""
    from spikeosc.control.osc import AnalyticalController
    from spikeosc.experiments.io import write_json, write_npz
    from spikeosc.experiments.neural import NeuralOptions, make_runtime
    from spikeosc.links.franka import FrankaLink, franky_sim_server
    from spikeosc.links.plant import PacedPlantLink, PlantLink

    opts.validate()
    out = Path(out)
    fault = FaultSpec.parse(opts.inject_fault) if opts.inject_fault else None
    robot = robot_for(opts)
    ranges = joint_ranges(robot)
    warm_kernels(robot.n)
    # A controller file is loaded and checked against the model before any link or server starts.
    compiled = load_controller_file(opts, robot) if opts.controller == "neural" and opts.controller_file else None
    over = dict(stale_ms=opts.stale_ms, deadline_ms=opts.deadline_ms, velocity_ff=opts.velocity_ff)
    server = None
    ctrl_info: dict = {"kind": opts.controller}
    with ExitStack() as stack:
        if opts.link.startswith("franka"):
            host = opts.host
            if opts.link == "franka-sim":
                say("starting franky-sim on loopback")
                server = stack.enter_context(franky_sim_server(timeout=opts.server_timeout,
                                                               log_path=out / "franky_sim.log"))
                host = server.host
            link = FrankaLink(host, opts.realtime_config)
            say(f"connecting to {host}")
            q_home = link.initial_state().q.copy()
            profile = session_profile(robot, q_home)
        else:
            from spikeosc.robots.profile import robot_profile

            profile = robot_profile(robot)
            q_home = np.array(profile.home, float)
            cls = PacedPlantLink if opts.link == "paced" else PlantLink
            link = cls(robot, profile.plant, q_start=q_home)
        if abs(link.control_period - 1e-3) > 1e-12:
            raise SessionError(f"link {opts.link} runs a {link.control_period * 1e3:g} ms cycle; the driver runs 1 ms")
        # ---- the controller, before any motion
        if opts.controller == "analytical":
            controller, ctrl_gravity = AnalyticalController(robot), True
        else:
            want_gravity = not link.compensates_gravity
            if compiled is not None:
                miss = domain_miss(compiled, q_home)
                if miss:
                    raise SessionError(f"controller file {str(opts.controller_file)!r}: {miss}; move the robot "
                                       f"into it or build a network around this posture (leave out --controller-file)")
                ctrl_info.update(file=str(opts.controller_file), built=False)
            else:
                compiled, info = neural_compiled(opts, robot, profile, want_gravity, out, say)
                ctrl_info.update(info)
            ctrl_gravity = compiled_gravity(compiled)
            nopts = NeuralOptions(neurons=compiled.pools[0].n_neurons, neuron=compiled.pools[0].neuron,
                                  decode=profile.decode)
            try:
                controller = make_runtime(compiled, nopts, opts.seed, batch=1, control_period=link.control_period)
            except Exception as exc:
                raise SessionError(f"cannot run the compiled controller: {one_line(exc)}") from None
            ctrl_info.update(pools=len(compiled.pools), neurons=int(compiled.n_neurons),
                             neurons_per_pool=int(compiled.pools[0].n_neurons), neuron=compiled.pools[0].neuron,
                             layers=int(getattr(controller, "n_layers", 1)), decode=profile.decode,
                             tuning=compiled.settings.get("tuning"), gravity=ctrl_gravity)
        try:
            warm_controller(controller, robot, q_home, NEURAL_WARMUP_CYCLES if opts.controller == "neural" else 3)
        except Exception as exc:
            raise SessionError(f"controller {opts.controller!r} cannot drive {robot.name} ({robot.n} joints): "
                               f"{one_line(exc)}") from None
        cfg = drive_config(profile, **over)
        traj = make_task(opts, robot, q_home, profile if robot.n > 3 else None)
        cfg = replace(cfg, workspace=workspace_box(opts, traj))
        steps = int(round(traj.duration / link.control_period))
        x_des = traj(np.arange(steps) * link.control_period)
        xdot_des = np.gradient(x_des, link.control_period, axis=0)
        if fault is not None:
            link = FaultyLink(link, fault, server.pid if server is not None else None)
        say(f"driving: {opts.task}, {opts.reaches} x ({opts.reach_time:g} s + {opts.hold_time:g} s), "
            f"{opts.controller} controller, link {opts.link}")
        gc.collect()  # now, not in a cycle (`links.drive.drive` pauses collection in its loop)
        t0 = time.perf_counter()
        try:
            link.__enter__()
        except LinkError:
            raise
        except Exception as exc:
            raise LinkError(f"cannot start the link: {one_line(exc)}") from None
        try:
            res = drive(link, robot, controller, x_des, q_home, cfg, joint_ranges=ranges, xdot_des=xdot_des,
                        controller_gravity=ctrl_gravity)
        finally:
            link.__exit__(None, None, None)
        wall = time.perf_counter() - t0
    metrics = drive_metrics(res, traj, cfg)
    metrics["wall_time_s"] = wall
    metrics["finish"] = getattr(link, "finish", None)
    metrics["gravity"] = gravity_handling(ctrl_gravity, link.compensates_gravity)
    metrics["controller"] = ctrl_info
    if hasattr(controller, "input_saturation_fraction"):
        metrics["controller"]["input_saturation_fraction"] = float(controller.input_saturation_fraction)
    if fault is not None:
        metrics["injected_fault"] = opts.inject_fault
    params = {
        "options": opts.to_dict(),
        "robot": robot.name,
        "site": robot.site,
        "n_joints": robot.n,
        "drive": cfg.to_dict(),
        "profile": profile.to_dict(),
        "compensates_gravity": bool(link.compensates_gravity),
        "host": getattr(link, "host", None),
        "q_home": q_home,
        "start_m": traj.start,
        "goals_m": traj.goals,
        "version": spikeosc.__version__,
    }
    doc = {"metrics": metrics, "params": params}
    written = {"metrics": str(write_json(out / "metrics.json", doc)),
               "log": str(write_npz(out / "log.npz", **res.log))}
    if server is not None:
        written["server_log"] = str(server.log_path)
    doc["outputs"] = written
    doc["exit_code"] = res.exit_code
    return doc
