"""Training data for the identified models: a minute-by-minute year simulated with the truth.

The paper (§V-A) drives both fans with random power levels held for random durations,
simulates the basin temperature T_b every minute and adds Gaussian noise (sigma 0.05 K)
to get the measured T_b^n. ``generate_dataset`` does the same with one of two fan schedules:

- ``"paper"``: each fan draws one of the preset's nonzero levels (``fan_levels_kw`` without
  0; {100, 150, 200, 250} kW for the paper preset), uniformly, and holds it for a duration
  uniform in [1, 3.75] days in whole minutes (1440-5400 min), as the authors' code does.
- ``"rich"``: for surrogates that must follow an RL agent, which switches fans often and
  anywhere in the action range. Each hold is off (0 kW) with probability 0.15, else uniform
  in [0, ``fan_power_max_kw``]; hold durations are log-uniform in [15 min, 6 h] (rounded to
  whole minutes), so short and long holds are equally represented per decade and the data
  shows both the fast response and the approach to steady state (time constant 20-30 min).

Both fans are independent (own random streams). Every random stream is drawn element by
element, so with the same seed a shorter dataset is exactly the start of a longer one.

Row convention (one row per minute k, ``time`` = start + k min): the fan powers, process heat
and weather are those held during minute k, [time, time + 1 min); ``basin_temp_c`` is the
noise-free T_b at the END of minute k (time + 1 min) and ``basin_temp_noisy_c`` that value plus
noise. So T_b[k] follows from T_b[k-1] and the inputs of row k; T_b before row 0 (the steady
state of the first minute's weather and fans) is ``metadata["basin_temp0_c"]``. Past the end
of the weather year the weather wraps around (periodic year) while ``time`` keeps counting.

Files (``save_dataset``/``load_dataset``): Parquet with the metadata as JSON in the schema
metadata under key ``b"coolingtower"``, or CSV with the metadata in ``<path>.meta.json``.
``load_dataset`` is also the way in for measured data (``train-surrogate --data``), so it checks
what training relies on: every column of :data:`COLUMNS` present, every value a finite number,
``time`` a naive timestamp on whole minutes, one row per minute (no gap, no duplicate, never
backwards). A violation is a ValueError naming the file, the column and the first bad row (for
CSV the file line as well).

Segments (measured data with holes, e.g. from ``coolingtower import-log``): an optional int column
``segment`` numbers stretches of consecutive minutes. Within a segment the rows are one per minute
as above; from one segment to the next the number rises and time jumps forward (by any amount: that
is the gap, where no minute exists). A file without the column is one segment, number 0.
:func:`segment_bounds` gives the row span of each segment; every consumer (training windows,
validation, study folds, env episodes) keeps its windows inside one span.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from coolingtower_env import loads, physics
from coolingtower_env.files import atomic_write
from coolingtower_env.presets import TowerPreset, get_preset
from coolingtower_env.simulation import simulate
from coolingtower_env.weather import TimeLike, Weather, load_weather

N_FANS = 2
MINUTES_PER_DAY = 1440
DT_S = 60.0
"""Physics step and row spacing of a dataset [s]."""

PAPER_HOLD_MIN = 1440
PAPER_HOLD_MAX = 5400
"""Hold durations of the 'paper' schedule, uniform in [1, 3.75] days [min]."""
RICH_HOLD_MIN = 15
RICH_HOLD_MAX = 360
"""Hold durations of the 'rich' schedule, log-uniform in [15 min, 6 h] [min]."""
RICH_OFF_PROBABILITY = 0.15
"""Probability that a 'rich' hold has the fan off."""

METADATA_KEY = b"coolingtower"
SUFFIXES = (".parquet", ".csv")

WEATHER_COLUMNS = ("dry_bulb_c", "dew_point_c", "rel_humidity", "hum_ratio", "pressure_pa", "wet_bulb_c")
COLUMN_UNITS = {
    "time": "naive local standard time, start of the minute",
    "fan1_kw": "kW",
    "fan2_kw": "kW",
    "process_heat_w": "W",
    "dry_bulb_c": "°C",
    "dew_point_c": "°C",
    "rel_humidity": "fraction 0-1",
    "hum_ratio": "kg/kg_da",
    "pressure_pa": "Pa",
    "wet_bulb_c": "°C",
    "basin_temp_c": "°C, noise-free, at the end of the minute",
    "basin_temp_noisy_c": "°C, basin_temp_c + Gaussian noise",
}
COLUMNS = tuple(COLUMN_UNITS)
SEGMENT_COLUMN = "segment"
"""Optional column: the number of the stretch of consecutive minutes a row belongs to (module docstring)."""

ScheduleFn = Callable[[int, np.random.Generator, str | TowerPreset], np.ndarray]


def _check_minutes(n_minutes: int) -> int:
    if isinstance(n_minutes, bool) or not isinstance(n_minutes, numbers.Integral) or n_minutes < 0:
        raise ValueError(f"n_minutes must be a non-negative int, got {n_minutes!r}")
    return int(n_minutes)


def _hold_schedule(n_minutes: int, rng: np.random.Generator, min_hold: int,
                   draw_durations: Callable[[np.random.Generator, int], np.ndarray],
                   draw_levels: Callable[[np.random.Generator, int], np.ndarray]) -> np.ndarray:
    """(n, 2) fan powers: per fan, levels held for drawn durations [min], cut at n minutes."""
    out = np.empty((n_minutes, N_FANS))
    # Child streams (Generator.spawn) make the fans statistically independent of each other.
    streams = rng.spawn(2 * N_FANS)
    for fan in range(N_FANS):
        duration_rng, level_rng = streams[2 * fan], streams[2 * fan + 1]
        # n // min_hold + 1 holds always cover n minutes; drawing durations and levels from
        # separate streams keeps each stream's prefix independent of n.
        durations = draw_durations(duration_rng, n_minutes // min_hold + 1)
        count = int(np.searchsorted(np.cumsum(durations), n_minutes)) + 1
        out[:, fan] = np.repeat(draw_levels(level_rng, count), durations[:count])[:n_minutes]
    return out


def paper_schedule(n_minutes: int, rng: np.random.Generator, preset: str | TowerPreset = "paper") -> np.ndarray:
    """The paper's fan schedule [kW], shape (n_minutes, 2).

    Each fan independently holds a level drawn uniformly from the preset's nonzero
    ``fan_levels_kw`` for a duration uniform in [1440, 5400] whole minutes (1-3.75 days).
    """
    n_minutes = _check_minutes(n_minutes)
    tower = get_preset(preset)
    levels = np.array(sorted({level for level in tower.fan_levels_kw if level > 0}), dtype=np.float64)
    if levels.size == 0:
        raise ValueError(f"preset {tower.name!r} has no nonzero fan_levels_kw: {tower.fan_levels_kw}")
    return _hold_schedule(
        n_minutes, rng, PAPER_HOLD_MIN,
        lambda r, m: r.integers(PAPER_HOLD_MIN, PAPER_HOLD_MAX, size=m, endpoint=True),
        lambda r, m: levels[r.integers(levels.size, size=m)])


def rich_schedule(n_minutes: int, rng: np.random.Generator, preset: str | TowerPreset = "paper") -> np.ndarray:
    """A schedule covering the whole action range [kW], shape (n_minutes, 2).

    Each fan independently holds, for a duration log-uniform in [15, 360] min (rounded to
    whole minutes), 0 kW with probability 0.15, else a power uniform in
    [0, ``fan_power_max_kw``].
    """
    n_minutes = _check_minutes(n_minutes)
    p_max = get_preset(preset).fan_power_max_kw
    log_min, log_max = math.log(RICH_HOLD_MIN), math.log(RICH_HOLD_MAX)

    def durations(r: np.random.Generator, m: int) -> np.ndarray:
        # rint of a value in [15, 360] stays in [15, 360].
        return np.rint(np.exp(r.uniform(log_min, log_max, size=m))).astype(np.int64)

    def levels(r: np.random.Generator, m: int) -> np.ndarray:
        # One (m, 2) draw, row by row, so the off decision and the level of hold i do not
        # depend on how many holds are drawn.
        u = r.random((m, 2))
        return np.where(u[:, 0] < RICH_OFF_PROBABILITY, 0.0, u[:, 1] * p_max)

    return _hold_schedule(n_minutes, rng, RICH_HOLD_MIN, durations, levels)


SCHEDULES: dict[str, ScheduleFn] = {"paper": paper_schedule, "rich": rich_schedule}


def _n_minutes_of(days: float) -> int:
    if isinstance(days, bool) or not isinstance(days, numbers.Real) or not math.isfinite(days) or days <= 0:
        raise ValueError(f"days must be a positive finite number, got {days!r}")
    minutes = float(days) * MINUTES_PER_DAY
    n_minutes = round(minutes)
    if n_minutes < 1 or abs(minutes - n_minutes) > 1e-6:
        raise ValueError(f"days must be a whole number of minutes (days x 1440), got {days!r} "
                         f"= {minutes!r} minutes")
    return n_minutes


def _start_index(start: int | TimeLike, weather: Weather) -> int:
    if isinstance(start, bool):
        raise ValueError(f"start must be a minute index or a time, got {start!r}")
    if isinstance(start, numbers.Integral):
        if not 0 <= start < len(weather):
            raise ValueError(f"start must lie in [0, {len(weather)}) minutes of the weather, got {start!r}")
        return int(start)
    return weather.index_of(start)


def generate_dataset(*, schedule: str = "paper", days: float = 365, seed: int = 0,
                     preset: str | TowerPreset = "paper", weather: Weather | str | os.PathLike[str] | None = None,
                     start: int | TimeLike = 0, noise_std_k: float = 0.05,
                     process_heat_w: float | np.ndarray | None = None,
                     load_profile: str | None = None) -> pd.DataFrame:
    """Simulate one row per minute of fan schedule, weather and basin temperature.

    Args:
        schedule: a name in :data:`SCHEDULES` ("paper" or "rich").
        days: length [days]; fractional days must give whole minutes.
        seed: seeds ``np.random.default_rng``; the schedule and the noise use separate
            child streams, so ``noise_std_k`` never changes the schedule.
        preset: preset name or :class:`TowerPreset`.
        weather: minute weather, or a weather file for :func:`load_weather`; None loads
            the default (Greensboro TMY3).
        start: first minute, a weather index or a time on the weather's grid.
        noise_std_k: standard deviation of the Gaussian noise on T_b [K] (0 = none).
        process_heat_w: Q_p [W]: None for the preset's constant, a scalar, or one value per minute.
        load_profile: instead of ``process_heat_w``, a moving load of :mod:`coolingtower_env.loads`
            (e.g. "chiller") scaled to the preset's Q_p, its noise from a third child stream of ``seed``.

    Returns:
        A DataFrame with the columns of :data:`COLUMN_UNITS` (row convention in the module
        docstring) and ``attrs["metadata"]``: a JSON-serialisable dict describing the run.
    """
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {sorted(SCHEDULES)}, got {schedule!r}")
    n_minutes = _n_minutes_of(days)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if (isinstance(noise_std_k, bool) or not isinstance(noise_std_k, numbers.Real)
            or not math.isfinite(noise_std_k) or noise_std_k < 0):
        raise ValueError(f"noise_std_k must be a finite number >= 0 [K], got {noise_std_k!r}")
    tower = get_preset(preset)
    weather = weather if isinstance(weather, Weather) else load_weather(weather)
    first = _start_index(start, weather)
    # spawn(3) begins with the two children spawn(2) gave: the schedule and the noise stay as they were.
    schedule_rng, noise_rng, load_rng = np.random.default_rng(int(seed)).spawn(3)
    time = weather.time[first] + np.arange(n_minutes).astype("timedelta64[m]")
    if load_profile is not None:
        if process_heat_w is not None:
            raise ValueError("give process_heat_w or load_profile, not both")
        process_heat_w = loads.load_profile(time, load_profile, scale_w=tower.process_heat_w, rng=load_rng)
    heat = np.asarray(tower.process_heat_w if process_heat_w is None else process_heat_w, dtype=np.float64)
    if heat.ndim == 0:
        heat = np.full(n_minutes, float(heat))
    if heat.shape != (n_minutes,):
        raise ValueError(f"process_heat_w must be a scalar or have shape ({n_minutes},) [W], got shape {heat.shape}")
    if not np.all(np.isfinite(heat)):
        bad = int(np.argmin(np.isfinite(heat)))
        raise ValueError(f"process_heat_w must be finite [W], got {heat[bad]!r} at minute {bad}")

    fans = SCHEDULES[schedule](n_minutes, schedule_rng, tower)
    # The steady state of the first minute, as simulate's default; computed here to record it.
    basin_temp0_c = physics.steady_basin_temp_c(fans[0, 0] * 1000.0, fans[0, 1] * 1000.0,
                                                weather.dry_bulb_c[first], weather.hum_ratio[first],
                                                weather.pressure_pa[first], heat[0], tower.as_vector())
    truth = simulate(fans, weather, preset=tower, basin_temp0_c=basin_temp0_c, start=first, dt_s=DT_S,
                     process_heat_w=heat)
    noisy = truth + noise_std_k * noise_rng.standard_normal(n_minutes)

    index = (first + np.arange(n_minutes)) % len(weather)  # the weather year repeats
    columns = {"time": time,
               "fan1_kw": fans[:, 0], "fan2_kw": fans[:, 1], "process_heat_w": heat}
    columns.update({name: getattr(weather, name)[index] for name in WEATHER_COLUMNS})
    columns.update(basin_temp_c=truth, basin_temp_noisy_c=noisy)
    frame = pd.DataFrame(columns)

    import coolingtower_env  # at call time: the package __init__ may import this module

    frame.attrs["metadata"] = {
        "preset": tower.name,
        # Lists, not tuples, so the dict equals its JSON round trip.
        "preset_fields": {key: list(value) if isinstance(value, tuple) else value
                          for key, value in dataclasses.asdict(tower).items()},
        "weather_source": weather.source,
        "schedule": schedule,
        "seed": int(seed),
        "noise_std_k": float(noise_std_k),
        "start": str(np.datetime_as_string(weather.time[first], unit="m")),
        "start_index": first,
        "days": float(days),
        "n_minutes": n_minutes,
        "dt_s": DT_S,
        "basin_temp0_c": float(basin_temp0_c),
        "row_convention": "inputs held during [time, time + 1 min); basin temperatures at time + 1 min",
        "coolingtower_version": coolingtower_env.__version__,
        "units": dict(COLUMN_UNITS),
    }
    if load_profile is not None:
        frame.attrs["metadata"]["load_profile"] = load_profile
    return frame


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"{path}: unsupported dataset file suffix {path.suffix!r}; use one of {list(SUFFIXES)}")
    return suffix


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".meta.json")


def save_dataset(df: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Write a dataset with its ``attrs["metadata"]``: ``.parquet`` or ``.csv`` (+ ``.meta.json``).

    Writes are atomic (temp file + os.replace). Returns the path written.
    """
    atomic_write(dataset_writers(df, path))
    return Path(path)


