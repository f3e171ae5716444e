"""train-surrogate's defaults on a log (issue 38, surrogates/log_recipe.py): free run, the horizon, the physics
weight chosen on validation segments inside the training rows, never on the held-out ones."""

from __future__ import annotations

import dataclasses
import json
import types

import numpy as np
import pytest

import surrogates.log_recipe as log_recipe
from coolingtower.cli import main
from coolingtower_env.data.format import save_dataset
from coolingtower_env.tower.presets import PRESETS, save_preset
from helpers import plant_log

PLANT = PRESETS["paper"].replace(name="plant", basin_volume_m3=600.0, range_k=7.0)
SPANS = ((0, 8000), (8100, 10500))
"""Two segments: the first trains (its last 1,600 minutes validate the weights), the second is held out."""
TINY = dataclasses.replace(log_recipe.LOG_CONFIG, adam_iterations=3, lbfgs_max_evaluations=2, batch_windows=8,
                           lbfgs_windows=8, segment_minutes=12)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    directory = tmp_path_factory.mktemp("plant")
    log, _, _ = plant_log(SPANS, preset=PLANT)
    return save_dataset(log, directory / "plant.parquet"), save_preset(PLANT, directory / "preset.json")


@pytest.fixture
def tiny_recipe(monkeypatch):
    """The recipe at a test's budget; records the rows every candidate is trained and scored on."""
    monkeypatch.setattr(log_recipe, "LOG_CONFIG", TINY)
    seen = {"fit": [], "scored": []}
    fit, scored = log_recipe.fit, log_recipe.held_out_errors

    def recording_fit(kind, frame, **kwargs):
        seen["fit"].append((frame["time"].iloc[0], frame["time"].iloc[-1], kwargs["config"]))
        return fit(kind, frame, **kwargs)

    def recording_errors(model, frame):
        seen["scored"].append((frame["time"].iloc[0], frame["time"].iloc[-1]))
        return scored(model, frame)

    monkeypatch.setattr(log_recipe, "fit", recording_fit)
    monkeypatch.setattr(log_recipe, "held_out_errors", recording_errors)
    return seen


def _train(files, out, *options, model="phylstm_wf"):
    data, preset = files
    assert main(["train-surrogate", "--model", model, "--data", str(data), "--preset", str(preset), "--inputs",
                 "weather_load", "--no-progress", *options, "--out", str(out)]) == 0
    return json.loads((out / "summary.json").read_text())


def test_without_budget_options_the_physics_weight_is_chosen_on_validation_rows(files, tmp_path, tiny_recipe, capsys,
                                                                              monkeypatch):
    monkeypatch.setattr(log_recipe, "CANDIDATE_LBFGS_EVALUATIONS", 1)
    summary = _train(files, tmp_path / "wf")
    recipe, config = summary["log_recipe"], summary["config"]
    assert "the recipe on a log" in capsys.readouterr().out
    weights = [candidate["physics_weight"] for candidate in recipe["candidates"]]
    assert weights == list(log_recipe.PHYSICS_WEIGHTS) and not recipe["chosen_white_box"]
    scores = [candidate["errors"]["mae_1440min_k"] for candidate in recipe["candidates"]]
    assert recipe["chosen_physics_weight"] == weights[int(np.argmin(scores))] == config["physics_weight"]
    assert (config["training_mode"], config["segment_minutes"], config["adam_iterations"]) == ("free_run", 12, 3)
    # the candidates rank on the smaller L-BFGS budget, the model chosen trains with the recipe's
    assert [candidate.lbfgs_max_evaluations for _, _, candidate in tiny_recipe["fit"]] == [1, 1, 1]
    assert [candidate["lbfgs_max_evaluations"] for candidate in recipe["candidates"]] == [1, 1, 1]
    assert config["lbfgs_max_evaluations"] == summary["training"]["lbfgs_evaluations"] == 2
    # the candidates train before the validation rows, are scored on them, and neither touches the held-out rows
    held_from = np.datetime64(summary["held_out"]["from"])
    validation_from = np.datetime64(recipe["validation"]["from"])
    assert recipe["validation"]["minutes"] == 1600 and recipe["train_minutes"] == 6400
    for first, last, candidate in tiny_recipe["fit"]:
        assert last.to_datetime64() < validation_from and candidate.training_mode == "free_run"
    assert len(tiny_recipe["scored"]) == 3
    for first, last in tiny_recipe["scored"]:
        assert first.to_datetime64() == validation_from and last.to_datetime64() < held_from


