"""The surrogates' subcommands of ``coolingtower`` (assembled by :func:`coolingtower.cli.build_parser`):
``train-surrogate``, ``predict`` (an identified model against the truth), ``study`` (the walk-forward
study, of the simulated year or a plant's log) and ``calibrate`` (a tower preset fitted to a plant's log).

Building them imports nothing but argparse: each handler imports what it runs (torch, pandas).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

from surrogates.registry import MODEL_KINDS

INPUT_SETS = ("paper", "weather", "weather_load")
"""The names of surrogates.features.INPUT_SETS (a test checks), for the same reason."""
TRAINING_OPTIONS = ("adam_iterations", "lbfgs_max_evaluations", "learning_rate", "l2_lambda", "physics_weight",
                    "batch_windows", "lbfgs_windows", "segment_minutes", "training_mode")



def _print_recipe(recipe: dict, config: dict) -> None:
    """The log recipe's choice and each candidate's validation errors."""
    mapped = " with its approach map" if recipe.get("chosen_approach_map") else ""
    trained = (f"the white box{mapped} alone, untrained" if recipe.get("chosen_white_box") else
               f"{config['adam_iterations']} Adam / {config['lbfgs_max_evaluations']} L-BFGS, physics weight "
               f"{recipe['chosen_physics_weight']}{' on the white box' + mapped if mapped else ''}")
    print(f"the recipe on a log (no budget option given; surrogates/log_recipe.py): {config['training_mode']}, "
          f"{config['segment_minutes']}-min horizon, {trained} ({recipe['rule']})")
    cross_validation = recipe.get("approach_map_cross_validation")
    if cross_validation:
        print(f"  the white box's approach map over {cross_validation['folds']} blocks of the {cross_validation['days']} "
              f"training days, each fitted on the others: MAE {cross_validation['mae_white_box_k']:.3f} K without, "
              f"{cross_validation['mae_mapped_k']:.3f} K with: "
              + ("kept" if cross_validation["mapped_better"] else "not kept"))
    for candidate in recipe.get("candidates", []):
        errors = candidate["errors"]
        approach_map = candidate.get("approach_map")
        label = ("the white box alone" if candidate.get("white_box") else
                 f"physics weight {candidate['physics_weight']:g} ({candidate['lbfgs_max_evaluations']} L-BFGS)")
        if approach_map is not None:
            label += (f", approach map gain {approach_map['gain']:.3f} offset {approach_map['offset_k']:+.3f} K")
        print(f"  validation {recipe['validation']['from']} to {recipe['validation']['to']}, {label}: 24 h "
              f"{errors['mae_1440min_k']:.3f} K, segment {errors['mae_segment_k']:.3f} K "
              f"({candidate['training_s']:.0f} s)")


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
                              validate_from=args.validate_from, config=config, log_defaults=not given)
    print(f"trained {summary['model']} on {summary['data']['train_minutes']:,} minutes in "
          f"{summary['training_seconds']:.1f} s -> {Path(args.out) / 'model.safetensors'}")
    print(f"physics preset {summary['physics_preset']['name']!r} ({summary['physics_preset']['source']})")
    if summary.get("log_recipe"):
        _print_recipe(summary["log_recipe"], summary["config"])
    if "excluded" in summary:
        excluded = summary["excluded"]
        print(f"left out the {excluded['intervals']} span(s) of {excluded['file']}: {excluded['train_minutes_dropped']:,} "
              f"training and {excluded['held_out_minutes_dropped']:,} held-out minutes")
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


def add_train_surrogate_command(commands: argparse._SubParsersAction) -> None:
    """The ``train-surrogate`` subcommand (an identified model trained on truth data or a dataset)."""
    train = commands.add_parser("train-surrogate", help="train an identified model (default PhyLSTM_WF) on truth data")
    train.add_argument("--model", default="phylstm_wf", choices=list(MODEL_KINDS))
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
                           help="see surrogates.training.TrainingConfig (default: the paper's budget; on data held "
                                "out by time with no such option, the recipe of surrogates/log_recipe.py)")
    train.add_argument("--seed", type=int, default=0, help="weight init and window sampling")
    train.add_argument("--threads", type=int, default=1, help="torch threads (default 1, fastest here)")
    train.add_argument("--device", default="cpu",
                       help="torch device to train on, e.g. cuda (default cpu; the model is saved from CPU)")
    train.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    train.add_argument("--out", required=True, help="output directory")
    train.set_defaults(handler=_train_surrogate)


def add_predict_command(commands: argparse._SubParsersAction) -> None:
    """The ``predict`` subcommand (a checkpoint free-run against the truth)."""
    predict = commands.add_parser("predict", help="free-run a checkpoint against the truth over a date range")
    predict.add_argument("--model", required=True, help="a .safetensors checkpoint")
    predict.add_argument("--start", required=True, help="first predicted minute (date or datetime)")
    predict.add_argument("--days", type=float, default=5.0)
    predict.add_argument("--schedule", default="paper", choices=["paper", "rich"], help="fans driving the truth")
    predict.add_argument("--seed", type=int, default=0)
    predict.add_argument("--out", default=None, help="directory for prediction.csv and prediction.png")
    predict.set_defaults(handler=_predict)


def _int_list(option: str, text: str) -> list[int]:
    """``"1,3"`` -> [1, 3]; ValueError names the option."""
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"{option} must be comma-separated integers, got {text!r}") from None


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


def add_study_command(commands: argparse._SubParsersAction) -> None:
    """The ``study`` subcommand (the walk-forward study of all models; with --data on a plant's log)."""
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


def _calibrate(args: argparse.Namespace) -> int:
    from surrogates.calibration import calibrate_file
    from surrogates.exclusion import STUCK_WHY

    began = time.perf_counter()
    exclude = args.exclude or None
    report = calibrate_file(args.data, args.out, rated_fan_kw=args.rated_fan_kw,
                            design_load_w=None if args.design_load_kw is None else 1000.0 * args.design_load_kw,
                            water_flow_kg_s=args.water_flow_kg_s, heat_rejection=args.heat_rejection,
                            structures=tuple(part.strip() for part in args.structures.split(",")),
                            fit_load={"yes": True, "no": False}.get(args.fit_load, args.fit_load), sensor_lag=args.sensor_lag, validate_from=args.validate_from,
                            stretch_minutes=round(60 * args.stretch_hours), name=args.name, loss=args.loss,
                            f_scale_k=args.f_scale_k, exclude=exclude,
                            fix_non_identifiable=not args.keep_non_identifiable, bootstrap=args.bootstrap,
                            bootstrap_refit=args.bootstrap_refit, seed=args.seed, band=_band(args.band))
    print(f"calibrated {args.data} in {time.perf_counter() - began:.0f} s (fit {report['fit']['seconds']:.0f} s, "
          f"{report['fit']['nfev']} evaluations, rmse {report['fit']['rmse_k']:.3f} K on "
          f"{report['fit']['segment_minutes'] // 60} h stretches, loss {report['fit']['loss']})")
    if report["fit"]["status"] == 0:  # scipy's least_squares: the evaluation cap, not a tolerance, ended the fit
        print(f"  NOT CONVERGED: the fit stopped at its cap of {report['fit']['nfev']} evaluations "
              f"({report['fit']['message']}); its values and errors are those of an unfinished fit")
    structure = report["structure"]
    if structure is not None:
        for mode, entry in structure["candidates"].items():
            meter_note = {"with": ", with the load meter", "without": ", without the load meter"}.get(
                entry.get("load_meter"), "")
            print(f"  structure {mode:20s} validation rmse {entry['validation_rmse_k']:.3f} K "
                  f"({entry['validation_minutes']} min of {len(structure['validation_days'])} days{meter_note})"
                  f"{'   <- chosen' if mode == structure['chosen'] else ''}")
    meter = report["load_meter"]
    if meter is not None:
        for option, entry in meter["candidates"].items():
            print(f"  load meter {option:19s} validation rmse {entry['validation_rmse_k']:.3f} K ({meter['structure']})"
                  f"{'   <- chosen' if option == meter['chosen'] else ''}")
    boot = report["bootstrap"]
    inflation = f"AR(1) x{report['std_inflation'] or float('inf'):.2f}"
    print(f"  {'field':24s} {'value':>10s}   std error" + (
        f" (the larger of the covariance's, {inflation}, and the bootstrap's over days, {boot['n_resamples']} "
        "resamples)" if boot else f" ({inflation})"))

    def number(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.2g}"

    for field, entry in report["fitted"].items():
        note = "" if entry["identifiable"] else f"   NOT identifiable: {entry['why_not']}"
        sources = (f"   (covariance {number(entry['std_error_covariance'])}, bootstrap "
                   f"{number(entry['std_error_bootstrap'])})") if boot else ""
        print(f"  {field:24s} {entry['value']:10.4g} ± {number(entry['std_error']):7s}{sources}  "
              f"(start {entry['initial']:.4g}){note}")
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
        share = exclusion["rule"]["neighbour_share"]
        print(f"exclude auto: a day's rmse above {limits['rmse_k']:.3f} K or |bias| above {limits['abs_bias_k']:.3f} K, "
              f"next to a flagged day with a bias of the same sign above {share:.0%} of those "
              f"({exclusion['rule']['refits']} refit(s), "
              f"{'converged' if exclusion['rule']['converged'] else 'not converged: the last refit changed the flags'})")
        for span in exclusion["intervals"]:
            if span["why"] == STUCK_WHY:
                print(f"  stuck sensor: T_b held at {span['value_c']:.2f} °C for {span['minutes']} min from "
                      f"{span['from'][:16]} ({span['part'].replace('_', '-')})")
    print(f"excluded {len(exclusion['days'])} day(s) ({exclusion['excluded_train_minutes']} training minutes)"
          + (": " + ", ".join(exclusion["days"]) if exclusion["days"] else ""))
    band = report["band"]
    print(f"band of T_b: {band['basin_temp_min_c']:g} to {band['basin_temp_max_c']:g} °C ({band['from']}"
          + ("; set it with --band MIN,MAX" if band["from"] != "given" else "") + ")")
    for part in ("train", "held_out"):
        mae = report[f"mae_{part}"]
        hour, day = (f"{mae[key]:.3f} K" if mae[key] is not None else "n/a" for key in ("mae_60min_k", "mae_1440min_k"))
        print(f"free-run MAE, {part.replace('_', '-')} ({mae['runs']} runs of 24 h, {mae['segments']} segment(s)): "
              f"1 h {hour}, 24 h {day}, segment {mae['mae_segment_k']:.3f} K")
    print(f"wrote preset.json, calibration.json, excluded_days.json, residual_days.csv, residual_segments.csv, "
          f"held_out.csv and calibration.png to {args.out}")
    return 0


def _band(text: str | None) -> tuple[float, float] | None:
    """--band MIN,MAX [°C]; ValueError naming the option."""
    if text is None:
        return None
    from surrogates.calibration import check_band

    parts = text.split(",")
    try:
        values = [float(part) for part in parts]
    except ValueError:
        raise ValueError(f"--band must be MIN,MAX in °C (e.g. 12,32), got {text!r}") from None
    return check_band(values, "--band")


def add_calibrate_command(commands: argparse._SubParsersAction) -> None:
    """The ``calibrate`` subcommand (a tower preset fitted to a plant's log by free-run error)."""
    calibrate = commands.add_parser("calibrate", help="fit a tower preset to a plant's log by free-run error "
                                                      "(preset.json for every env, simulate and training)")
    calibrate.add_argument("--data", required=True, help="dataset with segments (coolingtower import-log)")
    calibrate.add_argument("--rated-fan-kw", type=float, required=True, help="each fan's rated electric power [kW]")
    calibrate.add_argument("--design-load-kw", type=float, default=None,
                           help="design heat load [kW] (default: the log's 99th percentile)")
    calibrate.add_argument("--water-flow-kg-s", type=float, default=None,
                           help="circulating water flow [kg/s] (default: design load / (c_w x 5.6 K))")
    calibrate.add_argument("--heat-rejection", default="effectiveness_ntu",
                           choices=["effectiveness_ntu", "saturated_hot_water", "merkel", "auto"],
                           help="the structure (merkel: the counterflow Merkel fill integrated over its "
                                "height); auto: each of --structures fitted, the best on every 4th training day "
                                "kept (default effectiveness_ntu)")
    calibrate.add_argument("--structures", default="effectiveness_ntu,saturated_hot_water", metavar="A,B[,C]",
                           help="the candidates of --heat-rejection auto (default effectiveness_ntu,"
                                "saturated_hot_water; add merkel to fit it too, at ~7x the time)")
    calibrate.add_argument("--fit-load", nargs="?", const="yes", default="no", choices=("yes", "no", "auto"),
                           help="also fit a scale and offset of the load meter (the preset's load_scale and "
                                "load_offset_w, which the plant's envs and models apply to its logged load); auto: "
                                "only when it predicts the validation days 10%% better (default no; the flag alone: yes)")
    calibrate.add_argument("--sensor-lag", nargs="?", const="lag", default="none", choices=("none", "lag", "delay_lag"),
                           help="also fit the basin sensor's first-order lag [min] (a sensor in the supply line or a "
                                "thermowell; reported, not part of the preset): lag (the flag alone) folds a transport "
                                "delay into the lag, which 5-minute samples cannot tell apart; delay_lag fits both "
                                "(default none)")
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
                           help="leave days out of the fit, listed in excluded_days.json: 'auto' (a stuck sensor's "
                                "spans and the days the structure cannot explain, surrogates/exclusion.py) or "
                                "FROM..TO (dates or datetimes; a date TO is the end of that day); repeatable")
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
    calibrate.add_argument("--band", default=None, metavar="MIN,MAX",
                           help="the preset's band of T_b [°C] (the reward's comfort band and the SoC's reference); "
                                "default: proposed from the log, its measured T_b's 0.5-99.5 %% range on the fitted "
                                "rows rounded outward to 0.5 K (calibrate prints which)")
    calibrate.add_argument("--out", required=True, help="output directory")
    calibrate.set_defaults(handler=_calibrate)


COMMANDS: dict[str, Callable[[argparse._SubParsersAction], None]] = {
    "train-surrogate": add_train_surrogate_command,
    "predict": add_predict_command,
    "calibrate": add_calibrate_command,
    "study": add_study_command,
}
"""The surrogates' subcommands: name -> the function that adds it to ``ArgumentParser.add_subparsers()``."""

