"""Run controllers on an env over consecutive days and compare their KPIs.

:func:`run_controller` runs one controller for ``days`` consecutive days from ``start`` on an
env built with any ``episode_days``: whenever the env truncates before the run is over it is
reset at the next step's time with the basin temperature it ended at, so the run is one
continuous trajectory (the controller is reset only once, at the start). Only the RoC in the
observation right after such a continuation differs from an uninterrupted run (the env
computes it at mid fan power on reset).

:func:`evaluate_baselines` does this for several registered baselines on the same env and,
with ``out_dir``, writes ``kpis.csv`` (one row per controller), ``kpis.md`` (the table of
:func:`~agents.kpi.kpi_table`), ``steps_<name>.csv``, ``<name>.png`` (T_b, fans, price) and
``basin_temp_comparison.png`` (T_b and total fan power of all controllers). All files are
written atomically (temporary file + ``os.replace``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time as time_module
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from coolingtower_env.utils.figures import pyplot, save_figure
from agents.baselines import Controller, control_spec, to_env_action

from agents.control import controller_days
from agents.controllers import REFERENCE_BASELINE, BASELINES, CONTROLLER_NAMES, make_controller
from agents.kpi import EpisodeLog, kpi_table, kpis
from coolingtower_env.envs.ids import env_id as registered_env_id
from coolingtower_env.envs.task import OBSERVATION_VERSIONS, physics_range_message
from coolingtower_env.utils.files import atomic_write, atomic_write_text
from coolingtower_env.envs.info import info_datetime

__all__ = ["ENV_IDS", "ENV_VERSIONS", "EVALUATION_DAYS", "PLANT_VALIDATION_EVERY", "TRAINING_EXCLUDED_DAYS", "VALIDATION_DAYS", "PhysicsRangeError", "PlantDays",
           "env_id", "plant_days", "evaluate_baselines", "evaluate_controllers_on_days", "evaluate_on_days", "evaluation_files", "kpis_per_day", "run_controller", "run_on_days", "save_comparison_figure",
           "save_episode_figure", "save_figure", "steps_per_day"]

ENV_IDS: dict[str, str] = {"truth": "CoolingTower-v0", "surrogate": "CoolingTowerSurrogate-v0"}
"""``--env`` choice -> Gymnasium id (both take the same kwargs)."""
ENV_VERSIONS = tuple(OBSERVATION_VERSIONS)
"""Env versions (``--env-version``): the observation (:data:`coolingtower_env.envs.task.OBSERVATION_VERSIONS`)."""


def env_id(env: str, version: str = "v0") -> str:
    """The Gymnasium id of ``env`` (a key of :data:`ENV_IDS`) in ``version`` (one of :data:`ENV_VERSIONS`):
    ``CoolingTower-v1`` and so on, ``CoolingTowerLoad-v0`` for v2 (:func:`coolingtower_env.envs.ids.env_id`)."""
    if env not in ENV_IDS:
        raise ValueError(f"env must be one of {', '.join(ENV_IDS)}; got {env!r}")
    if version not in ENV_VERSIONS:
        raise ValueError(f"env version must be one of {', '.join(ENV_VERSIONS)}; got {version!r}")
    return registered_env_id(ENV_IDS[env].removesuffix("-v0"), version)

EVALUATION_DAYS = (
    "2017-01-09", "2017-01-27", "2017-02-15", "2017-03-05", "2017-03-23", "2017-04-11", "2017-04-29",
    "2017-05-17", "2017-06-05", "2017-06-23", "2017-07-11", "2017-07-29", "2017-08-17", "2017-09-04",
    "2017-09-22", "2017-10-11", "2017-10-29", "2017-11-16", "2017-12-05", "2017-12-23",
)
"""The fixed evaluation days: 20 days spread evenly over 2017 (every ~18.3 days from 9 January,
so every season and every weekday, 6 of them weekend days). Scores only: no choice (hyper-parameters,
checkpoints, best model, budget) looks at them, and no training episode starts on them
(:data:`TRAINING_EXCLUDED_DAYS`)."""

VALIDATION_DAYS = (
    "2017-01-01", "2017-01-18", "2017-02-05", "2017-02-24", "2017-03-14", "2017-04-01", "2017-04-20",
    "2017-05-08", "2017-05-26", "2017-06-14", "2017-07-02", "2017-07-20", "2017-08-07", "2017-08-26",
    "2017-09-13", "2017-10-01", "2017-10-20", "2017-11-07", "2017-11-25", "2017-12-14",
)
"""The fixed validation days: each evaluation day + 9 days (the last one wraps to 1 January), so they
interleave with :data:`EVALUATION_DAYS` at the same ~18.3-day spacing, cover every season and every
weekday (7 weekend days) and share none of them. Every choice made from scores uses these days only:
hyper-parameters (:mod:`agents.tuning`), the EvalCallback and its ``best_model``, checkpoints, budgets."""

TRAINING_EXCLUDED_DAYS = EVALUATION_DAYS + VALIDATION_DAYS
"""Days no training episode starts on (``exclude_dates`` of every training env)."""

PLANT_VALIDATION_EVERY = 5
"""On a plant's log every 5th whole day before the last segment is a validation day (at most 20), as
the 20 validation days of a year are about every 18th."""


@dataclasses.dataclass(frozen=True)
class PlantDays:
    """The day sets of a plant's log (:func:`plant_days`), as ``YYYY-MM-DD`` strings.

    Attributes:
        evaluation: the whole days its last segment covers (the segment train-surrogate and calibrate
            hold out): what closed-loop and the benchmark score on.
        validation: every :data:`PLANT_VALIDATION_EVERY`-th whole day the earlier segments cover (at most
            20, the first one included): the EvalCallback's days, which pick ``best_model``.
        training: the other whole days of the earlier segments: the training starts.
        excluded: the days no training episode starts on (``exclude_dates``): every day of the last
            segment and every validation day (also those that ``quick`` leaves out of the two sets).
    """

    evaluation: tuple[str, ...]
    validation: tuple[str, ...]
    training: tuple[str, ...]
    excluded: tuple[str, ...]


def plant_days(plant_log: str | os.PathLike[str], *, quick: bool = False, exclude=()) -> PlantDays:
    """The evaluation, validation and training days of a plant's log (``coolingtower import-log``): the
    midnights from which one segment covers a whole day. ``quick``: the first two evaluation and
    validation days. ``exclude``: spans (from, to) cut out of the log's segments (a calibration's excluded
    days), so no day that touches one is in any set. A log whose last segment covers no whole day is a
    ValueError naming the covered days; validation and training may be empty (a log of one segment)."""
    from coolingtower_env.plant.log_source import covered_start_minutes, describe_days, load_log_source

    # the held-out part is the log's last segment before any cut: an excluded day inside it must not move it
    last_begin = load_log_source(plant_log).segment_minutes[-1][0]
    source = load_log_source(plant_log, exclude)
    starts = covered_start_minutes(source, 1440)
    held_out, earlier = starts[starts >= last_begin], starts[starts < last_begin]
    if not len(held_out):
        raise ValueError(f"plant_log {plant_log}: its last segment covers no whole day (covered days: "
                         f"{describe_days(source.weather, starts)}); give the days")
    validation = earlier[::PLANT_VALIDATION_EVERY][:20]
    training = np.setdiff1d(earlier, validation)

    def names(minutes: np.ndarray, count: int | None = None) -> tuple[str, ...]:
        return tuple(np.datetime_as_string(source.weather.time[minutes[:count]], unit="D").tolist())

    count = 2 if quick else None
    return PlantDays(evaluation=names(held_out, count), validation=names(validation, count), training=names(training),
                     excluded=names(np.concatenate([held_out, validation])))


class PhysicsRangeError(RuntimeError):
    """A run's basin left the physics' range of validity (``info["outside_physics_range"]``): the run stops there."""


def _task(env: Any) -> Any:
    base = getattr(env, "unwrapped", env)
    return getattr(base, "task", base)


def steps_per_day(env: Any) -> int:
    """Control steps per day of an env (from its task's ``control_interval_s``)."""
    interval = getattr(_task(env), "control_interval_s", None)
    if interval is None:
        raise TypeError(f"cannot find control_interval_s of {env!r} (expected env.unwrapped.task)")
    steps = 86400.0 / float(interval)
    if abs(steps - round(steps)) > 1e-9:
        raise ValueError(f"control_interval_s ({interval}) does not divide a day")
    return round(steps)


def run_controller(env: Any, controller: Controller, *, start: Any, days: float = 1.0,
                   basin_temp_c: float | None = None, seed: int | None = None, name: str = "") -> EpisodeLog:
    """Run ``controller`` on ``env`` for ``days`` consecutive days from ``start``.

    Args:
        env: a CoolingTower env (Box actions in kW, or MultiDiscrete: the controller's kW are
            mapped to the nearest level), wrapped or not, or any env with the same interface.
        controller: a :class:`~agents.baselines.Controller`.
        start: the first observation's time (anything ``reset(options={"start": ...})`` takes).
        days: run length [days]; a whole number of control steps.
        basin_temp_c: initial T_b [°C]; None = the env's default (steady state at mid fans).
        seed: passed to the first ``reset``.
        name: label stored in the log.

    A step whose T_b leaves the physics' range of validity (the env truncates, ``info["outside_physics_range"]``)
    raises :class:`PhysicsRangeError` naming the controller, the start, T_b and the time.
    """
    if not (isinstance(days, (int, float)) and math.isfinite(days) and days > 0):
        raise ValueError(f"days must be a positive number, got {days!r}")
    per_day = steps_per_day(env)
    total = round(days * per_day)
    if abs(total - days * per_day) > 1e-6:
        raise ValueError(f"days ({days}) must be a whole number of control steps ({per_day} per day)")
    spec = control_spec(env)
    soc_index, roc_index = spec.index("state_of_charge"), spec.index("rate_of_charge")
    options: dict[str, Any] = {"start": start}
    if basin_temp_c is not None:
        options["basin_temp_c"] = basin_temp_c
    began = time_module.perf_counter()
    obs, info = env.reset(seed=seed, options=options)
    log = EpisodeLog(start_time=info_datetime(info["time"]) if "time" in info else None,
                     start_basin_temp_c=float(info.get("basin_temp_c", math.nan)), name=name)
    controller.reset()
    for step in range(total):
        fan_kw = np.asarray(controller.act(obs, info), dtype=np.float64)
        if fan_kw.shape != (spec.n_fans,) or not np.all(np.isfinite(fan_kw)):
            raise ValueError(f"{controller!r} returned {fan_kw!r}; expected {spec.n_fans} finite fan powers [kW]")
        obs, reward, terminated, truncated, info = env.step(to_env_action(spec, fan_kw))
        if info.get("outside_physics_range", False):
            raise PhysicsRangeError(f"{name or controller!r}, run from {start}: "
                                    + physics_range_message(float(info["basin_temp_c"]), info_datetime(info["time"])))
        log.record_step(obs, reward, info, soc_index, roc_index)
        if (terminated or truncated) and step + 1 < total:
            obs, info = env.reset(options={"start": info_datetime(info["time"]),
                                            "basin_temp_c": float(info["basin_temp_c"])})
    log.compute_time_s = time_module.perf_counter() - began
    return log


def kpis_per_day(log: EpisodeLog) -> list[dict[str, Any]]:
    """The KPIs of each calendar day of a run (a step counts for the day it starts in)."""
    frame = log.to_dataframe()
    step_start = frame["time"].to_numpy() - np.timedelta64(1, "m")  # a step ending at midnight is the day before's
    days = step_start.astype("datetime64[D]")
    return [{"day": str(day), **kpis(frame[days == day])} for day in np.unique(days)]


def run_on_days(env: Any, controller: Controller, days: Iterable[Any] = EVALUATION_DAYS, *,
                name: str = "") -> list[EpisodeLog]:
    """Run ``controller`` for one day from each midnight of ``days``; one log per day, in order.

    Days are independent episodes: each starts at the env's start state for its first minute
    (the steady state at mid fan power), and the controller is reset.
    """
    logs = [run_controller(env, controller, start=day, days=1.0, name=name) for day in days]
    if not logs:
        raise ValueError("days must name at least one day")
    return logs


def evaluate_on_days(env: Any, controller: Controller, days: Iterable[Any] = EVALUATION_DAYS, *,
                     name: str = "") -> tuple[list[dict[str, float]], EpisodeLog]:
    """:func:`run_on_days`, summarised: (the KPIs of each day, one log of all days' steps in order)."""
    days = list(days)
    per_day: list[dict[str, float]] = []
    combined = EpisodeLog(name=name, compute_time_s=0.0)
    for day, log in zip(days, run_on_days(env, controller, days, name=name)):
        per_day.append({"day": str(day), **kpis(log)})
        combined.records.extend(log.records)
        combined.compute_time_s += log.compute_time_s
    combined.start_time, combined.start_basin_temp_c = None, math.nan
    return per_day, combined


def evaluate_controllers_on_days(env: Any, controllers: Mapping[str, Controller],
                                 days: Iterable[Any] = EVALUATION_DAYS) -> Any:
    """:func:`evaluate_on_days` for each named controller: a DataFrame, one row per controller and day."""
    import pandas as pd

    days = list(days)
    rows = []
    for name, controller in controllers.items():
        per_day, _ = evaluate_on_days(env, controller, days, name=name)
        rows += [{"controller": name, **day} for day in per_day]
    return pd.DataFrame(rows)


# -- files --------------------------------------------------------------------------------------
def _write_text(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def _write_csv(path: Path, frame) -> None:
    atomic_write({path: lambda temp: frame.to_csv(temp, index=False)})


def _with_start(log: EpisodeLog) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(time, T_b, fan1, fan2, price) with the run's initial state prepended when known.

    With the start prepended, the price is aligned for ``step(where="post")``: a step pays the price
    at its start, the timestamp before its own, so each price moves one place earlier (the last one
    is repeated).
    """
    time, temp = log.column("time"), log.column("basin_temp_c")
    fan1, fan2, price = log.column("fan1_kw"), log.column("fan2_kw"), log.column("price_eur_per_mwh")
    if log.start_time is not None and math.isfinite(log.start_basin_temp_c):
        time = np.concatenate([[np.datetime64(log.start_time, "ns")], time])
        temp = np.concatenate([[log.start_basin_temp_c], temp])
        fan1, fan2 = np.concatenate([[np.nan], fan1]), np.concatenate([[np.nan], fan2])
        price = np.concatenate([price, price[-1:]])
    return time, temp, fan1, fan2, price


def save_episode_figure(log: EpisodeLog, preset: Any, path: str | os.PathLike, title: str = "") -> Path:
    """T_b with the band, both fans, the price and SoC/RoC of a run as a PNG (atomic write)."""
    from coolingtower_env.envs.render import episode_figure

    time, temp, fan1, fan2, price = _with_start(log)
    soc, roc = log.column("state_of_charge"), log.column("rate_of_charge")
    if len(time) > len(soc):  # the start state is prepended: no step values there
        soc, roc = np.concatenate([[np.nan], soc]), np.concatenate([[np.nan], roc])
    figure = episode_figure(time, temp, fan1, fan2, price, preset, title=title, state_of_charge=soc,
                            rate_of_charge=roc)
    path = Path(path)
    save_figure(figure, path)
    return path


def save_comparison_figure(logs: Mapping[str, EpisodeLog], preset: Any, path: str | os.PathLike,
                           title: str = "", zoom_basin_temp: bool = False, with_price: bool = False) -> Path:
    """T_b of several runs on one axis with the band, and their total fan power below (PNG).

    ``zoom_basin_temp``: the T_b axis spans the runs' temperatures (+-0.5 K) instead of the whole
    band, so that differences of a few tenths of a kelvin stay visible. ``with_price``: a third
    panel with the price [EUR/MWh] of the first run (the runs share the env's tariff).
    """
    plt = pyplot()

    ratios = [2, 1, 1] if with_price else [2, 1]
    figure, axes = plt.subplots(len(ratios), 1, figsize=(11, 6.5 + 2 * with_price), sharex=True,
                                gridspec_kw={"height_ratios": ratios})
    ax_temp, ax_fan = axes[:2]
    ax_temp.axhspan(preset.basin_temp_min_c, preset.basin_temp_max_c, color="tab:green", alpha=0.08,
                    label="allowed band")
    for bound in (preset.basin_temp_min_c, preset.basin_temp_max_c):
        ax_temp.axhline(bound, color="tab:green", lw=0.8, ls="--")
    for name, log in logs.items():
        time, temp, fan1, fan2, _ = _with_start(log)
        (line,) = ax_temp.plot(time, temp, lw=1.1, label=name)
        ax_fan.step(time, fan1 + fan2, where="pre", lw=1.0, color=line.get_color(), label=name)
    if zoom_basin_temp:
        temps = np.concatenate([_with_start(log)[1] for log in logs.values()])
        ax_temp.set_ylim(np.nanmin(temps) - 0.5, np.nanmax(temps) + 0.5)
    ax_temp.set_ylabel("T_b [°C]")
    ax_temp.legend(loc="best", fontsize=8, ncol=3)
    ax_fan.set_ylabel("total fan power [kW]")
    ax_fan.set_ylim(-0.05 * 2 * preset.fan_power_max_kw, 1.08 * 2 * preset.fan_power_max_kw)
    if with_price:
        time, _, _, _, price = _with_start(next(iter(logs.values())))
        axes[2].step(time, price, where="post", color="tab:red", lw=1.0)
        axes[2].set_ylabel("price [EUR/MWh]")
    axes[-1].set_xlabel("time (local standard time)")
    for axis in axes:
        axis.grid(alpha=0.3)
    if title:
        ax_temp.set_title(title)
    figure.autofmt_xdate()
    figure.tight_layout()
    path = Path(path)
    save_figure(figure, path)
    return path


def _period_days(start: Any, days: float) -> list[str]:
    """The dates (ISO) a run of ``days`` from ``start`` touches; [] for a start given as a minute index."""
    if isinstance(start, (int, np.integer)):
        return []
    first = np.datetime64(str(start).replace(" ", "T"), "m")
    last = first + round(days * 1440) - 1  # the run's last minute
    return np.arange(first.astype("datetime64[D]"), last.astype("datetime64[D]") + 1).astype(str).tolist()


def evaluate_baselines(names: Iterable[str] | None = None, *, env_kwargs: Mapping[str, Any] | None = None,
                       start: Any, days: float = 1.0, out_dir: str | os.PathLike | None = None,
                       env_id: str = "CoolingTower-v0",
                       baseline_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
                       controllers: Mapping[str, Controller] | None = None) -> dict[str, dict[str, float]]:
    """KPIs of baselines ``names`` (None = all registered), each run for ``days`` from ``start``.

    Args:
        names: baseline names from :data:`agents.controllers.CONTROLLER_NAMES` ("logged" needs an env on a
            plant's log; a period that touches a day it skips is a ValueError naming the days).
        env_kwargs: keyword arguments of ``gymnasium.make(env_id, ...)`` (one env is built
            and shared by the runs).
        start, days: the evaluation period (see :func:`run_controller`).
        out_dir: if given, where to write the CSV, Markdown and PNG files (module docstring).
        env_id: the env to evaluate on (truth by default).
        baseline_kwargs: per-name constructor arguments, e.g. ``{"thermostat": {"on_above_c": 18}}``.
        controllers: further controllers by name (e.g. trained agents, :func:`agents.rl.load_agent`),
            run after the baselines on the same env and written alike.

    Returns:
        ``{name: kpis}`` in the order of ``names``, then of ``controllers``.
    """
    import gymnasium as gym

    import coolingtower_env  # noqa: F401  (registers the env ids)

    names = list(BASELINES) if names is None else list(dict.fromkeys(names))
    if not names:
        raise ValueError("names must list at least one baseline")
    unknown = [name for name in names if name not in CONTROLLER_NAMES]
    if unknown:
        raise ValueError(f"unknown baseline(s) {unknown}; known baselines: {', '.join(CONTROLLER_NAMES)}")
    baseline_kwargs = dict(baseline_kwargs or {})
    stray = set(baseline_kwargs) - set(names)
    if stray:
        raise ValueError(f"baseline_kwargs for baselines not evaluated: {sorted(stray)}")
    controllers = dict(controllers or {})
    clashes = sorted(set(controllers) & set(names))
    if clashes:
        raise ValueError(f"controllers {clashes} have the names of evaluated baselines")
    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        logs: dict[str, EpisodeLog] = {}
        results: dict[str, dict[str, float]] = {}
        runs = {**{name: make_controller(name, env, **dict(baseline_kwargs.get(name, {}))) for name in names},
                **controllers}
        for name, controller in runs.items():
            skipped = controller_days(controller, _period_days(start, days))[1]
            if skipped:
                raise ValueError(f"controller {name!r} skips {', '.join(skipped)} (logged skips the days its "
                                 f"calibration excluded): choose a period of {days:g} day(s) without them")
        for name, controller in runs.items():
            logs[name] = run_controller(env, controller, start=start, days=days, name=name)
            results[name] = kpis(logs[name])
        if out_dir is not None:
            _write_outputs(Path(out_dir), logs, results, _task(env).preset, start, days)
    finally:
        env.close()
    return results


def evaluation_files(out_dir: str | os.PathLike, names: Iterable[str]) -> list[Path]:
    """The files :func:`evaluate_baselines` writes to ``out_dir`` for the controllers ``names``: the
    CSVs, then the Markdown table, then the PNGs."""
    out_dir, names = Path(out_dir), list(names)
    return ([out_dir / "kpis.csv", out_dir / "kpis_per_day.csv", *(out_dir / f"steps_{name}.csv" for name in names),
             out_dir / "kpis.md", *(out_dir / f"{name}.png" for name in names), out_dir / "basin_temp_comparison.png"])


def _write_outputs(out_dir: Path, logs: Mapping[str, EpisodeLog], results: Mapping[str, Mapping[str, float]],
                   preset: Any, start: Any, days: float) -> None:
    import pandas as pd

    out_dir.mkdir(parents=True, exist_ok=True)
    table = pd.DataFrame([{"controller": name, **values} for name, values in results.items()])
    _write_csv(out_dir / "kpis.csv", table)
    reference = REFERENCE_BASELINE
    _write_text(out_dir / "kpis.md", f"# Baseline KPIs: {days:g} day(s) from {start}\n\n"
                                     f"{kpi_table(results, reference=reference)}\n")
    period = f"{days:g} day(s) from {np.datetime_as_string(next(iter(logs.values())).start_time, unit='m')}"
    per_day = pd.DataFrame([{"controller": name, **day} for name, log in logs.items() for day in kpis_per_day(log)])
    _write_csv(out_dir / "kpis_per_day.csv", per_day)
    for name, log in logs.items():
        _write_csv(out_dir / f"steps_{name}.csv", log.to_dataframe())
        result = results[name]
        title = (f"{name}: {period} | cost {result['cost_eur']:,.0f} EUR, fans {result['fan_energy_mwh']:.1f} MWh, "
                 f"{result['violation_kh']:.2f} K·h outside band")
        save_episode_figure(log, preset, out_dir / f"{name}.png", title=title)
    save_comparison_figure(logs, preset, out_dir / "basin_temp_comparison.png", title=f"Basin temperature, {period}")
