"""Rewrite the results that README.md and docs/guide quote from the committed result files they come from.

    python scripts/doc_numbers.py            # rewrite every marked number and table in place
    python scripts/doc_numbers.py --check    # exit 1 if a page differs from its sources

A quoted result sits between markers that do not render, ``<!-- n:NAME -->0.583<!-- /n -->``, and
NAME is a key of :data:`NUMBERS`: the file the value is read from (a result file of a run under
docs/, a checkpoint's summary, or results/measured.json for what only BENCHMARKS.md recorded), how
it is read and how it is printed. A whole table sits between ``<!-- table:NAME -->`` and
``<!-- /table -->`` lines and is :data:`TABLES`' NAME. tests/test_doc_numbers.py fails on a marked
number that differs from its source, on an unknown name, and on a number with a result's unit or
after a score word (:data:`RESULT_NUMBER`, :func:`result_numbers`) that is neither marked nor on
:data:`NOT_RESULTS`, the short list of numbers that are settings, definitions or targets.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from agents.benchmark.stats import TARGET_IQM
from coolingtower_env.utils.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
GENERATED_PAGES = ("cli.md", "layout.md")
"""docs/guide pages written from the code by their own scripts (cli_reference.py, layout_reference.py)."""


def pages(root: Path = ROOT) -> list[Path]:
    """The pages whose quoted results must have a source: README.md and docs/guide/*.md but the generated ones."""
    guide = sorted(p for p in (root / "docs" / "guide").glob("*.md") if p.name not in GENERATED_PAGES)
    return [root / "README.md", *guide]


# --- reading the result files ---------------------------------------------------------------------

Reader = Callable[[Path], float]


def _walk(value: Any, keys: tuple[Any, ...], where: str) -> Any:
    for key in keys:
        try:
            value = value[key]
        except (KeyError, IndexError, TypeError) as error:
            raise ValueError(f"{where}: no key {key!r} on the path {keys!r}") from error
    return value


def json_at(path: str, *keys: Any) -> Reader:
    """The number at ``keys`` in the JSON file ``path`` (relative to the repository)."""
    return lambda root: float(_walk(json.loads((root / path).read_text(encoding="utf-8")), keys, path))


def csv_cell(path: str, column: str, **where: Any) -> Reader:
    """The ``column`` of the one row of the CSV ``path`` whose columns equal ``where``."""
    def read(root: Path) -> float:
        table = pd.read_csv(root / path)
        rows = table.loc[(table[list(where)] == pd.Series(where)).all(axis=1), column]
        if len(rows) != 1:
            raise ValueError(f"{path}: {len(rows)} rows match {where}, expected 1")
        return float(rows.iloc[0])
    return read


def json_sum(pattern: str, key: str) -> Reader:
    """The sum of ``key`` over the JSON files that match the glob ``pattern`` (a missing or null key counts 0)."""
    def read(root: Path) -> float:
        files = sorted(root.glob(pattern))
        if not files:
            raise ValueError(f"no file matches {pattern}")
        return float(sum(json.loads(f.read_text(encoding="utf-8")).get(key) or 0.0 for f in files))
    return read


def checkpoint_at(path: str, *keys: Any) -> Reader:
    """The number at ``keys`` in the metadata of the safetensors checkpoint ``path`` (what ``surrogates.load`` reads)."""
    def read(root: Path) -> float:
        from safetensors import safe_open

        with safe_open(root / path, "np") as checkpoint:
            metadata = json.loads(checkpoint.metadata()["coolingtower"])
        return float(_walk(metadata, keys, path))
    return read


def scaled(read: Reader, factor: float) -> Reader:
    """``read``'s number times ``factor`` (a unit change: s to min, a fraction to %)."""
    return lambda root: read(root) * factor


def task_check_saving_pct(against: str | None) -> Reader:
    """How much less the MPC costs [%] than ``against`` (None: the constant power of the best reward) over the
    20 evaluation days of docs/agents/task_check/task_check.csv."""
    def read(root: Path) -> float:
        totals = pd.read_csv(root / TASK_CHECK).groupby("controller")[["cost_eur", "reward_sum"]].sum()
        other = against or totals.loc[totals.index.str.startswith("constant-"), "reward_sum"].idxmax()
        return 100.0 * (1.0 - totals.loc["mpc", "cost_eur"] / totals.loc[other, "cost_eur"])
    return read


def tuning_best_score(algorithm: str) -> Reader:
    """The best validation score of ``algorithm``'s trials in docs/agents/tuning/trials.csv."""
    def read(root: Path) -> float:
        trials = pd.read_csv(root / TUNING_TRIALS)
        return float(trials.loc[trials["algorithm"] == algorithm, "validation_score"].max())
    return read


def training_rate_k(root: Path) -> float:
    """The README main job's mean training rate [thousand steps/s]: its steps over its training time."""
    job = json.loads((root / MEASURED).read_text(encoding="utf-8"))["readme_main_job"]
    return job["timesteps"] / job["train_s"] / 1000.0


def vector_speedup(bound: str) -> Reader:
    """The ``"min"`` or ``"max"`` over the off-policy algorithms of their env steps per CPU second on 16 sub-envs
    with one gradient step per vector step over one env with one update per env step (results/measured.json)."""
    def read(root: Path) -> float:
        rates = json.loads((root / MEASURED).read_text(encoding="utf-8"))["off_policy_vector_env"]["env_steps_per_cpu_s"]
        before, after = rates["1 env, 1 update per env step"], rates["16 envs, 1 gradient step per vector step"]
        ratios = [after[algorithm] / before[algorithm] for algorithm in before]
        return {"min": min, "max": max}[bound](ratios)
    return read


def relative_std_error_pct(plant: str, field: str) -> Reader:
    """A calibrated parameter's standard error over its value [%], docs/real_plant/calibration_vs_truth.csv."""
    def read(root: Path) -> float:
        return 100.0 * (csv_cell(CALIBRATION_VS_TRUTH, "std_error", plant=plant, field=field)(root)
                        / csv_cell(CALIBRATION_VS_TRUTH, "calibrated", plant=plant, field=field)(root))
    return read


def surrogate_worst_day(controller: str, day: str) -> Reader:
    """The relative cost difference [%] of ``controller`` on ``day`` among the closed loop's worst controller-days."""
    def read(root: Path) -> float:
        worst = json.loads((root / CLOSED_LOOP / "summary.json").read_text(encoding="utf-8"))["worst"]
        rows = [w["rel_diff_cost_eur"] for w in worst if w["controller"] == controller and w["day"] == day]
        if len(rows) != 1:
            raise ValueError(f"{CLOSED_LOOP}/summary.json: {len(rows)} worst entries for {controller} on {day}")
        return 100.0 * rows[0]
    return read


RULES = ("constant-0.1", "constant-0.2", "constant-0.3", "constant-0.5", "thermostat", "wet-bulb-approach")
"""The closed loop's six rule controllers."""


def closed_loop_compute_s(controllers: tuple[str, ...], how: str) -> Reader:
    """The closed loop's compute time [s] of ``controllers`` over its days and both envs: their ``"sum"``, or the
    ``"mean"`` of one day on one env (docs/surrogate/closed_loop/per_day.csv)."""
    def read(root: Path) -> float:
        days = pd.read_csv(root / CLOSED_LOOP / "per_day.csv")
        times = days.loc[days["controller"].isin(controllers), ["truth_compute_time_s", "surrogate_compute_time_s"]]
        return float(times.to_numpy().sum() if how == "sum" else times.to_numpy().mean())
    return read


def largest_total_cost_diff_pct(root: Path) -> float:
    """The closed loop's largest |total relative cost difference| over the controllers [%]."""
    return 100.0 * pd.read_csv(root / CLOSED_LOOP / "totals.csv")["rel_diff_cost_eur"].abs().max()


@dataclass(frozen=True)
class Number:
    """A quoted result: the file it comes from, how it is read, how it is printed."""

    source: str
    """The file (or glob) the value is read from, relative to the repository."""
    read: Reader
    fmt: str
    """A ``str.format`` template of one value, e.g. ``"{:.3f}"``."""

    def text(self, root: Path = ROOT) -> str:
        """The number as the pages print it."""
        return self.fmt.format(self.read(root))


BENCHMARK = "docs/agents/benchmark"
TD3_150K = f"{BENCHMARK}/td3_150k"
WEATHER_VARIABILITY = f"{BENCHMARK}/weather_variability"
TASK_CHECK = "docs/agents/task_check/task_check.csv"
TUNING_TRIALS = "docs/agents/tuning/trials.csv"
REAL_PLANT = "docs/real_plant/results.json"
PLANT_BENCHMARK = "docs/real_plant/benchmark"
PLANT_SAVINGS = f"{PLANT_BENCHMARK}/savings.csv"
CALIBRATION_VS_TRUTH = "docs/real_plant/calibration_vs_truth.csv"
CLOSED_LOOP = "docs/surrogate/closed_loop"
BUNDLED = "surrogates/checkpoints/phylstm_wf_weather_rich.json"
BUNDLED_WEIGHTS = "surrogates/checkpoints/phylstm_wf_weather_rich.safetensors"
MEASURED = "results/measured.json"
FIGURE = "docs/figures/day_mpc_wet_bulb.json"


def figure(controller: str, key: str, fmt: str) -> Number:
    """A number of the README's figure (scripts/readme_figure.py writes them beside the PNG)."""
    return Number(FIGURE, json_at(FIGURE, controller, key), fmt)


def iqm(directory: str, controller: str, train_env: str, column: str = "iqm", climate: str = "greensboro",
        fmt: str = "{:.3f}") -> Number:
    """An IQM score (or a CI bound) of a benchmark's aggregates.csv."""
    path = f"{directory}/aggregates.csv"
    return Number(path, csv_cell(path, column, controller=controller, train_env=train_env, climate=climate), fmt)


def measured(*keys: Any, fmt: str) -> Number:
    """A value of results/measured.json (copied from BENCHMARKS.md, with its command and date)."""
    return Number(MEASURED, json_at(MEASURED, *keys), fmt)


def real_plant_mae(plant: str, model: str, horizon: str = "24 h") -> Number:
    """A held-out MAE [K] of docs/real_plant's run."""
    return Number(REAL_PLANT, json_at(REAL_PLANT, plant, "held_out_mae_k", model, horizon), "{:.3f}")


def tuning(algorithm: str, fmt: str = "{:.3f}") -> Number:
    """The best validation score of ``algorithm``'s tuning trials."""
    return Number(TUNING_TRIALS, tuning_best_score(algorithm), fmt)


NUMBERS: dict[str, Number] = {
    # the README's figure
    "figure_mpc_fan_kw": figure("mpc", "mean_fan_power_kw", "{:.0f}"),
    "figure_rule_fan_kw": figure("wet-bulb-approach", "mean_fan_power_kw", "{:.0f}"),
    "figure_cooler_min_k": figure("mpc", "cooler_than_rule_min_k", "{:.1f}"),
    "figure_cooler_max_k": figure("mpc", "cooler_than_rule_max_k", "{:.1f}"),
    "figure_mpc_fan_mwh": figure("mpc", "fan_energy_mwh", "{:.2f}"),
    "figure_rule_fan_mwh": figure("wet-bulb-approach", "fan_energy_mwh", "{:.2f}"),
    "figure_mpc_cost_eur": figure("mpc", "cost_eur", "{:,.0f}"),
    "figure_rule_cost_eur": figure("wet-bulb-approach", "cost_eur", "{:,.0f}"),
    "figure_mpc_before_07_kw": figure("mpc", "mean_fan_power_kw_before_07", "{:.0f}"),
    "figure_mpc_before_17_kw": figure("mpc", "mean_fan_power_kw_before_17", "{:.0f}"),
    "figure_mpc_late_peak_kw": figure("mpc", "mean_fan_power_kw_late_peak", "{:.0f}"),
    # the benchmark (docs/agents/benchmark and its td3_150k, weather_variability runs)
    "td3_150k_iqm": iqm(TD3_150K, "td3", "surrogate"),
    "td3_150k_ci_low": iqm(TD3_150K, "td3", "surrogate", "ci_low"),
    "td3_150k_ci_high": iqm(TD3_150K, "td3", "surrogate", "ci_high"),
    "td3_150k_truth_iqm": iqm(TD3_150K, "td3", "truth"),
    "td3_50k_iqm": iqm(BENCHMARK, "td3", "surrogate"),
    "td3_50k_target_gap": Number(f"{BENCHMARK}/aggregates.csv",
                                 lambda root: TARGET_IQM - iqm(BENCHMARK, "td3", "surrogate").read(root), "{:.3f}"),
    "wv_tqc_residual_truth_before": iqm(BENCHMARK, "tqc+residual", "truth"),
    "wv_tqc_residual_truth_after": iqm(WEATHER_VARIABILITY, "tqc+residual", "truth"),
    "wv_tqc_residual_surrogate_before": iqm(BENCHMARK, "tqc+residual", "surrogate"),
    "wv_tqc_residual_surrogate_after": iqm(WEATHER_VARIABILITY, "tqc+residual", "surrogate"),
    "benchmark_wall_min": Number(f"{BENCHMARK}/run_info.json",
                                 scaled(json_at(f"{BENCHMARK}/run_info.json", "all_calls_wall_s"), 1 / 60), "{:.0f}"),
    "benchmark_cpu_s": Number(f"{BENCHMARK}/jobs/*.json", json_sum(f"{BENCHMARK}/jobs/*.json", "cpu_s"), "{:,.0f}"),
    "benchmark_cpu_h": Number(f"{BENCHMARK}/jobs/*.json", scaled(json_sum(f"{BENCHMARK}/jobs/*.json", "cpu_s"), 1 / 3600),
                              "{:.2f}"),
    "benchmark_cpu_h_2_cores": Number(f"{BENCHMARK}/jobs/*.json",
                                      scaled(json_sum(f"{BENCHMARK}/jobs/*.json", "cpu_s"), 1 / 7200), "{:.2f}"),
    "vector_speedup_min": Number(MEASURED, vector_speedup("min"), "{:.0f}"),
    "vector_speedup_max": Number(MEASURED, vector_speedup("max"), "{:.0f}"),
    "ppo_2m_iqm": measured("ppo_2m_benchmark", "iqm_surrogate_trained", fmt="{:.3f}"),
    # the tuning study
    "tuning_tqc": tuning("tqc"), "tuning_td3": tuning("td3"), "tuning_sac": tuning("sac"),
    "tuning_dqn": tuning("dqn"), "tuning_ppo": tuning("ppo"),
    "tuning_tqc_2": tuning("tqc", "{:.2f}"), "tuning_td3_2": tuning("td3", "{:.2f}"),
    "tuning_sac_2": tuning("sac", "{:.2f}"), "tuning_dqn_2": tuning("dqn", "{:.2f}"),
    "tuning_ppo_2": tuning("ppo", "{:.2f}"),
    # the task check
    "mpc_saving_best_constant_pct": Number(TASK_CHECK, task_check_saving_pct(None), "{:.1f}"),
    "mpc_saving_thermostat_pct": Number(TASK_CHECK, task_check_saving_pct("thermostat"), "{:.1f}"),
    # the README main job and test suite (results/measured.json, from BENCHMARKS.md)
    "main_job_total_s": measured("readme_main_job", "total_s", fmt="{:.0f}"),
    "main_job_install_s": measured("readme_main_job", "install_s", fmt="{:.0f}"),
    "main_job_train_s": measured("readme_main_job", "train_s", fmt="{:.1f}"),
    "advise_week_wall_s": measured("advise_week", "wall_s", fmt="{:.1f}"),
    "onnx_us_per_observation": Number("results/bench_policy.json",
                                      json_at("results/bench_policy.json", "onnx_us_per_observation"), "{:.1f}"),
    "sb3_us_per_observation": Number("results/bench_policy.json",
                                     json_at("results/bench_policy.json", "sb3_us_per_observation"), "{:.0f}"),
    "main_job_rate_ksteps_per_s": Number(MEASURED, training_rate_k, "{:.2f}"),
    "main_job_reward_agent": measured("readme_main_job", "week_reward_eur", "agent", fmt="{:,.0f}"),
    "main_job_reward_wet_bulb": measured("readme_main_job", "week_reward_eur", "wet-bulb-approach", fmt="{:,.0f}"),
    "main_job_reward_thermostat": measured("readme_main_job", "week_reward_eur", "thermostat", fmt="{:,.0f}"),
    "suite_tests": measured("readme_test_suite", "tests_passed", fmt="{:.0f}"),
    "suite_pytest_s": measured("readme_test_suite", "pytest_s", fmt="{:.0f}"),
    "suite_with_install_s": measured("readme_test_suite", "with_install_s", fmt="{:.0f}"),
    # docs/real_plant (the faulty synthetic plant, seed 0, and the clean one)
    "plant_white_box_24h": Number(REAL_PLANT, json_at(REAL_PLANT, "faulty, seed 0", "held_out_mae_k",
                                                      "calibrated white box", "24 h"), "{:.2f}"),
    "plant_white_box_24h_3": real_plant_mae("faulty, seed 0", "calibrated white box"),
    "plant_phylstm_24h": real_plant_mae("faulty, seed 0", "PhyLSTM_WF on its preset"),
    "plant_lstm_24h": real_plant_mae("faulty, seed 0", "LSTM (same inputs and budget)"),
    "plant3_phylstm_24h": real_plant_mae("faulty, seed 3", "PhyLSTM_WF on its preset"),
    "plant_hybrid_24h": real_plant_mae("faulty, seed 0", "Hybrid"),
    "plant3_hybrid_24h": real_plant_mae("faulty, seed 3", "Hybrid"),
    "plant_approach_gain": Number(REAL_PLANT, json_at(REAL_PLANT, "faulty, seed 0", "models", "Hybrid", "approach_map",
                                                      "gain"), "{:.2f}"),
    "plant_approach_offset_k": Number(REAL_PLANT, json_at(REAL_PLANT, "faulty, seed 0", "models", "Hybrid",
                                                          "approach_map", "offset_k"), "{:.2f}"),
    # the full plant benchmark of issue 39 (docs/real_plant/benchmark)
    "plant_td3_surrogate_iqm": iqm(PLANT_BENCHMARK, "td3", "surrogate", climate="plant"),
    "plant_td3_truth_iqm": iqm(PLANT_BENCHMARK, "td3", "truth", climate="plant"),
    "plant_td3_truth_saving_pct": Number(PLANT_SAVINGS, csv_cell(PLANT_SAVINGS, "saving_pct", controller="td3",
                                                                 train_env="truth", against="logged"), "{:.1f}"),
    "plant_td3_surrogate_saving_pct": Number(PLANT_SAVINGS, csv_cell(PLANT_SAVINGS, "saving_pct", controller="td3",
                                                                     train_env="surrogate", against="logged"),
                                             "{:.1f}"),
    "plant_mpc_saving_pct": Number(PLANT_SAVINGS, csv_cell(PLANT_SAVINGS, "saving_pct", controller="mpc",
                                                           against="logged"), "{:.1f}"),
    "plant_benchmark_mpc_min": Number(f"{PLANT_BENCHMARK}/run_info.json", scaled(json_at(
        f"{PLANT_BENCHMARK}/run_info.json", "job_wall_s", "mpc"), 1 / 60), "{:.0f}"),
    "plant3_lstm_24h": real_plant_mae("faulty, seed 3", "LSTM (same inputs and budget)"),
    "clean_plant_white_box_24h": real_plant_mae("clean, seed 0", "calibrated white box"),
    "clean_plant_phylstm_24h": real_plant_mae("clean, seed 0", "PhyLSTM_WF on its preset"),
    "plant_load_scale_low_pct": Number(CALIBRATION_VS_TRUTH, scaled(csv_cell(
        CALIBRATION_VS_TRUTH, "relative_error", plant="faulty, seed 0", field="load_scale"), -100.0), "{:.0f}"),
    "plant_volume_error_pct": Number(CALIBRATION_VS_TRUTH, scaled(csv_cell(
        CALIBRATION_VS_TRUTH, "relative_error", plant="faulty, seed 0", field="basin_volume_m3"), 100.0), "{:+.0f}"),
    "plant3_volume_error_pct": Number(CALIBRATION_VS_TRUTH, scaled(csv_cell(
        CALIBRATION_VS_TRUTH, "relative_error", plant="faulty, seed 3", field="basin_volume_m3"), 100.0), "{:+.0f}"),
    "plant3_volume_se_pct": Number(CALIBRATION_VS_TRUTH, relative_std_error_pct(
        "faulty, seed 3", "basin_volume_m3"), "{:.1f}"),
    "plant3_sensor_lag_min": Number(CALIBRATION_VS_TRUTH, csv_cell(
        CALIBRATION_VS_TRUTH, "calibrated", plant="faulty, seed 3", field="sensor_lag_min"), "{:.1f}"),
    "plant3_sensor_lag_true_min": Number(CALIBRATION_VS_TRUTH, csv_cell(
        CALIBRATION_VS_TRUTH, "true", plant="faulty, seed 3", field="sensor_lag_min"), "{:.0f}"),
    "plant3_white_box_24h": real_plant_mae("faulty, seed 3", "calibrated white box"),
    "plant_fan2_flow_ratio": Number(CALIBRATION_VS_TRUTH, csv_cell(
        CALIBRATION_VS_TRUTH, "calibrated", plant="faulty, seed 0", field="fan2_flow_ratio"), "{:.2f}"),
    "plant_fouling_pct": Number(CALIBRATION_VS_TRUTH, scaled(csv_cell(
        CALIBRATION_VS_TRUTH, "calibrated", plant="faulty, seed 0", field="fouling_per_30d"), 100.0), "{:.1f}"),
    "plant_fouling_se_pct": Number(CALIBRATION_VS_TRUTH, scaled(csv_cell(
        CALIBRATION_VS_TRUTH, "std_error", plant="faulty, seed 0", field="fouling_per_30d"), 100.0), "{:.1f}"),
    "plant_import_s": Number(REAL_PLANT, json_at(REAL_PLANT, "wall_s", "faulty0: import-log"), "{:.0f}"),
    "plant_calibrate_clean_s": Number(REAL_PLANT, json_at(REAL_PLANT, "wall_s", "clean0: calibrate"), "{:.0f}"),
    "plant_calibrate_faulty_s": Number(REAL_PLANT, json_at(REAL_PLANT, "wall_s", "faulty0: calibrate"), "{:.0f}"),
    "plant_train_phylstm_min": Number(REAL_PLANT, scaled(json_at(REAL_PLANT, "wall_s", "faulty0: train phylstm_wf"),
                                                         1 / 60), "{:.0f}"),
    # the paper's study and its budget check
    "study_wall_min": Number("docs/study/run_info.json", scaled(json_at("docs/study/run_info.json", "wall_s"), 1 / 60),
                             "{:.0f}"),
    "budget_check_wall_h": Number("docs/study/budget_check/run_info.json",
                                  scaled(json_at("docs/study/budget_check/run_info.json", "wall_s"), 1 / 3600), "{:.1f}"),
    # the bundled surrogate
    "bundled_training_s": Number(BUNDLED, json_at(BUNDLED, "training_seconds"), "{:.0f}"),
    "bundled_fan_range_top_kw": Number(BUNDLED_WEIGHTS, checkpoint_at(
        BUNDLED_WEIGHTS, "model", "training", "data", "fan_power_range_kw", 1), "{:.2f}"),
    "bundled_rich_1h": measured("bundled_open_loop", "mae_k", "rich", 0, fmt="{:.3f}"),
    "bundled_rich_24h": measured("bundled_open_loop", "mae_k", "rich", 1, fmt="{:.3f}"),
    "bundled_rich_5d": measured("bundled_open_loop", "mae_k", "rich", 2, fmt="{:.3f}"),
    "bundled_paper_1h": measured("bundled_open_loop", "mae_k", "paper", 0, fmt="{:.3f}"),
    "bundled_paper_24h": measured("bundled_open_loop", "mae_k", "paper", 1, fmt="{:.3f}"),
    "bundled_paper_5d": measured("bundled_open_loop", "mae_k", "paper", 2, fmt="{:.3f}"),
    "bundled_sand_point_cost_pct": measured("bundled_sand_point", "largest_total_cost_diff_pct", fmt="{:.2f}"),
    "bundled_sand_point_reward_pct": measured("bundled_sand_point", "largest_total_reward_diff_pct", fmt="{:.2f}"),
    "closed_loop_total_cost_pct": Number(f"{CLOSED_LOOP}/totals.csv", largest_total_cost_diff_pct, "{:.2f}"),
    "closed_loop_worst_day_pct": Number(f"{CLOSED_LOOP}/summary.json",
                                        surrogate_worst_day("thermostat", "2017-01-27"), "{:.2f}"),
    "closed_loop_thermostat_9jan_pct": Number(f"{CLOSED_LOOP}/summary.json",
                                              surrogate_worst_day("thermostat", "2017-01-09"), "{:+.2f}"),
    "closed_loop_mpc_27jan_pct": Number(f"{CLOSED_LOOP}/summary.json", surrogate_worst_day("mpc", "2017-01-27"),
                                        "{:+.2f}"),
    "closed_loop_ppo_9jan_pct": Number(f"{CLOSED_LOOP}/summary.json",
                                       surrogate_worst_day("ppo-CoolingTower-v0_1", "2017-01-09"), "{:+.2f}"),
    "closed_loop_tau_reward": Number(f"{CLOSED_LOOP}/summary.json",
                                     json_at(f"{CLOSED_LOOP}/summary.json", "kendall_tau", "reward_sum", "tau"), "{:.1f}"),
    "closed_loop_tau_cost": Number(f"{CLOSED_LOOP}/summary.json",
                                   json_at(f"{CLOSED_LOOP}/summary.json", "kendall_tau", "cost_eur", "tau"), "{:.1f}"),
    "closed_loop_total_min": Number(f"{CLOSED_LOOP}/summary.json", lambda root: sum(json.loads(
        (root / CLOSED_LOOP / "summary.json").read_text(encoding="utf-8"))["compute_time_s"].values()) / 60, "{:.0f}"),
    "closed_loop_mpc_s_per_day": Number(f"{CLOSED_LOOP}/per_day.csv", closed_loop_compute_s(("mpc",), "mean"), "{:.0f}"),
    "closed_loop_rules_s": Number(f"{CLOSED_LOOP}/per_day.csv", closed_loop_compute_s(RULES, "sum"), "{:.1f}"),
    "ensemble_env_minutes_per_s": measured("surrogate_ensemble_speed", "ensemble_env_minutes_per_s", fmt="{:,.0f}"),
    "single_model_env_minutes_per_s": measured("surrogate_ensemble_speed", "single_env_minutes_per_s", fmt="{:,.0f}"),
    "plain_loop_ms": measured("surrogate_ensemble_speed", "plain_loop_ms", fmt="{:.1f}"),
    "plain_loop_ms_bundled_machine": measured("surrogate_ensemble_speed", "plain_loop_ms_bundled_machine", fmt="{:.0f}"),
    # the environment
    "dew_point_clip_k": measured("dew_point_clip", "mean_depression_rise_k_at_1k", fmt="{:+.3f}"),
}
"""Every result the pages quote, by the name of its marker."""


# --- generated tables -----------------------------------------------------------------------------

BENCHMARK_ENTRIES = (("td3", "TD3"), ("sac", "SAC"), ("tqc+residual", "TQC + residual"), ("tqc", "TQC"),
                     ("td3+residual", "TD3 + residual"), ("sac+residual", "SAC + residual"),
                     ("ppo+residual", "PPO + residual"), ("ppo", "PPO"), ("dqn", "DQN on 25 fan levels"))
"""The committed benchmark's entries, in the order of the guide's table (best surrogate-trained IQM first)."""


def _score(value: float) -> str:
    """A score as the benchmark's tables print it: 3 significant digits, at least 3 decimals below 1."""
    return f"{value:.3f}" if abs(value) < 1 else f"{value:#.3g}"


def benchmark_iqm_table(root: Path = ROOT) -> str:
    """agents.md's table of the committed benchmark: IQM (95 % CI) per entry and training env, and Sand Point."""
    table = pd.read_csv(root / BENCHMARK / "aggregates.csv").set_index(["controller", "train_env", "climate"])
    lines = ["| entry | trained on truth | trained on surrogate | Sand Point (surrogate-trained) |",
             "|---|---:|---:|---:|"]
    for controller, label in BENCHMARK_ENTRIES:
        cells = []
        for train_env in ("truth", "surrogate"):
            row = table.loc[(controller, train_env, "greensboro")]
            cells.append(f"{_score(row['iqm'])} ({_score(row['ci_low'])} to {_score(row['ci_high'])})")
        sand_point = table.loc[(controller, "surrogate", "sand-point")]
        cells.append(_score(sand_point["iqm"]) if controller != "td3" else
                     f"{_score(sand_point['iqm'])} ({_score(sand_point['ci_low'])} to {_score(sand_point['ci_high'])})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


TABLES: dict[str, Callable[[Path], str]] = {"benchmark_iqm": benchmark_iqm_table}
"""Every generated table, by the name of its marker."""


# --- the markers ----------------------------------------------------------------------------------

NUMBER_MARKER = re.compile(r"<!-- n:(?P<name>[\w.-]+) -->(?P<text>.*?)<!-- /n -->")
TABLE_MARKER = re.compile(r"(?P<open><!-- table:(?P<name>[\w.-]+) -->\n)(?P<text>.*?)(?P<close>\n<!-- /table -->)",
                          re.DOTALL)


@dataclass(frozen=True)
class Mark:
    """A marked number or table of a page."""

    page: Path
    line: int
    name: str
    text: str
    kind: str
    """``"number"`` or ``"table"``."""


def marks(page: Path) -> list[Mark]:
    """The marked numbers and tables of ``page``, in order."""
    text = page.read_text(encoding="utf-8")
    found = [Mark(page, text.count("\n", 0, m.start()) + 1, m["name"], m["text"], "number")
             for m in NUMBER_MARKER.finditer(text)]
    found += [Mark(page, text.count("\n", 0, m.start()) + 1, m["name"], m["text"], "table")
              for m in TABLE_MARKER.finditer(text)]
    return sorted(found, key=lambda mark: mark.line)


def expected(mark: Mark, root: Path = ROOT) -> str:
    """What ``mark`` must read, from its source; ValueError naming the page and line if its name is unknown."""
    registry = NUMBERS if mark.kind == "number" else TABLES
    if mark.name not in registry:
        raise ValueError(f"{mark.page}:{mark.line}: unknown {mark.kind} name {mark.name!r} (not in doc_numbers)")
    return registry[mark.name].text(root) if mark.kind == "number" else registry[mark.name](root)


def rewritten(text: str, where: Path, root: Path = ROOT) -> str:
    """``text`` with every marked number and table replaced by its source's."""
    def number(match: re.Match) -> str:
        mark = Mark(where, text.count("\n", 0, match.start()) + 1, match["name"], match["text"], "number")
        return f"<!-- n:{match['name']} -->{expected(mark, root)}<!-- /n -->"

    def table(match: re.Match) -> str:
        mark = Mark(where, text.count("\n", 0, match.start()) + 1, match["name"], match["text"], "table")
        return f"{match['open']}{expected(mark, root)}{match['close']}"

    return TABLE_MARKER.sub(table, NUMBER_MARKER.sub(number, text))


# --- numbers that look like results ---------------------------------------------------------------

_NUM = r"[-+−]?\d[\d,]*(?:\.\d+)?k?"
RESULT_NUMBER = re.compile(
    rf"(?<![\w.,/#-]){_NUM}(?:\s?(?:-|–|/|to|and)\s?{_NUM})*\s?"
    r"(?:steps/s|env-minutes/s|env-steps/s|ms|µs|s|min|h|K|%|tests|kW|MWh|EUR)(?![\w/°·])"
    r"|(?<![\w.,])\d+(?:\.\d+)?(?:-\d+(?:\.\d+)?)?x\b")
"""A number (or a list or range of numbers) with a unit that results have: a time, a rate, a temperature
difference, a percentage, a test count, a power, an energy, a cost, or a speed-up ``2.5x``."""
SCORE_WORD = re.compile(r"\b(?:IQM|MAE|score|scores|tau)\b")
DECIMAL = re.compile(r"(?<![\w.,-])[-+−]?\d+\.\d+(?![\w.])")
SCORE_REACH = 80
"""How far [characters] after a score word, on its line and in its table cell, a decimal counts as a score."""


@dataclass(frozen=True)
class NotResult:
    """Text in which a number with a result's unit is not a result."""

    text: str
    why: str


NOT_RESULTS: tuple[NotResult, ...] = (
    # the task's definition: the tower, the reward, the control step, the physics step, horizons and leads
    NotResult("fans of up to 250 kW each", "the paper tower's fans"),
    NotResult("a x 125 kW, 0, 250 kW", "the residual policy's action map"),
    NotResult("a\n250 kW action", "the fans' bound"),
    NotResult("500 EUR per", "the reward's violation price"),
    NotResult("1 EUR per kWh", "the demand-response penalty"),
    NotResult("a 40 kW packaged tower", "the package preset"),
    NotResult("one fan at 110 kW", "the free convection's definition"),
    NotResult("Every 15 minutes", "the control interval"),
    NotResult("steps of 15 min", "the control interval"),
    NotResult("15 min per step", "the control interval"),
    NotResult("every 15 min", "the control interval"),
    NotResult("RK4 at 60 s", "the physics step"),
    NotResult("one row per 60 s physics step", "the physics step"),
    NotResult("(24 h of perfect forecasts)", "the MPC's horizon"),
    NotResult("over 24 h", "the MPC's horizon"),
    NotResult("the next 24 h", "the MPC's horizon"),
    NotResult("now, in 1 h, in 4 h", "forecast leads of the observation"),
    NotResult("in 1 h and in 4 h", "forecast leads of the observation"),
    NotResult("1 h and in 4 h", "forecast leads of the observation"),
    NotResult("1 h, 24 h", "the horizons of a held-out MAE"),
    NotResult("1 h / 24 h", "the horizons of a held-out MAE"),
    NotResult("at 1 h, 24 h", "the horizons of a held-out MAE"),
    NotResult("at 24 h", "the horizon of a held-out MAE"),
    NotResult("of 24 h", "the horizon of a held-out MAE"),
    NotResult("a 6 h-horizon MPC", "closed-loop --quick's MPC horizon"),
    NotResult("95 % stratified-bootstrap", "the confidence level of the CIs"),
    NotResult("its 95 % CI", "the confidence level of the CIs"),
    NotResult("at most 5 %", "the identifiability rule"),
    NotResult("above 5%", "calibrate's message"),
    NotResult("25 % lowest and the 25 % highest", "the IQM's definition"),
    NotResult("2 K above the band for 30 min", "the K·h's definition"),
    NotResult("a line per 5 % of the", "the progress output's interval"),
    NotResult("0.1 % of the range", "the trust signal's margin"),
    NotResult("20 °C, 50 % RH", "the free convection's reference air"),
    NotResult("0.05 K noise", "the study's sensor noise, a setting"),
    NotResult("whose noise is 0.1 K", "the synthetic plant's sensor noise, a setting"),
    NotResult("(0.10 K on the synthetic plant", "twice that noise: an aim, not a result"),
    NotResult("at 1 K", "the perturbation's standard deviation"),
    NotResult("(20 min)", "--max-gap's default"),
    NotResult("the log's 0.5-99.5 %", "the support rule's percentiles"),
    NotResult("60 EUR/MWh 21-07 h, 110 EUR/MWh 07-17 h,\n  180 EUR/MWh 17-21 h", "the time-of-use tariff's hours"),
    NotResult("at 1-15 min sampling", "what a log should have"),
    NotResult("estimate: 15 min", "an estimate of a user's work"),
    NotResult("estimate: 30 min", "an estimate of a user's work"),
    NotResult("30-min correlation", "the load profile's OU time"),
    NotResult("x 5.6 K", "the nameplate rule's range"),
    NotResult("0.1 ms", "bench_policy's target"),
    NotResult("0.05 / 0.10 / 0.15 K", "the bundled model's targets"),
    NotResult("| 0.5 % |", "the closed-loop targets"),
    NotResult("| 2 % |", "the closed-loop targets"),
    NotResult("| 3 % |", "the closed-loop targets"),
    NotResult("| 900 s |", "the training-time target"),
    NotResult("over 2 %", "the closed-loop target"),
    NotResult("target IQM of 0.5", "the benchmark's target"),
    NotResult("target of 0.5", "the benchmark's target"),
    NotResult("target 0.5", "issue 39's target of the plant benchmark"),
    NotResult("differ by at most\n0.1", "the transfer rule"),
    NotResult("(within 25 %)", "the structure rule's tie (calibration.STRUCTURE_TIE)"),
    NotResult("(beyond 10 %)", "the structure rule's agreement (calibration.STRUCTURE_AGREEMENT)"),
    NotResult("validation days 10 % better", "fit_load auto's gain (calibration.LOAD_GAIN)"),
    NotResult("seed 0, 3 % per 30 days", "the faulty plant's fouling (faults.FAULTS['fouling'].default)"),
)
"""The short list of numbers with a result's unit that are settings, definitions or targets."""


def result_numbers(text: str) -> list[tuple[int, str]]:
    """The positions and texts of the numbers in ``text`` that look like results: :data:`RESULT_NUMBER`, and
    the decimals within :data:`SCORE_REACH` characters after a score word or in a table whose header has one."""
    found = [(m.start(), m.group()) for m in RESULT_NUMBER.finditer(text)]
    for word in SCORE_WORD.finditer(text):
        reach = re.split(r"[\n|]", text[word.end():word.end() + SCORE_REACH])[0]
        found += [(word.end() + m.start(), m.group()) for m in DECIMAL.finditer(reach)]
    lines = text.split("\n")
    offset, header = 0, None
    for line in lines:
        if line.startswith("|"):
            if header is None:
                header = line
            elif SCORE_WORD.search(header) or "measured" in header:
                found += [(offset + m.start(), m.group()) for m in DECIMAL.finditer(line)]
        else:
            header = None
        offset += len(line) + 1
    return sorted(set(found))


def unsourced(page: Path) -> list[str]:
    """The numbers of ``page`` that look like results and are neither marked nor in :data:`NOT_RESULTS`,
    as ``page:line: text``."""
    text = page.read_text(encoding="utf-8")
    covered = [m.span() for pattern in (NUMBER_MARKER, TABLE_MARKER) for m in pattern.finditer(text)]
    for allowed in NOT_RESULTS:
        covered += [(m.start(), m.end()) for m in re.finditer(re.escape(allowed.text), text)]
    return [f"{page}:{text.count(chr(10), 0, start) + 1}: {number!r}"
            for start, number in result_numbers(text)
            if not any(low <= start and start + len(number) <= high for low, high in covered)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 1 if a page differs from its sources")
    args = parser.parse_args(argv)
    stale = 0
    for page in pages():
        text = page.read_text(encoding="utf-8")
        wanted = rewritten(text, page)
        if wanted == text:
            continue
        if args.check:
            print(f"{page} quotes numbers that differ from their sources: run python scripts/doc_numbers.py",
                  file=sys.stderr)
            stale = 1
        else:
            atomic_write_text(page, wanted)
            print(f"wrote {page}")
    return stale


if __name__ == "__main__":
    sys.exit(main())
