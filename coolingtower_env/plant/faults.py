"""Faults of real plants for the synthetic plant (issue 38): a truth outside the calibration's families.

``parse_faults(spec)`` reads a fault spec: ``"none"`` (no fault: today's clean plant), ``"default"``
(every fault below at its default size), or a comma list of names, each optionally ``name=size``
(``"cells,bypass=16,offset=1.5"``; an item ``default`` stands for every fault, later items set sizes:
``"default,offset=2"``). An unknown name, a repeated name or a size outside its range is a ValueError
naming it. Each fault is seeded (its own child stream of the plant's seed, so one fault's draws do not
depend on which others are on) and labelled minute by minute in the truth (a column ``fault_<name>``):

- ``cells`` (size r = c2/c1, default 0.6; column ``fault_cells``, True): the tower is two cells with
  unequal fills, each fan driving its own cell and half the water. Cell i has NTU = c_i (m_w,i/m_a,i)^(1 + n_i),
  c1 = 3.2/(1 + r), c2 = r c1 (mean c 1.6 as the preset), n = -0.45 and -0.75, each Braun's e-NTU. No
  single-cell preset reproduces the pair (one fan alone drives one fill).
- ``bypass`` (the minimum supply temperature [°C], default 17; ``fault_bypass`` = valve open, and
  ``bypass_fraction``): a PI loop sends a fraction b <= 1 of the hot water past the fill while T_b is below
  the setpoint. The operator enables it for the coolest 4 free days (lowest mean wet bulb). The fans' own
  setpoint (``bms``) stays, so with ``bms`` the fans run hard against the valve: a basin warmer with more
  air, as in the real log of issue 38.
- ``cell_out`` (whole days, default 2; ``fault_cell_out``): cell 2 out of service on seeded days: no water
  on its fill, all of it on cell 1 (in the lumped tower: fan 2's air crosses no wet fill). Fan 2 still runs
  and its power is logged.
- ``sensor_lag`` (time constant [min], default 5; ``fault_sensor_lag``, True): the logged basin sensor sits
  in the supply line: a transport delay of 2 min and a first-order lag.
- ``offset`` (K, default 1.0; ``fault_offset``): a step offset on the logged T_b from a seeded day on, for
  5 days (then recalibrated).
- ``stuck`` (hours, default 8; ``fault_stuck``): the logged T_b frozen at its value within one seeded day
  (no noise, no spikes).
- ``spikes`` (per day, default 3; ``fault_spikes`` = the minute of a spiked sample): logged samples (outside
  stuck) off by +-U(2, 5) K, sign and sample seeded.
- ``load_meter`` (scale error, default 0.10; ``fault_load_meter``, True): the logged load columns read
  (1 + size) x Q_p plus white noise of 1 % of the preset's Q_p (20 kW) per sample; the truth's
  ``process_heat_w`` is the true load.
- ``fouling`` (NTU fraction lost per 30 days, default 0.03; ``fault_fouling``, True, and ``ntu_factor``):
  NTU falls linearly from the first minute.
- ``bms`` (minimum fan speed, fraction of full, default 0.3; ``fault_bms`` = an operator override): the fans
  under a BMS's usual control instead of the random "rich" schedule: a PI loop on the basin (supply)
  setpoint 14 °C; staging (the lead fan alone up to half the air, the lag fan above it; lead and lag swap
  weekly); the minimum speed (the lead fan stops 1 K below the setpoint at zero demand); operator overrides
  (one in each 10 days, 2-8 h, both fans at a fixed speed in [0.4, 1]).

The measurement faults (sensor_lag, offset, stuck, spikes, load_meter) act on the LOG only: the truth's
``basin_temp_c`` and ``process_heat_w`` stay the plant's true values. ``sensor_basin_temp_c`` is the
logged sensor's noise-free reading at each minute's end (lag, offset and stuck in it; the spikes are
added to the samples). The plant faults (cells, bypass, cell_out, fouling, bms) change the truth, which
is then integrated minute by minute with the closed loop (RK4 at 60 s, as the clean truth) by
:func:`simulate_faulty_plant`; without any of them the truth is today's, bit for bit.

Fault days: the windowed faults (bypass, cell_out, offset, stuck) are placed on whole days, apart, never
on the first day, never on a day that a gap of the log touches; on a plant shorter than 92 days each
window of days is scaled by days/92 (at least one day). ``metadata["faults"]["fault_days"]`` maps each
such day (``YYYY-MM-DD``) to its fault's name; every other day is clean of regime and sensor faults (the
whole-run faults cells, sensor_lag, load_meter, fouling and bms, and the spikes, are on every day). With
``default`` on the 92-day plant that is 12 days (13 %): bypass 4, cell_out 2, offset 5, stuck 1.
:func:`fault_days` reads the listing back as a frame.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
import pandas as pd

from coolingtower_env.data.columns import PROCESS_HEAT_COLUMN
from coolingtower_env.tower import physics
from coolingtower_env.tower.presets import (P_NATURAL_FLOW, P_NTU_C, P_NTU_N, P_THERMAL_MASS, P_WATER_FLOW,
                                      TowerPreset)

MINUTES_PER_DAY = 1440
DT_S = 60.0
"""Physics step and control interval [s]."""
REFERENCE_DAYS = 92
"""The plant length the fault windows' day counts are given for."""


