"""The ``coolingtower`` command line.

    coolingtower simulate --schedule paper --days 365 --seed 0 --out data/paper_2017.parquet
    coolingtower evaluate --baseline thermostat,constant-mid --start 2017-07-01 --days 7 --out runs/demo
    coolingtower import-log plant.csv --map plant.toml --out data/plant.parquet
    coolingtower calibrate --data data/plant.parquet --rated-fan-kw 11 --out runs/plant/calibration
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from agents.run_files import UnsafeLoaderVersionError


def _simulate(args: argparse.Namespace) -> int:
    from coolingtower_env.data.format import save_dataset
    from coolingtower_env.data.generate import generate_dataset

    began = time.perf_counter()
    frame = generate_dataset(schedule=args.schedule, days=args.days, seed=args.seed, preset=args.preset,
                             weather=args.weather, start=args.start, noise_std_k=args.noise_std_k,
                             load_profile=args.load_profile)
    simulated = time.perf_counter() - began
    path = save_dataset(frame, args.out)
    temp = frame["basin_temp_c"]
    load = "" if args.load_profile is None else f", {args.load_profile} load profile"
    print(f"wrote {len(frame):,} minutes ({args.schedule} schedule, preset {args.preset}{load}, seed {args.seed}) "
          f"to {path}")
    print(f"basin temperature {temp.min():.2f} .. {temp.max():.2f} °C (mean {temp.mean():.2f}); "
          f"simulated in {simulated:.2f} s, total {time.perf_counter() - began:.2f} s")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from agents.controllers import CONTROLLER_NAMES, LOGGED
    from agents.evaluation import ENV_IDS, env_id, evaluate_baselines, evaluation_files
    from agents.kpi import kpi_table
    from agents.logged import calibration_excluded_days

    names = [name.strip() for name in args.baseline.split(",") if name.strip()]
    unknown = sorted(set(names) - set(CONTROLLER_NAMES))
    if unknown:
        raise SystemExit(f"error: --baseline: unknown {unknown}; known: {', '.join(CONTROLLER_NAMES)}")
    if "constant-mid" not in names:
        names.append("constant-mid")  # the reference of every KPI ratio
    env_kwargs = {"preset": args.preset, "reward": args.reward}
    if args.weather:
        env_kwargs["weather"] = args.weather
    if args.plant_log:
        env_kwargs["plant_log"] = args.plant_log
    baseline_kwargs = {LOGGED: {"excluded_days": calibration_excluded_days(args.preset)}} if LOGGED in names else None
    if args.price is not None:
        env_kwargs["price"] = _price_argument(args.price)
    if args.env not in ENV_IDS:
        raise ValueError(f"--env must be one of {sorted(ENV_IDS)}, got {args.env!r}")
    agents = _load_agents(args.agent, args.trust_pickle, args.agent_model)
    version = args.env_version or _agents_env_version(agents.values())
    results = evaluate_baselines(names, env_kwargs=env_kwargs, start=args.start, days=args.days,
                                 out_dir=args.out, controllers=agents, env_id=env_id(args.env, version),
                                 baseline_kwargs=baseline_kwargs)
    print(f"{args.days:g} days from {args.start} on the {args.env} env ({env_id(args.env, version)}), "
          f"preset {args.preset}, reward {args.reward}")
    print(kpi_table(results))
    if args.out:
        print("wrote (KPIs in kpis.csv and per day in kpis_per_day.csv, each step in steps_<name>.csv):")
        for path in evaluation_files(args.out, results):
            print(f"  {path}")
    return 0


def _agents_env_version(agents: Iterable[Any]) -> str:
    """The env version the agents were trained on (``v0`` without agents); SystemExit if they differ."""
    versions = {agent.env_id.rpartition("-")[2] for agent in agents if getattr(agent, "env_id", None)}
    from agents.evaluation import ENV_VERSIONS

    unknown = sorted(versions - set(ENV_VERSIONS))
    if unknown:
        names = [agent.name for agent in agents if agent.env_id.rpartition("-")[2] in unknown]
        raise SystemExit(f"error: --agent: {', '.join(names)} trained on env version(s) {unknown}, "
                         f"not one of {', '.join(ENV_VERSIONS)}")
    if len(versions) > 1:
        raise SystemExit(f"error: --agent: the agents were trained on different env versions {sorted(versions)}; "
                         "evaluate them separately, or pass --env-version")
    return versions.pop() if versions else "v0"


def _load_agents(paths: Sequence[str] | None, trust_pickle: bool, model: str) -> dict[str, object]:
    """--agent: trained agents as controllers by name (torch on one thread: fastest for small policies);
    ``model`` (--agent-model) picks the final or the best model of each run directory."""
    if not paths:
        return {}
    import torch

    from agents.rl import load_agent

    torch.set_num_threads(1)
    agents = [load_agent(path, trust_pickle=trust_pickle, model=model) for path in paths]
    return {agent.name: agent for agent in agents}


def _env_version(args: argparse.Namespace) -> str:
    """``--env-version``, by default v2 on a plant's log (its observation has the load) and v0 elsewhere."""
    return args.env_version or ("v2" if args.plant_log else "v0")


def _train_agent(args: argparse.Namespace) -> int:
    from agents.rl import train_agent

    env_kwargs = {"preset": args.preset, "reward": args.reward}
    if args.plant_log:
        env_kwargs["plant_log"] = args.plant_log
    if args.model:
        if args.env != "surrogate":
            raise ValueError(f"--model {args.model}: the surrogate's checkpoint needs --env surrogate, got --env {args.env}")
        env_kwargs["model_path"] = args.model
    if args.weather_variability is not None:
        env_kwargs["weather_variability"] = _json_object("--weather-variability", args.weather_variability)
    version = _env_version(args)
    began = time.perf_counter()
    run_dir = train_agent(out=args.out, env=args.env, env_version=version, algo=args.algo,
                          timesteps=args.timesteps, seed=args.seed, n_envs=args.n_envs, normalize=args.normalize, threads=args.threads,
                          env_kwargs=env_kwargs, hyperparams=dict(args.hyperparams or []),
                          eval_freq=args.eval_freq, checkpoint_freq=args.checkpoint_freq,
                          progress_bar=args.progress, verbose=args.verbose, residual=args.residual)
    print(f"trained {args.algo} on {args.env} in {time.perf_counter() - began:.1f} s; run written to {run_dir}")
    print(f"evaluate it: coolingtower evaluate --agent {run_dir}")
    return 0


