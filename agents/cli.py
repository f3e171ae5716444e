"""The agents' subcommands of ``coolingtower`` (assembled by :func:`coolingtower.cli.build_parser`):
``evaluate`` (baselines and trained agents on an env), ``train-agent``, ``evaluate-surrogate`` and
``closed-loop`` (truth vs surrogate under the same actions, and under each controller), ``benchmark``,
``tune``, ``export-policy`` and ``advise`` (an agent in shadow mode over a plant's log).

Building them imports nothing but argparse: each handler imports what it runs (torch, SB3).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any


def _evaluate(args: argparse.Namespace) -> int:
    from agents.controllers import CONTROLLER_NAMES, LOGGED
    from agents.evaluation import ENV_IDS, env_id, evaluate_baselines, evaluation_files
    from agents.kpi import kpi_table
    from surrogates.exclusion import preset_excluded_days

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
    baseline_kwargs = {LOGGED: {"excluded_days": preset_excluded_days(args.preset)}} if LOGGED in names else None
    if args.env not in ENV_IDS:
        raise ValueError(f"--env must be one of {sorted(ENV_IDS)}, got {args.env!r}")
    agents = _load_agents(args.agent, args.trust_pickle, args.agent_model)
    price = _agents_price(agents.values(), args.price)
    if price is not None:
        env_kwargs["price"] = price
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
    from coolingtower_env.envs.ids import ENV_ID_OBSERVATIONS, observation_of

    trained = [agent for agent in agents if getattr(agent, "env_id", None)]
    unknown = [agent for agent in trained if agent.env_id.rpartition(":")[2] not in ENV_ID_OBSERVATIONS]
    if unknown:
        raise SystemExit(f"error: --agent: {', '.join(agent.name for agent in unknown)} trained on "
                         f"{sorted({agent.env_id for agent in unknown})}, not one of {', '.join(ENV_ID_OBSERVATIONS)}")
    versions = {observation_of(agent.env_id) for agent in trained}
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


def add_evaluate_command(commands: argparse._SubParsersAction) -> None:
    """The ``evaluate`` subcommand (baselines and trained agents on the truth or the surrogate env)."""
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
    _add_price(evaluate, "with --agent: default the tariff the agents were trained for")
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


def _train_agent(args: argparse.Namespace) -> int:
    from agents.rl import train_agent

    env_kwargs = {"preset": args.preset, "reward": args.reward}
    if args.plant_log:
        env_kwargs["plant_log"] = args.plant_log
    if args.price is not None:
        env_kwargs["price"] = _price_argument(args.price)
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
    print(f"trained {args.algo} on {args.env} in {time.perf_counter() - began:.1f} s")
    print(f"evaluate it: coolingtower evaluate --agent {run_dir}")
    # The run directory alone on the last line, so a script takes it (RUN=$(... | tail -n 1)) instead of
    # guessing the <N> of OUT/logs/<algo>/<EnvId>_<N>, which grows with every run into one --out.
    print("the run directory (what --agent takes):")
    print(run_dir)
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


def add_train_agent_command(commands: argparse._SubParsersAction) -> None:
    """The ``train-agent`` subcommand (SB3 PPO/SAC/TD3 on the native vector env, rl-zoo3 layout)."""
    # no argparse choices here: importing agents.rl (torch, SB3) would slow every command down;
    # train_agent names the valid values in its error
    train = commands.add_parser("train-agent", help="train an SB3 agent (PPO, SAC, TD3, TQC, DQN) on the truth or "
                                                    "surrogate env")
    train.add_argument("--env", default="truth", help="env to train on: truth (default) or surrogate")
    train.add_argument("--env-version", default=None,
                       help="v0 (default), v1 (observation with weather forecasts, time to the next price "
                            "change and weekday) or v2 (v1 and the process heat: the ...Load-v0 ids; default with "
                            "--plant-log)")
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
    _add_price(train, "the tariff the agent trains for, recorded with the run (args.yml, config.yml, agent.json; a CSV "
                      "is copied into it) and used when it is evaluated")
    train.add_argument("--weather-variability", default=None, metavar="JSON",
                       help="train in weather perturbed per episode: the fields of coolingtower_env.inputs.weather_variability."
                            "WeatherVariability, e.g. '{\"dry_bulb_sigma_k\": 2}' ('{}': its defaults); the "
                            "EvalCallback keeps the plain weather")
    train.set_defaults(handler=_train_agent)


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


def add_evaluate_surrogate_command(commands: argparse._SubParsersAction) -> None:
    """The ``evaluate-surrogate`` subcommand (truth vs surrogate env under the same action sequences)."""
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


def _closed_loop(args: argparse.Namespace) -> int:
    from agents.fidelity.closed_loop import (CONTROLLERS, QUICK_DAYS, QUICK_MPC_KWARGS, closed_loop_totals,
                                             describe_failure, run_closed_loop, totals_table, write_report)
    from agents.evaluation import EVALUATION_DAYS, plant_days
    from surrogates.exclusion import plant_exclude

    env_kwargs = {key: value for key, value in (("weather", args.weather), ("plant_log", args.plant_log),
                                                ("preset", args.preset)) if value}
    exclude = plant_exclude(args.preset) if args.plant_log else []
    if exclude:  # a calibration's excluded days: neither env runs there, as in the benchmark and advise
        env_kwargs["plant_exclude"] = exclude
    agents = _load_agents(args.agent, args.trust_pickle, args.agent_model)
    price = _agents_price(agents.values(), args.price)
    if price is not None:
        env_kwargs["price"] = price
    if args.days:
        days = [day.strip() for day in args.days.split(",") if day.strip()]
    elif args.plant_log:
        days = list(plant_days(args.plant_log, quick=args.quick, exclude=exclude).evaluation)
    else:
        days = list(QUICK_DAYS if args.quick else EVALUATION_DAYS)
    controllers = ([name.strip() for name in args.controllers.split(",") if name.strip()] if args.controllers
                   else list(CONTROLLERS))
    version = _env_version(args)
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
    failures = result.config["failures"]
    for failure in failures:
        print(f"FAILED: {describe_failure(failure)}")
    if failures:
        print(f"{len(failures)} run(s) failed and are left out of the tables above (listed in report.md and summary.json)")
    return 1 if failures else 0


def add_closed_loop_command(commands: argparse._SubParsersAction) -> None:
    """The ``closed-loop`` subcommand (each controller closed loop on the truth and the surrogate env)."""
    closed = commands.add_parser("closed-loop", help="controllers closed loop on the truth and the surrogate env: "
                                                     "cost/reward/violation differences, rankings, worst days")
    closed.add_argument("--out", required=True, help="directory for per_day.csv, totals.csv, summary.json, report.md, PNGs")
    closed.add_argument("--quick", action="store_true",
                        help="2 days (a winter and a summer one) and a cheap MPC (6 h horizon): under a minute")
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
    closed.add_argument("--env-version", default=None,
                        help="v0, v1 or v2 (v1 and the load: the ...Load-v0 ids; default v0; v2 with --plant-log)")
    _add_price(closed, "both envs' tariff; with --agent: default the tariff the agents were trained for")
    closed.add_argument("--worst", type=int, default=4, help="overlay figures of the N worst controller-days (default 4)")
    _add_trust_pickle(closed)
    _add_agent_model(closed)
    closed.set_defaults(handler=_closed_loop)


def _benchmark(args: argparse.Namespace) -> int:
    import dataclasses

    from agents.benchmark.run import (BEST_ENTRY, BEST_TIMESTEPS, FULL_CONFIG, QUICK_CONFIG, TRAIN_ENVS, plant_config,
                                      run_benchmark)
    from agents.benchmark.report import write_comparison, write_report

    algorithms = None if args.algorithms is None else [name.strip() for name in args.algorithms.split(",")]
    train_envs = TRAIN_ENVS if args.train_envs is None else [name.strip() for name in args.train_envs.split(",")]
    seeds = None if args.seeds is None else range(args.seeds)
    if not args.plant_log and (args.preset or args.model):
        raise ValueError("--preset and --model describe a plant's pair of envs: give its --plant-log too")
    config = QUICK_CONFIG if args.quick else FULL_CONFIG
    best_on_plant = bool(args.plant_log) and not args.quick and algorithms is None
    if best_on_plant:
        # on a plant the full benchmark is its best configuration: hours per entry, not the 9-entry sweep
        algorithms = [BEST_ENTRY]
        if args.timesteps is None:
            config = dataclasses.replace(config, timesteps={BEST_ENTRY: BEST_TIMESTEPS})
    if args.timesteps is not None:
        config = dataclasses.replace(config, timesteps={**config.timesteps, **_budgets(args.timesteps)})
    if best_on_plant:
        budget = config.timesteps.get(BEST_ENTRY)
        print(f"on the plant: the benchmark's best configuration, {BEST_ENTRY} at "
              + ("its shipped budget" if budget is None else f"{budget:,} env steps") + " (--algorithms to run others)")
    if args.weather_variability is not None:
        config = dataclasses.replace(config,
                                     weather_variability=_json_object("--weather-variability", args.weather_variability))
    if args.price is not None:
        config = dataclasses.replace(config, price=_price_argument(args.price))
    if args.plant_log:
        config = plant_config(args.plant_log, preset=args.preset or "paper", model_path=args.model, quick=args.quick,
                              base=config)
    from coolingtower_env.utils.jobs import JobsFailed

    try:
        results = run_benchmark(args.out, quick=args.quick, algorithms=algorithms, train_envs=train_envs, seeds=seeds,
                                workers=args.workers, ray_address=args.ray, config=config)
    except JobsFailed as failed:
        for name, failure in failed.failures.items():
            print(f"FAILED: job {name}: {failure.error}")
        print(f"{len(failed.failures)} job(s) failed; {Path(args.out) / 'results.csv'} holds the jobs that finished "
              "(rerun the same command to compute only the failed ones)")
        return 1
    report = write_report(args.out)
    print(f"wrote {Path(args.out) / 'results.csv'} ({len(results)} rows), {report} and its figures")
    if args.compare:
        print(f"wrote {write_comparison(args.compare, args.out)}")
    return 0


def _budgets(text: str) -> dict[str, int]:
    """--timesteps of the benchmark: a JSON object of algorithm -> env steps; ValueError naming what is wrong."""
    from agents.benchmark.run import check_per_algorithm

    budgets = _json_object("--timesteps", text)
    check_per_algorithm("--timesteps", budgets, "env steps")  # BenchmarkConfig's check, under the option's name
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


def add_tune_command(commands: argparse._SubParsersAction) -> None:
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


def add_benchmark_command(commands: argparse._SubParsersAction) -> None:
    """The ``benchmark`` subcommand (algorithms x train env x seeds, scored on the truth's evaluation days)."""
    bench = commands.add_parser("benchmark", help="train every algorithm on truth and surrogate for several seeds, "
                                                  "score each run on the truth's evaluation days (resumable)")
    bench.add_argument("--out", default="runs/benchmark", help="output directory (a finished run is not recomputed)")
    bench.add_argument("--quick", action="store_true",
                       help="tiny budgets, 2 days, ppo, dqn and ppo+residual, 1 seed, a cheap MPC: for tests")
    bench.add_argument("--algorithms", default=None,
                       help="comma-separated entries: algorithms and <algo>+residual (default "
                            "ppo,sac,td3,tqc,dqn and each continuous one's +residual; quick ppo,dqn,ppo+residual; "
                            "with --plant-log the best configuration, td3 at 150,000 env steps)")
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
                       help="benchmark on a plant's log (coolingtower import-log): the truth is CoolingTowerLoad-v0 on "
                            "it with --preset, the surrogate env also runs --model; its last segment scores, every "
                            "5th earlier day validates (agents.evaluation.plant_days)")
    bench.add_argument("--preset", default=None,
                       help="with --plant-log: the tower, e.g. a calibration's preset.json (default paper)")
    bench.add_argument("--model", default=None,
                       help="with --plant-log: the surrogate's checkpoint, e.g. the PhyLSTM_WF trained on the log")
    bench.add_argument("--train-envs", default=None, help="comma-separated train envs (default truth,surrogate)")
    _add_price(bench, "the tariff every agent trains for and every controller is scored on; use another --out")
    bench.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 per algorithm and env (default 5; quick 1)")
    bench.add_argument("--workers", type=int, default=2, help="parallel runs (default 2; CPUs of --ray local)")
    bench.add_argument("--ray", metavar="ADDRESS", default=None,
                       help="run the jobs as Ray tasks: 'local' starts a local Ray, else a cluster address "
                            "('auto', 'ray://host:10001'); needs the ray extra")
    bench.set_defaults(handler=_benchmark)


