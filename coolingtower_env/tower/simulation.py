"""Open-loop simulation of the truth tower over a fan-power sequence (numpy in, numpy out)."""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from coolingtower_env.tower import physics
from coolingtower_env.tower.presets import TowerPreset, get_preset


@functools.lru_cache(maxsize=8)
def inlet_air_table(weather, preset: TowerPreset) -> np.ndarray:
    """Per weather minute (air factor, inlet enthalpy [J/kg_da]), computed once per weather and preset."""
    table = physics.inlet_air_table(np.ascontiguousarray(weather.dry_bulb_c, dtype=np.float64),
                                    np.ascontiguousarray(weather.hum_ratio, dtype=np.float64),
                                    np.ascontiguousarray(weather.pressure_pa, dtype=np.float64),
                                    preset.as_vector())
    table.setflags(write=False)
    return table


class Trajectory(NamedTuple):
    """Per physics step: T_b at the step's end [°C], step-mean Q_t [W], dry-air flow [kg/s]."""

    basin_temp_c: np.ndarray
    heat_rejection_w: np.ndarray
    air_flow_kg_s: np.ndarray


def _finite_float_array(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if shape is not None:
        try:
            array = np.broadcast_to(array, shape)
        except ValueError:
            raise ValueError(f"{name} must broadcast to shape {shape}, got shape {np.shape(value)}") from None
    if not np.all(np.isfinite(array)):
        bad = np.flatnonzero(~np.isfinite(array.ravel()))[0]
        raise ValueError(f"{name} must be finite, got {array.ravel()[bad]!r} at flat index {bad}")
    return np.ascontiguousarray(array)


def simulate(fan_power_kw, weather, *, preset: str | TowerPreset = "paper", basin_temp0_c=None,
             start=0, dt_s: float = 60.0, method: str = "rk4", process_heat_w=None,
             return_details: bool = False) -> np.ndarray | Trajectory:
    """Integrate the basin temperature for a sequence of fan powers.

    Args:
        fan_power_kw: fan electric powers [kW], shape (n, 2) for one tower or
            (batch, n, 2); one row per physics step. Negative values are an error.
        weather: a :class:`coolingtower_env.Weather` (minute arrays).
        preset: preset name or :class:`TowerPreset`.
        basin_temp0_c: initial T_b [°C], scalar or (batch,); default: the steady state
            of the first step's weather at the first step's fan powers.
        start: minute index into ``weather`` of the first step, int or (batch,) ints;
            the weather wraps around its year.
        dt_s: physics step [s]; step k uses the weather of minute start + floor(k dt / 60).
        method: "rk4" (default) or "euler" (the authors' code).
        process_heat_w: process heat Q_p [W]: None for the preset's constant, a scalar,
            or one value per step, shape (n,) or (batch, n).
        return_details: also return step-mean Q_t and air flow as a :class:`Trajectory`.

    Returns:
        T_b at the end of each step [°C], shape (n,) or (batch, n), or a Trajectory.
    """
    tower = get_preset(preset)
    if method not in physics.METHODS:
        raise ValueError(f"method must be one of {sorted(physics.METHODS)}, got {method!r}")
    if not (np.isscalar(dt_s) and np.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be a positive finite number of seconds, got {dt_s!r}")
    fans = _finite_float_array("fan_power_kw", fan_power_kw)
    single = fans.ndim == 2
    if single:
        fans = fans[None]
    if fans.ndim != 3 or fans.shape[-1] != 2:
        raise ValueError(f"fan_power_kw must have shape (n, 2) or (batch, n, 2), got {np.shape(fan_power_kw)}")
    if np.any(fans < 0):
        raise ValueError(f"fan_power_kw must be >= 0, got minimum {fans.min()!r}")
    batch, n_steps, _ = fans.shape
    fan_w = np.ascontiguousarray(fans * 1000.0)

    starts = np.asarray(start)
    if not np.issubdtype(starts.dtype, np.integer):
        raise TypeError(f"start must be an int minute index (or ints per batch row), got {start!r}")
    starts = np.ascontiguousarray(np.broadcast_to(starts, (batch,)).astype(np.int64))
    n_minutes = len(weather.dry_bulb_c)
    if np.any(starts < 0) or np.any(starts >= n_minutes):
        raise ValueError(f"start must lie in [0, {n_minutes}) minutes of the weather, got {start!r}")

    heat = tower.process_heat_w if process_heat_w is None else process_heat_w
    heat = np.asarray(heat, dtype=np.float64)
    if single and heat.ndim == 1:
        heat = heat[None]
    heat = _finite_float_array("process_heat_w", heat, (batch, n_steps))

    params = tower.as_vector()
    dry_bulb, hum_ratio, pressure = (np.ascontiguousarray(weather.dry_bulb_c, dtype=np.float64),
                                     np.ascontiguousarray(weather.hum_ratio, dtype=np.float64),
                                     np.ascontiguousarray(weather.pressure_pa, dtype=np.float64))
    if basin_temp0_c is None:
        first = starts
        temp0 = physics.steady_basin_temp_batch(np.ascontiguousarray(fan_w[:, 0]), dry_bulb[first],
                                                hum_ratio[first], pressure[first],
                                                np.ascontiguousarray(heat[:, 0]), params)
    else:
        temp0 = _finite_float_array("basin_temp0_c", basin_temp0_c, (batch,))

    out_temp = np.empty((batch, n_steps))
    out_heat = np.empty((batch, n_steps))
    out_flow = np.empty((batch, n_steps))
    air_table = inlet_air_table(weather, tower)
    physics.simulate_batch(temp0, fan_w, air_table, pressure, starts, heat, float(dt_s),
                           physics.METHODS[method], params[None], out_temp, out_heat, out_flow)
    result = Trajectory(out_temp, out_heat, out_flow)
    if single:
        result = Trajectory(*(array[0] for array in result))
    return result if return_details else result.basin_temp_c