def _hyperparameter(text: str) -> tuple[str, object]:
    """--hyperparams KEY:VALUE like rl-zoo3's -params, without eval: a Python literal, else YAML."""
    import ast

    import yaml

    key, colon, value = text.partition(":")
    if not colon or not key:
        raise argparse.ArgumentTypeError(f"expected KEY:VALUE, got {text!r}")
    try:
        return key, ast.literal_eval(value)  # numbers as Python reads them (YAML takes 1e-4 for a string)
    except (ValueError, SyntaxError):
        return key, yaml.safe_load(value)


def add_train_agent_command(commands) -> None:
    """The ``train-agent`` subcommand (SB3 PPO/SAC/TD3 on the native vector env, rl-zoo3 layout)."""
    # no argparse choices here: importing agents.rl (torch, SB3) would slow every command down;
    # train_agent names the valid values in its error
    train = commands.add_parser("train-agent", help="train an SB3 agent (PPO, SAC, TD3, TQC, DQN) on the truth or "
                                                    "surrogate env")
    train.add_argument("--env", default="truth", help="env to train on: truth (default) or surrogate")
    train.add_argument("--env-version", default=None,
                       help="v0 (default), v1 (observation with weather forecasts, time to the next price "
                            "change and weekday) or v2 (v1 and the process heat; default with --plant-log)")
    train.add_argument("--algo", default="ppo",
                       help="ppo (default), sac, td3, tqc (sb3-contrib) or dqn (on the flat Discrete(25) fan levels)")
    train.add_argument("--timesteps", type=int, default=None, help="env steps of 15 min (default: per algo)")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--n-envs", type=int, default=None, help="sub-envs of the vector env (default: per algo)")
    train.add_argument("--out", required=True, help="output root; the run goes to OUT/logs/<algo>/<EnvId>_<N>")
    train.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=True,
                       help="VecNormalize observations and rewards, saved with the agent (default: on)")
    train.add_argument("--threads", type=int, default=1, help="torch and numba threads (default 1, fastest for small nets)")
    train.add_argument("--eval-freq", type=int, default=10_000,
                       help="env steps between truth evaluations (default 10000; 0: none)")
    train.add_argument("--checkpoint-freq", type=int, default=50_000,
                       help="env steps between checkpoints (default 50000; 0: none)")
    train.add_argument("--hyperparams", nargs="+", type=_hyperparameter, metavar="KEY:VALUE",
                       help="override SB3 hyper-parameters, values in YAML, e.g. learning_rate:1e-4 "
                            "\"policy_kwargs:{net_arch: [32, 32]}\"")
    train.add_argument("--residual", default=None, metavar="RULE",
                       help="learn a correction of this rule's fan powers instead of the powers themselves: "
                            "wet-bulb-approach (ppo, sac, td3, tqc; agents/residual.py)")
    train.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True,
                       help="progress: a bar with steps/s and ETA on a terminal, else a line per 5 %% of the steps "
                            "(default: on)")
    train.add_argument("--verbose", type=int, choices=[0, 1], default=1)
    train.add_argument("--preset", default="paper",
                       help="the tower: a preset name or file (e.g. a calibration's preset.json; default paper)")
    train.add_argument("--plant-log", default=None,
                       help="train on a plant's log (coolingtower import-log): its weather and load; the "
                            "EvalCallback runs on its validation days, and neither they nor its last segment "
                            "(what closed-loop scores) are training starts")
    train.add_argument("--model", default=None,
                       help="with --env surrogate: the surrogate's checkpoint (default: the bundled PhyLSTM_WF), "
                            "e.g. the PhyLSTM_WF trained on the plant's log")
    train.add_argument("--reward", default="cost", choices=["cost", "fan_energy", "demand_response"])
    train.add_argument("--weather-variability", default=None, metavar="JSON",
                       help="train in weather perturbed per episode: the fields of coolingtower_env.inputs.weather_variability."
                            "WeatherVariability, e.g. '{\"dry_bulb_sigma_k\": 2}' ('{}': its defaults); the "
                            "EvalCallback keeps the plain weather")
    train.set_defaults(handler=_train_agent)


# -- identified models and the surrogate env ------------------------------------------------------
# Model kinds by CLI name; equal to surrogates.models.KINDS + GreyBox (a test checks), spelled out
# here so that building the parser does not import torch.
SURROGATE_MODELS = {"nn": "NN", "lstm": "LSTM", "phynn": "PhyNN", "phylstm_wof": "PhyLSTM_WOF",
                    "phylstm_wf": "PhyLSTM_WF", "greybox": "GreyBox"}
INPUT_SETS = ("paper", "weather", "weather_load")
"""The names of surrogates.features.INPUT_SETS (a test checks), for the same reason."""
TRAINING_OPTIONS = ("adam_iterations", "lbfgs_max_evaluations", "learning_rate", "l2_lambda", "physics_weight",
                    "batch_windows", "lbfgs_windows", "segment_minutes", "training_mode")


def _train_surrogate(args: argparse.Namespace) -> int:
    import torch

    from surrogates.training import TrainingConfig
    from surrogates.workflows import train_surrogate

    torch.set_num_threads(args.threads)
    given = {name: getattr(args, name) for name in TRAINING_OPTIONS if getattr(args, name) is not None}
    config = TrainingConfig(**given, seed=args.seed, torch_threads=args.threads, device=args.device,
                            progress=args.progress)
    summary = train_surrogate(args.model, out_dir=args.out, data=args.data, simulate=args.simulate,
                              schedule=args.schedule, months=args.months, start=args.start, data_seed=args.data_seed,
                              input_set=args.inputs, preset=args.preset, validate_days=args.validate_days,
                              validate_from=args.validate_from, config=config)
    print(f"trained {summary['model']} on {summary['data']['train_minutes']:,} minutes in "
          f"{summary['training_seconds']:.1f} s -> {Path(args.out) / 'model.safetensors'}")
    print(f"physics preset {summary['physics_preset']['name']!r} ({summary['physics_preset']['source']})")
    days = 5.0 if args.validate_days is None else args.validate_days
    for schedule, result in summary["validation"].items():
        maes = ", ".join(f"{key[4:-2]} {value:.3f} K" for key, value in result.items() if key.startswith("mae_"))
        print(f"free-run MAE on the next {days:g} days, {schedule} schedule: {maes}; SoC MAE {result['soc_mae']:.3f}")
    if "held_out" in summary:
        _print_held_out(summary["held_out"])
    return 0