@dataclasses.dataclass(frozen=True)
class Fault:
    """One fault: its default size, the open or closed range of sizes, the unit, whether it changes the truth."""

    default: float
    low: float
    high: float
    unit: str
    plant: bool
    """True: the fault changes the plant (its truth); False: only the log."""
    low_open: bool = True


FAULTS: dict[str, Fault] = {
    "cells": Fault(0.6, 0.0, 1.0, "NTU c ratio cell 2 / cell 1", plant=True),
    "bypass": Fault(17.0, -10.0, 60.0, "°C, the minimum supply temperature", plant=True, low_open=False),
    "cell_out": Fault(2.0, 0.0, 30.0, "whole days", plant=True),
    "sensor_lag": Fault(5.0, 0.0, 120.0, "min, first-order time constant", plant=False),
    "offset": Fault(1.0, -10.0, 10.0, "K", plant=False, low_open=False),
    "stuck": Fault(8.0, 0.0, 24.0, "h", plant=False),
    "spikes": Fault(3.0, 0.0, 100.0, "spikes per day", plant=False),
    "load_meter": Fault(0.10, -0.5, 1.0, "scale error, fraction", plant=False),
    "fouling": Fault(0.03, 0.0, 0.5, "NTU fraction lost per 30 days", plant=True),
    "bms": Fault(0.3, 0.0, 1.0, "minimum fan speed, fraction of full", plant=True, low_open=False),
}
FAULT_NAMES = tuple(FAULTS)
WINDOWED = ("bypass", "cell_out", "offset", "stuck")
"""The regime and sensor faults placed on whole days: the fault days (module docstring)."""
WINDOW_DAYS = {"bypass": 4, "offset": 5, "stuck": 1}
"""Days of each window on the 92-day plant (cell_out's is its size)."""

# cells
CELL_NTU_N = (-0.45, -0.75)
"""NTU exponents n of cell 1 and cell 2 (NTU = c (m_w/m_a)^(1 + n))."""
# bypass valve: PI on (setpoint - T_b)
BYPASS_MAX_FRACTION = 1.0
"""A winter bypass can send all the water past the fill."""
BYPASS_KP_PER_K = 0.3
BYPASS_KI_PER_K_MIN = 0.03
# sensor
SENSOR_DELAY_MIN = 2
OFFSET_DAYS = WINDOW_DAYS["offset"]
SPIKE_K = (2.0, 5.0)
LOAD_METER_NOISE_FRACTION = 0.01
"""Load meter noise std as a fraction of the preset's Q_p."""
# BMS
BMS_SETPOINT_C = 14.0
BMS_KP_PER_K = 0.15
BMS_KI_PER_K_MIN = 0.01
BMS_STAGE_UP = 0.55
"""Demand (mean fan speed) above which the lag fan starts (the lead fan alone covers up to 0.5)."""
BMS_STAGE_DOWN = 0.35
"""Demand below which the lag fan stops."""
BMS_OFF_BAND_K = 1.0
BMS_DWELL_MIN = 10
"""Minutes between stage changes."""
BMS_LEAD_SWAP_DAYS = 7
OVERRIDE_EVERY_DAYS = 10
OVERRIDE_HOURS = (2.0, 8.0)
OVERRIDE_SPEED = (0.4, 1.0)


