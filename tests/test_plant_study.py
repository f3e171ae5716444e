"""The study on a plant's log (surrogates.study.plant): folds by days, the shared protocol, resume, report, refusals."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from coolingtower.cli import main
from coolingtower_env.data.format import load_dataset, save_dataset
from coolingtower_env.tower.presets import PRESETS, save_preset
from helpers import plant_log
from surrogates.baselines import Persistence, StaticRegression
from surrogates.calibration import STRETCH_MINUTES
from surrogates.greybox import calibration_names
from surrogates.held_out import held_out_errors
from surrogates.study.plant import HORIZONS, MODELS, FoldPlan, plan_folds, run_plant_study

DAY = 1440
PLANT = PRESETS["paper"].replace(name="plant", basin_volume_m3=600.0, range_k=7.0)
"""The tower of the log: not the paper's."""
SPANS = ((0, 3 * DAY + 600), (3 * DAY + 700, 6 * DAY))
"""A 6-day log in two segments; its gap (100 minutes) lies in fold 0's validation days."""
PLAN = FoldPlan(train_days=2, validate_days=2)
"""Two folds: days [0, 2) then [2, 4) validated; [2, 4) then [4, 6) validated."""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """(log file, its preset file)."""
    directory = tmp_path_factory.mktemp("plant")
    log, _, _ = plant_log(SPANS, preset=PLANT, start="2017-05-01")
    return save_dataset(log, directory / "plant.parquet"), save_preset(PLANT, directory / "preset.json")


@pytest.fixture(scope="module")
def study(files, tmp_path_factory):
    """(out dir, results) of the quick study of every model on the tiny log, in one worker process."""
    data, preset = files
    out = tmp_path_factory.mktemp("study")
    return out, run_plant_study(out, data, preset=preset, plan=PLAN, quick=True, workers=1)


def _log(minutes_per_segment, start="2017-05-01 00:00"):
    """A frame of times and segments only (what plan_folds reads): consecutive minutes per segment, a gap between."""
    times, segments, first = [], [], np.datetime64(start, "m")
    for index, (offset, minutes) in enumerate(minutes_per_segment):
        times.append(first + offset + np.arange(minutes))
        segments.append(np.full(minutes, index))
    return pd.DataFrame({"time": np.concatenate(times).astype("datetime64[ns]"), "segment": np.concatenate(segments)})


def test_folds_slide_by_the_validation_days_and_never_share_a_minute():
    frame = _log([(5, 9 * DAY - 5)])  # 9 days from 00:05 of the first: day 0 is its midnight
    folds = plan_folds(frame, FoldPlan(train_days=3, validate_days=2), 70)
    assert [fold["fold"] for fold in folds] == [0, 1, 2]  # (9 - 3 - 2) // 2 + 1
    for fold in folds:
        first, cut = fold["train_rows"]
        assert fold["validation_rows"][0] == cut and fold["train"][1] == fold["validation"][0]
        assert fold["train"][0] == f"2017-05-{1 + 2 * fold['fold']:02d}T00:00"
        assert fold["validation"][1] == f"2017-05-{6 + 2 * fold['fold']:02d}T00:00"
        train_times = frame["time"].iloc[first:cut]
        validation_times = frame["time"].iloc[slice(*fold["validation_rows"])]
        assert train_times.max() < validation_times.min()
        assert len(validation_times) == 2 * DAY and len(set(train_times) & set(validation_times)) == 0
    assert folds[0]["train_rows"] == [0, 3 * DAY - 5]  # the first day starts at 00:05
    validated = np.concatenate([np.arange(*fold["validation_rows"]) for fold in folds])
    assert len(validated) == len(set(validated))  # no minute validated twice
    assert len(plan_folds(frame, FoldPlan(train_days=3, validate_days=2, folds=2), 70)) == 2


