"""`spikeosc adapt-bench`: learning curves of the adaptive spiking pool (issue 16).

Runs `spikeosc.experiments.adaptation` (its docstring lists the steps): per seed the analytical
and the neural controller, and the neural controller with the adaptive pool trained first for
--train-reaches reaches, on the plant with friction and on the plant with the unmodelled payload
and link masses; optionally the long run. Prints the targets table, writes adaptation.json and
adaptation.png/svg into --out.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from spikeosc.cli import UserError, app
from spikeosc.commands.common import check_count, check_seeds, progress_bar, stderr, stdout


def _names(text: str, option: str, allowed) -> tuple[str, ...]:
    vals = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in vals if v not in allowed]
    if not vals or bad:
        raise UserError(f"{option} {text!r}: expected a comma list of {', '.join(allowed)}")
    return vals


@app.command("adapt-bench")
def adapt_bench(
    robot: str = typer.Option("neurobot", help="built-in robot"),
    controller_file: Path = typer.Option(None, help="compiled controller; default: build one (seed 0) into --out"),
    seeds: str = typer.Option("0,1,2", help="comma list of seeds (goals, network and pool draws)"),
    reaches: int = typer.Option(20, help="test reaches per seed and controller"),
    train_reaches: int = typer.Option(10, "--train-reaches", help="training reaches of the adaptive pool before the test"),
    payload: float = typer.Option(0.3, help="the error plant's unmodelled end-effector mass (kg)"),
    model_error: float = typer.Option(20.0, "--model-error", help="the error plant's link masses, percent off the model's"),
    conditions: str = typer.Option("friction,error", help="plants: friction (the profile's), error (plus payload and masses)"),
    controllers: str = typer.Option("analytical,neural,neural+adapt", help="controllers to run: analytical, neural, neural+adapt, analytical+adapt"),
    long_reaches: int = typer.Option(0, "--long-reaches", help="the long run's reaches (100 = 10 min of robot time); 0: none"),
    adapt_rate: float = typer.Option(None, "--adapt-rate", help="learning rate kappa (1/s)"),
    adapt_neurons: int = typer.Option(None, "--adapt-neurons", help="adaptive pool neurons"),
    adapt_decay: float = typer.Option(None, "--adapt-decay", help="the pool's decoder leak (1/s), 0: none"),
    still_speed: float = typer.Option(None, "--still-speed", help="learn only near rest: the training signal "
                                      "weighted by exp(-(|qdot|/S)^2), S in rad/s; 0: always"),
    workers: int = typer.Option(1, help="worker processes"),
    reuse: Path = typer.Option(None, help="an earlier adaptation.json: its analytical and neural cases of the "
                               "same robot, reaches, plants and controller file are taken, not run again"),
    velocity: bool = typer.Option(False, "--velocity/--no-velocity", help="qdot among the adaptive pool's inputs (default: q alone)"),
    out: Path = typer.Option(Path("out/adaptation"), help="directory for adaptation.json and the figure"),
) -> None:
    """Adaptive spiking control: learning curves and the issue's targets."""
    from spikeosc.commands.robot_options import adaptive_config, with_model_error
    from spikeosc.experiments.adaptation import ALL_CONTROLLERS, AdaptationPlan, run_benchmark
    from spikeosc.robots.model import RobotModel
    from spikeosc.runtime.adaptive import AdaptiveConfig
    from spikeosc.sim.plant import PlantConfig

    try:
        seed_list = tuple(int(s) for s in seeds.split(",") if s.strip())
    except ValueError:
        raise UserError(f"--seeds {seeds!r} is not a comma list of integers") from None
    if not seed_list:
        raise UserError("--seeds is empty")
    check_seeds(seed_list)
    check_count(reaches, "--reaches", 1, 1000)
    check_count(train_reaches, "--train-reaches", 0, 1000)
    check_count(long_reaches, "--long-reaches", 0, 1000)
    check_count(workers, "--workers", 1, 64)
    pm = with_model_error(PlantConfig(), payload, model_error)
    acfg = adaptive_config(adapt_rate, adapt_neurons, False, 0)
    adapt = {}  # the AdaptiveConfig fields given (the rest keep their documented defaults)
    if adapt_rate is not None:
        adapt["learning_rate"] = acfg.learning_rate
    if adapt_neurons is not None:
        adapt["neurons"] = acfg.neurons
    if velocity:
        adapt["velocity"] = True
    for name, value in (("decay", adapt_decay), ("still_speed", still_speed)):
        if value is not None:
            adapt[name] = float(value)
    try:
        AdaptiveConfig(**adapt).validate()
    except ValueError as exc:
        raise UserError(f"adapt-bench: {exc}") from None
    earlier = None
    if reuse is not None:
        import json

        try:
            earlier = json.loads(Path(reuse).read_text())
            earlier["plan"], earlier["runs"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UserError(f"--reuse {reuse}: not an adaptation.json ({exc})") from None
    try:
        rm = RobotModel.builtin(robot)
    except (KeyError, ValueError, FileNotFoundError) as exc:
        raise UserError(f"--robot {robot!r}: {exc}") from None
    out.mkdir(parents=True, exist_ok=True)
    kinds = _names(controllers, "--controllers", ALL_CONTROLLERS)
    if not any(k.startswith("neural") for k in kinds) and not long_reaches:
        pass  # no network to run
    elif controller_file is None:
        from spikeosc.experiments.neural import NeuralOptions, compile_for
        from spikeosc.robots.profile import robot_profile

        controller_file = out / f"controller_{robot}.npz"
        if not controller_file.is_file():
            prof = robot_profile(rm)
            stderr.print(f"building the {robot} controller into {controller_file}")
            compile_for(rm, NeuralOptions(neurons=prof.neurons, decode=prof.decode), 0, profile=prof).save(controller_file)
    else:
        from spikeosc.experiments.neural import load_compiled
        from spikeosc.nef.compiled import CompiledFileError
        from spikeosc.robots.fingerprint import fingerprint

        try:
            load_compiled(controller_file).check_model(fingerprint(rm))
        except CompiledFileError as exc:
            raise UserError(str(exc)) from None
    plan = AdaptationPlan(robot=robot, seeds=seed_list, test_reaches=reaches, train_reaches=train_reaches,
                          payload_kg=pm.payload_kg, mass_scale=pm.mass_scale,
                          conditions=_names(conditions, "--conditions", ("friction", "error")),
                          controllers=kinds,
                          controller_file=None if controller_file is None else str(controller_file), adapt=adapt, long_reaches=long_reaches)
    n = len(plan.conditions) * len(plan.controllers) * len(plan.seeds) + (long_reaches > 0)
    with progress_bar("adaptation cases", n) as update:
        doc = run_benchmark(plan, out, workers=workers, on_done=lambda key, k, total: update(k, total),
                            reuse=earlier)
    table = Table(title=f"adapt-bench: {robot}, {len(seed_list)} seeds x {reaches} reaches, "
                        f"{doc['training_time_s']:.0f} s of training")
    for c in ("plant", "controller", "hold x/y/z (mm)", "hold median [CI] (mm)", "RMSE median [CI] (mm)"):
        table.add_column(c)
    for key, e in doc["summary"].items():
        if key == "long":
            continue
        h, r = e["hold_m"], e["rmse_m"]
        table.add_row(*key.split("/"), " / ".join(f"{v * 1e3:.2f}" for v in e["hold_offset_axis_m"]),
                      f"{h['median'] * 1e3:.2f} [{h['ci'][0] * 1e3:.2f}, {h['ci'][1] * 1e3:.2f}]",
                      f"{r['median'] * 1e3:.2f} [{r['ci'][0] * 1e3:.2f}, {r['ci'][1] * 1e3:.2f}]")
    stdout.print(table)
    for k, v in doc["targets"].items():
        stdout.print(f"{k}: {v}")
    if doc["failures"]:
        stderr.print(f"failed cases: {doc['failures']}")
    stderr.print(f"wrote {out}/adaptation.json, adaptation.png/svg ({doc['wall_s']:.0f} s)")
    if doc["failures"]:
        from spikeosc.cli import RunFailed

        raise RunFailed(f"{len(doc['failures'])} case(s) failed")