def parse_faults(spec: str | None) -> dict[str, float]:
    """A fault spec (module docstring) as {name: size}, in :data:`FAULTS` order; ``"none"`` or None gives {}."""
    if spec is None:
        return {}
    if not isinstance(spec, str):
        raise TypeError(f"faults must be a spec string ('none', 'default' or names), got {type(spec).__name__}")
    items = [item.strip() for item in spec.split(",")]
    if items == ["none"]:
        return {}
    sizes: dict[str, float] = {}
    named: set[str] = set()
    for item in items:
        name, equals, size_text = (part.strip() for part in item.partition("="))
        if name == "default" and not equals:
            sizes.update({fault: FAULTS[fault].default for fault in FAULT_NAMES if fault not in named})
            continue
        if name not in FAULTS:
            raise ValueError(f"faults: unknown fault {name!r} in {spec!r}; known: 'none', 'default', "
                             f"{', '.join(FAULT_NAMES)}")
        if name in named:
            raise ValueError(f"faults: fault {name!r} given twice in {spec!r}")
        named.add(name)
        fault = FAULTS[name]
        if not equals:
            sizes[name] = fault.default
            continue
        try:
            size = float(size_text)
        except ValueError:
            raise ValueError(f"faults: size of {name!r} must be a number ({fault.unit}), got {size_text!r}") from None
        above = size > fault.low if fault.low_open else size >= fault.low
        if not (math.isfinite(size) and above and size <= fault.high) or (name == "offset" and size == 0):
            bracket = "(" if fault.low_open else "["
            raise ValueError(f"faults: size of {name!r} must lie in {bracket}{fault.low:g}, {fault.high:g}] "
                             f"({fault.unit}{', nonzero' if name == 'offset' else ''}), got {size_text!r}")
        if name == "cell_out" and size != round(size):
            raise ValueError(f"faults: size of 'cell_out' must be a whole number of days, got {size_text!r}")
        sizes[name] = size
    return {name: sizes[name] for name in FAULT_NAMES if name in sizes}


def fault_streams(seed: int) -> dict[str, np.random.Generator]:
    """One random stream per fault: child 4 of the plant's seed (0-2 are the dataset's, 3 the export's), split by
    fault in :data:`FAULTS` order, so a fault's draws do not depend on which others are on."""
    parent = np.random.default_rng(seed).spawn(5)[4]
    return dict(zip(FAULT_NAMES, parent.spawn(len(FAULT_NAMES))))


# -- the plant: a pure minute-by-minute closed loop (numba) ---------------------------------------------------

# cache=True keys a kernel's cache on this file only: what it compiles in from physics (and the vector's length,
# taken from the arrays, never from a constant) is stale after an edit there until this file changes too
_jit = numba.njit(cache=True, nogil=True)


@_jit
def _cells_of_minute(fan1_w: float, fan2_w: float, air_factor: float, process_heat_w: float, fill_fraction: float,
                     cell2_in: bool, ntu_factor: float, two_cells: bool, base: np.ndarray, cell_base: np.ndarray,
                     cells: np.ndarray, air: np.ndarray, heat_share: np.ndarray) -> None:
    """Set up the minute's cells in place: parameter rows ``cells``, dry-air flow ``air`` [kg/s], Q_p share [W].

    ``fill_fraction`` = 1 - bypass fraction: the water through the fill. A cell with no water has share 0.
    """
    water = fill_fraction * base[P_WATER_FLOW]
    if not two_cells:
        cells[0, :] = base
        cells[0, P_WATER_FLOW] = water
        cells[0, P_NTU_C] = base[P_NTU_C] * ntu_factor
        air[0] = physics.dry_air_flow_kg_s(physics.fan_term(fan1_w, fan2_w if cell2_in else 0.0, base), air_factor,
                                           base)
        heat_share[0] = fill_fraction * process_heat_w
        air[1] = 0.0
        heat_share[1] = 0.0
        return
    shares = (0.5, 0.5) if cell2_in else (1.0, 0.0)
    fans = (fan1_w, fan2_w)
    for i in range(2):
        cells[i, :] = cell_base[i]
        cells[i, P_WATER_FLOW] = shares[i] * water
        cells[i, P_NTU_C] = cell_base[i, P_NTU_C] * ntu_factor
        air[i] = physics.dry_air_flow_kg_s(physics.fan_term(fans[i], 0.0, cell_base[i]), air_factor, cell_base[i])
        heat_share[i] = shares[i] * fill_fraction * process_heat_w


@_jit
def _tower_heat_w(basin_temp_c: float, air_enthalpy_j_kg: float, pressure_pa: float, cells: np.ndarray,
                  air: np.ndarray, heat_share: np.ndarray) -> float:
    """Q_t [W]: the sum over the cells with water of each cell's e-NTU heat (physics.heat_rejection_w)."""
    total = 0.0
    for i in range(2):
        if cells[i, P_WATER_FLOW] > 0.0 and air[i] > 0.0:
            total += physics.heat_rejection_w(basin_temp_c, air[i], air_enthalpy_j_kg, pressure_pa, heat_share[i],
                                              cells[i])
    return total


