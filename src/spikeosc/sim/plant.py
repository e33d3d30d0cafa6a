"""The plant: MuJoCo physics plus what a real Neurobot does that an ideal rigid-body model does not.

Signal chain per control period (zero-order hold of the command between control steps):

    tau_cmd --limit--> --motor response--> MuJoCo (viscous damping, direction-dependent Coulomb
    friction, rotor inertia from the MJCF) --> true q --encoder quantization--> q_meas
    --filtered finite difference--> qdot_est

Every non-ideality is a field of `PlantConfig`, each switchable; `PlantConfig.ideal()` (or
`Plant(robot, ideal=True)`) turns them all off for unit tests. The defaults describe an
EC60-flat-driven desktop arm; the reasoning behind each number is next to it. Torques and
coordinates are in the controller's q (transmission) coordinates; friction and damping act on the
motor side, i.e. on q, which is why motor 2's friction sits on the q2 tendon.

Coulomb friction that differs by direction (the paper blames anisotropic friction for its hold
offsets) is split in two parts: the symmetric mean (F+ + F-)/2 is MuJoCo's frictionloss on the
joint or tendon, solved as a constraint so that true stiction holds the arm still; the remainder
is the constant -(F+ - F-)/2 whenever the coordinate moves, applied as a generalized force with a
smooth onset over `friction_v_scale` (even in velocity, so it cannot chatter).
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, replace

import mujoco
import numpy as np

from spikeosc.robots.model import RobotModel
from spikeosc.sim import physics


def motor_response(tau: np.ndarray, tau_lin: float) -> np.ndarray:
    """Delivered torque for commanded torques (any shape): `spikeosc.sim.physics.motor_response`
    elementwise (linear beyond tau_lin, attenuated below by h(u) = 2u^2 - u^3)."""
    return physics.motor_response_array(np.asarray(tau, dtype=float), float(tau_lin))


def _apply_model_error(m: mujoco.MjModel, site_id: int, mass_scale: float, payload_kg: float) -> None:
    """Scale every body's mass and inertia by mass_scale, then add a point mass payload_kg at
    the site, in place.

    The point mass joins the site's body: the body's centre of mass moves to the weighted mean,
    its inertia tensor about the new centre is the parallel-axis sum of the two, and the tensor
    is diagonalized again into MuJoCo's principal inertia and frame (body_inertia, body_iquat).
    mj_setConst then recomputes the quantities MuJoCo derives from masses at compile time.
    """
    m.body_mass[1:] *= mass_scale
    m.body_inertia[1:] *= mass_scale
    if payload_kg > 0:
        b = int(m.site_bodyid[site_id])
        m0, c0, p = float(m.body_mass[b]), m.body_ipos[b].copy(), m.site_pos[site_id].copy()
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[b])
        R = R.reshape(3, 3)
        I0 = R @ np.diag(m.body_inertia[b]) @ R.T  # about c0, in the body frame
        mt = m0 + payload_kg
        c = (m0 * c0 + payload_kg * p) / mt

        def shift(mass, r):  # parallel axis: a point mass at r from the new centre
            return mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))

        I = I0 + shift(m0, c0 - c) + shift(payload_kg, p - c)
        w, V = np.linalg.eigh(0.5 * (I + I.T))
        if np.linalg.det(V) < 0:
            V[:, 0] = -V[:, 0]
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, V.reshape(-1))
        m.body_mass[b] = mt
        m.body_ipos[b] = c
        m.body_inertia[b] = np.maximum(w, 1e-12)
        m.body_iquat[b] = q
    mujoco.mj_setConst(m, mujoco.MjData(m))


@dataclass(frozen=True)
class PlantConfig:
    """Physical parameters of the plant. Units: s, N m, rad, N m s/rad."""

    # MuJoCo step. 0.5 ms resolves the arm's fastest closed-loop mode (tens of rad/s) with margin
    # and costs a few microseconds per step.
    physics_dt: float = 0.0005
    # Period at which torque commands arrive (zero-order hold). The paper's EtherCAT loop ran at
    # > 500 Hz; 1 kHz is a typical Somanet torque-loop rate.
    control_period: float = 0.001

    # Viscous damping per coordinate: back-EMF of an EC60 flat through its driver's current loop
    # is small; bearing and cable losses dominate. 0.01 N m s/rad bleeds 1 % of a 1 rad/s motion
    # per 0.07 s against the arm's ~0.07 kg m^2.
    damping_on: bool = True
    damping: tuple[float, ...] = (0.010, 0.010, 0.010)

    # Coulomb friction by direction of motion (N m): F+ when the coordinate increases, F- when it
    # decreases. EC60-flat cogging plus bearings is about 20-30 mN m; the transmission (the
    # forearm's parallelogram bars, the base turntable) adds a few tens of mN m and is anisotropic
    # because preload and cable routing differ by direction.
    friction_on: bool = True
    friction_pos: tuple[float, ...] = (0.045, 0.060, 0.050)
    friction_neg: tuple[float, ...] = (0.035, 0.040, 0.070)
    friction_v_scale: float = 0.01  # rad/s over which the asymmetric part switches on

    # Motor response: linear beyond 0.2 N m (the paper), attenuated below (see motor_response).
    motor_nonlinearity_on: bool = True
    motor_linear_torque: float = 0.2

    # Torque limits (N m): EC60 flat peak torque is a few N m; 4 N m leaves headroom over the
    # largest controller command (gravity 1.6 N m + J^T f with |f| <= 5.5 N, about 3 N m).
    torque_limit_on: bool = True
    torque_limit: tuple[float, ...] = (4.0, 4.0, 4.0)

    # Sensing: 4096 counts per revolution quadrature encoders (the paper), read at the control
    # rate; velocity from a first-order low-pass of the finite difference of encoder readings.
    # One count per 1 ms step is 1.5 rad/s of raw finite difference, so the filter matters; 5 ms
    # (32 Hz cut-off) keeps that noise below ~0.3 rad/s while lagging the arm's ~2 Hz motions
    # by only a few degrees of phase.
    quantize_on: bool = True
    encoder_cpr: int = 4096
    velocity_filter_tau: float = 0.005

    # Fault injection for robustness tests, off by default: the probability that a coordinate's
    # reading arrives as NaN in a control step (a dropped or corrupt EtherCAT frame).
    sensor_fault_rate: float = 0.0
    fault_seed: int = 0

    # Model error, in the plant only (the controller keeps the nominal model), off by default:
    # a point mass (kg) at the end-effector site, held rigidly by the site's body (a payload),
    # and a factor on every link's mass and rotational inertia (1.2: links 20 % heavier than
    # modelled; rotor inertia, joint armature, is the motor's and is not scaled).
    payload_kg: float = 0.0
    mass_scale: float = 1.0

    @classmethod
    def ideal(cls, **overrides) -> "PlantConfig":
        base = cls(
            damping_on=False,
            friction_on=False,
            motor_nonlinearity_on=False,
            torque_limit_on=False,
            quantize_on=False,
            velocity_filter_tau=0.0,
        )
        return replace(base, **overrides)

    def to_dict(self) -> dict:
        return asdict(self)

    def validate(self, n: int) -> None:
        if self.physics_dt <= 0 or self.control_period <= 0:
            raise ValueError("physics_dt and control_period must be positive")
        ratio = self.control_period / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"control_period {self.control_period} must be a whole multiple of physics_dt {self.physics_dt}"
            )
        for name in ("damping", "friction_pos", "friction_neg", "torque_limit"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"PlantConfig.{name} needs {n} values, one per coordinate")
        if self.encoder_cpr < 1:
            raise ValueError("encoder_cpr must be a positive count")
        if not 0.0 <= self.sensor_fault_rate <= 1.0:
            raise ValueError(f"sensor_fault_rate {self.sensor_fault_rate} is not a probability")
        if not (np.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise ValueError(f"payload_kg {self.payload_kg} must be a finite mass >= 0")
        if not (np.isfinite(self.mass_scale) and self.mass_scale > 0):
            raise ValueError(f"mass_scale {self.mass_scale} must be a positive factor")


@dataclass
class Measurement:
    q: np.ndarray  # (B, n) encoder reading
    qdot: np.ndarray  # (B, n) velocity estimate


class Plant:
    """B copies of a robot in MuJoCo with actuator and sensor non-idealities (batch axis first)."""

    def __init__(self, robot: RobotModel, config: PlantConfig | None = None, *, ideal: bool = False,
                 batch: int = 1):
        if config is None:
            config = PlantConfig.ideal() if ideal else PlantConfig()
        n = robot.n
        config.validate(n)
        self.robot = robot
        self.config = config
        self.batch = batch
        self.model = self._configured_model(robot, config)
        self._AT = np.ascontiguousarray(robot.A.T)
        self.data = [mujoco.MjData(self.model) for _ in range(batch)]
        self.substeps = int(round(config.control_period / config.physics_dt))
        # Sensing and friction constants and the sensing state, public for the engine's compiled
        # backend, which steps the same MjData and continues the same state.
        self.encoder_resolution = 2.0 * np.pi / config.encoder_cpr  # rad per count
        self.friction_delta = 0.5 * (np.asarray(config.friction_pos) - np.asarray(config.friction_neg))
        tau_f = config.velocity_filter_tau
        self.velocity_alpha = 1.0 if tau_f <= 0 else config.control_period / (tau_f + config.control_period)
        self.q_meas_prev = np.zeros((batch, n))  # last encoder reading
        self.qdot_est = np.zeros((batch, n))  # velocity estimate
        self.time = 0.0
        self.fault_rng = np.random.default_rng(config.fault_seed)  # sensor-fault draws
        self._kin = None  # scratch MjData of site_x, made when first asked for

    @staticmethod
    def _configured_model(robot: RobotModel, cfg: PlantConfig) -> mujoco.MjModel:
        """A copy of the robot's model with damping and symmetric friction placed on q.

        Each coordinate q_i is a joint or a fixed tendon (the actuator's transmission), so its
        damping and frictionloss go on that joint's dof or on that tendon.

        The copy is of the compiled `robot.model`, not a reload of `robot.path`: a model that
        `RobotModel.from_file` edited (a site added, servos made motors) exists only compiled,
        and for an unedited file the two are the same model. Actuators that are not the arm's
        (a gripper's) keep their control at 0, so their joints move passively.
        """
        m = copy.deepcopy(robot.model)
        m.opt.timestep = cfg.physics_dt
        mean_friction = 0.5 * (np.asarray(cfg.friction_pos) + np.asarray(cfg.friction_neg))
        for i in range(robot.n):
            damping = cfg.damping[i] if cfg.damping_on else 0.0
            friction = mean_friction[i] if cfg.friction_on else 0.0
            a = int(robot.actuator_ids[i]) if m.nu else -1
            if m.nu == 0 or int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
                j = robot.joint_ids[i] if m.nu == 0 else m.actuator_trnid[a, 0]
                dof = m.jnt_dofadr[j]
                m.dof_damping[dof] = damping
                m.dof_frictionloss[dof] = friction
            else:
                t = m.actuator_trnid[a, 0]
                m.tendon_damping[t] = damping
                m.tendon_frictionloss[t] = friction
        if cfg.mass_scale != 1.0 or cfg.payload_kg > 0:
            _apply_model_error(m, robot.site_id, cfg.mass_scale, cfg.payload_kg)
        return m

    # ------------------------------------------------------------------------------------ state
    def reset(self, q: np.ndarray, qdot: np.ndarray | None = None) -> Measurement:
        q = np.broadcast_to(np.asarray(q, dtype=float), (self.batch, self.robot.n))
        qdot = np.zeros_like(q) if qdot is None else np.broadcast_to(qdot, q.shape)
        for b, d in enumerate(self.data):
            mujoco.mj_resetData(self.model, d)
            d.qpos[self.robot.qpos_adr] = self.robot.Ainv @ q[b]
            d.qvel[self.robot.dof_adr] = self.robot.Ainv @ qdot[b]
            mujoco.mj_forward(self.model, d)
        self.time = 0.0
        self.fault_rng = np.random.default_rng(self.config.fault_seed)
        q_meas = self._quantize(q)
        self.q_meas_prev = q_meas
        self.qdot_est = np.zeros_like(q) if self.config.quantize_on else np.array(qdot, dtype=float)
        return Measurement(q_meas.copy(), self.qdot_est.copy())

    @property
    def q(self) -> np.ndarray:
        """True coordinates (B, n), for logging and metrics; controllers see `Measurement`."""
        out = np.empty((self.batch, self.robot.n))
        for b, d in enumerate(self.data):
            out[b] = physics.coordinates(self.robot.A, d.qpos, self.robot.qpos_adr)
        return out

    @property
    def qdot(self) -> np.ndarray:
        out = np.empty((self.batch, self.robot.n))
        for b, d in enumerate(self.data):
            out[b] = physics.coordinates(self.robot.A, d.qvel, self.robot.dof_adr)
        return out

    def site_x(self) -> np.ndarray:
        """The end effector's true position (B, 3) at each robot's present state: MuJoCo's
        kinematics at the plant's own qpos (and mocap poses), on a scratch MjData so that the
        plant's data is left as it is. Bit for bit what the next mj_step's forward pass puts in
        the plant's site_xpos, which the engine's compiled backend reads instead; it equals
        `robot.fk(self.q)` to rounding (fk maps q back to qpos through Ainv: exactly where the
        coordinate map is a permutation, within ~1e-16 m for Neurobot's coupling)."""
        if self._kin is None:
            self._kin = mujoco.MjData(self.model)
        k, out = self._kin, np.empty((self.batch, 3))
        for b, d in enumerate(self.data):
            k.qpos[:] = d.qpos
            k.mocap_pos[:] = d.mocap_pos
            k.mocap_quat[:] = d.mocap_quat
            mujoco.mj_kinematics(self.model, k)
            out[b] = k.site_xpos[self.robot.site_id]
        return out

    def _quantize(self, q: np.ndarray) -> np.ndarray:
        if not self.config.quantize_on:
            return np.array(q, dtype=float)
        return np.round(q / self.encoder_resolution) * self.encoder_resolution

    # ------------------------------------------------------------------------------------ stepping
    def delivered_torque(self, tau_cmd: np.ndarray) -> np.ndarray:
        """What the motors apply for a command: torque limit, then the motor's response."""
        cfg = self.config
        tau = np.array(tau_cmd, dtype=float).reshape(-1, self.robot.n)
        out = np.empty_like(tau)
        lim = np.asarray(cfg.torque_limit, dtype=float)
        for b in range(tau.shape[0]):
            physics.delivered_torque(tau[b], cfg.torque_limit_on, lim, cfg.motor_nonlinearity_on,
                                     float(cfg.motor_linear_torque), out[b])
        return out.reshape(np.shape(tau_cmd))

    def step(self, tau_cmd: np.ndarray) -> Measurement:
        """Apply torque commands (B, n) for one control period and return the new measurement."""
        tau_cmd = np.asarray(tau_cmd, dtype=float).reshape(self.batch, self.robot.n)
        if not np.all(np.isfinite(tau_cmd)):
            raise ValueError(f"non-finite torque command {tau_cmd.tolist()} sent to the plant")
        tau = self.delivered_torque(tau_cmd)
        A, cfg, m = self.robot.A, self.config, self.model
        dof = self.robot.dof_adr
        qfrc_act = None if m.nu else [physics.joint_force(self._AT, tau[b]) for b in range(self.batch)]
        act = self.robot.actuator_ids
        gear = m.actuator_gear[act, 0] if m.nu else None
        for b, d in enumerate(self.data):
            if m.nu:
                d.ctrl[act] = tau[b] / gear
            else:
                d.qfrc_applied[dof] = qfrc_act[b]
            if cfg.friction_on and np.any(self.friction_delta):
                # The asymmetric friction part is smooth in velocity, so holding it over one
                # control period (like the command) is accurate and keeps the substeps in C.
                extra = physics.asymmetric_friction(A, self._AT, d.qvel[dof], self.friction_delta,
                                                    float(cfg.friction_v_scale))
                d.qfrc_applied[dof] = extra if m.nu else qfrc_act[b] + extra
            mujoco.mj_step(m, d, self.substeps)
        self.time += cfg.control_period
        return self._measure()

    def _measure(self) -> Measurement:
        cfg = self.config
        filter_on = cfg.velocity_filter_tau > 0
        q_meas = np.empty((self.batch, self.robot.n))
        qdot_true = self.qdot if not (cfg.quantize_on or filter_on) else q_meas  # unread otherwise
        q_true = self.q
        for b in range(self.batch):
            physics.sense(q_true[b], qdot_true[b], cfg.quantize_on, self.encoder_resolution, filter_on,
                          self.velocity_alpha, cfg.control_period, self.q_meas_prev[b],
                          self.qdot_est[b], q_meas[b])
        meas = Measurement(q_meas, self.qdot_est.copy())
        if cfg.sensor_fault_rate > 0:
            bad = self.fault_rng.uniform(size=q_meas.shape) < cfg.sensor_fault_rate
            meas.q[bad] = np.nan
            meas.qdot[bad] = np.nan
        return meas
