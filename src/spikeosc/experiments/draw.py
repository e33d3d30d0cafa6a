"""The drawing experiment (paper IV.A): draw a shape with a pen on a surface that is being shaken.

A run, in order:
  1. Write the scene (robot + pen + surface welded to a mocap shaker) to DIR/scene.xml; the plant
     loads it from there, with all its non-idealities on.
  2. Start with the pen `lift` above the shape's first point; over `approach_time` the target
     descends to `press_depth` below the surface (with the reduced vertical gain kp_z this
     commands a pressing force of about kp_z * press_depth), then holds there for `settle_time`.
  3. Drawing: the target runs along the shape at constant speed, in the surface's frame. Each
     control step the host reads the surface's pose (as a motion tracker would), maps the
     shape's point to the world, and differentiates the world target for the PD's velocity term,
     so the pen follows the surface when it moves. The shaker follows the perturbation, which
     ramps in when drawing starts.
  4. Metrics over the drawing phase (see `draw_metrics`), the log and the figures.

Only the drawing phase counts in the metrics; the approach is the pen landing.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

import spikeosc
from spikeosc.control.drawing import (ShapePath, SurfaceParams, make_shape, parse_perturbation,
                                     surface_targets)
from spikeosc.control.osc import Gains, TaskPD
from spikeosc.control.trajectory import ik
from spikeosc.experiments.io import write_json, write_npz
from spikeosc.experiments.metrics import EpisodeParts, episode_metrics
from spikeosc.engine import mujoco_c as C
from spikeosc.robots.drawing_scene import (PenFriction, SceneConfig, SceneIds, SceneParams, scene_addresses,
                                          scene_record, scene_robot, write_scene)
from spikeosc import engine
from spikeosc.sim.loop import Controller
from spikeosc.sim.plant import Plant, PlantConfig

CONTACT_THRESHOLD_N = 1e-3
# Stability verdict thresholds: far above anything a drawing motion needs (the surface moves at
# well under 1 m/s), far below what a diverging loop reaches within a fraction of a second.
MAX_JOINT_SPEED = 10.0  # rad/s
MAX_EE_SPEED = 2.0  # m/s
MAX_TORQUE_SATURATION = 0.01  # fraction of steps with a command at the torque limit
# The robot that draws: the paper's drawing task (IV.A) is Neurobot's, and the scene
# (robots/drawing_scene.py) mounts the pen and the shaken surface on its MJCF.
DRAW_ROBOT = "neurobot"


@dataclass(frozen=True)
class DrawConfig:
    shape: str = "circle"
    size: float = 0.04  # m, half the shape's larger extent
    speed: float = 0.05  # m/s along the shape
    duration: float = 12.0  # s of robot time, approach included
    perturb: str = "none"
    approach_time: float = 1.0
    settle_time: float = 0.5
    lift: float = 0.02  # m, the pen tip's start height above the surface
    press_depth: float = 0.09  # m, how far below the surface the target sits
    # The paper reduced the vertical gains for compliance (IV.A): kp_z = 20 N/m instead of 60.
    # Over a 9 cm press that commands 1.8 N, a firm writing force (handwriting is 1-3 N) and the
    # least that keeps the spiking controller's pen down: with the probabilistic decoder the
    # torque noise (~1 N m SD per joint at 256 neurons per pool) is about 1 N of task force,
    # and at 1.2 N (6 cm) the pen was off the surface 18 % of the time under random:0.05 and
    # 10 % unperturbed; at 1.8 N, 2 %. kv_z = 8 N s/m damps the pen's vertical motion off the
    # surface (zeta ~ 0.7 for the arm's ~0.5 kg vertical inertia) without fighting the surface's
    # motion, since the damping acts on the velocity relative to the moving target.
    kp: tuple[float, float, float] = (60.0, 60.0, 20.0)
    kv: tuple[float, float, float] = (24.0, 24.0, 8.0)
    ramp: float = 0.5  # s over which the perturbation ramps in
    tracker_filter_tau: float = 0.005  # s, low-pass of the tracker's differentiated target
    scene: SceneConfig = field(default_factory=SceneConfig)

    @property
    def t_draw(self) -> float:
        return self.approach_time + self.settle_time

    def gains(self) -> Gains:
        return Gains(kp=tuple(self.kp), kv=tuple(self.kv))

    def validate(self) -> None:
        if not (self.duration > self.t_draw and math.isfinite(self.duration)):
            raise ValueError(f"duration {self.duration:g} s must exceed the approach and settle time "
                             f"({self.t_draw:g} s)")
        if not 0.0 <= self.press_depth <= 0.1:
            raise ValueError(f"press depth {self.press_depth:g} m is out of range [0, 0.1] m")
        if self.size > 0.06:
            raise ValueError(f"shape size {self.size:g} m is out of range: at most 0.06 m keeps the "
                             "shape inside the reachable region of the surface")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["t_draw"] = self.t_draw
        return d


@dataclass
class DrawResult:
    log: dict[str, np.ndarray]
    shape: ShapePath
    metrics: dict
    params: dict = field(default_factory=dict)


class SurfaceTarget:
    """The host's target: the shape's current point in the surface frame, mapped to the world by
    the surface's tracked pose; with its velocity, from a filtered difference.

    A declared online target of the engine (`target_online`): its path in the surface frame is
    known up front (`local`, for every control step of the drawing), only the frame is read
    online; `control.drawing.surface_targets` does that on either backend (`compiled_params`)."""

    def __init__(self, cfg: DrawConfig, shape: ShapePath, ids: SceneIds, pen_radius: float, dt: float,
                 plant: Plant):
        self.cfg, self.shape, self.ids, self.dt = cfg, shape, ids, dt
        self.r = pen_radius
        self.hz = cfg.scene.surface_half_size[2]
        self.uv0 = shape(0.0)[0]
        self.alpha = 1.0 if cfg.tracker_filter_tau <= 0 else dt / (cfg.tracker_filter_tau + dt)
        t = np.arange(int(round(cfg.duration / dt))) * dt
        self.path = np.array([self.local(tk)[0] for tk in t]).reshape(len(t), 3)
        B = plant.batch
        self.params = SurfaceParams(
            np.array([[d.xpos.ctypes.data, d.xmat.ctypes.data] for d in plant.data], dtype=np.int64),
            int(plant.model.nbody), int(ids.surface_body), float(self.hz), self.path, float(self.alpha),
            float(dt), np.zeros(1, dtype=np.int64), np.zeros((B, 3)), np.zeros((B, 3)))

    def local(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Target (u, v, h) of the pen centre in the surface frame and its velocity there."""
        c = self.cfg
        h_press = self.r - c.press_depth
        if t < c.t_draw:
            s = min(t / c.approach_time, 1.0)
            h = self.r + c.lift + (h_press - self.r - c.lift) * s * s * (3 - 2 * s)
            return np.array([*self.uv0, h]), np.zeros(3)
        uv, uv_dot = self.shape(t - c.t_draw)
        return np.array([*uv, h_press]), np.array([*uv_dot, 0.0])

    def reset(self) -> None:
        """A new episode: the velocity filter starts again at the first step."""
        self.params.started[0] = 0

    def __call__(self, k: int, t: float, plant: Plant) -> tuple[np.ndarray, np.ndarray]:
        B = plant.batch
        if not 0 <= k < len(self.path) or B != len(self.params.adr):
            raise ValueError(f"the surface target has {len(self.path)} steps of {len(self.params.adr)} "
                             f"robots; asked for step {k} of {B}")
        x, v = np.empty((B, 3)), np.empty((B, 3))
        surface_targets(self.params, k, x, v)
        return x, v

    def compiled_params(self) -> SurfaceParams:
        return self.params


