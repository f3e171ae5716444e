"""Train a surrogate and evaluate a checkpoint over dates (behind ``train-surrogate`` and ``predict``).

    coolingtower train-surrogate --model phylstm_wf --inputs weather --simulate --schedule rich \\
        --months 7 --out runs/phylstm_wf
    coolingtower predict --model runs/phylstm_wf/model.safetensors --start 2017-08-01 --days 5 --out runs/pred

Training data come from a dataset file (``--data``) or are simulated on the fly with the truth
(``--simulate``). The first ``months`` x 30 days train the model; when the data go on, the next
``validate_days`` (default 5) validate it in free run against the noise-free truth, under the
training schedule and under the other schedule (paper / rich) simulated for the same days.

Data with segments (a plant log from ``import-log``), or any data file with ``--validate-from``, are
held out by time instead (:mod:`surrogates.held_out`), and the held-out report puts the model next
to the baselines of :mod:`surrogates.baselines`:

    coolingtower train-surrogate --model phylstm_wf --data data/plant.parquet \
        --preset runs/plant/calibration/preset.json --out runs/plant/phylstm_wf
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coolingtower_env.utils.figures import pyplot, save_figure
from coolingtower_env.data.columns import SEGMENT_COLUMN

from coolingtower_env.data.format import load_dataset, segment_bounds

from coolingtower_env.data.generate import SCHEDULES, generate_dataset
from coolingtower_env.utils.files import atomic_write
from coolingtower_env.tower.presets import TowerPreset, get_preset
from surrogates.baselines import Persistence, StaticRegression
from surrogates.checkpoint import save
from surrogates.calibration import STRETCH_MINUTES
from surrogates.greybox import GreyBox, calibration_names
from surrogates.exclusion import EXCLUDED_FILE, drop_excluded, preset_exclusions
from surrogates.log_recipe import choose_on_validation, log_config
from surrogates.held_out import PROTOCOL, held_out_errors, split_by_time, with_segments
from surrogates.metrics import HORIZONS_MIN, Evaluation, evaluate_on_frame
from coolingtower_env.utils.checks import check_number
from coolingtower_env.tower.presets import preset_from_fields
from surrogates.registry import MODEL_NAMES, model_kind
from surrogates.training import TrainingConfig, fit

__all__ = ["MODEL_NAMES", "fit_model", "physics_preset", "predict_period", "save_prediction_figure",
           "train_surrogate"]

MONTH_DAYS = 30
HISTORY_MINUTES = 60
"""Model name (lower case, as on the command line) -> model kind."""


def _other_schedule(schedule: str) -> str:
    return "paper" if schedule == "rich" else "rich"


def predict_period(model: Any, *, start: Any, days: float, schedule: str = "paper", seed: int = 0,
                   preset: Any = None, weather: Any = None) -> tuple[Evaluation, pd.DataFrame]:
    """Free-run ``model`` over ``days`` from ``start`` against the truth driven by ``schedule``.

    The truth is simulated from 60 minutes before ``start`` (the model's history, noisy T_b)
    with fans drawn from ``schedule`` (seeded); returns the evaluation and a per-minute frame
    (time, fans, truth, prediction, absolute error).
    """
    tower = preset if preset is not None else getattr(model, "preset", "paper")
    first = np.datetime64(start, "m") - np.timedelta64(HISTORY_MINUTES, "m")
    frame = generate_dataset(schedule=schedule, days=days + HISTORY_MINUTES / 1440.0, seed=seed, preset=tower,
                             weather=weather, start=first)
    horizon = len(frame) - HISTORY_MINUTES
    evaluation = evaluate_on_frame(model, frame, [HISTORY_MINUTES], horizon, weather=weather, preset=tower,
                                   horizons_min=tuple(h for h in HORIZONS_MIN if h <= horizon) or (horizon,))
    rows = frame.iloc[HISTORY_MINUTES:]
    table = pd.DataFrame({"time": rows["time"].to_numpy(), "fan1_kw": rows["fan1_kw"].to_numpy(),
                          "fan2_kw": rows["fan2_kw"].to_numpy(), "basin_temp_truth_c": evaluation.truth_c[0],
                          "basin_temp_predicted_c": evaluation.predicted_c[0],
                          "abs_error_k": evaluation.abs_error_k[0]})
    return evaluation, table


def _validation_frames(frame: pd.DataFrame, train_rows: int, validate_minutes: int) -> dict[str, pd.DataFrame]:
    """The validation window under the training schedule (the frame's own continuation) and the other."""
    metadata = frame.attrs["metadata"]
    own = frame.iloc[train_rows - HISTORY_MINUTES: train_rows + validate_minutes].reset_index(drop=True)
    own.attrs["metadata"] = {**metadata, "start_index": metadata.get("start_index", 0) + train_rows - HISTORY_MINUTES}
    frames = {metadata.get("schedule", "data"): own}
    if metadata.get("schedule") in SCHEDULES:
        other = _other_schedule(metadata["schedule"])
        frames[other] = generate_dataset(schedule=other, days=(validate_minutes + HISTORY_MINUTES) / 1440.0,
                                         seed=int(metadata.get("seed", 0)), preset=metadata["preset"],
                                         weather=metadata.get("weather_source"), start=own["time"].iloc[0])
    return frames


def physics_preset(preset: str | Path | TowerPreset | None, metadata: dict[str, Any]) -> tuple[TowerPreset, str]:
    """(the physics residual's preset, where it came from): ``preset`` if given (name, preset file or
    TowerPreset), else the data's ``preset_fields``, else the paper tower."""
    if preset is not None:
        return get_preset(preset), f"given: {preset if isinstance(preset, (str, Path)) else get_preset(preset).name}"
    if metadata.get("preset_fields"):
        return preset_from_fields(metadata["preset_fields"], complete=False), "the data's metadata (preset_fields)"
    return get_preset("paper"), "default: the paper tower (neither a preset nor the data's metadata give one)"


def fit_model(kind: str, frame: pd.DataFrame, tower: TowerPreset, input_set: str, config: TrainingConfig,
              preset_given: bool, approach_map: dict[str, Any] | None = None) -> tuple[Any, Any]:
    """(trained model, loss history or None for GreyBox) on ``frame`` with the physics of ``tower``.

    The one place where ``train-surrogate`` and the plant study (:mod:`surrogates.study.plant`) build a model,
    GreyBox included, so that both fit the same white box. With a given preset (a plant's, e.g. a calibration's
    ``preset.json``) GreyBox is the calibrated form: the calibration's unknowns (:func:`calibration_names`) on
    its stretches, refitted around that preset on ``frame``; without one, the three default unknowns.
    ``approach_map``: the Hybrid's map already fitted on ``frame`` (:func:`surrogates.training.fit`)."""
    if model_kind(kind).learned:
        return fit(kind, frame, input_set=input_set, config=config, preset=tower, approach_map=approach_map)
    if not preset_given:
        return GreyBox(tower).fit(frame), None
    # the given preset overrides the data's on purpose: GreyBox's guard against a mix-up steps aside
    frame = frame.copy(deep=False)
    frame.attrs["metadata"] = {key: value for key, value in frame.attrs["metadata"].items() if key != "preset"}
    return GreyBox(tower, unknowns=calibration_names(tower)).fit(frame, segment_minutes=STRETCH_MINUTES), None


def train_surrogate(model_name: str, *, out_dir: str | Path, data: str | Path | None = None,
                    simulate: bool = False, schedule: str = "rich", months: float | None = None,
                    start: str = "2017-01-01", data_seed: int = 0, input_set: str = "weather",
                    preset: str | Path | TowerPreset | None = None, validate_days: float | None = None,
                    validate_from: Any = None, config: TrainingConfig = TrainingConfig(),
                    log_defaults: bool = False) -> dict[str, Any]:
    """Train ``model_name`` (a key of :data:`MODEL_NAMES`) and write it to ``out_dir``.

    Two ways to validate:

    - data without segments (and ``--simulate``): the first ``months`` (default 7) x 30 days train,
      the next ``validate_days`` (default 5) validate in free run (module docstring);
    - data with segments (a log), or any data with ``validate_from``: held out by time
      (:mod:`surrogates.held_out`): every row before ``validate_from`` (default: before the last
      segments, 20 % of the minutes) trains, windows inside segments; the held-out rows get the
      protocol's free runs, for the model and for the baselines (:mod:`surrogates.baselines`,
      the regression fitted on the training rows). ``months`` and ``validate_days`` do not apply.

    ``preset`` (a name, a preset file or a TowerPreset) is the tower of ``simulate`` and, when
    given, the physics of the residual (and GreyBox's structure) over the data's ``preset_fields``;
    the summary says which was used (``physics_preset``). ``log_defaults`` (``train-surrogate`` without a
    budget option): on data held out by time a learned model trains by the recipe of
    :mod:`surrogates.log_recipe` (free run, a 6-h horizon, the physics weight chosen on validation segments
    inside the training rows, the Hybrid's white box alone among the candidates; ``config`` gives only its seed,
    threads, device and progress), recorded in ``summary["log_recipe"]``. A calibration's preset file carries its
    excluded days (:func:`surrogates.exclusion.preset_exclusions`): on data held out by time their rows
    are dropped from the training and the held-out part (after the split, so that the held-out part is
    the calibration's), so no training window and no held-out run touches them (``summary["excluded"]``).

    Writes ``model.safetensors``, ``loss.csv`` (one row per optimiser step; not for GreyBox),
    ``validation_<schedule>.csv`` or ``validation_held_out.csv`` (per-minute free runs) and
    ``summary.json`` (data, config, timings, validation MAEs), all in one atomic write at the end: a
    failed run (bad data, an error in validation) writes nothing. Returns the summary.
    """
    if model_name not in MODEL_NAMES:
        raise ValueError(f"model must be one of {sorted(MODEL_NAMES)}, got {model_name!r}")
    if (data is None) == (not simulate):
        raise ValueError("give exactly one of data (a dataset file) and simulate=True")
    for name, value, positive in (("months", months, True), ("validate_days", validate_days, False)):
        if value is not None:
            check_number(name, value, positive=positive, minimum=None if positive else 0)
    if simulate:
        if validate_from is not None:
            raise ValueError("validate_from needs a data file (data=...): simulated data validate on the days after "
                             "training (validate_days)")
        frame = None
    else:
        frame = load_dataset(data)
    held_out = frame is not None and (SEGMENT_COLUMN in frame.columns or validate_from is not None)
    if held_out:
        given = [name for name, value in (("months", months), ("validate_days", validate_days)) if value is not None]
        if given:
            raise ValueError(f"{data}: {' and '.join(given)} do not apply to data held out by time (segments or "
                             "validate_from): every row before the held-out part trains")
        train_frame, held_frame = split_by_time(with_segments(frame), validate_from)
        # split first, then drop: the held-out part stays the calibration's (its split counts the whole segments)
        excluded = preset_exclusions(preset)
        (train_frame, train_dropped), (held_frame, held_dropped) = (drop_excluded(part, excluded)
                                                                    for part in (train_frame, held_frame))
        train_rows, validate_minutes = len(train_frame), 0
    else:
        months = 7.0 if months is None else months
        train_rows = round(months * MONTH_DAYS * 1440)
        validate_minutes = round((5.0 if validate_days is None else validate_days) * 1440)
        if frame is None:
            frame = generate_dataset(schedule=schedule, days=(train_rows + validate_minutes) / 1440.0,
                                     seed=data_seed, preset="paper" if preset is None else preset, start=start)
        elif len(frame) < train_rows:
            raise ValueError(f"{data}: {len(frame)} minutes of data, fewer than months={months} "
                             f"({train_rows} minutes)")
        validate_minutes = min(validate_minutes, len(frame) - train_rows)
        train_frame = frame.iloc[:train_rows].reset_index(drop=True)
        train_frame.attrs["metadata"] = frame.attrs["metadata"]
    tower, tower_source = physics_preset(preset, train_frame.attrs["metadata"])

    began = time.perf_counter()
    kind = MODEL_NAMES[model_name]
    recipe = None
    if log_defaults and held_out and model_kind(kind).learned:
        config = dataclasses.replace(log_config(kind), **{field: getattr(config, field) for field in
                                                          ("seed", "torch_threads", "device", "progress")})
        recipe = {"chosen_physics_weight": None, "rule": "no physics residual: trained once"}
        if model_kind(kind).model_class().physics_informed:
            config, recipe = choose_on_validation(kind, train_frame, tower, input_set, config)
    cross_validation = recipe.get("approach_map_cross_validation") if recipe else None  # its map: all these rows
    model, history = fit_model(kind, train_frame, tower, input_set, config, preset_given=preset is not None,
                               approach_map=cross_validation["fit"] if cross_validation else None)
    training_s = time.perf_counter() - began

    # Every file goes into one atomic_write at the end: a run that fails (in validation, on a full
    # disk) leaves out_dir as it was, never a model without its summary or a loss.csv without a model.
    out = Path(out_dir)
    writers: dict[Path, Any] = {}
    summary: dict[str, Any] = {"model": kind, "input_set": input_set if model_kind(kind).learned else None,
                               "data": train_frame.attrs["metadata"] | {"train_minutes": train_rows},
                               "physics_preset": {"name": tower.name, "source": tower_source},
                               "config": dataclasses.asdict(config) if model_kind(kind).learned else None,
                               "training_seconds": training_s, "validation": {}}
    if recipe is not None:
        summary["log_recipe"] = recipe
    if "approach_map" in getattr(model, "training_info", {}):
        summary["approach_map"] = model.training_info["approach_map"]
    summary["data"].pop("preset_fields", None)
    if held_out and excluded:
        summary["excluded"] = {"file": str(Path(preset).with_name(EXCLUDED_FILE)), "intervals": len(excluded),
                               "train_minutes_dropped": train_dropped, "held_out_minutes_dropped": held_dropped}
    if history is not None:
        summary["training"] = history.summary()
        losses = pd.DataFrame({"phase": history.phase, "loss": history.loss, "data_mse_k2": history.data_mse_k2,
                               "physics_mse_k2_per_min2": history.physics_mse_k2_per_min2})
        writers[out / "loss.csv"] = lambda temp: losses.to_csv(temp, index_label="step")
    if held_out:
        summary["held_out"], table = _held_out_report(kind, model, train_frame, held_frame)
        writers[out / "validation_held_out.csv"] = lambda temp: table.to_csv(temp, index=False)
    if validate_minutes >= 1:
        for name, window in _validation_frames(frame, train_rows, validate_minutes).items():
            evaluation = evaluate_on_frame(model, window, [HISTORY_MINUTES], validate_minutes,
                                           horizons_min=tuple(h for h in HORIZONS_MIN if h <= validate_minutes))
            summary["validation"][name] = evaluation.summary()
            rows = window.iloc[HISTORY_MINUTES:]
            table = pd.DataFrame({"time": rows["time"].to_numpy(), "basin_temp_truth_c": evaluation.truth_c[0],
                                  "basin_temp_predicted_c": evaluation.predicted_c[0]})
            writers[out / f"validation_{name}.csv"] = lambda temp, t=table: t.to_csv(temp, index=False)
    text = json.dumps(summary, indent=2, default=str)
    writers[out / "model.safetensors"] = lambda temp: save(model, temp)
    writers[out / "summary.json"] = lambda temp: temp.write_text(text, encoding="utf-8")
    atomic_write(writers)
    return summary


def _held_out_report(kind: str, model: Any, train_frame: pd.DataFrame, held_frame: pd.DataFrame
                     ) -> tuple[dict[str, Any], pd.DataFrame]:
    """The held-out part and the protocol's errors of the model and of the baselines (fitted on
    ``train_frame``), and the per-minute whole-segment runs of all of them."""
    candidates = {kind: model, "persistence": Persistence(), "static_regression": StaticRegression.fit(train_frame)}
    errors, table = {}, None
    for name, candidate in candidates.items():
        errors[name], runs = held_out_errors(candidate, held_frame)
        if table is None:
            table = runs.rename(columns={"basin_temp_predicted_c": f"{name}_c"})
        else:
            table[f"{name}_c"] = runs["basin_temp_predicted_c"].to_numpy()
    bounds = segment_bounds(held_frame)
    time_column = held_frame["time"].to_numpy()
    report = {"from": str(np.datetime_as_string(time_column[0], unit="m")),
              "to": str(np.datetime_as_string(time_column[-1], unit="m")), "minutes": len(held_frame),
              "segments": [int(held_frame[SEGMENT_COLUMN].iloc[first]) for first, _ in bounds],
              "protocol": PROTOCOL, "errors": errors}
    return report, table


def save_prediction_figure(table: pd.DataFrame, path: str | Path, title: str) -> Path:
    """PNG of a :func:`predict_period` table: T_b truth vs free run, |error| and the fans."""
    plt = pyplot()

    figure, (ax_temp, ax_error, ax_fan) = plt.subplots(3, 1, figsize=(10, 7), sharex=True,
                                                       gridspec_kw={"height_ratios": [3, 1, 1]})
    ax_temp.plot(table["time"], table["basin_temp_truth_c"], lw=1.2, label="truth")
    ax_temp.plot(table["time"], table["basin_temp_predicted_c"], lw=1.0, ls="--", label="model (free run)")
    ax_temp.set_ylabel("T_b [°C]")
    ax_temp.legend(loc="upper left")
    ax_temp.set_title(title)
    ax_error.plot(table["time"], table["abs_error_k"], lw=0.8, color="tab:red")
    ax_error.set_ylabel("|error| [K]")
    ax_fan.step(table["time"], table["fan1_kw"], where="post", lw=0.8, label="fan 1")
    ax_fan.step(table["time"], table["fan2_kw"], where="post", lw=0.8, label="fan 2")
    ax_fan.set_ylabel("fan [kW]")
    ax_fan.legend(loc="upper left", fontsize=8)
    for axis in (ax_temp, ax_error, ax_fan):
        axis.grid(alpha=0.3)
    figure.autofmt_xdate()
    figure.tight_layout()
    path = Path(path)
    save_figure(figure, path)
    return path
