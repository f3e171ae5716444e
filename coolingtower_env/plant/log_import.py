"""A plant's log (a BMS export) in, our dataset out: :func:`import_log` and ``coolingtower import-log``.

``import_log(log.csv, map.toml)`` reads a CSV export through a map file (:mod:`coolingtower_env.plant.log_map`:
which column holds each quantity, in which unit) and returns a frame in the dataset schema of
:mod:`coolingtower_env.data.format` with a ``segment`` column; ``save_dataset`` writes it.

Steps, each refusal a ValueError naming the file, the column and the file line (and data row), so
that nothing is written:

1. The columns the map names must be in the header (other columns are ignored); a column without
   a single value is refused. A cell is "missing" when it holds one of the map's ``missing`` texts
   (default :data:`~coolingtower_env.plant.log_map.MISSING_TOKENS`, e.g. empty, ``NaN``, ``---``); any other
   text that is not a number is refused, as is a value outside its possible range (log_map).
2. Times: parsed with the map's format (one that does not parse is refused), read on the log's clock
   and converted to naive local STANDARD time of the site (no daylight saving, as every weather file
   and dataset here): an IANA zone's daylight-saving hour is undone, the hour repeated when it ends
   is told apart by the order of the rows (an order that does not tell, or a clock time that does
   not exist, is refused). Timestamps with a UTC offset of their own are converted by it.
3. Rows refused and counted, not fatal (the first reason counts): a row earlier than a row before
   it ("out of order": the log is not re-sorted, since a clock set back would interleave two runs);
   a row at the same time as the latest row before it ("duplicated timestamp": the first is kept);
   a row with a missing value in a column the import needs ("missing value"; a missing wet bulb
   that is only compared is no reason). A log with more than half its rows out of order is
   refused (it runs backwards: sort it).
4. Humidity: the humidity ratio W at each sample from the map's source (relative humidity, dew
   point, humidity ratio, or the wet bulb when there is nothing else), with the pressure column, a
   constant pressure or the ASHRAE standard atmosphere at the site's elevation; a state whose
   relative humidity would exceed 1.05 is refused, one in (1, 1.05] is taken as saturated. The dew
   point follows from W. Where the log also has a wet bulb, ours (psychrometrics, from W) is
   compared with it: the summary's ``wet_bulb_check`` gives the mean difference, MAE and largest
   difference [K].
5. Segments: a step between consecutive samples longer than ``max_gap_min`` (default 20 min) starts a
   new segment, numbered 0, 1, ... in the ``segment`` column. A segment whose samples span
   t_first..t_last gets the whole minutes m with t_first <= m and m + 1 <= t_last, so every value is
   interpolated between two samples of the segment, none across a gap and none extrapolated.
   Samples between two gaps with no whole minute between them are refused ("isolated sample").
   At least one segment must have :data:`MIN_TRAIN_SEGMENT_MINUTES` minutes (60 min of LSTM history
   + the 60 predicted minutes of a training window), else the log is refused.
6. Resampling onto the minute grid, following the dataset's row convention (inputs held during
   [time, time + 1 min), the basin temperature at time + 1 min):

   - fans: each minute the sample nearest its middle (a hold from the midpoint after the previous sample
     to the midpoint before the next). A variable-speed drive holds its speed until it is told otherwise,
     so a ramp between two samples (linear interpolation) would invent fan powers the drive never ran;
     and in a periodic log (which the linear interpolation and the gap rule assume) a change happened
     at an unknown time since the previous sample, half a step earlier on average: holding each sample
     from its own minute would delay every change by that much. On the synthetic plant's 5-minute log
     that delay made the calibration fit a faster basin (the clean plant's volume 4.5 % low, 11 of its
     standard errors).
   - dry bulb, dew point, pressure, process heat: linear in time, at the minute's start (they move
     continuously; relative humidity is never interpolated, it is not linear in the others; W, RH
     and the wet bulb are then computed per minute as for weather files).
   - basin temperature: linear in time, at the minute's end; it goes into both ``basin_temp_c`` and
     ``basin_temp_noisy_c`` (a log has only the measurement).

The summary (``attrs["metadata"]["import_summary"]``, printed by the CLI, :func:`format_summary`):
rows read, used and refused with their reasons, the segments with their spans, the minutes
interpolated (no sample inside the minute), the median sampling step, the longest step inside a
segment (the longest interpolation) and the longest gap, and the wet-bulb check. The metadata has
``"source": "plant_log"``, ``segments`` (each {"segment", "start", "end", "minutes"}: the first row's
time, the end of the last row's minute, the row count) and no schedule, seed or weather file: the
weather is in the rows.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import math
import numbers
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from coolingtower_env.tower import psychrometrics as psy
from coolingtower_env.data.columns import COLUMN_UNITS, PROCESS_HEAT_COLUMN, SEGMENT_COLUMN
from coolingtower_env.data.format import DT_S
from coolingtower_env.plant.log_map import ColumnSpec, LogMap, read_map
from coolingtower_env.tower.presets import TowerPreset, get_preset
from coolingtower_env.inputs.weather import Weather
from coolingtower_env.version import __version__

DEFAULT_MAX_GAP_MIN = 20.0
MIN_TRAIN_SEGMENT_MINUTES = 120
"""The shortest segment training can use: 60 min of history (the LSTM's K) + a 60-min window [min]."""
MAX_BACKWARDS_FRACTION = 0.5
_MINUTE_NS = 60_000_000_000
_HOUR_NS = 60 * _MINUTE_NS


@dataclasses.dataclass
class _Log:
    """The log's cells as stripped text (the mapped columns only) and how to name a row in a message."""

    path: Path
    log_map: LogMap
    cells: dict[str, pa.ChunkedArray]
    lines: np.ndarray
    """1-based file line of each row."""

    def __len__(self) -> int:
        return self.lines.size

    def error(self, column: str, quantity: str, row: int | None, problem: str) -> ValueError:
        where = "" if row is None else f", file line {self.lines[row]} (data row {row + 1})"
        return ValueError(f"{self.path}: column {column!r} ({quantity}){where}: {problem}")

    def text(self, column: str, row: int) -> str:
        return self.cells[column][row].as_py()


def _read_log(path: Path, log_map: LogMap) -> _Log:
    """The mapped columns as stripped text; refuses a column the map names that the header lacks."""
    if not path.is_file():
        raise FileNotFoundError(f"log file not found: {path}")
    wanted = {log_map.time.column: "time", **{spec.column: spec.quantity for spec in log_map.columns}}
    if log_map.wet_bulb_check is not None:
        wanted.setdefault(log_map.wet_bulb_check.column, log_map.wet_bulb_check.quantity)
    raw = path.read_bytes()
    text_lines = raw.splitlines()
    # pyarrow skips blank lines: the file line of each data row comes from the lines that are not blank.
    filled_lines = np.flatnonzero([bool(line.strip()) for line in text_lines]) + 1
    if not filled_lines.size:
        raise ValueError(f"{path}: empty file, not even a header")
    try:
        header = next(csv.reader([text_lines[filled_lines[0] - 1].decode("utf-8-sig")], delimiter=log_map.delimiter))
    except (UnicodeDecodeError, csv.Error) as error:
        raise ValueError(f"{path}: not readable as CSV: {error}") from error
    names = {name.strip(): name for name in header}
    absent = [column for column in wanted if column not in names]
    if absent:
        raise ValueError(f"{path}: column {absent[0]!r} ({wanted[absent[0]]}) is named in {log_map.path} but is not "
                         f"in the log's header (file line {filled_lines[0]}), which has {list(names)}")
    try:
        table = pacsv.read_csv(pa.py_buffer(raw), parse_options=pacsv.ParseOptions(delimiter=log_map.delimiter),
                               convert_options=pacsv.ConvertOptions(
                                   column_types={names[column]: pa.string() for column in wanted},
                                   include_columns=[names[column] for column in wanted]))
    except pa.ArrowException as error:
        raise ValueError(f"{path}: not readable as CSV: {error}") from error
    data_lines = filled_lines[1:]
    if data_lines.size != table.num_rows:  # a quoted field spans lines: count rows instead
        data_lines = np.arange(table.num_rows) + filled_lines[0] + 1
    cells = {column: pc.utf8_trim_whitespace(table.column(names[column])) for column in wanted}
    filled = np.zeros(table.num_rows, dtype=bool)
    for values in cells.values():
        filled |= pc.not_equal(values, "").to_numpy(zero_copy_only=False)
    rows = pa.array(np.flatnonzero(filled))
    return _Log(path, log_map, {column: values.take(rows) for column, values in cells.items()},
                data_lines[filled])


def _values(log: _Log, spec: ColumnSpec) -> np.ndarray:
    """One column in our unit, NaN where missing; refuses an empty column, text, and impossible values."""
    text = log.cells[spec.column]
    missing = pc.is_in(text, value_set=pa.array(log.log_map.missing, pa.string()))
    if pc.all(missing).as_py():
        raise log.error(spec.column, spec.quantity, None, "the column is empty: not one row has a value")
    try:
        parsed = pc.cast(pc.if_else(missing, pa.scalar(None, pa.string()), text), pa.float64())
    except pa.ArrowInvalid:
        parsed = None
    # a copy either way: NaN goes in where the cell is missing
    parsed = np.array(pd.to_numeric(pd.Series(text.to_numpy(zero_copy_only=False)), errors="coerce")
                      if parsed is None else parsed.to_numpy(zero_copy_only=False), dtype=np.float64)
    missing = missing.to_numpy(zero_copy_only=False)
    parsed[missing] = np.nan
    bad = np.flatnonzero(~np.isfinite(parsed) & ~missing)
    if bad.size:
        raise log.error(spec.column, spec.quantity, int(bad[0]), f"{log.text(spec.column, int(bad[0]))!r} is not a "
                                                                 "finite number")
    ours = spec.scale * parsed + spec.offset
    kind = spec.kind
    bad = np.flatnonzero((ours < kind.low) | (ours > kind.high))
    if bad.size:
        row = int(bad[0])
        raise log.error(spec.column, spec.quantity, row,
                        f"impossible {kind.name} {log.text(spec.column, row)} {spec.unit} (= {ours[row]:g} "
                        f"{kind.our_unit}); possible: [{kind.low:g}, {kind.high:g}] {kind.our_unit}"
                        + (f" (and {bad.size - 1} more rows)" if bad.size > 1 else ""))
    return ours


def _standard_time_ns(log: _Log) -> np.ndarray:
    """Each row's time as int64 ns of naive local standard time of the site."""
    spec = log.log_map.time
    text = pd.Series(log.cells[spec.column].to_numpy(zero_copy_only=False))
    try:
        parsed = pd.to_datetime(text, format=spec.format, errors="coerce")
    except ValueError as error:  # pandas refuses mixed UTC offsets
        raise log.error(spec.column, "time", None, f"{error}") from error
    bad = np.flatnonzero(parsed.isna().to_numpy())
    if bad.size:
        raise log.error(spec.column, "time", int(bad[0]),
                        f"{text.iloc[bad[0]]!r} is not a time in the format {spec.format!r} ([time].format)")
    if parsed.dt.tz is not None:
        utc = parsed.dt.tz_convert("UTC").dt.tz_localize(None)
    elif isinstance(spec.timezone, datetime.timezone):
        utc = parsed - spec.timezone.utcoffset(None)
    else:
        utc = _utc_of_wall_clock(log, pd.DatetimeIndex(parsed))
    utc_ns = pd.Series(utc).to_numpy(dtype="datetime64[ns]").astype(np.int64)
    return utc_ns + _standard_offset_ns(utc_ns, log.log_map.time.site_timezone)


def _utc_of_wall_clock(log: _Log, wall: pd.DatetimeIndex) -> pd.DatetimeIndex:
    """Wall-clock times of an IANA zone to naive UTC; the repeated hour is resolved by the rows' order."""
    spec = log.log_map.time
    try:
        local = wall.tz_localize(spec.timezone, ambiguous="infer", nonexistent="raise")
    except ValueError as error:
        probe = wall.tz_localize(spec.timezone, ambiguous="NaT", nonexistent="NaT")
        bad = np.flatnonzero(probe.isna())
        row = int(bad[0]) if bad.size else None
        raise log.error(spec.column, "time", row, f"not a single time on the clock of {spec.timezone_name!r} "
                                                  f"(a daylight-saving change): {error}") from error
    return local.tz_convert("UTC").tz_localize(None)


def _standard_offset_ns(utc_ns: np.ndarray, zone: datetime.tzinfo) -> np.ndarray:
    """The zone's standard (daylight saving removed) UTC offset at each instant [ns]."""
    if isinstance(zone, datetime.timezone):
        return np.full(utc_ns.shape, int(zone.utcoffset(None) / datetime.timedelta(microseconds=1)) * 1000)
    hours, inverse = np.unique(utc_ns // _HOUR_NS, return_inverse=True)
    offsets = np.empty(hours.size, dtype=np.int64)
    for i, hour in enumerate(hours.tolist()):  # one zone lookup per hour, not per row
        local = datetime.datetime.fromtimestamp(hour * 3600, tz=datetime.timezone.utc).astimezone(zone)
        offsets[i] = int((local.utcoffset() - local.dst()) / datetime.timedelta(microseconds=1)) * 1000
    return offsets[inverse]


def _refusals(log: _Log, time_ns: np.ndarray, values: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, int]]:
    """(rows kept, refused rows per reason); the first reason of a row counts."""
    before = np.maximum.accumulate(np.r_[np.iinfo(np.int64).min, time_ns[:-1]])
    backwards = time_ns < before
    if backwards.mean() > MAX_BACKWARDS_FRACTION:
        column = log.log_map.time.column
        raise log.error(column, "time", None, f"{int(backwards.sum())} of {backwards.size} rows are earlier than a "
                                              "row before them: the log runs backwards (newest first?); sort it by time")
    duplicated = (time_ns == before) & ~backwards
    missing = np.zeros(time_ns.size, dtype=bool)
    for spec in log.log_map.columns:
        missing |= np.isnan(values[spec.quantity])
    missing &= ~backwards & ~duplicated
    reasons = {"out of order": int(backwards.sum()), "duplicated timestamp": int(duplicated.sum()),
               "missing value": int(missing.sum())}
    return ~(backwards | duplicated | missing), reasons


@dataclasses.dataclass
class _Samples:
    """The kept rows: standard time [ns] and every quantity in our units."""

    time_ns: np.ndarray
    dry_bulb_c: np.ndarray
    dew_point_c: np.ndarray
    pressure_pa: np.ndarray
    fan_kw: np.ndarray
    """(n, 2)"""
    process_heat_w: np.ndarray
    basin_temp_c: np.ndarray
    wet_bulb_check: dict | None


def _samples(log: _Log, time_ns: np.ndarray, values: dict[str, np.ndarray], kept: np.ndarray) -> _Samples:
    """The derived quantities at each kept row: humidity, pressure, fan powers, process heat."""
    log_map = log.log_map
    rows = np.flatnonzero(kept)

    def kept_values(spec: ColumnSpec) -> np.ndarray:
        return values[spec.quantity][rows]

    dry_bulb = kept_values(log_map.dry_bulb)
    pressure = (kept_values(log_map.pressure) if log_map.pressure is not None
                else np.full(rows.size, log_map.pressure_pa))
    hum_ratio = _hum_ratio(log, kept_values(log_map.humidity), dry_bulb, pressure, rows)
    fans = np.stack([kept_values(fan.column) / 1000.0 if fan.rated_kw is None
                     else fan.rated_kw * kept_values(fan.column) ** 3 for fan in log_map.fans], axis=-1)
    if log_map.heat_flow is not None:
        flow, back, supply = (kept_values(spec) for spec in log_map.heat_flow)
        heat = flow * (back - supply) * log_map.specific_heat_j_kg_k
        bad = np.flatnonzero(heat < 0)
        if bad.size:
            spec = log_map.heat_flow[1]
            raise log.error(spec.column, spec.quantity, int(rows[bad[0]]),
                            f"return {back[bad[0]]:g} °C below supply {supply[bad[0]]:g} °C at a flow of "
                            f"{flow[bad[0]]:g} kg/s: a negative process heat")
    else:
        heat = np.sum([kept_values(spec) for spec in log_map.heat_sum], axis=0)
    check = None
    if log_map.wet_bulb_check is not None:
        logged = values[log_map.wet_bulb_check.quantity][rows]
        present = np.isfinite(logged)
        ours = psy.wet_bulb_from_hum_ratio(dry_bulb[present], hum_ratio[present], pressure[present])
        difference = logged[present] - ours
        worst = int(np.argmax(np.abs(difference))) if difference.size else None
        check = {"column": log_map.wet_bulb_check.column, "rows": int(present.sum()),
                 "mean_difference_k": float(difference.mean()) if difference.size else None,
                 "mae_k": float(np.abs(difference).mean()) if difference.size else None,
                 "max_abs_difference_k": float(abs(difference[worst])) if difference.size else None,
                 "max_at_file_line": int(log.lines[rows[present][worst]]) if difference.size else None,
                 "sign": "log minus ours"}
    return _Samples(time_ns=time_ns[rows], dry_bulb_c=dry_bulb,
                    dew_point_c=psy.dew_point_from_hum_ratio(dry_bulb, hum_ratio, pressure), pressure_pa=pressure,
                    fan_kw=fans, process_heat_w=heat, basin_temp_c=kept_values(log_map.basin_temp),
                    wet_bulb_check=check)


def _hum_ratio(log: _Log, source: np.ndarray, dry_bulb: np.ndarray, pressure: np.ndarray,
               rows: np.ndarray) -> np.ndarray:
    """W [kg/kg_da] from the humidity source; refuses a state above 1.05 relative humidity, caps at saturation."""
    spec = log.log_map.humidity
    name = spec.quantity
    if name == "rel_humidity":
        hum_ratio = psy.hum_ratio_from_rel_humidity(dry_bulb, np.minimum(source, 1.0), pressure)
    elif name == "dew_point":
        hum_ratio = psy.hum_ratio_from_dew_point(source, pressure)
    elif name == "wet_bulb":
        hum_ratio = psy.hum_ratio_from_wet_bulb(dry_bulb, source, pressure)
    else:
        hum_ratio = source
    rel_humidity = psy.rel_humidity_from_hum_ratio(dry_bulb, hum_ratio, pressure)
    bad = np.flatnonzero(rel_humidity > 1.05)
    if bad.size:
        raise log.error(spec.column, name, int(rows[bad[0]]),
                        f"{source[bad[0]]:g} with a dry bulb of {dry_bulb[bad[0]]:g} °C is a relative humidity of "
                        f"{rel_humidity[bad[0]]:.3f} > 1.05: impossible")
    return np.minimum(hum_ratio, psy.sat_hum_ratio(dry_bulb, pressure))


@dataclasses.dataclass
class _Segments:
    """Row spans of the minute grid: first and last minute (int minutes since the epoch) per segment."""

    first_min: np.ndarray
    last_min: np.ndarray
    isolated_samples: int
    steps_ns: np.ndarray

    @property
    def minutes(self) -> np.ndarray:
        return self.last_min - self.first_min + 1


def _segments(time_ns: np.ndarray, max_gap_ns: int) -> _Segments:
    """Split at steps longer than the gap; each segment's whole minutes between its first and last sample."""
    steps = np.diff(time_ns)
    cuts = np.flatnonzero(steps > max_gap_ns)
    starts, ends = np.r_[0, cuts + 1], np.r_[cuts, time_ns.size - 1]
    first = -(-time_ns[starts] // _MINUTE_NS)  # ceil: the first minute starts at or after the first sample
    last = time_ns[ends] // _MINUTE_NS - 1  # the last minute ends at or before the last sample
    keep = last >= first
    isolated = int(np.sum((ends - starts + 1)[~keep]))
    return _Segments(first[keep], last[keep], isolated, steps)


def _check_max_gap(max_gap_min: float) -> int:
    if (isinstance(max_gap_min, bool) or not isinstance(max_gap_min, numbers.Real) or not math.isfinite(max_gap_min)
            or max_gap_min < 1):
        raise ValueError(f"max_gap_min must be a finite number of minutes >= 1, got {max_gap_min!r}")
    return round(float(max_gap_min) * _MINUTE_NS)


def import_log(log_path: str | os.PathLike[str], map_path: str | os.PathLike[str], *,
               max_gap_min: float = DEFAULT_MAX_GAP_MIN, preset: str | TowerPreset | None = None) -> pd.DataFrame:
    """A plant log as a dataset frame with a ``segment`` column (module docstring), its summary in the metadata.

    Args:
        log_path: the CSV export.
        map_path: its map file (TOML, :mod:`coolingtower_env.plant.log_map`).
        max_gap_min: a step between samples longer than this starts a new segment [min].
        preset: the plant's preset (name or :class:`TowerPreset`), recorded as ``preset_fields`` for the
            physics residual; None records none.
    """
    max_gap_ns = _check_max_gap(max_gap_min)
    tower = None if preset is None else get_preset(preset)
    log_map = read_map(map_path)
    log = _read_log(Path(log_path), log_map)
    if not len(log):
        raise ValueError(f"{log.path}: no data rows")
    specs = (*log_map.columns, *(() if log_map.wet_bulb_check is None else (log_map.wet_bulb_check,)))
    values = {spec.quantity: _values(log, spec) for spec in specs}
    time_ns = _standard_time_ns(log)
    kept, reasons = _refusals(log, time_ns, values)
    samples = _samples(log, time_ns, values, kept)
    segments = _segments(samples.time_ns, max_gap_ns)
    reasons["isolated sample (no whole minute between two gaps)"] = segments.isolated_samples
    _check_long_enough(log, segments, max_gap_min)
    frame = _minute_frame(samples, segments, str(log.path))
    summary = _summary(log, samples, segments, reasons, max_gap_min, frame)
    frame.attrs["metadata"] = _metadata(log, summary, tower, max_gap_min, len(frame))
    return frame


def _check_long_enough(log: _Log, segments: _Segments, max_gap_min: float) -> None:
    minutes = segments.minutes
    if minutes.size and minutes.max() >= MIN_TRAIN_SEGMENT_MINUTES:
        return
    longest = (f"the longest has {int(minutes.max())} min, from "
               f"{_stamp(int(segments.first_min[np.argmax(minutes)]))}" if minutes.size else "there are none")
    raise ValueError(f"{log.path}: no segment long enough to train on: at least {MIN_TRAIN_SEGMENT_MINUTES} min "
                     f"(60 min of history + 60 predicted) without a step longer than max_gap = {max_gap_min:g} min "
                     f"are needed; {longest}")


def _stamp(minute: int) -> str:
    return str(np.datetime64(minute, "m"))


def _minute_frame(samples: _Samples, segments: _Segments, source: str) -> pd.DataFrame:
    """Resample onto each segment's minutes: fans the nearest sample, the rest linear; T_b at the minute's end."""
    minutes = np.concatenate([np.arange(a, b + 1) for a, b in zip(segments.first_min, segments.last_min)])
    bounds = np.r_[0, np.cumsum(segments.minutes)]
    origin = samples.time_ns[0]
    at = (minutes * _MINUTE_NS - origin) / _MINUTE_NS  # float minutes since the first sample
    sample_at = (samples.time_ns - origin) / _MINUTE_NS
    # Within a segment its minutes lie between its first and last sample, so np.interp over all samples
    # only ever uses the two samples of the same segment around each minute.
    # the sample nearest each minute's middle, a later one on a tie; a segment's minutes lie between its own first
    # and last sample, so the nearest sample is always of the same segment
    middle = at + 0.5
    later = np.clip(np.searchsorted(sample_at, middle), 1, sample_at.size - 1)
    held = later - (middle - sample_at[later - 1] < sample_at[later] - middle)
    linear = {name: np.interp(at, sample_at, getattr(samples, name))
              for name in ("dry_bulb_c", "dew_point_c", "pressure_pa", PROCESS_HEAT_COLUMN)}
    basin = np.interp(at + 1.0, sample_at, samples.basin_temp_c)
    time = minutes.astype("datetime64[m]").astype("datetime64[ns]")
    weather = [Weather.from_dew_point(time[rows], linear["dry_bulb_c"][rows], linear["dew_point_c"][rows],
                                      linear["pressure_pa"][rows], source=source)
               for rows in (slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]))]
    columns = {"time": time, "fan1_kw": samples.fan_kw[held, 0], "fan2_kw": samples.fan_kw[held, 1],
               PROCESS_HEAT_COLUMN: linear[PROCESS_HEAT_COLUMN]}
    for name in ("dry_bulb_c", "dew_point_c", "rel_humidity", "hum_ratio", "pressure_pa", "wet_bulb_c"):
        columns[name] = np.concatenate([getattr(part, name) for part in weather])
    columns.update(basin_temp_c=basin, basin_temp_noisy_c=basin.copy(), **{SEGMENT_COLUMN: np.repeat(np.arange(segments.minutes.size), segments.minutes)})
    return pd.DataFrame(columns)