class SceneRecorder:
    """The drawing's recorder (an episode recorder, either backend): logs the world's state at
    step k, applies the pen friction for the next period, then moves the shaker
    (`robots.drawing_scene.scene_record`)."""

    def __init__(self, plant: Plant, tracker: SurfaceTarget, disp: np.ndarray, rest: np.ndarray):
        self.plant, self.tracker, self.disp, self.rest = plant, tracker, disp, rest
        T, B, m = len(disp), plant.batch, plant.model
        self.ids = ids = tracker.ids
        self.surface_origin = np.empty((T, B, 3))
        self.surface_rot = np.empty((T, B, 3, 3))
        self.shaker_pos = np.empty((T, B, 3))
        self.normal_force = np.empty((T, B))
        self.pen_local = np.empty((T, B, 3))
        self.qpos = np.empty((T, B, m.nq))
        self.mocap_pos = np.empty((T, B, 3))
        self.friction_force = np.empty((T, B, 3))
        self.site = plant.robot.site_id
        sc = tracker.cfg.scene
        self.friction = PenFriction(m, ids, sc.friction, sc.slip_speed, sc.pen_radius)
        shaker = np.ascontiguousarray(np.asarray(rest, dtype=float) + np.asarray(disp, dtype=float))
        self.params = SceneParams(
            C.FN, m._address, C.contact_layout(), scene_addresses(plant.data), self.friction.pen_body,
            ids.surface_body, ids.pen_geom, ids.surface_geom, int(self.site), ids.mocap, int(m.nq),
            int(m.nbody), int(m.ngeom), float(tracker.hz), float(sc.friction), float(sc.slip_speed**2),
            float(sc.pen_radius), shaker, self.surface_origin, self.surface_rot, self.shaker_pos,
            self.normal_force, self.pen_local, self.qpos, self.mocap_pos, self.friction_force,
            np.zeros((4, 6)), np.zeros(6))

    def __call__(self, k: int) -> None:
        if not 0 <= k < len(self.disp):
            raise ValueError(f"the scene recorder has {len(self.disp)} steps; asked to record step {k}")
        scene_record(self.params, k)

    def compiled_params(self) -> SceneParams:
        return self.params


