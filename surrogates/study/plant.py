"""The paper's question on a plant's log (issue 27): walk-forward folds over the log's time.

    coolingtower study --data data/plant.parquet --preset runs/plant/calibration/preset.json --out runs/plant/study

The simulated study (:mod:`surrogates.study.grid`) validates against a noise-free truth that the
physics residual's own equations made. A log has neither: its T_b is a measurement, and the tower
behind it follows the equations only approximately. This study asks the same question of it.

Folds, by days of the log's time (:class:`FoldPlan`): day 0 is the midnight before the first row.
Fold f trains on the rows of days [f V, f V + D) and validates on the rows of days
[f V + D, f V + D + V) (D = ``train_days``, V = ``validate_days``): the training window slides by the
validation length, so the validation windows tile the end of the log and no minute is validated
twice. Training and validation rows of a fold never share a minute; the rows before a fold's training
window are not used by it. Gaps stay gaps: training windows lie inside segments, and the validation
is the shared free-run protocol of :mod:`surrogates.held_out` on the fold's validation rows (24-h runs
every 6 h from 60 measured minutes, each inside one segment, MAE over the first hour and the 24 h;
one free run per held-out segment piece from its first 60 minutes to its end), the same numbers that
``train-surrogate``'s held-out report gives. A plan the log cannot hold (more folds than its days, a
fold whose validation holds no 24-h run, a training window without one training window's minutes)
is a ValueError before anything is trained.

Models (:data:`MODELS`): the paper's five (NN, LSTM, PhyNN, PhyLSTM_WOF, PhyLSTM_WF), the Hybrid
(:mod:`surrogates.hybrid`, trained in free run), PhyLSTM_WF trained in free run (``phylstm_wf_free_run``), GreyBox (the calibrated white box: the calibration's
unknowns refitted around the preset on the fold's training rows, built by
:func:`surrogates.workflows.fit_model` as ``train-surrogate --preset`` builds it) and the two
baselines persistence and static regression (:mod:`surrogates.baselines`, fitted on the same rows).
The networks take the input set ``weather_load`` (the weather and the process load: a plant's load
moves); an input set without the load is refused on a log whose load moves. The physics residual and
GreyBox use the given preset (a calibration's ``preset.json``) or the log's ``preset_fields``. A
calibration's preset file carries its excluded days (:func:`surrogates.exclusion.preset_exclusions`): their
rows are dropped from the log before the folds are planned, so no fold trains or validates on them
(``plan.json`` lists the spans).

Each job (model, fold) is one JSON in ``<out_dir>/jobs/``, written when it ends; a rerun computes only
the missing ones (the runner and its workers are those of :mod:`coolingtower_env.utils.jobs`). The first run
writes ``plan.json`` (the data's fingerprint, the folds, the preset, the input set and the budgets);
a rerun with anything else is a ValueError. :func:`run_plant_study` writes ``results.csv`` (one row per
model, fold and horizon) and ``results_by_budget.csv`` (the same errors after the halves of the
L-BFGS budget, from the one run of each job).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coolingtower_env.utils.checks import check_int
from coolingtower_env.data.columns import PROCESS_HEAT_COLUMN, SEGMENT_COLUMN

from coolingtower_env.data.format import load_dataset, segment_bounds
from coolingtower_env.utils.files import atomic_write, atomic_write_text
from coolingtower_env.utils.jobs import read_result, run_jobs, store_results
from coolingtower_env.tower.presets import TowerPreset, preset_from_fields, preset_to_fields
from surrogates.baselines import BASELINES, Persistence, StaticRegression
from surrogates.exclusion import drop_excluded, preset_exclusions
from surrogates.features import check_input_set, uses_load
from surrogates.held_out import EVERY_MINUTES, HISTORY_MINUTES, PROTOCOL, RUN_MINUTES, held_out_errors
from surrogates.models import HISTORY_MINUTES as WARMUP_MINUTES
from surrogates.segments import describe, free_run_starts
from surrogates.study.grid import FREE_RUN_MODEL, lbfgs_ladder, study_kind
from surrogates.study.grid import MODELS as TRAINED_MODELS
from surrogates.training import TrainingConfig
from surrogates.workflows import fit_model, physics_preset

__all__ = ["FREE_RUN_CONFIG", "FoldPlan", "HORIZONS", "INPUT_SET", "MODELS", "PLANT_CONFIG", "PlantJob",
           "QUICK_CONFIG", "QUICK_FREE_RUN_CONFIG", "compute_plant_job", "plan_folds", "run_plant_study"]

MINUTES_PER_DAY = 1440
INPUT_SET = "weather_load"
MODELS = (*TRAINED_MODELS, "hybrid", *BASELINES)
FREE_RUN_MODELS = (FREE_RUN_MODEL, "hybrid")
"""The models trained with :data:`FREE_RUN_CONFIG`: PhyLSTM_WF in free run and the Hybrid (its recipe)."""
"""Study models: the trained ones of the simulated study (:data:`surrogates.study.grid.MODELS`), the Hybrid and the
baselines."""
HORIZONS = ("1 h", "24 h", "segment")
"""The protocol's three errors, as the ``horizon`` column of ``results.csv`` names them."""
_ERROR_KEYS = {"1 h": "mae_60min_k", "24 h": "mae_1440min_k", "segment": "mae_segment_k"}
TRAIN_DAYS = 42
VALIDATE_DAYS = 10
RESULT_COLUMNS = ("model", "fold", "horizon", "mae_k", "training_s")
LADDER_COLUMNS = ("model", "fold", "lbfgs_evaluations", "horizon", "mae_k")


