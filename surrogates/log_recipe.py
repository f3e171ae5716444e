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
- the physics weight and the L-BFGS budget chosen on validation segments inside the training rows
  (:func:`choose_on_validation`): the last :data:`VALIDATION_FRACTION` of the training minutes (a segment across
  the cut is cut there) are set aside; each weight of :data:`PHYSICS_WEIGHTS` (one run for a model without a
  physics residual) trains on the rest, and its weights after each budget of :func:`lbfgs_ladder` (0: Adam only)
  are scored by the held-out protocol (:mod:`surrogates.held_out`) on the set-aside rows. The Hybrid also scores
  its white box alone (the correction at zero, what an untrained Hybrid is). The candidate with the lowest 24-h
  MAE (the segment MAE where no 24-h run fits) wins; the held-out rows of the log play no part. The model then
  trains on all the training rows with that weight and budget (the white box: no training).

  The L-BFGS budget is early stopping: on the faulty plant's logs L-BFGS keeps lowering the training loss while
  the validation error rises (the Hybrid on seed 0 at weight 100: 0.262 K at 24 h after 10 evaluations, 2.87 K
  after 100), because what a correction learns of the training weeks does not hold in later ones (fouling, the
  meter, a second cell).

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

__all__ = ["LBFGS_LADDER_SHARES", "LOG_CONFIG", "PHYSICS_WEIGHTS", "VALIDATION_FRACTION", "choose_on_validation",
           "lbfgs_ladder", "log_config", "validation_score", "validation_split"]

LOG_CONFIG = TrainingConfig(adam_iterations=300, lbfgs_max_evaluations=100, batch_windows=128, lbfgs_windows=256,
                            segment_minutes=360, training_mode="free_run")
"""The budget on a log (module docstring); ``training_mode`` applies to the models with output feedback."""
PHYSICS_WEIGHTS = (1.0, 100.0, 10_000.0)
"""The physics weights :func:`choose_on_validation` tries: the paper's, and the two that helped on logs."""
LBFGS_LADDER_SHARES = (0.0, 0.1, 0.25, 0.5, 1.0)
"""The L-BFGS budgets :func:`choose_on_validation` scores, as shares of the configured one (0: after Adam)."""
VALIDATION_FRACTION = 0.2
"""The share of the training minutes set aside to choose the physics weight on (the last ones)."""
RULE = "the lowest validation MAE at 24 h (over the segment where no 24-h run fits)"


def log_config(kind: str, base: TrainingConfig | None = None) -> TrainingConfig:
    """``base`` (default :data:`LOG_CONFIG`) for model ``kind``: free run only for a model with output feedback."""
    base = LOG_CONFIG if base is None else base
    feedback = model_kind(kind).model_class().feedback
    return base if feedback else dataclasses.replace(base, training_mode="teacher_forcing")


def lbfgs_ladder(max_evaluations: int) -> tuple[int, ...]:
    """The L-BFGS budgets scored for a configured ``max_evaluations``: :data:`LBFGS_LADDER_SHARES` of it, distinct."""
    return tuple(sorted({int(round(share * max_evaluations)) for share in LBFGS_LADDER_SHARES}))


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
    """(``config`` with the physics weight and the L-BFGS budget that won on validation, the record of the choice)
    for ``kind`` trained on the rows of ``frame`` before its validation part (module docstring). A model without a
    physics residual tries no weight; the Hybrid's white box alone wins as ``adam_iterations`` = L-BFGS = 0."""
    inner, validation = validation_split(frame)
    model_class = model_kind(kind).model_class()
    ladder = lbfgs_ladder(config.lbfgs_max_evaluations)
    candidates = []
    if getattr(model_class, "physics_in_step", False):
        began = time.perf_counter()
        white_box, _ = fit(kind, inner, input_set=input_set, preset=tower,
                           config=dataclasses.replace(config, adam_iterations=0, lbfgs_max_evaluations=0))
        candidates.append({"physics_weight": None, "white_box": True, "adam_iterations": 0, "lbfgs_evaluations": 0,
                           "errors": held_out_errors(white_box, validation)[0],
                           "training_s": time.perf_counter() - began})
    for weight in weights if model_class.physics_informed else (None,):
        began = time.perf_counter()
        trial = config if weight is None else dataclasses.replace(config, physics_weight=weight)
        model, history = fit(kind, inner, input_set=input_set, preset=tower,
                             config=dataclasses.replace(trial, lbfgs_snapshot_evaluations=ladder[:-1]))
        training_s = time.perf_counter() - began
        final_state = {name: value.clone() for name, value in model.state_dict().items()}
        for budget in ladder:
            model.load_state_dict(history.lbfgs_snapshots.get(budget, final_state))
            candidates.append({"physics_weight": weight, "adam_iterations": config.adam_iterations,
                               "lbfgs_evaluations": budget, "errors": held_out_errors(model, validation)[0],
                               "training_s": training_s})
    best = candidates[int(np.nanargmin([validation_score(candidate["errors"]) for candidate in candidates]))]
    # the chosen budget's run is chunked at the same smaller budgets as the candidate's (the same L-BFGS path)
    chosen = dataclasses.replace(config, adam_iterations=best["adam_iterations"],
                                 lbfgs_max_evaluations=best["lbfgs_evaluations"],
                                 lbfgs_snapshot_evaluations=tuple(b for b in ladder if b < best["lbfgs_evaluations"]),
                                 physics_weight=config.physics_weight if best["physics_weight"] is None
                                 else best["physics_weight"])
    times = validation["time"].to_numpy()
    return chosen, {"validation": {"from": str(np.datetime_as_string(times[0], unit="m")),
                                   "to": str(np.datetime_as_string(times[-1], unit="m")), "minutes": len(validation)},
                    "train_minutes": len(inner), "candidates": candidates,
                    "chosen_physics_weight": best["physics_weight"], "chosen_lbfgs_evaluations": best["lbfgs_evaluations"],
                    "chosen_white_box": bool(best.get("white_box", False)), "rule": RULE}