def draw_metrics(log: dict[str, np.ndarray], cfg: DrawConfig, plant_cfg: PlantConfig, b: int = 0) -> dict:
    """Metrics over the drawing phase (t >= t_draw) of robot b.

    In-plane error: the pen's (u, v) in the surface frame against the shape's point at the same
    time. Contact: pen-surface normal force above 1 mN. Speeds come from the true state. Stable:
    everything finite, joint speeds under 10 rad/s, end-effector speed under 2 m/s and torque
    commands at the limit in under 1 % of the steps, through the whole run.
    """
    t = log["t"]
    dt = plant_cfg.control_period
    sel = t >= cfg.t_draw - 1e-12
    if not sel.any():  # a run stopped before the pen landed: score what ran (it is flagged stopped)
        sel = np.ones_like(sel)
    uv = log["pen_local"][:, b, :2]
    uv_des = log["target_local"][:, b, :2]
    err = np.linalg.norm(uv - uv_des, axis=1)[sel]
    fn = log["normal_force"][:, b]
    contact = fn > CONTACT_THRESHOLD_N
    x = log["x"][:, b]
    ee_speed = np.linalg.norm(np.diff(x, axis=0), axis=1) / dt
    qdot = np.diff(log["q"][:, b], axis=0) / dt
    tau = log["tau"][:, b]
    lim = np.asarray(plant_cfg.torque_limit)
    saturated = np.any(np.abs(tau) >= 0.999 * lim, axis=1) if plant_cfg.torque_limit_on else np.zeros(len(t), bool)
    finite = bool(all(np.all(np.isfinite(log[k])) for k in ("q", "x", "tau", "f", "normal_force")))
    peak_joint_speed = float(np.max(np.abs(qdot))) if len(qdot) else 0.0
    peak_ee_speed = float(np.max(ee_speed)) if len(ee_speed) else 0.0
    sat_frac = float(np.mean(saturated))
    checks = {
        "finite": finite,
        "joint_speed_bounded": peak_joint_speed < MAX_JOINT_SPEED,
        "ee_speed_bounded": peak_ee_speed < MAX_EE_SPEED,
        "torque_bounded": sat_frac < MAX_TORQUE_SATURATION,
    }
    height = log["pen_local"][sel, b, 2] - cfg.scene.pen_radius
    disp = log["surface_origin"][:, b] - log["surface_origin"][0, b]
    f_draw = fn[sel]
    # Lift-offs: contact lost for at least 10 ms in a row.
    c = contact[sel]
    edges = np.flatnonzero(np.diff(c.astype(int)) == -1)
    lifts = 0
    for e in edges:
        rest = c[e + 1:]
        n_off = int(np.argmax(rest)) if rest.any() else len(rest)
        lifts += n_off >= int(round(0.01 / dt))
    return {
        "inplane_rmse_m": float(np.sqrt(np.mean(err**2))),
        "inplane_max_error_m": float(np.max(err)),
        "inplane_mean_error_m": float(np.mean(err)),
        "contact_fraction": float(np.mean(c)),
        # The pen tip's height above the surface (m): how far a lift-off goes.
        "pen_height_p95_m": float(np.percentile(height, 95)),
        "pen_height_max_m": float(np.max(height)),
        "lift_offs": int(lifts),
        "normal_force_mean_n": float(np.mean(f_draw)),
        "normal_force_std_n": float(np.std(f_draw)),
        "normal_force_max_n": float(np.max(f_draw)),
        "normal_force_commanded_n": float(cfg.kp[2] * cfg.press_depth),
        "peak_ee_speed_m_s": peak_ee_speed,
        "peak_joint_speed_rad_s": peak_joint_speed,
        "peak_torque_nm": np.max(np.abs(tau), axis=0),
        "torque_saturation_fraction": sat_frac,
        "surface_peak_displacement_m": float(np.max(np.linalg.norm(disp, axis=1))),
        "surface_peak_speed_m_s": float(np.max(np.linalg.norm(np.diff(log["surface_origin"][:, b], axis=0), axis=1)) / dt),
        "stable": bool(all(checks.values())),
        "stability_checks": checks,
        "laps": float((t[-1] - cfg.t_draw) / log["lap_time"]) if log["lap_time"] > 0 else 0.0,
    }


