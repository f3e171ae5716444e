"""The truth tower equations of :mod:`coolingtower_env.tower.physics` restated in torch.

The numba kernels of ``coolingtower_env`` are the one source of the equations (SPEC §2).
This module re-states them with torch operations so that the physics residual of the
physics-informed models, f = dT_b/dt - H(T_b, W; beta), can be back-propagated and so that a
model-predictive controller can take gradients through a rollout. ``tests/test_torch_physics.py``
checks every function against the numba path (float64: ~1e-12 relative).

Conventions: the functions are pure, broadcast over their tensor arguments and compute in the
dtype of the state (float32 or float64). ``params`` is the preset vector
``torch.as_tensor(TowerPreset.as_vector())``, indexed with the ``P_*`` names of
:mod:`coolingtower_env.tower.presets`; its two mode entries (airflow model, heat-rejection mode) pick a
Python branch and are never differentiated. Units: °C, Pa, kg/kg_da, J/kg_da, W, kg/s; fan powers
in W at the level of :func:`fan_term` (as the numba kernels) and in kW (the action unit) in
:func:`basin_temp_rate_k_s`, :func:`rk4_step` and :func:`simulate_torch`.

Precision: float64 agrees with the numba kernels to ~1e-12. In float32 the rate is good to
~1e-6 of the magnitude of the terms Q_p - Q_t subtracts (the saturation pressure is evaluated
in float64 for that), except that Braun's effectiveness, written as in the truth, cancels as
m* -> 1 (float32 error ~1e-7 / |1 - m*|).

Branches of the truth (ice/liquid saturation pressure, the natural-flow floor, the chord guard,
the m* = 1 limit of the effectiveness, and Merkel's safeguarded Newton steps, its plain-node limit
and its e-NTU fallback) are taken exactly as in the truth with
``torch.where``/``torch.maximum``; where an unselected branch could be non-finite its operand is
replaced by a safe value first, so gradients stay finite.
"""

from __future__ import annotations

import numpy as np
import torch

from coolingtower_env.tower import physics
from coolingtower_env.tower.presets import (
    AIRFLOW_FAN_LAW,
    HEAT_MERKEL,
    HEAT_SATURATED_HOT_WATER,
    P_AIRFLOW_MODEL,
    P_DENSITY_EXP,
    P_FAN2_FLOW_RATIO,
    P_FLOW_COEF,
    P_HEAT_MODE,
    P_LOAD_OFFSET_W,
    P_LOAD_SCALE,
    P_NATURAL_FLOW,
    P_NTU_C,
    P_NTU_N,
    P_RANGE,
    P_THERMAL_MASS,
    P_WATER_CP,
    P_WATER_FLOW,
)
from coolingtower_env.tower.psychrometrics import (
    DRY_AIR_GAS_CONSTANT_J_KG_K,
    MIN_HUM_RATIO,
    MOLAR_MASS_RATIO_WATER_AIR,
    TRIPLE_POINT_WATER_C,
    ZERO_CELSIUS_K,
)
from coolingtower_env.inputs.weather import Weather

__all__ = [
    "air_side", "basin_temp_rate_k_per_min", "basin_temp_rate_k_s", "cbrt", "dry_air_flow_kg_s", "fan_term",
    "heat_rejection_w", "hum_ratio_from_vapor_pressure", "inlet_air", "merkel_heat_w", "moist_air_density",
    "moist_air_enthalpy", "rk4_step", "rk4_step_at_air", "sat_air_enthalpy", "sat_hum_ratio", "sat_vapor_pressure_pa",
    "simulate_torch", "true_load_w", "weather_window",
]