def dataset_writers(df: pd.DataFrame, path: str | os.PathLike[str]) -> dict[Path, Callable[[Path], None]]:
    """What :func:`save_dataset` writes, as :func:`atomic_write` writers, to go out with other files at once.

    The checks (suffix, JSON-serialisable metadata) run here, before anything is written.
    """
    path = Path(path)
    suffix = _suffix(path)
    metadata = df.attrs.get("metadata")
    if not isinstance(metadata, dict):
        raise ValueError(f"{path}: df.attrs['metadata'] must be a dict (as made by generate_dataset), "
                         f"got {type(metadata).__name__}")
    try:
        text = json.dumps(metadata, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: df.attrs['metadata'] is not JSON-serialisable: {error}") from error
    # Metadata is stored once, in our own key; a frame without attrs keeps pyarrow from
    # copying it into the pandas schema metadata as well.
    frame = df.copy(deep=False)
    frame.attrs = {}
    if suffix == ".parquet":
        table = pa.Table.from_pandas(frame, preserve_index=False)
        table = table.replace_schema_metadata({**table.schema.metadata, METADATA_KEY: text.encode("utf-8")})
        return {path: lambda temp: pq.write_table(table, temp)}
    return {_sidecar(path): lambda temp: temp.write_text(text, encoding="utf-8"),
            path: lambda temp: frame.to_csv(temp, index=False)}


def _parse_metadata(text: bytes | str, where: str) -> dict:
    try:
        metadata = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{where}: corrupt dataset metadata (not JSON: {error})") from error
    if not isinstance(metadata, dict):
        raise ValueError(f"{where}: corrupt dataset metadata (expected a JSON object, got "
                         f"{type(metadata).__name__})")
    return metadata


class _RowLabels:
    """How error messages name a data row: the CSV file line and data row, or the Parquet row (1-based)."""

    def __init__(self, path: Path, csv: bool) -> None:
        self.path, self.csv = path, csv

    def error(self, column: str, index: int, problem: str) -> ValueError:
        where = f"file line {index + 2} (data row {index + 1})" if self.csv else f"row {index + 1}"
        return ValueError(f"{self.path}: column {column!r}, {where}: {problem}")


def _checked_time(values: pd.Series, rows: _RowLabels) -> np.ndarray:
    """The ``time`` column as datetime64[ns] [naive local time]; ValueError at the first unreadable value."""
    if not pd.api.types.is_datetime64_dtype(values):
        try:
            parsed = pd.to_datetime(values, format="ISO8601", errors="coerce")
        except ValueError as error:  # pandas refuses mixed UTC offsets
            raise ValueError(f"{rows.path}: column 'time': {error} (give naive local standard time)") from error
        if parsed.dt.tz is not None:
            raise rows.error("time", 0, f"{values.iloc[0]!r} has a UTC offset; give naive local standard time")
        bad = np.flatnonzero(parsed.isna().to_numpy())
        if bad.size:
            raise rows.error("time", int(bad[0]), f"{values.iloc[bad[0]]!r} is not an ISO 8601 time")
        values = parsed
    time = values.to_numpy().astype("datetime64[ns]")
    bad = np.flatnonzero(np.isnat(time) | (time != time.astype("datetime64[m]")))
    if bad.size:
        raise rows.error("time", int(bad[0]), "missing" if np.isnat(time[bad[0]]) else
                         f"{np.datetime_as_string(time[bad[0]])} is not on a whole minute")
    return time


def _checked_segments(values: pd.Series, rows: _RowLabels) -> np.ndarray:
    """The ``segment`` column as int64: whole numbers >= 0 that never decrease."""
    parsed = pd.to_numeric(values, errors="coerce").to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(parsed) | (parsed < 0) | (parsed != np.round(parsed)))
    if bad.size:
        text = values.iloc[bad[0]]
        shown = repr(text) if isinstance(text, str) else str(text)
        raise rows.error(SEGMENT_COLUMN, int(bad[0]), f"{shown} is not a segment number (an int >= 0)")
    segments = parsed.astype(np.int64)
    bad = np.flatnonzero(np.diff(segments) < 0)
    if bad.size:
        later = int(bad[0]) + 1
        raise rows.error(SEGMENT_COLUMN, later, f"segment {segments[later]} follows segment {segments[later - 1]}; "
                         "segment numbers must not decrease")
    return segments