def run_draw(
    controller: Controller,
    controller_name: str,
    seed: int,
    out: Path,
    cfg: DrawConfig = DrawConfig(),
    plant_cfg: PlantConfig = PlantConfig(),
    reference: Controller | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    extra_params: dict | None = None,
    host=(),
    backend: str = "auto",
) -> DrawResult:
    """Run the drawing task; the perturbation draws from `np.random.default_rng(seed)`. `host`:
    host terms added to the controller's torques (the adaptive pool, `spikeosc.runtime.adaptive`);
    backend: the engine's (`engine.run`; both give the same log bit for bit)."""
    cfg.validate()
    shape = make_shape(cfg.shape, cfg.size, cfg.speed)
    pert = parse_perturbation(cfg.perturb)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scene_path = write_scene(out / "scene.xml", cfg.scene)
    robot = scene_robot(scene_path)
    plant = Plant(robot, plant_cfg)
    ids = SceneIds.of(plant.model)
    dt = plant_cfg.control_period
    steps = int(round(cfg.duration / dt))
    t = np.arange(steps) * dt
    # The shaker's pose for the period after step k is the perturbation at t_{k+1}.
    disp = pert.displacement(t + dt, np.random.default_rng(seed), start=cfg.t_draw, ramp=cfg.ramp)
    rest = np.array(plant.model.body_pos[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "shaker")])
    tracker = SurfaceTarget(cfg, shape, ids, cfg.scene.pen_radius, dt, plant)
    x0 = cfg.scene.surface_top + tracker.local(0.0)[0]
    q_start = ik(robot, x0, np.zeros(robot.n))
    rec = SceneRecorder(plant, tracker, disp, rest)
    pd = TaskPD(cfg.gains())
    t0 = time.perf_counter()
    # the online target and the scene recorder are declared components: either backend runs
    # them ("auto": compiled unless another component, e.g. a host term, has no compiled form)
    ep = engine.Episode(plant, controller, pd, cfg.duration, q_start, target_online=tracker,
                        reference=reference, recorders=(rec,), host=tuple(host))
    log = engine.run(ep, backend=backend, on_progress=on_progress)
    wall = time.perf_counter() - t0
    kept = len(log["t"])  # fewer than steps when the run was stopped (run_loop's guard)
    local = tracker.path[:kept]
    log.update(
        surface_origin=rec.surface_origin[:kept], surface_rot=rec.surface_rot[:kept],
        shaker_pos=rec.shaker_pos[:kept], normal_force=rec.normal_force[:kept],
        friction_force=rec.friction_force[:kept], pen_local=rec.pen_local[:kept], qpos_full=rec.qpos[:kept],
        target_local=np.broadcast_to(local[:, None, :], (kept, plant.batch, 3)).copy(),
        perturbation=disp[:kept], shape_points=shape.points, t_draw=np.array(cfg.t_draw),
        lap_time=np.array(shape.lap_time),
    )
    task = {**draw_metrics(log, cfg, plant_cfg), "shape": shape.name, "perturbation": pert.text}
    m = episode_metrics(log, task, EpisodeParts(controller=controller, pd=pd, name=controller_name, seed=seed,
                                                sim_time_s=cfg.duration, wall_s=wall, n_joints=robot.n))
    params = {
        "draw": cfg.to_dict(),
        "perturbation": pert.to_dict(),
        "shape_perimeter_m": shape.perimeter,
        "gains": cfg.gains().to_dict(),
        "plant": plant_cfg.to_dict(),
        "scene_file": str(scene_path),
        "start_q": q_start,
        "version": spikeosc.__version__,
        **(extra_params or {}),
    }
    return DrawResult(log, shape, m, params)