# Coefficients that are literals inside the numba functions of coolingtower_env.tower.psychrometrics
# (sat_vapor_pressure_pa_scalar: Hyland-Wexler as in psychrolib; moist_air_enthalpy_scalar;
# moist_air_density_scalar) and coolingtower_env.tower.physics.heat_rejection_w. Restated once here;
# the equality tests against the numba path guard them.
_ICE_LN_PWS = (-5.6745359e03, 6.3925247, -9.677843e-03, 6.2215701e-07, 2.0747825e-09, -9.484024e-13, 4.1635019)
_LIQUID_LN_PWS = (-5.8002206e03, 1.3914993, -4.8640239e-02, 4.1764768e-05, -1.4452093e-08, 6.5459673)
_DRY_AIR_CP_KJ_KG_K = 1.006
_VAPOUR_CP_KJ_KG_K = 1.86
_VAPORISATION_KJ_KG = 2501.0
_DENSITY_VAPOUR_FACTOR = 1.607858
_NTU_FIRST_DROP_K = 3.0  # T_wo = T_wi - 3 K starts the c_s fixed point
_NTU_PASSES = 3
_CHORD_MIN_K = 1e-3  # the c_s chord guard
_UNIT_RATIO_TOL = 1e-6  # |1 - m*| below this: eps = NTU / (1 + NTU)

CBRT_GRAD_EPS_W = 1e-3
"""|P| [W] below which :func:`cbrt`'s derivative is held at its value at 1 mW (it is infinite at 0)."""


def sat_vapor_pressure_pa(temp_c: torch.Tensor) -> torch.Tensor:
    """Saturation vapour pressure [Pa]: Hyland-Wexler over ice at or below 0.01 °C, over liquid above.

    Evaluated in float64 and returned in the input's dtype: ln p_ws is a sum of terms up to ~40
    that cancel to ~8, which in float32 costs ~1e-5 relative, and the chord slopes and enthalpy
    differences downstream amplify that tenfold.
    """
    dtype = temp_c.dtype
    temp_c = temp_c.to(torch.float64)
    t = temp_c + ZERO_CELSIUS_K
    t2 = t * t
    t3 = t2 * t
    ln_t = torch.log(t)
    a = _ICE_LN_PWS
    ln_ice = a[0] / t + a[1] + a[2] * t + a[3] * t2 + a[4] * t3 + a[5] * (t2 * t2) + a[6] * ln_t
    b = _LIQUID_LN_PWS
    ln_liquid = b[0] / t + b[1] + b[2] * t + b[3] * t2 + b[4] * t3 + b[5] * ln_t
    # both logarithms are finite for t > 0, so the unselected one cannot poison the gradient
    return torch.exp(torch.where(temp_c <= TRIPLE_POINT_WATER_C, ln_ice, ln_liquid)).to(dtype)


def hum_ratio_from_vapor_pressure(vapor_pressure_pa: torch.Tensor, pressure_pa: torch.Tensor) -> torch.Tensor:
    """Humidity ratio [kg/kg_da] from vapour and total pressure [Pa], floored at psychrolib's 1e-7."""
    w = MOLAR_MASS_RATIO_WATER_AIR * vapor_pressure_pa / (pressure_pa - vapor_pressure_pa)
    return torch.clamp_min(w, MIN_HUM_RATIO)


def sat_hum_ratio(temp_c: torch.Tensor, pressure_pa: torch.Tensor) -> torch.Tensor:
    """Humidity ratio of saturated air [kg/kg_da] at temperature [°C] and pressure [Pa]."""
    return hum_ratio_from_vapor_pressure(sat_vapor_pressure_pa(temp_c), pressure_pa)


def moist_air_enthalpy(temp_c: torch.Tensor, hum_ratio: torch.Tensor) -> torch.Tensor:
    """Moist-air enthalpy [J/kg_da]: h = 1006 T + W (2 501 000 + 1860 T)."""
    w = torch.clamp_min(hum_ratio, MIN_HUM_RATIO)
    return (_DRY_AIR_CP_KJ_KG_K * temp_c + w * (_VAPORISATION_KJ_KG + _VAPOUR_CP_KJ_KG_K * temp_c)) * 1000.0


