"""Train a surrogate and evaluate a checkpoint over dates (behind ``train-surrogate`` and ``predict``).

    coolingtower train-surrogate --model phylstm_wf --inputs weather --simulate --schedule rich \\
        --months 7 --out runs/phylstm_wf
    coolingtower predict --model runs/phylstm_wf/model.safetensors --start 2017-08-01 --days 5 --out runs/pred

Training data come from a dataset file (``--data``) or are simulated on the fly with the truth
(``--simulate``). The first ``months`` x 30 days train the model; when the data go on, the next
``validate_days`` (default 5) validate it in free run against the noise-free truth, under the
training schedule and under the other schedule (paper / rich) simulated for the same days.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coolingtower_env.datagen import SCHEDULES, generate_dataset, load_dataset
from coolingtower_env.files import atomic_write
from surrogates.checkpoint import load, save
from surrogates.greybox import GreyBox
from surrogates.metrics import HORIZONS_MIN, Evaluation, evaluate_on_frame
from surrogates.models import KINDS
from surrogates.training import TrainingConfig, fit

__all__ = ["MODEL_NAMES", "predict_period", "save_prediction_figure", "train_surrogate"]

MONTH_DAYS = 30
HISTORY_MINUTES = 60
MODEL_NAMES = {kind.lower(): kind for kind in KINDS} | {"greybox": "GreyBox"}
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


def train_surrogate(model_name: str, *, out_dir: str | Path, data: str | Path | None = None,
                    simulate: bool = False, schedule: str = "rich", months: float = 7.0,
                    start: str = "2017-01-01", data_seed: int = 0, input_set: str = "weather",
                    preset: str = "paper", validate_days: float = 5.0,
                    config: TrainingConfig = TrainingConfig()) -> dict[str, Any]:
    """Train ``model_name`` (a key of :data:`MODEL_NAMES`) and write it to ``out_dir``.

    Writes ``model.safetensors``, ``loss.csv`` (one row per optimiser step; not for GreyBox),
    ``validation_<schedule>.csv`` (per-minute free run) and ``summary.json`` (data, config,
    timings, validation MAE per horizon), all in one atomic write at the end: a failed run
    (bad data, an error in validation) writes nothing. Returns the summary.
    """
    if model_name not in MODEL_NAMES:
        raise ValueError(f"model must be one of {sorted(MODEL_NAMES)}, got {model_name!r}")
    if (data is None) == (not simulate):
        raise ValueError("give exactly one of data (a dataset file) and simulate=True")
    if not (isinstance(months, (int, float)) and months > 0):
        raise ValueError(f"months must be a positive number of 30-day months, got {months!r}")
    if not (isinstance(validate_days, (int, float)) and validate_days >= 0):
        raise ValueError(f"validate_days must be a number >= 0, got {validate_days!r}")
    train_rows = round(months * MONTH_DAYS * 1440)
    validate_minutes = round(validate_days * 1440)
    if simulate:
        frame = generate_dataset(schedule=schedule, days=(train_rows + validate_minutes) / 1440.0, seed=data_seed,
                                 preset=preset, start=start)
    else:
        frame = load_dataset(data)
        if len(frame) < train_rows:
            raise ValueError(f"{data}: {len(frame)} minutes of data, fewer than months={months} "
                             f"({train_rows} minutes)")
    validate_minutes = min(validate_minutes, len(frame) - train_rows)
    train_frame = frame.iloc[:train_rows].reset_index(drop=True)
    train_frame.attrs["metadata"] = frame.attrs["metadata"]

    began = time.perf_counter()
    kind = MODEL_NAMES[model_name]
    if kind == "GreyBox":
        model, history = GreyBox(train_frame.attrs["metadata"]["preset"]).fit(train_frame), None
    else:
        model, history = fit(kind, train_frame, input_set=input_set, config=config)
    training_s = time.perf_counter() - began

    # Every file goes into one atomic_write at the end: a run that fails (in validation, on a full
    # disk) leaves out_dir as it was, never a model without its summary or a loss.csv without a model.
    out = Path(out_dir)
    writers: dict[Path, Any] = {}
    summary: dict[str, Any] = {"model": kind, "input_set": None if kind == "GreyBox" else input_set,
                               "data": train_frame.attrs["metadata"] | {"train_minutes": train_rows},
                               "config": None if kind == "GreyBox" else dataclasses.asdict(config),
                               "training_seconds": training_s, "validation": {}}
    summary["data"].pop("preset_fields", None)
    if history is not None:
        summary["training"] = history.summary()
        losses = pd.DataFrame({"phase": history.phase, "loss": history.loss, "data_mse_k2": history.data_mse_k2,
                               "physics_mse_k2_per_min2": history.physics_mse_k2_per_min2})
        writers[out / "loss.csv"] = lambda temp: losses.to_csv(temp, index_label="step")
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


def save_prediction_figure(table: pd.DataFrame, path: str | Path, title: str) -> Path:
    """PNG of a :func:`predict_period` table: T_b truth vs free run, |error| and the fans."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    try:
        atomic_write({path: lambda temp: figure.savefig(temp, dpi=110, format="png")})
    finally:
        plt.close(figure)
    return path
