"""``logged``: the plant's own control (its BMS) as a controller, replayed from the plant's log.

    coolingtower closed-loop --plant-log data/plant.parquet --preset runs/plant/calibration/preset.json \
        --controllers logged,thermostat,mpc --out runs/plant/closed_loop
    coolingtower evaluate --plant-log data/plant.parquet --preset runs/plant/calibration/preset.json \
        --baseline logged --start 2017-08-01 --days 7
    coolingtower benchmark --plant-log ... (on a plant it runs ``logged`` beside the rules and the MPC)

Each 15-minute step (the env's control interval) sets each fan to the mean of its logged powers over the
step's minutes, clipped to [0, P_max]: what the plant did, as the env's action space can say it. It reads
them from the env's plant log (``task.log``, :class:`coolingtower_env.plant.log_source.LogSource`), so it
runs on either env of a plant's pair and refuses an env without a log.

Days the calibration excluded (``excluded_days.json`` next to its ``preset.json``,
:mod:`surrogates.exclusion`: days the white box cannot explain, such as a fault) are skipped: the
controller names them in ``excluded_days`` (:func:`agents.control.controller_days` leaves them out of a
run of days) and refuses to act on them, since on such a day the env's T_b and cost are not the plant's.

:func:`agents.fidelity.logged_replay.replay_agreement` measures how well the replay on an env reproduces the
logged T_b.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import pandas as pd

from agents.control import control_spec

__all__ = ["LOGGED", "LoggedControl"]

LOGGED = "logged"
"""The controller's name in :mod:`agents.controllers`."""


def _task(env: Any) -> Any:
    base = getattr(env, "unwrapped", env)
    return getattr(base, "task", base)


def _iso_day(value: Any, field: str) -> str:
    try:
        return pd.Timestamp(value).date().isoformat()
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected dates, got {value!r}") from None


class LoggedControl:
    """The plant's own control: per step the mean of the logged fan powers over its minutes (module docstring).

    Args:
        env: an env on a plant's log (``plant_log=``), wrapped or not, or its task.
        excluded_days: days not to replay (e.g. :func:`surrogates.exclusion.preset_excluded_days`), as dates or ISO strings.
    """

    def __init__(self, env: Any, *, excluded_days: Iterable[Any] = ()) -> None:
        task = _task(env)
        log = getattr(task, "log", None)
        if log is None:
            raise ValueError(f"controller {LOGGED!r} replays a plant's log: build its env with plant_log= "
                             f"(coolingtower import-log), got {env!r} without one")
        if isinstance(excluded_days, (str, bytes)):
            raise TypeError(f"excluded_days must be a collection of dates, got the string {excluded_days!r}")
        self.spec = control_spec(env)
        if log.fan_kw.shape[1] != self.spec.n_fans:
            raise ValueError(f"plant_log {log.path}: {log.fan_kw.shape[1]} fan column(s), the env has "
                             f"{self.spec.n_fans} fans")
        self.log = log
        """The env's plant log (its fans, and the measured T_b :mod:`agents.fidelity.logged_replay` compares with)."""
        self.log_path = log.path
        self.fan_kw = np.clip(log.fan_kw, 0.0, self.spec.fan_power_max_kw)
        """Per grid minute the logged fan powers inside [0, P_max] [kW]."""
        self.segment_minutes = log.segment_minutes
        self.first_epoch_minute = int(task.epoch_minutes[0])
        self.step_minutes = int(task.control_minutes)
        self.excluded_days = tuple(sorted({_iso_day(day, "excluded_days") for day in excluded_days}))
        """ISO dates this replay skips and refuses to act on."""

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """The mean logged fan powers [kW] over the step that starts at ``info["time"]``."""
        minute = int(info["time"]) - self.first_epoch_minute
        stop = minute + self.step_minutes
        spans = self.segment_minutes
        if not np.any((spans[:, 0] <= minute) & (stop <= spans[:, 1])):
            raise ValueError(f"controller {LOGGED!r}: the step from {self._time(minute)} is not inside one segment "
                             f"of the log {self.log_path}: there is nothing to replay")
        day = self._time(minute)[:10]
        if day in self.excluded_days:
            raise ValueError(f"controller {LOGGED!r}: {day} is a day the calibration excluded (the env does not "
                             "describe the plant there); leave it out of the run (agents.control.controller_days)")
        return self.fan_kw[minute:stop].mean(axis=0)

    def _time(self, minute: int) -> str:
        return str(np.datetime64(self.first_epoch_minute + minute, "m"))

    def __repr__(self) -> str:
        return f"LoggedControl(log={self.log_path!r}, excluded_days={list(self.excluded_days)})"
