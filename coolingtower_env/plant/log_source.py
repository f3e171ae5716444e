"""A plant's log as an env's weather and load: ``gym.make("CoolingTowerLoad-v0", plant_log="data/plant.parquet")``.

The log is a dataset in the schema of :mod:`coolingtower_env.data.format` (what ``coolingtower import-log``
writes), usually in segments with gaps between them. The env runs on a contiguous minute grid that
spans the log:

- it starts at the midnight one day before the log's first day and ends one day after its last
  minute, so that every episode's history (a surrogate's warm-up) and forecasts (observation v1/v2,
  up to 4 h ahead) read minutes of the grid, never a wrap to its other end;
- the minutes the log has carry its weather (dry bulb, dew point, RH, humidity ratio, pressure, wet
  bulb as logged), its process heat and what the plant did: its fan powers and its measured basin
  temperature (what the ``logged`` controller replays, :mod:`agents.logged`);
- the other minutes (gaps, and the padding) hold the nearest logged minute's values (the last one
  before, or at the grid's start the first one after). No plant ever runs there: an episode lies
  inside one segment. Only a forecast that looks past a segment's end, or a surrogate's warm-up
  before its start, reads held values. The measured basin temperature is not held: NaN there.

:class:`LogSource` also gives the minutes each segment covers, from which the task allows only episode
starts whose whole episode lies inside one segment. ``exclude``: spans [from, to) of the log that no plant
runs in (a calibration's excluded days, ``surrogates.exclusion.excluded_intervals``): the segments are cut
at them, so no episode starts on, or runs through, an excluded minute.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from coolingtower_env.data.columns import BASIN_TEMP_COLUMN, FAN_COLUMNS, PROCESS_HEAT_COLUMN, WEATHER_COLUMNS

from coolingtower_env.data.format import load_dataset, segment_bounds
from coolingtower_env.inputs.weather import Weather
from coolingtower_env.plant.support import LogSupport, log_support

__all__ = ["LogSource", "covered_start_minutes", "covers", "describe_days", "load_log_source"]

MINUTES_PER_DAY = 1440
_MINUTE = np.timedelta64(1, "m")
_DAY = np.timedelta64(1, "D")


class LogSource(NamedTuple):
    """A log on the env's minute grid (module docstring).

    weather: the grid's weather; process_heat_w: Q_p per grid minute [W] (float64); segment_minutes:
    int64 (n, 2) grid-minute spans [start, stop) of the log's segments; path: the log file; support: the
    ranges its logged minutes covered (:mod:`coolingtower_env.plant.support`); fan_kw: the logged fan powers
    per grid minute, float64 (n_minutes, n_fans) [kW], held like the weather; basin_temp_c: the measured T_b
    at the end of each grid minute [°C], NaN where the log has no minute.
    """

    weather: Weather
    process_heat_w: np.ndarray
    segment_minutes: np.ndarray
    path: str
    support: LogSupport
    fan_kw: np.ndarray
    basin_temp_c: np.ndarray


Spans = tuple[tuple[np.datetime64, np.datetime64], ...]


def _checked_spans(exclude) -> Spans:
    """``exclude`` (pairs (from, to) of anything numpy reads as a datetime) as minute pairs; ValueError names a bad one."""
    spans = []
    for item in exclude:
        try:
            first, last = (np.datetime64(value, "m") for value in item)
        except (TypeError, ValueError) as error:
            raise ValueError(f"plant_exclude: each entry must be a pair (from, to) of datetimes, got {item!r}") from error
        if not first < last:
            raise ValueError(f"plant_exclude: from must come before to, got {item!r}")
        spans.append((first, last))
    return tuple(spans)


def _cut(segment_minutes: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """The spans [start, stop) of ``segment_minutes`` (n, 2) without the minutes of ``holes`` (m, 2)."""
    out = []
    for begin, end in segment_minutes:
        pieces = [(int(begin), int(end))]
        for hole_begin, hole_end in holes:
            pieces = [piece for a, b in pieces
                      for piece in ((a, min(b, hole_begin)), (max(a, hole_end), b)) if piece[0] < piece[1]]
        out += pieces
    return np.array(out, dtype=np.int64).reshape(-1, 2)


@functools.lru_cache(maxsize=4)
def _load_cached(path: str, _mtime_ns: int, _size: int, exclude: Spans = ()) -> LogSource:
    """Read and lay out one log; the unused mtime/size arguments make an edited file miss the cache."""
    frame = load_dataset(path)
    time = frame["time"].to_numpy(dtype="datetime64[ns]")
    first = time[0].astype("datetime64[D]") - _DAY
    last = time[-1].astype("datetime64[D]") + 2 * _DAY
    grid = np.arange(first, last, _MINUTE).astype("datetime64[ns]")
    minute = ((time - first) // _MINUTE).astype(np.int64)
    columns = [*WEATHER_COLUMNS, PROCESS_HEAT_COLUMN, *FAN_COLUMNS]
    logged = pd.DataFrame(frame[[*columns, BASIN_TEMP_COLUMN]].to_numpy(dtype=np.float64),
                          columns=[*columns, BASIN_TEMP_COLUMN], index=minute).reindex(np.arange(len(grid)))
    held = logged[columns].ffill().bfill()
    weather = Weather(time=grid, source=f"plant log {path}", **{name: held[name].to_numpy() for name in WEATHER_COLUMNS})
    spans = segment_bounds(frame)
    segment_minutes = np.stack([minute[spans[:, 0]], minute[spans[:, 1] - 1] + 1], axis=-1)
    if exclude:
        holes = np.array([[(when - first) // _MINUTE for when in span] for span in exclude], dtype=np.int64)
        segment_minutes = _cut(segment_minutes, holes)
    return LogSource(weather, held[PROCESS_HEAT_COLUMN].to_numpy(), segment_minutes, path, log_support(frame),
                     held[list(FAN_COLUMNS)].to_numpy(), logged[BASIN_TEMP_COLUMN].to_numpy())


def load_log_source(path: str | os.PathLike[str], exclude=()) -> LogSource:
    """The :class:`LogSource` of a dataset file (cached per process, keyed on path, mtime, size and ``exclude``:
    spans (from, to) cut out of its segments, module docstring)."""
    spans = _checked_spans(exclude)
    resolved = str(Path(path).expanduser().resolve())
    if not os.path.isfile(resolved):
        raise FileNotFoundError(f"plant_log: file not found: {path}")
    stat = os.stat(resolved)
    return _load_cached(resolved, stat.st_mtime_ns, stat.st_size, spans)


def covered_start_minutes(source: LogSource, episode_minutes: int) -> np.ndarray:
    """Grid minutes of the midnights from which a whole episode of ``episode_minutes`` lies in one segment."""
    starts = []
    for begin, end in source.segment_minutes:
        first_midnight = -(-begin // MINUTES_PER_DAY) * MINUTES_PER_DAY
        starts.append(np.arange(first_midnight, end - episode_minutes + 1, MINUTES_PER_DAY))
    return np.concatenate(starts).astype(np.int64) if starts else np.zeros(0, np.int64)


def covers(source: LogSource, start_minute: int, episode_minutes: int) -> bool:
    """Whether one segment holds the minutes [start, start + episode_minutes)."""
    spans = source.segment_minutes
    return bool(np.any((spans[:, 0] <= start_minute) & (start_minute + episode_minutes <= spans[:, 1])))


def describe_days(weather: Weather, start_minutes: np.ndarray) -> str:
    """Start days as runs of consecutive dates, e.g. '2017-03-02 to 2017-03-09, 2017-03-12'."""
    if len(start_minutes) == 0:
        return "none"
    days = (weather.time[0].astype("datetime64[D]") + start_minutes // MINUTES_PER_DAY).astype("datetime64[D]")
    breaks = np.flatnonzero(np.diff(days) != _DAY) + 1
    runs = []
    for run in np.split(days, breaks):
        first, last = np.datetime_as_string(run[[0, -1]], unit="D")
        runs.append(first if len(run) == 1 else f"{first} to {last}")
    return ", ".join(runs)