PLAN_REFUSALS = {
    "more folds than days": ([(0, 9 * DAY)], FoldPlan(3, 2, folds=4), r"the log spans 9 days .*4 fold\(s\) of 3 "
                             r"training \+ 2 validation days, shifted by 2, need 11 days \(it holds 3 fold\(s\)\)"),
    "no fold at all": ([(0, 4 * DAY)], FoldPlan(3, 2), r"the log spans 4 days .* need 5 days \(it holds 0 fold"),
    "validation in a gap": ([(0, 3 * DAY + 1300), (5 * DAY + 200, DAY)], FoldPlan(3, 2),
                            r"fold 0: its validation days 2017-05-04T00:00 to 2017-05-06T00:00 hold 1 segment\(s\) of "
                            r"1300-1300 minutes, no stretch of 60 \+ 1440 minutes for one 24-h free run"),
    "training in pieces": ([(0, 50), (120, 40), (3 * DAY, 2 * DAY)], FoldPlan(3, 2),
                           r"fold 0: its training days 2017-05-01T00:00 to 2017-05-04T00:00 hold 2 segment\(s\) of "
                           r"40-50 minutes, none of the 70 minutes of one training window"),
}


@pytest.mark.parametrize("case", PLAN_REFUSALS)
def test_a_fold_plan_the_log_cannot_hold_is_refused_naming_the_fold(case):
    segments, plan, message = PLAN_REFUSALS[case]
    with pytest.raises(ValueError, match=message):
        plan_folds(_log(segments), plan, 70)


def test_every_model_has_every_fold_and_horizon(study):
    out, table = study
    written = pd.read_csv(out / "results.csv")
    assert list(written.columns) == ["model", "fold", "horizon", "mae_k", "training_s"]
    assert len(written) == len(MODELS) * 2 * len(HORIZONS) == len(table)
    assert set(written["model"]) == set(MODELS) and set(written["horizon"]) == set(HORIZONS)
    for model in ("greybox", "persistence", "static_regression"):
        assert np.all(np.isfinite(written[written["model"] == model]["mae_k"])), model
    plan = json.loads((out / "plan.json").read_text())
    assert plan["input_set"] == "weather_load" and plan["preset"]["fields"]["name"] == "plant"
    assert [fold["validation"] for fold in plan["folds"]] == [["2017-05-03T00:00", "2017-05-05T00:00"],
                                                              ["2017-05-05T00:00", "2017-05-07T00:00"]]


def test_the_study_gives_the_numbers_of_train_surrogates_held_out_report(study, files, tmp_path):
    """Fold 0 trains on the first 2 days and validates on the next 2: train-surrogate on those 4 days with
    --validate-from the third day makes the same split, and reports the same errors."""
    out, _ = study
    data, preset = files
    log = load_dataset(data)
    first_four_days = log[log["time"] < np.datetime64("2017-05-05")].reset_index(drop=True)
    first_four_days.attrs["metadata"] = log.attrs["metadata"]
    cut = save_dataset(first_four_days, tmp_path / "four_days.parquet")
    assert main(["train-surrogate", "--model", "greybox", "--data", str(cut), "--validate-from", "2017-05-03",
                 "--preset", str(preset), "--no-progress", "--out", str(tmp_path / "greybox")]) == 0
    report = json.loads((tmp_path / "greybox" / "summary.json").read_text())["held_out"]["errors"]
    for model, name in (("greybox", "GreyBox"), ("persistence", "persistence"),
                        ("static_regression", "static_regression")):
        job = json.loads((out / "jobs" / f"{model}_fold0.json").read_text())
        assert job["errors"] == report[name], model
    # the study's 24-h runs lie inside segments: fold 0's validation has the 100-minute gap
    assert job["errors"]["segments"] == 2 and job["errors"]["runs"] == 2
    # GreyBox with a given preset is the calibrated form: the calibration's unknowns on its stretches
    grey = json.loads((out / "jobs" / "greybox_fold0.json").read_text())["greybox"]
    assert tuple(grey["parameters"]) == calibration_names(PLANT) and grey["segment_minutes"] == STRETCH_MINUTES


def test_the_baselines_are_fitted_on_the_folds_training_rows_only(study, files):
    out, _ = study
    log = load_dataset(files[0])
    fold = json.loads((out / "plan.json").read_text())["folds"][1]
    train = log.iloc[slice(*fold["train_rows"])].reset_index(drop=True)
    validation = log.iloc[slice(*fold["validation_rows"])].reset_index(drop=True)
    validation.attrs["metadata"] = train.attrs["metadata"] = log.attrs["metadata"]
    job = json.loads((out / "jobs" / "static_regression_fold1.json").read_text())
    assert job["errors"] == held_out_errors(StaticRegression.fit(train), validation)[0]
    everything = held_out_errors(StaticRegression.fit(log), validation)[0]
    assert everything["mae_1440min_k"] != job["errors"]["mae_1440min_k"]
    persistence = json.loads((out / "jobs" / "persistence_fold1.json").read_text())
    assert persistence["errors"] == held_out_errors(Persistence(), validation)[0]


