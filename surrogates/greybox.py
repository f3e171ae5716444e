"""GreyBox: the tower ODE with a few physical unknowns fitted to measured basin temperatures.

The structure and the known constants (psychrometrics, fan law, process heat, water flow,
NTU exponent, ...) come from a :class:`~coolingtower_env.tower.presets.TowerPreset`; a few scalar
unknowns come from data. They scale or replace entries of the preset vector that the numba
kernels of :mod:`coolingtower_env.tower.physics` integrate, so a fit or a
rollout costs one compiled batch simulation. The unknowns (:data:`UNKNOWNS`):

- ``airflow_scale`` [-]: multiplies the fan-law coefficient and the natural-draft flow
  (``P_FLOW_COEF``, ``P_NATURAL_FLOW``): the true dry-air flow over the preset's.
- ``natural_flow_scale`` [-]: multiplies the free-convection floor (``P_NATURAL_FLOW``) in place of
  ``airflow_scale``, which otherwise scales it too.
- ``fan2_flow_ratio`` [-]: fan 2's air flow over fan 1's at the same power (``P_FAN2_FLOW_RATIO``): two cells
  that cool unequally, which a log shows as the basin depending on which fan leads.
- ``range_k`` [K] ("saturated_hot_water" towers): the hot-water range dT_range; the air leaves
  saturated at T_b + dT_range (``P_RANGE``).
- ``ntu_c`` [-] and ``ntu_n`` [-] ("effectiveness_ntu" and "merkel" towers): c and n in
  NTU = c (m_w / m_a)^(1 + n) (``P_NTU_C``, ``P_NTU_N``; Merkel's number is NTU m_a / m_w = c (m_w / m_a)^n).
- ``fouling_per_30d`` [1/(30 d)] (NTU towers): the fill's fouling, NTU's fractional loss per 30 days. A stretch
  that starts a days before the fit's last minute (its reference, ``fit_report["data_end"]``) runs with c exp(r a /
  30 d): c is the tower as of the reference, and so is :meth:`GreyBox.fitted_preset` and :meth:`GreyBox.rollout`
  (which has no clock). Stretches after the reference (validation or held-out days) run on with the fouling. It
  needs the frame's ``time``.
- ``thermal_mass_scale`` [-]: multiplies C = rho_w V_w c_w (``P_THERMAL_MASS``): the water
  really taking part in the basin balance over the preset's volume.
- ``load_scale`` [-] and ``load_offset_fraction`` [-]: a biased load meter, Q_p,true = max(scale x
  Q_p,metered + fraction x the preset's ``process_heat_w`` (the design load), 0): they replace the preset's
  ``load_scale`` and ``load_offset_w`` (``P_LOAD_SCALE``, ``P_LOAD_OFFSET_W``), which every physics path applies
  to the loads it is given, so the fitted preset carries the meter to the envs and models of the plant.
- ``sensor_delay_min`` [min] and ``sensor_lag_min`` [min]: the logged sensor's transport delay d and first-order
  time constant tau (a sensor in the supply line, a thermowell): the residuals compare the measurement with the
  simulated T_b delayed by d (linear between whole minutes) and seen through the lag, y_k = a y_(k-1) + (1 - a)
  T_b,k-d with a = exp(-1 min / tau), both from the measured value at each stretch's start.
  A property of the measurement, not of the tower: it stays out of :meth:`GreyBox.fitted_preset`;
  :meth:`GreyBox.rollout` predicts what the sensor logs, as every identified model does.

The default set (:func:`parameter_names`) is the first three that fit the preset's mode: airflow,
range or c, thermal mass. :func:`calibration_names` is the set ``coolingtower calibrate`` fits
(:mod:`surrogates.calibration`). :meth:`GreyBox.fitted_preset` folds fitted values into a preset.

Fit (:meth:`GreyBox.fit`): scipy.optimize.least_squares (trust-region reflective, bounds) on the
FREE-RUN simulation error of the measured ``basin_temp_noisy_c``, in log-parameter space for the
positive unknowns (so that they are on one scale) and linear for ``ntu_n`` and the load offset. The
data are cut into segments (default one day): each is simulated from the measured T_b just before
it, with predictions fed back, and every predicted minute gives a residual simulated - measured. One
free run over months would make the residuals of late minutes depend on everything before them (a
badly conditioned, nearly chaotic objective); daily segments (a simple multiple shooting with the
segment starts pinned to the measurements) keep each residual a smooth function of the unknowns over
~50 time constants, which is still a long-horizon error. The fit starts from a generic guess
(:data:`INITIAL_GUESS`: nominal flow and mass, a 6 K range, c = 1), not from the truth.

A robust ``loss`` ("soft_l1" or "huber", residual scale :data:`ROBUST_F_SCALE_K`) lets a stretch the
structure cannot explain pull less; ``fixed`` holds some unknowns at given values and fits the rest.

Standard errors (``fit_report``, :mod:`surrogates.uncertainty`): the Gauss-Newton covariance s² (JᵀJ)⁺
at the solution, with s² the residual variance, J a finite-difference Jacobian of the unknowns that are
free and not at a bound (an unknown at a bound is listed in ``at_bound`` and has no standard error),
and the pseudo-inverse through an SVD with a rank tolerance, so the covariance is PSD and every
correlation lies in [-1, 1]. An unknown the residuals do not depend on, alone or in a combination with
others, is listed in ``insensitive`` and has no standard error (None) either; ``null_space_weight`` says how
much of each is not fixed (1: the residuals do not depend on it at all). With a robust loss, J and
the residuals carry the loss's weights at the solution. Free-run residuals are autocorrelated (one
minute's error carries into the next), which that formula ignores; ``std_error`` inflates it by the
AR(1) factor sqrt((1 + rho) / (1 - rho)) of the residuals' lag-1 autocorrelation rho within segments
(``std_error_iid`` is the plain one, ``std_inflation`` the factor). :meth:`GreyBox.bootstrap` checks
them by a block bootstrap over days.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
import torch
from scipy.optimize import approx_fprime, least_squares

from coolingtower_env.data.columns import PROCESS_HEAT_COLUMN
from coolingtower_env.utils.checks import check_choice, check_int, check_number
from coolingtower_env.tower import physics
from coolingtower_env.data.format import segment_bounds
from coolingtower_env.tower.presets import (
    P_FAN2_FLOW_RATIO,
    P_FLOW_COEF,
    P_LOAD_OFFSET_W,
    P_LOAD_SCALE,
    P_NATURAL_FLOW,
    P_NTU_C,
    P_NTU_N,
    P_RANGE,
    P_THERMAL_MASS,
    PRESETS,
    NTU_MODES,
    TowerPreset,
    get_preset,
)
from coolingtower_env.tower.simulation import inlet_air_table
from coolingtower_env.inputs.weather import Weather
from coolingtower_env.plant.faults import first_order_lag
from surrogates.models import rollout_inputs
from surrogates.segments import describe, segment_of
from surrogates.uncertainty import ar1_inflation, correlation, covariance

__all__ = ["BOOTSTRAP_RESAMPLES", "BOUNDS", "GreyBox", "INITIAL_GUESS", "LOSSES", "PARAMETER_UNITS",
           "ROBUST_F_SCALE_K", "UNKNOWNS", "calibration_names", "parameter_names", "robust_weights"]

DT_S = 60.0
"""Row spacing of the data and physics step of the rollout [s]."""
FOULING_PERIOD = np.timedelta64(30 * 1440, "m")
"""The period ``fouling_per_30d`` is given for."""
MIN_FIT_ROWS = 61
"""Fewest data rows :meth:`GreyBox.fit` accepts: one start value and an hour of predictions."""
CHECKPOINT_VERSION = 1
_DIVERGED_RESIDUAL_K = 1e3  # stands in for a non-finite simulation so least_squares can back off
LOSSES = ("linear", "soft_l1", "huber")
"""The losses :meth:`GreyBox.fit` takes (scipy.optimize.least_squares')."""
ROBUST_F_SCALE_K = 0.5
"""Residual scale of the robust losses [K]: residuals well below it count as in least squares, those above
it about linearly. 0.5 K is a few times a good fit's stretch RMSE (0.1-0.4 K: the synthetic plant's
0.1 K sensor noise, a real tower's 0.27-0.37 K) and well below a stretch the structure cannot explain
(3 K on a real log), so ordinary days keep least squares' efficiency and a bad stretch weighs ~1/6."""
BOOTSTRAP_RESAMPLES = 100
"""Resamples of :meth:`GreyBox.bootstrap` by default: a standard error to ~7 % (1/sqrt(2 (n - 1)))."""
BOOTSTRAP_TOLERANCE = 1e-6
"""xtol, ftol and gtol of the bootstrap's refits: their spread, not their last digits, is the result."""


@dataclasses.dataclass(frozen=True)
class Unknown:
    """One unknown: its unit, fit bounds, generic start, and whether it is fitted as ln(value)."""

    unit: str
    bounds: tuple[float, float]
    initial: float
    log: bool = True
    modes: tuple[str, ...] | None = None
    """The heat-rejection modes it belongs to (None: any)."""


UNKNOWNS = {
    "airflow_scale": Unknown("-", (0.05, 20.0), 1.0),
    "natural_flow_scale": Unknown("-", (0.01, 20.0), 1.0),
    "fan2_flow_ratio": Unknown("-", (0.2, 5.0), 1.0),
    "range_k": Unknown("K", (0.5, 30.0), 6.0, modes=("saturated_hot_water",)),
    "ntu_c": Unknown("-", (0.05, 20.0), 1.0, modes=NTU_MODES),
    "ntu_n": Unknown("-", (-1.5, 0.5), -0.5, log=False, modes=NTU_MODES),
    "fouling_per_30d": Unknown("1/(30 d)", (-0.5, 0.5), 0.0, log=False, modes=NTU_MODES),
    "thermal_mass_scale": Unknown("-", (0.05, 20.0), 1.0),
    "load_scale": Unknown("-", (0.5, 2.0), 1.0),
    "load_offset_fraction": Unknown("-", (-0.5, 0.5), 0.0, log=False),
    "sensor_delay_min": Unknown("min", (0.0, 30.0), 1.0, log=False),
    "sensor_lag_min": Unknown("min", (0.05, 60.0), 3.0),
}
"""Every unknown a GreyBox can fit (module docstring); bounds are physically plausible, the starts generic."""
PARAMETER_UNITS = {name: unknown.unit for name, unknown in UNKNOWNS.items()}
INITIAL_GUESS = {name: unknown.initial for name, unknown in UNKNOWNS.items()}
"""Generic start of the fit: the preset's nominal air flow and water mass, a 6 K range, c = 1, n = -0.5
(not the "paper" range of 9 K nor the "package" c of 1.534), the metered load."""
BOUNDS = {name: unknown.bounds for name, unknown in UNKNOWNS.items()}
"""Physically plausible (lower, upper) of each unknown."""
DATA_COLUMNS = ("fan1_kw", "fan2_kw", PROCESS_HEAT_COLUMN, "dry_bulb_c", "hum_ratio", "pressure_pa",
                "basin_temp_noisy_c")


def parameter_names(preset: str | TowerPreset) -> tuple[str, ...]:
    """The default unknowns of a grey box on ``preset``: the second depends on its heat-rejection mode."""
    tower = get_preset(preset)
    middle = "range_k" if tower.heat_rejection == "saturated_hot_water" else "ntu_c"
    return ("airflow_scale", middle, "thermal_mass_scale")


SENSOR_LAGS = {"none": (), "lag": ("sensor_lag_min",), "delay_lag": ("sensor_delay_min", "sensor_lag_min")}
"""How a calibration models the logged sensor: not at all, one first-order lag (a transport delay folded into it: on
5-minute samples the two trade off at -0.99, and their sum is what the data fix), or a delay and a lag."""


def calibration_names(preset: str | TowerPreset, fit_load: bool = False, sensor_lag: str = "none") -> tuple[str, ...]:
    """The unknowns of a calibration on ``preset``: air flow, fan 2's over fan 1's, free-convection floor, range or
    NTU c, n and fouling, thermal mass, with ``fit_load`` the load meter's scale and offset, with ``sensor_lag`` the
    sensor's unknowns of :data:`SENSOR_LAGS`."""
    tower = get_preset(preset)
    check_choice("sensor_lag", sensor_lag, tuple(SENSOR_LAGS))
    exchange = ("range_k",) if tower.heat_rejection == "saturated_hot_water" else ("ntu_c", "ntu_n", "fouling_per_30d")
    load = ("load_scale", "load_offset_fraction") if fit_load else ()
    lag = SENSOR_LAGS[sensor_lag]
    return ("airflow_scale", "fan2_flow_ratio", "natural_flow_scale", *exchange, "thermal_mass_scale", *load, *lag)


def _check_loss(loss: Any, f_scale_k: Any) -> None:
    check_choice("loss", loss, LOSSES)
    check_number("f_scale_k [K]", f_scale_k, positive=True)


def robust_weights(residual_k: np.ndarray, loss: str, f_scale_k: float = ROBUST_F_SCALE_K) -> np.ndarray:
    """The weight rho'((r / f_scale)²) of each residual [K] under ``loss`` (1 for "linear"): the weights of the
    weighted least squares a robust fit converges to (iteratively reweighted least squares)."""
    _check_loss(loss, f_scale_k)
    z = (np.asarray(residual_k, dtype=np.float64) / f_scale_k) ** 2
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z)
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0)))
    return np.ones_like(z)