@_jit
def _rk4_step(basin_temp_c: float, process_heat_w: float, air_enthalpy_j_kg: float, pressure_pa: float,
              inv_mass: float, cells: np.ndarray, air: np.ndarray, heat_share: np.ndarray) -> tuple[float, float]:
    """(T_b after DT_S [°C], step-mean Q_t [W]): physics.physics_step's RK4 over the foreign tower's Q_t."""
    half = 0.5 * DT_S
    q1 = _tower_heat_w(basin_temp_c, air_enthalpy_j_kg, pressure_pa, cells, air, heat_share)
    q2 = _tower_heat_w(basin_temp_c + half * (process_heat_w - q1) * inv_mass, air_enthalpy_j_kg, pressure_pa,
                       cells, air, heat_share)
    q3 = _tower_heat_w(basin_temp_c + half * (process_heat_w - q2) * inv_mass, air_enthalpy_j_kg, pressure_pa,
                       cells, air, heat_share)
    q4 = _tower_heat_w(basin_temp_c + DT_S * (process_heat_w - q3) * inv_mass, air_enthalpy_j_kg, pressure_pa,
                       cells, air, heat_share)
    mean_heat_w = (q1 + 2.0 * q2 + 2.0 * q3 + q4) / 6.0
    return basin_temp_c + DT_S * (process_heat_w - mean_heat_w) * inv_mass, mean_heat_w


@_jit
def tower_heat_rejection_array(basin_temp_c: np.ndarray, fan_w: np.ndarray, air_factor: np.ndarray,
                               air_enthalpy_j_kg: np.ndarray, pressure_pa: np.ndarray, process_heat_w: np.ndarray,
                               fill_fraction: np.ndarray, cell2_in: np.ndarray, ntu_factor: np.ndarray,
                               two_cells: bool, base: np.ndarray, cell_base: np.ndarray) -> np.ndarray:
    """Q_t [W] of the foreign tower at each row (state, fans [W], inlet air, load, bypass, cell 2, fouling)."""
    out = np.empty(basin_temp_c.shape[0])
    cells = np.empty((2, base.shape[0]))
    air = np.empty(2)
    share = np.empty(2)
    for k in range(basin_temp_c.shape[0]):
        _cells_of_minute(fan_w[k, 0], fan_w[k, 1], air_factor[k], process_heat_w[k], fill_fraction[k], cell2_in[k],
                         ntu_factor[k], two_cells, base, cell_base, cells, air, share)
        out[k] = _tower_heat_w(basin_temp_c[k], air_enthalpy_j_kg[k], pressure_pa[k], cells, air, share)
    return out


@_jit
def _bms_speeds(error_k: float, state: np.ndarray, lead: int, min_speed: float, minute: int,
                speeds: np.ndarray) -> None:
    """One BMS control step: PI demand, staging with hysteresis and dwell, minimum speed; writes fan speeds.

    ``state`` = [integral (demand), stage (0 off, 1 lead, 2 both), minute of the last stage change].
    """
    stage = int(state[1])
    integral = min(max(state[0] + BMS_KI_PER_K_MIN * error_k, 0.0), 1.0)
    demand = min(max(BMS_KP_PER_K * error_k + integral, 0.0), 1.0)
    new_stage = stage
    if minute - state[2] >= BMS_DWELL_MIN:
        if stage == 0 and error_k > 0.0:
            new_stage = 1
        elif stage == 1 and demand > BMS_STAGE_UP:
            new_stage = 2
        elif stage == 2 and demand < BMS_STAGE_DOWN:
            new_stage = 1
        elif stage == 1 and demand <= 0.0 and error_k < -BMS_OFF_BAND_K:
            new_stage = 0
    if new_stage != stage:
        state[2] = minute
    state[0] = integral
    state[1] = new_stage
    speeds[0] = 0.0
    speeds[1] = 0.0
    if new_stage == 2:
        speeds[0] = speeds[1] = max(demand, min_speed)
    elif new_stage == 1:
        speeds[lead] = min(max(2.0 * demand, min_speed), 1.0)