def _untrained(model) -> bool:
    return not any(bool(value.abs().sum()) for name, value in model.state_dict().items() if name.startswith("head"))


@pytest.mark.parametrize("white_box_wins", [True, False])
def test_the_hybrid_s_white_box_alone_is_a_candidate(files, tmp_path, tiny_recipe, monkeypatch, capsys,
                                                     white_box_wins):
    """The Hybrid scores its untrained white box beside the weights; when it wins, nothing is trained."""
    scored = log_recipe.held_out_errors

    def rigged(model, frame):  # the white box scores best, or worst
        errors, table = scored(model, frame)
        low, high = (0.1, 10.0) if white_box_wins else (10.0, 0.1)
        return {**errors, "mae_1440min_k": (low if _untrained(model) else high + errors["mae_1440min_k"])}, table

    monkeypatch.setattr(log_recipe, "held_out_errors", rigged)
    summary = _train(files, tmp_path / "hybrid", model="hybrid")
    recipe, config = summary["log_recipe"], summary["config"]
    assert recipe["candidates"][0]["white_box"] and len(recipe["candidates"]) == 1 + len(log_recipe.PHYSICS_WEIGHTS)
    cross_validation = recipe["approach_map_cross_validation"]
    assert len(cross_validation["fold_mae_mapped_k"]) == cross_validation["folds"] == 5
    assert recipe["chosen_approach_map"] is cross_validation["mapped_better"]
    assert all(("approach_map" in candidate) is cross_validation["mapped_better"] for candidate in recipe["candidates"])
    assert recipe["chosen_white_box"] is white_box_wins
    assert ("the white box alone, untrained" in capsys.readouterr().out) is white_box_wins
    if white_box_wins:
        assert recipe["chosen_physics_weight"] is None
        assert (config["adam_iterations"], config["lbfgs_max_evaluations"]) == (0, 0)
        assert summary["training"]["adam_iterations"] == summary["training"]["lbfgs_evaluations"] == 0
    else:
        assert recipe["chosen_physics_weight"] in log_recipe.PHYSICS_WEIGHTS and config["adam_iterations"] == 3


def test_a_budget_option_or_a_model_without_physics_skips_the_choice(files, tmp_path, tiny_recipe):
    summary = _train(files, tmp_path / "given", "--physics-weight", "5", "--adam-iterations", "2",
                     "--lbfgs-evaluations", "1", "--batch-windows", "4", "--lbfgs-windows", "4",
                     "--segment-minutes", "10")
    assert "log_recipe" not in summary and summary["config"]["physics_weight"] == 5.0
    assert summary["config"]["training_mode"] == "teacher_forcing" and not tiny_recipe["fit"]
    summary = _train(files, tmp_path / "lstm", model="lstm")
    assert summary["log_recipe"]["chosen_physics_weight"] is None and not tiny_recipe["fit"]
    assert (summary["config"]["training_mode"], summary["config"]["segment_minutes"]) == ("teacher_forcing", 12)


def test_validation_rows_without_a_24_h_run_are_refused(files):
    from coolingtower_env.data.format import load_dataset

    frame = load_dataset(files[0]).iloc[:4000]
    with pytest.raises(ValueError, match="hold no 60 \\+ 1440 minutes in one segment"):
        log_recipe.validation_split(frame)