def _plant_config(max_evaluations: int, **fields: Any) -> TrainingConfig:
    return TrainingConfig(lbfgs_max_evaluations=max_evaluations, progress=False,
                          lbfgs_snapshot_evaluations=lbfgs_ladder(max_evaluations), **fields)


PLANT_CONFIG = _plant_config(500, adam_iterations=500, adam_plateau_window=50, adam_plateau_patience=4,
                             adam_plateau_min_improvement=0.005, batch_windows=128, lbfgs_windows=1024)
"""The budget of the trained models but the free-run PhyLSTM_WF."""
FREE_RUN_CONFIG = _plant_config(500, adam_iterations=500, batch_windows=128, lbfgs_windows=1024,
                                training_mode="free_run")
"""The budget of :data:`FREE_RUN_MODELS` (no plateau rule: its horizon curriculum raises the loss by design)."""
QUICK_CONFIG = _plant_config(4, adam_iterations=6, batch_windows=8, lbfgs_windows=8, segment_minutes=10)
QUICK_FREE_RUN_CONFIG = dataclasses.replace(QUICK_CONFIG, training_mode="free_run")
"""Tiny budgets for tests (``quick``): a pipeline check, not a result."""


@dataclasses.dataclass(frozen=True)
class FoldPlan:
    """Walk-forward folds by days (module docstring): ``train_days`` of training, then ``validate_days`` of
    validation, shifted by ``validate_days`` per fold; ``folds`` None: as many as the log holds."""

    train_days: int = TRAIN_DAYS
    validate_days: int = VALIDATE_DAYS
    folds: int | None = None

    def __post_init__(self) -> None:
        check_int("FoldPlan.train_days", self.train_days, 1)
        check_int("FoldPlan.validate_days", self.validate_days, 1)
        if self.folds is not None:
            check_int("FoldPlan.folds", self.folds, 1)


def _minute(value: np.datetime64) -> str:
    return str(np.datetime_as_string(np.datetime64(value, "m"), unit="m"))


def _span(frame: pd.DataFrame, rows: tuple[int, int]) -> str:
    times = frame["time"].to_numpy()
    return f"{_minute(times[rows[0]])} to {_minute(times[rows[1] - 1])}" if rows[1] > rows[0] else "no rows"


