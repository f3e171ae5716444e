"""Calibration: the white box of a real tower fitted to its log (``coolingtower calibrate``).

    coolingtower calibrate --data data/plant.parquet --rated-fan-kw 11 --out runs/plant/calibration

Starting point (:func:`nameplate_preset`), from what a plant's owner knows or the log shows:

| field | starting value | why |
|---|---|---|
| fans | two, 0 to the rated power each (``--rated-fan-kw``) | the nameplate |
| air flow model | "design_point": m_a,i = (m_a,des / 2) (P_i / P_rated)^(1/3) (rho / rho_des)^(2/3) | the fan law with the rated point as design |
| design load Q_des | ``--design-load-kw``, else the log's 99th percentile of Q_p | |
| water flow m_w | ``--water-flow-kg-s``, else Q_des / (c_w x 5.6 K) | a 10 °F design range, the CTI rating's |
| design air flow m_a,des | m_w (L/G = 1) | towers are rated at L/G 0.75-1.5 |
| fan 2's air flow over fan 1's | 1 | identical cells |
| free convection floor | 0.1 m_a,des | a few per cent of design flow move with the fans off |
| NTU = c (m_w/m_a)^(1+n) (e-NTU and Merkel) | c = 1.0, n = -0.5 | generic (Braun et al.'s towers: c 1-3, n -0.4 to -0.8) |
| fouling (e-NTU and Merkel) | none | a clean fill |
| range (saturated mode) | 5.6 K | the design range |
| basin and circuit volume | 5 minutes of m_w | a basin holds a few minutes of circulation |

Fitted (:func:`surrogates.greybox.calibration_names`): the design air flow, fan 2's over fan 1's (cells that
cool unequally: the basin then depends on which fan leads), the free-convection floor,
NTU c and n and the fouling (NTU's loss per 30 days; c is then the tower as of the fitted rows' last minute, and so
is the preset) or the range, the volume, with ``fit_load`` a scale and offset of the metered load (the preset's
``load_scale`` and ``load_offset_w``: every physics path applies them to the loads it is given), with
``sensor_lag`` the logged sensor's first-order lag, or its transport delay and lag (of the measurement: reported, not
in the preset; :data:`surrogates.greybox.SENSOR_LAGS`),
within :data:`surrogates.greybox.BOUNDS` around the starting values (a factor 20 either way for the
scales). The fit is :class:`~surrogates.greybox.GreyBox`'s: least squares on the free-run error of
stretches of ``stretch_minutes`` (6 h by default) inside the training segments, each restarted from the
measured T_b. The split into training and held-out rows and the free-run MAE on each (24-h runs every
6 h from 60 measured minutes, and one run per segment) are those of ``train-surrogate``
(:mod:`surrogates.held_out`), so the numbers compare.

Uncertainty (:mod:`surrogates.uncertainty`): standard errors from a PSD covariance (the SVD pseudo-inverse
of JᵀJ with a rank tolerance), inflated for the residuals' AR(1) autocorrelation, so every correlation
lies in [-1, 1]; and checked by a block bootstrap over days (``bootstrap`` resamples, seeded:
:meth:`~surrogates.greybox.GreyBox.bootstrap`). A parameter's ``std_error`` is the larger of the two
(``std_error_covariance``, ``std_error_bootstrap``; ``std_error_from`` says which): the AR(1) inflation assumes residuals
that one stationary process explains, and a fit of a tower that is not the model's leaves errors that change from day
to day, which only the resampling of days sees. On the faulty plant (coverage seeds 1 and 4-6) the bootstrap's was the larger for most fields (up to 5.5x), and the volume, called
identifiable at the covariance's 2.4-2.6 m³, lay 2.1-2.2 of those from its truth (10-11 % high); on the clean plant
the two agree within 0.66-1.76x (BENCHMARKS.md, issue 38's tenth round). The structures' candidates are
judged by the covariance's alone (the bootstrap runs on the chosen fit only).

Identifiability: an unknown at a bound of its range, or *insensitive* (the residuals do not depend on it, alone or
in a combination with others), has no standard error and is not identifiable; of a pair correlated beyond
:data:`FIX_CORRELATION`, the one with the larger relative standard error is not either, and the other is
determined only relative to it once it is held. With ``fix_non_identifiable`` (the default) such an unknown is
held at its nameplate start (the sensor's at no delay or lag, :data:`SENSOR_NAMEPLATE`) and the rest refitted, until
none is left; the report's ``identifiability`` says which
and why. Of unknowns the data fix only in a combination (an exact degeneracy: in the saturated structure the heat
rejected is linear in the air flow, so the load meter's scale and both air flows scale together), only the one
with the largest share in what the data do not fix is held; the others are then determined relative to it, and are
reported as not identifiable for that reason, as is the other one of a correlated pair. Holding a guess does not
make the rest better known: after a hold for a correlation, each unknown's standard error is the larger of the
refit's and the one it had while the held unknown was still free (the refit's alone is conditional on the guess;
on the faulty plant's e-NTU fits, NTU's exponent, correlated +0.90 with the held NTU c, came out 0.035 from the
refit, 29-38 % off its truth). Otherwise a fitted value
is identifiable when its standard error is at most :data:`IDENTIFIABLE_RELATIVE_STD` of it. Pairs correlated
beyond :data:`HIGH_CORRELATION` are named: the data fix their combination rather than each one.

Bad stretches: ``loss`` "soft_l1" or "huber" (scale ``f_scale_k``,
:data:`surrogates.greybox.ROBUST_F_SCALE_K`) weighs large residuals less; ``exclude`` leaves days out
by hand ("FROM..TO") or by the rule of :mod:`surrogates.exclusion` ("auto"), and the report has the
residual per day and per segment with each day's conditions.

Structure: ``heat_rejection="auto"`` fits each of ``structures`` (:data:`AUTO_STRUCTURES` by default, any of
:data:`STRUCTURES`) on the training rows without every
:data:`VALIDATION_EVERY_DAYS`-th training day and keeps the one with the lowest free-run stretch RMSE on
those days (the held-out rows play no part), then fits it on all the training rows. When a rival's
validation RMSE is within :data:`STRUCTURE_TIE` of the chosen one's, the data do not single out the
structure, and a value that hinges on it is the structure's, not the plant's: a field the chosen
structure calls identifiable stays so only if every such rival fits it too, identifiable, within
:data:`STRUCTURE_AGREEMENT` of the chosen structure's value (both on the same rows; a field only one
structure has, the range or NTU c and n, is judged by its own). Such a field stays in the preset (the
chosen structure predicts best with it) and the report says why it is not identifiable.

Load meter: ``fit_load="auto"`` fits the structure with and without the load meter's scale and offset on the same
rows and days and keeps the meter only when it lowers the validation days' RMSE by :data:`LOAD_GAIN`
(the report's ``load_meter`` has both). With ``heat_rejection="auto"`` too, every structure is fitted both ways
and scored with what it keeps, so a structure whose fit needs the meter is not judged without it; all the fits
are scored on the same days (those any of them flags left out).

Band: the fitted preset's band of T_b (``basin_temp_min_c``, ``basin_temp_max_c``: the reward's band and
the SoC's and process energy's reference) is the plant's, not the paper's 9-36 °C: ``band`` if given
(``--band MIN,MAX``), else proposed from the log (:func:`proposed_band`: the range the measured T_b kept on
the fitted rows, its :data:`BAND_PERCENTILES` rounded outward); the report's ``band`` says which.

Files (one atomic write): ``preset.json`` (the fitted :class:`~coolingtower_env.tower.presets.TowerPreset`,
accepted by ``preset=`` of every env, ``simulate`` and the physics residual), ``calibration.json``
(nameplate, fitted values with standard errors and identifiability, correlations, the fit, the MAEs, the
residual tables), ``excluded_days.json`` (the excluded days and spans, :func:`surrogates.exclusion.excluded_days`
reads it; empty lists when none), ``residual_days.csv`` and ``residual_segments.csv``, ``held_out.csv``
(the held-out whole-segment free runs per minute) and ``calibration.png``.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coolingtower_env.data.columns import PROCESS_HEAT_COLUMN
from coolingtower_env.utils.figures import figure_png, pyplot
from coolingtower_env.data.format import load_dataset
from coolingtower_env.utils.checks import check_choice
from coolingtower_env.utils.files import atomic_write
from coolingtower_env.tower.presets import (PRESETS, WATER_DENSITY_KG_M3, WATER_SPECIFIC_HEAT_J_KG_K, TowerPreset,
                                      preset_to_fields)
from surrogates.exclusion import (AUTO_ROUNDS, BIAS_FLOOR_K, EXCLUDED_FILE, MAD_K, MIN_JUDGED_MINUTES,
                                  NEIGHBOUR_SHARE, RMSE_FLOOR_K, STUCK_MIN_MINUTES, STUCK_RUN_FACTOR, STUCK_WHY,
                                  days_of, drop_rows, exclusion_mask, flagged, parse_interval, record, residual_table,
                                  stuck_spans,
                                  segment_table, thresholds)
from surrogates.greybox import (BOOTSTRAP_RESAMPLES, BOUNDS, INITIAL_GUESS, ROBUST_F_SCALE_K, SENSOR_LAGS, GreyBox,
                               calibration_names)
from surrogates.held_out import PROTOCOL, held_out_errors, split_by_time

__all__ = ["AUTO_LOSS", "DESIGN_RANGE_K", "FIX_CORRELATION", "HIGH_CORRELATION", "IDENTIFIABLE_RELATIVE_STD",
           "AUTO_STRUCTURES", "STRETCH_MINUTES", "STRUCTURE_AGREEMENT", "STRUCTURE_TIE", "STRUCTURES",
           "VALIDATION_EVERY_DAYS", "calibrate",
           "calibrate_file", "nameplate_preset"]

DESIGN_RANGE_K = 5.6
"""Water range at design load [K] when no water flow is given (10 °F)."""
HOLD_UP_S = 300.0
"""Starting basin and circuit volume: this many seconds of the circulating water flow [s]."""
DESIGN_LOAD_PERCENTILE = 99.0
IDENTIFIABLE_RELATIVE_STD = 0.05
"""A fitted value is identifiable when its standard error is at most this fraction of it."""
HIGH_CORRELATION = 0.95
"""Pairs of estimates correlated beyond this (in size) are listed in the report."""
FIX_CORRELATION = 0.99
"""Of a pair correlated beyond this, the less determined one is held at its nameplate start."""
AUTO_LOSS = "soft_l1"
"""The loss of the exclusion rule's first fit, before any day is flagged (:data:`surrogates.greybox.ROBUST_F_SCALE_K`)."""
STRUCTURES = ("effectiveness_ntu", "saturated_hot_water", "merkel")
"""The heat-rejection structures a calibration fits (``heat_rejection="auto"`` picks one)."""
AUTO_STRUCTURES = ("effectiveness_ntu", "saturated_hot_water")
"""The candidates of ``heat_rejection="auto"`` by default (``structures`` widens them): Merkel's fit costs ~7x an e-NTU
one (its step is 7.4x dearer), and on the faulty plant of seed 0 it won the validation days (1.06 against 1.55 K)
without predicting the held-out segment better (1.234 against 1.222 K at 24 h; BENCHMARKS.md, issue 38)."""
VALIDATION_EVERY_DAYS = 4
"""``heat_rejection="auto"`` and ``fit_load="auto"`` score their candidates on every this-many-th training day,
fitted without them."""
STRUCTURE_TIE = 1.25
"""A rival structure whose validation RMSE is at most this times the chosen one's is not ruled out by the data."""
STRUCTURE_AGREEMENT = 0.10
"""Structures the data do not separate must agree on a field this closely (relative) for it to be identifiable."""
LOAD_GAIN = 0.10
"""``fit_load="auto"`` fits the load meter when it lowers the validation days' RMSE by at least this share: two
more unknowns always fit a little better, and on a plant whose meter is right they trade off with NTU c and the
volume (the clean plant: validation RMSE unchanged, the air flow and volume 2-4 % off) for nothing."""
STRETCH_MINUTES = 360
"""Length of the free-run stretches the calibration fits [min]."""
FAN_TOLERANCE = 1e-6
BAND_PERCENTILES = (0.5, 99.5)
"""The proposed band of T_b: these percentiles of the measured T_b on the fitted rows (so that rare sensor
spikes do not set it), rounded outward to :data:`BAND_ROUNDING_K`: the range the plant's own control kept."""
BAND_ROUNDING_K = 0.5
"""Relative slack above the rated power before a logged fan power is refused (rounding in the import)."""