def test_a_rerun_computes_nothing_and_another_plan_or_preset_is_refused(study, files):
    out, table = study
    data, preset = files
    mtimes = {path.name: path.stat().st_mtime_ns for path in (out / "jobs").glob("*.json")}
    again = run_plant_study(out, data, preset=preset, plan=PLAN, quick=True, workers=1)
    pd.testing.assert_frame_equal(again, table)
    assert mtimes == {path.name: path.stat().st_mtime_ns for path in (out / "jobs").glob("*.json")}
    with pytest.raises(ValueError, match=r"plan.json: this study directory was run with other folds, plan than now"):
        run_plant_study(out, data, preset=preset, plan=FoldPlan(train_days=2, validate_days=2, folds=1), quick=True)
    with pytest.raises(ValueError, match=r"plan.json: this study directory was run with other preset than now"):
        run_plant_study(out, data, preset=PLANT.replace(range_k=6.0), plan=PLAN, quick=True)
    # a plan written before the load meter's fields existed is the same preset
    plan_file = out / "plan.json"
    written = plan_file.read_text()
    older = json.loads(written)
    for field in ("load_scale", "load_offset_w"):
        del older["preset"]["fields"][field]
    plan_file.write_text(json.dumps(older))
    pd.testing.assert_frame_equal(run_plant_study(out, data, preset=preset, plan=PLAN, quick=True, workers=1), table)
    with pytest.raises(ValueError, match="other preset than now"):
        run_plant_study(out, data, preset=PLANT.replace(load_scale=0.9), plan=PLAN, quick=True)
    plan_file.write_text(written)


def test_the_study_command_on_a_log_writes_the_report_and_its_figures(study, files, capsys):
    out, _ = study
    data, preset = files
    assert main(["study", "--data", str(data), "--preset", str(preset), "--train-days", "2", "--validate-days", "2",
                 "--quick", "--workers", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "over 2 fold(s)" in printed and "static_regression" in printed and "segment" in printed
    report = (out / "report.md").read_text()
    for text in ("`weather_load`", "## Mean MAE over the folds", "## Wilcoxon signed-rank tests",
                 "| phylstm_wf_free_run | 0.", "| other model | p < other, 1 h |", "2017-05-05 to 2017-05-07"):
        assert text in report, text
    for figure in ("mae_per_fold.png", "free_runs_fold0.png", "free_runs_fold1.png"):
        assert (out / "figures" / figure).stat().st_size > 10_000, figure
        assert f"figures/{figure}" in report


def _refused(arguments, capsys, out):
    assert main(["study", *arguments, "--quick", "--workers", "1", "--out", str(out)]) == 2
    assert not out.exists()
    return capsys.readouterr().err


def test_refusals_exit_2_name_the_problem_and_write_nothing(files, tmp_path, capsys):
    data, preset = files
    common = ["--data", str(data), "--train-days", "2", "--validate-days", "2"]
    err = _refused([*common, "--preset", str(preset), "--inputs", "weather"], capsys, tmp_path / "a")
    assert re.search(r"the load moves \(process_heat_w 2\.5e\+07 to 3\.9e\+07 W\) but input set 'weather' has no "
                     "process heat", err)
    err = _refused(common, capsys, tmp_path / "b")
    assert "the study on a plant needs the plant's tower: give preset" in err
    err = _refused([*common, "--preset", str(preset), "--folds", "3"], capsys, tmp_path / "c")
    assert "the log spans 6 days" in err and "it holds 2 fold(s)" in err
    err = _refused(["--data", str(data), "--preset", str(preset), "--validate-days", "5"], capsys, tmp_path / "d")
    assert "need 47 days" in err
    err = _refused([*common, "--preset", str(preset), "--periods", "1"], capsys, tmp_path / "e")
    assert "--periods belong to the simulated study" in err
    err = _refused(["--train-days", "2"], capsys, tmp_path / "f")
    assert "--train-days belong to the study of a log: give --data" in err
    err = _refused([*common, "--preset", str(preset), "--models", "nn,transformer"], capsys, tmp_path / "g")
    assert "models must be a non-empty subset of" in err and "'transformer'" in err