def plan_folds(frame: pd.DataFrame, plan: FoldPlan, min_training_minutes: int) -> list[dict[str, Any]]:
    """The folds of ``plan`` on ``frame`` (rows in time order, with or without segments), as dicts: ``fold``, the
    training and validation days (``train``, ``validation``: [from, to) as ISO minutes) and rows [start, stop).

    ValueError, naming the fold and its days: more folds than the log's days hold, a training part whose longest
    segment is shorter than ``min_training_minutes`` (one training window), a validation part without one 24-h run
    of the protocol (60 history minutes and 24 h inside one segment).
    """
    times = frame["time"].to_numpy().astype("datetime64[m]")
    day0 = times[0].astype("datetime64[D]")
    log_days = int((times[-1].astype("datetime64[D]") - day0) // np.timedelta64(1, "D")) + 1
    fitting = (log_days - plan.train_days - plan.validate_days) // plan.validate_days + 1
    wanted = fitting if plan.folds is None else plan.folds
    span = f"{_minute(times[0])} to {_minute(times[-1])}"
    if fitting < 1 or wanted > fitting:
        need = plan.train_days + plan.validate_days * max(wanted, 1)
        raise ValueError(f"the log spans {log_days} days ({span}); {max(wanted, 1)} fold(s) of {plan.train_days} "
                         f"training + {plan.validate_days} validation days, shifted by {plan.validate_days}, need "
                         f"{need} days (it holds {max(fitting, 0)} fold(s))")
    folds = []
    for fold in range(wanted):
        edges = [day0 + np.timedelta64(days, "D") for days in
                 (fold * plan.validate_days, fold * plan.validate_days + plan.train_days,
                  (fold + 1) * plan.validate_days + plan.train_days)]
        first, cut, stop = (int(np.searchsorted(times, edge.astype("datetime64[m]"))) for edge in edges)
        days = [_minute(edge) for edge in edges]
        train_bounds = segment_bounds(frame.iloc[first:cut])
        longest = int((train_bounds[:, 1] - train_bounds[:, 0]).max()) if cut > first else 0
        if longest < min_training_minutes:
            raise ValueError(f"fold {fold}: its training days {days[0]} to {days[1]} hold "
                             f"{describe(train_bounds) if cut > first else 'no rows'}, none of the "
                             f"{min_training_minutes} minutes of one training window")
        validation_bounds = segment_bounds(frame.iloc[cut:stop]) if stop > cut else np.zeros((0, 2), np.int64)
        if not free_run_starts(validation_bounds, HISTORY_MINUTES, RUN_MINUTES, EVERY_MINUTES).size:
            raise ValueError(f"fold {fold}: its validation days {days[1]} to {days[2]} hold "
                             f"{describe(validation_bounds)}, no stretch of {HISTORY_MINUTES} + {RUN_MINUTES} "
                             "minutes for one 24-h free run of the protocol; change --train-days or --validate-days")
        folds.append({"fold": fold, "train": days[:2], "validation": days[1:], "train_rows": [first, cut],
                      "validation_rows": [cut, stop], "train_span": _span(frame, (first, cut)),
                      "validation_span": _span(frame, (cut, stop))})
    return folds


@dataclasses.dataclass(frozen=True)
class PlantJob:
    """One training and validation: ``model`` (a name in :data:`MODELS`) on fold ``fold``."""

    model: str
    fold: int

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"PlantJob.model must be one of {MODELS}, got {self.model!r}")
        check_int("PlantJob.fold", self.fold, 0)

    @property
    def name(self) -> str:
        """File stem of the job's result JSON."""
        return f"{self.model}_fold{self.fold}"


def _rows(frame: pd.DataFrame, rows: list[int]) -> pd.DataFrame:
    part = frame.iloc[rows[0]:rows[1]].reset_index(drop=True)
    part.attrs["metadata"] = frame.attrs.get("metadata", {})
    return part


def _rounded(values: np.ndarray) -> list[float | None]:
    # a diverged free run may leave the floats; JSON has no inf or NaN
    return [round(float(v), 3) if math.isfinite(v) else None for v in values]


def _fit(job: PlantJob, train: pd.DataFrame, tower: TowerPreset, input_set: str, config: TrainingConfig
         ) -> tuple[Any, Any]:
    """(model, loss history or None) of ``job`` fitted on the fold's training rows."""
    if job.model == "persistence":
        return Persistence(), None
    if job.model == "static_regression":
        return StaticRegression.fit(train), None
    kind = study_kind(job.model).kind
    return fit_model(kind, train, tower, input_set, config, preset_given=True)


def _pieces(runs: pd.DataFrame) -> list[dict[str, Any]]:
    """The whole-segment runs of :func:`held_out_errors`' table as (segment, first minute, minutes) pieces."""
    grouped = runs.groupby(SEGMENT_COLUMN, sort=False)["time"]
    return [{"segment": int(segment), "first_minute": _minute(first), "minutes": int(count)}
            for (segment, first), count in zip(grouped.first().items(), grouped.size())]


