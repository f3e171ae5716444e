"""How well ``logged``, the plant's own control replayed (:mod:`agents.logged`), reproduces the plant's
measured basin temperature on an env of its pair: the check that the env describes the plant where the
plant itself went, for comparison with the calibration's held-out 24-h free-run MAE (the benchmark on a
plant reports it, :mod:`agents.benchmark.plant_report`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import pandas as pd

from agents.control import controller_days
from agents.evaluation import run_controller
from agents.logged import LoggedControl

__all__ = ["logged_basin_temp_c", "replay_agreement"]


def logged_basin_temp_c(controller: LoggedControl, step_ends: np.ndarray) -> np.ndarray:
    """The T_b [°C] the controller's log holds at the end of each step ending at ``step_ends`` (datetime64): the
    value logged at the end of the step's last minute, what the env's T_b at that step is compared with (NaN where
    the log has none)."""
    minutes = np.asarray(step_ends).astype("datetime64[m]").astype(np.int64) - controller.first_epoch_minute
    return controller.log.basin_temp_c[minutes - 1]


def replay_agreement(env: Any, controller: LoggedControl, days: Iterable[Any]) -> pd.DataFrame:
    """Per day that ``controller`` runs on (:func:`agents.control.controller_days`): the MAE [K] of the replay's
    T_b at the end of each step on ``env`` (an env on the controller's log) against the logged T_b at that
    instant, run from the measured T_b at the day's midnight (``mae_measured_start_k``) and from the env's
    shared start state (``mae_shared_start_k``, what the benchmark scores), and the logged T_b's mean
    (``measured_mean_c``)."""
    log = controller.log
    kept, _ = controller_days(controller, days)
    rows = []
    for day in kept:
        midnight = int(np.datetime64(day, "m").astype(np.int64)) - controller.first_epoch_minute
        before = log.basin_temp_c[midnight - 1]  # the T_b at the end of the minute before midnight
        start_c = float(before if np.isfinite(before) else log.basin_temp_c[midnight])
        errors = {}
        for label, basin_temp_c in (("measured", start_c), ("shared", None)):
            run = run_controller(env, controller, start=day, days=1.0, basin_temp_c=basin_temp_c).to_dataframe()
            measured = logged_basin_temp_c(controller, run["time"].to_numpy())
            errors[label] = float(np.nanmean(np.abs(run["basin_temp_c"].to_numpy() - measured)))
        rows.append({"day": day, "mae_measured_start_k": errors["measured"], "mae_shared_start_k": errors["shared"],
                     "measured_mean_c": float(np.nanmean(log.basin_temp_c[midnight:midnight + 1440]))})
    return pd.DataFrame(rows, columns=["day", "mae_measured_start_k", "mae_shared_start_k", "measured_mean_c"])
