"""Days a calibration leaves out, and the file that tells later steps which (``coolingtower calibrate
--exclude``).

Residual table (:func:`residual_table`): the log cut into *pieces*, the minutes of one calendar day
inside one segment, each simulated by the white box in free-run stretches restarted from the measured
T_b at the piece's start (so a piece's residual does not depend on its neighbours). Per piece: the
minutes, RMSE and bias (simulated - measured) of the stretches [K], and the day's conditions: the
mean approach T_b - T_wb [K] (measured basin), load [MW] and total fan power [kW].
:func:`segment_table` sums it per segment.

The rule (``--exclude auto``, :func:`thresholds` and :func:`flagged`): a piece of at least
:data:`MIN_JUDGED_MINUTES` is flagged when its RMSE or its |bias| exceeds median + :data:`MAD_K` x 1.4826 MAD of
the training pieces' values (a robust 5-sigma: the median and MAD ignore the bad days themselves), and at least
the floors :data:`RMSE_FLOOR_K` and :data:`BIAS_FLOOR_K` (a fit near the sensor noise would otherwise flag
ordinary days). A fault lasts days, and its weaker days lie beside its strong ones: a piece next to a flagged one
(the same or the next calendar day), with a bias of the same sign, is flagged beyond :data:`NEIGHBOUR_SHARE` of
the limits, and so on outward (hysteresis, as an edge detector's). :func:`surrogates.calibration.calibrate` fits
robustly first (soft_l1), flags, refits without the flagged days, and judges every piece anew with that fit (its
own limits), until the flags are the ones the fit left out (converged) or after :data:`AUTO_ROUNDS` refits. A day
flagged only by a fit pulled through a fault is cleared again: on the faulty plant of seed 0 (docs/real_plant), the
first fit flagged three ordinary held-out days that the fit without the fault's days misses by 0.25-0.39 K.
A segment is flagged when every judged piece of it is. Held-out pieces are judged with the training pieces'
thresholds and listed too (never fitted on).

Stuck sensors (also ``--exclude auto``, :func:`stuck_spans`, before any fit and whatever the model): a run
of at least :data:`STUCK_MIN_MINUTES` minutes in one segment over which the logged T_b does not change at all
(consecutive values within :data:`FLAT_TOLERANCE_K`), and at least :data:`STUCK_RUN_FACTOR` times the log's
typical flat run (the median over the minutes of the length of the run each minute is in: about a minute in a
log with sensor noise, hours in a coarse or change-of-value log, which is then judged against its own). A
sensor's noise never holds a value that long; a frozen reading does. The span itself is left out (why
"stuck sensor") and the pieces it touches are listed as excluded; a model 1 K off everywhere hides a stuck
day from the residual rule, never from this one.

By hand (``--exclude FROM..TO``, :func:`parse_interval`): the minutes from FROM up to TO; a TO given as a
date means the end of that day, so ``2017-06-03..2017-06-05`` is three whole days.

The file (:data:`EXCLUDED_FILE`, next to ``preset.json``): ``{"version": 1, "days": [...], "intervals":
[{"from", "to", "why"}], "rule": {...}}``, ``days`` every calendar day an interval touches, ``intervals``
the exact spans [from, to). Later steps read it with :func:`excluded_days` or :func:`excluded_intervals`
and drop the rows with :func:`exclusion_mask` and :func:`drop_rows` (which cuts segments at the holes).

Downstream, one rule (:func:`preset_exclusions`): a calibration's ``preset.json`` carries its exclusions.
Wherever that preset FILE is given with a log (``train-surrogate --data LOG --preset DIR/preset.json``,
``study --data LOG --preset ...``), the spans of the ``excluded_days.json`` beside it are dropped from the
log before anything trains or is scored on it: no training window, no held-out run and no study fold
touches them. A preset name, or a preset file without the exclusion file beside it, drops nothing. The
plant envs take the spans explicitly (``gym.make("CoolingTowerLoad-v0", plant_log=..., plant_exclude=
excluded_intervals(DIR))``): no episode starts on a day that overlaps one.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coolingtower_env.data.columns import PROCESS_HEAT_COLUMN, SEGMENT_COLUMN
from surrogates.held_out import with_segments

__all__ = ["AUTO_ROUNDS", "BIAS_FLOOR_K", "EXCLUDED_FILE", "FLAT_TOLERANCE_K", "MAD_K", "MIN_JUDGED_MINUTES",
           "NEIGHBOUR_SHARE",
           "RMSE_FLOOR_K", "STUCK_MIN_MINUTES", "STUCK_RUN_FACTOR", "STUCK_WHY", "drop_excluded", "drop_rows",
           "excluded_days", "excluded_intervals", "exclusion_mask", "flagged", "parse_interval", "preset_exclusions",
           "residual_table", "segment_table", "stuck_spans", "thresholds"]

EXCLUDED_FILE = "excluded_days.json"
FILE_VERSION = 1
MAD_K = 5.0
"""Robust sigmas (1.4826 MAD) above the training pieces' median at which a piece is flagged."""
RMSE_FLOOR_K = 0.5
"""A piece whose stretch RMSE is at most this is never flagged for it [K]."""
BIAS_FLOOR_K = 0.4
"""A piece whose |bias| is at most this is never flagged for it [K]."""
MIN_JUDGED_MINUTES = 120
"""Shorter pieces (a segment's ragged end) are listed but not judged: too few minutes for a verdict."""
AUTO_ROUNDS = 4
"""Refits of the auto rule after the robust fit, at most (module docstring)."""
NEIGHBOUR_SHARE = 0.75
"""A piece next to a flagged one, its bias of the same sign, is flagged beyond this share of the limits: a fault lasts
days, and its weaker days lie beside its strong ones (chosen on the faulty plant's seeds 0-6: the offset's five days;
0.5 flagged clean days there, 1.0 missed the offset's weaker days)."""
_MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution x this = its standard deviation
STUCK_MIN_MINUTES = 120
"""A flat run of the logged T_b shorter than this is never called stuck [min]."""
STUCK_RUN_FACTOR = 10.0
"""A stuck run lasts at least this many times the log's typical flat run (module docstring)."""
FLAT_TOLERANCE_K = 1e-9
"""Consecutive logged T_b values this close are the same reading [K] (an imported log interpolates between equal
samples exactly)."""
STUCK_WHY = "stuck sensor"
"""The ``why`` of a span :func:`stuck_spans` finds."""