def sat_air_enthalpy(temp_c: torch.Tensor, pressure_pa: torch.Tensor) -> torch.Tensor:
    """Enthalpy of saturated air [J/kg_da] at temperature [°C] and pressure [Pa]."""
    return moist_air_enthalpy(temp_c, sat_hum_ratio(temp_c, pressure_pa))


def moist_air_density(temp_c: torch.Tensor, hum_ratio: torch.Tensor, pressure_pa: torch.Tensor) -> torch.Tensor:
    """Moist-air density [kg moist air / m³]."""
    w = torch.clamp_min(hum_ratio, MIN_HUM_RATIO)
    volume = DRY_AIR_GAS_CONSTANT_J_KG_K * (temp_c + ZERO_CELSIUS_K) * (1.0 + _DENSITY_VAPOUR_FACTOR * w) / pressure_pa
    return (1.0 + w) / volume


def inlet_air(dry_bulb_c: torch.Tensor, hum_ratio: torch.Tensor, pressure_pa: torch.Tensor,
              params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(air factor, inlet enthalpy [J/kg_da]) as :func:`coolingtower_env.tower.physics.inlet_air`.

    Dry-air flow = fan term x air factor; the factor is rho^(e/3) / (1 + W) for "fan_law"
    (e = ``params[P_DENSITY_EXP]``) and rho^(2/3) for "design_point".
    """
    density = moist_air_density(dry_bulb_c, hum_ratio, pressure_pa)
    if int(params[P_AIRFLOW_MODEL]) == AIRFLOW_FAN_LAW:
        factor = density ** (params[P_DENSITY_EXP] / 3.0) / (1.0 + hum_ratio)
    else:
        factor = density ** (2.0 / 3.0)
    return factor, moist_air_enthalpy(dry_bulb_c, hum_ratio)


class _Cbrt(torch.autograd.Function):
    """Real cube root whose derivative is capped near 0 (where the true one is infinite)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        ctx.save_for_backward(x)
        return torch.sign(x) * x.abs() ** (1.0 / 3.0)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:  # noqa: D102
        (x,) = ctx.saved_tensors
        return grad / (3.0 * torch.clamp_min(x.abs(), CBRT_GRAD_EPS_W) ** (2.0 / 3.0))


def cbrt(x: torch.Tensor) -> torch.Tensor:
    """Real cube root (value exact, 0 at 0) with d/dx held at 1/(3 eps^(2/3)) for |x| < eps = 1 mW.

    The truth's flow has an infinite slope at a fan power of 0 W; a large finite slope lets a
    gradient-based controller still see that switching a fan on pays.
    """
    return _Cbrt.apply(x)


def fan_term(fan1_w: torch.Tensor, fan2_w: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """The fans' part of the air flow, P_FLOW_COEF (P_1^(1/3) + r P_2^(1/3)), powers in W, r ``fan2_flow_ratio``."""
    return params[P_FLOW_COEF] * (cbrt(fan1_w) + params[P_FAN2_FLOW_RATIO] * cbrt(fan2_w))


def dry_air_flow_kg_s(fan_term_value: torch.Tensor, air_factor: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Dry-air mass flow [kg/s], floored at the free-convection flow (fans off), as the truth."""
    flow = fan_term_value * air_factor
    return torch.maximum(flow, params[P_NATURAL_FLOW].to(flow.dtype))


def _effectiveness(ntu: torch.Tensor, capacity_ratio: torch.Tensor) -> torch.Tensor:
    """Counter-flow effectiveness eps(NTU, m*), its limit NTU/(1 + NTU) when |1 - m*| < 1e-6."""
    unit = (1.0 - capacity_ratio).abs() < _UNIT_RATIO_TOL
    # the general formula is 0/0 at m* = 1: feed it a harmless m* there (the where picks the limit)
    safe_ratio = torch.where(unit, torch.zeros_like(capacity_ratio), capacity_ratio)
    decay = torch.exp(-ntu * (1.0 - safe_ratio))
    return torch.where(unit, ntu / (1.0 + ntu), (1.0 - decay) / (1.0 - safe_ratio * decay))


def heat_rejection_w(basin_temp_c: torch.Tensor, air_flow_kg_s: torch.Tensor, air_enthalpy_j_kg: torch.Tensor,
                     pressure_pa: torch.Tensor, process_heat_w: torch.Tensor,
                     params: torch.Tensor) -> torch.Tensor:
    """Heat Q_t [W] the air takes from the water, as :func:`coolingtower_env.tower.physics.heat_rejection_w`.

    "saturated_hot_water": m_a (h_sat(T_b + range) - h_in). "effectiveness_ntu": Braun's
    effectiveness with c_s from three fixed-point passes from T_wo = T_wi - 3 K, the chord
    kept >= 1e-3 K and eps = NTU/(1 + NTU) when |1 - m*| < 1e-6. "merkel": :func:`merkel_heat_w`.
    """
    if int(params[P_HEAT_MODE]) == HEAT_SATURATED_HOT_WATER:
        leaving = sat_air_enthalpy(basin_temp_c + params[P_RANGE], pressure_pa)
        return air_flow_kg_s * (leaving - air_enthalpy_j_kg)
    water_capacity_w_k = params[P_WATER_FLOW] * params[P_WATER_CP]
    water_in_c = basin_temp_c + process_heat_w / water_capacity_w_k
    sat_in = sat_air_enthalpy(water_in_c, pressure_pa)
    ntu = params[P_NTU_C] * (params[P_WATER_FLOW] / air_flow_kg_s) ** (1.0 + params[P_NTU_N])
    heat_w = _effectiveness_heat_w(water_in_c, sat_in, ntu, air_flow_kg_s, air_enthalpy_j_kg, pressure_pa,
                                   water_capacity_w_k)
    if int(params[P_HEAT_MODE]) == HEAT_MERKEL:
        return merkel_heat_w(water_in_c, sat_in, ntu, heat_w, air_flow_kg_s, air_enthalpy_j_kg, pressure_pa, params)
    return heat_w


def _effectiveness_heat_w(water_in_c: torch.Tensor, sat_in: torch.Tensor, ntu: torch.Tensor,
                          air_flow_kg_s: torch.Tensor, air_enthalpy_j_kg: torch.Tensor, pressure_pa: torch.Tensor,
                          water_capacity_w_k: torch.Tensor) -> torch.Tensor:
    """Braun's e-NTU Q_t [W], as the truth's ``_effectiveness_heat_w``."""
    water_out_c = water_in_c - _NTU_FIRST_DROP_K
    for _ in range(_NTU_PASSES):
        drop_k = water_in_c - water_out_c
        # the truth replaces any |drop| < 1e-3 (either sign) by +1e-3
        drop_k = torch.where(drop_k.abs() < _CHORD_MIN_K, torch.full_like(drop_k, _CHORD_MIN_K), drop_k)
        slope = (sat_in - sat_air_enthalpy(water_in_c - drop_k, pressure_pa)) / drop_k
        capacity_ratio = air_flow_kg_s * slope / water_capacity_w_k
        heat_w = _effectiveness(ntu, capacity_ratio) * air_flow_kg_s * (sat_in - air_enthalpy_j_kg)
        water_out_c = water_in_c - heat_w / water_capacity_w_k
    return heat_w


def _merkel_residual(range_k: torch.Tensor, water_in_c: torch.Tensor, potential_j_kg: torch.Tensor,
                     merkel_number: torch.Tensor, air_line_slope: torch.Tensor, air_enthalpy_j_kg: torch.Tensor,
                     pressure_pa: torch.Tensor, water_cp: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(Merkel integral - Me, its derivative w.r.t. the range, driving force positive), as
    :func:`coolingtower_env.tower.physics.merkel_residual`; where the force is not positive the first two are
    finite stand-ins (the caller masks them), so that gradients stay finite."""
    water_out_c = water_in_c - range_k
    force_out = sat_air_enthalpy(water_out_c, pressure_pa) - air_enthalpy_j_kg
    force_in = potential_j_kg - air_line_slope * range_k
    feasible = (force_out > 0.0) & (force_in > 0.0)
    one = torch.ones_like(force_out)
    force_out = torch.where(feasible, force_out, one)
    log_ratio = torch.log(torch.where(feasible, force_in, one) / force_out)
    plain = log_ratio.abs() < physics.MERKEL_PLAIN_LOG_RATIO
    log_ratio = torch.where(plain, one, log_ratio)  # the map's 0/0 at L = 0 never reaches the graph
    spread = torch.expm1(log_ratio)
    # the nodes on a last axis: one evaluation of h_sat for all of them (the truth loops and sums in node order)
    fraction = torch.as_tensor(physics.MERKEL_NODE_FRACTIONS, dtype=force_out.dtype, device=force_out.device)
    node_weight = torch.as_tensor(physics.MERKEL_NODE_WEIGHTS, dtype=force_out.dtype, device=force_out.device)
    node_plain, node_log_ratio = plain[..., None], log_ratio[..., None]
    partial = torch.expm1(fraction * node_log_ratio)
    position = torch.where(node_plain, fraction, partial / spread[..., None])
    stretch = torch.where(node_plain, torch.ones_like(position), 1.0 + partial)
    offset_k = range_k[..., None] * position
    force = (sat_air_enthalpy(water_out_c[..., None] + offset_k, pressure_pa[..., None]) - air_enthalpy_j_kg[..., None]
             - air_line_slope[..., None] * offset_k)
    positive = force > 0.0
    feasible = feasible & positive.all(dim=-1)
    force = torch.where(positive, force, torch.ones_like(force))
    weight = node_weight * stretch / force
    inverse_sum, inverse_square_sum = weight.sum(dim=-1), (weight / force).sum(dim=-1)
    jacobian = water_cp * range_k * torch.where(plain, one, log_ratio / spread)
    return (jacobian * inverse_sum - merkel_number,
            water_cp / force_out + air_line_slope * jacobian * inverse_square_sum, feasible)


def merkel_heat_w(water_in_c: torch.Tensor, sat_in: torch.Tensor, ntu: torch.Tensor, start_heat_w: torch.Tensor,
                  air_flow_kg_s: torch.Tensor, air_enthalpy_j_kg: torch.Tensor, pressure_pa: torch.Tensor,
                  params: torch.Tensor) -> torch.Tensor:
    """Merkel Q_t [W] from the e-NTU heat ``start_heat_w`` [W], as :func:`coolingtower_env.tower.physics.merkel_heat_w`:
    the same :data:`~coolingtower_env.tower.physics.MERKEL_ITERATIONS` safeguarded Newton steps, branch by branch
    with ``torch.where``; the e-NTU value where h_in >= h_sat(T_wi)."""
    potential = sat_in - air_enthalpy_j_kg
    cools = potential > 0.0
    potential = torch.where(cools, potential, torch.ones_like(potential))
    water_cp = params[P_WATER_CP]
    water_capacity_w_k = params[P_WATER_FLOW] * water_cp
    air_line_slope = water_capacity_w_k / air_flow_kg_s
    merkel_number = ntu * air_flow_kg_s / params[P_WATER_FLOW]
    low, high = torch.zeros_like(potential), potential / air_line_slope
    range_k = start_heat_w / water_capacity_w_k
    range_k = torch.where((low < range_k) & (range_k < high), range_k, 0.5 * (low + high))
    for _ in range(physics.MERKEL_ITERATIONS):
        value, slope, feasible = _merkel_residual(range_k, water_in_c, potential, merkel_number, air_line_slope,
                                                  air_enthalpy_j_kg, pressure_pa, water_cp)
        below = feasible & (value < 0.0)
        low, high = torch.where(below, range_k, low), torch.where(below, high, range_k)
        step = range_k - value / slope
        range_k = torch.where(feasible & (low <= step) & (step <= high), step, 0.5 * (low + high))
    return torch.where(cools, water_capacity_w_k * range_k, start_heat_w)


def air_side(fan1_kw: torch.Tensor, fan2_kw: torch.Tensor, dry_bulb_c: torch.Tensor, hum_ratio: torch.Tensor,
             pressure_pa: torch.Tensor, params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(dry-air flow [kg/s], inlet enthalpy [J/kg_da]) for fans in kW (x 1000 as simulate does).

    They do not depend on T_b, so a caller that steps many T_b through the same minutes (the
    physics residual of training) computes them once and uses :func:`rk4_step_at_air`.
    """
    factor, enthalpy = inlet_air(dry_bulb_c, hum_ratio, pressure_pa, params)
    flow = dry_air_flow_kg_s(fan_term(fan1_kw * 1000.0, fan2_kw * 1000.0, params), factor, params)
    return flow, enthalpy


def _params_like(params: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    params = torch.as_tensor(params)
    if params.ndim != 1:
        raise ValueError("params must be the 1-D preset vector (TowerPreset.as_vector()), "
                         f"got shape {tuple(params.shape)}")
    return params.to(dtype=state.dtype, device=state.device)


def true_load_w(process_heat_w: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Q_p [W] the water takes for a load as given: max(s Q + b, 0) (:func:`coolingtower_env.tower.physics.true_load_w`)."""
    return torch.clamp(params[P_LOAD_SCALE] * process_heat_w + params[P_LOAD_OFFSET_W], min=0.0)


def basin_temp_rate_k_s(basin_temp_c: torch.Tensor, fan1_kw: torch.Tensor, fan2_kw: torch.Tensor,
                        dry_bulb_c: torch.Tensor, hum_ratio: torch.Tensor, pressure_pa: torch.Tensor,
                        process_heat_w: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """dT_b/dt [K/s], the ODE right-hand side (Q_p - Q_t) / C, with the fan powers in kW.

    Equals :func:`coolingtower_env.tower.physics.basin_temp_rate_k_s`, which takes the fans in W.
    Computed in the dtype of ``basin_temp_c``.
    """
    params = _params_like(params, basin_temp_c)
    process_heat_w = true_load_w(process_heat_w, params)
    flow, enthalpy = air_side(fan1_kw, fan2_kw, dry_bulb_c, hum_ratio, pressure_pa, params)
    heat = heat_rejection_w(basin_temp_c, flow, enthalpy, pressure_pa, process_heat_w, params)
    return (process_heat_w - heat) / params[P_THERMAL_MASS]


def basin_temp_rate_k_per_min(basin_temp_c: torch.Tensor, fan1_kw: torch.Tensor, fan2_kw: torch.Tensor,
                              dry_bulb_c: torch.Tensor, hum_ratio: torch.Tensor, pressure_pa: torch.Tensor,
                              process_heat_w: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """dT_b/dt [K/min] = 60 x :func:`basin_temp_rate_k_s`: the unit of the models' minute grid.

    The physics-informed residual compares the models' one-minute differences of T_b (K/min)
    with H; the authors' published PhyLSTM code compared them with the K/s right-hand side, a
    factor-60 mismatch that this function exists to avoid.
    """
    return 60.0 * basin_temp_rate_k_s(basin_temp_c, fan1_kw, fan2_kw, dry_bulb_c, hum_ratio, pressure_pa,
                                      process_heat_w, params)


def rk4_step(basin_temp_c: torch.Tensor, fan1_kw: torch.Tensor, fan2_kw: torch.Tensor, dry_bulb_c: torch.Tensor,
             hum_ratio: torch.Tensor, pressure_pa: torch.Tensor, process_heat_w: torch.Tensor, dt_s: float,
             params: torch.Tensor) -> torch.Tensor:
    """T_b [°C] after one classic RK4 step of ``dt_s`` seconds, inputs held (physics.physics_step, "rk4")."""
    params = _params_like(params, basin_temp_c)
    flow, enthalpy = air_side(fan1_kw, fan2_kw, dry_bulb_c, hum_ratio, pressure_pa, params)
    return rk4_step_at_air(basin_temp_c, flow, enthalpy, pressure_pa, process_heat_w, dt_s, params)


def rk4_step_at_air(basin_temp_c: torch.Tensor, flow: torch.Tensor, enthalpy: torch.Tensor, pressure_pa: torch.Tensor,
                    process_heat_w: torch.Tensor, dt_s: float, params: torch.Tensor) -> torch.Tensor:
    """The RK4 step of physics.physics_step for a given dry-air flow [kg/s] and inlet enthalpy [J/kg_da].

    On CPU in "saturated_hot_water" mode with only T_b needing a gradient (the physics residual
    of training), the numba kernel :func:`coolingtower_env.tower.physics.rk4_step_and_slope` gives the
    step and dT_new/dT_b in one pass (:class:`_CompiledRk4Step`), instead of ~150 float64 ops
    recorded for autograd; otherwise autograd differentiates the torch stages.
    """
    others_need_grad = any(t.requires_grad for t in (flow, enthalpy, pressure_pa, process_heat_w, params))
    if (basin_temp_c.requires_grad and torch.is_grad_enabled() and not others_need_grad
            and basin_temp_c.device.type == "cpu" and basin_temp_c.dtype == torch.float64
            and int(params[P_HEAT_MODE]) == HEAT_SATURATED_HOT_WATER):
        return _CompiledRk4Step.apply(basin_temp_c, flow, enthalpy, pressure_pa, process_heat_w, dt_s, params)
    return _rk4_stages(basin_temp_c, flow, enthalpy, pressure_pa, process_heat_w, dt_s, params)


class _CompiledRk4Step(torch.autograd.Function):
    """:func:`_rk4_stages` by the truth's numba kernel, with the gradient w.r.t. T_b only."""

    @staticmethod
    def forward(ctx, basin_temp_c, flow, enthalpy, pressure_pa, process_heat_w, dt_s, params):  # noqa: D102
        arrays = [torch.broadcast_to(t, basin_temp_c.shape).contiguous().reshape(-1).numpy()
                  for t in (basin_temp_c.detach(), flow, enthalpy, pressure_pa, process_heat_w)]
        temp, slope = np.empty_like(arrays[0]), np.empty_like(arrays[0])
        physics.rk4_step_and_slope_array(*arrays, float(dt_s), params.numpy(), temp, slope)
        ctx.save_for_backward(torch.from_numpy(slope).view(basin_temp_c.shape))
        return torch.from_numpy(temp).view(basin_temp_c.shape)

    @staticmethod
    def backward(ctx, grad):  # noqa: D102
        (slope,) = ctx.saved_tensors
        return grad * slope, None, None, None, None, None, None


def _rk4_stages(basin_temp_c: torch.Tensor, flow: torch.Tensor, enthalpy: torch.Tensor, pressure_pa: torch.Tensor,
                process_heat_w: torch.Tensor, dt_s: float, params: torch.Tensor) -> torch.Tensor:
    process_heat_w = true_load_w(process_heat_w, params)
    inv_mass = 1.0 / params[P_THERMAL_MASS]

    def heat(temp_c: torch.Tensor) -> torch.Tensor:
        return heat_rejection_w(temp_c, flow, enthalpy, pressure_pa, process_heat_w, params)

    half = 0.5 * dt_s
    # the same association as the numba step, so float64 results agree to rounding
    q1 = heat(basin_temp_c)
    q2 = heat(basin_temp_c + half * (process_heat_w - q1) * inv_mass)
    q3 = heat(basin_temp_c + half * (process_heat_w - q2) * inv_mass)
    q4 = heat(basin_temp_c + dt_s * (process_heat_w - q3) * inv_mass)
    mean_heat_w = (q1 + 2.0 * q2 + 2.0 * q3 + q4) / 6.0
    return basin_temp_c + dt_s * (process_heat_w - mean_heat_w) * inv_mass


def _at_step(value: torch.Tensor, k: int) -> torch.Tensor:
    return value if value.ndim == 0 else value[..., k]


def simulate_torch(basin_temp0_c: torch.Tensor, fan_power_kw: torch.Tensor, dry_bulb_c: torch.Tensor,
                   hum_ratio: torch.Tensor, pressure_pa: torch.Tensor, process_heat_w: torch.Tensor,
                   params: torch.Tensor, dt_s: float = 60.0) -> torch.Tensor:
    """Roll :func:`rk4_step` over a horizon: T_b [°C] at the end of each step, shape (..., n).

    Args:
        basin_temp0_c: T_b before the first step [°C], shape () or (batch,).
        fan_power_kw: fans held during each step [kW], shape (n, 2) or (batch, n, 2).
        dry_bulb_c, hum_ratio, pressure_pa: weather of each step, shape (n,) or (batch, n)
            (e.g. from :func:`weather_window`).
        process_heat_w: Q_p [W], a 0-d tensor or one value per step, (n,) or (batch, n).
        params: the preset vector.
        dt_s: step [s].

    Equals :func:`coolingtower_env.simulate` (method "rk4") given the same weather minutes.
    """
    if fan_power_kw.ndim not in (2, 3) or fan_power_kw.shape[-1] != 2:
        raise ValueError(f"fan_power_kw must have shape (n, 2) or (batch, n, 2), got {tuple(fan_power_kw.shape)}")
    n_steps = fan_power_kw.shape[-2]
    for name, value in (("dry_bulb_c", dry_bulb_c), ("hum_ratio", hum_ratio), ("pressure_pa", pressure_pa),
                        ("process_heat_w", process_heat_w)):
        if value.ndim > 0 and value.shape[-1] != n_steps:
            raise ValueError(f"{name} must have {n_steps} steps on its last axis, got shape {tuple(value.shape)}")
    params = _params_like(params, basin_temp0_c)
    # the air side does not depend on T_b: one vectorised evaluation for the whole horizon
    flow, enthalpy = air_side(fan_power_kw[..., 0], fan_power_kw[..., 1], dry_bulb_c, hum_ratio, pressure_pa, params)
    temp = basin_temp0_c
    out = []
    for k in range(n_steps):
        temp = rk4_step_at_air(temp, flow[..., k], _at_step(enthalpy, k), _at_step(pressure_pa, k),
                           _at_step(process_heat_w, k), dt_s, params)
        out.append(temp)
    return torch.stack(out, dim=-1)


def weather_window(weather: Weather, start: int | np.ndarray, n_steps: int, *, dt_s: float = 60.0,
                   dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(dry bulb [°C], humidity ratio, pressure [Pa]) of each step as tensors, shape (n,) or (batch, n).

    Step k uses weather minute start + floor(k dt / 60), wrapped around the weather year, as the
    numba simulators do.
    """
    starts = np.asarray(start)
    if not np.issubdtype(starts.dtype, np.integer):
        raise TypeError(f"start must be an int minute index (or ints per batch row), got {start!r}")
    n_minutes = len(weather)
    if np.any(starts < 0) or np.any(starts >= n_minutes):
        raise ValueError(f"start must lie in [0, {n_minutes}) minutes of the weather, got {start!r}")
    offsets = np.array([int(k * dt_s / 60.0) for k in range(n_steps)], dtype=np.int64)
    minutes = (starts[..., None] + offsets) % n_minutes
    return tuple(torch.as_tensor(getattr(weather, name)[minutes], dtype=dtype)
                 for name in ("dry_bulb_c", "hum_ratio", "pressure_pa"))