# unknown -> (preset field it sets, how: "scale" multiplies the nameplate value, "value" is the field)
_FIELDS = {"airflow_scale": ("design_air_flow_kg_s", "scale"), "fan2_flow_ratio": ("fan2_flow_ratio", "value"),
           "natural_flow_scale": ("natural_air_flow_kg_s", "scale"),
           "ntu_c": ("ntu_c", "value"), "ntu_n": ("ntu_n", "value"), "fouling_per_30d": ("fouling_per_30d", "value"),
           "range_k": ("range_k", "value"),
           "thermal_mass_scale": ("basin_volume_m3", "scale"), "load_scale": ("load_scale", "value"),
           "load_offset_fraction": ("load_offset_w", "scale_by_design_load"),
           "sensor_delay_min": ("sensor_delay_min", "value"), "sensor_lag_min": ("sensor_lag_min", "value")}


def nameplate_preset(rated_fan_kw: float, design_load_w: float, *, water_flow_kg_s: float | None = None,
                     heat_rejection: str = "effectiveness_ntu", name: str = "calibrated") -> TowerPreset:
    """The starting preset of a calibration from nameplate data (the module docstring's table)."""
    for field, value in (("rated_fan_kw", rated_fan_kw), ("design_load_w", design_load_w)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise ValueError(f"{field} must be a positive number, got {value!r}")
    if water_flow_kg_s is None:
        water_flow_kg_s = design_load_w / (WATER_SPECIFIC_HEAT_J_KG_K * DESIGN_RANGE_K)
    elif isinstance(water_flow_kg_s, bool) or not (isinstance(water_flow_kg_s, (int, float)) and water_flow_kg_s > 0):
        raise ValueError(f"water_flow_kg_s must be a positive number, got {water_flow_kg_s!r}")
    if heat_rejection not in STRUCTURES:
        raise ValueError(f"heat_rejection must be one of {list(STRUCTURES)}, got {heat_rejection!r}")
    design_air_kg_s = float(water_flow_kg_s)
    return TowerPreset(
        name=name, basin_volume_m3=water_flow_kg_s * HOLD_UP_S / WATER_DENSITY_KG_M3, process_heat_w=float(design_load_w),
        fan_power_max_kw=float(rated_fan_kw), fan_levels_kw=tuple(f * rated_fan_kw for f in (0.0, 0.4, 0.6, 0.8, 1.0)),
        airflow_model="design_point", natural_air_flow_kg_s=0.1 * design_air_kg_s, heat_rejection=heat_rejection,
        design_air_flow_kg_s=design_air_kg_s, design_fan_power_kw=float(rated_fan_kw),
        # the CTI 95/85/78 °F design point's density, as the "package" preset's
        design_air_density_kg_m3=PRESETS["package"].design_air_density_kg_m3,
        range_k=DESIGN_RANGE_K, water_flow_kg_s=float(water_flow_kg_s), ntu_c=1.0, ntu_n=-0.5)


def check_band(band: Any, field: str = "band") -> tuple[float, float]:
    """``band`` as (T_b,min, T_b,max) [°C]: two finite numbers, min below max; ValueError naming ``field``."""
    values = tuple(band) if isinstance(band, (tuple, list)) else ()
    if len(values) != 2 or not all(isinstance(value, (int, float)) and not isinstance(value, bool)
                                   and math.isfinite(value) for value in values):
        raise ValueError(f"{field} must be two finite temperatures MIN,MAX [°C], got {band!r}")
    if not values[0] < values[1]:
        raise ValueError(f"{field}: MIN ({values[0]:g} °C) must be below MAX ({values[1]:g} °C), got {band!r}")
    return float(values[0]), float(values[1])


def proposed_band(basin_temp_c: np.ndarray) -> tuple[float, float]:
    """The band the log proposes (:data:`BAND_PERCENTILES` of its measured T_b [°C], rounded outward)."""
    low, high = np.percentile(np.asarray(basin_temp_c, dtype=np.float64), BAND_PERCENTILES)
    low, high = (math.floor(low / BAND_ROUNDING_K) * BAND_ROUNDING_K, math.ceil(high / BAND_ROUNDING_K) * BAND_ROUNDING_K)
    return float(low), float(high if high > low else low + BAND_ROUNDING_K)


def _unit_base(name: str, start: TowerPreset) -> float:
    """What an unknown's value multiplies to give its preset field (or load correction)."""
    field, how = _FIELDS[name]
    return {"scale": getattr(start, field, None), "value": 1.0, "scale_by_design_load": start.process_heat_w}[how]


SENSOR_NAMEPLATE = {"sensor_delay_min": 0.0, "sensor_lag_min": BOUNDS["sensor_lag_min"][0]}
"""Where a sensor's unknown the data do not fix is held: no delay and no lag, a sensor's nameplate (its fit starts
at :data:`surrogates.greybox.INITIAL_GUESS`'s few minutes, where the residuals feel it)."""


def _nameplate_initial(start: TowerPreset, names: tuple[str, ...]) -> dict[str, float]:
    """The unknowns at the nameplate preset: scales 1, NTU c and n, the range and the load as the start's."""
    values = {"ntu_c": start.ntu_c, "ntu_n": start.ntu_n, "range_k": start.range_k, "load_offset_fraction": 0.0,
              "fouling_per_30d": 0.0,
              **{name: INITIAL_GUESS[name] for name in ("sensor_delay_min", "sensor_lag_min")}}
    return {name: float(values.get(name, 1.0)) for name in names}


def _physical(model: GreyBox, start: TowerPreset, fixed_why: dict[str, str], given: dict[str, str],
              free_std: dict[str, tuple[float, str]], bootstrap: dict[str, Any] | None) -> dict[str, dict[str, Any]]:
    """Per unknown: the preset field (or load correction) it fixes, with its value, standard errors, status
    ("fitted", "fixed", "at bound", "insensitive") and identifiability (module docstring). An unknown of
    ``given`` is determined only relative to the held one it maps to, so it is not identifiable; one of ``free_std``
    (:func:`_identified_fit`) has at least that standard error, and each has at least its ``bootstrap`` one."""
    report = model.fit_report
    nameplate = _nameplate_initial(start, model.names)
    out = {}
    for name, value in model.parameters.items():
        field, base = _FIELDS[name][0], _unit_base(name, start)
        std, boot = report["std_error"][name], (bootstrap or {}).get("std_error", {}).get(name)
        free, held = free_std.get(name, (None, None))
        widened = std is not None and free is not None and free > std
        covariance = None if std is None else (free if widened else std) * base
        boot = None if boot is None else boot * base
        from_bootstrap = covariance is not None and boot is not None and boot > covariance
        std = boot if from_bootstrap else covariance
        fitted, initial = value * base, nameplate[name] * base
        low, high = (bound * base for bound in BOUNDS[name])
        relative = abs(std / fitted) if std is not None and fitted else None
        if name in fixed_why:
            where = "no delay or lag (a sensor's nameplate)" if name in SENSOR_NAMEPLATE else "its nameplate start"
            status, reasons = "fixed", [f"fixed at {where}: {fixed_why[name]}"]
        elif name in report["at_bound"]:
            status, reasons = "at bound", [f"at a bound of its range [{low:.4g}, {high:.4g}]"]
        elif name in report["insensitive"]:
            status, reasons = "insensitive", ["insensitive: the residuals do not depend on it, alone or with others"]
        else:
            status, reasons = "fitted", []
            if name in given:
                reasons.append(f"the data fix it only together with {_FIELDS[given[name]][0]}, held at its "
                               "nameplate start: its value is relative to that one's")
            if relative is None or not relative <= IDENTIFIABLE_RELATIVE_STD:
                share = "infinite" if relative is None else f"{relative:.1%}"
                source = (" (the bootstrap's)" if from_bootstrap else
                          f" (its fit's with {_FIELDS[held][0]} free)" if widened else "")
                reasons.append(f"standard error {share} of the value{source}, above {IDENTIFIABLE_RELATIVE_STD:.0%}")
        out[field] = {"value": fitted, "std_error": std, "std_error_covariance": covariance, "std_error_bootstrap": boot,
                      "std_error_from": None if std is None else "bootstrap" if from_bootstrap else "covariance",
                      "relative_std_error": relative, "initial": initial, "bounds": [low, high], "status": status,
                      "identifiable": not reasons, "why_not": "; ".join(reasons) or None}
    return out


def _structure_checked(physical: dict[str, dict[str, Any]], structure: dict[str, Any] | None
                       ) -> dict[str, dict[str, Any]]:
    """``physical`` with the identifiable fields that hinge on a structure the data do not single out called
    not identifiable (module docstring: Structure); as is without ``heat_rejection="auto"``."""
    if structure is None:
        return physical
    candidates, chosen = structure["candidates"], structure["chosen"]
    tie_k = STRUCTURE_TIE * candidates[chosen]["validation_rmse_k"]
    rivals = [mode for mode, entry in candidates.items() if mode != chosen and entry["validation_rmse_k"] <= tie_k]
    out = {}
    for field, entry in physical.items():
        mine = candidates[chosen]["fitted"].get(field)
        disagree = []
        for mode in rivals if entry["identifiable"] and mine is not None else ():
            other = candidates[mode]["fitted"].get(field)
            agrees = other is not None and other["identifiable"] and abs(other["value"] / mine["value"] - 1.0) \
                <= STRUCTURE_AGREEMENT
            if other is not None and not agrees:
                disagree.append((mode, other))
        if disagree:
            rival = "; ".join(f"{other['value']:.4g}{'' if other['identifiable'] else ' (not identifiable)'} under "
                              f"{mode} ({candidates[mode]['validation_rmse_k']:.3f} K)" for mode, other in disagree)
            entry = {**entry, "identifiable": False,
                     "why_not": f"depends on a structure the data do not single out (validation RMSEs within "
                                f"{STRUCTURE_TIE - 1:.0%}): {mine['value']:.4g} under {chosen} "
                                f"({candidates[chosen]['validation_rmse_k']:.3f} K) against {rival}"}
        out[field] = entry
    return out


def _correlated_pairs(model: GreyBox, limit: float = HIGH_CORRELATION) -> list[dict[str, Any]]:
    """Pairs of unknowns with a standard error whose correlation exceeds ``limit`` in size, largest first."""
    names = list(model.names)
    correlation = model.fit_report["correlation"]
    pairs = [(a, b, correlation[a][b]) for i, a in enumerate(names) for b in names[i + 1:]
             if correlation[a][b] is not None and abs(correlation[a][b]) > limit]
    return [{"pair": [_FIELDS[a][0], _FIELDS[b][0]], "names": [a, b], "correlation": c}
            for a, b, c in sorted(pairs, key=lambda pair: -abs(pair[2]))]


def _non_identifiable(model: GreyBox) -> tuple[dict[str, str], dict[str, str]]:
    """Unknowns the fit does not determine, with why: at a bound, insensitive, or correlated beyond
    :data:`FIX_CORRELATION` with another (of such a pair, the one with the larger relative standard error; the other
    is then a partner of it).

    Of unknowns the data fix only in a combination (an exact degeneracy, such as the load meter's scale with the
    air flows and the volume when the heat rejected is linear in the air flow), one is enough to hold: the one
    with the largest share in what the data do not fix. Returns the reasons and, for each of its partners,
    the unknown held (module docstring: Identifiability)."""
    report = model.fit_report
    out = {name: "it ran to a bound of its range" for name in report["at_bound"]}
    weight = report["null_space_weight"]
    alone = [name for name in report["insensitive"] if weight[name] is None or weight[name] >= 1.0 - 1e-9]
    out.update({name: "the residuals do not depend on it" for name in alone})
    combined = [name for name in report["insensitive"] if name not in alone]
    given = {}
    if combined:
        held = max(combined, key=lambda name: weight[name])
        partners = [name for name in combined if name != held]
        out[held] = ("the data fix it only in a combination with "
                     f"{', '.join(_FIELDS[name][0] for name in partners) or 'others'} "
                     f"({weight[held]:.0%} of it is not fixed); holding it fixes the rest")
        given = dict.fromkeys(partners, held)
    for pair in _correlated_pairs(model, FIX_CORRELATION):
        a, b = pair["names"]
        if a in out or b in out:
            continue
        worse, other = (a, b) if report["relative_std"][a] >= report["relative_std"][b] else (b, a)
        out[worse] = (f"correlation {pair['correlation']:+.3f} with {_FIELDS[other][0]}, the larger relative "
                      "standard error of the two")
        # the data fix the pair's combination: the other one's value is relative to the held one's start
        given[other] = worse
    return out, given


def _identified_fit(rows: pd.DataFrame, start: TowerPreset, names: tuple[str, ...], *, stretch_minutes: int,
                    loss: str, f_scale_k: float, fix: bool
                    ) -> tuple[GreyBox, dict[str, str], dict[str, str], dict[str, tuple[float, str]]]:
    """Fit ``names`` on ``rows`` from the nameplate; with ``fix``, an unknown the fit does not determine
    (:func:`_non_identifiable`) is held at its nameplate start and the rest refitted (from the nameplate, or from the
    last fit when every unknown newly held stays where that fit left it), until none is left
    (module docstring). Returns the model, the held unknowns' reasons, the unknowns the data fix only given
    a held one (to that one's name), and per unknown the largest standard error it had in a fit with an unknown
    free that was then held for a correlation (fit units, with that unknown's name)."""
    nameplate = _nameplate_initial(start, names)
    initial = nameplate
    # where an unknown is held: the sensor's at no delay or lag, the tower's at its nameplate start
    hold_at = {name: SENSOR_NAMEPLATE.get(name, value) for name, value in nameplate.items()}
    fixed_why: dict[str, str] = {}
    given: dict[str, str] = {}
    free_std: dict[str, tuple[float, str]] = {}
    while True:
        model = GreyBox(start, unknowns=names)
        model.fit(rows, segment_minutes=stretch_minutes, initial=initial, loss=loss, f_scale_k=f_scale_k,
                  fixed={name: hold_at[name] for name in fixed_why} or None)
        new, new_given = _non_identifiable(model) if fix else ({}, {})
        if not new or len(fixed_why) + len(new) >= len(names):
            return (model, fixed_why, {name: held for name, held in given.items() if name not in fixed_why},
                    {name: entry for name, entry in free_std.items() if name not in fixed_why})
        report = model.fit_report
        held = [name for name in new if name not in report["at_bound"] and name not in report["insensitive"]]
        for name, std in report["std_error"].items() if held else ():
            if name not in new and std is not None and std > free_std.get(name, (0.0, ""))[0]:
                free_std[name] = (std, held[0])
        # Holding unknowns where this fit left them (a lag at its floor, the sensor's nameplate) leaves the rest at
        # their optimum: the refit starts there and takes a few evaluations. Any other hold restarts from the
        # nameplate: a warm start from a fit whose held unknown sat elsewhere can end in another optimum (on the
        # faulty plant's seed 0, a free-convection floor of 13 kg/s against the truth's 8, 3 % standard error).
        where = {name: hold_at[name] for name in new}
        in_place = all(abs(model.parameters[name] - value) <= 1e-6 * max(1.0, BOUNDS[name][1] - BOUNDS[name][0])
                       for name, value in where.items())
        initial = ({name: min(max(value, BOUNDS[name][0]), BOUNDS[name][1]) for name, value in
                    {**model.parameters, **where}.items()} if in_place else nameplate)
        fixed_why.update(new)
        given.update(new_given)


def _excluded_rows(frame: pd.DataFrame, intervals: list[dict[str, Any]]) -> np.ndarray:
    return exclusion_mask(frame["time"], [(item["from"], item["to"]) for item in intervals])


def _tables(model: GreyBox, parts: dict[str, pd.DataFrame], stretch_minutes: int) -> pd.DataFrame:
    """The residual table (:func:`surrogates.exclusion.residual_table`) of each part, with a ``part`` column."""
    return pd.concat([residual_table(model, rows, stretch_minutes).assign(part=part)
                      for part, rows in parts.items() if len(rows)], ignore_index=True)


def _piece_intervals(table: pd.DataFrame, why: str) -> list[dict[str, Any]]:
    """[first, last + 1 min) of each piece of ``table``, with its conditions."""
    return [{"from": pd.Timestamp(row.first), "to": pd.Timestamp(row.last) + pd.Timedelta(minutes=1), "why": why,
             "part": row.part, "segment": int(row.segment), "rmse_k": float(row.rmse_k), "bias_k": float(row.bias_k),
             "approach_k": float(row.approach_k), "load_mw": float(row.load_mw), "fan_kw": float(row.fan_kw)}
            for row in table.itertuples()]


def _fit_structure(train: pd.DataFrame, held_out: pd.DataFrame, start: TowerPreset, *, fit_load: bool,
                   sensor_lag: str, stretch_minutes: int, loss: str, f_scale_k: float,
                   by_hand: list[dict[str, Any]], auto: bool, fix: bool) -> dict[str, Any]:
    """The fit of one structure: the rows by hand left out, with ``auto`` the stuck sensor's spans and the
    exclusion rule (:mod:`surrogates.exclusion`), with ``fix`` the non-identifiable unknowns held
    (:func:`_identified_fit`).

    Returns the model, the rows it was fitted on, the reasons of the held unknowns, the residual table
    (``part`` train / held_out, ``excluded`` None / "by hand" / "stuck sensor" / "auto"), the rule's limits
    and rounds, and the excluded intervals."""
    names = calibration_names(start, fit_load, sensor_lag)
    parts = {"train": train, "held_out": held_out}
    # known before any fit: what the hand and the stuck-sensor check leave out
    stuck = [{**span, "part": part} for part, rows in parts.items() for span in stuck_spans(rows)] if auto else []
    known = by_hand + stuck
    manual = {part: _excluded_rows(rows, known) for part, rows in parts.items()}

    def fit(drop: np.ndarray, fit_loss: str) -> tuple[Any, ...]:
        rows = drop_rows(train, drop)
        return (*_identified_fit(rows, start, names, stretch_minutes=stretch_minutes, loss=fit_loss,
                                 f_scale_k=f_scale_k, fix=fix), rows)

    model, fixed_why, given, free_std, rows = fit(manual["train"], AUTO_LOSS if auto else loss)
    flags = np.zeros(0, dtype=bool)
    limits, rounds, converged = None, 0, not auto
    for _ in range(AUTO_ROUNDS if auto else 0):
        # the pieces depend on the rows only, so every round's table has the same pieces in the same order
        table = _tables(model, parts, stretch_minutes)
        if not rounds:
            known_piece = _overlaps(table, known)
        limits = thresholds(table[(table["part"] == "train").to_numpy() & ~known_piece])
        # every piece judged anew by the newest fit: a day that only a fit through a fault missed is cleared
        judged = flagged(table, limits) & ~known_piece
        if rounds and (judged == flags).all():
            converged = True
            break
        flags = judged
        train_flags = flags & (table["part"] == "train").to_numpy()
        dropped = manual["train"] | _excluded_rows(train, _piece_intervals(table[train_flags], "auto"))
        model, fixed_why, given, free_std, rows = fit(dropped, loss)
        rounds += 1
    table = _tables(model, parts, stretch_minutes)
    auto_intervals = _piece_intervals(table[flags], "auto") if flags.size else []
    table["excluded"] = np.where(_overlaps(table, by_hand), "by hand",
                                 np.where(_overlaps(table, stuck), STUCK_WHY, np.where(flags if flags.size else False,
                                                                                        "auto", None)))
    table["flagged"] = table["excluded"].notna()
    return {"model": model, "start": start, "rows": rows, "fixed_why": fixed_why, "given": given,
            "free_std": free_std, "table": table,
            "limits": limits, "rounds": rounds, "converged": converged,
            "intervals": sorted(known + auto_intervals, key=lambda item: item["from"])}


def _overlaps(table: pd.DataFrame, intervals: list[dict[str, Any]]) -> np.ndarray:
    """Per piece of a residual table: does it overlap one of ``intervals``?"""
    first = pd.to_datetime(table["first"]).to_numpy()
    stop = (pd.to_datetime(table["last"]) + pd.Timedelta(minutes=1)).to_numpy()
    out = np.zeros(len(table), dtype=bool)
    for item in intervals:
        out |= (first < item["to"].to_datetime64()) & (stop > item["from"].to_datetime64())
    return out


def _checked_exclude(exclude: Any) -> tuple[list[dict[str, Any]], bool]:
    """(the intervals by hand, whether the auto rule runs) of ``exclude``: None, "auto", "FROM..TO", a
    (from, to) pair, or a sequence of those."""
    if exclude is None:
        return [], False
    items = [exclude] if isinstance(exclude, str) or (isinstance(exclude, tuple) and len(exclude) == 2
                                                     and not isinstance(exclude[0], (str, tuple))) else list(exclude)
    by_hand, auto = [], False
    for item in items:
        if item == "auto":
            auto = True
            continue
        first, last = parse_interval(item) if isinstance(item, str) else (pd.Timestamp(item[0]), pd.Timestamp(item[1]))
        if not first < last:
            raise ValueError(f"exclude {item!r}: FROM must come before TO")
        by_hand.append({"from": first, "to": last, "why": "by hand"})
    return by_hand, auto


def _validation_rmse(table: pd.DataFrame, excluded: np.ndarray) -> dict[str, Any]:
    """RMSE and bias [K] of the held-out part of a residual table, pieces in ``excluded`` left out."""
    rows = table[(table["part"] == "held_out") & ~excluded & (table["residuals"] > 0)]
    count = rows["residuals"].to_numpy()
    return {"validation_rmse_k": float(math.sqrt(np.sum(rows["rmse_k"] ** 2 * count) / count.sum())),
            "validation_bias_k": float(np.sum(rows["bias_k"] * count) / count.sum()),
            "validation_minutes": int(count.sum())}


def _validation_split(train: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, np.ndarray]:
    """(the training rows without every :data:`VALIDATION_EVERY_DAYS`-th day, those days' rows, the days)."""
    day = pd.to_datetime(train["time"]).dt.normalize().to_numpy()
    days = np.unique(day)
    validation_days = days[VALIDATION_EVERY_DAYS - 1::VALIDATION_EVERY_DAYS]
    if not len(validation_days):
        raise ValueError(f"heat_rejection or fit_load 'auto' needs at least {VALIDATION_EVERY_DAYS} training days, "
                         f"got {len(days)}")
    is_validation = np.isin(day, validation_days)
    return drop_rows(train, is_validation), drop_rows(train, ~is_validation), validation_days


def _scored(results: dict[Any, dict[str, Any]]) -> dict[Any, dict[str, Any]]:
    """Each fit's validation RMSE (the days any fit's rule flags or the hand excludes left out), fit RMSE and
    fitted values."""
    excluded = np.logical_or.reduce([result["table"]["flagged"].to_numpy() for result in results.values()])
    return {key: {**_validation_rmse(result["table"], excluded),
                  "fit_rmse_k": result["model"].fit_report["rmse_k"],
                  "fitted": {field: {"value": entry["value"], "identifiable": entry["identifiable"]}
                             for field, entry in _physical(result["model"], result["start"],
                                                           result["fixed_why"], result["given"],
                                                           result["free_std"], None).items()}}
            for key, result in results.items()}


def _days(days: np.ndarray) -> list[str]:
    return [str(np.datetime_as_string(day, unit="D")) for day in days]


def _choose_structure(train: pd.DataFrame, design_load_w: float, options: dict[str, Any], *, rated_fan_kw: float,
                      water_flow_kg_s: float | None, name: str, structures: tuple[str, ...], load_auto: bool
                      ) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``heat_rejection="auto"``: each of ``structures`` fitted on the training rows without every
    :data:`VALIDATION_EVERY_DAYS`-th day, scored on those days (the free-run stretches' RMSE, the days any
    fit's rule flags or the hand excludes left out); the lowest wins. The held-out rows play no part. With
    ``load_auto`` (``fit_load="auto"``) each structure is also fitted with the load meter, which it keeps by
    :func:`_meter_kept`, and is scored with what it keeps: a structure that needs a meter is not judged without one.
    Returns (the structure's record, the chosen structure's load-meter record or None)."""
    fit_rows, validation, validation_days = _validation_split(train)
    variants = ("without", "with") if load_auto else ("without",)
    results = {}
    for mode in structures:
        start = nameplate_preset(rated_fan_kw, design_load_w, water_flow_kg_s=water_flow_kg_s, heat_rejection=mode,
                                 name=name)
        for variant in variants:
            results[mode, variant] = _fit_structure(fit_rows, validation, start,
                                                    **{**options, "fit_load": options["fit_load"] or variant == "with"})
    scored = _scored(results)
    kept = {mode: _meter_kept(scored[mode, "with"], scored[mode, "without"]) if load_auto else "without"
            for mode in structures}
    candidates = {mode: {**scored[mode, kept[mode]], "load_meter": kept[mode]} for mode in structures}
    chosen = min(candidates, key=lambda mode: candidates[mode]["validation_rmse_k"])
    structure = {"chosen": chosen, "candidates": candidates, "validation_days": _days(validation_days),
                 "rule": f"every {VALIDATION_EVERY_DAYS}th training day held aside; the lowest free-run stretch RMSE "
                         "on them wins" + (" (each structure with the load meter when it keeps it)" if load_auto else "")}
    if not load_auto:
        return structure, None
    return structure, _load_record(chosen, {variant: scored[chosen, variant] for variant in variants}, validation_days)


def _meter_kept(with_meter: dict[str, Any], without: dict[str, Any]) -> str:
    """"with" when the load meter lowers the validation RMSE by :data:`LOAD_GAIN` or more, else "without"."""
    return ("with" if with_meter["validation_rmse_k"] <= (1.0 - LOAD_GAIN) * without["validation_rmse_k"]
            else "without")


def _load_record(structure: str, candidates: dict[str, dict[str, Any]], validation_days: np.ndarray) -> dict[str, Any]:
    """The report's ``load_meter``: both scored fits of ``structure`` and the one kept (:func:`_meter_kept`)."""
    return {"chosen": _meter_kept(candidates["with"], candidates["without"]), "structure": structure,
            "candidates": candidates, "validation_days": _days(validation_days),
            "rule": f"every {VALIDATION_EVERY_DAYS}th training day held aside; the load meter fitted when it lowers "
                    f"the free-run stretch RMSE on them by {LOAD_GAIN:.0%} or more"}


def _choose_load(train: pd.DataFrame, start: TowerPreset, options: dict[str, Any]) -> dict[str, Any]:
    """``fit_load="auto"`` on a given structure: ``start``'s fitted with and without the load meter on the training
    rows without every :data:`VALIDATION_EVERY_DAYS`-th day and scored on those days (:func:`_load_record`)."""
    fit_rows, validation, validation_days = _validation_split(train)
    results = {variant: _fit_structure(fit_rows, validation, start, **{**options, "fit_load": variant == "with"})
               for variant in ("without", "with")}
    return _load_record(start.heat_rejection, _scored(results), validation_days)


def calibrate(frame: pd.DataFrame, *, rated_fan_kw: float, design_load_w: float | None = None,
              water_flow_kg_s: float | None = None, heat_rejection: str = "effectiveness_ntu",
              structures: tuple[str, ...] = AUTO_STRUCTURES, fit_load: bool | str = False, sensor_lag: str = "none",
              validate_from: Any = None,
              stretch_minutes: int = STRETCH_MINUTES,
              name: str = "calibrated", loss: str = "linear", f_scale_k: float = ROBUST_F_SCALE_K,
              exclude: Any = None, fix_non_identifiable: bool = True, bootstrap: int = BOOTSTRAP_RESAMPLES,
              bootstrap_refit: bool = False, seed: int = 0,
              band: tuple[float, float] | None = None) -> tuple[GreyBox, dict[str, Any], pd.DataFrame]:
    """Fit a preset to a log (module docstring): (the fitted GreyBox, the report, the held-out runs' table).

    ``frame``: a dataset with segments (an import-log file); its rows before ``validate_from`` (or all but
    the last segments, :func:`surrogates.held_out.split_by_time`) are fitted, the rest held out.
    ``heat_rejection``: a structure of :data:`STRUCTURES` or "auto" (chosen on validation days among
    ``structures``, two or more of :data:`STRUCTURES`; :data:`AUTO_STRUCTURES` by default).
    ``fit_load``: also fit the load meter's scale and offset (the preset's ``load_scale`` and ``load_offset_w``);
    "auto": only when it predicts the validation days :data:`LOAD_GAIN` better (the report's ``load_meter``).
    ``sensor_lag``: "none", or also fit the logged sensor's first-order lag [min] ("lag": ``sensor_lag_min``, a delay
    folded into it) or its transport delay and lag ("delay_lag": ``sensor_delay_min`` too), of
    :data:`surrogates.greybox.SENSOR_LAGS`; reported with the others, not part of the preset.
    ``loss``, ``f_scale_k``: the fit's loss (:data:`surrogates.greybox.LOSSES`) and robust scale [K].
    ``exclude``: None, "auto" (the rule of :mod:`surrogates.exclusion`), "FROM..TO", or a list of those.
    ``fix_non_identifiable``: hold an unknown the data do not determine at its nameplate start.
    ``bootstrap``: resamples of the block bootstrap over days of the standard errors (0: none), ``seed``'s;
    ``bootstrap_refit``: each resample refitted rather than its Gauss-Newton step (:meth:`GreyBox.bootstrap`).
    ``band``: the fitted preset's band (T_b,min, T_b,max) [°C]; None = proposed from the log (:func:`proposed_band`
    of the fitted rows; the report's ``band`` says which).
    """
    fans = frame[["fan1_kw", "fan2_kw"]].to_numpy()
    if isinstance(rated_fan_kw, (int, float)) and not isinstance(rated_fan_kw, bool) and rated_fan_kw > 0:
        over = np.flatnonzero(fans.max(axis=1) > rated_fan_kw * (1.0 + FAN_TOLERANCE))
        if over.size:
            row = int(over[0])
            raise ValueError(f"rated_fan_kw {rated_fan_kw:g} kW is below the logged fan power {fans[row].max():g} kW "
                             f"at {np.datetime_as_string(frame['time'].to_numpy()[row], unit='m')} (row {row + 1}; "
                             f"{over.size} rows above it): give the fans' real rated power")
    if heat_rejection not in (*STRUCTURES, "auto"):
        raise ValueError(f"heat_rejection must be one of {[*STRUCTURES, 'auto']}, got {heat_rejection!r}")
    if not (isinstance(fit_load, (bool, np.bool_)) or fit_load == "auto"):
        raise ValueError(f"fit_load must be True, False or 'auto', got {fit_load!r}")
    check_choice("sensor_lag", sensor_lag, SENSOR_LAGS)
    structures = tuple(structures)
    if len(set(structures)) < 2 or len(set(structures)) != len(structures) or not set(structures) <= set(STRUCTURES):
        raise ValueError(f"structures must be two or more different ones of {list(STRUCTURES)}, got {list(structures)}")
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 0 or bootstrap == 1:
        raise ValueError(f"bootstrap must be 0 (none) or an int >= 2 (resamples), got {bootstrap!r}")
    by_hand, auto = _checked_exclude(exclude)
    if band is not None:
        band = check_band(band)
    if design_load_w is None:
        design_load_w = float(np.percentile(frame[PROCESS_HEAT_COLUMN].to_numpy(), DESIGN_LOAD_PERCENTILE))
    # checks the nameplate before any fit
    nameplate_preset(rated_fan_kw, design_load_w, water_flow_kg_s=water_flow_kg_s, name=name)
    train, held_out = split_by_time(frame, validate_from)
    # the start preset replaces whatever preset the log's metadata names: GreyBox's guard against a mix-up steps aside
    for part in (train, held_out):
        part.attrs["metadata"] = {key: value for key, value in part.attrs.get("metadata", {}).items() if key != "preset"}
    options = {"fit_load": fit_load != "auto" and bool(fit_load), "sensor_lag": sensor_lag, "stretch_minutes": stretch_minutes, "loss": loss,
               "f_scale_k": f_scale_k,
               "by_hand": by_hand, "auto": auto, "fix": fix_non_identifiable}
    began = time.perf_counter()
    structure, load_meter = None, None
    if heat_rejection == "auto":
        structure, load_meter = _choose_structure(train, design_load_w, options, rated_fan_kw=rated_fan_kw,
                                                  water_flow_kg_s=water_flow_kg_s, name=name, structures=structures,
                                                  load_auto=fit_load == "auto")
        heat_rejection = structure["chosen"]
    start = nameplate_preset(rated_fan_kw, design_load_w, water_flow_kg_s=water_flow_kg_s,
                             heat_rejection=heat_rejection, name=name)
    if fit_load == "auto":
        load_meter = load_meter or _choose_load(train, start, options)
        options["fit_load"] = load_meter["chosen"] == "with"
    result = _fit_structure(train, held_out, start, **options)
    model, fit_rows = result["model"], result["rows"]
    fit_seconds = time.perf_counter() - began
    boot = model.bootstrap(fit_rows, n_resamples=bootstrap, seed=seed, refit=bootstrap_refit) if bootstrap else None
    band_from = "given" if band is not None else (
        f"proposed: the {BAND_PERCENTILES[0]:g}-{BAND_PERCENTILES[1]:g} percentiles of the measured T_b on the fitted "
        f"rows, rounded outward to {BAND_ROUNDING_K:g} K")
    band = band if band is not None else proposed_band(fit_rows["basin_temp_c"].to_numpy())
    fitted = model.fitted_preset(name).replace(basin_temp_min_c=band[0], basin_temp_max_c=band[1])
    report_fit = model.fit_report
    train_errors, _ = held_out_errors(model, fit_rows)
    held_errors, table = held_out_errors(model, held_out)
    physical = _structure_checked(_physical(model, start, result["fixed_why"], result["given"], result["free_std"],
                                            boot), structure)
    pieces = result["table"]
    report = {
        "nameplate": {"rated_fan_kw": float(rated_fan_kw), "design_load_w": float(design_load_w),
                      "water_flow_kg_s": float(start.water_flow_kg_s),
                      "water_flow_from": "given" if water_flow_kg_s is not None else
                      f"design load / (c_w x {DESIGN_RANGE_K} K)", "heat_rejection": heat_rejection},
        "structure": structure,
        "load_meter": load_meter,
        "start_preset": preset_to_fields(start),
        "preset": preset_to_fields(fitted),
        "band": {"basin_temp_min_c": band[0], "basin_temp_max_c": band[1], "from": band_from},
        "fitted": physical,
        "identifiability": {
            "identifiable": [field for field, entry in physical.items() if entry["identifiable"]],
            "not_identifiable": {field: entry["why_not"] for field, entry in physical.items()
                                 if not entry["identifiable"]},
            "fixed": {_FIELDS[name][0]: {"value": physical[_FIELDS[name][0]]["value"], "why": why}
                      for name, why in result["fixed_why"].items()},
            "rule": f"fixed at the nameplate start when at a bound, insensitive, or correlated beyond "
                    f"{FIX_CORRELATION} with another (the rest refitted)" if fix_non_identifiable else
                    "reported, not fixed"},
        "correlation": {_FIELDS[a][0]: {_FIELDS[b][0]: value for b, value in row.items()}
                        for a, row in report_fit["correlation"].items()},
        "correlated_pairs": [{"pair": pair["pair"], "correlation": pair["correlation"]}
                             for pair in _correlated_pairs(model)],
        "residual_lag1_autocorrelation": report_fit["residual_lag1_autocorrelation"],
        "std_inflation": report_fit["std_inflation"],
        "bootstrap": None if boot is None else {
            **{key: boot[key] for key in ("n_resamples", "n_days", "seed", "refit")},
            "ratio_to_covariance_std_error": {field: (entry["std_error_bootstrap"] / entry["std_error_covariance"]
                                           if entry["std_error_bootstrap"] is not None and entry["std_error_covariance"]
                                           else None)
                                   for field, entry in physical.items()}},
        "fit": {key: report_fit[key] for key in ("rmse_k", "nfev", "status", "message", "n_residuals", "n_segments",
                                                 "segment_minutes", "data_start", "data_end", "loss", "f_scale_k")}
               | {"seconds": fit_seconds},
        "exclusion": {"rule": None if not auto else {
                          "mad_k": MAD_K, "rmse_floor_k": RMSE_FLOOR_K, "bias_floor_k": BIAS_FLOOR_K,
                          "neighbour_share": NEIGHBOUR_SHARE,
                          "min_judged_minutes": MIN_JUDGED_MINUTES, "stuck_min_minutes": STUCK_MIN_MINUTES,
                          "stuck_run_factor": STUCK_RUN_FACTOR, "limits": result["limits"],
                          "refits": result["rounds"], "converged": result["converged"],
                          "first_fit_loss": AUTO_LOSS},
                      "intervals": [{**item, "from": item["from"].isoformat(), "to": item["to"].isoformat()}
                                    for item in result["intervals"]],
                      "days": [day.isoformat() for day in days_of([(item["from"], item["to"])
                                                                   for item in result["intervals"]])],
                      "excluded_train_minutes": int(len(train) - len(fit_rows))},
        "split": {"validate_from": None if validate_from is None else str(validate_from),
                  "train_minutes": len(train), "held_out_minutes": len(held_out),
                  "held_out_from": str(np.datetime_as_string(held_out["time"].to_numpy()[0], unit="m"))},
        "protocol": PROTOCOL,
        "mae_train": train_errors,
        "mae_held_out": held_errors,
    }
    report["residual_days"] = _records(pieces)
    report["residual_segments"] = _records(segment_table(pieces))
    return model, report, table


def _records(table: pd.DataFrame) -> list[dict[str, Any]]:
    """The rows of ``table`` as JSON-able dicts (NaN as None)."""
    return json.loads(table.to_json(orient="records"))


def _figure_png(table: pd.DataFrame, title: str) -> bytes:
    """PNG of the held-out whole-segment free runs: per segment T_b measured and predicted, and the error
    with its hourly mean (the bias the noise hides)."""
    plt = pyplot()

    segments = table["segment"].unique()
    figure, axes = plt.subplots(2 * len(segments), 1, figsize=(11, 4.2 * len(segments)), squeeze=False,
                                gridspec_kw={"height_ratios": [2, 1] * len(segments)})
    for j, segment in enumerate(segments):
        rows = table[table["segment"] == segment]
        error = rows["basin_temp_predicted_c"] - rows["basin_temp_measured_c"]
        top, bottom = axes[2 * j, 0], axes[2 * j + 1, 0]
        top.plot(rows["time"], rows["basin_temp_measured_c"], lw=0.6, color="0.45", label="measured")
        top.plot(rows["time"], rows["basin_temp_predicted_c"], lw=0.8, color="tab:red", label="calibrated white box")
        top.set_title(f"segment {segment}: free run from its first 60 measured minutes, "
                      f"MAE {np.mean(np.abs(error)):.3f} K", fontsize=9)
        top.set_ylabel("T_b [°C]")
        bottom.plot(rows["time"], error, lw=0.4, color="0.6", label="predicted - measured")
        bottom.plot(rows["time"], error.rolling(60, center=True, min_periods=1).mean(), lw=1.0, color="tab:blue",
                    label="hourly mean")
        bottom.axhline(0.0, color="k", lw=0.5)
        bottom.set_ylabel("error [K]")
        for axis in (top, bottom):
            axis.grid(alpha=0.3)
            axis.legend(loc="upper right", fontsize=7)
    figure.suptitle(title, fontsize=10)
    figure.autofmt_xdate()
    figure.tight_layout()
    return figure_png(figure)


def calibrate_file(data: str | Path, out_dir: str | Path, **kwargs: Any) -> dict[str, Any]:
    """:func:`calibrate` on a dataset file, writing the module docstring's files in one atomic step; returns
    the report. A failure (bad data, a refused argument, a fit that does not run) writes nothing."""
    frame = load_dataset(data)
    _, report, table = calibrate(frame, **kwargs)
    report["data"] = str(data)
    out = Path(out_dir)
    exclusion = report["exclusion"]
    excluded = {**record([{**item, "from": pd.Timestamp(item["from"]), "to": pd.Timestamp(item["to"])}
                          for item in exclusion["intervals"]], exclusion["rule"]), "data": str(data)}
    files = {"preset.json": json.dumps(report["preset"], indent=2, allow_nan=False) + "\n",
             "calibration.json": json.dumps(report, indent=2, default=str) + "\n",
             EXCLUDED_FILE: json.dumps(excluded, indent=2, allow_nan=False) + "\n",
             "residual_days.csv": pd.DataFrame(report["residual_days"]).to_csv(index=False),
             "residual_segments.csv": pd.DataFrame(report["residual_segments"]).to_csv(index=False)}
    png = _figure_png(table, f"{Path(data).name}: held-out segments, calibrated white box")
    atomic_write({**{out / name: lambda temp, text=text: temp.write_text(text, encoding="utf-8")
                     for name, text in files.items()},
                  out / "held_out.csv": lambda temp: table.to_csv(temp, index=False),
                  out / "calibration.png": lambda temp: temp.write_bytes(png)})
    return report