def _print_held_out(report: dict) -> None:
    """The held-out table of train-surrogate: the model and the baselines under the shared protocol."""
    protocol, errors = report["protocol"], report["errors"]
    first = next(iter(errors.values()))
    print(f"held out {report['from']} to {report['to']} ({report['minutes']:,} minutes, segments "
          f"{', '.join(map(str, report['segments']))}); free runs from {protocol['history_minutes']} measured minutes: "
          f"{first['runs']} of {protocol['run_minutes'] // 60} h every {protocol['every_minutes'] // 60} h, and one over "
          f"each of {first['segments']} segment(s); MAE against the measured T_b [K] (n/a: no run fits):")

    def cell(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.3f}"

    print(f"  {'model':<18} {'1 h':>7} {'24 h':>7} {'segment':>8}")
    for name, result in errors.items():
        print(f"  {name:<18} {cell(result['mae_60min_k']):>7} {cell(result['mae_1440min_k']):>7} "
              f"{cell(result['mae_segment_k']):>8}")


def _predict(args: argparse.Namespace) -> int:
    from surrogates.checkpoint import load
    from surrogates.workflows import predict_period, save_prediction_figure

    model = load(args.model)
    evaluation, table = predict_period(model, start=args.start, days=args.days, schedule=args.schedule,
                                       seed=args.seed)
    maes = ", ".join(f"{horizon} min {mae:.3f} K" for horizon, mae in evaluation.mae_k.items())
    print(f"{type(model).__name__} free run, {args.days:g} days from {args.start}, {args.schedule} schedule: "
          f"MAE {maes}; SoC MAE {evaluation.soc_mae:.3f}")
    if args.out:
        from coolingtower_env.utils.files import atomic_write

        out = Path(args.out)
        atomic_write({out / "prediction.csv": lambda temp: table.to_csv(temp, index=False)})
        save_prediction_figure(table, out / "prediction.png", f"{type(model).__name__}, {args.schedule} schedule")
        print(f"wrote {out / 'prediction.csv'} and {out / 'prediction.png'}")
    return 0


def _evaluate_surrogate(args: argparse.Namespace) -> int:
    from agents.fidelity.open_loop import evaluate_surrogate, random_days, summary_table

    days = (random_days(args.random_days, args.seed) if args.random_days
            else [day.strip() for day in args.days.split(",") if day.strip()])
    sequences = [name.strip() for name in args.sequences.split(",") if name.strip()]
    frame = evaluate_surrogate(days=days, sequences=sequences, length_days=args.length_days,
                               model_path=args.model, seed=args.seed, out_dir=args.out, trust_pickle=args.trust_pickle)
    print(f"truth vs surrogate, {len(days)} start day(s) x {args.length_days:g} days; means over days:")
    print(summary_table(frame))
    if args.out:
        print(f"wrote metrics.csv and overlay PNGs to {Path(args.out).resolve()}")
    return 0


def _int_list(option: str, text: str) -> list[int]:
    """``"1,3"`` -> [1, 3]; ValueError names the option."""
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"{option} must be comma-separated integers, got {text!r}") from None


def _closed_loop(args: argparse.Namespace) -> int:
    from agents.fidelity.closed_loop import CONTROLLERS, QUICK_DAYS, QUICK_MPC_KWARGS, closed_loop_totals, run_closed_loop, totals_table, write_report
    from agents.evaluation import EVALUATION_DAYS, plant_days

    env_kwargs = {key: value for key, value in (("weather", args.weather), ("plant_log", args.plant_log),
                                                ("preset", args.preset)) if value}
    if args.days:
        days = [day.strip() for day in args.days.split(",") if day.strip()]
    elif args.plant_log:
        days = list(plant_days(args.plant_log, quick=args.quick).evaluation)
    else:
        days = list(QUICK_DAYS if args.quick else EVALUATION_DAYS)
    controllers = ([name.strip() for name in args.controllers.split(",") if name.strip()] if args.controllers
                   else list(CONTROLLERS))
    version = _env_version(args)
    agents = _load_agents(args.agent, args.trust_pickle, args.agent_model)
    result = run_closed_loop(controllers=controllers, agents=agents, days=days,
                             model_path=args.model[0] if args.model and len(args.model) == 1 else args.model,
                             env_kwargs=env_kwargs, env_version=version,
                             mpc_kwargs=QUICK_MPC_KWARGS if args.quick else None)
    summary = write_report(result, args.out, worst_count=args.worst)
    if result.config["skipped_days"]:
        print(f"left out {', '.join(result.config['skipped_days'])}: days the calibration excluded, which logged skips")
    print(f"closed loop, truth vs surrogate, {len(result.config['days'])} day(s); totals:")
    print(totals_table(closed_loop_totals(result.per_day)))
    for kpi, agreement in summary["kendall_tau"].items():
        tau = "undefined (one controller)" if agreement["tau"] is None else f"{agreement['tau']:.3f}"
        print(f"Kendall tau of the rankings by {kpi}: {tau}")
    print(f"wrote per_day.csv, totals.csv, summary.json, report.md and figures to {Path(args.out).resolve()} "
          f"(compute {summary['compute_time_s']['truth']:.0f} s truth, {summary['compute_time_s']['surrogate']:.0f} s "
          f"surrogate)")
    return 0


PLANT_STUDY_OPTIONS = ("preset", "inputs", "train_days", "validate_days", "folds")
"""``study`` options of the study on a log (``--data``) only."""
GRID_STUDY_OPTIONS = ("seed", "lbfgs_evaluations", "periods")
"""``study`` options of the simulated study only."""


def _plant_study(args: argparse.Namespace) -> int:
    from surrogates.study.plant import INPUT_SET, FoldPlan, run_plant_study
    from surrogates.study.plant_report import write_plant_report

    given = [f"--{name.replace('_', '-')}" for name in GRID_STUDY_OPTIONS if getattr(args, name) is not None]
    if given:
        raise ValueError(f"{', '.join(given)} belong to the simulated study, not to the study of a log (--data)")
    plan = FoldPlan(**{name: getattr(args, name) for name in ("train_days", "validate_days", "folds")
                       if getattr(args, name) is not None})
    results = run_plant_study(args.out, args.data, preset=args.preset, plan=plan, input_set=args.inputs or INPUT_SET,
                              models=None if args.models is None else args.models.split(","), quick=args.quick,
                              workers=args.workers, ray_address=args.ray)
    report = write_plant_report(args.out)
    means = results.groupby(["model", "horizon"], sort=False)["mae_k"].mean().unstack()
    print(f"mean free-run MAE [K] against the measurement over {results['fold'].nunique()} fold(s), per model and "
          "horizon (the protocol of train-surrogate's held-out report):")
    print(means.round(3).to_string())
    print(f"wrote {Path(args.out) / 'results.csv'}, {report} and its figures")
    return 0