@_jit
def simulate_faulty_plant(basin_temp0_c: float, schedule_w: np.ndarray, air_factor: np.ndarray,
                          air_enthalpy_j_kg: np.ndarray, pressure_pa: np.ndarray, process_heat_w: np.ndarray,
                          bypass_on: np.ndarray, bypass_setpoint_c: float, cell2_in: np.ndarray,
                          ntu_factor: np.ndarray, two_cells: bool, bms: bool, min_speed: float,
                          override_speed: np.ndarray, lead_fan: np.ndarray, rated_fan_w: float, base: np.ndarray,
                          cell_base: np.ndarray, out_basin_temp_c: np.ndarray, out_fan_w: np.ndarray,
                          out_bypass: np.ndarray, out_heat_w: np.ndarray) -> None:
    """The faulty plant's closed loop, one minute (control interval = physics step = 60 s) at a time.

    At each minute's start the controllers read the true T_b (the BMS's own basin sensor, not the logged
    one): the bypass PI where ``bypass_on``, and with ``bms`` the fan PI (else ``schedule_w`` [W]); an
    ``override_speed`` >= 0 holds both fans at that speed. Then one RK4 step of C dT_b/dt = Q_p - Q_t over
    the minute's cells. Writes T_b at each minute's end [°C], the fan powers [W], the bypass fraction and
    the step-mean Q_t [W].
    """
    inv_mass = 1.0 / base[P_THERMAL_MASS]
    cells = np.empty((2, base.shape[0]))
    air = np.empty(2)
    share = np.empty(2)
    speeds = np.empty(2)
    bms_state = np.array([0.5, 2.0, -BMS_DWELL_MIN])
    bypass_integral = 0.0
    temp = basin_temp0_c
    for k in range(process_heat_w.shape[0]):
        if bms:
            if override_speed[k] >= 0.0:
                speeds[0] = speeds[1] = override_speed[k]
            else:
                _bms_speeds(temp - BMS_SETPOINT_C, bms_state, lead_fan[k], min_speed, k, speeds)
            fan1_w = rated_fan_w * speeds[0] ** 3
            fan2_w = rated_fan_w * speeds[1] ** 3
        else:
            fan1_w = schedule_w[k, 0]
            fan2_w = schedule_w[k, 1]
        bypass = 0.0
        if bypass_on[k]:
            error_k = bypass_setpoint_c - temp
            bypass_integral = min(max(bypass_integral + BYPASS_KI_PER_K_MIN * error_k, 0.0), BYPASS_MAX_FRACTION)
            bypass = min(max(BYPASS_KP_PER_K * error_k + bypass_integral, 0.0), BYPASS_MAX_FRACTION)
        else:
            bypass_integral = 0.0
        _cells_of_minute(fan1_w, fan2_w, air_factor[k], process_heat_w[k], 1.0 - bypass, cell2_in[k], ntu_factor[k],
                         two_cells, base, cell_base, cells, air, share)
        temp, heat = _rk4_step(temp, process_heat_w[k], air_enthalpy_j_kg[k], pressure_pa[k], inv_mass, cells, air,
                               share)
        out_basin_temp_c[k] = temp
        out_fan_w[k, 0] = fan1_w
        out_fan_w[k, 1] = fan2_w
        out_bypass[k] = bypass
        out_heat_w[k] = heat


def cell_parameters(tower: TowerPreset, ntu_ratio: float) -> np.ndarray:
    """(2, N_PARAMS) parameter rows of the two cells (``cells`` fault): half the free-convection floor each,
    c1 = 2 c/(1 + r), c2 = r c1 (c the preset's NTU c), exponents :data:`CELL_NTU_N`."""
    base = tower.as_vector()
    rows = np.tile(base, (2, 1))
    first_c = 2.0 * tower.ntu_c / (1.0 + ntu_ratio)
    rows[:, P_NTU_C] = (first_c, ntu_ratio * first_c)
    rows[:, P_NTU_N] = CELL_NTU_N
    rows[:, P_NATURAL_FLOW] = 0.5 * base[P_NATURAL_FLOW]
    return rows


