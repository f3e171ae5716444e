"""scripts/real_plant.py's own functions (the tables against the targets, the flags against the truth, the
held-out figure) in miniature.

The script itself (about an hour here) is not run here; its stages are CLI commands tested in
test_calibration.py, test_train_on_plant.py, test_log_recipe.py, test_hybrid.py, test_plant_study.py,
test_closed_loop.py and test_plant_agents.py.
"""

from __future__ import annotations

import importlib.util
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coolingtower_env.tower.presets import PRESETS

SCRIPT = Path(__file__).parents[1] / "scripts" / "real_plant.py"
ERRORS = {"GreyBox": (0.10, 0.25, 0.12), "PhyLSTM_WF": (0.12, 0.30, 0.20), "Hybrid": (0.09, 0.18, 0.13),
          "LSTM": (0.3, 0.4, 0.4), "persistence": (1.0, 0.25, 6.0), "static_regression": (1.6, 1.5, 1.5)}
"""Held-out MAE [K] at 1 h, 24 h and segment; the Hybrid is the best physics-informed model, below every other
row at 1 h and 24 h but above the white box over the segment."""


@pytest.fixture(scope="module")
def real_plant():
    spec = importlib.util.spec_from_file_location("real_plant", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _errors(values: tuple[float, float, float]) -> dict[str, float]:
    return {"runs": 3, "mae_60min_k": values[0], "mae_1440min_k": values[1], "segments": 1,
            "mae_segment_k": values[2]}


def test_calibration_vs_truth_takes_the_relative_error_against_the_true_preset(real_plant):
    truth = PRESETS["synthetic_plant"]
    fitted = {"design_air_flow_kg_s": {"value": 1.04 * truth.design_air_flow_kg_s, "std_error": 1.0, "initial": 85.0,
                                       "identifiable": True},
              "ntu_n": {"value": 0.9 * truth.ntu_n, "std_error": 0.3, "initial": -0.5, "identifiable": False}}
    assert real_plant.calibration_vs_truth({"ntu_n": {**fitted["ntu_n"], "value": 0.85 * truth.ntu_n}},
                                           truth)["within_10_percent"].tolist() == [False]
    # a saturated fit of the e-NTU plant: its range has no truth equivalent
    saturated = real_plant.calibration_vs_truth({"range_k": {**fitted["ntu_n"], "value": 5.6}}, truth)
    assert np.isnan(saturated.loc[0, "true"]) and not saturated.loc[0, "within_10_percent"]
    table = real_plant.calibration_vs_truth(fitted, truth).set_index("field")
    assert table.loc["design_air_flow_kg_s", "true"] == truth.design_air_flow_kg_s
    np.testing.assert_allclose(table["relative_error"], [0.04, -0.1], rtol=1e-9)
    assert table["within_10_percent"].tolist() == [True, True]
    assert table["identifiable"].tolist() == [True, False]


def test_the_load_meter_is_judged_against_the_faults_meter(real_plant):
    truth_frame = pd.DataFrame({"time": []})
    truth_frame.attrs["metadata"] = {"faults": {"sizes": {"load_meter": 0.1}}}
    truth = real_plant.truth_preset(truth_frame)
    assert truth.load_scale == pytest.approx(1 / 1.1) and truth.load_offset_w == 0.0
    entry = {"std_error": 0.01, "initial": 1.0, "identifiable": True}
    table = real_plant.calibration_vs_truth({"load_scale": {**entry, "value": 0.70},
                                             "load_offset_w": {**entry, "value": -0.02 * 2e6}}, truth, 2e6)
    np.testing.assert_allclose(table["relative_error"], [0.70 * 1.1 - 1.0, -0.02], rtol=1e-9)
    assert table["within_10_percent"].tolist() == [False, True]
    clean = pd.DataFrame({"time": []})
    clean.attrs["metadata"] = {}
    assert real_plant.truth_preset(clean) == PRESETS["synthetic_plant"]


def test_the_truths_beside_the_preset_the_fouling_and_fan_2s_air_where_the_cells_are_equal(real_plant):
    """Unequal fills (the ``cells`` fault) are not unequal air: fan2_flow_ratio has no truth there; on a plant of
    identical cells its truth is the preset's 1. The fouling's truth is its fault's size, 0 on a clean plant."""
    cells, clean = pd.DataFrame({"time": []}), pd.DataFrame({"time": []})
    cells.attrs["metadata"] = {"faults": {"sizes": {"cells": 0.6, "fouling": 0.03, "load_meter": 0.1, "sensor_lag": 5.0}}}
    clean.attrs["metadata"] = {}
    faulty_values = real_plant.truth_values(cells)
    assert faulty_values["fouling_per_30d"] == 0.03 and np.isnan(faulty_values["fan2_flow_ratio"])
    # one lag stands for the sensor's 2-min delay and its 5-min lag; fitted apart, each has its own truth
    assert faulty_values["sensor_lag_min"] == 7.0 and faulty_values["sensor_delay_min"] == 2.0
    assert real_plant.truth_values(cells, delay_fitted=True)["sensor_lag_min"] == 5.0
    assert real_plant.truth_values(clean) == {"fouling_per_30d": 0.0, "sensor_lag_min": 0.0, "sensor_delay_min": 0.0}
    entry = {"std_error": 0.01, "initial": 1.0, "identifiable": True}
    fitted = {"fan2_flow_ratio": {**entry, "value": 0.78}, "fouling_per_30d": {**entry, "value": 0.028}}
    faulty = real_plant.calibration_vs_truth(fitted, real_plant.truth_preset(cells), 2e6, faulty_values)
    assert np.isnan(faulty["true"].iloc[0]) and not faulty["within_10_percent"].iloc[0]
    assert faulty["relative_error"].iloc[1] == pytest.approx(0.028 / 0.03 - 1.0) and faulty["within_10_percent"].iloc[1]
    plain = real_plant.calibration_vs_truth(fitted, real_plant.truth_preset(clean), 2e6, real_plant.truth_values(clean))
    assert plain["true"].tolist() == [1.0, 0.0] and plain["relative_error"].iloc[0] == pytest.approx(-0.22)
    assert np.isnan(plain["relative_error"].iloc[1]) and not plain["within_10_percent"].iloc[1]


def test_the_physics_verdict_names_the_best_physics_model_and_judges_it_against_every_other_row(real_plant):
    table = real_plant.held_out_table({name: _errors(values) for name, values in ERRORS.items()}).rename(
        index=real_plant.MODEL_LABELS)
    assert list(table.columns) == ["1 h", "24 h", "segment"] and table.loc["persistence", "segment"] == 6.0
    verdict = real_plant.physics_verdicts(table)
    assert verdict["best"] == "Hybrid" and verdict["mae_24h_k"] == 0.18 and verdict["meets_24h_target"]
    assert verdict["below_all_others"] == {"1 h": True, "24 h": True, "segment": False}


def test_flags_count_whole_judged_days_against_the_truths_fault_days(real_plant):
    def piece(day, minutes, flagged):
        return {"day": day, "minutes": minutes, "flagged": flagged}

    days = [piece("2017-06-01", 1440, True), piece("2017-06-02", 1440, False), piece("2017-06-03", 1000, False),
            piece("2017-06-03", 440, True), piece("2017-06-04", 1440, True), piece("2017-06-05", 60, True),
            *[piece(f"2017-06-{day:02d}", 1440, False) for day in range(6, 26)]]
    truth = pd.DataFrame({"day": pd.to_datetime(["2017-06-01", "2017-06-02", "2017-06-03", "2017-06-05"]),
                          "kind": ["bypass", "bypass", "offset", "stuck"]})
    flags = real_plant.flag_summary(days, truth)
    # a day is flagged when one of its judged pieces is; 06-05 is too short to judge (60 minutes)
    assert (flags["fault_days"], flags["fault_days_flagged"], flags["missed_fault_days"]) == (3, 2, ["2017-06-02"])
    assert flags["per_kind"] == {"bypass": {"days": 2, "flagged": 1}, "offset": {"days": 1, "flagged": 1},
                                 "stuck": {"days": 0, "flagged": 0}}
    assert (flags["clean_days"], flags["clean_days_flagged"], flags["flagged_clean_days"]) == (21, 1, ["2017-06-04"])
    assert flags["clean_share"] == pytest.approx(1 / 21) and real_plant.percent(None) == "n/a"
    report = {"correlation": {"a": {"a": 1.0, "b": -0.4}, "b": {"a": -0.4, "b": None}}}
    assert real_plant.correlations(report) == [1.0, -0.4, -0.4]


def test_model_runs_pair_every_model_with_the_measurement_and_the_figure_is_a_png(real_plant, tmp_path):
    time = pd.date_range("2017-08-01", periods=5 * 1440, freq="min")
    measured = 20.0 + np.sin(np.arange(len(time)) / 300.0)
    for folder, kind, offset in (("phylstm_wf", "PhyLSTM_WF", -0.2), ("hybrid", "Hybrid", 0.05)):
        (tmp_path / folder).mkdir()
        pd.DataFrame({"time": time, "segment": 3, "basin_temp_measured_c": measured, f"{kind}_c": measured + offset,
                      "persistence_c": measured[0], "static_regression_c": measured + 1.0}).to_csv(
            tmp_path / folder / "validation_held_out.csv", index=False)
    white_box = pd.DataFrame({"time": time, "segment": 3, "basin_temp_measured_c": measured,
                              "basin_temp_predicted_c": measured + 0.1})
    runs = real_plant.model_runs(tmp_path, {"phylstm_wf": "PhyLSTM_WF", "hybrid": "Hybrid"}, white_box)
    assert list(runs) == ["GreyBox", "PhyLSTM_WF", "persistence", "static_regression", "Hybrid"]
    offsets = {name: (table["predicted_c"] - table["basin_temp_measured_c"]).mean() for name, table in runs.items()}
    np.testing.assert_allclose([offsets[name] for name in ("GreyBox", "PhyLSTM_WF", "static_regression", "Hybrid")],
                               [0.1, -0.2, 1.0, 0.05], atol=1e-9)
    figure = real_plant.held_out_figure(runs, "test", zoom_days=1.0)
    whole, zoom, daily = figure.axes
    # the measurement and the models (the whole span, every 5th minute), with the baselines in the zoom (its day)
    assert [line.get_label().split(" ")[0] for line in whole.lines] == ["measured", "GreyBox", "PhyLSTM_WF", "Hybrid"]
    assert len(zoom.lines) == 6 and len(zoom.lines[0].get_xdata()) == 1440
    assert len(whole.lines[0].get_xdata()) == 5 * 1440 // 5
    # MAE per day: GreyBox's offset is 0.1 K on each of the 5 days
    np.testing.assert_allclose(daily.lines[0].get_ydata(), 0.1, atol=1e-9)
    assert len(daily.lines[0].get_ydata()) == 5


def test_benchmark_totals_sum_each_controller_and_train_env_over_the_days(real_plant):
    results = pd.DataFrame({"controller": ["mpc", "mpc", "ppo", "ppo", "ppo", "ppo"],
                            "train_env": pd.array([None, None, "truth", "truth", "surrogate", "surrogate"],
                                                  dtype="string"),
                            "day": ["2017-07-31", "2017-07-30"] * 3, "reward_sum": [-1.0, -2.0, -3.0, -4.0, -5.0, -6.5],
                            "cost_eur": [1.0] * 6, "violation_kh": [0.0, 0.5] * 3, "fan_energy_mwh": [0.25] * 6})
    totals = real_plant.benchmark_totals(results)
    assert totals.index.tolist() == ["mpc", "ppo (truth)", "ppo (surrogate)"]
    assert totals["reward_sum"].tolist() == [-3.0, -7.0, -11.5] and totals["violation_kh"].tolist() == [0.5] * 3
    assert totals.attrs["days"] == ["2017-07-30", "2017-07-31"]


def _coverage_script():
    spec = importlib.util.spec_from_file_location("calibration_coverage", SCRIPT.with_name("calibration_coverage.py"))
    coverage = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(coverage)
    return coverage


def test_the_coverage_counts_the_identifiable_fields_within_two_standard_errors():
    """The target counts identifiable fields with a truth; beside it, every field with a standard error and a truth."""
    coverage = _coverage_script()
    truth = PRESETS["synthetic_plant"]

    def entry(value, std_error, identifiable=True):
        return {"value": value, "std_error": std_error, "initial": value, "identifiable": identifiable}

    clean = coverage.against_truth({"basin_volume_m3": entry(truth.basin_volume_m3 * 1.01, 0.2),  # 2.5 errors off
                                    "ntu_c": entry(truth.ntu_c + 0.01, 0.02),  # 0.5
                                    "ntu_n": entry(-0.9, None, identifiable=False),
                                    "natural_air_flow_kg_s": entry(12.0, 0.1, identifiable=False)}, "clean", 1)
    faulty = coverage.against_truth({"design_air_flow_kg_s": entry(truth.design_air_flow_kg_s * 0.99, 1.0),  # 0.8
                                     "range_k": entry(6.0, 0.1)}, "faulty", 1)  # no truth equivalent: not counted
    table = pd.concat([clean, faulty], ignore_index=True)
    np.testing.assert_allclose(table["errors_in_std"].iloc[:2], [2.5, 0.5])
    none = coverage.against_truth({"ntu_c": entry(1.0, None, identifiable=False)}, "none", 1)
    assert coverage.shares(none)["none"] == {"identifiable": 0, "within_2_std": 0, "share": None,
                                             "within_10_percent": 0, "identifiable_without_truth": 0,
                                             "fitted": 0, "fitted_within_2_std": 0}
    assert coverage.shares(table) == {
        "clean": {"identifiable": 2, "within_2_std": 1, "share": 0.5, "within_10_percent": 2,
                  "identifiable_without_truth": 0, "fitted": 3, "fitted_within_2_std": 1},
        "faulty": {"identifiable": 1, "within_2_std": 1, "share": 1.0, "within_10_percent": 1,
                   "identifiable_without_truth": 1, "fitted": 1, "fitted_within_2_std": 1}}


def test_resume_reruns_a_stage_whose_output_is_gone_and_counts_it_as_run(real_plant, tmp_path, monkeypatch):
    """--resume keeps a stage only when its output exists; the report's count of stages run is what ran."""
    commands = []

    def fake_run(*command):
        commands.append(command)
        Path(command[-1]).write_text("done")

    monkeypatch.setattr(real_plant, "run", fake_run)
    kept, gone = tmp_path / "kept.txt", tmp_path / "gone.txt"
    kept.write_text("earlier")
    stages = real_plant.Stages({"a": 5.0, "b": 7.0}, resume=True, only_done=False)
    stages("a", kept, "cmd", str(kept))
    stages("b", gone, "cmd", str(gone))
    stages("c", tmp_path / "new.txt", "cmd", str(tmp_path / "new.txt"))
    assert stages.ran == ["b", "c"] and [command[-1] for command in commands] == [str(gone), str(tmp_path / "new.txt")]
    assert stages.wall_s["a"] == 5.0 and stages.wall_s["b"] != 7.0 and kept.read_text() == "earlier"


def test_the_stages_run_as_a_graph_the_longest_kinds_first(real_plant, tmp_path, monkeypatch):
    """On one worker: every plant's data, then the calibrations, then the models by rank; the pair waits for the first
    plant's PhyLSTM_WF and its closed loop gets the benchmark's PPO runs. The times go to wall_s.json."""
    from concurrent.futures import ThreadPoolExecutor

    commands = []

    def fake_run(*command):
        commands.append(command)
        if command[0] == "benchmark":
            for env in ("truth", "surrogate"):
                (Path(command[-1]) / "runs" / f"ppo_{env}_seed0" / "logs" / "ppo" / "run_1").mkdir(parents=True)

    monkeypatch.setattr(real_plant, "run", fake_run)
    plants = {"faulty, seed 0": ("faulty0", "default", 0), "clean, seed 0": ("clean0", "none", 0)}
    tasks = real_plant.all_tasks(tmp_path, plants, 10, with_pair=True)
    tasks["pair"] = tasks["pair"]._replace(rank=0)  # first among the ready: it still waits for seed 0's PhyLSTM_WF
    wall_s, ran = real_plant.run_tasks(tasks, ThreadPoolExecutor(1), 1, tmp_path / "wall_s.json", {}, False, False)
    assert ran == ["faulty0: synthetic-plant", "faulty0: import-log", "clean0: synthetic-plant", "clean0: import-log",
                   "faulty0: calibrate", "clean0: calibrate", "faulty0: train hybrid", "clean0: train hybrid",
                   "faulty0: train phylstm_wf", "benchmark --quick (ppo)", "closed-loop --quick",
                   "clean0: train phylstm_wf", "faulty0: train lstm", "clean0: train lstm"]
    assert list(wall_s)[:2] == ["faulty0: synthetic-plant", "faulty0: import-log"]  # the tasks' order, not the runs'
    assert set(json.loads((tmp_path / "wall_s.json").read_text())) == set(ran)
    closed_loop = commands[ran.index("closed-loop --quick")]
    agents = [closed_loop[i + 1] for i, arg in enumerate(closed_loop) if arg == "--agent"]
    assert [Path(agent).parts[-4] for agent in agents] == ["ppo_truth_seed0", "ppo_surrogate_seed0"]


def test_a_failed_stage_stops_the_graph_and_keeps_the_times_of_the_stages_done(real_plant, tmp_path, monkeypatch):
    """On two workers the clean plant's calibration fails while seed 0's runs: nothing starts after it, seed 0's
    calibration still finishes and its time is written for --resume, and the script stops naming the failure."""
    from concurrent.futures import ThreadPoolExecutor

    def fake_run(*command):
        if command[0] == "calibrate" and "clean0" in command[-1]:
            raise SystemExit("coolingtower calibrate failed")
        time.sleep(0.3 if command[0] == "calibrate" else 0.0)

    monkeypatch.setattr(real_plant, "run", fake_run)
    plants = {"faulty, seed 0": ("faulty0", "default", 0), "clean, seed 0": ("clean0", "none", 0)}
    tasks = real_plant.all_tasks(tmp_path, plants, 10, with_pair=False)
    with pytest.raises(SystemExit, match="clean0: calibrate: SystemExit: coolingtower calibrate failed"):
        real_plant.run_tasks(tasks, ThreadPoolExecutor(2), 2, tmp_path / "wall_s.json", {}, False, False)
    written = json.loads((tmp_path / "wall_s.json").read_text())
    assert "faulty0: calibrate" in written and not any("train" in stage for stage in written)
    with pytest.raises(ValueError, match="wait for \\['nowhere'\\]"):
        real_plant.run_tasks({"a": real_plant.Task((), ("nowhere",))}, ThreadPoolExecutor(1), 1, tmp_path / "w.json",
                             {}, False, False)


def test_the_coverage_sums_each_plants_flags_over_its_seeds():
    coverage = _coverage_script()

    def summary(fault, fault_flagged, clean, clean_flagged):
        return {"fault_days": fault, "fault_days_flagged": fault_flagged, "clean_days": clean,
                "clean_days_flagged": clean_flagged}

    totals = coverage.flag_totals({"faulty 1": summary(12, 12, 78, 0), "faulty 2": summary(12, 9, 78, 4),
                                   "clean 1": summary(0, 0, 90, 0)})
    assert totals["faulty"] == {**summary(24, 21, 156, 4), "fault_share": 21 / 24, "clean_share": 4 / 156}
    assert totals["clean"] == {**summary(0, 0, 90, 0), "fault_share": None, "clean_share": 0.0}


def test_the_report_names_the_hybrid_s_choice_and_its_approach_map(real_plant):
    assert real_plant.recipe_choice({"chosen_white_box": True, "chosen_approach_map": True}) == (
        "the white box with its approach map alone")
    assert real_plant.recipe_choice({"chosen_white_box": False, "chosen_physics_weight": 100.0}) == "physics weight 100"
    text = real_plant.approach_map_text({"gain": 0.9071, "offset_k": 0.5163, "minutes": 65752,
                                         "fit_mae_before_k": 0.266, "fit_mae_after_k": 0.197})
    assert "0.907 x the white box's +0.516 K" in text and "65,752" in text and "0.266 -> 0.197 K" in text
    assert real_plant.approach_map_text(None) == ""