def _study(args: argparse.Namespace) -> int:
    if args.data is not None:
        return _plant_study(args)
    given = [f"--{name.replace('_', '-')}" for name in PLANT_STUDY_OPTIONS if getattr(args, name) is not None]
    if given:
        raise ValueError(f"{', '.join(given)} belong to the study of a log: give --data")
    from surrogates.study import run_study
    from surrogates.study.report import write_report

    results = run_study(args.out, quick=args.quick, workers=args.workers, seed=args.seed or 0, ray_address=args.ray,
                        lbfgs_max_evaluations=args.lbfgs_evaluations,
                        periods_months=None if args.periods is None else _int_list("--periods", args.periods),
                        models=None if args.models is None else args.models.split(","))
    report = write_report(args.out)
    means = results.groupby(["model", "horizon_min"])["mae_k"].mean().unstack()
    print(f"mean free-run MAE [K] per model and horizon [min] ({len(results)} rows):")
    print(means.round(4).to_string())
    print(f"wrote {Path(args.out) / 'results.csv'}, {report} and its figures")
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    import dataclasses

    from agents.benchmark.run import FULL_CONFIG, QUICK_CONFIG, TRAIN_ENVS, plant_config, run_benchmark
    from agents.benchmark.report import write_comparison, write_report

    algorithms = None if args.algorithms is None else [name.strip() for name in args.algorithms.split(",")]
    train_envs = TRAIN_ENVS if args.train_envs is None else [name.strip() for name in args.train_envs.split(",")]
    seeds = None if args.seeds is None else range(args.seeds)
    if not args.plant_log and (args.preset or args.model):
        raise ValueError("--preset and --model describe a plant's pair of envs: give its --plant-log too")
    config = QUICK_CONFIG if args.quick else FULL_CONFIG
    if args.timesteps is not None:
        config = dataclasses.replace(config, timesteps={**config.timesteps, **_budgets(args.timesteps)})
    if args.weather_variability is not None:
        config = dataclasses.replace(config,
                                     weather_variability=_json_object("--weather-variability", args.weather_variability))
    if args.plant_log:
        config = plant_config(args.plant_log, preset=args.preset or "paper", model_path=args.model, quick=args.quick,
                              base=config)
    results = run_benchmark(args.out, quick=args.quick, algorithms=algorithms, train_envs=train_envs, seeds=seeds,
                            workers=args.workers, ray_address=args.ray, config=config)
    report = write_report(args.out)
    print(f"wrote {Path(args.out) / 'results.csv'} ({len(results)} rows), {report} and its figures")
    if args.compare:
        print(f"wrote {write_comparison(args.compare, args.out)}")
    return 0


def _budgets(text: str) -> dict[str, int]:
    """--timesteps of the benchmark: a JSON object of algorithm -> env steps; ValueError naming what is wrong."""
    from agents.benchmark.run import ALGORITHMS

    budgets = _json_object("--timesteps", text)
    for algo, steps in budgets.items():
        if algo not in ALGORITHMS:
            raise ValueError(f"--timesteps: {algo!r} is not an algorithm; expected one of {', '.join(ALGORITHMS)}")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"--timesteps: {algo} must have a whole number of env steps >= 1, got {steps!r}")
    return budgets


def _json_object(option: str, text: str) -> dict:
    """A JSON object given on the command line; ValueError naming the option."""
    import json

    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{option} must be a JSON object, got {text!r}: {error}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{option} must be a JSON object, got {text!r}")
    return value


def _tune(args: argparse.Namespace) -> int:
    import dataclasses

    from agents.tuning import FULL_CONFIG, QUICK_CONFIG, run_tuning
    from agents.tuning_report import write_report

    config = QUICK_CONFIG if args.quick else FULL_CONFIG
    budget = {name: value for name, value in (("n_trials", args.trials), ("timesteps", args.timesteps))
              if value is not None}
    config = dataclasses.replace(config, **budget)
    algorithms = None if args.algorithms is None else [name.strip() for name in args.algorithms.split(",")]
    trials = run_tuning(args.out, algorithms=algorithms, workers=args.workers, ray_address=args.ray, config=config)
    report = write_report(args.out)
    print(f"wrote {Path(args.out) / 'trials.csv'} ({len(trials)} trials), best_hyperparams.json, {report}")
    return 0


def add_tune_command(commands) -> None:
    """The ``tune`` subcommand (one Optuna study per algorithm on the validation days, the same budget each)."""
    tune = commands.add_parser("tune", help="tune every algorithm's hyper-parameters on the validation days with the "
                                            "same budget (Optuna; resumable)")
    tune.add_argument("--out", default="runs/tuning", help="output directory (finished trials are not recomputed)")
    tune.add_argument("--quick", action="store_true", help="2 trials of 2,048 steps on 2 days: for tests")
    tune.add_argument("--algorithms", default=None, help="comma-separated (default tqc,ppo,dqn,td3,sac)")
    tune.add_argument("--trials", type=int, default=None, help="trials per algorithm (default 6; quick 2)")
    tune.add_argument("--timesteps", type=int, default=None, help="env steps per trial (default 50000; quick 2048)")
    tune.add_argument("--workers", type=int, default=2, help="parallel studies (default 2; CPUs of --ray local)")
    tune.add_argument("--ray", metavar="ADDRESS", default=None,
                      help="run the studies as Ray tasks: 'local', or a cluster address ('auto', 'ray://host:10001')")
    tune.set_defaults(handler=_tune)