def _jsonable(value: Any) -> Any:
    """Floats of a dict (or one float) with non-finite values as None (no such number: see the reports)."""
    if isinstance(value, dict):
        return {key: _jsonable(item) for key, item in value.items()}
    value = float(value)
    return value if math.isfinite(value) else None


def _checked_names(names: Any, preset: TowerPreset) -> tuple[str, ...]:
    names = tuple(names)
    unknown = [name for name in names if name not in UNKNOWNS]
    if unknown or not names or len(set(names)) != len(names):
        raise ValueError(f"unknowns must be distinct names of {sorted(UNKNOWNS)}, got {list(names)}")
    wrong_mode = [name for name in names
                  if UNKNOWNS[name].modes is not None and preset.heat_rejection not in UNKNOWNS[name].modes]
    if wrong_mode:
        raise ValueError(f"unknowns {wrong_mode} do not apply to preset {preset.name!r}, whose heat rejection is "
                         f"{preset.heat_rejection!r}")
    return names


class GreyBox:
    """The tower ODE of ``preset`` with unknowns fitted to data.

    Args:
        preset: preset name, file or :class:`TowerPreset` giving the structure and known constants.
        parameters: known values of the unknowns (name -> value), e.g. to roll out a given
            model; None until :meth:`fit`.
        unknowns: the names of the unknowns (keys of :data:`UNKNOWNS`); None: :func:`parameter_names`.
    """

    def __init__(self, preset: str | TowerPreset = "paper", *, parameters: Mapping[str, float] | None = None,
                 unknowns: tuple[str, ...] | None = None):
        self.preset = get_preset(preset)
        self.names = parameter_names(self.preset) if unknowns is None else _checked_names(unknowns, self.preset)
        self._values: np.ndarray | None = None
        self.cost: float | None = None
        self.nfev: int | None = None
        self.fit_report: dict[str, Any] | None = None
        if parameters is not None:
            self._values = self._checked_values(parameters, "parameters")

    def _checked_values(self, values: Mapping[str, float], field: str) -> np.ndarray:
        if not isinstance(values, Mapping):
            raise TypeError(f"{field} must be a mapping name -> value, got {type(values).__name__}")
        if set(values) != set(self.names):
            raise ValueError(f"{field} must have exactly the keys {list(self.names)} for preset "
                             f"{self.preset.name!r} ({self.preset.heat_rejection}), got {sorted(values)}")
        out = np.array([float(values[name]) for name in self.names])
        for name, value in zip(self.names, out):
            if not (math.isfinite(value) and (value > 0 or not UNKNOWNS[name].log)):
                kind = "a positive finite" if UNKNOWNS[name].log else "a finite"
                raise ValueError(f"{field}[{name!r}] must be {kind} number, got {value!r}")
        return out

    @property
    def parameters(self) -> dict[str, float]:
        """The unknowns, name -> value (units in :data:`PARAMETER_UNITS`)."""
        return dict(zip(self.names, map(float, self._fitted_values())))

    def _fitted_values(self) -> np.ndarray:
        if self._values is None:
            raise RuntimeError("GreyBox has no parameters yet: call fit() or pass parameters=")
        return self._values

    def params_vector(self, values: np.ndarray | None = None) -> np.ndarray:
        """The preset vector (``TowerPreset.as_vector``) with the unknowns applied."""
        value = dict(zip(self.names, self._fitted_values() if values is None else values))
        vector = self.preset.as_vector()
        airflow = value.get("airflow_scale", 1.0)
        vector[P_FLOW_COEF] *= airflow
        # the floor follows the air flow unless it is an unknown of its own
        vector[P_NATURAL_FLOW] *= value["natural_flow_scale"] if "natural_flow_scale" in value else airflow
        for name, entry in (("range_k", P_RANGE), ("ntu_c", P_NTU_C), ("ntu_n", P_NTU_N)):
            if name in value:
                vector[entry] = value[name]
        vector[P_THERMAL_MASS] *= value.get("thermal_mass_scale", 1.0)
        if "fan2_flow_ratio" in value:
            vector[P_FAN2_FLOW_RATIO] = value["fan2_flow_ratio"]
        # the load unknowns replace the preset's load meter (the physics applies it: physics.true_load_w)
        if "load_scale" in value:
            vector[P_LOAD_SCALE] = value["load_scale"]
        if "load_offset_fraction" in value:
            vector[P_LOAD_OFFSET_W] = value["load_offset_fraction"] * self.preset.process_heat_w
        return vector

    def fitted_preset(self, name: str | None = None) -> TowerPreset:
        """The preset with the fitted air flow, fan 2's share of it, free-convection floor, range or NTU constants,
        water volume and load meter (``load_scale``, ``load_offset_w``) folded into its fields.

        Air flow: "design_point" presets scale ``design_air_flow_kg_s``; "fan_law" presets scale
        ``fan_efficiency`` by the cube (the flow goes with its cube root). The floor scales with the air
        flow, or by ``natural_flow_scale`` when that is an unknown.
        """
        value = self.parameters
        tower = self.preset
        airflow = value.get("airflow_scale", 1.0)
        changes: dict[str, Any] = {
            "basin_volume_m3": tower.basin_volume_m3 * value.get("thermal_mass_scale", 1.0),
            "natural_air_flow_kg_s": tower.natural_air_flow_kg_s * value.get("natural_flow_scale", airflow)}
        if tower.airflow_model == "design_point":
            changes["design_air_flow_kg_s"] = tower.design_air_flow_kg_s * airflow
        else:
            changes["fan_efficiency"] = tower.fan_efficiency * airflow**3
        changes.update({key: value[key] for key in ("fan2_flow_ratio", "range_k", "ntu_c", "ntu_n", "load_scale")
                        if key in value})
        if "load_offset_fraction" in value:
            changes["load_offset_w"] = value["load_offset_fraction"] * tower.process_heat_w
        return tower.replace(name=tower.name if name is None else name, **changes)

    def _seen(self, basin_c: np.ndarray, reading0_c: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Simulated T_b (batch, minutes) [°C] as the sensor logs it: delayed (``sensor_delay_min``) and through its
        lag (``sensor_lag_min``), both from the reading ``reading0_c`` (batch,) before the first minute; as is
        without those unknowns."""
        value = dict(zip(self.names, values))
        seen = basin_c
        if "sensor_delay_min" in value:
            delay = float(value["sensor_delay_min"])
            whole, part = int(math.floor(delay)), delay - math.floor(delay)
            minutes = basin_c.shape[-1]
            # the reading before the first minute stands for every earlier one
            padded = np.concatenate([np.repeat(reading0_c[:, None], whole + 2, axis=1), basin_c], axis=1)
            at = 2  # padded[:, at + k] is T_b at minute k - whole
            seen = ((1.0 - part) * padded[:, at:at + minutes] + part * padded[:, at - 1:at - 1 + minutes])
        if "sensor_lag_min" in value:
            seen = first_order_lag(seen, reading0_c, float(value["sensor_lag_min"]))
        return seen

    def _to_fit_space(self, values: np.ndarray) -> np.ndarray:
        return np.array([math.log(v) if UNKNOWNS[name].log else v for name, v in zip(self.names, values)])

    def _from_fit_space(self, x: np.ndarray) -> np.ndarray:
        return np.array([math.exp(v) if UNKNOWNS[name].log else v for name, v in zip(self.names, x)])

    # ------------------------------------------------------------------ fit
    def fit(self, frame: pd.DataFrame, *, segment_minutes: int = 1440, verbose: int = 0,
            initial: Mapping[str, float] | None = None, loss: str = "linear", f_scale_k: float = ROBUST_F_SCALE_K,
            fixed: Mapping[str, float] | None = None) -> GreyBox:
        """Fit the unknowns to ``frame`` (rows of :func:`coolingtower_env.data.generate.generate_dataset`).

        Args:
            frame: consecutive minute rows with columns :data:`DATA_COLUMNS` (inputs held during
                the minute, ``basin_temp_noisy_c`` [°C] measured at its end); with a ``segment``
                column, consecutive within each segment (:mod:`surrogates.segments`).
            segment_minutes: length of each free-run segment [min]; each starts from the
                measured T_b of the row before it, and none crosses a gap between data segments.
            verbose: passed to scipy.optimize.least_squares (0, 1 or 2).
            initial: start of the fit (name -> value); default :data:`INITIAL_GUESS`.
            loss: least_squares' loss, one of :data:`LOSSES` ("linear": least squares; "soft_l1" and
                "huber" weigh residuals beyond ``f_scale_k`` less, so a bad stretch pulls less).
            f_scale_k: the robust losses' residual scale [K] (:data:`ROBUST_F_SCALE_K`).
            fixed: unknowns held at the given values (name -> value), the rest fitted.

        Returns:
            self, with :attr:`parameters`, :attr:`cost` (0.5 sum of squared residuals [K²]),
            :attr:`nfev` and :attr:`fit_report` set.
        """
        segment_minutes = check_int("segment_minutes", segment_minutes, 2)
        if verbose not in (0, 1, 2):
            raise ValueError(f"verbose must be 0, 1 or 2, got {verbose!r}")
        _check_loss(loss, f_scale_k)
        start_values = self._checked_values(
            {name: INITIAL_GUESS[name] for name in self.names} if initial is None else initial, "initial")
        for name, value in zip(self.names, start_values):
            if not BOUNDS[name][0] <= value <= BOUNDS[name][1]:
                raise ValueError(f"initial[{name!r}] = {value!r} lies outside the fit bounds {BOUNDS[name]}")
        fixed = self._checked_fixed(fixed)
        start_values = np.array([fixed.get(name, value) for name, value in zip(self.names, start_values)])
        data = self._fit_data(frame)
        problem = _SegmentProblem(data, segment_minutes, self, data["last_time"])
        free = np.array([name not in fixed for name in self.names])
        x0 = self._to_fit_space(start_values)
        began = time.perf_counter()
        result = self._solve(problem, x0, free, loss, f_scale_k, verbose=verbose)
        seconds = time.perf_counter() - began
        x = x0.copy()
        x[free] = result.x
        self._values = self._from_fit_space(x)
        residual = result.fun
        self.cost = float(0.5 * residual @ residual)
        self.nfev = int(result.nfev)
        lower, upper = self._fit_bounds()
        active = np.zeros(len(self.names), dtype=bool)
        active[free] = result.active_mask != 0
        at_bound = free & (active | (np.minimum(x - lower, upper - x) <= 1e-6 * np.maximum(1.0, upper - lower)))
        self.fit_report = {
            "parameters": self.parameters,
            **self._uncertainty(problem, x, free & ~at_bound, residual, loss, f_scale_k),
            "at_bound": [name for name, bound in zip(self.names, at_bound) if bound],
            "fixed": {name: float(value) for name, value in fixed.items()},
            "initial": dict(zip(self.names, map(float, start_values))),
            "loss": loss,
            "f_scale_k": float(f_scale_k),
            "cost": self.cost,
            "rmse_k": float(math.sqrt(np.mean(residual**2))),
            "nfev": self.nfev,
            "njev": int(result.njev) if result.njev is not None else None,
            "status": int(result.status),
            "message": str(result.message),
            "optimality": float(result.optimality),
            "fit_seconds": seconds,
            "n_rows": data["n_rows"],
            "n_residuals": int(residual.size),
            "n_segments": problem.n_segments,
            "segment_minutes": segment_minutes,
            "data_start": data["first_time"],
            "data_end": data["last_time"],
        }
        return self

    def _fit_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of the unknowns in fit space."""
        return tuple(self._to_fit_space(np.array([BOUNDS[name][side] for name in self.names])) for side in (0, 1))

    def _checked_fixed(self, fixed: Mapping[str, float] | None) -> dict[str, float]:
        if fixed is None:
            return {}
        if not isinstance(fixed, Mapping):
            raise TypeError(f"fixed must be a mapping name -> value, got {type(fixed).__name__}")
        unknown = sorted(set(fixed) - set(self.names))
        if unknown or len(fixed) >= len(self.names):
            raise ValueError(f"fixed must name some, not all, of the unknowns {list(self.names)}, got {sorted(fixed)}")
        out = {}
        for name, value in fixed.items():
            value = float(value)
            if not BOUNDS[name][0] <= value <= BOUNDS[name][1]:
                raise ValueError(f"fixed[{name!r}] = {value!r} lies outside the fit bounds {BOUNDS[name]}")
            out[name] = value
        return out

    def _solve(self, problem: _SegmentProblem, x_start: np.ndarray, free: np.ndarray, loss: str, f_scale_k: float,
               *, verbose: int = 0, weights: np.ndarray | None = None, tolerance: float = 1e-10) -> Any:
        """least_squares over the ``free`` entries of ``x_start`` (fit space), the others held; residuals
        multiplied by ``weights`` (per residual) if given. Returns scipy's OptimizeResult (its ``fun`` is
        the unweighted residuals at the solution when ``weights`` is None)."""
        lower, upper = self._fit_bounds()

        def residuals(x_free: np.ndarray) -> np.ndarray:
            x = x_start.copy()
            x[free] = x_free
            out = problem.residuals(x)
            return out if weights is None else out * weights

        return least_squares(residuals, np.clip(x_start[free], lower[free], upper[free]),
                             bounds=(lower[free], upper[free]), method="trf", x_scale=1.0, xtol=tolerance,
                             ftol=tolerance, gtol=tolerance, loss=loss, f_scale=f_scale_k, verbose=verbose)

    def _uncertainty(self, problem: _SegmentProblem, x: np.ndarray, moving: np.ndarray, residual: np.ndarray,
                     loss: str, f_scale_k: float) -> dict[str, Any]:
        """Standard errors and correlations at the solution ``x`` (fit space) of the ``moving`` unknowns (free
        and not at a bound; the others count as known), :mod:`surrogates.uncertainty`. With a robust loss,
        the Jacobian and residuals carry the loss's weights at the solution (the weighted least squares the
        robust fit converged to)."""
        weight = np.sqrt(robust_weights(residual, loss, f_scale_k))
        jacobian = self._jacobian(problem, x, moving) if moving.any() else np.zeros((residual.size, 0))
        weighted = residual * weight
        dof = max(residual.size - int(moving.sum()), 1)
        cov = covariance(jacobian * weight[:, None], float(weighted @ weighted) / dof)
        # fit-space std: for a log unknown the std of ln(value), its relative std
        fit_std = np.full(len(self.names), np.nan)
        fit_std[moving] = np.sqrt(np.clip(np.diag(cov.matrix), 0.0, None))
        corr = np.full((len(self.names),) * 2, np.nan)
        corr[np.ix_(moving, moving)] = correlation(cov)
        rho = problem.lag1_autocorrelation(weighted)
        inflation = ar1_inflation(rho)
        # delta method: std(value) = value x std(ln value)
        std_iid = np.array([value * std if UNKNOWNS[name].log else std
                            for name, value, std in zip(self.names, self._from_fit_space(x), fit_std)])
        insensitive = np.zeros(len(self.names), dtype=bool)
        insensitive[moving] = ~cov.determined
        null_weight = np.full(len(self.names), np.nan)
        null_weight[moving] = cov.null_weight
        return {
            "relative_std": _jsonable(dict(zip(self.names, np.abs(std_iid / self._from_fit_space(x))))),
            "std_error": _jsonable(dict(zip(self.names, std_iid * inflation))),
            "std_error_iid": _jsonable(dict(zip(self.names, std_iid))),
            "std_inflation": _jsonable(inflation),
            "residual_lag1_autocorrelation": float(rho),
            "correlation": {name: _jsonable(dict(zip(self.names, row))) for name, row in zip(self.names, corr)},
            "insensitive": [name for name, flag in zip(self.names, insensitive) if flag],
            "null_space_weight": _jsonable(dict(zip(self.names, null_weight))),
            "jacobian_rank": cov.rank,
        }

    def stretch_residuals(self, frame: pd.DataFrame, *, segment_minutes: int = 1440) -> tuple[np.ndarray, np.ndarray]:
        """(rows, residuals [K]): the free-run stretches of :meth:`fit` on ``frame`` with the current
        unknowns, simulated - measured T_b of each predicted minute, and the row of ``frame`` it belongs to."""
        data = self._fit_data(frame)
        problem = _SegmentProblem(data, check_int("segment_minutes", segment_minutes, 2), self, self._reference())
        return problem.rows, problem.residuals(self._to_fit_space(self._fitted_values()))

    def bootstrap(self, frame: pd.DataFrame, *, n_resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                  refit: bool = False) -> dict[str, Any]:
        """Standard errors from a block bootstrap over days: ``n_resamples`` times, the days of ``frame``
        (calendar days of its ``time``, else blocks of 1440 rows) drawn with replacement (a day drawn k times
        weighs k), and the fit's determined unknowns (those with a standard error) fitted again on that
        resample, with the fit's stretches and loss; the others stay put.

        ``refit``: True refits each resample by least_squares from the fitted values (one fit each); False
        (the default, ~free) takes the Gauss-Newton step from them instead, with the Jacobian at the solution,
        which is the refit to first order (the refits start where the gradient of the whole data vanishes).
        ``frame`` must be the data :meth:`fit` was given. Returns ``{"std_error": name -> std [unit] (None
        for the unknowns not refitted), "n_resamples", "n_days", "seed", "refit"}``; same seed, same result.
        """
        report = self.fit_report
        if report is None or "segment_minutes" not in report:
            raise RuntimeError("bootstrap needs a fitted GreyBox: call fit() first")
        n_resamples = check_int("n_resamples", n_resamples, 2)
        data = self._fit_data(frame)
        problem = _SegmentProblem(data, report["segment_minutes"], self, self._reference())
        if data["n_rows"] != report["n_rows"] or problem.measured.size != report["n_residuals"]:
            raise ValueError(f"frame has {data['n_rows']} rows, the fit had {report['n_rows']}: give the fit's data")
        day_of_row = (pd.to_datetime(frame["time"]).dt.normalize().to_numpy() if "time" in frame.columns
                      else np.arange(len(frame)) // 1440)
        days, day = np.unique(day_of_row[problem.rows], return_inverse=True)
        refitted = np.array([report["std_error"][name] is not None for name in self.names])
        x_hat = self._to_fit_space(self._fitted_values())
        residual = problem.residuals(x_hat)
        loss_weight = robust_weights(residual, report["loss"], report["f_scale_k"])
        if not refit:
            jacobian = self._jacobian(problem, x_hat, refitted)
        rng = np.random.default_rng(seed)
        samples = np.empty((n_resamples, len(self.names)))
        for b in range(n_resamples):
            counts = np.bincount(rng.integers(0, len(days), len(days)), minlength=len(days))[day]
            x = x_hat.copy()
            if refit:
                x[refitted] = self._solve(problem, x_hat, refitted, report["loss"], report["f_scale_k"],
                                          weights=np.sqrt(counts), tolerance=BOOTSTRAP_TOLERANCE).x
            else:
                weight = np.sqrt(counts * loss_weight)
                x[refitted] -= np.linalg.lstsq(jacobian * weight[:, None], residual * weight, rcond=None)[0]
            samples[b] = self._from_fit_space(x)
        std = np.where(refitted, samples.std(axis=0, ddof=1), np.nan)
        return {"std_error": _jsonable(dict(zip(self.names, std))), "n_resamples": n_resamples, "n_days": len(days),
                "seed": seed, "refit": bool(refit)}

    def _reference(self) -> str | None:
        """The fit's last minute (ISO), the time the fouling is referred to; None before a fit on timed rows."""
        return (self.fit_report or {}).get("data_end")

    def _jacobian(self, problem: _SegmentProblem, x: np.ndarray, columns: np.ndarray) -> np.ndarray:
        """Forward-difference Jacobian of ``problem``'s residuals at ``x`` (fit space) in the unknowns ``columns``
        (least_squares' 2-point step), the others held."""
        step = np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(x[columns]))

        def residuals(x_columns: np.ndarray) -> np.ndarray:
            full = x.copy()
            full[columns] = x_columns
            return problem.residuals(full)

        return approx_fprime(x[columns], residuals, step)

    def _fit_data(self, frame: pd.DataFrame) -> dict[str, Any]:
        if not isinstance(frame, pd.DataFrame):
            raise TypeError(f"frame must be a pandas DataFrame, got {type(frame).__name__}")
        missing = [column for column in DATA_COLUMNS if column not in frame.columns]
        if missing:
            raise ValueError(f"frame is missing columns {missing}; found {list(frame.columns)}")
        n_rows = len(frame)
        if n_rows < MIN_FIT_ROWS:
            raise ValueError(f"frame has {n_rows} rows; the fit needs at least {MIN_FIT_ROWS} minutes")
        data: dict[str, Any] = {"n_rows": n_rows}
        for column in DATA_COLUMNS:
            values = frame[column].to_numpy(dtype=np.float64)
            finite = np.isfinite(values)
            if not finite.all():
                bad = int(np.argmin(finite))
                raise ValueError(f"frame[{column!r}] must be finite, got {values[bad]!r} at row {bad}")
            data[column] = np.ascontiguousarray(values)
        for column in ("fan1_kw", "fan2_kw"):
            if np.any(data[column] < 0):
                bad = int(np.argmax(data[column] < 0))
                raise ValueError(f"frame[{column!r}] must be >= 0 kW, got {data[column][bad]!r} at row {bad}")
        metadata = frame.attrs.get("metadata") or {}
        if "preset" in metadata and metadata["preset"] != self.preset.name:
            raise ValueError(f"frame.attrs['metadata']['preset'] is {metadata['preset']!r} but this GreyBox "
                             f"uses preset {self.preset.name!r}")
        if "dt_s" in metadata and float(metadata["dt_s"]) != DT_S:
            raise ValueError(f"frame.attrs['metadata']['dt_s'] must be {DT_S} s (minute rows), "
                             f"got {metadata['dt_s']!r}")
        data["first_time"] = data["last_time"] = data["time"] = None
        data["bounds"] = bounds = segment_bounds(frame)
        if (bounds[:, 1] - bounds[:, 0]).max() < MIN_FIT_ROWS:
            raise ValueError(f"frame has no segment of at least {MIN_FIT_ROWS} minutes to fit on: {describe(bounds)}")
        if "time" in frame.columns:
            times = pd.to_datetime(frame["time"]).to_numpy()
            steps = np.diff(times)
            wrong = steps != np.timedelta64(1, "m")
            wrong[bounds[1:, 0] - 1] = False  # a new segment may start after a gap
            if np.any(wrong):
                bad = int(np.argmax(wrong))
                raise ValueError(f"frame['time'] must advance by 1 minute per row within a segment; rows {bad} -> "
                                 f"{bad + 1} advance by {steps[bad]}")
            data["time"] = times.astype("datetime64[m]")
            data["first_time"] = str(np.datetime_as_string(times[0], unit="m"))
            data["last_time"] = str(np.datetime_as_string(times[-1], unit="m"))
        return data

    # ------------------------------------------------------------------ rollout
    def rollout(self, fan_power_kw: np.ndarray, weather: Weather, start: int | np.ndarray, horizon: int,
                history: np.ndarray, *, history_fan_power_kw: np.ndarray | None = None,
                process_heat_w: float | np.ndarray | None = None,
                history_process_heat_w: float | np.ndarray | None = None) -> np.ndarray:
        """Free-run prediction of T_b [°C] at the end of each of ``horizon`` minutes.

        Args:
            fan_power_kw: fans held during each predicted minute [kW], (horizon, 2) or (batch, horizon, 2).
            weather: the weather the minutes index into.
            start: weather minute index of the first predicted minute, int or (batch,) ints.
            horizon: number of predicted minutes.
            history: measured T_b [°C] at the ends of the K >= 1 minutes before ``start``, (K,) or
                (batch, K); the grey box starts from the last value.
            history_fan_power_kw: fans of the history minutes [kW], (K, 2) or (batch, K, 2);
                checked for the shared contract, not needed by the ODE.
            process_heat_w: Q_p [W]: None for the preset's, a scalar, or (horizon,) / (batch, horizon).
            history_process_heat_w: Q_p of the history minutes [W]; checked for the shared contract,
                not needed by the ODE.

        Unbatched arguments broadcast against batched ones
        (:func:`surrogates.models.rollout_inputs`).

        Returns:
            T_b [°C] (as the sensor logs it, through its lag when ``sensor_lag_min`` is an unknown), shape
            (horizon,) or (batch, horizon).
        """
        values = self._fitted_values()
        # the validation and broadcasting shared with the neural models, so the contract is one
        inputs = rollout_inputs(fan_power_kw, weather, start, horizon, history, history_fan_power_kw,
                                process_heat_w, history_process_heat_w=history_process_heat_w)
        k = inputs.history_minutes
        fan_w = np.ascontiguousarray(inputs.fan_power_kw[:, k:] * 1000.0)
        batch = fan_w.shape[0]
        if inputs.process_heat_w is None:
            heat = np.full((batch, horizon), self.preset.process_heat_w)
        else:
            heat = np.ascontiguousarray(inputs.process_heat_w, dtype=np.float64)
        out = np.empty((batch, horizon))
        scratch_heat = np.empty((batch, horizon))
        scratch_flow = np.empty((batch, horizon))
        # the air factor depends on the airflow model and density exponent only, not on the unknowns
        physics.simulate_batch(np.ascontiguousarray(inputs.history_c[:, -1]), fan_w,
                               inlet_air_table(weather, self.preset),
                               np.ascontiguousarray(weather.pressure_pa, dtype=np.float64),
                               np.ascontiguousarray(inputs.minute_index[:, k], dtype=np.int64), heat, DT_S,
                               physics.METHOD_RK4, self.params_vector(values)[None], out, scratch_heat, scratch_flow)
        out = self._seen(out, inputs.history_c[:, -1], values)
        return out[0] if inputs.single else out

    # ------------------------------------------------------------------ checkpoint
    def to_checkpoint(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """(tensors, JSON-able metadata) for surrogates.checkpoint; see :meth:`from_checkpoint`."""
        values = self._fitted_values()
        fields = {key: list(value) if isinstance(value, tuple) else value
                  for key, value in dataclasses.asdict(self.preset).items()}
        metadata = {
            "kind": "greybox",
            "version": CHECKPOINT_VERSION,
            "preset": self.preset.name,
            "preset_fields": fields,
            "parameter_names": list(self.names),
            "parameter_units": [PARAMETER_UNITS[name] for name in self.names],
            "fit_report": self.fit_report,
        }
        return {"parameters": torch.tensor(values, dtype=torch.float64)}, metadata

    @classmethod
    def from_checkpoint(cls, tensors: Mapping[str, torch.Tensor], metadata: Mapping[str, Any]) -> GreyBox:
        """Rebuild a GreyBox from :meth:`to_checkpoint`'s output; a mismatch is a ValueError naming the field."""
        if not isinstance(metadata, Mapping) or metadata.get("kind") != "greybox":
            kind = metadata.get("kind") if isinstance(metadata, Mapping) else metadata
            raise ValueError(f"checkpoint metadata['kind'] must be 'greybox', got {kind!r}")
        if metadata.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint metadata['version'] must be {CHECKPOINT_VERSION}, "
                             f"got {metadata.get('version')!r}")
        fields = metadata.get("preset_fields")
        if not isinstance(fields, Mapping):
            raise ValueError(f"checkpoint metadata['preset_fields'] must be a dict, got {type(fields).__name__}")
        try:
            preset = TowerPreset(**{key: tuple(value) if isinstance(value, list) else value
                                    for key, value in fields.items()})
        except TypeError as error:
            raise ValueError(f"checkpoint metadata['preset_fields'] does not describe a TowerPreset: {error}") from None
        if preset.name in PRESETS and PRESETS[preset.name] == preset:
            preset = PRESETS[preset.name]
        names = metadata.get("parameter_names")
        try:
            names = list(_checked_names(names if isinstance(names, list) else (), preset))
        except ValueError as error:
            raise ValueError(f"checkpoint metadata['parameter_names'] {metadata.get('parameter_names')!r}: "
                             f"{error}") from None
        tensor = tensors.get("parameters") if isinstance(tensors, Mapping) else None
        if not isinstance(tensor, torch.Tensor) or tuple(tensor.shape) != (len(names),):
            shape = tuple(tensor.shape) if isinstance(tensor, torch.Tensor) else type(tensor).__name__
            raise ValueError(f"checkpoint tensor 'parameters' must have shape ({len(names)},), got {shape}")
        model = cls(preset, parameters=dict(zip(names, tensor.detach().to(torch.float64).tolist())),
                    unknowns=tuple(names))
        model.fit_report = metadata.get("fit_report")
        if isinstance(model.fit_report, Mapping):
            model.cost = model.fit_report.get("cost")
            model.nfev = model.fit_report.get("nfev")
        return model


