"""train-surrogate's defaults on a log (issue 38, surrogates/log_recipe.py): free run, the horizon, the physics
weight chosen on validation segments inside the training rows, never on the held-out ones."""

from __future__ import annotations

import dataclasses
import json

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


def test_without_budget_options_the_weight_and_budget_are_chosen_on_validation_rows(files, tmp_path, tiny_recipe,
                                                                                      capsys):
    summary = _train(files, tmp_path / "wf")
    recipe, config = summary["log_recipe"], summary["config"]
    printed = capsys.readouterr().out
    assert "the recipe on a log" in printed and "physics weight 100: 0: " in printed
    ladder = log_recipe.lbfgs_ladder(TINY.lbfgs_max_evaluations)
    assert ladder == (0, 1, 2)
    pairs = [(candidate["physics_weight"], candidate["lbfgs_evaluations"]) for candidate in recipe["candidates"]]
    assert pairs == [(weight, budget) for weight in log_recipe.PHYSICS_WEIGHTS for budget in ladder]
    scores = [log_recipe.validation_score(candidate["errors"]) for candidate in recipe["candidates"]]
    best = pairs[int(np.argmin(scores))]
    assert (recipe["chosen_physics_weight"], recipe["chosen_lbfgs_evaluations"]) == best
    assert (config["physics_weight"], config["lbfgs_max_evaluations"]) == best and not recipe["chosen_white_box"]
    assert summary["training"]["lbfgs_evaluations"] <= best[1] + 1  # torch's last line search may add one
    assert (config["training_mode"], config["segment_minutes"], config["adam_iterations"]) == ("free_run", 12, 3)
    # one run per weight, scored at every budget of the ladder; neither touches the held-out rows
    held_from = np.datetime64(summary["held_out"]["from"])
    validation_from = np.datetime64(recipe["validation"]["from"])
    assert recipe["validation"]["minutes"] == 1600 and recipe["train_minutes"] == 6400
    assert len(tiny_recipe["fit"]) == 3
    for first, last, candidate in tiny_recipe["fit"]:
        assert last.to_datetime64() < validation_from and candidate.training_mode == "free_run"
        assert candidate.lbfgs_snapshot_evaluations == (0, 1)
    assert len(tiny_recipe["scored"]) == 9
    for first, last in tiny_recipe["scored"]:
        assert first.to_datetime64() == validation_from and last.to_datetime64() < held_from


def test_the_budget_a_candidate_is_scored_at_is_its_snapshot(files, tmp_path, monkeypatch):
    """Each rung of the ladder scores the weights L-BFGS had after that many evaluations (0: after Adam), not the
    final ones: rung 0 equals a run without L-BFGS, the last one differs from it."""
    monkeypatch.setattr(log_recipe, "LOG_CONFIG", TINY)
    from coolingtower_env.data.format import load_dataset
    from coolingtower_env.tower.presets import load_preset

    frame = load_dataset(files[0])
    train = frame[frame["segment"] == 0].reset_index(drop=True)
    train.attrs["metadata"] = frame.attrs["metadata"]
    _, recipe = log_recipe.choose_on_validation("PhyLSTM_WF", train, load_preset(files[1]), "weather_load", TINY,
                                                weights=(1.0,))
    scores = [candidate["errors"]["mae_1440min_k"] for candidate in recipe["candidates"]]
    assert len(scores) == 3 and scores[0] != scores[-1]
    inner, validation = log_recipe.validation_split(train)
    adam_only, _ = log_recipe.fit("PhyLSTM_WF", inner, input_set="weather_load", preset=load_preset(files[1]),
                                  config=dataclasses.replace(TINY, physics_weight=1.0, lbfgs_max_evaluations=0))
    assert log_recipe.held_out_errors(adam_only, validation)[0]["mae_1440min_k"] == scores[0]


def test_the_hybrid_keeps_its_white_box_when_it_wins_on_validation(files, tmp_path, tiny_recipe, monkeypatch):
    """The Hybrid's untrained white box is a candidate; when it scores best, the model is not trained at all."""
    scored = log_recipe.held_out_errors

    def white_box_best(model, frame):  # any trained correction scores worse than the white box
        errors, table = scored(model, frame)
        untrained = not any(bool(value.abs().sum()) for name, value in model.state_dict().items() if "head" in name)
        return {**errors, "mae_1440min_k": 0.1 if untrained else 1.0 + errors["mae_1440min_k"]}, table

    monkeypatch.setattr(log_recipe, "held_out_errors", white_box_best)
    summary = _train(files, tmp_path / "hybrid", model="hybrid")
    recipe = summary["log_recipe"]
    assert recipe["candidates"][0]["white_box"] and recipe["chosen_white_box"]
    assert recipe["chosen_physics_weight"] is None and recipe["chosen_lbfgs_evaluations"] == 0
    assert summary["config"]["adam_iterations"] == 0 and summary["training"]["lbfgs_evaluations"] == 0
    assert len(recipe["candidates"]) == 1 + 3 * 3


def test_a_budget_option_skips_the_choice_and_a_model_without_physics_chooses_its_budget(files, tmp_path,
                                                                                           tiny_recipe):
    summary = _train(files, tmp_path / "given", "--physics-weight", "5", "--adam-iterations", "2",
                     "--lbfgs-evaluations", "1", "--batch-windows", "4", "--lbfgs-windows", "4",
                     "--segment-minutes", "10")
    assert "log_recipe" not in summary and summary["config"]["physics_weight"] == 5.0
    assert summary["config"]["training_mode"] == "teacher_forcing" and not tiny_recipe["fit"]
    summary = _train(files, tmp_path / "lstm", model="lstm")
    recipe = summary["log_recipe"]
    assert recipe["chosen_physics_weight"] is None and len(tiny_recipe["fit"]) == 1
    assert [candidate["lbfgs_evaluations"] for candidate in recipe["candidates"]] == [0, 1, 2]
    assert summary["config"]["lbfgs_max_evaluations"] == recipe["chosen_lbfgs_evaluations"]
    assert (summary["config"]["training_mode"], summary["config"]["segment_minutes"]) == ("teacher_forcing", 12)


def test_validation_rows_without_a_24_h_run_are_refused(files):
    from coolingtower_env.data.format import load_dataset

    frame = load_dataset(files[0]).iloc[:4000]
    with pytest.raises(ValueError, match="hold no 60 \\+ 1440 minutes in one segment"):
        log_recipe.validation_split(frame)