def add_benchmark_command(commands) -> None:
    """The ``benchmark`` subcommand (algorithms x train env x seeds, scored on the truth's evaluation days)."""
    bench = commands.add_parser("benchmark", help="train every algorithm on truth and surrogate for several seeds, "
                                                  "score each run on the truth's evaluation days (resumable)")
    bench.add_argument("--out", default="runs/benchmark", help="output directory (a finished run is not recomputed)")
    bench.add_argument("--quick", action="store_true",
                       help="tiny budgets, 2 days, ppo, dqn and ppo+residual, 1 seed, a cheap MPC: for tests")
    bench.add_argument("--algorithms", default=None,
                       help="comma-separated entries: algorithms and <algo>+residual (default "
                            "ppo,sac,td3,tqc,dqn and each continuous one's +residual; quick ppo,dqn,ppo+residual)")
    bench.add_argument("--weather-variability", default=None, metavar="JSON",
                       help="train every agent in weather perturbed per episode: the fields of "
                            "coolingtower_env.inputs.weather_variability.WeatherVariability, e.g. '{\"dry_bulb_sigma_k\": 3}' "
                            "('{}': its defaults); use another --out")
    bench.add_argument("--timesteps", default=None, metavar="JSON",
                       help="env steps of some algorithms instead of their shipped budget, e.g. '{\"td3\": 150000}' "
                            "(a residual entry trains its algorithm's budget); use another --out")
    bench.add_argument("--compare", default=None, metavar="DIR",
                       help="also write comparison.md: this benchmark against the finished one in DIR")
    bench.add_argument("--plant-log", default=None,
                       help="benchmark on a plant's log (coolingtower import-log): the truth is CoolingTower-v2 on "
                            "it with --preset, the surrogate env also runs --model; its last segment scores, every "
                            "5th earlier day validates (agents.evaluation.plant_days)")
    bench.add_argument("--preset", default=None,
                       help="with --plant-log: the tower, e.g. a calibration's preset.json (default paper)")
    bench.add_argument("--model", default=None,
                       help="with --plant-log: the surrogate's checkpoint, e.g. the PhyLSTM_WF trained on the log")
    bench.add_argument("--train-envs", default=None, help="comma-separated train envs (default truth,surrogate)")
    bench.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 per algorithm and env (default 5; quick 1)")
    bench.add_argument("--workers", type=int, default=2, help="parallel runs (default 2; CPUs of --ray local)")
    bench.add_argument("--ray", metavar="ADDRESS", default=None,
                       help="run the jobs as Ray tasks: 'local' starts a local Ray, else a cluster address "
                            "('auto', 'ray://host:10001'); needs the ray extra")
    bench.set_defaults(handler=_benchmark)


def add_surrogate_commands(commands) -> None:
    """The ``train-surrogate``, ``predict`` and ``evaluate-surrogate`` subcommands."""
    train = commands.add_parser("train-surrogate", help="train an identified model (default PhyLSTM_WF) on truth data")
    train.add_argument("--model", default="phylstm_wf", choices=list(SURROGATE_MODELS))
    train.add_argument("--inputs", default="weather", choices=list(INPUT_SETS),
                       help="input set: paper, weather (default) or weather_load (weather + process heat)")
    source = train.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", help="dataset file from `coolingtower simulate` (.parquet or .csv)")
    source.add_argument("--simulate", action="store_true", help="simulate the training data with the truth")
    train.add_argument("--schedule", default="rich", choices=["paper", "rich"], help="with --simulate (default rich)")
    train.add_argument("--months", type=float, default=None,
                       help="training months of 30 days (default 7; not for data held out by time)")
    train.add_argument("--start", default="2017-01-01", help="with --simulate: first minute")
    train.add_argument("--data-seed", type=int, default=0, help="with --simulate: schedule and noise seed")
    train.add_argument("--preset", default=None,
                       help="tower preset (a name or a preset .json file): the tower of --simulate (default paper), "
                            "and with --data the physics residual's instead of the data's metadata")
    train.add_argument("--validate-days", type=float, default=None,
                       help="free-run validation on the days after the training window (default 5; not for data "
                            "held out by time)")
    train.add_argument("--validate-from", default=None, metavar="DATE",
                       help="with --data: hold out the rows from DATE on (default for data with segments: the last "
                            "segments, 20 %% of the minutes) and report the held-out free runs next to persistence "
                            "and a static regression")
    train.add_argument("--mode", dest="training_mode", choices=["teacher_forcing", "free_run"],
                       help="PhyLSTM_WF: teacher forcing (the paper's, default) or free-run rollout loss")
    for name in TRAINING_OPTIONS[:-1]:
        kind = int if name in ("adam_iterations", "lbfgs_max_evaluations", "batch_windows", "lbfgs_windows",
                               "segment_minutes") else float
        train.add_argument("--" + name.replace("_", "-").replace("-max-", "-"), dest=name, type=kind,
                           help="see surrogates.training.TrainingConfig (default: the paper's budget)")
    train.add_argument("--seed", type=int, default=0, help="weight init and window sampling")
    train.add_argument("--threads", type=int, default=1, help="torch threads (default 1, fastest here)")
    train.add_argument("--device", default="cpu",
                       help="torch device to train on, e.g. cuda (default cpu; the model is saved from CPU)")
    train.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    train.add_argument("--out", required=True, help="output directory")
    train.set_defaults(handler=_train_surrogate)

    predict = commands.add_parser("predict", help="free-run a checkpoint against the truth over a date range")
    predict.add_argument("--model", required=True, help="a .safetensors checkpoint")
    predict.add_argument("--start", required=True, help="first predicted minute (date or datetime)")
    predict.add_argument("--days", type=float, default=5.0)
    predict.add_argument("--schedule", default="paper", choices=["paper", "rich"], help="fans driving the truth")
    predict.add_argument("--seed", type=int, default=0)
    predict.add_argument("--out", default=None, help="directory for prediction.csv and prediction.png")
    predict.set_defaults(handler=_predict)

    compare = commands.add_parser("evaluate-surrogate", help="truth vs surrogate env under the same actions")
    compare.add_argument("--days", default="2017-08-01,2017-10-15", help="comma-separated start days")
    compare.add_argument("--random-days", type=int, default=0, help="instead of --days: N random days of 2017 (seeded)")
    compare.add_argument("--length-days", type=float, default=5.0, help="length of each run [days]")
    compare.add_argument("--sequences", default="paper,rich,random,thermostat",
                         help="open-loop paper, rich, random, a baseline name or an agent directory")
    compare.add_argument("--model", default=None, help="surrogate checkpoint (default: the bundled PhyLSTM_WF)")
    compare.add_argument("--seed", type=int, default=0)
    compare.add_argument("--out", default=None, help="directory for metrics.csv and overlay PNGs")
    _add_trust_pickle(compare)
    compare.set_defaults(handler=_evaluate_surrogate)

    closed = commands.add_parser("closed-loop", help="controllers closed loop on the truth and the surrogate env: "
                                                     "cost/reward/violation differences, rankings, worst days")
    closed.add_argument("--out", required=True, help="directory for per_day.csv, totals.csv, summary.json, report.md, PNGs")
    closed.add_argument("--quick", action="store_true",
                        help="2 days (a winter and a summer one) and a cheap MPC (6 h horizon): about a minute")
    closed.add_argument("--days", default=None,
                        help="comma-separated start days (default: the 20 evaluation days; with --quick its 2)")
    closed.add_argument("--controllers", default=None,
                        help="comma-separated: constant-<fraction of P_max> or baseline names (default: constant-0.1,"
                             "constant-0.2,constant-0.3,constant-0.5,thermostat,wet-bulb-approach,mpc); with "
                             "--plant-log also logged, the plant's own control (its calibration's excluded days, "
                             "next to --preset, are then left out)")
    closed.add_argument("--agent", action="append", metavar="DIR", default=None,
                        help="also run a trained agent (run dir or .zip); repeatable")
    closed.add_argument("--model", action="append", default=None,
                        help="surrogate checkpoint (default: the bundled PhyLSTM_WF); repeat it for an ensemble, "
                             "whose spread the report relates to the error")
    closed.add_argument("--weather", default=None, help="TMY3/EPW/CSV weather of both envs (default: Greensboro TMY3)")
    closed.add_argument("--plant-log", default=None,
                        help="run both envs on a plant's log (coolingtower import-log): its weather and load; default "
                             "days: those the log's last segment covers (--quick: its first 2)")
    closed.add_argument("--preset", default=None, help="both envs' tower: a preset name or file (e.g. a calibration's "
                                                       "preset.json; default paper)")
    closed.add_argument("--env-version", default=None, help="v0, v1 or v2 (default v0; v2 with --plant-log)")
    closed.add_argument("--worst", type=int, default=4, help="overlay figures of the N worst controller-days (default 4)")
    _add_trust_pickle(closed)
    _add_agent_model(closed)
    closed.set_defaults(handler=_closed_loop)


