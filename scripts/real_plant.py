"""The whole plant path of issues 27 and 38, top to bottom, on the faulty synthetic plant: docs/real_plant/.

    python scripts/real_plant.py --work runs/real_plant --docs docs/real_plant --workers 2

Per plant (the faulty one, ``synthetic-plant --faults default --seed 0``; a second faulty seed, 3, that
nothing was tuned on; and the clean plant of issue 27, ``--faults none``, as a row), each stage a
``coolingtower`` command (called in-process through ``coolingtower.cli.main``), timed:

1. ``synthetic-plant``: a ~2 MW tower's BMS log (92 days, gaps, 0.1 K noise) and its hidden truth;
2. ``import-log``: the log into a dataset with segments;
3. ``calibrate --exclude auto --heat-rejection auto --fit-load auto --sensor-lag lag --loss soft_l1`` from the
   nameplate (11 kW fans, 85 kg/s; the sensor's lag fitted, as for any sensor in the supply line): the flagged
   days against the truth's fault days, the fitted values against the plant's preset (the load meter's scale
   against 1 / (1 + the ``load_meter`` fault's error), the sensor's lag against the fault's delay plus lag);
4. ``train-surrogate`` of PhyLSTM_WF, the Hybrid and the plain LSTM on weather_load with the calibrated preset
   and the defaults on a log (:mod:`surrogates.log_recipe`: free run, a 6-h horizon, the physics weight chosen
   on validation rows inside the training rows, the Hybrid's white box alone among the candidates), held out by
   time (the last segment), the calibration's excluded days left out of the windows and of the held-out runs;
   the calibrated white box (the preset's RK4, as the Hybrid's physics) on the same held-out rows; persistence
   and the static regression.

And on the first plant's pair (the calibrated white box as the truth, its PhyLSTM_WF as the surrogate), once that
PhyLSTM_WF is trained: ``benchmark --quick --algorithms ppo`` and ``closed-loop --quick`` (``--no-pair`` skips them).

The stages form a graph (a plant's models need its calibration, the pair its PhyLSTM_WF): ``--workers 2`` runs it in
two processes (each on one thread, as on a machine of 2 cores), each stage as soon as what it needs is done and a
worker is free, the longest kinds first (:data:`RANKS`).

The work directory holds the data and every run (large); ``--docs`` gets the small results: ``report.md``
(every number against the issue's targets, the wall times), ``results.json``, CSV tables and figures.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import time
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

import pandas as pd
import torch

from agents.kpi import markdown_table  # noqa: E402
from coolingtower.cli import main as coolingtower  # noqa: E402
from coolingtower_env.data.format import load_dataset  # noqa: E402
from coolingtower_env.utils.figures import pyplot  # noqa: E402
from coolingtower_env.utils.files import atomic_write, atomic_write_text  # noqa: E402
from coolingtower_env.plant.faults import SENSOR_DELAY_MIN, fault_days  # noqa: E402
from coolingtower_env.tower.presets import PRESETS, TowerPreset, load_preset  # noqa: E402
from surrogates.exclusion import MIN_JUDGED_MINUTES, drop_excluded, preset_exclusions  # noqa: E402
from surrogates.greybox import GreyBox  # noqa: E402
from surrogates.held_out import held_out_errors, split_by_time  # noqa: E402

HORIZON_NAMES = {"mae_60min_k": "1 h", "mae_1440min_k": "24 h", "mae_segment_k": "segment"}
PARAMETER_TOLERANCE = 0.10
"""Issue 38: every identifiable parameter within 10 % of its truth equivalent."""
BASELINES = ("persistence", "static_regression")
RATED_FAN_KW = 11.0
WATER_FLOW_KG_S = 85.0
"""The plant's nameplate, what its owner would give: the fans' rated power and the pump's water flow."""


MODE_FIELDS = {"saturated_hot_water": ("range_k",), "effectiveness_ntu": ("ntu_c", "ntu_n"), "merkel": ("ntu_c", "ntu_n")}
"""The preset fields only one heat-rejection structure has."""
FAULT_FIELDS = {"cells": ("fan2_flow_ratio",)}
"""The fitted fields a plant fault leaves without a truth equivalent: unequal fills are not unequal air."""


def run(*args: str) -> None:
    """One ``coolingtower`` command; a failure stops the script."""
    if coolingtower(list(args)) != 0:
        raise SystemExit(f"coolingtower {' '.join(args)} failed")


def truth_preset(truth: pd.DataFrame) -> TowerPreset:
    """The synthetic plant's preset with the load meter a calibration would find for its ``load_meter`` fault (the
    log's load reads 1 + error times the true one: ``load_scale`` 1 / (1 + error)); a truth.parquet's frame."""
    error = truth.attrs["metadata"].get("faults", {}).get("sizes", {}).get("load_meter", 0.0)
    return PRESETS["synthetic_plant"].replace(load_scale=1.0 / (1.0 + error))