def _summary(log: _Log, samples: _Samples, segments: _Segments, reasons: dict[str, int], max_gap_min: float,
             frame: pd.DataFrame) -> dict:
    sampled = np.isin(frame["time"].to_numpy().astype("datetime64[m]").astype(np.int64),
                      np.unique(samples.time_ns // _MINUTE_NS))
    steps = segments.steps_ns / _MINUTE_NS
    inside = steps[steps <= max_gap_min]
    widest = int(np.argmax(steps)) if steps.size else None
    refused = {reason: count for reason, count in reasons.items() if count}
    return {
        "rows_read": len(log),
        "rows_used": int(samples.time_ns.size - segments.isolated_samples),
        "rows_refused": int(sum(refused.values())),
        "refused_by_reason": refused,
        "max_gap_min": float(max_gap_min),
        "segments": _segment_list(segments),
        "minutes": int(len(frame)),
        "minutes_interpolated": int(np.sum(~sampled)),
        "median_step_min": float(np.median(steps)) if steps.size else None,
        "longest_step_in_segment_min": float(inside.max()) if inside.size else None,
        "longest_gap_min": float(steps[widest]) if widest is not None else None,
        "longest_gap_after": (str(np.datetime64(int(samples.time_ns[widest]), "ns").astype("datetime64[s]"))
                              if widest is not None else None),
        "wet_bulb_check": samples.wet_bulb_check,
        "time": {"log_timezone": log.log_map.time.timezone_name, "site_timezone": log.log_map.time.site_timezone_name,
                 "converted_to": "naive local standard time of the site (no daylight saving)"},
    }


def _segment_list(segments: _Segments) -> list[dict]:
    return [{"segment": number, "start": _stamp(int(first)), "end": _stamp(int(last) + 1), "minutes": int(last - first + 1)}
            for number, (first, last) in enumerate(zip(segments.first_min, segments.last_min))]


def _metadata(log: _Log, summary: dict, tower: TowerPreset | None, max_gap_min: float, n_minutes: int) -> dict:
    metadata = {
        "source": "plant_log",
        "log_file": str(log.path),
        "map_file": str(log.log_map.path),
        "map": log.log_map.raw,
        "max_gap_min": float(max_gap_min),
        "segments": summary["segments"],
        "import_summary": summary,
        "n_minutes": n_minutes,
        "dt_s": DT_S,
        "row_convention": "inputs held during [time, time + 1 min); basin temperatures at time + 1 min",
        "coolingtower_version": __version__,
        "units": {**COLUMN_UNITS, "basin_temp_noisy_c": "°C, the measurement (the same as basin_temp_c)",
                  SEGMENT_COLUMN: "number of the stretch of consecutive minutes"},
    }
    if tower is not None:
        metadata["preset"] = tower.name
        metadata["preset_fields"] = {key: list(value) if isinstance(value, tuple) else value
                                     for key, value in dataclasses.asdict(tower).items()}
    return metadata


def format_summary(summary: dict) -> str:
    """The import summary as the lines the CLI prints."""
    lines = [f"rows read {summary['rows_read']:,}, used {summary['rows_used']:,}, refused {summary['rows_refused']:,}"
             + ("".join(f"; {count:,} {reason}" for reason, count in summary["refused_by_reason"].items()))]
    segments = summary["segments"]
    lines.append(f"{len(segments)} segment(s) (a step longer than {summary['max_gap_min']:g} min starts a new one), "
                 f"{summary['minutes']:,} minutes, {summary['minutes_interpolated']:,} of them interpolated "
                 f"(no sample inside the minute)")
    lines += [f"  segment {s['segment']}: {s['start']} to {s['end']} ({s['minutes']:,} min)" for s in segments]
    lines.append(f"sampling step: median {summary['median_step_min']:.2f} min, longest inside a segment "
                 f"{summary['longest_step_in_segment_min']:.2f} min; longest gap {summary['longest_gap_min']:.1f} min "
                 f"after {summary['longest_gap_after']}")
    check = summary["wet_bulb_check"]
    if check is not None and check["rows"]:
        lines.append(f"wet bulb, log minus ours ({check['column']!r}, {check['rows']:,} rows): mean "
                     f"{check['mean_difference_k']:+.3f} K, MAE {check['mae_k']:.3f} K, largest "
                     f"{check['max_abs_difference_k']:.3f} K (file line {check['max_at_file_line']})")
    return "\n".join(lines)