def parse_interval(text: str) -> tuple[pd.Timestamp, pd.Timestamp]:
    """"FROM..TO" (dates or naive datetimes) as [from, to); a TO that is a date means the end of that day."""
    if not isinstance(text, str) or text.count("..") != 1:
        raise ValueError(f"exclude must be 'auto' or FROM..TO (dates or datetimes), got {text!r}")
    parts = [part.strip() for part in text.split("..")]
    try:
        first, last = (pd.Timestamp(dt.datetime.fromisoformat(part)) for part in parts)
    except ValueError as error:
        raise ValueError(f"exclude {text!r}: FROM and TO must be ISO dates or datetimes ({error})") from None
    if first.tzinfo is not None or last.tzinfo is not None:
        raise ValueError(f"exclude {text!r}: FROM and TO must be naive local dates or datetimes")
    if _is_date(parts[1]):
        last = last + pd.Timedelta(days=1)
    if not first < last:
        raise ValueError(f"exclude {text!r}: FROM must come before TO")
    return first, last


def _is_date(text: str) -> bool:
    try:
        dt.date.fromisoformat(text)
    except ValueError:
        return False
    return True


def exclusion_mask(times: Any, intervals: Iterable[tuple[Any, Any]]) -> np.ndarray:
    """True for each time (datetime64-like) inside one of the [from, to) ``intervals``."""
    times = pd.to_datetime(np.asarray(times)).to_numpy()
    mask = np.zeros(times.shape, dtype=bool)
    for first, last in intervals:
        mask |= (times >= pd.Timestamp(first).to_datetime64()) & (times < pd.Timestamp(last).to_datetime64())
    return mask


def drop_rows(frame: pd.DataFrame, drop: np.ndarray) -> pd.DataFrame:
    """``frame`` without the rows where ``drop`` is True, its segments numbered anew so that each run of
    kept rows of one segment is a segment of its own (no minute step crosses a hole); metadata kept."""
    frame = with_segments(frame)
    drop = np.asarray(drop, dtype=bool)
    if drop.shape != (len(frame),):
        raise ValueError(f"drop must have one entry per row ({len(frame)}), got shape {drop.shape}")
    keep = np.flatnonzero(~drop)
    segment = frame[SEGMENT_COLUMN].to_numpy()[keep]
    breaks = np.r_[False, (np.diff(keep) != 1) | (segment[1:] != segment[:-1])] if keep.size else np.zeros(0, bool)
    out = frame.iloc[keep].reset_index(drop=True).assign(**{SEGMENT_COLUMN: np.cumsum(breaks).astype(np.int64)})
    out.attrs["metadata"] = frame.attrs.get("metadata", {})
    return out