def truth_values(truth: pd.DataFrame, delay_fitted: bool = False) -> dict[str, float]:
    """The truths of a truth.parquet's frame that its preset does not hold: the fouling's rate (its ``fouling``
    fault's size, 0 without it); the sensor's lag [min] (its ``sensor_lag`` fault's time constant, plus the fault's
    transport delay unless ``delay_fitted``: one lag stands for both; 0 without it) and delay; and NaN for the
    fields its faults leave without an equivalent (:data:`FAULT_FIELDS`)."""
    sizes = truth.attrs["metadata"].get("faults", {}).get("sizes", {})
    delay = float(SENSOR_DELAY_MIN) if "sensor_lag" in sizes else 0.0
    lag = float(sizes.get("sensor_lag", 0.0)) + (0.0 if delay_fitted else delay)
    return {"fouling_per_30d": float(sizes.get("fouling", 0.0)), "sensor_lag_min": lag, "sensor_delay_min": delay,
            **{field: float("nan") for fault, fields in FAULT_FIELDS.items() if fault in sizes for field in fields}}


def with_truth(table: pd.DataFrame) -> pd.DataFrame:
    """The identifiable rows of a :func:`calibration_vs_truth` table that have a truth equivalent: what the 10 % and
    the coverage targets count (issue 38: "where one exists")."""
    return table[table["identifiable"].astype(bool) & table["true"].notna()]


def calibration_vs_truth(fitted: dict[str, dict[str, Any]], truth: TowerPreset,
                         design_load_w: float | None = None, values: dict[str, float] | None = None) -> pd.DataFrame:
    """One row per fitted field of a calibration.json's ``fitted``: value, standard error, the true value and the
    relative error, identifiability, and whether it meets the 10 % target. The true value is ``values``' (from
    :func:`truth_values`) where it has one, else the preset ``truth``'s. A field of the other heat-rejection
    structure than the truth's (the range of a saturated fit of an e-NTU plant, NTU c and n of the reverse), or NaN
    in ``values``, has no truth equivalent: NaN, and never within; nor has a truth of 0 a relative error. The load
    meter's offset (true 0) is relative to the calibration's ``design_load_w`` [W]."""
    other = {field for fields in MODE_FIELDS.values() for field in fields} - set(MODE_FIELDS[truth.heat_rejection])
    values = values or {}
    rows = []
    for field, entry in fitted.items():
        true = (float("nan") if field in other else
                float(values[field]) if field in values else float(getattr(truth, field)))
        if field == "load_offset_w":
            error = (entry["value"] - true) / design_load_w if design_load_w else float("nan")
        else:
            error = entry["value"] / true - 1.0 if true else float("nan")
        rows.append({"field": field, "calibrated": entry["value"], "std_error": entry["std_error"],
                     "start": entry["initial"], "true": true, "relative_error": error,
                     "identifiable": entry["identifiable"],
                     "within_10_percent": abs(error) <= PARAMETER_TOLERANCE})
    return pd.DataFrame(rows)


def held_out_table(errors: dict[str, dict[str, Any]]) -> pd.DataFrame:
    """Models (rows) by horizon (columns, [K]) from the protocol's error dicts (name -> errors)."""
    return pd.DataFrame({name: {HORIZON_NAMES[key]: value[key] for key in HORIZON_NAMES}
                         for name, value in errors.items()}).T


def benchmark_totals(results: pd.DataFrame) -> pd.DataFrame:
    """Per controller (and train env) of a benchmark's results.csv: the KPIs summed over its days; ``attrs``
    hold the days."""
    label = results["controller"] + results["train_env"].map(lambda env: f" ({env})", na_action="ignore").fillna("")
    totals = results.assign(label=label).groupby("label", sort=False)[
        ["reward_sum", "cost_eur", "violation_kh", "fan_energy_mwh"]].sum()
    totals.index.name = "controller (train env)"
    totals.attrs["days"] = sorted(results["day"].unique())
    return totals


def cell(value: Any) -> str:
    """A table cell: numbers to 4 significant digits, the rest as written."""
    if isinstance(value, float):
        return "n/a" if not math.isfinite(value) else f"{value:.4g}"
    return str(value)