def _check_minute_steps(time: np.ndarray, segments: np.ndarray | None, rows: _RowLabels) -> None:
    """One row per minute within a segment, time forward across segments; a bad step is blamed on its later row."""
    steps = np.diff(time)
    wrong = steps != np.timedelta64(1, "m")
    if segments is not None:
        new_segment = np.diff(segments) > 0
        wrong = np.where(new_segment, steps <= np.timedelta64(0), wrong)
    bad = np.flatnonzero(wrong)
    if not bad.size:
        return
    later = int(bad[0]) + 1
    step, here, before = steps[bad[0]], *np.datetime_as_string(time[[later, later - 1]], unit="m")
    if step < np.timedelta64(0):
        problem = f"time goes backwards: {here} is before the row before ({before})"
    elif step == np.timedelta64(0):
        problem = f"duplicated minute: {here} is also the time of the row before"
    else:
        problem = (f"gap in time: {here} is {step // np.timedelta64(1, 'm')} min after the row before ({before}), "
                   f"expected 1 (a gap needs a new number in the {SEGMENT_COLUMN!r} column)")
    raise rows.error("time", later, problem + "; rows must be consecutive minutes")


def _check_rows(frame: pd.DataFrame, rows: _RowLabels) -> pd.DataFrame:
    """The frame with ``time`` as datetime64[ns], after the checks of the module docstring."""
    missing = [column for column in COLUMNS if column not in frame.columns]
    if missing:
        header = "the header (file line 1)" if rows.csv else "the file"
        raise ValueError(f"{rows.path}: column(s) {missing} missing from {header}; found {list(frame.columns)}")
    if frame.empty:
        raise ValueError(f"{rows.path}: no data rows")
    time = _checked_time(frame["time"], rows)
    for column in COLUMNS[1:]:
        raw = frame[column]
        numeric = pd.api.types.is_numeric_dtype(raw) and not pd.api.types.is_bool_dtype(raw)
        values = raw.to_numpy(dtype=np.float64) if numeric else pd.to_numeric(raw, errors="coerce").to_numpy(np.float64)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            text = raw.iloc[bad[0]]
            more = f" (and {bad.size - 1} more rows)" if bad.size > 1 else ""
            problem = ("missing or NaN" if pd.isna(text) or text == "" else
                       f"{float(text)} is not finite" if numeric else f"{text!r} is not a number")
            raise rows.error(column, int(bad[0]), f"{problem}, expected a finite number ({COLUMN_UNITS[column]}){more}")
    if SEGMENT_COLUMN in frame.columns:
        segments = _checked_segments(frame[SEGMENT_COLUMN], rows)
        _check_minute_steps(time, segments, rows)
        return frame.assign(time=time, **{SEGMENT_COLUMN: segments})
    _check_minute_steps(time, None, rows)
    return frame.assign(time=time)