def compute_plant_job(job: PlantJob, frame: pd.DataFrame, *, folds: list[dict[str, Any]], tower: TowerPreset,
                      input_set: str, configs: dict[str, TrainingConfig]) -> dict[str, Any]:
    """Fit ``job.model`` on its fold's training rows and run the protocol on its validation rows; writes nothing.

    Returns the protocol's errors (:func:`surrogates.held_out.held_out_errors`), those after each budget of the
    L-BFGS ladder, the whole-segment runs (measured and predicted T_b [°C], 0.001 K), training and prediction wall
    seconds, the loss summary and GreyBox's fit report.
    """
    fold = folds[job.fold]
    config = configs["free_run" if job.model in FREE_RUN_MODELS else "trained"]
    train, validation = _rows(frame, fold["train_rows"]), _rows(frame, fold["validation_rows"])
    began = time.perf_counter()
    model, history = _fit(job, train, tower, input_set, config)
    training_s = time.perf_counter() - began
    began = time.perf_counter()
    errors, runs = held_out_errors(model, validation)
    prediction_s = time.perf_counter() - began
    by_budget = {}
    if history is not None and history.lbfgs_snapshots:
        by_budget[str(config.lbfgs_max_evaluations)] = errors
        for budget, weights in history.lbfgs_snapshots.items():
            model.load_state_dict(weights)
            by_budget[str(budget)] = held_out_errors(model, validation)[0]
    return {
        **dataclasses.asdict(job), "train": fold["train"], "validation": fold["validation"],
        "errors": errors, "by_lbfgs_evaluations": by_budget, "training_s": training_s, "prediction_s": prediction_s,
        "training": None if history is None else history.summary(),
        "greybox": getattr(model, "fit_report", None),
        "segment_runs": {"pieces": _pieces(runs),
                         "measured_c": _rounded(runs["basin_temp_measured_c"].to_numpy()),
                         "predicted_c": _rounded(runs["basin_temp_predicted_c"].to_numpy())},
    }


def _fingerprint(frame: pd.DataFrame) -> dict[str, Any]:
    """What identifies the data: its span, its segments and a hash of its values."""
    digest = hashlib.sha256(np.ascontiguousarray(frame.drop(columns=["time"]).to_numpy(dtype=np.float64)).tobytes())
    times = frame["time"].to_numpy()
    return {"rows": len(frame), "first_minute": _minute(times[0]), "last_minute": _minute(times[-1]),
            "segments": len(segment_bounds(frame)), "sha256": digest.hexdigest()}


def _moving_load(frame: pd.DataFrame) -> bool:
    heat = frame[PROCESS_HEAT_COLUMN].to_numpy(dtype=np.float64)
    return bool(heat.size) and bool(np.ptp(heat) > 1e-9 * max(abs(float(heat[0])), 1.0))


def _tower(preset: Any, metadata: dict[str, Any], data: str | Path) -> tuple[TowerPreset, str]:
    if preset is None and not metadata.get("preset_fields"):
        raise ValueError(f"{data}: the study on a plant needs the plant's tower: give preset (--preset, e.g. a "
                         "calibration's preset.json); the data's metadata have no preset_fields")
    return physics_preset(preset, metadata)


def run_plant_study(out_dir: str | Path, data: str | Path, *, preset: Any = None, plan: FoldPlan = FoldPlan(),
                    input_set: str = INPUT_SET, models: Iterable[str] | None = None, quick: bool = False,
                    workers: int = 2, ray_address: str | None = None) -> pd.DataFrame:
    """Run the walk-forward study of the log ``data`` into ``out_dir`` (resumable) and return ``results.csv``'s table.

    ``preset``: the plant's tower (a name, preset file or TowerPreset; default the data's ``preset_fields``);
    ``plan``: the folds; ``input_set``: the networks' (module docstring); ``models``: a subset of :data:`MODELS`
    (default all); ``quick``: tiny budgets (:data:`QUICK_CONFIG`) for tests; ``workers`` and ``ray_address`` as
    :func:`surrogates.study.grid.run_study`. Everything is checked before a job runs.
    """
    check_int("workers", workers, 1)
    if not isinstance(plan, FoldPlan):
        raise TypeError(f"plan must be a FoldPlan, got {type(plan).__name__}")
    names = MODELS if models is None else tuple(models)
    unknown = sorted(set(names) - set(MODELS))
    if unknown or not names:
        raise ValueError(f"models must be a non-empty subset of {list(MODELS)}, got {list(names)}")
    check_input_set(input_set)
    excluded = [(first.isoformat(), last.isoformat()) for first, last in preset_exclusions(preset)]
    frame = _load_log(str(data), excluded)
    metadata = frame.attrs["metadata"]
    if _moving_load(frame) and not uses_load(input_set):
        raise ValueError(f"{data}: the load moves (process_heat_w {frame['process_heat_w'].min():.4g} to "
                         f"{frame['process_heat_w'].max():.4g} W) but input set {input_set!r} has no process heat: "
                         "its models cannot follow the load; use input set 'weather_load'")
    tower, tower_source = _tower(preset, metadata, data)
    configs = {"trained": QUICK_CONFIG, "free_run": QUICK_FREE_RUN_CONFIG} if quick else \
        {"trained": PLANT_CONFIG, "free_run": FREE_RUN_CONFIG}
    window = WARMUP_MINUTES + max(config.segment_minutes for config in configs.values())
    folds = plan_folds(frame, plan, window)
    record = {"data": _fingerprint(frame), "excluded": excluded, "plan": dataclasses.asdict(plan), "folds": folds,
              "preset": {"source": tower_source, "fields": preset_to_fields(tower)}, "input_set": input_set,
              "protocol": PROTOCOL,
              "configs": {name: json.loads(json.dumps(dataclasses.asdict(config))) for name, config in configs.items()}}
    out = Path(out_dir)
    _check_plan(out / "plan.json", record, data)
    jobs = [PlantJob(model, fold["fold"]) for fold in folds for model in names]
    results = {job: read_result(_job_path(out, job)) for job in jobs}
    todo = [job for job, result in results.items() if result is None]
    compute = functools.partial(_compute_with_frame, folds=folds, tower=tower, input_set=input_set, configs=configs)
    computed = run_jobs(compute, todo, workers=workers, ray_address=ray_address,
                        setup=functools.partial(_load_log, str(data), excluded))
    store_results(computed, results, functools.partial(_job_path, out), out, workers=workers,
                  ray_address=ray_address, label="plant study")
    table, ladder = _tables(list(results.values()))
    atomic_write({out / "results.csv": lambda temp: table.to_csv(temp, index=False),
                  out / "results_by_budget.csv": lambda temp: ladder.to_csv(temp, index=False)})
    return table