def write_draw_outputs(result: DrawResult, out: Path, title: str) -> dict[str, list[str]]:
    """metrics.json, log.npz and drawing.png/svg; returns the written paths by kind."""
    from spikeosc.experiments.draw_figures import drawing_figure

    out = Path(out)
    doc = {"metrics": result.metrics, "params": result.params}
    written = {"metrics": [str(write_json(out / "metrics.json", doc))]}
    written["log"] = [str(write_npz(out / "log.npz", **{k: np.asarray(v) for k, v in result.log.items()}))]
    written["figures"] = [str(p) for p in drawing_figure(result.log, result.metrics, out, title)]
    written["scene"] = [result.params["scene_file"]]
    return written


# ------------------------------------------------------------------------------ one drawing run
def draw_experiment(cfg: DrawConfig, controller_name: str, seed: int, out: Path, plant_cfg: PlantConfig, *,
                    opts=None, controller_file: Path | None = None,
                    video: bool = False, on_progress: Callable[[int, int], None] | None = None,
                    log: Callable[[str], None] = lambda s: None,
                    adapt=None) -> tuple[DrawResult, dict[str, list[str]]]:
    """One `spikeosc draw` run into `out` (Neurobot), in order:
      1. remove what an earlier run left in `out` that this run will not rewrite (a video when
         none is asked for, a controller.npz this run neither builds nor was given);
      2. the controller: the analytical one, or the spiking network of `controller_file`, or one
         built here with `opts` (NeuralOptions; default 256 QIF neurons per pool and the drawing's
         ridge, DRAW_NOISE_T_AVG, validated for contact-time spike noise) by
         experiments.neural.controller_for, saved as out/controller.npz;
      3. with `adapt` (an AdaptiveConfig; a network only) the adaptive pool joins as a host term:
         the file's adaptive section (learned decoders) if it has one, else a new pool
         (`runtime.adaptive.make_adaptive_term`);
      4. run the drawing (run_draw), with the analytical controller as the torque reference of a
         network, and write metrics.json, log.npz, the figures and scene.xml; with the pool, its
         readouts in metrics["adaptive"] and the network with the learned decoders as
         out/controller.npz.
    The video (render_video) is the caller's, after this. Returns (result, written paths); the
    network's file is params["controller_file"].
    Raises ValueError / CompiledFileError for a network that cannot run here."""
    from spikeosc.control.osc import AnalyticalController
    from spikeosc.experiments.neural import DRAW_NOISE_T_AVG, NeuralOptions, controller_for, make_runtime
    from spikeosc.robots.model import RobotModel

    out = Path(out)
    stale = [] if video else [out / "drawing.mp4"]  # 1
    own = out / "controller.npz"
    if controller_name != "neural" or (controller_file is not None and own.exists()
                                       and own.resolve() != Path(controller_file).resolve()):
        stale.append(own)
    for p in stale:
        if p.exists():
            p.unlink()
            log(f"removed {p.name} of an earlier run in {out}")
    rm = RobotModel.builtin(DRAW_ROBOT)  # 2
    extra: dict = {}
    reference = None
    if controller_name == "analytical":
        ctrl = AnalyticalController(rm)
    else:
        opts = opts or NeuralOptions(noise_t_avg=DRAW_NOISE_T_AVG)
        if controller_file is None:
            log(f"building the network ({opts.neurons} neurons per pool)")
        src = controller_for(rm, opts, seed, file=controller_file, save_to=own)
        if src.built:
            log(f"built the controller ({opts.neurons} neurons per pool) in {src.build_s:.1f} s")
        ctrl = make_runtime(src.compiled, opts, seed)
        reference = AnalyticalController(rm)
        extra = {"neural": opts.to_dict(), "controller_file": str(src.path),
                 "compiled_settings": getattr(src.compiled, "settings", {})}
    host = []
    if adapt is not None:  # 3
        if controller_name != "neural":
            raise ValueError("the adaptive pool joins the spiking network: it needs the neural controller")
        from spikeosc.robots.profile import robot_profile
        from spikeosc.runtime.adaptive import make_adaptive_term

        host = [make_adaptive_term(rm, robot_profile(rm), adapt, compiled=src.compiled,
                                   control_period=plant_cfg.control_period)]
    result = run_draw(ctrl, controller_name, seed, out, cfg, plant_cfg, reference=reference,  # 4
                      on_progress=on_progress, extra_params=extra, host=host)
    m = result.metrics
    if host:
        from dataclasses import replace

        m["adaptive"] = host[0].stats()
        replace(src.compiled, adaptive=host[0].section()).save(own)
        result.params["adaptive_file"] = str(own)
    written = write_draw_outputs(result, out, f"{DRAW_ROBOT} draws a {m['shape']} under {m['perturbation']}: "
                                              f"{controller_name} controller, seed {seed}")
    return result, written