def test_the_hybrid_s_corrections_train_on_its_mapped_white_box_when_that_cross_validates_better(
        files, tmp_path, tiny_recipe, monkeypatch, capsys):
    """The approach map is kept when it predicts the days it was not fitted on better: the white box alone and the
    weights then run with it, and the model that trains on all the training rows carries its map into the summary
    and the checkpoint."""
    import surrogates
    from surrogates.hybrid import Hybrid

    cross_validate = Hybrid.cross_validate_approach_map
    seen = []

    def rigged(self, frame):  # the map wins every block
        seen.append((frame["time"].iloc[0], frame["time"].iloc[-1]))
        return {**cross_validate(self, frame), "mapped_better": True}

    monkeypatch.setattr(Hybrid, "cross_validate_approach_map", rigged)
    summary = _train(files, tmp_path / "hybrid", model="hybrid")
    recipe, config = summary["log_recipe"], summary["config"]
    assert recipe["chosen_approach_map"] and config["approach_map"]
    assert all("approach_map" in candidate for candidate in recipe["candidates"])
    # the cross-validation runs on every training row (the recipe's own and its validation rows), not the held-out
    assert np.datetime64(recipe["validation"]["to"]) <= seen[0][1].to_datetime64() < np.datetime64(
        summary["held_out"]["from"])
    printed = capsys.readouterr().out
    assert "with its approach map" in printed and "approach map gain" in printed
    assert "the white box's approach map over 5 blocks of the" in printed and ": kept" in printed
    model = surrogates.load(tmp_path / "hybrid" / "model.safetensors")
    assert model.approach_map == (summary["approach_map"]["gain"], summary["approach_map"]["offset_k"])
    assert summary["approach_map"] == recipe["approach_map_cross_validation"]["fit"]  # one free run of all the rows
    assert summary["approach_map"]["minutes"] > recipe["candidates"][0]["approach_map"]["minutes"]


def test_the_approach_map_s_cross_validation_scores_each_block_of_days_with_a_map_fitted_on_the_others():
    """Block by block against a direct computation, and on a log whose approach is the white box's scaled the map
    wins; with too few days it is a ValueError."""
    from surrogates.hybrid import Hybrid

    rng = np.random.default_rng(0)
    days = np.repeat(np.arange("2017-06-01", "2017-06-11", dtype="datetime64[D]"), 100)
    wet_bulb = rng.uniform(15.0, 22.0, days.size)
    predicted = wet_bulb + rng.uniform(3.0, 9.0, days.size)
    measured = wet_bulb + 0.9 * (predicted - wet_bulb) + 0.5 + rng.normal(0.0, 0.05, days.size)
    runs = {"wet_bulb_c": wet_bulb, "measured_c": measured, "predicted_c": predicted, "day": days}

    probe = types.SimpleNamespace(_white_box_runs=lambda frame: runs)  # only the runs matter
    record = Hybrid.cross_validate_approach_map(probe, None)
    assert record["folds"] == 5 and record["days"] == 10 and record["mapped_better"]
    first = np.isin(days, days[:200])
    plain = float(np.abs(predicted[first] - measured[first]).mean())
    assert record["fold_mae_white_box_k"][0] == pytest.approx(plain)
    assert record["fold_mae_mapped_k"][0] < 0.1 < plain
    with pytest.raises(ValueError, match="needs at least 20 days"):
        Hybrid.cross_validate_approach_map(probe, None, folds=20)
    for folds in (1, 0, 2.0, True):
        with pytest.raises(ValueError, match="folds must be an int >= 2"):
            Hybrid.cross_validate_approach_map(probe, None, folds=folds)


def test_the_recipe_cross_validates_the_plain_white_box_even_from_a_config_with_the_map(files):
    """A caller's config with ``approach_map`` set does not fit a map before the cross-validation asks for none."""
    from coolingtower_env.data.format import load_dataset
    from coolingtower_env.tower.presets import load_preset
    from surrogates.held_out import split_by_time

    train, _ = split_by_time(load_dataset(files[0]))
    config = dataclasses.replace(TINY, approach_map=True, progress=False)
    chosen, recipe = log_recipe.choose_on_validation("Hybrid", train, load_preset(files[1]), "weather_load", config,
                                                     weights=(1.0,))
    assert "mapped_better" in recipe["approach_map_cross_validation"]
    assert chosen.approach_map is recipe["approach_map_cross_validation"]["mapped_better"]