def _pieces(frame: pd.DataFrame) -> np.ndarray:
    """Piece number of each row: a new piece at each segment change and each midnight."""
    day = pd.to_datetime(frame["time"]).dt.normalize().to_numpy()
    segment = with_segments(frame)[SEGMENT_COLUMN].to_numpy()
    return np.cumsum(np.r_[False, (day[1:] != day[:-1]) | (segment[1:] != segment[:-1])]).astype(np.int64)


def stuck_spans(frame: pd.DataFrame, column: str = "basin_temp_noisy_c") -> list[dict[str, Any]]:
    """The spans [from, to) of ``frame`` where the logged ``column`` is stuck (module docstring), each
    ``{"from", "to", "why": STUCK_WHY, "segment", "minutes", "value_c"}``, in time order."""
    if not len(frame):
        return []
    reading = frame[column].to_numpy(dtype=np.float64)
    segment = with_segments(frame)[SEGMENT_COLUMN].to_numpy()
    # a new run wherever the reading moves or a segment starts: no run crosses a gap of the log
    starts = np.flatnonzero(np.r_[True, (np.abs(np.diff(reading)) > FLAT_TOLERANCE_K) | (segment[1:] != segment[:-1])])
    lengths = np.diff(np.r_[starts, reading.size])
    typical = float(np.median(np.repeat(lengths, lengths)))
    limit = max(STUCK_MIN_MINUTES, STUCK_RUN_FACTOR * typical)
    times = pd.to_datetime(frame["time"]).to_numpy()
    return [{"from": pd.Timestamp(times[start]), "to": pd.Timestamp(times[start + length - 1]) + pd.Timedelta(minutes=1),
             "why": STUCK_WHY, "segment": int(segment[start]), "minutes": int(length),
             "value_c": float(reading[start])}
            for start, length in zip(starts, lengths) if length >= limit]


def residual_table(model: Any, frame: pd.DataFrame, stretch_minutes: int) -> pd.DataFrame:
    """One row per piece of ``frame`` (module docstring) under the fitted GreyBox ``model``: day, segment,
    first and last minute, minutes, residuals, rmse_k, bias_k, approach_k, load_mw, fan_kw."""
    piece = _pieces(frame)
    cut = frame.assign(**{SEGMENT_COLUMN: piece})
    cut.attrs["metadata"] = frame.attrs.get("metadata", {})
    rows, residual = model.stretch_residuals(cut, segment_minutes=stretch_minutes)
    n_pieces = int(piece[-1]) + 1
    count = np.bincount(piece[rows], minlength=n_pieces)
    with np.errstate(invalid="ignore", divide="ignore"):
        rmse = np.sqrt(np.bincount(piece[rows], residual**2, n_pieces) / count)
        bias = np.bincount(piece[rows], residual, n_pieces) / count
    wet_bulb = frame["wet_bulb_c"].to_numpy() if "wet_bulb_c" in frame.columns else np.full(len(frame), np.nan)
    conditions = pd.DataFrame({
        "piece": piece, "time": pd.to_datetime(frame["time"]), "segment": with_segments(frame)[SEGMENT_COLUMN],
        "approach_k": frame["basin_temp_noisy_c"].to_numpy() - wet_bulb,
        "load_mw": frame[PROCESS_HEAT_COLUMN].to_numpy() / 1e6,
        "fan_kw": frame["fan1_kw"].to_numpy() + frame["fan2_kw"].to_numpy()}).groupby("piece")
    table = pd.DataFrame({
        "day": conditions["time"].first().dt.strftime("%Y-%m-%d"),
        "segment": conditions["segment"].first(),
        "first": conditions["time"].first().dt.strftime("%Y-%m-%dT%H:%M"),
        "last": conditions["time"].last().dt.strftime("%Y-%m-%dT%H:%M"),
        "minutes": conditions.size(), "residuals": count, "rmse_k": rmse, "bias_k": bias,
        "approach_k": conditions["approach_k"].mean(), "load_mw": conditions["load_mw"].mean(),
        "fan_kw": conditions["fan_kw"].mean()})
    return table.reset_index(drop=True)


