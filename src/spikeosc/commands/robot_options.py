"""The robot and its profile from the command line: shared by reach and build.

`--robot NAME` (built-in) or `--model FILE` with `--site NAME` or `--body NAME --offset X,Y,Z`
(a model without sites, e.g. a URDF); the profile (spikeosc.robots.profile) comes from the model
and its profile file, and the options here override it.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from spikeosc.cli import UserError
from spikeosc.robots.model import RobotModel


def floats(text: str | None, option: str, n: int | None = None) -> tuple[float, ...] | None:
    """'a,b,c' -> floats, all finite; None stays None. A wrong count or value is a UserError."""
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        raise UserError(f"{option} {text!r} is not a comma-separated list of numbers") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise UserError(f"{option} {text!r} must hold finite numbers")
    if n is not None and len(vals) != n:
        raise UserError(f"{option} needs {n} values, got {len(vals)}")
    return vals


def load_robot(robot: str | None, model: Path | None, site: str | None, body: str | None,
               offset: str | None) -> RobotModel:
    if robot and model:
        raise UserError("give either --robot or --model, not both")
    if (body is None) != (offset is None) and offset is not None:
        raise UserError("--offset needs --body")
    if body is not None and site is not None:
        raise UserError("give either --site or --body/--offset, not both")
    off = floats(offset, "--offset", 3) if offset is not None else None
    if model is not None:
        # A torque controller drives the arm: position servos in the file (MuJoCo Menagerie's
        # arms ship them) become motors, recorded in robot.edits and in every run's params.
        if body is not None:
            return RobotModel.from_file(model, body=body, offset=off or (0.0, 0.0, 0.0),
                                        torque_actuators=True)
        return RobotModel.from_file(model, site=site, torque_actuators=True)
    rm = RobotModel.builtin(robot or "neurobot")
    if body is not None:
        return RobotModel.from_file(rm.path, name=rm.name, body=body, offset=off or (0.0, 0.0, 0.0))
    if site is not None and site != rm.site:
        return RobotModel.from_file(rm.path, site=site, name=rm.name)
    return rm


def profile_for(rm: RobotModel, *, home: str | None = None, domain_deg: float | None = None,
                kp: float | None = None, kv: float | None = None, force_limit: float | None = None,
                max_dim: int | None = None, control_period: float | None = None):
    """The robot's profile with the command line's overrides, validated before any work."""
    from spikeosc.control.osc import Gains
    from spikeosc.robots.profile import robot_profile

    if domain_deg is not None and not (0 < domain_deg <= 180):
        raise UserError(f"--domain-deg must be in (0, 180] degrees, got {domain_deg}")
    for name, v in (("--kp", kp), ("--kv", kv), ("--force-limit", force_limit)):
        if v is not None and not (v > 0 and math.isfinite(v)):
            raise UserError(f"{name} must be a positive number, got {v}")
    if max_dim is not None and not 1 <= max_dim <= 4:
        raise UserError(f"--max-dim must be 1 to 4 (a pool's mesh is 10^d points), got {max_dim}")
    q_home = floats(home, "--home", rm.n)
    prof = robot_profile(rm, domain_deg=domain_deg, home=None if q_home is None else np.array(q_home),
                         max_dim=max_dim)
    if kp is not None or kv is not None or force_limit is not None:
        g = prof.gains
        kp_v = g.kp if kp is None else (float(kp),) * 3
        # A new kp alone keeps the profile's damping ratio: kv scales with sqrt(kp).
        kv_v = (g.kv if kp is None else tuple(v * math.sqrt(kp / k0) for v, k0 in zip(g.kv, g.kp))) \
            if kv is None else (float(kv),) * 3
        prof = replace(prof, gains=Gains(kp=kp_v, kv=kv_v,
                                         force_limit=g.force_limit if force_limit is None else float(force_limit)))
    if control_period is not None:
        plant = replace(prof.plant, control_period=float(control_period))
        try:
            plant.validate(rm.n)
        except ValueError as exc:
            raise UserError(f"--control-period: {exc}") from None
        if not 0.0005 <= control_period <= 0.02:
            raise UserError(f"--control-period must be 0.5 to 20 ms, got {control_period * 1e3:.3g} ms")
        prof = replace(prof, plant=plant)
    return prof


def with_model_error(pcfg, payload: float | None, model_error_pct: float | None):
    """The plant with `--payload KG` (a point mass at the end effector) and `--model-error PCT`
    (every link's mass and inertia scaled by 1 + PCT/100), in the plant only: the controller
    keeps the nominal model. None leaves the plant's value."""
    if payload is not None and not (math.isfinite(payload) and payload >= 0):
        raise UserError(f"--payload {payload} must be a mass >= 0 in kg")
    if model_error_pct is not None and not (math.isfinite(model_error_pct) and model_error_pct > -100):
        raise UserError(f"--model-error {model_error_pct} must be a percentage > -100 "
                        "(the links' masses are scaled by 1 + PCT/100)")
    changes = {}
    if payload is not None:
        changes["payload_kg"] = float(payload)
    if model_error_pct is not None:
        changes["mass_scale"] = 1.0 + float(model_error_pct) / 100.0
    return replace(pcfg, **changes) if changes else pcfg


def adaptive_config(rate: float | None, neurons: int | None, freeze: bool, seed: int,
                    velocity: bool = False):
    """`--adapt` with `--adapt-rate`, `--adapt-neurons`, `--adapt-freeze`, `--adapt-velocity`
    as an AdaptiveConfig, checked before any work."""
    from spikeosc.runtime.adaptive import AdaptiveConfig

    changes = {"seed": int(seed), "frozen": bool(freeze), "velocity": bool(velocity)}
    if rate is not None:
        changes["learning_rate"] = float(rate)
    if neurons is not None:
        changes["neurons"] = int(neurons)
    cfg = replace(AdaptiveConfig(), **changes)
    try:
        cfg.validate()
    except ValueError as exc:
        raise UserError(f"--adapt: {exc}") from None
    if cfg.neurons > 20000:
        raise UserError(f"--adapt-neurons {cfg.neurons} must be at most 20000 (the pool's decoders "
                        "learn on the host each control step, O(neurons) per step)")
    return cfg