class _SegmentProblem:
    """Residuals simulated - measured over the segments of one dataset, for least_squares."""

    def __init__(self, data: dict[str, Any], segment_minutes: int, model: GreyBox, reference: str | None):
        # shooting segments inside each data segment (one for a frame without gaps), never across a gap
        bounds = data["bounds"]
        anchors = np.concatenate([np.arange(start, stop - 1, segment_minutes) for start, stop in bounds])
        self.n_segments = int(anchors.size)
        rows = anchors[:, None] + 1 + np.arange(segment_minutes)
        stops = bounds[segment_of(bounds, anchors), 1][:, None]
        self.mask = rows < stops
        # the last shooting segment of a data segment is padded with its final row; the padded minutes are masked out
        rows = np.minimum(rows, stops - 1)
        fans_w = np.stack([data["fan1_kw"], data["fan2_kw"]], axis=1) * 1000.0
        self.fan_w = np.ascontiguousarray(fans_w[rows])
        self.heat = np.ascontiguousarray(data[PROCESS_HEAT_COLUMN][rows])
        self.measured = data["basin_temp_noisy_c"][rows][self.mask]
        self.rows = rows[self.mask]
        """The data row of each residual."""
        self.temp0 = np.ascontiguousarray(data["basin_temp_noisy_c"][anchors])
        self.starts = np.ascontiguousarray(anchors + 1, dtype=np.int64)
        self.pressure = data["pressure_pa"]
        self.air_table = physics.inlet_air_table(data["dry_bulb_c"], data["hum_ratio"], self.pressure,
                                                 model.preset.as_vector())
        self.model = model
        self.age_periods = None
        """Per stretch, (reference - its first minute) in fouling periods, with ``fouling_per_30d`` an unknown."""
        if "fouling_per_30d" in model.names:
            if data["time"] is None:
                raise ValueError("the unknown fouling_per_30d needs the frame's 'time' column")
            if reference is None:
                raise RuntimeError("fouling_per_30d needs the fit's last minute: call fit() first")
            self.age_periods = (np.datetime64(reference, "m") - data["time"][anchors + 1]) / FOULING_PERIOD
            self._fouling = model.names.index("fouling_per_30d")
        shape = rows.shape
        self._out = np.empty(shape)
        self._scratch_heat = np.empty(shape)
        self._scratch_flow = np.empty(shape)

    def residuals(self, fit_values: np.ndarray) -> np.ndarray:
        """Simulated - measured T_b [K] of every predicted minute, for the unknowns in fit space (ln(value)
        for the log unknowns)."""
        values = self.model._from_fit_space(fit_values)
        params = self.model.params_vector(values)[None]
        if self.age_periods is not None:
            params = np.repeat(params, self.n_segments, axis=0)
            params[:, P_NTU_C] *= np.exp(values[self._fouling] * self.age_periods)
        physics.simulate_batch(self.temp0, self.fan_w, self.air_table, self.pressure, self.starts, self.heat, DT_S,
                               physics.METHOD_RK4, params, self._out, self._scratch_heat, self._scratch_flow)
        residual = self.model._seen(self._out, self.temp0, values)[self.mask] - self.measured
        residual[~np.isfinite(residual)] = _DIVERGED_RESIDUAL_K
        return residual

    def lag1_autocorrelation(self, residual: np.ndarray) -> float:
        """The lag-1 autocorrelation of :meth:`residuals`' output, over minute pairs of one shooting segment."""
        grid = np.zeros(self.mask.shape)
        grid[self.mask] = residual
        pairs = self.mask[:, 1:] & self.mask[:, :-1]
        products = (grid[:, 1:] * grid[:, :-1])[pairs]
        energy = float(np.sum(residual**2))
        return float(products.sum() * residual.size / (pairs.sum() * energy)) if energy > 0 and pairs.any() else 0.0