def tower_heat_rejection_w(basin_temp_c, fan_kw, dry_bulb_c, hum_ratio, pressure_pa, process_heat_w, *,
                           preset: TowerPreset, cells_ratio: float | None = None, bypass_fraction=0.0,
                           cell2_in_service=True, ntu_factor=1.0) -> np.ndarray:
    """Q_t [W] of the faulty tower at each row: a pure function over arrays (broadcast to the length of T_b).

    ``fan_kw`` (n, 2) [kW]; weather [°C, kg/kg_da, Pa]; Q_p [W]; ``cells_ratio`` None for the preset's lumped
    tower, else the ``cells`` fault's c2/c1; the bypass fraction, cell 2 in service and the NTU factor
    (fouling) per row. With the defaults it is :func:`coolingtower_env.tower.physics.heat_rejection_w` of the preset.
    """
    n = max(np.broadcast_shapes(*(np.shape(value) for value in (basin_temp_c, dry_bulb_c, hum_ratio, pressure_pa,
                                                                 process_heat_w, bypass_fraction, cell2_in_service,
                                                                 ntu_factor)), np.shape(fan_kw)[:-1]) or (1,))

    def column(value, dtype=np.float64) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=dtype), (n,)))

    temp = column(basin_temp_c)

    fans = np.ascontiguousarray(np.broadcast_to(np.asarray(fan_kw, dtype=np.float64), (n, 2))) * 1000.0
    table = physics.inlet_air_table(column(dry_bulb_c), column(hum_ratio), column(pressure_pa), preset.as_vector())
    base = preset.as_vector()
    cell_base = cell_parameters(preset, 1.0 if cells_ratio is None else cells_ratio)
    return tower_heat_rejection_array(temp, fans, np.ascontiguousarray(table[:, 0]), np.ascontiguousarray(table[:, 1]),
                                      column(pressure_pa), column(process_heat_w), 1.0 - column(bypass_fraction),
                                      column(cell2_in_service, np.bool_), column(ntu_factor), cells_ratio is not None,
                                      base, cell_base)


# -- the plan: where each fault sits, and the faulty truth -------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FaultPlan:
    """The sizes and where each windowed fault sits: [first, last) minutes since the truth's start."""

    sizes: dict[str, float]
    windows: dict[str, tuple[int, int]]
    overrides: tuple[tuple[int, int, float], ...]
    """BMS operator overrides: (first minute, last minute + 1, fan speed)."""
    seed: int


def _window_days(name: str, size: float, days: int) -> int:
    nominal = int(size) if name == "cell_out" else WINDOW_DAYS[name]
    return nominal if days >= REFERENCE_DAYS else max(1, round(nominal * days / REFERENCE_DAYS))