def _import_log(args: argparse.Namespace) -> int:
    from coolingtower_env.data.format import save_dataset
    from coolingtower_env.plant.log_import import format_summary, import_log

    began = time.perf_counter()
    frame = import_log(args.log, args.map, max_gap_min=args.max_gap, preset=args.preset)
    path = save_dataset(frame, args.out)
    print(format_summary(frame.attrs["metadata"]["import_summary"]))
    print(f"wrote {len(frame):,} minutes in {frame['segment'].iloc[-1] + 1} segment(s) to {path} "
          f"({time.perf_counter() - began:.1f} s)")
    return 0


def _synthetic_plant(args: argparse.Namespace) -> int:
    from coolingtower_env.plant.synthetic import write_synthetic_plant

    from coolingtower_env.data.format import load_dataset
    from coolingtower_env.plant.faults import fault_days

    paths = write_synthetic_plant(args.out, seed=args.seed, days=args.days, start=args.start, faults=args.faults)
    print(f"wrote the synthetic plant's BMS log {paths['log']}, its map file {paths['map']} and the hidden minute "
          f"truth {paths['truth']}")
    if args.faults != "none":
        truth = load_dataset(paths["truth"])
        sizes = truth.attrs["metadata"]["faults"]["sizes"]
        print("faults: " + ", ".join(f"{name}={size:g}" for name, size in sizes.items()))
        days = fault_days(truth)
        for kind, group in days.groupby("kind", sort=False):
            print(f"  {kind}: {len(group)} day(s), {group['day'].min():%Y-%m-%d} to {group['day'].max():%Y-%m-%d}")
        print(f"  fault days: {len(days)} of {args.days} ({100 * len(days) / args.days:.0f} %); the labels are in "
              f"the truth (fault_* columns, metadata 'faults')")
    print(f"import it: coolingtower import-log {paths['log']} --map {paths['map']} --out data/plant.parquet")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from surrogates.calibration import calibrate_file

    began = time.perf_counter()
    exclude = args.exclude or None
    report = calibrate_file(args.data, args.out, rated_fan_kw=args.rated_fan_kw,
                            design_load_w=None if args.design_load_kw is None else 1000.0 * args.design_load_kw,
                            water_flow_kg_s=args.water_flow_kg_s, heat_rejection=args.heat_rejection,
                            fit_load=args.fit_load, validate_from=args.validate_from,
                            stretch_minutes=round(60 * args.stretch_hours), name=args.name, loss=args.loss,
                            f_scale_k=args.f_scale_k, exclude=exclude,
                            fix_non_identifiable=not args.keep_non_identifiable, bootstrap=args.bootstrap,
                            bootstrap_refit=args.bootstrap_refit, seed=args.seed)
    print(f"calibrated {args.data} in {time.perf_counter() - began:.0f} s (fit {report['fit']['seconds']:.0f} s, "
          f"{report['fit']['nfev']} evaluations, rmse {report['fit']['rmse_k']:.3f} K on "
          f"{report['fit']['segment_minutes'] // 60} h stretches, loss {report['fit']['loss']})")
    structure = report["structure"]
    if structure is not None:
        for mode, entry in structure["candidates"].items():
            print(f"  structure {mode:20s} validation rmse {entry['validation_rmse_k']:.3f} K "
                  f"({entry['validation_minutes']} min of {len(structure['validation_days'])} days)"
                  f"{'   <- chosen' if mode == structure['chosen'] else ''}")
    boot = report["bootstrap"]
    print(f"  {'field':24s} {'value':>10s}   std error (AR(1) x{report['std_inflation'] or float('inf'):.2f})"
          + (f"   bootstrap over days ({boot['n_resamples']} resamples)" if boot else ""))
    for field, entry in report["fitted"].items():
        note = "" if entry["identifiable"] else f"   NOT identifiable: {entry['why_not']}"
        std = "n/a" if entry["std_error"] is None else f"{entry['std_error']:.2g}"
        spread = "" if not boot else "  n/a  " if entry["std_error_bootstrap"] is None else \
            f"  {entry['std_error_bootstrap']:.2g}"
        print(f"  {field:24s} {entry['value']:10.4g} ± {std:7s}{spread}  (start {entry['initial']:.4g}){note}")
    for pair in report["correlated_pairs"]:
        print(f"  {pair['pair'][0]} and {pair['pair'][1]} trade off (correlation {pair['correlation']:+.3f})")
    print("free-run stretch residual per segment and per day (simulated - measured; approach T_b - T_wb):")
    columns = "part segment first last minutes rmse_k bias_k approach_k load_mw fan_kw".split()
    print("  " + " ".join(f"{column:>16s}" if column in ("first", "last") else f"{column:>10s}" for column in columns))
    for table in ("residual_segments", "residual_days"):
        for row in report[table]:
            cells = [f"{row[column]:>16s}" if column in ("first", "last") else
                     f"{row[column]:>10.3f}" if isinstance(row[column], float) else f"{row[column]!s:>10s}"
                     for column in columns]
            mark = f"   EXCLUDED ({row['excluded']})" if row.get("excluded") else \
                "   flagged segment" if row.get("flagged") and table == "residual_segments" else ""
            print("  " + " ".join(cells) + mark)
    exclusion = report["exclusion"]
    if exclusion["rule"] is not None:
        limits = exclusion["rule"]["limits"]
        print(f"exclude auto: a day's rmse above {limits['rmse_k']:.3f} K or |bias| above {limits['abs_bias_k']:.3f} K "
              f"({exclusion['rule']['refits']} refit(s))")
    print(f"excluded {len(exclusion['days'])} day(s) ({exclusion['excluded_train_minutes']} training minutes)"
          + (": " + ", ".join(exclusion["days"]) if exclusion["days"] else ""))
    for part in ("train", "held_out"):
        mae = report[f"mae_{part}"]
        hour, day = (f"{mae[key]:.3f} K" if mae[key] is not None else "n/a" for key in ("mae_60min_k", "mae_1440min_k"))
        print(f"free-run MAE, {part.replace('_', '-')} ({mae['runs']} runs of 24 h, {mae['segments']} segment(s)): "
              f"1 h {hour}, 24 h {day}, segment {mae['mae_segment_k']:.3f} K")
    print(f"wrote preset.json, calibration.json, excluded_days.json, residual_days.csv, residual_segments.csv, "
          f"held_out.csv and calibration.png to {args.out}")
    return 0


