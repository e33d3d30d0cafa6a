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

from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numpy as np

from spikeosc.atomic import atomic_write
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
    total = 0.0
    wrench = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        if {int(c.geom1), int(c.geom2)} == {ids.pen_geom, ids.surface_geom} and c.efc_address >= 0:
            mujoco.mj_contactForce(m, d, i, wrench)
            total += wrench[0]
    return float(total)


class PenFriction:
    """Coulomb friction between pen tip and surface, applied as a pair of equal and opposite forces.

    Each control period: the slip velocity w of the pen's contact point over the surface
    (in-plane part), and the friction force F = -mu f_n w / sqrt(|w|^2 + v_s^2) on the pen, -F on
    the surface, at the contact point, with f_n the last step's normal force. Below the slip
    speed v_s the force fades in linearly (viscous), so there is no chatter at reversals; there
    is also no true stiction, which a sliding pen does not need.
    """

    def __init__(self, m: mujoco.MjModel, ids: SceneIds, mu: float, slip_speed: float, pen_radius: float):
        self.m, self.ids, self.mu, self.vs, self.r = m, ids, mu, slip_speed, pen_radius
        self.pen_body = int(m.geom_bodyid[ids.pen_geom])
        self._v = np.zeros(6)

    def apply(self, d: mujoco.MjData, fn: float) -> np.ndarray:
        """Set the friction forces in d.xfrc_applied; returns the force on the pen (world, N)."""
        pen, surf = self.pen_body, self.ids.surface_body
        d.xfrc_applied[pen] = 0.0
        d.xfrc_applied[surf] = 0.0
        if fn <= 0.0 or self.mu <= 0.0:
            return np.zeros(3)
        n = d.xmat[surf].reshape(3, 3)[:, 2]
        p = d.geom_xpos[self.ids.pen_geom] - self.r * n  # contact point
        w = self._point_velocity(d, pen, p) - self._point_velocity(d, surf, p)
        w = w - (w @ n) * n
        F = -self.mu * fn * w / np.sqrt(w @ w + self.vs**2)
        for body, sign in ((pen, 1.0), (surf, -1.0)):
            d.xfrc_applied[body, :3] = sign * F
            d.xfrc_applied[body, 3:] = np.cross(p - d.xipos[body], sign * F)
        return F

    def _point_velocity(self, d: mujoco.MjData, body: int, p: np.ndarray) -> np.ndarray:
        # mj_objectVelocity gives (angular, linear) at the body's frame origin, world axes.
        mujoco.mj_objectVelocity(self.m, d, mujoco.mjtObj.mjOBJ_BODY, body, self._v, 0)
        return self._v[3:] + np.cross(self._v[:3], p - d.xpos[body])