def _export_policy(args: argparse.Namespace) -> int:
    from agents.rl.export import export_policy

    path = export_policy(args.run, args.out, format=args.format, model=args.agent_model, trust_pickle=args.trust_pickle)
    print(f"wrote {path}: input 'observation' (float32, the env's raw observation), output 'fan_power_kw' "
          "(each fan's power [kW]); normalisation and action scaling folded in")
    return 0


def add_export_policy_command(commands: argparse._SubParsersAction) -> None:
    """The ``export-policy`` subcommand (a trained agent as an ONNX policy: raw observation -> fan powers in kW)."""
    export = commands.add_parser("export-policy", help="write a trained agent as an ONNX policy a BMS can run: raw "
                                                       "observation in, fan powers [kW] out (needs the onnx extra)")
    export.add_argument("run", help="a run directory of train-agent, a model .zip inside one, or an output root")
    export.add_argument("--format", default="onnx", choices=["onnx"], help="the file format (default onnx)")
    export.add_argument("--out", default=None, help="the file to write (default: policy.onnx in the run directory)")
    _add_trust_pickle(export)
    _add_agent_model(export)
    export.set_defaults(handler=_export_policy)


def _advise(args: argparse.Namespace) -> int:
    from agents.advise import advise, totals_text, write_advice

    agents = _load_agents([args.agent], args.trust_pickle, args.agent_model)
    price = _agents_price(agents.values(), args.price)
    began = time.perf_counter()
    advice = advise(next(iter(agents.values())), plant_log=args.plant_log, preset=args.preset, start=args.start,
                    stop=args.stop, price=price)
    files = write_advice(advice, args.out)
    if advice.skipped_days:
        print(f"skipped {', '.join(advice.skipped_days)}: day(s) the calibration excluded (the env does not describe "
              "the plant there)")
    print(f"shadow mode on {advice.env_id}, {advice.start} to {advice.stop} ({len(advice.days)} day(s), "
          f"{len(advice.steps)} steps of 15 min), in {time.perf_counter() - began:.1f} s; totals on the truth env:")
    print(totals_text(advice))
    print("wrote " + ", ".join(str(path) for path in files))
    return 0


