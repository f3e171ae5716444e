"""The defaults of ``train-surrogate`` on a log (issue 38): the recipe that works on logs.

    coolingtower train-surrogate --model phylstm_wf --inputs weather_load --data plant.parquet \\
        --preset runs/plant/calibration/preset.json --out runs/plant/phylstm_wf

On data held out by time (a log with segments, or ``--validate-from``) and without any budget option
(``--adam-iterations``, ``--lbfgs-evaluations``, ``--physics-weight``, ``--segment-minutes``, ``--mode``, ...),
a learned model trains with :data:`LOG_CONFIG` instead of the paper's budget:

- free run for the models with output feedback (PhyLSTM_WF and the Hybrid): the paper's teacher forcing
  diverges in free run on a log (docs/real_plant);
- the training horizon :data:`LOG_CONFIG`'s ``segment_minutes`` (6 h; the horizon curriculum grows to it over
  the Adam iterations): on the real log of issue 38, 6 h instead of 1 h took PhyLSTM_WF's 24-h error from
  0.492 to 0.401 K; the L-BFGS batch is smaller so that an evaluation costs about what 1,024 one-hour
  windows cost;
- the physics weight chosen on validation segments inside the training rows (:func:`choose_on_validation`):
  the last :data:`VALIDATION_FRACTION` of the training minutes (a segment across the cut is cut there) are
  set aside, each weight of :data:`PHYSICS_WEIGHTS` trains on the rest, each is scored by the held-out
  protocol (:mod:`surrogates.held_out`) on the set-aside rows, and the one with the lowest 24-h MAE (the
  segment MAE where no 24-h run fits) wins. The held-out rows of the log play no part. The model is then
  trained on all the training rows with that weight. Models without a physics residual (NN, LSTM) train
  once.
- each candidate trains with :data:`CANDIDATE_LBFGS_EVALUATIONS` L-BFGS evaluations, the model chosen (and a model
  trained once) with :data:`LOG_CONFIG`'s 300: the choice needs a ranking, the final model its accuracy. On the
  clean plant 300 instead of 100 took PhyLSTM_WF from 0.309 to 0.236 K at 24 h held out, and on the faulty seeds
  0 and 3 from 0.307 and 0.262 to 0.252 and 0.213 K (at the weights chosen; BENCHMARKS.md). 1,000 Adam
  iterations with 100 evaluations gave 0.359 K on the clean plant.
- the Hybrid's white box gets its approach map (:mod:`surrogates.hybrid`: a gain and an offset of the approach to
  the wet bulb, fitted on the white box's free runs) when the map predicts better on days it was not fitted on:
  all the training rows' days in :data:`~surrogates.hybrid.APPROACH_MAP_FOLDS` blocks, each scored with the map
  fitted on the others (two numbers and no training loop, so one free run serves every block). The last 20 %
  alone would be one block: on the faulty plant's seed 3 it is the one block of five where the map does not help.
  The Hybrid then also scores that white box alone (the correction at zero, what an untrained Hybrid is) beside
  the corrections at each weight, which train on it; when it wins, the Hybrid is its white box, untrained. On the faulty plant's logs a learned correction can run away
  in free run (validation 24 h 0.75-5.2 K against the white box's 0.29 K on seed 3), because what it learns of
  the training weeks does not hold in later ones; with this candidate the Hybrid cannot lose to its own white
  box on the validation rows.

Tried and not kept: the L-BFGS budget chosen the same way (0, 10, 25, 50 or 100 evaluations, early stopping).
It kept the Hybrid from running away too, but the plain LSTM and PhyLSTM_WF came out worse held out on the faulty
plant (docs/real_plant, BENCHMARKS.md): ten days of validation runs choose among 15 candidates by noise.

The summary's ``log_recipe`` records the split, every candidate's validation errors and the choice.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import pandas as pd

from coolingtower_env.data.format import segment_bounds
from coolingtower_env.tower.presets import TowerPreset
from surrogates.held_out import EVERY_MINUTES, HISTORY_MINUTES, RUN_MINUTES, held_out_errors, split_by_time
from surrogates.registry import model_kind
from surrogates.segments import describe, free_run_starts
from surrogates.training import TrainingConfig, fit

__all__ = ["CANDIDATE_LBFGS_EVALUATIONS", "LOG_CONFIG", "PHYSICS_WEIGHTS", "VALIDATION_FRACTION", "choose_on_validation",
           "log_config", "validation_score", "validation_split"]

LOG_CONFIG = TrainingConfig(adam_iterations=300, lbfgs_max_evaluations=300, batch_windows=128, lbfgs_windows=256,
                            segment_minutes=360, training_mode="free_run")
"""The budget on a log (module docstring); ``training_mode`` applies to the models with output feedback."""
CANDIDATE_LBFGS_EVALUATIONS = 100
"""The L-BFGS budget of each candidate :func:`choose_on_validation` scores (at most the config's)."""
PHYSICS_WEIGHTS = (1.0, 100.0, 10_000.0)
"""The physics weights :func:`choose_on_validation` tries: the paper's, and the two that helped on logs."""
VALIDATION_FRACTION = 0.2
"""The share of the training minutes set aside to choose the physics weight on (the last ones)."""
RULE = "the lowest validation MAE at 24 h (over the segment where no 24-h run fits)"


def log_config(kind: str, base: TrainingConfig | None = None) -> TrainingConfig:
    """``base`` (default :data:`LOG_CONFIG`) for model ``kind``: free run only for a model with output feedback."""
    base = LOG_CONFIG if base is None else base
    feedback = model_kind(kind).model_class().feedback
    return base if feedback else dataclasses.replace(base, training_mode="teacher_forcing")


def validation_split(frame: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(the rows that train the candidates, the validation rows): the last :data:`VALIDATION_FRACTION` of
    ``frame``'s minutes set aside, by time; ValueError when they hold no 24-h run of the protocol."""
    cut = frame["time"].to_numpy()[int(round((1.0 - VALIDATION_FRACTION) * len(frame)))]
    inner, validation = split_by_time(frame, cut)
    bounds = segment_bounds(validation)
    if not free_run_starts(bounds, HISTORY_MINUTES, RUN_MINUTES, EVERY_MINUTES).size:
        raise ValueError(f"the last {VALIDATION_FRACTION:.0%} of the training rows ({describe(bounds)}) hold no "
                         f"{HISTORY_MINUTES} + {RUN_MINUTES} minutes in one segment to choose the physics weight on: "
                         "give --physics-weight (and a budget) instead")
    return inner, validation


def validation_score(errors: dict[str, Any]) -> float:
    """What the choice minimises of :func:`surrogates.held_out.held_out_errors`' ``errors``: the 24-h MAE [K], the
    segment MAE where no 24-h run fits, NaN where neither does."""
    value = errors["mae_1440min_k"] if errors["mae_1440min_k"] is not None else errors["mae_segment_k"]
    return np.nan if value is None else float(value)


def choose_on_validation(kind: str, frame: pd.DataFrame, tower: TowerPreset, input_set: str, config: TrainingConfig,
                         weights: tuple[float, ...] = PHYSICS_WEIGHTS) -> tuple[TrainingConfig, dict[str, Any]]:
    """(``config`` with the physics weight that won on validation, the record of the choice) for the physics-informed
    ``kind`` trained on the rows of ``frame`` before its validation part (module docstring). When the Hybrid's white
    box alone wins (with its approach map when that cross-validates better), the config trains nothing (0 Adam
    iterations, 0 L-BFGS evaluations). Each candidate trains with at most :data:`CANDIDATE_LBFGS_EVALUATIONS`
    L-BFGS evaluations; the config returned keeps ``config``'s."""
    inner, validation = validation_split(frame)
    trials: list[tuple[float | None, TrainingConfig, bool]] = []
    candidates: list[dict[str, Any]] = []

    def score(weight: float | None, trial: TrainingConfig, white_box: bool,
              approach_map: dict[str, Any] | None = None) -> None:
        began = time.perf_counter()
        budget = min(trial.lbfgs_max_evaluations, CANDIDATE_LBFGS_EVALUATIONS)
        capped = dataclasses.replace(trial, lbfgs_max_evaluations=budget, lbfgs_snapshot_evaluations=tuple(
            evaluations for evaluations in trial.lbfgs_snapshot_evaluations if evaluations < budget))
        model, _ = fit(kind, inner, input_set=input_set, config=capped, preset=tower, approach_map=approach_map)
        errors, _ = held_out_errors(model, validation)
        trials.append((weight, trial, white_box))
        candidates.append({"physics_weight": weight, **({"white_box": True} if white_box else {}),
                           **({"approach_map": model.training_info["approach_map"]}
                              if "approach_map" in model.training_info else {}),
                           "lbfgs_max_evaluations": budget, "errors": errors, "training_s": time.perf_counter() - began})

    cross_validation, inner_map = None, None
    if getattr(model_kind(kind).model_class(), "physics_in_step", False):
        untrained = dataclasses.replace(config, adam_iterations=0, lbfgs_max_evaluations=0, approach_map=False)
        white_box, _ = fit(kind, frame, input_set=input_set, config=untrained, preset=tower)
        cross_validation = white_box.cross_validate_approach_map(frame)
        config = dataclasses.replace(config, approach_map=cross_validation["mapped_better"])
        score(None, dataclasses.replace(untrained, approach_map=config.approach_map), True)
        inner_map = candidates[0].get("approach_map")  # the weights train on ``inner`` too: fitted once
    for weight in weights:
        score(weight, dataclasses.replace(config, physics_weight=weight), False, inner_map)
    best = int(np.nanargmin([validation_score(candidate["errors"]) for candidate in candidates]))
    weight, chosen, white_box_chosen = trials[best]
    times = validation["time"].to_numpy()
    return chosen, {"validation": {"from": str(np.datetime_as_string(times[0], unit="m")),
                                   "to": str(np.datetime_as_string(times[-1], unit="m")), "minutes": len(validation)},
                    "train_minutes": len(inner), "candidates": candidates, "chosen_physics_weight": weight,
                    "chosen_white_box": white_box_chosen, "chosen_approach_map": chosen.approach_map,
                    **({"approach_map_cross_validation": cross_validation} if cross_validation else {}), "rule": RULE}
