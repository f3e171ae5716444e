"""Tower physics as pure compiled functions: ODE right-hand side, integrators, simulators.

State: basin water temperature T_b [°C]. Per physics step the fans, the weather and
the process heat are held constant. All functions take the preset as the float64
vector of :meth:`coolingtower_env.tower.presets.TowerPreset.as_vector` and are the only
implementation of the tower equations: the scalar env, the vector env (``prange``
over sub-envs of the same scalar code), data generation and the baselines call them.

    C dT_b/dt = Q_p - Q_t(T_b, m_a, air),   C = rho_w V_w c_w           (SPEC §2)

Q_p is the process heat the water takes: for a load Q given to a step (a log's, a profile's), Q_p = max(s Q + b,
0) with the preset's load meter ``load_scale`` s and ``load_offset_w`` b (:func:`true_load_w`; 1 and 0 but for a
calibration's ``--fit-load``). The step functions apply it once, at their entry; every other function here
takes the true Q_p.

Heat rejection Q_t, by the preset's ``heat_rejection`` (:func:`heat_rejection_w`; the air enters with
h_in = h(T_db, W), the water at T_wi = T_b + Q_p / (m_w c_w) in the NTU modes):

- "saturated_hot_water": the air leaves saturated at T_b + range: Q_t = m_a (h_sat(T_b + range, p) - h_in).
- "effectiveness_ntu" (Braun, Klein & Mitchell 1989): NTU = c (m_w/m_a)^(1+n); c_s the chord slope of h_sat
  between T_wo and T_wi (three fixed-point passes from T_wo = T_wi - 3 K), m* = m_a c_s / (m_w c_w),
  eps = (1 - exp(-NTU (1 - m*))) / (1 - m* exp(-NTU (1 - m*))), Q_t = eps m_a (h_sat(T_wi) - h_in).
- "merkel" (the counterflow fill of Merkel 1925, as EnergyPlus's variable-speed Merkel tower and Modelica
  Buildings): Lewis factor 1, no evaporation loss in the water balance, the air's state its enthalpy h_a.
  Along the fill m_w c_w dT_w = h_d a dV (h_sat(T_w, p) - h_a) and m_a dh_a = m_w c_w dT_w, so
  h_a(T) = h_in + (m_w c_w / m_a)(T - T_wo) and T_wo solves
      Me = integral from T_wo to T_wi of c_w dT / (h_sat(T, p) - h_a(T)),   Me = NTU m_a / m_w = c (m_w/m_a)^n
  (the fill correlation KaV/L = c (L/G)^n, the preset's ntu_c and ntu_n); Q_t = m_w c_w (T_wi - T_wo).
  Numerics (:func:`merkel_heat_w`): the integral by :data:`MERKEL_NODES`-point Gauss-Legendre over
  [T_wo, T_wi] in the variable ln D_lin(T), D_lin the chord of the driving force (:func:`merkel_residual`: the
  nodes crowd where the driving force is smallest, so a pinch at either end costs no accuracy); the range
  r = T_wi - T_wo by :data:`MERKEL_ITERATIONS` safeguarded Newton steps from the e-NTU range, inside the
  bracket (0, (h_sat(T_wi) - h_in) m_a / (m_w c_w)) (the air leaving saturated at T_wi) narrowed by each
  step's sign, a range where the driving force h_sat - h_a is not positive at T_wo, T_wi or a node counting
  as beyond the root, a step leaving the bracket replaced by its midpoint. Where the fill's water crosses
  0.01 °C, h_sat's switch from liquid to ice is a kink inside the integral that the nodes do not see (~1e-5
  relative there). When h_in >= h_sat(T_wi) no range cools the water: Q_t is then the e-NTU value (<= 0),
  which like Merkel's tends to 0 as h_in -> h_sat(T_wi), so Q_t is continuous there.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from coolingtower_env.tower import psychrometrics as psy
from coolingtower_env.tower.presets import (
    AIRFLOW_FAN_LAW,
    HEAT_MERKEL,
    HEAT_SATURATED_HOT_WATER,
    P_AIRFLOW_MODEL,
    P_DENSITY_EXP,
    P_FAN2_FLOW_RATIO,
    P_FLOW_COEF,
    P_HEAT_MODE,
    P_NATURAL_FLOW,
    P_LOAD_OFFSET_W,
    P_LOAD_SCALE,
    P_NTU_C,
    P_NTU_N,
    P_RANGE,
    P_THERMAL_MASS,
    P_WATER_CP,
    P_WATER_FLOW,
)

METHOD_RK4 = 0
METHOD_EULER = 1
METHODS = {"rk4": METHOD_RK4, "euler": METHOD_EULER}

_jit = numba.njit(cache=True, nogil=True)

MERKEL_NODES = 6
"""Gauss-Legendre order of the Merkel integral (in ln of the driving force's chord): Q_t within 7e-9 relative (median
2e-14) of scipy.integrate.quad's and brentq's at 145 random operating points of two towers and three (c, n), water
above 0.01 °C (with 4 nodes 8e-7, with 8 nodes 1e-12 at 1.3 x the cost); tests/test_merkel.py checks 1e-6."""
MERKEL_ITERATIONS = 5
"""Safeguarded Newton steps on the Merkel range from the e-NTU start (a fixed count: the numba and torch paths
take the same steps). The start lies within ~5 % of the root: 3 steps leave 3e-7 relative, 4 steps 1e-9 (the
quadrature's), one more is margin for a start the safeguard bisects."""
_LEGENDRE_X, _LEGENDRE_W = np.polynomial.legendre.leggauss(MERKEL_NODES)
MERKEL_NODE_FRACTIONS = (1.0 + _LEGENDRE_X) / 2.0
"""The Legendre nodes x_k on [-1, 1] mapped to u_k = (1 + x_k) / 2 on [0, 1]."""
MERKEL_NODE_WEIGHTS = _LEGENDRE_W / 2.0
"""Weights on [0, 1]: the integral of g over [0, 1] is sum_k w_k g(u_k)."""
MERKEL_PLAIN_LOG_RATIO = 1e-12
"""|ln(D(T_wi) / D(T_wo))| below which the Merkel integral takes the plain nodes (the log map's limit, 0/0 at 0)."""


@_jit
def inlet_air(dry_bulb_c: float, hum_ratio: float, pressure_pa: float, params: np.ndarray) -> tuple[float, float]:
    """(air factor, enthalpy [J/kg_da]) of the inlet air; flow = fan term x air factor.

    "fan_law": per fan the moist-air flow is (2 eta A_fr² P rho^e / K)^(1/3) (e = 2 gives
    rho V with V = (2 eta A_fr² P / (K rho))^(1/3)); dividing by (1 + W) gives dry air, so the
    air factor is rho^(e/3) / (1 + W). "design_point": per fan m_des/n (P/P_des)^(1/3)
    (rho/rho_des)^(2/3) of dry air, so the air factor is rho^(2/3). The factor depends on the
    weather only, so the simulators tabulate it once per weather minute.
    """
    density = psy.moist_air_density_scalar(dry_bulb_c, hum_ratio, pressure_pa)
    if params[P_AIRFLOW_MODEL] == AIRFLOW_FAN_LAW:
        factor = density ** (params[P_DENSITY_EXP] / 3.0) / (1.0 + hum_ratio)
    else:
        factor = density ** (2.0 / 3.0)
    return factor, psy.moist_air_enthalpy_scalar(dry_bulb_c, hum_ratio)


@_jit
def fan_term(fan1_w: float, fan2_w: float, params: np.ndarray) -> float:
    """The fans' part of the air flow, P_FLOW_COEF (P_1^(1/3) + r P_2^(1/3)) for powers in W, r the preset's
    ``fan2_flow_ratio`` (1: identical cells)."""
    return params[P_FLOW_COEF] * (np.cbrt(fan1_w) + params[P_FAN2_FLOW_RATIO] * np.cbrt(fan2_w))


@_jit
def dry_air_flow_kg_s(fan_term_value: float, air_factor: float, params: np.ndarray) -> float:
    """Dry-air mass flow [kg/s], floored at the free-convection flow (fans off)."""
    return max(fan_term_value * air_factor, params[P_NATURAL_FLOW])


@numba.njit(cache=True, nogil=True, parallel=True)
def inlet_air_table(dry_bulb_c: np.ndarray, hum_ratio: np.ndarray, pressure_pa: np.ndarray,
                    params: np.ndarray) -> np.ndarray:
    """:func:`inlet_air` for every weather minute: shape (n, 2), columns (air factor, enthalpy)."""
    table = np.empty((dry_bulb_c.shape[0], 2))
    for m in numba.prange(dry_bulb_c.shape[0]):
        factor, enthalpy = inlet_air(dry_bulb_c[m], hum_ratio[m], pressure_pa[m], params)
        table[m, 0] = factor
        table[m, 1] = enthalpy
    return table


@_jit
def heat_rejection_w(basin_temp_c: float, air_flow_kg_s: float, air_enthalpy_j_kg: float,
                     pressure_pa: float, process_heat_w: float, params: np.ndarray) -> float:
    """Heat Q_t [W] the air takes from the water (negative when hot humid air warms cold water).

    "saturated_hot_water": air leaves saturated at the hot-water temperature T_b + range.
    "effectiveness_ntu": Braun's effectiveness with the saturation-enthalpy slope c_s found
    by three fixed-point passes from T_wo = T_wi - 3 K. "merkel": the Merkel integral solved for
    T_wo (:func:`merkel_heat_w`), from the e-NTU value.
    """
    if params[P_HEAT_MODE] == HEAT_SATURATED_HOT_WATER:
        leaving = psy.sat_air_enthalpy_scalar(basin_temp_c + params[P_RANGE], pressure_pa)
        return air_flow_kg_s * (leaving - air_enthalpy_j_kg)
    water_capacity_w_k = params[P_WATER_FLOW] * params[P_WATER_CP]
    water_in_c = basin_temp_c + process_heat_w / water_capacity_w_k
    sat_in = psy.sat_air_enthalpy_scalar(water_in_c, pressure_pa)
    ntu = params[P_NTU_C] * (params[P_WATER_FLOW] / air_flow_kg_s) ** (1.0 + params[P_NTU_N])
    heat_w = _effectiveness_heat_w(water_in_c, sat_in, ntu, air_flow_kg_s, air_enthalpy_j_kg, pressure_pa,
                                   water_capacity_w_k)
    if params[P_HEAT_MODE] == HEAT_MERKEL:
        return merkel_heat_w(water_in_c, sat_in, ntu, heat_w, air_flow_kg_s, air_enthalpy_j_kg, pressure_pa,
                             params)
    return heat_w


@_jit
def _effectiveness_heat_w(water_in_c: float, sat_in: float, ntu: float, air_flow_kg_s: float,
                          air_enthalpy_j_kg: float, pressure_pa: float, water_capacity_w_k: float) -> float:
    """Braun's e-NTU Q_t [W] for hot water at ``water_in_c`` [°C] with h_sat there ``sat_in`` [J/kg_da]."""
    water_out_c = water_in_c - 3.0
    heat_w = 0.0
    for _ in range(3):
        drop_k = water_in_c - water_out_c
        if abs(drop_k) < 1e-3:  # c_s is a chord slope: keep the chord finite
            drop_k = 1e-3
        slope = (sat_in - psy.sat_air_enthalpy_scalar(water_in_c - drop_k, pressure_pa)) / drop_k
        capacity_ratio = air_flow_kg_s * slope / water_capacity_w_k
        if abs(1.0 - capacity_ratio) < 1e-6:
            effectiveness = ntu / (1.0 + ntu)
        else:
            decay = math.exp(-ntu * (1.0 - capacity_ratio))
            effectiveness = (1.0 - decay) / (1.0 - capacity_ratio * decay)
        heat_w = effectiveness * air_flow_kg_s * (sat_in - air_enthalpy_j_kg)
        water_out_c = water_in_c - heat_w / water_capacity_w_k
    return heat_w


@_jit
def merkel_residual(range_k: float, water_in_c: float, potential_j_kg: float, merkel_number: float,
                    air_line_slope: float, air_enthalpy_j_kg: float, pressure_pa: float, water_cp: float
                    ) -> tuple[float, float, bool]:
    """(Merkel integral - Me [-], its derivative w.r.t. the range [1/K], driving force positive) at one range.

    The driving force is D(T) = h_sat(T) - h_a(T), h_a(T) = h_in + slope (T - T_wo), slope = m_w c_w / m_a
    [J/kg_da/K], so D(T_wi) = ``potential_j_kg`` - slope r with the potential h_sat(T_wi) - h_in. Near a pinch D
    nearly vanishes at one end and 1/D is sharply peaked there, so the integral of c_w dT / D is taken in
    sigma = ln D_lin(T), D_lin the chord of D between T_wo and T_wi, L = ln(D(T_wi) / D(T_wo)):
    integral = c_w r L / expm1(L) x sum_k w_k e^(u_k L) / D(T_k), T_k = T_wo + r expm1(u_k L) / expm1(L)
    (D_lin / D is smooth; L -> 0 is the plain rule). The derivative is the exact integral's (Leibniz):
    c_w / D(T_wo) + slope x the integral of c_w / D² (the same nodes). ``False`` (and zeros) when D is not
    positive at either end or at a node: r is then beyond the root.
    """
    water_out_c = water_in_c - range_k
    force_out = psy.sat_air_enthalpy_scalar(water_out_c, pressure_pa) - air_enthalpy_j_kg
    force_in = potential_j_kg - air_line_slope * range_k
    if not (force_out > 0.0 and force_in > 0.0):
        return 0.0, 0.0, False
    log_ratio = math.log(force_in / force_out)
    spread = math.expm1(log_ratio)
    plain = abs(log_ratio) < MERKEL_PLAIN_LOG_RATIO
    inverse_sum = 0.0
    inverse_square_sum = 0.0
    for k in range(MERKEL_NODES):
        fraction = MERKEL_NODE_FRACTIONS[k]
        if plain:
            position, stretch = fraction, 1.0
        else:
            partial = math.expm1(fraction * log_ratio)  # D_lin(T_k) / D(T_wo) - 1
            position, stretch = partial / spread, 1.0 + partial
        offset_k = range_k * position
        force = (psy.sat_air_enthalpy_scalar(water_out_c + offset_k, pressure_pa) - air_enthalpy_j_kg
                 - air_line_slope * offset_k)
        if not force > 0.0:
            return 0.0, 0.0, False
        weight = MERKEL_NODE_WEIGHTS[k] * stretch / force
        inverse_sum += weight
        inverse_square_sum += weight / force
    jacobian = water_cp * range_k * (1.0 if plain else log_ratio / spread)
    return (jacobian * inverse_sum - merkel_number,
            water_cp / force_out + air_line_slope * jacobian * inverse_square_sum, True)


@_jit
def merkel_heat_w(water_in_c: float, sat_in: float, ntu: float, start_heat_w: float, air_flow_kg_s: float,
                  air_enthalpy_j_kg: float, pressure_pa: float, params: np.ndarray) -> float:
    """Merkel Q_t [W] (module docstring) from the e-NTU heat ``start_heat_w`` [W] at the same NTU.

    ``start_heat_w`` is also the value when h_in >= h_sat(T_wi) = ``sat_in``: no range then cools the water.
    """
    potential = sat_in - air_enthalpy_j_kg
    if not potential > 0.0:
        return start_heat_w
    water_cp = params[P_WATER_CP]
    water_capacity_w_k = params[P_WATER_FLOW] * water_cp
    air_line_slope = water_capacity_w_k / air_flow_kg_s
    merkel_number = ntu * air_flow_kg_s / params[P_WATER_FLOW]
    low, high = 0.0, potential / air_line_slope
    range_k = start_heat_w / water_capacity_w_k
    if not low < range_k < high:
        range_k = 0.5 * (low + high)
    for _ in range(MERKEL_ITERATIONS):
        value, slope, feasible = merkel_residual(range_k, water_in_c, potential, merkel_number, air_line_slope,
                                                 air_enthalpy_j_kg, pressure_pa, water_cp)
        if feasible and value < 0.0:
            low = range_k
        else:
            high = range_k
        step = range_k - value / slope if feasible else high
        # inclusive: at the root the step does not move, and a midpoint would leave it
        range_k = step if feasible and low <= step <= high else 0.5 * (low + high)
    return water_capacity_w_k * range_k


@_jit
def true_load_w(process_heat_w: float, params: np.ndarray) -> float:
    """Q_p [W] the water takes for a load [W] as given (a meter's): max(s Q + b, 0) (module docstring)."""
    return max(params[P_LOAD_SCALE] * process_heat_w + params[P_LOAD_OFFSET_W], 0.0)


@_jit
def physics_step(basin_temp_c: float, air_flow_kg_s: float, air_enthalpy_j_kg: float,
                 pressure_pa: float, process_heat_w: float, dt_s: float, method: int,
                 params: np.ndarray) -> tuple[float, float]:
    """One fixed step of the basin balance: returns (T_b after dt [°C], step-mean Q_t [W]).

    The step-mean Q_t is the integrator's own weighting of its stage values, so that
    C (T_b,new - T_b) = (Q_p - Q_t) dt holds to rounding, Q_p = :func:`true_load_w` of ``process_heat_w``.
    """
    process_heat_w = true_load_w(process_heat_w, params)
    inv_mass = 1.0 / params[P_THERMAL_MASS]
    q1 = heat_rejection_w(basin_temp_c, air_flow_kg_s, air_enthalpy_j_kg, pressure_pa, process_heat_w, params)
    if method == METHOD_EULER:
        return basin_temp_c + dt_s * (process_heat_w - q1) * inv_mass, q1
    half = 0.5 * dt_s
    q2 = heat_rejection_w(basin_temp_c + half * (process_heat_w - q1) * inv_mass, air_flow_kg_s,
                          air_enthalpy_j_kg, pressure_pa, process_heat_w, params)
    q3 = heat_rejection_w(basin_temp_c + half * (process_heat_w - q2) * inv_mass, air_flow_kg_s,
                          air_enthalpy_j_kg, pressure_pa, process_heat_w, params)
    q4 = heat_rejection_w(basin_temp_c + dt_s * (process_heat_w - q3) * inv_mass, air_flow_kg_s,
                          air_enthalpy_j_kg, pressure_pa, process_heat_w, params)
    mean_heat_w = (q1 + 2.0 * q2 + 2.0 * q3 + q4) / 6.0
    return basin_temp_c + dt_s * (process_heat_w - mean_heat_w) * inv_mass, mean_heat_w


@_jit
def _saturated_stage(stage_temp_c: float, d_stage_temp: float, air_flow_kg_s: float, air_enthalpy_j_kg: float,
                     pressure_pa: float, params: np.ndarray) -> tuple[float, float]:
    """(Q_t [W] at one RK4 stage, its derivative w.r.t. the step's start T_b [W/K]), saturated mode."""
    leaving, leaving_slope = psy.sat_air_enthalpy_and_slope_scalar(stage_temp_c + params[P_RANGE], pressure_pa)
    # the arithmetic of heat_rejection_w's saturated branch
    return air_flow_kg_s * (leaving - air_enthalpy_j_kg), air_flow_kg_s * leaving_slope * d_stage_temp


@_jit
def rk4_step_and_slope(basin_temp_c: float, air_flow_kg_s: float, air_enthalpy_j_kg: float, pressure_pa: float,
                       process_heat_w: float, dt_s: float, params: np.ndarray) -> tuple[float, float]:
    """(T_b after one RK4 step [°C], its derivative dT_new/dT_b), "saturated_hot_water" mode only.

    The value is :func:`physics_step`'s (the same arithmetic). Q_t(T) = m_a (h_sat(T + range) - h_in),
    so dQ_t/dT = m_a h_sat'(T + range), and stage s starts at T + c_s (Q_p - q_{s-1}) / C, so
    its dT_s/dT = 1 - c_s dq_{s-1}/dT. For the physics residual of training, whose gradient
    w.r.t. the model's T_b runs through this step.
    """
    process_heat_w = true_load_w(process_heat_w, params)
    inv_mass = 1.0 / params[P_THERMAL_MASS]
    half = 0.5 * dt_s
    flow, enthalpy, pressure = air_flow_kg_s, air_enthalpy_j_kg, pressure_pa
    q1, dq1 = _saturated_stage(basin_temp_c, 1.0, flow, enthalpy, pressure, params)
    q2, dq2 = _saturated_stage(basin_temp_c + half * (process_heat_w - q1) * inv_mass, 1.0 - half * inv_mass * dq1,
                               flow, enthalpy, pressure, params)
    q3, dq3 = _saturated_stage(basin_temp_c + half * (process_heat_w - q2) * inv_mass, 1.0 - half * inv_mass * dq2,
                               flow, enthalpy, pressure, params)
    q4, dq4 = _saturated_stage(basin_temp_c + dt_s * (process_heat_w - q3) * inv_mass, 1.0 - dt_s * inv_mass * dq3,
                               flow, enthalpy, pressure, params)
    mean_heat_w = (q1 + 2.0 * q2 + 2.0 * q3 + q4) / 6.0
    slope = 1.0 - dt_s * inv_mass * (dq1 + 2.0 * dq2 + 2.0 * dq3 + dq4) / 6.0
    return basin_temp_c + dt_s * (process_heat_w - mean_heat_w) * inv_mass, slope


@_jit
def rk4_step_and_slope_array(basin_temp_c: np.ndarray, air_flow_kg_s: np.ndarray, air_enthalpy_j_kg: np.ndarray,
                             pressure_pa: np.ndarray, process_heat_w: np.ndarray, dt_s: float, params: np.ndarray,
                             out_temp_c: np.ndarray, out_slope: np.ndarray) -> None:
    """:func:`rk4_step_and_slope` over 1-D arrays (one thread: training runs one process per core)."""
    for i in range(basin_temp_c.shape[0]):
        out_temp_c[i], out_slope[i] = rk4_step_and_slope(basin_temp_c[i], air_flow_kg_s[i], air_enthalpy_j_kg[i],
                                                         pressure_pa[i], process_heat_w[i], dt_s, params)


@_jit
def rk4_minutes_and_slopes(temp_c: np.ndarray, flow: np.ndarray, enthalpy: np.ndarray, pressure: np.ndarray,
                           heat: np.ndarray, dt_s: float, params: np.ndarray, slope: bool, low_c: float,
                           high_c: float, slope_step_k: float, out_temp_c: np.ndarray, out_slope: np.ndarray) -> None:
    """One RK4 step of every element (1-D float64, the step's start clamped to [``low_c``, ``high_c``]) and, with
    ``slope``, its derivative w.r.t. the start T_b: :func:`rk4_step_and_slope`'s in the saturated mode, else a forward
    difference of ``slope_step_k`` [K]; 0 where the start was clamped. The Hybrid's white box
    (:mod:`surrogates.hybrid`); here, so that its compiled cache follows every change of these equations."""
    saturated = params[P_HEAT_MODE] == HEAT_SATURATED_HOT_WATER
    for i in range(temp_c.shape[0]):
        start = min(max(temp_c[i], low_c), high_c)
        if saturated and slope:
            out_temp_c[i], out_slope[i] = rk4_step_and_slope(start, flow[i], enthalpy[i], pressure[i], heat[i], dt_s,
                                                             params)
        else:
            out_temp_c[i] = physics_step(start, flow[i], enthalpy[i], pressure[i], heat[i], dt_s, METHOD_RK4,
                                         params)[0]
            if slope:
                up = physics_step(start + slope_step_k, flow[i], enthalpy[i], pressure[i], heat[i], dt_s,
                                  METHOD_RK4, params)[0]
                out_slope[i] = (up - out_temp_c[i]) / slope_step_k
        if slope and start != temp_c[i]:
            out_slope[i] = 0.0


@_jit
def basin_temp_rate_k_s(basin_temp_c: float, fan1_w: float, fan2_w: float, dry_bulb_c: float,
                        hum_ratio: float, pressure_pa: float, process_heat_w: float,
                        params: np.ndarray) -> float:
    """dT_b/dt [K/s] at one state, fan setting, weather and load as given (the ODE right-hand side)."""
    process_heat_w = true_load_w(process_heat_w, params)
    factor, enthalpy = inlet_air(dry_bulb_c, hum_ratio, pressure_pa, params)
    flow = dry_air_flow_kg_s(fan_term(fan1_w, fan2_w, params), factor, params)
    heat = heat_rejection_w(basin_temp_c, flow, enthalpy, pressure_pa, process_heat_w, params)
    return (process_heat_w - heat) / params[P_THERMAL_MASS]


@_jit
def steady_basin_temp_c(fan1_w: float, fan2_w: float, dry_bulb_c: float, hum_ratio: float,
                        pressure_pa: float, process_heat_w: float, params: np.ndarray) -> float:
    """Basin temperature [°C] where Q_t = Q_p: bisection on [-60, 80] °C.

    Q_t rises with T_b up to near boiling, where saturated air stops being defined;
    80 °C is returned when Q_p cannot be rejected below it.
    """
    lo, hi = -60.0, 80.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if basin_temp_rate_k_s(mid, fan1_w, fan2_w, dry_bulb_c, hum_ratio, pressure_pa,
                               process_heat_w, params) > 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-10:
            break
    return 0.5 * (lo + hi)


@_jit
def _weather_minute(start_minute: int, k: int, dt_s: float, n_minutes: int) -> int:
    """Minute index of physics step k: start + floor(k dt / 60), wrapped around the weather year."""
    minute = start_minute + int(k * dt_s / 60.0)
    while minute >= n_minutes:
        minute -= n_minutes
    return minute


@_jit
def simulate_trajectory(basin_temp0_c: float, fan_w: np.ndarray, air_table: np.ndarray,
                        pressure_pa: np.ndarray, start_minute: int, process_heat_w: np.ndarray,
                        dt_s: float, method: int, params: np.ndarray, out_basin_temp_c: np.ndarray,
                        out_heat_w: np.ndarray, out_air_flow_kg_s: np.ndarray) -> None:
    """Integrate one tower over ``len(fan_w)`` physics steps, writing T_b at each step's end.

    Step k uses the weather of minute ``start_minute + floor(k dt / 60)`` (wrapping around
    the weather year; ``air_table`` from :func:`inlet_air_table`) and fan powers ``fan_w[k]`` [W].
    """
    n_minutes = pressure_pa.shape[0]
    temp = basin_temp0_c
    for k in range(fan_w.shape[0]):
        minute = _weather_minute(start_minute, k, dt_s, n_minutes)
        flow = dry_air_flow_kg_s(fan_term(fan_w[k, 0], fan_w[k, 1], params), air_table[minute, 0], params)
        temp, heat = physics_step(temp, flow, air_table[minute, 1], pressure_pa[minute], process_heat_w[k],
                                  dt_s, method, params)
        out_basin_temp_c[k] = temp
        out_heat_w[k] = heat
        out_air_flow_kg_s[k] = flow


@numba.njit(cache=True, nogil=True, parallel=True)
def simulate_batch(basin_temp0_c: np.ndarray, fan_w: np.ndarray, air_table: np.ndarray,
                   pressure_pa: np.ndarray, start_minute: np.ndarray, process_heat_w: np.ndarray,
                   dt_s: float, method: int, params: np.ndarray, out_basin_temp_c: np.ndarray,
                   out_heat_w: np.ndarray, out_air_flow_kg_s: np.ndarray) -> None:
    """:func:`simulate_trajectory` for a batch of towers (leading axis), in parallel; ``params`` (P, N_PARAMS): one
    preset vector for all (P = 1) or one per tower (P = batch: a tower that changes between runs, e.g. fouling)."""
    for b in numba.prange(fan_w.shape[0]):
        simulate_trajectory(basin_temp0_c[b], fan_w[b], air_table, pressure_pa, start_minute[b],
                            process_heat_w[b], dt_s, method, params[b % params.shape[0]], out_basin_temp_c[b],
                            out_heat_w[b], out_air_flow_kg_s[b])


@_jit
def band_terms(basin_temp_c: float, reference_temp_c: float, band_low_c: float, band_high_c: float
               ) -> tuple[float, float]:
    """((T_b - reference)+, distance of T_b outside [low, high]) [K]: the integrands of the reward."""
    return (max(basin_temp_c - reference_temp_c, 0.0),
            max(band_low_c - basin_temp_c, 0.0) + max(basin_temp_c - band_high_c, 0.0))


N_STEP_RESULTS = 8
"""Results of :func:`advance_control_step`: T_b [°C], mean Q_t [W], mean m_a [kg/s], ∫(T_b - T_ref)+ dt [K·s],
∫ band violation dt [K·s], dT_b/dt at the end [K/s], mean Q_p [W], ∫(T_b - T_ref)+ (Q_p - Q_p,0) dt [K·s·W]."""


@_jit
def advance_control_step(basin_temp_c: float, fan1_w: float, fan2_w: float, air_table: np.ndarray,
                         pressure_pa: np.ndarray, start_minute: int, n_steps: int, dt_s: float,
                         process_heat_w: np.ndarray, method: int, params: np.ndarray, reference_temp_c: float,
                         band_low_c: float, band_high_c: float
                         ) -> tuple[float, float, float, float, float, float, float, float]:
    """Advance one control interval of ``n_steps`` physics steps with the fans held.

    ``process_heat_w`` [W] is indexed like ``pressure_pa`` (one value per weather minute, held
    within it). Returns the :data:`N_STEP_RESULTS` values: T_b at the end [°C], mean Q_t [W],
    mean dry-air flow [kg/s], integral of (T_b - reference)+ [K·s], integral of the band violation
    [K·s], dT_b/dt at the end [K/s], mean Q_p [W], and the integral of (T_b - reference)+ (Q_p -
    Q_p,0) [K·s·W] with Q_p,0 the first minute's: with the plain integral it gives the load-weighted
    ∫ Q_p (T_b - reference)+ dt = Q_p,0 x plain + this, exactly 0 and so the same bits as a
    constant load's plain integral when the load does not move. Integrals use the trapezoid rule
    over physics steps, each step weighted by its own Q_p; the means are Q_p,0 + sum of
    deviations / n for the same reason.
    """
    n_minutes = pressure_pa.shape[0]
    fans = fan_term(fan1_w, fan2_w, params)
    start = start_minute % n_minutes
    temp = basin_temp_c
    heat_sum = 0.0
    flow_sum = 0.0
    excess_ks = 0.0
    violation_ks = 0.0
    load_deviation_sum = 0.0
    excess_load_deviation = 0.0
    first_load_w = process_heat_w[start]
    excess_prev, violation_prev = band_terms(temp, reference_temp_c, band_low_c, band_high_c)
    flow = 0.0
    minute = start
    load_w = first_load_w
    for k in range(n_steps):
        minute = _weather_minute(start, k, dt_s, n_minutes)
        load_w = process_heat_w[minute]
        flow = dry_air_flow_kg_s(fans, air_table[minute, 0], params)
        temp, heat = physics_step(temp, flow, air_table[minute, 1], pressure_pa[minute], load_w,
                                  dt_s, method, params)
        heat_sum += heat
        flow_sum += flow
        excess, violation = band_terms(temp, reference_temp_c, band_low_c, band_high_c)
        step_excess_ks = 0.5 * (excess_prev + excess) * dt_s
        excess_ks += step_excess_ks
        violation_ks += 0.5 * (violation_prev + violation) * dt_s
        load_deviation_sum += load_w - first_load_w
        excess_load_deviation += step_excess_ks * (load_w - first_load_w)
        excess_prev = excess
        violation_prev = violation
    true_w = true_load_w(load_w, params)
    rate = (true_w - heat_rejection_w(temp, flow, air_table[minute, 1], pressure_pa[minute],
                                      true_w, params)) / params[P_THERMAL_MASS]
    return (temp, heat_sum / n_steps, flow_sum / n_steps, excess_ks, violation_ks, rate,
            first_load_w + load_deviation_sum / n_steps, excess_load_deviation)


@numba.njit(cache=True, nogil=True, parallel=True)
def advance_control_step_batch(basin_temp_c: np.ndarray, fan_w: np.ndarray, air_table: np.ndarray,
                               pressure_pa: np.ndarray, start_minute: np.ndarray, n_steps: int, dt_s: float,
                               process_heat_w: np.ndarray, method: int, params: np.ndarray,
                               reference_temp_c: float, band_low_c: float, band_high_c: float,
                               out: np.ndarray) -> None:
    """:func:`advance_control_step` for many towers; row b of ``out`` gets its :data:`N_STEP_RESULTS` results."""
    for b in numba.prange(basin_temp_c.shape[0]):
        result = advance_control_step(basin_temp_c[b], fan_w[b, 0], fan_w[b, 1], air_table, pressure_pa,
                                      start_minute[b], n_steps, dt_s, process_heat_w, method, params,
                                      reference_temp_c, band_low_c, band_high_c)
        for j in range(N_STEP_RESULTS):
            out[b, j] = result[j]


@numba.njit(cache=True, nogil=True, parallel=True)
def control_sequences_batch(basin_temp_c: float, fan_w: np.ndarray, air_table: np.ndarray,
                            pressure_pa: np.ndarray, start_minute: int, control_minutes: int, n_steps: int,
                            dt_s: float, process_heat_w: np.ndarray, method: int, params: np.ndarray,
                            reference_temp_c: float, band_low_c: float, band_high_c: float,
                            out: np.ndarray) -> None:
    """Candidate fan sequences from one state: ``fan_w`` (batch, steps, 2) [W] held per control step.

    Sequence b runs :func:`advance_control_step` step after step from ``basin_temp_c`` at minute
    ``start_minute`` (with the known future load ``process_heat_w`` per weather minute); ``out[b, j]``
    gets step j's :data:`N_STEP_RESULTS` results. A model-predictive controller evaluates a plan and
    its perturbations (finite-difference gradient) in one parallel call.
    """
    for b in numba.prange(fan_w.shape[0]):
        temp = basin_temp_c
        for j in range(fan_w.shape[1]):
            result = advance_control_step(temp, fan_w[b, j, 0], fan_w[b, j, 1], air_table, pressure_pa,
                                          start_minute + j * control_minutes, n_steps, dt_s, process_heat_w,
                                          method, params, reference_temp_c, band_low_c, band_high_c)
            for k in range(N_STEP_RESULTS):
                out[b, j, k] = result[k]
            temp = result[0]


@numba.njit(cache=True, nogil=True, parallel=True)
def steady_basin_temp_batch(fan_w: np.ndarray, dry_bulb_c: np.ndarray, hum_ratio: np.ndarray,
                            pressure_pa: np.ndarray, process_heat_w: np.ndarray,
                            params: np.ndarray) -> np.ndarray:
    """:func:`steady_basin_temp_c` for many fan settings, air states and process heats (one per row)."""
    out = np.empty(fan_w.shape[0])
    for b in numba.prange(fan_w.shape[0]):
        out[b] = steady_basin_temp_c(fan_w[b, 0], fan_w[b, 1], dry_bulb_c[b], hum_ratio[b],
                                     pressure_pa[b], process_heat_w[b], params)
    return out