def add_advise_command(commands: argparse._SubParsersAction) -> None:
    """The ``advise`` subcommand (a trained agent in shadow mode beside the plant's own control over its log)."""
    shadow = commands.add_parser("advise", help="shadow mode: per 15 min of a plant's log, the agent's fan powers next "
                                                "to the logged ones, and what the truth env says each costs")
    shadow.add_argument("--agent", required=True, metavar="RUN",
                        help="a trained agent of this plant (train-agent --plant-log: a run dir, a .zip or an output "
                             "root)")
    shadow.add_argument("--plant-log", required=True, help="the plant's log (coolingtower import-log)")
    shadow.add_argument("--preset", required=True,
                        help="the plant's tower: its calibration's preset.json (the days it excluded are skipped)")
    shadow.add_argument("--from", dest="start", default=None, metavar="DATETIME",
                        help="the window's start, on the 15-min grid (with --to; default: the log's last segment)")
    shadow.add_argument("--to", dest="stop", default=None, metavar="DATETIME",
                        help="the window's end, excluded (a date is its midnight: --from 2017-08-01 --to 2017-08-08 is "
                             "a week)")
    shadow.add_argument("--out", required=True, help="directory for advise.csv, totals.csv and advise.png")
    _add_price(shadow, "default the tariff the agent was trained for")
    _add_trust_pickle(shadow)
    _add_agent_model(shadow)
    shadow.set_defaults(handler=_advise)