def _load_log(path: str, excluded: list[tuple[str, str]]) -> pd.DataFrame:
    """The log, without the rows of the ``excluded`` spans [from, to) (the calibration's, beside its preset)."""
    return drop_excluded(load_dataset(path), excluded)[0]


def _job_path(out: Path, job: PlantJob) -> Path:
    return out / "jobs" / f"{job.name}.json"


def _compute_with_frame(job: PlantJob, frame: pd.DataFrame, **kwargs: Any) -> dict[str, Any]:
    """:func:`compute_plant_job` in the argument order of :func:`coolingtower_env.utils.jobs.run_jobs`."""
    return compute_plant_job(job, frame, **kwargs)


def _check_plan(path: Path, record: dict[str, Any], data: str | Path) -> None:
    """Write ``plan.json`` on the first run; a rerun with other data, folds, preset or budgets is a ValueError
    (the data file may have moved: its path is kept, not compared)."""
    record = json.loads(json.dumps(record))
    if path.is_file():
        stored = json.loads(path.read_text(encoding="utf-8"))
        preset = stored.get("preset")
        if isinstance(preset, dict) and isinstance(preset.get("fields"), dict):
            # a plan written before a preset field existed holds the field's default
            fields = preset_from_fields(preset["fields"], source=str(path), complete=False)
            stored["preset"] = {**preset, "fields": preset_to_fields(fields)}
        changed = sorted(key for key in record if stored.get(key) != record[key])
        if changed:
            raise ValueError(f"{path}: this study directory was run with other {', '.join(changed)} than now; use "
                             "another out_dir")
        return
    atomic_write_text(path, json.dumps({**record, "data_path": str(data)}, indent=1))


def _error_rows(result: dict[str, Any], errors: dict[str, Any], **columns: Any) -> list[dict[str, Any]]:
    return [{"model": result["model"], "fold": result["fold"], **columns, "horizon": horizon,
             "mae_k": math.nan if errors[key] is None else errors[key]} for horizon, key in _ERROR_KEYS.items()]


def _tables(results: list[dict[str, Any]]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``results.csv`` and ``results_by_budget.csv`` of the job ``results``, in model order."""
    order = {model: index for index, model in enumerate(MODELS)}
    rows = [row for result in results for row in _error_rows(result, result["errors"], training_s=result["training_s"])]
    ladder = [row for result in results for budget, errors in result["by_lbfgs_evaluations"].items()
              for row in _error_rows(result, errors, lbfgs_evaluations=int(budget))]

    def tidy(records: list[dict[str, Any]], columns: tuple[str, ...]) -> pd.DataFrame:
        table = pd.DataFrame(records, columns=list(columns))
        keys = [column for column in ("model", "fold", "lbfgs_evaluations") if column in columns]
        return table.sort_values(keys, key=lambda c: c.map(order) if c.name == "model" else c, ignore_index=True,
                                 kind="stable")

    return tidy(rows, RESULT_COLUMNS), tidy(ladder, LADDER_COLUMNS)