def thresholds(table: pd.DataFrame) -> dict[str, float]:
    """The rule's limits [K] from the judged pieces of ``table`` (the training pieces): ``rmse_k`` and
    ``abs_bias_k``, each max(median + MAD_K x 1.4826 MAD, floor)."""
    judged = table[table["minutes"] >= MIN_JUDGED_MINUTES]
    if judged.empty:
        raise ValueError(f"no piece of at least {MIN_JUDGED_MINUTES} minutes to set the exclusion rule's limits on")
    out = {}
    for key, values, floor in (("rmse_k", judged["rmse_k"], RMSE_FLOOR_K),
                               ("abs_bias_k", judged["bias_k"].abs(), BIAS_FLOOR_K)):
        median = float(values.median())
        mad = float((values - median).abs().median())
        out[key] = max(median + MAD_K * _MAD_TO_SIGMA * mad, floor)
    return out


def flagged(table: pd.DataFrame, limits: dict[str, float]) -> np.ndarray:
    """Per piece of ``table``: judged and beyond one of ``limits`` (:func:`thresholds`), or judged, beyond
    :data:`NEIGHBOUR_SHARE` of one of them, and next to a flagged piece with a bias of the same sign; a neighbour is
    the piece before or after in time within the same ``part`` (when the table has one), on the same or the next
    calendar day. The growth repeats until no piece is added."""
    judged = table["minutes"].to_numpy() >= MIN_JUDGED_MINUTES
    rmse, bias = table["rmse_k"].to_numpy(), table["bias_k"].to_numpy()

    def beyond(share: float) -> np.ndarray:
        return judged & ((rmse > share * limits["rmse_k"]) | (np.abs(bias) > share * limits["abs_bias_k"]))

    out = beyond(1.0)
    near = beyond(NEIGHBOUR_SHARE)
    part = table["part"].to_numpy() if "part" in table.columns else np.zeros(len(table))
    order = np.lexsort((table["first"].to_numpy(), part))
    day = pd.to_datetime(table["day"]).to_numpy()[order]
    before, after = order[:-1], order[1:]
    pairs = (part[before] == part[after]) & (day[1:] - day[:-1] <= np.timedelta64(1, "D")) \
        & (bias[before] * bias[after] > 0)
    before, after = before[pairs], after[pairs]
    while True:
        grown = out.copy()
        grown[after] |= out[before] & near[after]
        grown[before] |= out[after] & near[before]
        if (grown == out).all():
            return out
        out = grown