def plan_faults(sizes: dict[str, float], *, days: int, seed: int, daily_wet_bulb_c: np.ndarray,
                blocked_days: np.ndarray) -> FaultPlan:
    """Place the windowed faults (module docstring) and the BMS overrides; ValueError when they do not fit.

    ``blocked_days``: bool per day, True where a gap of the log touches the day.
    """
    streams = fault_streams(seed)
    free = ~np.asarray(blocked_days, dtype=bool)
    free[0] = False
    used = np.zeros(days + 2, dtype=bool)  # days of placed windows, padded by one day at both ends
    windows: dict[str, tuple[int, int]] = {}
    for name in WINDOWED:
        if name not in sizes:
            continue
        rng = streams[name]
        length = 1 if name == "stuck" else _window_days(name, sizes[name], days)
        # free days, and no placed window on them or the day either side: each fault day has one kind
        starts = np.array([start for start in range(days - length + 1)
                           if free[start:start + length].all() and not used[start:start + length + 2].any()],
                          dtype=np.int64)
        if starts.size == 0:
            raise ValueError(f"faults: the {length}-day window of {name!r} does not fit in the {days}-day plant "
                             "beside the gaps and the other windows; give a longer plant or fewer faults")
        if name == "bypass":  # in cool weather: the coolest free window
            start = int(starts[np.argmin([daily_wet_bulb_c[s:s + length].mean() for s in starts])])
        else:
            start = int(rng.choice(starts))
        used[start + 1:start + length + 1] = True
        first = start * MINUTES_PER_DAY
        if name == "stuck":
            minutes = round(60 * sizes[name])
            first += int(rng.integers(0, MINUTES_PER_DAY - minutes + 1))
            windows[name] = (first, first + minutes)
        else:
            windows[name] = (first, first + length * MINUTES_PER_DAY)
    overrides = []
    if "bms" in sizes:
        rng = streams["bms"]
        # one override in each of days // 10 equal stretches after the first day: they never overlap
        edges = np.linspace(MINUTES_PER_DAY, days * MINUTES_PER_DAY, days // OVERRIDE_EVERY_DAYS + 1).astype(np.int64)
        for begin, end in zip(edges[:-1], edges[1:]):
            length = round(60 * rng.uniform(*OVERRIDE_HOURS))
            first = int(rng.integers(begin, end - length))
            overrides.append((first, first + length, round(float(rng.uniform(*OVERRIDE_SPEED)), 2)))
    return FaultPlan(dict(sizes), windows, tuple(overrides), int(seed))


def _mask(n_minutes: int, span: tuple[int, int] | None) -> np.ndarray:
    mask = np.zeros(n_minutes, dtype=bool)
    if span is not None:
        mask[span[0]:span[1]] = True
    return mask


def faulty_truth(truth: pd.DataFrame, plan: FaultPlan, tower: TowerPreset) -> pd.DataFrame:
    """The truth of the faulty plant: re-simulated when a plant fault is on, with its label columns and metadata.

    ``truth`` is the clean plant's (``generate_dataset``); its weather, load, schedule (if no bms), noise draws
    and initial T_b are kept. Adds ``fault_<name>`` per fault, ``sensor_basin_temp_c`` and, as the faults
    need, ``bypass_fraction`` and ``ntu_factor``; ``metadata["faults"]`` lists sizes, windows and fault days.
    """
    sizes, n = plan.sizes, len(truth)
    metadata = truth.attrs["metadata"]
    frame = truth.copy()
    frame.attrs["metadata"] = metadata = dict(metadata)
    minutes = np.arange(n)
    labels: dict[str, np.ndarray] = {}
    if any(FAULTS[name].plant for name in sizes):
        weather = [np.ascontiguousarray(truth[column].to_numpy(np.float64))
                   for column in ("dry_bulb_c", "hum_ratio", "pressure_pa")]
        table = physics.inlet_air_table(*weather, tower.as_vector())
        bypass_on = _mask(n, plan.windows.get("bypass"))
        cell2_in = ~_mask(n, plan.windows.get("cell_out"))
        ntu_factor = 1.0 - sizes.get("fouling", 0.0) * minutes / (30.0 * MINUTES_PER_DAY)
        override = np.full(n, -1.0)
        for first, last, speed in plan.overrides:
            override[first:last] = speed
        lead = (minutes // (BMS_LEAD_SWAP_DAYS * MINUTES_PER_DAY) % 2).astype(np.int64)
        basin, fan_w, bypass, heat = np.empty(n), np.empty((n, 2)), np.empty(n), np.empty(n)
        simulate_faulty_plant(metadata["basin_temp0_c"], np.ascontiguousarray(truth[["fan1_kw", "fan2_kw"]]
                                                                              .to_numpy(np.float64) * 1000.0),
                              np.ascontiguousarray(table[:, 0]), np.ascontiguousarray(table[:, 1]), weather[2],
                              np.ascontiguousarray(truth[PROCESS_HEAT_COLUMN].to_numpy(np.float64)), bypass_on,
                              sizes.get("bypass", 0.0), cell2_in, ntu_factor, "cells" in sizes, "bms" in sizes,
                              sizes.get("bms", 0.0), override, lead, tower.fan_power_max_kw * 1000.0,
                              tower.as_vector(), cell_parameters(tower, sizes.get("cells", 1.0)), basin, fan_w,
                              bypass, heat)
        # datagen's noise stream again (child 1 of the seed): the same draws as the clean truth's
        noise = metadata["noise_std_k"] * np.random.default_rng(plan.seed).spawn(2)[1].standard_normal(n)
        frame["basin_temp_c"] = basin
        frame["basin_temp_noisy_c"] = basin + noise
        if "bms" in sizes:  # else the schedule's own columns stay (kW -> W -> kW would change their last bits)
            frame["fan1_kw"], frame["fan2_kw"] = fan_w[:, 0] / 1000.0, fan_w[:, 1] / 1000.0
            metadata["schedule"] = "bms"
            labels["bms"] = override >= 0.0
        if "bypass" in sizes:
            labels["bypass"] = bypass > 0.0
            frame["bypass_fraction"] = bypass
        if "cell_out" in sizes:
            labels["cell_out"] = ~cell2_in
        if "fouling" in sizes:
            frame["ntu_factor"] = ntu_factor
    for name in ("cells", "sensor_lag", "load_meter", "fouling"):
        if name in sizes:
            labels[name] = np.ones(n, dtype=bool)
    for name in ("offset", "stuck"):
        if name in sizes:
            labels[name] = _mask(n, plan.windows[name])
    if "spikes" in sizes:
        labels["spikes"] = np.zeros(n, dtype=bool)  # set by the export, which places the spikes on samples
    frame["sensor_basin_temp_c"] = sensor_reading_c(frame["basin_temp_c"].to_numpy(), metadata["basin_temp0_c"], plan)
    for name in sizes:
        frame[f"fault_{name}"] = labels[name]
    start = pd.Timestamp(truth["time"].iloc[0])
    day_of = {}
    for name, (first, last) in plan.windows.items():
        for day in range(first // MINUTES_PER_DAY, (last - 1) // MINUTES_PER_DAY + 1):
            day_of[str((start + pd.Timedelta(days=day)).date())] = name
    metadata["faults"] = {
        "sizes": dict(sizes),
        "windows": {name: [str(start + pd.Timedelta(minutes=first)), str(start + pd.Timedelta(minutes=last))]
                    for name, (first, last) in plan.windows.items()},
        "overrides": [[str(start + pd.Timedelta(minutes=first)), str(start + pd.Timedelta(minutes=last)), speed]
                      for first, last, speed in plan.overrides],
        "fault_days": dict(sorted(day_of.items())),
    }
    return frame


def first_order_lag(values: np.ndarray, initial: float | np.ndarray, tau_min: float) -> np.ndarray:
    """``values`` (one per minute, along the last axis) seen through a first-order lag of time constant ``tau_min``
    [min]: y_k = a y_(k-1) + (1 - a) x_k, a = exp(-1 min / tau), from y_(-1) = ``initial`` (a scalar or one per row)."""
    from scipy import signal  # ~1 s to import (with scipy.stats): only a lagged sensor pays it

    a = math.exp(-1.0 / tau_min)
    state = a * np.asarray(initial, dtype=np.float64)[..., None]
    lagged, _ = signal.lfilter([1.0 - a], [1.0, -a], values, axis=-1, zi=state)
    return lagged


def sensor_reading_c(basin_temp_c: np.ndarray, basin_temp0_c: float, plan: FaultPlan) -> np.ndarray:
    """The logged sensor's noise-free reading at each minute's end [°C]: T_b delayed and lagged (sensor_lag),
    plus the offset on its minutes, held at its first value on the stuck minutes."""
    sizes = plan.sizes
    reading = np.asarray(basin_temp_c, dtype=np.float64)
    if "sensor_lag" in sizes:
        ends = np.r_[np.full(SENSOR_DELAY_MIN, basin_temp0_c), basin_temp0_c, reading][:reading.size + 1]
        # from the steady state before the first minute
        reading = first_order_lag(ends[1:], basin_temp0_c, sizes["sensor_lag"])
    else:
        reading = reading.copy()
    if "offset" in sizes:
        first, last = plan.windows["offset"]
        reading[first:last] += sizes["offset"]
    if "stuck" in sizes:
        first, last = plan.windows["stuck"]
        reading[first:last] = reading[first - 1]  # the value read at the minute it froze
    return reading


def logged_faults(truth: pd.DataFrame, plan: FaultPlan, sample_s: np.ndarray, basin_c: np.ndarray,
                  noise_k: np.ndarray, heat_w: np.ndarray, scale_w: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sample-level faults of the export: (logged T_b [°C], logged load [W], rows of the spiked samples).

    ``basin_c`` is the sensor reading interpolated at the samples plus ``noise_k``: a stuck sample reads the
    frozen value without the noise; spikes land on other samples; the load meter scales and adds its noise.
    """
    sizes = plan.sizes
    streams = fault_streams(plan.seed)
    row = sample_s // 60
    basin = basin_c.copy()
    stuck = np.zeros(sample_s.size, dtype=bool)
    if "stuck" in sizes:
        first, last = plan.windows["stuck"]
        stuck = (sample_s >= first * 60) & (sample_s < last * 60)
        basin[stuck] -= noise_k[stuck]
    spiked = np.zeros(0, dtype=np.int64)
    if "spikes" in sizes:
        rng = streams["spikes"]
        count = min(round(sizes["spikes"] * len(truth) / MINUTES_PER_DAY), int((~stuck).sum()))
        spiked = np.sort(rng.choice(np.flatnonzero(~stuck), size=count, replace=False))
        basin[spiked] += rng.choice([-1.0, 1.0], size=count) * rng.uniform(*SPIKE_K, size=count)
    heat = heat_w
    if "load_meter" in sizes:
        rng = streams["load_meter"]
        heat = np.maximum(0.0, (1.0 + sizes["load_meter"]) * heat_w
                          + LOAD_METER_NOISE_FRACTION * scale_w * rng.standard_normal(sample_s.size))
    return basin, heat, row[spiked]


def fault_days(truth: pd.DataFrame) -> pd.DataFrame:
    """The fault days of a faulty synthetic plant's truth: columns ``day`` (datetime64) and ``kind`` (the fault),
    one row per day of a regime or sensor fault (module docstring); empty for the clean plant."""
    listing = truth.attrs["metadata"].get("faults", {}).get("fault_days", {})
    return pd.DataFrame({"day": pd.to_datetime(list(listing)), "kind": list(listing.values())})
