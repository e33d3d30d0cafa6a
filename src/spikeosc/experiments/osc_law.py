"""The operational-space laws and tasks of issue 17 in experiments: building a network for a
law (`--law jt|inertia`) and task (`--task position|pose`), running a reach with it, and the
straight-line deviation of the reach paths.

Steps of `run_law_reach`, in order:
  1. check the law and task against the arm (a pose task needs >= 6 joints);
  2. the controller: the analytical law (control.osc.AnalyticalController), or the spiking
     network compiled for that law and task (experiments.neural.compile_for, or a compiled
     file whose settings name the same law and task);
  3. the reach (experiments.reach.run_reach with the task), the analytical controller of the
     same law as the torque reference of a neural run;
  4. the metrics hold the per-reach maximum deviation from the straight line
     (experiments.metrics.path_deviation, computed by every reach run).
"""

from __future__ import annotations

import numpy as np

from spikeosc.control.osc import AnalyticalController, check_law


def run_law_reach(robot, controller, seed: int, reach_cfg, profile, law: str = "jt",
                  task: str = "position", opts=None, compiled=None, plant=None, on_progress=None):
    """One reach run (module docstring): controller "analytical" or "neural" (with `compiled`,
    or built now from `opts`). Returns the ReachResult (metrics `path_deviation_max_m`, per
    reach; with the pose task `orientation_rmse_rad`)."""
    from spikeosc.experiments.reach import run_reach

    check_law(law, task, robot.n)                                                 # step 1
    home = np.array(profile.home)
    ref = AnalyticalController(robot, law=law, task=task, home=home)             # step 2
    extra = {"law": law, "task": task, "inertia_scale": None if ref.scale is None else ref.scale}
    if controller == "analytical":
        ctrl, reference = ref, None
    else:
        from spikeosc.experiments.neural import BuildExtras, check_compiled_law, compile_for, make_runtime

        if compiled is None:
            compiled = compile_for(robot, opts, seed, profile=profile, extras=BuildExtras(law=law, task=task))
        check_compiled_law(compiled, law, task)
        ctrl = make_runtime(compiled, opts, seed, control_period=(plant or profile.plant).control_period)
        reference = ref
        extra["pools"], extra["neurons"] = len(compiled.pools), int(compiled.n_neurons)
        extra["layers"] = int(getattr(ctrl, "n_layers", 1))
    result = run_reach(robot, ctrl, controller, seed, reach=reach_cfg,               # step 3
                       plant=plant or profile.plant, profile=profile, task=task,
                       reference=reference, on_progress=on_progress, extra_params=extra)  # step 4
    return result