def segment_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per segment of a :func:`residual_table` (with a boolean ``flagged`` column): minutes, rmse_k, bias_k,
    the conditions (minute-weighted), pieces, flagged pieces and whether every judged piece is flagged."""
    rows = []
    for segment, part in table.groupby("segment", sort=False):
        count = part["residuals"].to_numpy()
        minutes = part["minutes"].to_numpy()
        total = max(int(count.sum()), 1)
        judged = part["minutes"] >= MIN_JUDGED_MINUTES
        rows.append({
            "part": part["part"].iloc[0] if "part" in part else None, "segment": segment,
            "first": part["first"].iloc[0], "last": part["last"].iloc[-1], "minutes": int(minutes.sum()),
            "rmse_k": math.sqrt(float(np.nansum(part["rmse_k"].to_numpy() ** 2 * count)) / total),
            "bias_k": float(np.nansum(part["bias_k"].to_numpy() * count)) / total,
            **{key: float(np.average(part[key], weights=minutes)) for key in ("approach_k", "load_mw", "fan_kw")},
            "pieces": len(part), "flagged_pieces": int(part["flagged"].sum()),
            "flagged": bool(judged.any() and part.loc[judged, "flagged"].all())})
    return pd.DataFrame(rows)


def days_of(intervals: Sequence[tuple[pd.Timestamp, pd.Timestamp]]) -> list[dt.date]:
    """Every calendar day an interval [from, to) touches, sorted, without repeats."""
    days = set()
    for first, last in intervals:
        end = (pd.Timestamp(last) - pd.Timedelta(microseconds=1)).normalize()
        days.update(day.date() for day in pd.date_range(pd.Timestamp(first).normalize(), end, freq="D"))
    return sorted(days)


def _file(path: str | os.PathLike[str]) -> Path:
    """The exclusion file of a calibration directory, its preset.json or the file itself."""
    path = Path(path)
    if path.is_dir():
        return path / EXCLUDED_FILE
    return path if path.name == EXCLUDED_FILE else path.with_name(EXCLUDED_FILE)


def _read(path: str | os.PathLike[str]) -> dict[str, Any]:
    file = _file(path)
    try:
        record = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{file}: no such file (coolingtower calibrate writes it next to preset.json)") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"{file}: not JSON ({error})") from None
    if not isinstance(record, dict) or record.get("version") != FILE_VERSION:
        raise ValueError(f"{file}: 'version' must be {FILE_VERSION}, got "
                         f"{record.get('version') if isinstance(record, dict) else record!r}")
    return record


def excluded_days(path: str | os.PathLike[str]) -> list[dt.date]:
    """The calendar days a calibration excluded (``path``: its directory, its preset.json or the file)."""
    file = _file(path)
    try:
        return [dt.date.fromisoformat(day) for day in _read(path)["days"]]
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{file}: 'days' must be a list of ISO dates ({error})") from None


def excluded_intervals(path: str | os.PathLike[str]) -> list[tuple[pd.Timestamp, pd.Timestamp]]:
    """The exact spans [from, to) a calibration excluded (``path`` as :func:`excluded_days`'s), for
    :func:`exclusion_mask`."""
    file = _file(path)
    try:
        return [(pd.Timestamp(item["from"]), pd.Timestamp(item["to"])) for item in _read(path)["intervals"]]
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{file}: 'intervals' must be a list of {{'from', 'to'}} times ({error})") from None


def record(intervals: Sequence[dict[str, Any]], rule: dict[str, Any] | None) -> dict[str, Any]:
    """The file's content: ``intervals`` ({"from", "to" (pandas Timestamps), "why", ...}), their days, the
    rule's settings (None when no rule ran)."""
    spans = [(item["from"], item["to"]) for item in intervals]
    return {"version": FILE_VERSION, "days": [day.isoformat() for day in days_of(spans)],
            "intervals": [{**item, "from": item["from"].isoformat(), "to": item["to"].isoformat()}
                          for item in intervals],
            "rule": rule}


def _beside(preset: Any) -> Path | None:
    """The :data:`EXCLUDED_FILE` beside ``preset`` when it is a preset file (a str ending in ``.json`` or a PathLike)
    and that file exists, else None (module docstring: the rule)."""
    if not (isinstance(preset, os.PathLike) or (isinstance(preset, str) and preset.endswith(".json"))):
        return None
    file = Path(preset).with_name(EXCLUDED_FILE)
    return file if file.is_file() else None


def preset_exclusions(preset: Any) -> list[tuple[pd.Timestamp, pd.Timestamp]]:
    """The spans [from, to) a calibration excluded, when ``preset`` is a preset file with :data:`EXCLUDED_FILE`
    beside it; [] for anything else (a preset name, None)."""
    file = _beside(preset)
    return [] if file is None else excluded_intervals(file)


def preset_excluded_days(preset: Any) -> tuple[str, ...]:
    """The days (ISO dates) a calibration excluded, by the rule of :func:`preset_exclusions`; () for anything else."""
    file = _beside(preset)
    return () if file is None else tuple(day.isoformat() for day in excluded_days(file))


def plant_exclude(preset: Any) -> list[list[str]]:
    """:func:`preset_exclusions` as the plant envs' ``plant_exclude`` takes them: [from, to] ISO strings (JSON data,
    so that a benchmark's config and a run's files can store them)."""
    return [[first.isoformat(), last.isoformat()] for first, last in preset_exclusions(preset)]


def drop_excluded(frame: pd.DataFrame, intervals: Sequence[tuple[Any, Any]]) -> tuple[pd.DataFrame, int]:
    """(``frame`` without its rows inside ``intervals``, segments cut at the holes (:func:`drop_rows`), the number
    of rows dropped); ``frame`` itself when no row is inside one."""
    drop = exclusion_mask(frame["time"], intervals)
    return (drop_rows(frame, drop), int(drop.sum())) if drop.any() else (frame, 0)