def segment_bounds(frame: pd.DataFrame) -> np.ndarray:
    """Row spans [start, stop) of the frame's segments, int64 (n_segments, 2), in row order.

    A frame without a ``segment`` column is one segment spanning every row.
    """
    if SEGMENT_COLUMN not in frame.columns:
        return np.array([[0, len(frame)]], dtype=np.int64)
    segments = frame[SEGMENT_COLUMN].to_numpy()
    starts = np.flatnonzero(np.r_[True, segments[1:] != segments[:-1]]) if len(segments) else np.zeros(0, np.int64)
    return np.stack([starts, np.r_[starts[1:], len(segments)]], axis=-1).astype(np.int64)


def load_dataset(path: str | os.PathLike[str]) -> pd.DataFrame:
    """Read a file written by :func:`save_dataset` (or measured data in its schema), restoring ``attrs["metadata"]``.

    A file without (or with corrupt) metadata is a ValueError naming it; the rows are checked as
    the module docstring says (ValueError naming the column and the first bad row).
    """
    path = Path(path)
    suffix = _suffix(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset file not found: {path}")
    if suffix == ".parquet":
        try:
            table = pq.read_table(path)
        except (pa.ArrowException, OSError) as error:
            raise ValueError(f"{path}: not readable as Parquet: {error}") from error
        stored = (table.schema.metadata or {}).get(METADATA_KEY)
        if stored is None:
            raise ValueError(f"{path}: no coolingtower metadata in the Parquet schema "
                             f"(key {METADATA_KEY!r}); not written by save_dataset")
        metadata = _parse_metadata(stored, str(path))
        frame = table.to_pandas()
    else:
        sidecar = _sidecar(path)
        if not sidecar.is_file():
            raise ValueError(f"{path}: metadata sidecar {sidecar} not found; not written by save_dataset")
        metadata = _parse_metadata(sidecar.read_bytes(), str(sidecar))
        # pyarrow's CSV reader parses floats exactly (pandas' C parser before 3.0 could be
        # off by one ulp), so the round trip is bit-exact; time is read as text and parsed by
        # _check_rows, which can then name an unreadable row (pyarrow's own error names none).
        options = pacsv.ConvertOptions(column_types={"time": pa.string()})
        try:
            frame = pacsv.read_csv(path, convert_options=options).to_pandas()
        except pa.ArrowException as error:
            raise ValueError(f"{path}: not readable as CSV: {error}") from error
    frame = _check_rows(frame, _RowLabels(path, csv=suffix == ".csv"))
    frame.attrs["metadata"] = metadata
    return frame