# ---------------------------------------------------------------------------------------- video
GL_BACKENDS = ("egl", "osmesa")
GL_HINT = ("no OpenGL backend for offscreen rendering works here (tried MUJOCO_GL={tried}); install "
           "the Debian packages libegl1 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa), e.g. "
           "`make video-deps`; everything else was written")


def render_video(out: Path, fps: int = 30, timeout: float = 900.0) -> tuple[Path | None, str]:
    """Render DIR/drawing.mp4 from DIR/scene.xml and DIR/log.npz in a child process.

    MuJoCo picks its GL backend once per process from MUJOCO_GL, and a backend whose libraries
    are missing can fail at import or crash, so each backend is tried in its own process: the
    user's MUJOCO_GL if set, else EGL, then OSMesa. Returns (path or None, message).
    """
    out = Path(out)
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return None, "video encoding needs imageio and imageio-ffmpeg: pip install 'spikeosc[video]'"
    stale = out / "drawing.mp4"
    if stale.is_file():  # from an earlier run in this directory: it would not show this one
        stale.unlink()
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    backends = (user,) if user else GL_BACKENDS
    errors = []
    for gl in backends:
        env = dict(os.environ, MUJOCO_GL=gl)
        if gl == "osmesa":
            env.setdefault("PYOPENGL_PLATFORM", "osmesa")
        elif gl == "egl":
            env.setdefault("PYOPENGL_PLATFORM", "egl")
        try:
            proc = subprocess.run([sys.executable, "-m", "spikeosc.experiments.draw_video", str(out), str(fps)],
                                  env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            errors.append(f"{gl}: timed out")
            continue
        if proc.returncode == 0 and (out / "drawing.mp4").is_file():
            return out / "drawing.mp4", f"rendered drawing.mp4 with MUJOCO_GL={gl}"
        tail = (proc.stderr or proc.stdout).strip().splitlines()
        errors.append(f"{gl}: {tail[-1] if tail else f'exit {proc.returncode}'}")
    return None, GL_HINT.format(tried="/".join(backends)) + f" ({'; '.join(errors)})"
