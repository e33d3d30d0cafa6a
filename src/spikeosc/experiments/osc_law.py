"""The operational-space laws and tasks of issue 17 in experiments: building a network for a
law (`--law jt|inertia`) and task (`--task position|pose`), running a reach with it, and the
straight-line deviation of the reach paths.

Steps of `run_law_reach`, in order:
  1. check the law and task against the arm (a pose task needs >= 6 joints);
  2. the controller: the analytical law (control.osc.AnalyticalController), or the spiking
     network compiled for that law and task (`compile_law`, or a file whose settings name the
     same law and task);
  3. the reach (experiments.reach.run_reach with the task), the analytical controller of the
     same law as the torque reference of a neural run;
  4. the metrics gain the per-reach maximum deviation from the straight line (`path_deviation`).
"""

from __future__ import annotations

import numpy as np

from spikeosc.control.osc import AnalyticalController, check_law, nominal_task_mass


def compile_law(robot, opts, seed: int, profile, law: str = "jt", task: str = "position",
                progress=None):
    """The robot's network for `law` and `task` over its profile's domain (as
    experiments.neural.compile_for does for the J^T position law, whose settings keys it keeps),
    with the law, task, inertia scale S and moment domain added to the file's settings."""
    from spikeosc.factor import factor_robot
    from spikeosc.nef import compile_controller
    from spikeosc.robots.fingerprint import fingerprint

    check_law(law, task, robot.n)
    scale = nominal_task_mass(robot, np.array(profile.home), task) if law == "inertia" else None
    moment = profile.orientation.moment_limit if task == "pose" else None
    fact = factor_robot(robot, max_dim=profile.max_dim, force_range=profile.gains.force_limit,
                        domain=(np.array(profile.domain_lo), np.array(profile.domain_hi)),
                        law=law, task=task, moment_range=moment, scale=scale)
    extra = {} if opts.noise_t_avg is None else {"noise_t_avg": opts.noise_t_avg}
    compiled = compile_controller(fact, neurons=opts.neurons, neuron=opts.neuron,
                                  encoders=opts.encoders, tuning=opts.tuning, seed=seed,
                                  progress=progress, **extra)
    compiled.model = fingerprint(robot)
    compiled.settings.update({"domain_lo": list(profile.domain_lo), "domain_hi": list(profile.domain_hi),
                              "force_range": profile.gains.force_limit, "gravity": True,
                              "pattern": "force-last", "layers": fact.n_layers, "law": law,
                              "task": task, "moment_range": moment,
                              "scale": None if scale is None else [float(v) for v in scale]})
    return compiled


def check_compiled_law(compiled, law: str, task: str) -> None:
    """ValueError unless the compiled file computes `law` for `task` (files without the keys are
    the J^T position law)."""
    got = (compiled.settings.get("law", "jt"), compiled.settings.get("task", "position"))
    if got != (law, task):
        raise ValueError(f"the controller file computes the {got[0]} law for the {got[1]} task, "
                         f"not the {law} law for the {task} task")


def path_deviation(log: dict, traj, b: int = 0) -> np.ndarray:
    """Per reach, the largest distance (m) of the end effector from the straight segment between
    the reach's start and goal, over the reach and its hold."""
    t, x = log["t"], log["x"][:, b]
    idx = traj.reach_index(t)
    out = []
    for r in range(len(traj.goals)):
        sel = idx == r
        if not sel.any():
            break
        a = traj.start if r == 0 else traj.goals[r - 1]
        d = traj.goals[r] - a
        s = np.clip((x[sel] - a) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
        out.append(float(np.max(np.linalg.norm(x[sel] - (a + s[:, None] * d), axis=1))))
    return np.array(out)


def run_law_reach(robot, controller, seed: int, reach_cfg, profile, law: str = "jt",
                  task: str = "position", opts=None, compiled=None, plant=None, on_progress=None):
    """One reach run (module docstring): controller "analytical" or "neural" (with `compiled`,
    or built now from `opts`). Returns the ReachResult; its metrics gain
    `path_deviation_max_m` (per reach)."""
    from spikeosc.experiments.reach import run_reach

    check_law(law, task, robot.n)                                                 # step 1
    home = np.array(profile.home)
    ref = AnalyticalController(robot, law=law, task=task, home=home)             # step 2
    extra = {"law": law, "task": task, "inertia_scale": None if ref.scale is None else ref.scale}
    if controller == "analytical":
        ctrl, reference = ref, None
    else:
        from spikeosc.experiments.neural import make_runtime

        if compiled is None:
            compiled = compile_law(robot, opts, seed, profile, law, task)
        check_compiled_law(compiled, law, task)
        ctrl = make_runtime(compiled, opts, seed, control_period=(plant or profile.plant).control_period)
        reference = ref
        extra["pools"], extra["neurons"] = len(compiled.pools), int(compiled.n_neurons)
        extra["layers"] = int(getattr(ctrl, "n_layers", 1))
    result = run_reach(robot, ctrl, controller, seed, reach=reach_cfg,               # step 3
                       plant=plant or profile.plant, profile=profile, task=task,
                       reference=reference, on_progress=on_progress, extra_params=extra)
    result.metrics["path_deviation_max_m"] = path_deviation(result.log, result.traj)  # step 4
    return result