def held_out_figure(runs: dict[str, pd.DataFrame], title: str, zoom_days: float = 3.0):
    """A figure of the held-out segments' measured T_b and each model's whole-segment free run (name -> a table
    with ``time``, ``basin_temp_measured_c`` and ``predicted_c``): all of it (models only, every 5th minute),
    its first ``zoom_days`` (with the baselines), and each one's MAE per day."""
    plt = pyplot()
    figure, (whole, zoom, daily) = plt.subplots(3, 1, figsize=(12, 10), gridspec_kw={"height_ratios": [2, 2, 1.3]})
    first = next(iter(runs.values()))
    time, measured = first["time"], first["basin_temp_measured_c"]
    shown = time < time.iloc[0] + pd.Timedelta(days=zoom_days)
    for axis, rows in ((whole, slice(None, None, 5)), (zoom, shown)):
        axis.plot(time[rows], measured[rows], lw=1.6, color="0.75", label="measured")
    colours = dict(zip(runs, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for name, table in runs.items():
        error = table["predicted_c"] - table["basin_temp_measured_c"]
        style = {"lw": 0.8, "color": colours[name], "label": f"{name} (MAE {error.abs().mean():.3f} K)"}
        if name not in BASELINES:
            whole.plot(table["time"][::5], table["predicted_c"][::5], **style)
        zoom.plot(table["time"][shown], table["predicted_c"][shown], **style)
        per_day = error.abs().groupby(table["time"].dt.floor("D")).mean()
        daily.step(per_day.index, per_day.to_numpy(), where="post", lw=0.9, color=colours[name], label=name)
    whole.set_title(title, fontsize=10)
    zoom.set_title(f"the first {zoom_days:g} days, with the baselines", fontsize=9)
    for axis in (whole, zoom):
        axis.set_ylabel("T_b [°C]")
    daily.set_yscale("log")
    daily.set_ylabel("MAE per day [K]")
    for axis in (whole, zoom, daily):
        axis.grid(alpha=0.3)
        axis.legend(loc="upper right", fontsize=7)
    figure.tight_layout()
    return figure


MODELS = ("phylstm_wf", "hybrid", "lstm")
"""The trained models of every plant (train-surrogate's names), on weather_load with the defaults on a log."""
MODEL_LABELS = {"GreyBox": "calibrated white box", "PhyLSTM_WF": "PhyLSTM_WF on its preset", "Hybrid": "Hybrid",
                "LSTM": "LSTM (same inputs and budget)", "persistence": "persistence",
                "static_regression": "static regression"}
FLAG_TARGETS = {"fault_days_flagged": 0.90, "clean_days_flagged": 0.05}
"""Issue 38: at least 90 % of the regime/sensor-fault days flagged, at most 5 % of the clean days."""
BEST_24H_TARGET_K = 0.20
"""Issue 38: the best physics-informed model (PhyLSTM_WF or the Hybrid) <= 0.20 K at 24 h, faulty plant."""
CALIBRATE = ("--rated-fan-kw", str(RATED_FAN_KW), "--water-flow-kg-s", str(WATER_FLOW_KG_S), "--exclude", "auto",
             "--heat-rejection", "auto", "--fit-load", "auto", "--sensor-lag", "lag", "--loss", "soft_l1")


class Stages:
    """Timed stages, each a ``coolingtower`` command; with ``resume`` a stage whose output exists and whose time is
    in ``kept`` is kept, with ``only_done`` nothing runs. ``wall_s`` holds the times, ``ran`` the stages run."""

    def __init__(self, kept: dict[str, float], resume: bool, only_done: bool):
        self.kept, self.resume, self.only_done = kept, resume, only_done
        self.wall_s: dict[str, float] = {}
        self.ran: list[str] = []

    def __call__(self, stage: str, output: Path, *command: Any) -> None:
        """Run a stage (``output``: what it writes last), or with --resume keep an earlier run's. ``command``: its
        arguments, or one callable that builds them when the stage runs."""
        if self.resume and output.exists() and stage in self.kept:
            self.wall_s[stage] = self.kept[stage]
            print(f"== {stage}: kept ({self.kept[stage]:.0f} s when it ran)", flush=True)
            return
        if self.only_done:
            print(f"== {stage}: not run (--only-done)", flush=True)
            return
        start = time.perf_counter()
        run(*(command[0]() if len(command) == 1 and callable(command[0]) else command))
        self.wall_s[stage] = time.perf_counter() - start
        self.ran.append(stage)
        print(f"== {stage}: {self.wall_s[stage]:.0f} s", flush=True)


class Task(NamedTuple):
    """Stages that run in turn in one worker (``steps``: (stage, output, command) each), once every task of ``after``
    is done. Of the tasks ready, the lowest ``rank`` starts first."""

    steps: tuple[tuple[str, Path, Any], ...]
    after: tuple[str, ...] = ()
    rank: int = 0


RANKS = {"data": 0, "calibrate": 1, "hybrid": 2, "phylstm_wf": 3, "pair": 4, "lstm": 5}
"""The order in which ready tasks start: the longest kinds first (docs/real_plant's run: calibrate 151-443 s, the
Hybrid 202-297 s, PhyLSTM_WF 238-257 s, the pair 65 s, the LSTM 46-48 s), so that two workers end close together."""


def plant_tasks(work: Path, name: str, faults: str, seed: int, days: int) -> dict[str, Task]:
    """One plant's tasks in ``work``/``name`` (module docstring, 1-4): its data, its calibration, then each model
    once the calibration is done."""
    directory = work / name
    log, preset = directory / "plant.parquet", directory / "calibration" / "preset.json"
    tasks = {f"{name}: data": Task((
        (f"{name}: synthetic-plant", directory / "plant" / "truth.parquet", ("synthetic-plant", "--out",
         str(directory / "plant"), "--seed", str(seed), "--days", str(days), "--faults", faults)),
        (f"{name}: import-log", log, ("import-log", str(directory / "plant" / "plant_log.csv"), "--map",
         str(directory / "plant" / "plant_map.toml"), "--out", str(log)))), rank=RANKS["data"]),
        f"{name}: calibrate": Task(((f"{name}: calibrate", preset, ("calibrate", "--data", str(log), *CALIBRATE,
                                     "--out", str(directory / "calibration"))),), (f"{name}: data",),
                                   RANKS["calibrate"])}
    for model in MODELS:
        tasks[f"{name}: train {model}"] = Task(((f"{name}: train {model}", directory / model / "summary.json", (
            "train-surrogate", "--model", model, "--inputs", "weather_load", "--data", str(log), "--preset",
            str(preset), "--no-progress", "--out", str(directory / model))),), (f"{name}: calibrate",), RANKS[model])
    return tasks


def pair_steps(work: Path, first: Path) -> tuple[tuple[str, Path, Any], ...]:
    """``benchmark --quick`` on the first plant's pair, then ``closed-loop --quick`` of the two PPO runs it wrote
    (a command built when its step runs: :func:`closed_loop_command`)."""
    pair = ("--plant-log", str(first / "plant.parquet"), "--preset", str(first / "calibration" / "preset.json"),
            "--model", str(first / "phylstm_wf" / "model.safetensors"))
    return (("benchmark --quick (ppo)", work / "benchmark_quick" / "results.csv",
             ("benchmark", "--quick", "--algorithms", "ppo", "--workers", "1", *pair, "--out",
              str(work / "benchmark_quick"))),
            ("closed-loop --quick", work / "closed_loop" / "summary.json", partial(closed_loop_command, work, pair)))


def closed_loop_command(work: Path, pair: tuple[str, ...]) -> tuple[str, ...]:
    """``closed-loop --quick`` on ``pair`` with an ``--agent`` of each PPO run (truth- and surrogate-trained) of the
    benchmark in ``work``."""
    runs = work / "benchmark_quick" / "runs"
    agents = [next((runs / f"ppo_{env}_seed0" / "logs" / "ppo").iterdir()) for env in ("truth", "surrogate")]
    return ("closed-loop", "--quick", *pair, *[arg for agent in agents for arg in ("--agent", str(agent))], "--out",
            str(work / "closed_loop"))


def run_task(task: Task, kept: dict[str, float], resume: bool, only_done: bool
             ) -> tuple[dict[str, float], list[str], str | None]:
    """A task's stages in this process (on one thread, as each of 2 workers on a machine of 2 cores): their times,
    the stages it ran (not kept), and why it stopped (None: it did not), so that the times of the stages done before
    a failure are kept. A step's command is a tuple, or a callable that builds it when the step runs."""
    torch.set_num_threads(1)
    stages = Stages(kept, resume, only_done)
    try:
        for stage, output, command in task.steps:
            stages(stage, output, *((command,) if callable(command) else command))
    except (Exception, SystemExit) as error:
        return stages.wall_s, stages.ran, f"{type(error).__name__}: {error}"
    return stages.wall_s, stages.ran, None


def run_tasks(tasks: dict[str, Task], pool: Executor, workers: int, walls: Path, kept: dict[str, float], resume: bool,
              only_done: bool) -> tuple[dict[str, float], list[str]]:
    """Every task, on ``pool`` (of ``workers``), each as soon as its ``after`` are done and a worker is free (the
    lowest rank first); a stage's time goes to ``walls`` (JSON) as it comes back. After a failed stage no task
    starts, the running ones finish (their times kept for --resume), and SystemExit says which failed. Returns the
    times in the tasks' order and the stages run."""
    unknown = {need for task in tasks.values() for need in task.after} - set(tasks)
    if unknown:
        raise ValueError(f"tasks wait for {sorted(unknown)}, which are not among {list(tasks)}")
    done: set[str] = set()
    running: dict[Any, str] = {}
    wall_s: dict[str, float] = {}
    ran: list[str] = []
    failures: list[str] = []
    order = list(tasks)
    with pool:
        while running or (len(done) < len(tasks) and not failures):
            ready = [] if failures else sorted(
                (name for name in order if name not in done and name not in running.values()
                 and all(need in done for need in tasks[name].after)),
                key=lambda name: (tasks[name].rank, order.index(name)))
            for name in ready[:workers - len(running)]:
                running[pool.submit(run_task, tasks[name], kept, resume, only_done)] = name
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                name = running.pop(future)
                task_walls, task_ran, failure = future.result()
                done.add(name)
                wall_s.update(task_walls)
                ran += task_ran
                if failure:
                    failures.append(f"{name}: {failure}")
                if task_ran:
                    earlier = json.loads(walls.read_text()) if walls.is_file() else {}
                    atomic_write_text(walls, json.dumps({**earlier, **{stage: task_walls[stage] for stage in task_ran}},
                                                        indent=1))
    if failures:
        raise SystemExit("; ".join(failures))
    stages = [stage for name in order for stage, _, _ in tasks[name].steps]
    return {stage: wall_s[stage] for stage in stages if stage in wall_s}, ran


def all_tasks(work: Path, plants: dict[str, tuple[str, str, int]], days: int, with_pair: bool) -> dict[str, Task]:
    """Every plant's tasks (``plants``: label -> (name, faults, seed)), and with ``with_pair`` the pair of the first
    plant once its PhyLSTM_WF is trained."""
    tasks: dict[str, Task] = {}
    for name, faults, seed in plants.values():
        tasks.update(plant_tasks(work, name, faults, seed, days))
    if with_pair:
        first = work / next(iter(plants.values()))[0]
        tasks["pair"] = Task(pair_steps(work, first), (f"{first.name}: train phylstm_wf",), RANKS["pair"])
    return tasks


def held_out_rows(log: Path, preset: Path) -> pd.DataFrame:
    """The held-out rows of train-surrogate's default split, without the calibration's excluded spans."""
    return drop_excluded(split_by_time(load_dataset(log))[1], preset_exclusions(preset))[0]


def white_box(preset: Path) -> GreyBox:
    """The calibrated white box: the preset's own RK4 (the Hybrid's physics), no unknown moved."""
    return GreyBox(load_preset(preset), unknowns=("thermal_mass_scale",), parameters={"thermal_mass_scale": 1.0})


def flag_summary(days: list[dict[str, Any]], truth_days: pd.DataFrame) -> dict[str, Any]:
    """The calibration's flagged days (its ``residual_days``, judged pieces only) against the truth's fault days:
    per kind of fault the days flagged, and the share of fault and of clean days flagged."""
    pieces = pd.DataFrame(days)
    judged = pieces[pieces["minutes"] >= MIN_JUDGED_MINUTES]
    flagged = judged.groupby("day")["flagged"].any()
    kinds = dict(zip(truth_days["day"].dt.strftime("%Y-%m-%d"), truth_days["kind"]))
    fault = flagged[flagged.index.isin(list(kinds))]
    clean = flagged[~flagged.index.isin(list(kinds))]
    per_kind = {kind: {"days": int(sum(1 for day in fault.index if kinds[day] == kind)),
                       "flagged": int(sum(bool(fault[day]) for day in fault.index if kinds[day] == kind))}
                for kind in dict.fromkeys(kinds.values())}
    return {"fault_days": len(fault), "fault_days_flagged": int(fault.sum()),
            "fault_share": float(fault.mean()) if len(fault) else None,
            "clean_days": len(clean), "clean_days_flagged": int(clean.sum()), "clean_share": float(clean.mean()),
            "per_kind": per_kind, "flagged_clean_days": sorted(clean.index[clean.to_numpy()]),
            "missed_fault_days": sorted(fault.index[~fault.to_numpy()])}


def percent(share: float | None) -> str:
    """A share as a percentage, "n/a" for None (no day of that kind)."""
    return "n/a" if share is None else f"{share:.1%}"


def correlations(report: dict[str, Any]) -> list[float]:
    """Every reported correlation of a calibration.json (None: a parameter without a standard error)."""
    return [value for row in report["correlation"].values() for value in row.values() if value is not None]


def model_runs(directory: Path, names: dict[str, str], white_box_runs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The held-out whole-segment runs (time, measured, predicted) of the white box, every trained model of
    ``names`` (train-surrogate directory -> kind) and the baselines (from the first model's table)."""
    runs = {"GreyBox": white_box_runs.rename(columns={"basin_temp_predicted_c": "predicted_c"})}
    for index, (folder, kind) in enumerate(names.items()):
        trained = pd.read_csv(directory / folder / "validation_held_out.csv", parse_dates=["time"])
        for name in [kind, *(BASELINES if index == 0 else ())]:
            runs[name] = trained[["time", "basin_temp_measured_c"]].assign(predicted_c=trained[f"{name}_c"])
    return runs


def plant_results(directory: Path, calibration: dict[str, Any]) -> tuple[pd.DataFrame, dict[str, Any], Any]:
    """(the model table [K], the record, the held-out figure) of one plant's runs in ``directory``."""
    preset = directory / "calibration" / "preset.json"
    errors, records = {}, {}
    grey_errors, grey_runs = held_out_errors(white_box(preset), held_out_rows(directory / "plant.parquet", preset))
    errors["GreyBox"] = grey_errors
    kinds, baselines = {}, {}
    for folder in MODELS:
        if not (directory / folder / "summary.json").is_file():  # a turn that did not finish (--only-done)
            records[folder] = "not run"
            continue
        summary = json.loads((directory / folder / "summary.json").read_text())
        kind = summary["model"]
        kinds[folder] = kind
        errors[kind] = summary["held_out"]["errors"][kind]
        for baseline in BASELINES:  # fitted on the same training rows by each run: the first run's
            baselines.setdefault(baseline, summary["held_out"]["errors"][baseline])
        records[kind] = {"training_s": summary["training_seconds"], "config": summary["config"],
                         "log_recipe": summary.get("log_recipe"), "excluded": summary.get("excluded"),
                         "approach_map": summary.get("approach_map")}
    table = held_out_table({**errors, **baselines}).rename(index=MODEL_LABELS)
    figure = held_out_figure(model_runs(directory, kinds, grey_runs),
                             f"{directory.name}: held-out segment without the excluded days; models and baselines")
    return table, {"models": records, "white_box_calibration_held_out_all_rows": calibration["mae_held_out"]}, figure


def recipe_choice(recipe: dict[str, Any]) -> str:
    """What train-surrogate's recipe chose on validation (surrogates/log_recipe.py), in words."""
    mapped = " with its approach map" if recipe.get("chosen_approach_map") else ""
    if recipe.get("chosen_white_box"):
        return f"the white box{mapped} alone"
    weight = recipe.get("chosen_physics_weight")
    return "trained once (no physics residual)" if weight is None else f"physics weight {weight:g}{mapped}"


def approach_map_text(record: dict[str, Any] | None) -> str:
    """The Hybrid's approach map (surrogates/hybrid.py) in words, "" without one."""
    if record is None:
        return ""
    return (f" (T_b - T_wb = {record['gain']:.3f} x the white box's {record['offset_k']:+.3f} K, fitted on "
            f"{record['minutes']:,} training minutes: their free runs' MAE {record['fit_mae_before_k']:.3f} -> "
            f"{record['fit_mae_after_k']:.3f} K)")


def physics_verdicts(table: pd.DataFrame) -> dict[str, Any] | None:
    """The issue's model target: the best physics-informed model <= 0.20 K at 24 h and below every other row at
    every horizon."""
    physics = [name for name in (MODEL_LABELS["PhyLSTM_WF"], MODEL_LABELS["Hybrid"]) if name in table.index]
    if not physics:  # neither finished (--only-done)
        return None
    best = min(physics, key=lambda name: table.loc[name, "24 h"])
    others = [name for name in table.index if name not in physics]
    return {"best": best, "mae_24h_k": float(table.loc[best, "24 h"]),
            "meets_24h_target": bool(table.loc[best, "24 h"] <= BEST_24H_TARGET_K),
            "below_all_others": {h: bool(table.loc[best, h] < table.loc[others, h].min()) for h in table.columns}}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("runs/real_plant"), help="data and runs (large)")
    parser.add_argument("--docs", type=Path, default=Path("docs/real_plant"), help="small results")
    parser.add_argument("--days", type=int, default=92, help="the plants' span [days] (at least 10)")
    parser.add_argument("--faults", default="default", help="synthetic-plant --faults of the faulty plants")
    parser.add_argument("--seeds", default="0,3",
                        help="the faulty plants' seeds, comma-separated ('': none; the first one's pair is benchmarked)")
    parser.add_argument("--clean", action=argparse.BooleanOptionalAction, default=True,
                        help="also the clean plant (--faults none --seed 0) as a row")
    parser.add_argument("--pair", action=argparse.BooleanOptionalAction, default=True,
                        help="benchmark --quick and closed-loop --quick on the first plant's pair")
    parser.add_argument("--resume", action="store_true",
                        help="skip a stage whose output is in --work (its wall time from wall_s.json there), so the "
                             "plants can run in turns: e.g. --seeds 0 --no-clean --no-pair first")
    parser.add_argument("--workers", type=int, default=1,
                        help="run the stages in this many processes (each as soon as what it needs is done)")
    parser.add_argument("--only-done", action="store_true",
                        help="with --resume: run nothing, report the stages done (the others as not run)")
    args = parser.parse_args()
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    torch.set_num_threads(1)
    work, docs = args.work, args.docs
    plants = {f"faulty, seed {seed}": (f"faulty{seed}", args.faults, seed)
              for seed in (int(text) for text in args.seeds.split(",") if text.strip())}
    if args.clean:
        plants["clean, seed 0"] = ("clean0", "none", 0)
    # --resume reads every turn's times: the per-plant files of runs before the task graph, then wall_s.json's
    kept: dict[str, float] = {}
    for path in [*sorted(work.glob("wall_s_*.json")), work / "wall_s.json"] if args.resume else ():
        kept.update(json.loads(path.read_text()) if path.is_file() else {})
    kept.pop("total", None)
    started = time.perf_counter()
    with_pair = args.pair and (not args.only_done or (work / "closed_loop" / "summary.json").is_file())
    tasks = all_tasks(work, plants, args.days, with_pair)
    # spawn: a forked child would inherit torch's and numba's thread pools
    pool = ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn"))
    wall_s, ran_now = run_tasks(tasks, pool, args.workers, work / "wall_s.json", kept, args.resume, args.only_done)

    tables, records, figures, calibrations, truths = {}, {}, {}, {}, {}
    for label, (name, faults, seed) in plants.items():
        directory = work / name
        calibrations[label] = json.loads((directory / "calibration" / "calibration.json").read_text())
        truth = load_dataset(directory / "plant" / "truth.parquet")
        tables[label], records[label], figures[f"held_out_{name}.png"] = plant_results(directory, calibrations[label])
        records[label]["flags"] = flag_summary(calibrations[label]["residual_days"], fault_days(truth))
        records[label]["calibration_vs_truth"] = calibration_vs_truth(
            calibrations[label]["fitted"], truth_preset(truth), calibrations[label]["nameplate"]["design_load_w"],
            truth_values(truth, "sensor_delay_min" in calibrations[label]["fitted"]))
        records[label]["correlations_in_range"] = all(-1.0 <= value <= 1.0 for value in
                                                      correlations(calibrations[label]))
        records[label]["verdicts"] = physics_verdicts(tables[label])
    n_kept = len(wall_s) - len(ran_now)
    elapsed_s = time.perf_counter() - started
    wall_s["total"] = sum(wall_s.values())

    lines = ["# The faulty synthetic plant, end to end (generated by scripts/real_plant.py)", "",
             f"Plants: {', '.join(f'{label} (`--faults {faults}`)' for label, (_, faults, _) in plants.items())}; "
             "0.1 K sensor noise. Models on weather_load with train-surrogate's defaults on a log "
             "(surrogates/log_recipe.py); the held-out segment without the calibration's excluded days.", ""]
    for label, table in tables.items():
        record, report = records[label], calibrations[label]
        flags, verdicts = record["flags"], record["verdicts"]
        truth_table = record["calibration_vs_truth"]
        identifiable = with_truth(truth_table)
        within = identifiable["within_10_percent"]
        choices = "; ".join(f"{kind} {recipe_choice(model['log_recipe'])}" + approach_map_text(model.get("approach_map"))
                            for kind, model in record["models"].items()
                            if isinstance(model, dict) and model.get("log_recipe"))
        lines += [f"## {label}", "",
                  f"Calibration: structure {report['nameplate']['heat_rejection']}, fit RMSE {report['fit']['rmse_k']:.3f} K "
                  f"on 6-h stretches, excluded days {', '.join(report['exclusion']['days']) or 'none'}.", "",
                  markdown_table(truth_table.set_index("field"), "field", cell), "",
                  f"Identifiable parameters with a truth equivalent within 10 % of it: {int(within.sum())} of "
                  f"{len(identifiable)} ({int(truth_table['identifiable'].sum()) - len(identifiable)} identifiable "
                  f"without one); every correlation in [-1, 1]: {record['correlations_in_range']}.", "",
                  f"Flags: {flags['fault_days_flagged']} of {flags['fault_days']} regime/sensor-fault days "
                  f"({percent(flags['fault_share'])}; target >= {FLAG_TARGETS['fault_days_flagged']:.0%}), "
                  f"{flags['clean_days_flagged']} of {flags['clean_days']} clean days ({percent(flags['clean_share'])}; "
                  f"target <= {FLAG_TARGETS['clean_days_flagged']:.0%}). Per fault: "
                  + ", ".join(f"{kind} {v['flagged']}/{v['days']}" for kind, v in flags["per_kind"].items())
                  + f". Missed: {', '.join(flags['missed_fault_days']) or 'none'}; clean days flagged: "
                  f"{', '.join(flags['flagged_clean_days']) or 'none'}.", "",
                  "Held-out MAE [K] (train-surrogate's protocol):", "", markdown_table(table, "model", cell), "",
                  f"Chosen on the validation rows: {choices}. " + ("No physics-informed model finished." if verdicts is None else
                  f"Best physics-informed model: {verdicts['best']} ({verdicts['mae_24h_k']:.3f} K at 24 h; target <= "
                  f"{BEST_24H_TARGET_K} K: {'met' if verdicts['meets_24h_target'] else 'missed'}); below every other "
                  "row: " + ", ".join(f"{h} {'yes' if ok else 'no'}" for h, ok in verdicts["below_all_others"].items())),
                  ""]
    if with_pair:
        closed = pd.read_csv(work / "closed_loop" / "totals.csv")
        closed_summary = json.loads((work / "closed_loop" / "summary.json").read_text())
        benchmark = benchmark_totals(pd.read_csv(work / "benchmark_quick" / "results.csv",
                                                 dtype={"train_env": "string"}))
        closed_table = closed[["controller", "truth_cost_eur", "surrogate_cost_eur", "rel_diff_cost_eur",
                               "rank_truth_cost_eur", "rank_surrogate_cost_eur", "mean_mae_basin_temp_k"]]
        lines += [f"## Closed loop on the first plant's pair ({', '.join(closed_summary['days'])})", "",
                  markdown_table(closed_table.set_index("controller"), "controller", cell), "",
                  f"Kendall tau by cost {closed_summary['kendall_tau']['cost_eur']['tau']:.3f}.", "",
                  f"## Benchmark --quick on that pair ({', '.join(sorted(benchmark.attrs['days']))})", "",
                  markdown_table(benchmark, "controller (train env)", cell), ""]
    lines += ["## Wall times [s]", "",
              f"This run: {elapsed_s:.0f} s of wall clock with --workers {args.workers} for the "
              f"{len(ran_now)} stage(s) it ran" + (f" (the other {n_kept} kept from an earlier run)" if n_kept else "") +
              f"; the stages' own times sum to {wall_s['total']:.0f} s.", "",
              markdown_table(pd.Series(wall_s).round(0).to_frame("wall [s]"), "stage", cell), ""]
    results = {label: {"held_out_mae_k": tables[label].to_dict(orient="index"),
                       **{key: value for key, value in records[label].items() if key != "calibration_vs_truth"},
                       "calibration": {key: calibrations[label][key] for key in
                                       ("nameplate", "fitted", "identifiability", "correlated_pairs", "fit",
                                        "exclusion", "mae_held_out")}}
               for label in tables}
    results["wall_s"] = wall_s
    results["wall_clock_s"] = {"elapsed": elapsed_s, "workers": args.workers, "stages_run": ran_now}
    if with_pair:
        results["closed_loop"] = {"kendall_tau": closed_summary["kendall_tau"],
                                  "max_abs_rel_diff_cost": float(closed["rel_diff_cost_eur"].abs().max())}
        results["benchmark_quick_reward_totals"] = benchmark["reward_sum"].to_dict()
    files = {"report.md": "\n".join(lines), "results.json": json.dumps(results, indent=1, default=str) + "\n",
             "calibration_vs_truth.csv": pd.concat({label: records[label]["calibration_vs_truth"] for label in tables},
                                                   names=["plant", "row"]).to_csv(),
             "held_out_mae.csv": pd.concat(tables, names=["plant", "model"]).to_csv()}
    copies = {f"calibration_{name}.png": work / name / "calibration" / "calibration.png"
              for name, _, _ in plants.values()}
    if with_pair:
        copies["closed_loop_cost_diff.png"] = work / "closed_loop" / "rel_cost_diff_per_day.png"
        files["closed_loop_totals.csv"] = closed_table.to_csv(index=False)
        files["benchmark_quick_totals.csv"] = benchmark.to_csv()
    atomic_write({**{docs / name: lambda temp, text=text: temp.write_text(text, encoding="utf-8")
                     for name, text in files.items()},
                  **{docs / name: lambda temp, f=figure: f.savefig(temp, dpi=100, format="png")
                     for name, figure in figures.items()},
                  **{docs / name: lambda temp, source=source: temp.write_bytes(source.read_bytes())
                     for name, source in copies.items()}})
    print("\n".join(lines))