def add_plant_log_commands(commands) -> None:
    """The ``import-log``, ``synthetic-plant`` and ``calibrate`` subcommands (a plant's BMS log as a dataset,
    and its white box)."""
    log = commands.add_parser("import-log", help="a plant's BMS log (CSV) and its map file (TOML) to a dataset "
                                                 "with segments; prints the import summary")
    log.add_argument("log", help="the log, a CSV export")
    log.add_argument("--map", required=True, help="map file: column and unit per quantity (coolingtower_env/log_map.py)")
    log.add_argument("--out", required=True, help="dataset file, .parquet or .csv")
    log.add_argument("--max-gap", type=float, default=20.0,
                     help="a step between samples longer than this starts a new segment [min] (default 20)")
    log.add_argument("--preset", default=None, help="the plant's tower preset, kept in the metadata (default: none)")
    log.set_defaults(handler=_import_log)

    plant = commands.add_parser("synthetic-plant", help="simulate the synthetic foreign plant and write its BMS log, "
                                                        "map file and hidden minute truth")
    plant.add_argument("--out", required=True, help="output directory")
    plant.add_argument("--seed", type=int, default=0)
    plant.add_argument("--days", type=int, default=92, help="span [days] (default 92, at least 10)")
    plant.add_argument("--start", default="2017-06-01", help="first day (default 2017-06-01)")
    plant.add_argument("--faults", default="none", metavar="SPEC",
                       help="'none' (default: the clean plant), 'default' (every fault at its default size) or a "
                            "comma list of faults, each optionally name=size: cells, bypass, cell_out, sensor_lag, "
                            "offset, stuck, spikes, load_meter, fouling, bms (coolingtower_env/plant/faults.py)")
    plant.set_defaults(handler=_synthetic_plant)

    calibrate = commands.add_parser("calibrate", help="fit a tower preset to a plant's log by free-run error "
                                                      "(preset.json for every env, simulate and training)")
    calibrate.add_argument("--data", required=True, help="dataset with segments (coolingtower import-log)")
    calibrate.add_argument("--rated-fan-kw", type=float, required=True, help="each fan's rated electric power [kW]")
    calibrate.add_argument("--design-load-kw", type=float, default=None,
                           help="design heat load [kW] (default: the log's 99th percentile)")
    calibrate.add_argument("--water-flow-kg-s", type=float, default=None,
                           help="circulating water flow [kg/s] (default: design load / (c_w x 5.6 K))")
    calibrate.add_argument("--heat-rejection", default="effectiveness_ntu",
                           choices=["effectiveness_ntu", "saturated_hot_water", "auto"],
                           help="the structure; auto: each fitted, the best on every 4th training day kept "
                                "(default effectiveness_ntu)")
    calibrate.add_argument("--fit-load", action="store_true", help="also fit a scale and offset of the load meter")
    calibrate.add_argument("--validate-from", default=None, metavar="DATE",
                           help="hold the rows from DATE out (default: the last whole segments, >= 20 %% of minutes)")
    calibrate.add_argument("--stretch-hours", type=float, default=6.0,
                           help="free-run stretches of the fit, each restarted from the measured T_b (default 6)")
    calibrate.add_argument("--loss", default="linear", choices=["linear", "soft_l1", "huber"],
                           help="the fit's loss; soft_l1 and huber weigh residuals beyond --f-scale-k less "
                                "(default linear: least squares)")
    calibrate.add_argument("--f-scale-k", type=float, default=0.5,
                           help="residual scale of the robust losses [K] (default 0.5)")
    calibrate.add_argument("--exclude", action="append", default=[], metavar="auto|FROM..TO",
                           help="leave days out of the fit, listed in excluded_days.json: 'auto' (days the structure "
                                "cannot explain, surrogates/exclusion.py) or FROM..TO (dates or datetimes; a date TO "
                                "is the end of that day); repeatable")
    calibrate.add_argument("--keep-non-identifiable", action="store_true",
                           help="report unknowns at a bound, insensitive or correlated beyond 0.99 instead of holding "
                                "them at their nameplate start (default: held, the rest refitted)")
    calibrate.add_argument("--bootstrap", type=int, default=100,
                           help="resamples of the block bootstrap over days of the standard errors (0: none; "
                                "default 100)")
    calibrate.add_argument("--bootstrap-refit", action="store_true",
                           help="refit each bootstrap resample (one fit each) instead of its Gauss-Newton step")
    calibrate.add_argument("--seed", type=int, default=0, help="the bootstrap's seed (default 0)")
    calibrate.add_argument("--name", default="calibrated", help="the fitted preset's name (default calibrated)")
    calibrate.add_argument("--out", required=True, help="output directory")
    calibrate.set_defaults(handler=_calibrate)