def _add_trust_pickle(command: argparse.ArgumentParser) -> None:
    command.add_argument("--trust-pickle", action="store_true",
                         help="load agents whose files only unpickling reads (rl_zoo3 runs), which runs any code "
                              "they hold: only for runs from people you trust (default: refused)")


def _add_agent_model(command: argparse.ArgumentParser) -> None:
    command.add_argument("--agent-model", choices=["final", "best"], default="final",
                         help="which model of each --agent run directory: its final model (default) or best_model.zip, "
                              "the EvalCallback's pick on the validation days (what the benchmark scores)")


def _add_price(command: argparse.ArgumentParser, what: str) -> None:
    command.add_argument("--price", default=None, metavar="EUR_PER_MWH|CSV",
                         help=f"constant EUR/MWh or a price CSV (time, price_eur_per_mwh; on a plant's log it must "
                              f"cover the log without gaps); default: time-of-use; {what}")


def _price_argument(value: str) -> float | str:
    """--price: a number is a constant EUR/MWh, anything else a CSV path (made absolute: runs record it)."""
    try:
        return float(value)
    except ValueError:
        return str(Path(value).resolve())


def _agents_price(agents: Iterable[Any], given: str | None) -> float | str | None:
    """The env's price for ``agents``: ``given`` (--price) if set, else the tariff the agents were trained for
    (:attr:`agents.rl.controller.AgentController.price`); SystemExit if they were trained for different ones.
    A ``given`` price unlike an agent's is used, with a note that says so."""
    from agents.rl.controller import same_price

    trained = {agent.name: agent.price for agent in agents if hasattr(agent, "price")}
    if given is not None:
        price = _price_argument(given)
        for name, own in trained.items():
            if not same_price(own, price):
                print(f"note: --price {given} is not the tariff {name} was trained for ({own if own is not None else 'time-of-use'})")
        return price
    distinct: list[Any] = []
    for own in trained.values():
        if not any(same_price(own, seen) for seen in distinct):
            distinct.append(own)
    if len(distinct) > 1:
        raise SystemExit(f"error: --agent: the agents were trained for different tariffs {trained}; evaluate them "
                         "separately, or give --price")
    return None if not distinct or distinct[0] is None else (str(distinct[0]) if isinstance(distinct[0], Path)
                                                             else distinct[0])


COMMANDS: dict[str, Callable[[argparse._SubParsersAction], None]] = {
    "evaluate": add_evaluate_command,
    "train-agent": add_train_agent_command,
    "evaluate-surrogate": add_evaluate_surrogate_command,
    "closed-loop": add_closed_loop_command,
    "benchmark": add_benchmark_command,
    "tune": add_tune_command,
    "export-policy": add_export_policy_command,
    "advise": add_advise_command,
}
"""The agents' subcommands: name -> the function that adds it to ``ArgumentParser.add_subparsers()``."""

