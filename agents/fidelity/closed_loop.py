"""Closed-loop fidelity: every controller on the truth and on the surrogate env, same start each day.

    coolingtower closed-loop --out runs/closed_loop                    # the 20 evaluation days, all controllers
    coolingtower closed-loop --quick --out runs/closed_loop_quick       # 2 days and a cheap MPC (what tests run)
    coolingtower closed-loop --model runs/wf/model.safetensors --agent runs/demo --out runs/closed_loop

Open loop (:mod:`agents.fidelity.open_loop`) replays one action sequence on both envs; here each
controller reacts to the env it runs on, which is how the surrogate is used: a controller tuned or
trained on it should cost on the plant what it costs on the surrogate. For each controller and day
both envs start from the same state (the shared start rule: the steady state of the day's first
minute at mid fan power, hence the same first observation), the controller is reset and runs one
day on each (:func:`agents.evaluation.run_on_days`).

Controllers (:data:`CONTROLLERS`): constant 0.1, 0.2, 0.3 and 0.5 x P_max, thermostat,
wet-bulb-approach and mpc, plus trained agents (the same loaded agent acts on both envs). On a plant,
``logged`` replays the plant's own control (:mod:`agents.logged`); it skips the days its calibration
excluded (``excluded_days.json`` next to the ``preset`` file), and then every controller runs on the
remaining days only, so that the totals compare (``config["skipped_days"]``, said in the report). The MPC
plans with the truth physics and perfect forecasts from the T_b the env reports in ``info``: on the
surrogate env it observes the surrogate's basin, so it is the truth-optimal response to the
surrogate's state, not a replay of its truth plan.

Files of :func:`write_report` in ``out_dir`` (each written atomically):

- ``per_day.csv``: one row per controller and day: ``truth_<kpi>``, ``surrogate_<kpi>``,
  ``diff_<kpi>`` (surrogate - truth) and ``rel_diff_<kpi>`` (diff / |truth|, NaN where the truth is
  0) for the KPIs of :data:`agents.fidelity.open_loop.COMPARED_KPIS`, the MAEs of T_b [K], SoC
  and RoC between the two runs, and each run's wall time ``<env>_compute_time_s`` [s];
- ``totals.csv``: per controller the sums over the days of those columns (``rel_diff`` of the
  sums), the largest daily |rel_diff_cost_eur|, and the controller's rank on each env by total
  reward (highest = 1) and by total cost (lowest = 1);
- ``summary.json``: Kendall tau (scipy.stats.kendalltau, with p-value) of the two rankings, the
  worst controller-days, the configuration;
- ``report.md`` with the tables, ``rel_cost_diff_per_day.png`` and ``worst_<k>.png``: T_b and fan
  power on both envs for the k-th worst controller-day by |relative cost difference|.

Trust signal: ``per_day.csv`` also has ``outside_training_range_share`` (the fraction of the
surrogate run's steps with ``info["outside_training_range"]``) and ``mean_spread_k`` (the mean of
``info["surrogate_spread_k"]`` [K]; NaN without an ensemble). With an ensemble (``model_path`` a
list of checkpoints) the report adds ``spread_vs_error.png``: per step the members' spread against
the actual error |T_b surrogate - T_b truth| [K], and the per-day means, with Pearson's r of both
(:func:`spread_error_correlation`, also in ``summary.json`` under ``spread_vs_error``). On a plant's log
``per_day.csv`` also has ``truth_`` and ``surrogate_outside_log_range_share``: the fraction of each run's steps
outside what the log covered (:func:`agents.kpi.outside_log_shares`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
from scipy.stats import kendalltau

import coolingtower_env  # noqa: F401  (registers the env ids)
from coolingtower_env.utils.figures import pyplot, save_figure
from agents.baselines import Controller
from agents.control import controller_days
from agents.controllers import COMPARED_CONTROLLERS, make_controller
from agents.evaluation import EVALUATION_DAYS, env_id, run_on_days, save_comparison_figure
from agents.kpi import EpisodeLog, markdown_table, outside_log_shares
from agents.fidelity.open_loop import COMPARED_KPIS, compare_runs
from surrogates.exclusion import preset_excluded_days
from coolingtower_env.utils.files import atomic_write

__all__ = ["CONTROLLERS", "ClosedLoopResult", "QUICK_DAYS", "QUICK_MPC_KWARGS", "RANKING_KPIS", "closed_loop_totals",
           "describe_failure", "ranking_agreement", "run_closed_loop", "spread_error_correlation", "spread_errors",
           "totals_table", "write_report"]

CONTROLLERS = COMPARED_CONTROLLERS
"""The controllers of the report: ``constant-<fraction>`` is both fans at fraction x P_max."""
QUICK_DAYS = ("2017-01-27", "2017-07-11")
"""``--quick``: a winter and a summer evaluation day (January is where the bundled surrogate is worst)."""
QUICK_MPC_KWARGS: dict[str, Any] = {"horizon_h": 6.0, "max_iterations": 5, "first_iterations": 20}
"""``--quick``: an MPC with a 6 h horizon and few iterations (measured ~2-5 s per day and env; the default
MPC takes ~35 s of CPU)."""
RANKING_KPIS = {"reward_sum": False, "cost_eur": True}
"""KPI -> whether a lower total ranks better (cost) or a higher one (reward)."""
SIDES = ("truth", "surrogate")


@dataclasses.dataclass
class ClosedLoopResult:
    """What :func:`run_closed_loop` measured.

    Attributes:
        per_day: one row per controller and day (columns in the module docstring).
        logs: (controller, day) -> (truth log, surrogate log), the per-step records of both runs.
        preset: the tower preset of both envs (band and P_max, for the figures).
        config: what was run (days, controllers, model, ensemble_members, env kwargs, MPC kwargs), JSON-ready,
            and ``failures``: the runs that raised (controller, day, env, error), whose day is left out for
            that controller on both envs.
    """

    per_day: pd.DataFrame
    logs: dict[tuple[str, str], tuple[EpisodeLog, EpisodeLog]]
    preset: Any
    config: dict[str, Any]


def run_closed_loop(*, controllers: Sequence[str] = CONTROLLERS, agents: Mapping[str, Controller] | None = None,
                    days: Iterable[str] = EVALUATION_DAYS,
                    model_path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
                    env_kwargs: Mapping[str, Any] | None = None,
                    mpc_kwargs: Mapping[str, Any] | None = None, env_version: str = "v0") -> ClosedLoopResult:
    """Run every controller for one day from each of ``days`` on the truth and on the surrogate env.

    Args:
        controllers: names for :func:`make_controller`; each is built once per env.
        agents: further controllers by name (e.g. :func:`agents.rl.load_agent`), the same object on both envs.
        days: start days (midnights) of the one-day runs.
        model_path: the surrogate's checkpoint, a list of them (an ensemble), or None = the bundled PhyLSTM_WF.
        env_kwargs: keyword arguments of both envs (``weather``, ``price``, ``plant_log``, ``preset``, ...).
        mpc_kwargs: constructor arguments of the MPC.
        env_version: the envs' observation version (:data:`agents.evaluation.ENV_VERSIONS`).

    A run that raises (e.g. :class:`agents.evaluation.PhysicsRangeError`: the basin left the physics' range)
    drops that controller-day, is listed in ``config["failures"]``, and the rest carry on; RuntimeError
    naming every failure if no controller-day finished.
    """
    days = [str(day) for day in days]
    if not days:
        raise ValueError("days must name at least one start day")
    agents = dict(agents or {})
    names = list(controllers) + list(agents)
    if not names:
        raise ValueError("give at least one controller or agent")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"controller names must be unique, got {repeated} more than once")
    kwargs = dict(env_kwargs or {})
    envs = {"truth": gym.make(env_id("truth", env_version), **kwargs),
            "surrogate": gym.make(env_id("surrogate", env_version), model_path=model_path, **kwargs)}
    try:
        task = envs["truth"].unwrapped.task
        members = len(envs["surrogate"].unwrapped.models)
        steps_per_hour = round(3600.0 / task.control_interval_s)
        logged_kwargs = {"excluded_days": preset_excluded_days(kwargs.get("preset"))}
        built = {name: {side: agents[name] if name in agents else
                        make_controller(name, env, mpc_kwargs=mpc_kwargs, logged_kwargs=logged_kwargs)
                        for side, env in envs.items()} for name in names}
        skipped = {day for pair in built.values() for controller in pair.values()
                   for day in controller_days(controller, days)[1]}
        days, skipped_days = [day for day in days if day not in skipped], [day for day in days if day in skipped]
        if not days:
            raise ValueError(f"every day of {skipped_days} is one a controller skips (logged: the days its "
                             "calibration excluded): nothing to compare")
        rows, logs, failures = [], {}, []
        for name in names:
            for day in days:
                runs = {}
                for side, env in envs.items():
                    try:
                        runs[side] = run_on_days(env, built[name][side], [day], name=name)[0]
                    except Exception as error:  # noqa: BLE001 (one failed run must not lose the others: it is reported)
                        failures.append({"controller": name, "day": day, "env": side,
                                         "error": f"{type(error).__name__}: {error}"})
                        break
                if len(runs) < len(envs):
                    continue
                truth_log, surrogate_log = runs["truth"], runs["surrogate"]
                logs[name, day] = (truth_log, surrogate_log)
                rows.append({"controller": name, "day": day, **compare_runs(truth_log, surrogate_log, steps_per_hour),
                             "truth_compute_time_s": truth_log.compute_time_s,
                             "surrogate_compute_time_s": surrogate_log.compute_time_s,
                             "outside_training_range_share":
                                 float(surrogate_log.column("outside_training_range").mean()),
                             "mean_spread_k": float(surrogate_log.column("surrogate_spread_k").mean()) if members > 1
                             else math.nan,
                             **{f"{side}_outside_log_range_share": outside_log_shares({name: [log]})[name]["share"]
                                for side, log in (("truth", truth_log), ("surrogate", surrogate_log))
                                if kwargs.get("plant_log")}})
    finally:
        for env in envs.values():
            env.close()
    model = ("bundled" if model_path is None else str(model_path) if isinstance(model_path, (str, os.PathLike))
             else [str(path) for path in model_path])
    if not rows:
        raise RuntimeError("closed loop: every run failed: " + "; ".join(describe_failure(item) for item in failures))
    config = {"days": days, "skipped_days": skipped_days, "controllers": names, "model": model,
              "ensemble_members": members, "env_version": env_version,
              "env_kwargs": {key: str(value) for key, value in kwargs.items()}, "mpc_kwargs": dict(mpc_kwargs or {}),
              "failures": failures}
    return ClosedLoopResult(per_day=pd.DataFrame(rows), logs=logs, preset=task.preset, config=config)


def describe_failure(failure: Mapping[str, str]) -> str:
    """One failed run of ``config["failures"]`` as a line: controller, day, env and the error."""
    return f"{failure['controller']} on {failure['day']} ({failure['env']} env): {failure['error']}"


def _relative(diff: pd.Series, truth: pd.Series) -> pd.Series:
    """diff / |truth|, NaN where the truth is 0."""
    return diff / truth.abs().where(truth != 0)


def closed_loop_totals(per_day: pd.DataFrame) -> pd.DataFrame:
    """Per controller (index, in first-seen order): sums over the days, relative differences and ranks."""
    summed = [f"{side}_{kpi}" for kpi in COMPARED_KPIS for side in (*SIDES, "diff")]
    groups = per_day.groupby("controller", sort=False)
    totals = groups[summed + [f"{side}_compute_time_s" for side in SIDES]].sum()
    for kpi in COMPARED_KPIS:
        totals[f"rel_diff_{kpi}"] = _relative(totals[f"diff_{kpi}"], totals[f"truth_{kpi}"])
    totals["max_abs_daily_rel_diff_cost_eur"] = groups["rel_diff_cost_eur"].agg(lambda values: values.abs().max())
    totals["mean_mae_basin_temp_k"] = groups["mae_basin_temp_k_run"].mean()
    totals["days"] = groups.size()
    for kpi, lower_is_better in RANKING_KPIS.items():
        for side in SIDES:
            totals[f"rank_{side}_{kpi}"] = totals[f"{side}_{kpi}"].rank(ascending=lower_is_better, method="min")
    return totals


def ranking_agreement(totals: pd.DataFrame, kpi: str) -> tuple[float, float]:
    """(Kendall tau, its p-value) of the controllers' ranks by ``kpi`` on the truth vs on the surrogate."""
    if kpi not in RANKING_KPIS:
        raise ValueError(f"kpi must be one of {sorted(RANKING_KPIS)}, got {kpi!r}")
    result = kendalltau(totals[f"rank_truth_{kpi}"], totals[f"rank_surrogate_{kpi}"])
    return float(result.statistic), float(result.pvalue)


def spread_errors(result: ClosedLoopResult) -> pd.DataFrame:
    """Per surrogate step of every controller-day: ``spread_k`` (``info["surrogate_spread_k"]``)
    and ``error_k`` (|T_b surrogate - T_b truth| at the step's end) [K], with controller and day."""
    frames = [pd.DataFrame({"controller": name, "day": day, "spread_k": surrogate.column("surrogate_spread_k"),
                            "error_k": np.abs(surrogate.column("basin_temp_c") - truth.column("basin_temp_c"))})
              for (name, day), (truth, surrogate) in result.logs.items()]
    return pd.concat(frames, ignore_index=True)


def _pearson(x: pd.Series, y: pd.Series) -> float:
    """Pearson's r, NaN when it is undefined (fewer than 2 points or a constant series)."""
    if len(x) < 2 or x.std() == 0 or y.std() == 0:
        return math.nan
    return float(np.corrcoef(x, y)[0, 1])


def spread_error_correlation(errors: pd.DataFrame) -> dict[str, float]:
    """Pearson's r of spread vs error over the steps of :func:`spread_errors` and over the
    controller-days' means, with the counts."""
    days = errors.groupby(["controller", "day"], sort=False)[["spread_k", "error_k"]].mean()
    return {"pearson_r_steps": _pearson(errors["spread_k"], errors["error_k"]), "steps": len(errors),
            "pearson_r_days": _pearson(days["spread_k"], days["error_k"]), "controller_days": len(days)}


def _save_spread_figure(errors: pd.DataFrame, correlation: Mapping[str, float], path: Path) -> None:
    plt = pyplot()

    days = errors.groupby(["controller", "day"], sort=False)[["spread_k", "error_k"]].mean()
    figure, axis = plt.subplots(figsize=(6.5, 5))
    axis.scatter(errors["spread_k"], errors["error_k"], s=4, alpha=0.3, color="tab:blue", label="step")
    axis.scatter(days["spread_k"], days["error_k"], s=30, color="tab:red", edgecolor="black", lw=0.5,
                 label="controller-day mean")
    axis.set_xlabel("ensemble spread of T_b (std of the members) [K]")
    axis.set_ylabel("|T_b surrogate - T_b truth| [K]")
    axis.set_title(f"Spread vs actual error: r = {correlation['pearson_r_steps']:.2f} per step, "
                   f"{correlation['pearson_r_days']:.2f} per day", fontsize=10)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    save_figure(figure, path)


def _worst_days(per_day: pd.DataFrame, count: int) -> pd.DataFrame:
    """The ``count`` controller-days with the largest |relative cost difference|."""
    order = per_day["rel_diff_cost_eur"].abs().sort_values(ascending=False, na_position="last").index
    return per_day.loc[order[:count]]


def _percent(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{100.0 * value:+.2f} %"


def _number(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:,.2f}"


def totals_table(totals: pd.DataFrame) -> str:
    """The main columns of :func:`closed_loop_totals` as a Markdown table (costs in EUR, differences in %)."""
    table = pd.DataFrame({
        "truth cost [EUR]": totals["truth_cost_eur"].map(_number),
        "surrogate cost [EUR]": totals["surrogate_cost_eur"].map(_number),
        "cost diff [EUR]": totals["diff_cost_eur"].map(_number),
        "cost diff": totals["rel_diff_cost_eur"].map(_percent),
        "worst day's cost diff": totals["max_abs_daily_rel_diff_cost_eur"].map(lambda v: _percent(v)[1:]),
        "truth reward": totals["truth_reward_sum"].map(_number),
        "surrogate reward": totals["surrogate_reward_sum"].map(_number),
        "reward diff": totals["rel_diff_reward_sum"].map(_percent),
        "truth K·h": totals["truth_violation_kh"].map(_number),
        "surrogate K·h": totals["surrogate_violation_kh"].map(_number),
        "T_b MAE [K]": totals["mean_mae_basin_temp_k"].map(lambda v: f"{v:.3f}")})
    return markdown_table(table, "controller", str)


def _correlation(value: float) -> str:
    return "undefined" if not math.isfinite(value) else f"{value:.3f}"


def _spread_text(correlation: Mapping[str, float] | None) -> list[str]:
    """The report's trust-signal section."""
    lines = ["## Ensemble spread vs actual error", ""]
    if correlation is None:
        return lines + ["One surrogate model: no spread. Give an ensemble (`--model` repeated) to relate the "
                        "members' spread to the error against the truth.", ""]
    return lines + [f"Pearson's r of the spread (std of the members' T_b) and |T_b surrogate - T_b truth|: "
                    f"{_correlation(correlation['pearson_r_steps'])} over {correlation['steps']} steps, "
                    f"{_correlation(correlation['pearson_r_days'])} over {correlation['controller_days']} "
                    "controller-day means.", "", "![spread vs error](spread_vs_error.png)", ""]


def _report_text(result: ClosedLoopResult, totals: pd.DataFrame, agreement: Mapping[str, tuple[float, float]],
                 worst: pd.DataFrame, figures: Sequence[str], correlation: Mapping[str, float] | None) -> str:
    config = result.config
    ranks = pd.DataFrame({f"{side} by {kpi}": totals[f"rank_{side}_{kpi}"].map(lambda v: f"{v:.0f}")
                          for kpi in RANKING_KPIS for side in SIDES})
    daily = result.per_day.pivot(index="day", columns="controller", values="rel_diff_cost_eur")
    daily = daily[list(totals.index)].map(_percent)
    seconds = totals[[f"{side}_compute_time_s" for side in SIDES]].map(lambda v: f"{v:.1f}")
    seconds.columns = [f"{side} [s]" for side in SIDES]
    env_kwargs = ", ".join(f"{key}={value}" for key, value in config["env_kwargs"].items()) or "defaults"
    lines = [f"# Closed-loop fidelity: surrogate vs truth, {len(config['days'])} day(s)", "",
             f"Surrogate checkpoint: {config['model']}; env arguments: {env_kwargs}; MPC arguments: "
             f"{config['mpc_kwargs'] or 'defaults'}. Every controller runs one day from each start on both envs, "
             "from the same state, reacting to the env it runs on. Differences are surrogate minus truth, "
             "relative ones divided by |truth|."
             + (f" Left out: {', '.join(config['skipped_days'])}, the days the calibration excluded, which `logged` "
                "skips." if config.get("skipped_days") else ""), "",
             "## Totals over the days", "", totals_table(totals), "",
             "## Ranking (1 = best: highest total reward, lowest total cost)", "",
             markdown_table(ranks, "controller", str), ""]
    lines += [f"- Kendall tau by {kpi}: " + (f"{tau:.3f} (p = {p_value:.3g})" if math.isfinite(tau) else
                                             "undefined (one controller)") for kpi, (tau, p_value) in agreement.items()]
    lines += ["", "## Relative cost difference per day", "", markdown_table(daily, "day", str), "",
              "![relative cost difference per day](rel_cost_diff_per_day.png)", "",
              "## Worst controller-days (by |relative cost difference|)", ""]
    for rank, ((_, row), figure) in enumerate(zip(worst.iterrows(), figures), start=1):
        lines += [f"{rank}. {row['controller']} on {row['day']}: cost {row['truth_cost_eur']:,.2f} EUR on the truth, "
                  f"{row['surrogate_cost_eur']:,.2f} EUR on the surrogate ({_percent(row['rel_diff_cost_eur'])}); "
                  f"T_b MAE {row['mae_basin_temp_k_run']:.3f} K", "", f"   ![{row['controller']} {row['day']}]({figure})",
                  ""]
    if config.get("failures"):
        lines += ["## Failed runs (left out above: that controller's totals cover fewer days)", "",
                  *[f"- {describe_failure(failure)}" for failure in config["failures"]], ""]
    lines += _spread_text(correlation)
    lines += ["## Compute time (controller + env, all days)", "", markdown_table(seconds, "controller", str), ""]
    return "\n".join(lines)


def _save_daily_figure(per_day: pd.DataFrame, path: Path) -> None:
    plt = pyplot()

    days = list(dict.fromkeys(per_day["day"]))
    figure, axis = plt.subplots(figsize=(11, 4.5))
    for name, rows in per_day.groupby("controller", sort=False):
        axis.plot([days.index(day) for day in rows["day"]], 100.0 * rows["rel_diff_cost_eur"], marker="o", ms=4,
                  lw=1.0, label=name)
    for bound in (-2.0, 2.0):  # the per-day target
        axis.axhline(bound, color="grey", lw=0.8, ls="--")
    axis.axhline(0.0, color="black", lw=0.6)
    axis.set_xticks(range(len(days)), days, rotation=45, ha="right", fontsize=8)
    axis.set_ylabel("cost difference, surrogate - truth [%]")
    axis.set_title("Closed loop: relative cost difference per controller and day (dashed: ±2 %)")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8, ncol=4, loc="best")
    figure.tight_layout()
    save_figure(figure, path)


def _json_ready(value: Any) -> Any:
    """NaN and inf as None (strict JSON), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _json_ready(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_json_ready(item) for item in value]
    return value


def write_report(result: ClosedLoopResult, out_dir: str | os.PathLike[str], worst_count: int = 4) -> dict[str, Any]:
    """Write the module docstring's files into ``out_dir``; returns the summary (as ``summary.json``)."""
    if isinstance(worst_count, bool) or not isinstance(worst_count, int) or worst_count < 0:
        raise ValueError(f"worst_count must be an int >= 0, got {worst_count!r}")
    out = Path(out_dir)
    totals = closed_loop_totals(result.per_day)
    agreement = {kpi: ranking_agreement(totals, kpi) for kpi in RANKING_KPIS}
    worst = _worst_days(result.per_day, worst_count)
    figures = [f"worst_{rank}.png" for rank in range(1, len(worst) + 1)]
    for figure, (_, row) in zip(figures, worst.iterrows()):
        truth_log, surrogate_log = result.logs[row["controller"], row["day"]]
        save_comparison_figure({"truth": truth_log, "surrogate": surrogate_log}, result.preset, out / figure,
                               title=f"{row['controller']} on {row['day']}, closed loop: cost "
                                     f"{row['truth_cost_eur']:,.0f} EUR on the truth, "
                                     f"{row['surrogate_cost_eur']:,.0f} EUR on the surrogate "
                                     f"({_percent(row['rel_diff_cost_eur'])})", zoom_basin_temp=True)
    _save_daily_figure(result.per_day, out / "rel_cost_diff_per_day.png")
    correlation = None
    if result.config["ensemble_members"] > 1:
        errors = spread_errors(result)
        correlation = spread_error_correlation(errors)
        _save_spread_figure(errors, correlation, out / "spread_vs_error.png")
    summary = _json_ready({
        **result.config,
        "kendall_tau": {kpi: {"tau": tau, "p_value": p_value} for kpi, (tau, p_value) in agreement.items()},
        "worst": [{"controller": row["controller"], "day": row["day"], "rel_diff_cost_eur": row["rel_diff_cost_eur"],
                   "figure": figure} for figure, (_, row) in zip(figures, worst.iterrows())],
        "compute_time_s": {side: float(totals[f"{side}_compute_time_s"].sum()) for side in SIDES},
        "spread_vs_error": correlation})
    report = _report_text(result, totals, agreement, worst, figures, correlation)
    atomic_write({out / "per_day.csv": lambda temp: result.per_day.to_csv(temp, index=False),
                  out / "totals.csv": lambda temp: totals.to_csv(temp, index_label="controller"),
                  out / "summary.json": lambda temp: temp.write_text(json.dumps(summary, indent=2), encoding="utf-8"),
                  out / "report.md": lambda temp: temp.write_text(report, encoding="utf-8")})
    return summary