def _add_trust_pickle(command) -> None:
    command.add_argument("--trust-pickle", action="store_true",
                         help="load agents whose files only unpickling reads (rl_zoo3 runs), which runs any code "
                              "they hold: only for runs from people you trust (default: refused)")


def _add_agent_model(command) -> None:
    command.add_argument("--agent-model", choices=["final", "best"], default="final",
                         help="which model of each --agent run directory: its final model (default) or best_model.zip, "
                              "the EvalCallback's pick on the validation days (what the benchmark scores)")


def _price_argument(value: str):
    """--price: a number is a constant EUR/MWh, anything else a CSV path."""
    try:
        return float(value)
    except ValueError:
        return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coolingtower", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    simulate = commands.add_parser("simulate", help="generate minute data from the truth tower (Parquet or CSV)")
    simulate.add_argument("--schedule", choices=["paper", "rich"], default="paper",
                          help="fan schedule: paper levels held 1-3.75 days, or rich (continuous, 15 min-6 h)")
    simulate.add_argument("--days", type=float, default=365.0, help="length [days] (default 365)")
    simulate.add_argument("--seed", type=int, default=0)
    simulate.add_argument("--out", required=True, help="output file, .parquet or .csv")
    simulate.add_argument("--preset", default="paper", help="tower preset: paper or package")
    simulate.add_argument("--start", default="2017-01-01", help="first minute (date or datetime)")
    simulate.add_argument("--weather", default=None, help="TMY3/EPW/CSV weather file (default: Greensboro TMY3)")
    simulate.add_argument("--noise-std-k", type=float, default=0.05, help="sigma of the T_b noise [K]")
    simulate.add_argument("--load-profile", default=None,
                          help="a moving process heat scaled to the preset's Q_p: chiller (weekday and weekend "
                               "daily shapes + smooth noise, coolingtower_env/loads.py); default: constant Q_p")
    simulate.set_defaults(handler=_simulate)

    evaluate = commands.add_parser("evaluate", help="run baselines on the truth env; print KPIs, save CSV and PNG")
    evaluate.add_argument("--baseline", default="thermostat",
                          help="comma-separated baseline names (constant-mid is always added as reference); with "
                               "--plant-log also logged, the plant's own control (not on the days its calibration "
                               "excluded, excluded_days.json next to --preset)")
    evaluate.add_argument("--start", default="2017-07-01", help="first day (date)")
    evaluate.add_argument("--days", type=float, default=7.0)
    evaluate.add_argument("--out", default=None, help="directory for kpis.csv, per-step CSVs and PNGs")
    evaluate.add_argument("--preset", default="paper")
    evaluate.add_argument("--reward", default="cost", choices=["cost", "fan_energy", "demand_response"])
    evaluate.add_argument("--price", default=None, help="constant EUR/MWh or a price CSV (default: time-of-use)")
    evaluate.add_argument("--weather", default=None)
    evaluate.add_argument("--plant-log", default=None,
                          help="run on a plant's log (coolingtower import-log): its weather and load, not --weather")
    evaluate.add_argument("--env", default="truth", help="truth (default) or surrogate")
    evaluate.add_argument("--env-version", default=None,
                          help="v0 or v1 (default: the version the --agent runs were trained on, else v0)")
    evaluate.add_argument("--agent", action="append", metavar="DIR", default=None,
                          help="also evaluate a trained agent (run dir or .zip, of train-agent or rl_zoo3); repeatable")
    _add_trust_pickle(evaluate)
    _add_agent_model(evaluate)
    evaluate.set_defaults(handler=_evaluate)
    add_train_agent_command(commands)
    add_surrogate_commands(commands)
    add_benchmark_command(commands)
    add_plant_log_commands(commands)
    add_tune_command(commands)
    study = commands.add_parser("study", help="the paper's walk-forward study of all models (resumable, parallel); "
                                              "with --data, on a plant's log")
    study.add_argument("--out", default="runs/study", help="output directory (a finished job is not recomputed)")
    study.add_argument("--quick", action="store_true", help="tiny grid and budgets: minutes, for tests")
    study.add_argument("--workers", type=int, default=2, help="parallel processes (default 2; CPUs of --ray local)")
    study.add_argument("--ray", metavar="ADDRESS", default=None,
                       help="run the jobs as Ray tasks: 'local' starts a local Ray, else a cluster address "
                            "('auto', 'ray://host:10001'); needs the ray extra")
    study.add_argument("--data", default=None,
                       help="a plant's log (import-log output): walk-forward folds by days over it "
                            "(surrogates/study/plant.py) instead of the simulated year")
    study.add_argument("--preset", default=None,
                       help="with --data: the plant's tower, a name or preset file (default: the data's preset_fields)")
    study.add_argument("--inputs", default=None, choices=list(INPUT_SETS),
                       help="with --data: the networks' input set (default weather_load: the load moves)")
    study.add_argument("--train-days", type=int, default=None, help="with --data: training days per fold (default 42)")
    study.add_argument("--validate-days", type=int, default=None,
                       help="with --data: validation days per fold, also the shift between folds (default 10)")
    study.add_argument("--folds", type=int, default=None, help="with --data: folds (default: as many as the log holds)")
    study.add_argument("--seed", type=int, default=None, help="data seed of the simulated study (default 0)")
    study.add_argument("--lbfgs-evaluations", type=int, default=None,
                       help="L-BFGS budget instead of the study's (the budget check; use another --out)")
    study.add_argument("--periods", default=None, help="training periods [months] to run, e.g. 7 (default: all)")
    study.add_argument("--models", default=None, help="comma-separated study models to run (default: all)")
    study.set_defaults(handler=_study)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            # the commands' versions are chosen here or by flags, not by gym.make calls of the user:
            # Gymnasium's "a newer version exists" is noise
            warnings.filterwarnings("ignore", message=r".*CoolingTower\w*-v\d+ is out of date")
            return args.handler(args)
    except (ValueError, TypeError, FileNotFoundError, UnsafeLoaderVersionError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
