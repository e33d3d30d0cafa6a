"""The drawing scene: Neurobot with a pen, over a drawing surface that a shaker moves around.

Built from the robot's own MJCF with `mujoco.MjSpec`, so the robot in the scene is always the
robot the controller was derived for (nothing is duplicated). What the scene adds:

- a pen-tip sphere on the forearm, centred on the end-effector site: the only robot geom that
  collides. The forearm's <inertial> is explicit, so the geom adds no mass and the robot's
  gravity and inertia stay those of the Appendix;
- a drawing surface: a box on a free joint (part of the world, not of q), its top face the
  drawing plane;
- a mocap body, the "shaker", and an equality weld from the surface to it. Moving the mocap
  body drags the surface through a stiff, damped spring (the weld's solref), so the surface has
  mass and the pen meets realistic contact forces; moving the surface itself as a mocap body
  would teleport it into the pen and give unphysical force spikes.

Contact: MuJoCo's solver handles the normal direction only (condim 1); the pen's sliding friction
is Coulomb friction applied beside it (`PenFriction`), mu = 0.3 (a ballpoint or felt tip on paper
is 0.2-0.4), smoothed over slip speeds below 2 mm/s. Why not MuJoCo's own frictional contact: its
convex model makes a contact that slides move apart along the normal ("the only way to initiate
slip is to generate some motion in the normal direction", MuJoCo's Computation chapter), and a
pen that slides all the time then hops on the surface at a few hundred Hz: with condim 3 the pen
is in contact only 17 % of the time even with no perturbation, against 100 % without friction.
The contact time constant of 4 ms is eight physics steps of the plant's 0.5 ms, stiff enough
that the pen sinks well under a millimetre into the surface at a few newtons.

The surface frame has its origin at the centre of the top face and its axes along the box's
(x, y in the drawing plane, z the outward normal); at rest it is the world frame shifted to
`surface_pos` + (0, 0, half-thickness).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numba
import numpy as np

from spikeosc.atomic import atomic_write
from spikeosc.engine import mujoco_c as C
from spikeosc.robots.model import RobotModel, builtin_path

PEN_GEOM = "pen_tip"
SURFACE_BODY = "surface"
SURFACE_GEOM = "surface_top"
SHAKER_BODY = "shaker"


@dataclass(frozen=True)
class SceneConfig:
    """Geometry and contact of the drawing scene (m, kg, s)."""

    # Centre of the surface box. The ee site is at (0.35, 0, -0.225) at q = 0; the drawing
    # plane sits 2 cm below it, so the centre of the drawing area is near q = 0 and a 4 cm shape
    # shaken by 5 cm stays inside the neural domain |q_i| <= 30 deg.
    surface_center: tuple[float, float, float] = (0.345, 0.0, -0.255)
    surface_half_size: tuple[float, float, float] = (0.16, 0.16, 0.01)
    surface_mass: float = 1.0
    pen_radius: float = 0.006
    friction: float = 0.3
    slip_speed: float = 0.002  # m/s: below it the friction force fades in linearly
    contact_solref: tuple[float, float] = (0.004, 1.0)
    contact_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    # The weld: 10 ms time constant, critically damped: the surface follows the shaker within
    # a millimetre at a few Hz and forces stay smooth.
    weld_solref: tuple[float, float] = (0.01, 1.0)
    cone: str = "elliptic"
    impratio: float = 1.0
    noslip_iterations: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def surface_top(self) -> np.ndarray:
        """Origin of the surface frame at rest (world), the centre of the top face."""
        c = np.asarray(self.surface_center, dtype=float)
        return c + np.array([0.0, 0.0, self.surface_half_size[2]])


def build_scene_spec(cfg: SceneConfig = SceneConfig(), robot_xml: str | Path | None = None) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(robot_xml or builtin_path("neurobot")))
    spec.modelname = "neurobot_draw"
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if cfg.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.option.impratio = cfg.impratio
    spec.option.noslip_iterations = cfg.noslip_iterations
    site = next((s for s in spec.sites if s.name == "ee"), None)
    if site is None:
        raise ValueError("the robot model has no 'ee' site to put the pen on")
    holder = site.parent
    holder.add_geom(
        name=PEN_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[cfg.pen_radius, 0, 0], pos=list(site.pos),
        contype=1, conaffinity=1, condim=1, friction=[cfg.friction, 0.0, 0.0],
        solref=list(cfg.contact_solref), solimp=list(cfg.contact_solimp), rgba=[0.1, 0.1, 0.6, 1],
    )
    # The pen's barrel, drawn only (no contact, no mass): a short cylinder above the tip.
    holder.add_geom(
        name="pen_barrel", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.004, 0.02, 0],
        pos=[site.pos[0], site.pos[1], site.pos[2] + 0.02], contype=0, conaffinity=0, rgba=[0.15, 0.15, 0.7, 1],
    )
    center = list(cfg.surface_center)
    surf = spec.worldbody.add_body(name=SURFACE_BODY, pos=center)
    surf.add_freejoint(name="surface_free")
    hx, hy, hz = cfg.surface_half_size
    surf.mass = cfg.surface_mass
    surf.ipos = [0, 0, 0]
    m = cfg.surface_mass
    surf.inertia = [m * (hy**2 + hz**2) / 3, m * (hx**2 + hz**2) / 3, m * (hx**2 + hy**2) / 3]
    surf.explicitinertial = True
    surf.add_geom(
        name=SURFACE_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz], contype=1, conaffinity=1,
        condim=1, friction=[cfg.friction, 0.0, 0.0], solref=list(cfg.contact_solref),
        solimp=list(cfg.contact_solimp), rgba=[0.96, 0.95, 0.9, 1], mass=0,
    )
    shaker = spec.worldbody.add_body(name=SHAKER_BODY, pos=center, mocap=True)
    shaker.add_geom(name="shaker_mark", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.01, 0.002],
                    pos=[hx + 0.02, 0, 0], contype=0, conaffinity=0, rgba=[0.9, 0.5, 0.1, 0.6])
    # Weld data: anchor (3), relative position (3), relative quaternion (4), torque scale. The
    # surface and the shaker coincide at rest, so the relative pose is the identity; the torque
    # scale of 1 holds the surface's orientation as stiffly as its position.
    weld = np.zeros(mujoco.mjNEQDATA)
    weld[6] = 1.0
    weld[10] = 1.0
    spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name="shake", name1=SURFACE_BODY, name2=SHAKER_BODY,
                      objtype=mujoco.mjtObj.mjOBJ_BODY, solref=list(cfg.weld_solref), data=weld)
    return spec


def write_scene(path: str | Path, cfg: SceneConfig = SceneConfig(), robot_xml: str | Path | None = None) -> Path:
    """Write the scene MJCF (atomically) and return its path; the Plant loads it from there."""
    spec = build_scene_spec(cfg, robot_xml)
    spec.compile()
    xml = spec.to_xml()
    path = Path(path)
    return atomic_write(path, lambda tmp: Path(tmp).write_text(xml), ".xml")


def scene_robot(path: str | Path) -> RobotModel:
    return RobotModel.from_file(path, site="ee", name="neurobot_draw")


@dataclass
class SceneIds:
    """Indices into a compiled scene model used every step."""

    pen_geom: int
    surface_geom: int
    surface_body: int
    mocap: int  # row of data.mocap_pos

    @classmethod
    def of(cls, m: mujoco.MjModel) -> "SceneIds":
        def ident(kind, name):
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise ValueError(f"the drawing scene has no {name!r}")
            return i

        shaker = ident(mujoco.mjtObj.mjOBJ_BODY, SHAKER_BODY)
        return cls(
            pen_geom=ident(mujoco.mjtObj.mjOBJ_GEOM, PEN_GEOM),
            surface_geom=ident(mujoco.mjtObj.mjOBJ_GEOM, SURFACE_GEOM),
            surface_body=ident(mujoco.mjtObj.mjOBJ_BODY, SURFACE_BODY),
            mocap=int(m.body_mocapid[shaker]),
        )


def pen_normal_force(m: mujoco.MjModel, d: mujoco.MjData, ids: SceneIds) -> float:
    """Normal force (N) between the pen tip and the surface in the last step; 0 without contact."""
    return float(C.pair_normal_force(C.FN, m._address, d._address, C.contact_layout(), ids.pen_geom,
                                     ids.surface_geom, np.zeros(6)))


OBJ_BODY = int(mujoco.mjtObj.mjOBJ_BODY)


@numba.njit(cache=True, nogil=True)
def _point_velocity(fn, m, d, xpos, body, p, v, out):
    # mj_objectVelocity gives (angular, linear) at the body's frame origin, world axes; out =
    # linear + angular x (p - xpos[body])
    C.call_objvel(fn[C.OBJVEL], m, d, OBJ_BODY, body, v.ctypes.data, 0)
    r0, r1, r2 = p[0] - xpos[3 * body], p[1] - xpos[3 * body + 1], p[2] - xpos[3 * body + 2]
    out[0] = v[3] + (v[1] * r2 - v[2] * r1)
    out[1] = v[4] + (v[2] * r0 - v[0] * r2)
    out[2] = v[5] + (v[0] * r1 - v[1] * r0)


@numba.njit(cache=True, nogil=True)
def pen_friction(fn, m, d, xpos, xmat, xipos, geom_xpos, xfrc, pen, surf, pen_geom, mu, vs2, r, f_n,
                 sc, F):
    """`PenFriction.apply` on one robot's MjData d (the arrays: its flat views); sc (4, 6) scratch,
    F (3,) the force on the pen (world, N).

    1. Clear both bodies' xfrc_applied; without contact (f_n <= 0) or friction, F = 0.
    2. The contact point p = pen centre - r n (n the surface's normal, R[:, 2]); the slip
       velocity w of the pen's point p over the surface's, its in-plane part w - (w . n) n.
    3. F = -mu f_n w / sqrt(|w|^2 + v_s^2) on the pen at p, -F on the surface: each body's
       xfrc_applied (force, and the torque (p - xipos) x force about its centre of mass).
    """
    for j in range(6):
        xfrc[6 * pen + j] = 0.0
        xfrc[6 * surf + j] = 0.0
    if f_n <= 0.0 or mu <= 0.0:
        for i in range(3):
            F[i] = 0.0
        return
    n, p, w, vs = sc[0], sc[1], sc[2], sc[3]
    for i in range(3):
        n[i] = xmat[9 * surf + 3 * i + 2]
        p[i] = geom_xpos[3 * pen_geom + i] - r * n[i]
    _point_velocity(fn, m, d, xpos, pen, p, vs, w)
    _point_velocity(fn, m, d, xpos, surf, p, vs, F)
    for i in range(3):
        w[i] = w[i] - F[i]
    wn = w[0] * n[0] + w[1] * n[1] + w[2] * n[2]
    for i in range(3):
        w[i] = w[i] - wn * n[i]
    s = np.sqrt((w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) + vs2)
    for i in range(3):
        F[i] = -mu * f_n * w[i] / s
    for body, sign in ((pen, 1.0), (surf, -1.0)):
        f0, f1, f2 = sign * F[0], sign * F[1], sign * F[2]
        r0, r1, r2 = p[0] - xipos[3 * body], p[1] - xipos[3 * body + 1], p[2] - xipos[3 * body + 2]
        xfrc[6 * body], xfrc[6 * body + 1], xfrc[6 * body + 2] = f0, f1, f2
        xfrc[6 * body + 3] = r1 * f2 - r2 * f1
        xfrc[6 * body + 4] = r2 * f0 - r0 * f2
        xfrc[6 * body + 5] = r0 * f1 - r1 * f0


class PenFriction:
    """Coulomb friction between pen tip and surface, applied as a pair of equal and opposite forces.

    Each control period: the slip velocity w of the pen's contact point over the surface
    (in-plane part), and the friction force F = -mu f_n w / sqrt(|w|^2 + v_s^2) on the pen, -F on
    the surface, at the contact point, with f_n the last step's normal force. Below the slip
    speed v_s the force fades in linearly (viscous), so there is no chatter at reversals; there
    is also no true stiction, which a sliding pen does not need. The law is `pen_friction`,
    which the scene recorder runs on either engine backend.
    """

    def __init__(self, m: mujoco.MjModel, ids: SceneIds, mu: float, slip_speed: float, pen_radius: float):
        self.m, self.ids, self.mu, self.vs, self.r = m, ids, mu, slip_speed, pen_radius
        self.pen_body = int(m.geom_bodyid[ids.pen_geom])
        self._sc = np.zeros((4, 6))

    def apply(self, d: mujoco.MjData, fn: float) -> np.ndarray:
        """Set the friction forces in d.xfrc_applied; returns the force on the pen (world, N)."""
        F = np.zeros(3)
        pen_friction(C.FN, self.m._address, d._address, d.xpos.reshape(-1), d.xmat.reshape(-1),
                     d.xipos.reshape(-1), d.geom_xpos.reshape(-1), d.xfrc_applied.reshape(-1),
                     self.pen_body, self.ids.surface_body, self.ids.pen_geom, float(self.mu),
                     float(self.vs**2), float(self.r), float(fn), self._sc, F)
        return F


# ------------------------------------------------------------------ the scene recorder's law
# What the drawing's scene recorder (`experiments.draw.SceneRecorder`) runs after each control
# step, on either engine backend (the compiled one dispatches on this class, `engine.compiled`):
# fn, m: MuJoCo's function table and the model's address; lay: `mujoco_c.ContactLayout`;
# adr (B, ADR_COLUMNS) int64 addresses of each robot's MjData and arrays (`scene_addresses`);
# ids and sizes: pen body, surface body, pen geom, surface geom, ee site, mocap row, nq, nbody,
# ngeom; hz (m,
# the surface's half-thickness), mu, vs2 (slip speed squared), r (pen radius); shaker (T, 3) the
# shaker's position for the period after step k; then the logs (T, B, ...) and scratch.
SceneParams = namedtuple("SceneParams", "fn m lay adr pen surf pen_geom surf_geom site mocap nq nbody ngeom "
                                        "hz mu vs2 r shaker surface_origin surface_rot shaker_pos normal_force "
                                        "pen_local qpos mocap_pos friction_force sc wrench")
DATA, XPOS, XMAT, XIPOS, GEOM_XPOS, SITE_XPOS, XFRC, MOCAP_POS, QPOS = range(9)
ADR_COLUMNS = 9


def scene_addresses(ds) -> np.ndarray:
    """(len(ds), ADR_COLUMNS) int64: each MjData and its arrays the scene recorder reads or writes."""
    return np.array([[d._address, d.xpos.ctypes.data, d.xmat.ctypes.data, d.xipos.ctypes.data,
                      d.geom_xpos.ctypes.data, d.site_xpos.ctypes.data, d.xfrc_applied.ctypes.data,
                      d.mocap_pos.ctypes.data, d.qpos.ctypes.data] for d in ds],
                    dtype=np.int64).reshape(len(ds), ADR_COLUMNS)


@numba.njit(cache=True, nogil=True)
def scene_record(p, k):
    """After control step k, for each robot: the surface frame (origin o, rotation R), the pen's
    centre in it R^T (x_site - o), the pen-surface normal force, the pen friction for the next
    period (`pen_friction`, from that force), qpos, the shaker's position; then the shaker is
    moved to shaker[k] for the next period."""
    for b in range(p.adr.shape[0]):
        a = p.adr[b]
        nbody = p.nbody
        xpos, xmat = C.f64(a[XPOS], 3 * nbody), C.f64(a[XMAT], 9 * nbody)
        site = C.f64(a[SITE_XPOS] + 24 * p.site, 3)
        mocap = C.f64(a[MOCAP_POS] + 24 * p.mocap, 3)
        o, R = p.surface_origin[k, b], p.surface_rot[k, b]
        for i in range(3):
            for j in range(3):
                R[i, j] = xmat[9 * p.surf + 3 * i + j]
            o[i] = xpos[3 * p.surf + i] + R[i, 2] * p.hz
        e0, e1, e2 = site[0] - o[0], site[1] - o[1], site[2] - o[2]
        for i in range(3):
            p.pen_local[k, b, i] = R[0, i] * e0 + R[1, i] * e1 + R[2, i] * e2
        f_n = C.pair_normal_force(p.fn, p.m, a[DATA], p.lay, p.pen_geom, p.surf_geom, p.wrench)
        p.normal_force[k, b] = f_n
        pen_friction(p.fn, p.m, a[DATA], xpos, xmat, C.f64(a[XIPOS], 3 * nbody),
                     C.f64(a[GEOM_XPOS], 3 * p.ngeom), C.f64(a[XFRC], 6 * nbody), p.pen, p.surf,
                     p.pen_geom, p.mu, p.vs2, p.r, f_n, p.sc, p.friction_force[k, b])
        qpos = C.f64(a[QPOS], p.nq)
        for i in range(p.nq):
            p.qpos[k, b, i] = qpos[i]
        for i in range(3):
            p.shaker_pos[k, b, i] = mocap[i]
            p.mocap_pos[k, b, i] = mocap[i]
            mocap[i] = p.shaker[k, i]
