"""surrogates.torch_physics against the numba truth of coolingtower_env.tower.physics."""

import math

import numpy as np
import pytest
import torch

from coolingtower_env import PRESETS, simulate
from coolingtower_env.tower import physics
from coolingtower_env.tower import psychrometrics as psy
from coolingtower_env.data.generate import rich_schedule
from coolingtower_env.tower.presets import (P_FAN2_FLOW_RATIO, P_FLOW_COEF, P_LOAD_OFFSET_W, P_LOAD_SCALE, P_NATURAL_FLOW, P_NTU_C, P_NTU_N,
                                            P_RANGE, P_WATER_CP, P_WATER_FLOW)
from helpers import MERKEL_PACKAGE
from surrogates import torch_physics as tp

torch.set_num_threads(1)

N_STATES = 10_000
# design_point ignores density_exponent (its vector always holds 2), so the package preset runs once
TOWERS = {
    "paper-e1": PRESETS["paper"].replace(density_exponent=1.0),
    "paper-e2": PRESETS["paper"],
    "package": PRESETS["package"],
    "package-merkel": MERKEL_PACKAGE,
    # a calibrated load meter (the offset zeroes the smallest loads: the clamp's branch)
    "package-metered": PRESETS["package"].replace(load_scale=0.8, load_offset_w=-2_000.0),
    # two cells that cool unequally, under each airflow model
    "package-unequal-cells": PRESETS["package"].replace(fan2_flow_ratio=0.7),
    "paper-unequal-cells": PRESETS["paper"].replace(fan2_flow_ratio=1.3),
}


def _states(tower, seed=0, n=N_STATES):
    """Random states over the brief's ranges; fans include exact zeros (one and both fans off)."""
    rng = np.random.default_rng(seed)
    basin = rng.uniform(-10.0, 60.0, n)
    dry_bulb = rng.uniform(-20.0, 45.0, n)
    pressure = rng.uniform(90e3, 104e3, n)
    hum_ratio = psy.hum_ratio_from_rel_humidity(dry_bulb, rng.uniform(0.05, 1.0, n), pressure)
    fans = rng.uniform(0.0, tower.fan_power_max_kw, (n, 2))
    fans[: n // 10, 0] = 0.0
    fans[n // 20: n // 5, 1] = 0.0
    heat = tower.process_heat_w * rng.uniform(0.0, 1.5, n)
    return basin, fans[:, 0].copy(), fans[:, 1].copy(), dry_bulb, hum_ratio, pressure, heat


def _torch(arrays, dtype=torch.float64):
    return [torch.as_tensor(np.asarray(a), dtype=dtype) for a in arrays]


def _numba_rates(tower, basin, fan1, fan2, dry_bulb, hum_ratio, pressure, heat):
    params = tower.as_vector()
    return np.array([physics.basin_temp_rate_k_s(basin[i], fan1[i] * 1000.0, fan2[i] * 1000.0, dry_bulb[i],
                                                 hum_ratio[i], pressure[i], heat[i], params)
                     for i in range(len(basin))])


def _params(tower, dtype=torch.float64):
    return torch.as_tensor(tower.as_vector(), dtype=dtype)


@pytest.mark.parametrize("name", TOWERS)
def test_rate_equals_numba_float64(name):
    tower = TOWERS[name]
    states = _states(tower)
    expected = _numba_rates(tower, *states)
    got = tp.basin_temp_rate_k_s(*_torch(states), _params(tower)).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=0.0)
    per_min = tp.basin_temp_rate_k_per_min(*_torch(states), _params(tower)).numpy()
    np.testing.assert_allclose(per_min, 60.0 * expected, rtol=1e-9, atol=0.0)


def _unit_distance(tower, basin, flow, air_enthalpy, pressure, heat):
    """min over the three c_s passes of |1 - m*| (numpy replica of the truth's loop)."""
    params = tower.as_vector()
    capacity = params[P_WATER_FLOW] * params[P_WATER_CP]
    water_in = basin + heat / capacity
    sat_in = psy.sat_air_enthalpy(water_in, pressure)
    ntu = params[P_NTU_C] * (params[P_WATER_FLOW] / flow) ** (1.0 + params[P_NTU_N])
    water_out = water_in - 3.0
    distance = np.full(basin.shape, np.inf)
    for _ in range(3):
        drop = water_in - water_out
        drop = np.where(np.abs(drop) < 1e-3, 1e-3, drop)
        ratio = flow * (sat_in - psy.sat_air_enthalpy(water_in - drop, pressure)) / drop / capacity
        distance = np.minimum(distance, np.abs(1.0 - ratio))
        decay = np.exp(-ntu * (1.0 - ratio))
        eps = np.where(np.abs(1.0 - ratio) < 1e-6, ntu / (1.0 + ntu), (1.0 - decay) / (1.0 - ratio * decay))
        water_out = water_in - eps * flow * (sat_in - air_enthalpy) / capacity
    return distance


@pytest.mark.parametrize("name", TOWERS)
def test_rate_float32(name):
    """float32 against float64, relative to the magnitude of the terms Q_p - Q_t subtracts.

    A relative error of the rate itself is not meaningful in float32: near steady state
    Q_p - Q_t cancels to nothing. The terms are Q_p and m_a times the enthalpies. Braun's
    effectiveness, as the truth writes it, cancels as m* -> 1 (error ~1e-7 / |1 - m*| in
    float32), so for "effectiveness_ntu" states with |1 - m*| < 1e-2 are left out.
    """
    tower = TOWERS[name]
    states = _states(tower, seed=1)
    expected = _numba_rates(tower, *states)
    got = tp.basin_temp_rate_k_s(*_torch(states, torch.float32), _params(tower))
    assert got.dtype == torch.float32
    basin, fan1, fan2, dry_bulb, hum_ratio, pressure, heat = states
    params = tower.as_vector()
    heat = np.maximum(params[P_LOAD_SCALE] * heat + params[P_LOAD_OFFSET_W], 0.0)  # the heat the water takes
    factor, air_enthalpy = physics.inlet_air_table(dry_bulb, hum_ratio, pressure, params).T
    flow = np.maximum(params[P_FLOW_COEF] * (np.cbrt(fan1 * 1000.0) + params[P_FAN2_FLOW_RATIO] * np.cbrt(fan2 * 1000.0))
                      * factor,
                      params[P_NATURAL_FLOW])
    if tower.heat_rejection == "saturated_hot_water":
        leaving = basin + params[P_RANGE]
        kept = np.ones(basin.shape, dtype=bool)
    else:
        leaving = basin + heat / (params[P_WATER_FLOW] * params[P_WATER_CP])
        kept = _unit_distance(tower, basin, flow, air_enthalpy, pressure, heat) > 1e-2
        assert kept.mean() > 0.95
    terms = (heat + flow * (np.abs(psy.sat_air_enthalpy(leaving, pressure)) + np.abs(air_enthalpy))) \
        / tower.thermal_mass_j_k
    error = np.abs(got.double().numpy() - expected) / terms
    assert np.max(error[kept]) <= 1e-5


def test_psychrometrics_equal_numba():
    rng = np.random.default_rng(2)
    temp = np.concatenate([rng.uniform(-30.0, 70.0, 5000), 0.01 + np.linspace(-1e-6, 1e-6, 21)])
    pressure = rng.uniform(80e3, 105e3, temp.size)
    hum_ratio = rng.uniform(0.0, 0.03, temp.size)
    temp_t, pressure_t, hum_t = _torch([temp, pressure, hum_ratio])
    pairs = [
        (tp.sat_vapor_pressure_pa(temp_t), psy.sat_vapor_pressure_pa(temp)),
        (tp.sat_hum_ratio(temp_t, pressure_t), psy.sat_hum_ratio(temp, pressure)),
        (tp.sat_air_enthalpy(temp_t, pressure_t), psy.sat_air_enthalpy(temp, pressure)),
        (tp.moist_air_density(temp_t, hum_t, pressure_t), psy.moist_air_density(temp, hum_ratio, pressure)),
    ]
    for got, expected in pairs:
        np.testing.assert_allclose(got.numpy(), expected, rtol=1e-12, atol=0.0)
    # enthalpy passes through 0 near 0 °C: compare relative to its terms
    enthalpy = tp.moist_air_enthalpy(temp_t, hum_t).numpy()
    terms = 1006.0 * np.abs(temp) + hum_ratio * (2_501_000.0 + 1860.0 * np.abs(temp))
    assert np.max(np.abs(enthalpy - psy.moist_air_enthalpy(temp, hum_ratio)) / terms) <= 1e-12
    # float32 where the quantity is far from 0
    temp32, pressure32, hum32 = _torch([temp, pressure, hum_ratio], torch.float32)
    for got, expected in [(tp.sat_vapor_pressure_pa(temp32), psy.sat_vapor_pressure_pa(temp)),
                          (tp.sat_hum_ratio(temp32, pressure32), psy.sat_hum_ratio(temp, pressure)),
                          (tp.moist_air_density(temp32, hum32, pressure32),
                           psy.moist_air_density(temp, hum_ratio, pressure))]:
        assert got.dtype == torch.float32
        np.testing.assert_allclose(got.double().numpy(), expected, rtol=1e-5, atol=0.0)


@pytest.mark.parametrize("name", TOWERS)
def test_inlet_air_equals_numba(name):
    tower = TOWERS[name]
    _, _, _, dry_bulb, hum_ratio, pressure, _ = _states(tower, seed=3, n=2000)
    expected = physics.inlet_air_table(dry_bulb, hum_ratio, pressure, tower.as_vector())
    factor, enthalpy = tp.inlet_air(*_torch([dry_bulb, hum_ratio, pressure]), _params(tower))
    np.testing.assert_allclose(factor.numpy(), expected[:, 0], rtol=1e-13, atol=0.0)
    np.testing.assert_allclose(enthalpy.numpy(), expected[:, 1], rtol=1e-12, atol=1e-9)


def _package_heat_case(air_enthalpy_offset_j_kg):
    """(numba Q_t, torch Q_t) at 30 °C with the inlet enthalpy set relative to h_sat(T_wi)."""
    tower = PRESETS["package"]
    params = tower.as_vector()
    basin, flow, pressure, heat = 30.0, 0.8, 101_325.0, tower.process_heat_w
    water_in = basin + heat / (params[P_WATER_FLOW] * params[P_WATER_CP])
    air_enthalpy = psy.sat_air_enthalpy(water_in, pressure) + air_enthalpy_offset_j_kg
    expected = physics.heat_rejection_w(basin, flow, air_enthalpy, pressure, heat, params)
    got = tp.heat_rejection_w(*_torch([basin, flow, air_enthalpy, pressure, heat]), _params(tower))
    return expected, float(got)


@pytest.mark.parametrize("offset", [0.0, -1.0, 1.0, -50.0, 50.0])
def test_ntu_chord_guard(offset):
    """Inlet air (nearly) saturated at T_wi: Q_t ~ 0, so T_wi - T_wo < 1e-3 K and the guard acts.

    With +-1 J/kg the drop is ~1e-4 K of either sign; the truth replaces it by +1e-3 K, so a
    guard that kept the sign or the value would change c_s and Q_t beyond the tolerance.
    """
    expected, got = _package_heat_case(offset)
    assert math.isfinite(got)
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_effectiveness_unit_capacity_ratio():
    ntu = torch.tensor([0.5, 2.0, 4.0], dtype=torch.float64, requires_grad=True)
    ratio = torch.tensor([1.0, 1.0 + 5e-7, 1.0 - 5e-7], dtype=torch.float64, requires_grad=True)
    eps = tp._effectiveness(ntu, ratio)
    np.testing.assert_allclose(eps.detach().numpy(), (ntu / (1 + ntu)).detach().numpy(), rtol=1e-15)
    eps.sum().backward()
    assert torch.isfinite(ntu.grad).all() and torch.isfinite(ratio.grad).all()
    # away from the limit: the counter-flow formula
    ntu2, ratio2 = 2.0, 0.6
    decay = math.exp(-ntu2 * (1 - ratio2))
    value = tp._effectiveness(torch.tensor(ntu2, dtype=torch.float64), torch.tensor(ratio2, dtype=torch.float64))
    assert float(value) == pytest.approx((1 - decay) / (1 - ratio2 * decay), rel=1e-15)


@pytest.mark.parametrize("name", TOWERS)
@pytest.mark.parametrize("dt_s", [60.0, 300.0])
def test_rk4_step_equals_physics_step(name, dt_s):
    tower = TOWERS[name]
    params = tower.as_vector()
    basin, fan1, fan2, dry_bulb, hum_ratio, pressure, heat = _states(tower, seed=4)
    expected = np.empty_like(basin)
    for i in range(basin.size):
        factor, enthalpy = physics.inlet_air(dry_bulb[i], hum_ratio[i], pressure[i], params)
        flow = physics.dry_air_flow_kg_s(physics.fan_term(fan1[i] * 1000.0, fan2[i] * 1000.0, params), factor, params)
        expected[i] = physics.physics_step(basin[i], flow, enthalpy, pressure[i], heat[i], dt_s,
                                           physics.METHOD_RK4, params)[0]
    states = _torch([basin, fan1, fan2, dry_bulb, hum_ratio, pressure, heat])
    got = tp.rk4_step(*states, dt_s, _params(tower)).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-10)
    assert np.max(np.abs(got - basin)) > 1e-3  # the step moved: not a vacuous comparison


# Merkel's torch step is ~300 small ops (Newton steps over Gauss nodes): four hours keep the test short
@pytest.mark.parametrize("name, n", [("paper-e2", 1440), ("package", 1440), ("package-merkel", 240)])
def test_simulate_torch_equals_simulate(name, n, weather):
    tower = TOWERS[name]
    starts = np.array([0, 180 * 1440 + 7, len(weather) - 300])  # winter, summer, across the year's end
    rng = np.random.default_rng(5)
    fans = np.stack([rich_schedule(n, rng, tower) for _ in starts])
    temp0 = np.array([25.0, 31.0, 18.0]) if name.startswith("paper") else np.array([20.0, 28.0, 15.0])
    heat = np.full((starts.size, n), tower.process_heat_w)
    expected = simulate(fans, weather, preset=tower, basin_temp0_c=temp0, start=starts, process_heat_w=heat)
    dry_bulb, hum_ratio, pressure = tp.weather_window(weather, starts, n)
    got = tp.simulate_torch(torch.as_tensor(temp0), torch.as_tensor(fans), dry_bulb, hum_ratio, pressure,
                            torch.as_tensor(heat), _params(tower)).numpy()
    assert got.shape == (starts.size, n)
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-9)
    single = tp.simulate_torch(torch.tensor(temp0[1]), torch.as_tensor(fans[1]), dry_bulb[1], hum_ratio[1],
                               pressure[1], torch.tensor(tower.process_heat_w, dtype=torch.float64),
                               _params(tower)).numpy()
    np.testing.assert_allclose(single, expected[1], rtol=0.0, atol=1e-9)


def test_weather_window_wraps_like_numba(weather):
    n_minutes = len(weather)
    start = n_minutes - 3
    for dt_s in (60.0, 30.0, 90.0):
        dry_bulb, _, pressure = tp.weather_window(weather, start, 10, dt_s=dt_s)
        minutes = [physics._weather_minute(start, k, dt_s, n_minutes) for k in range(10)]
        np.testing.assert_array_equal(dry_bulb.numpy(), weather.dry_bulb_c[minutes])
        np.testing.assert_array_equal(pressure.numpy(), weather.pressure_pa[minutes])
    with pytest.raises(ValueError, match="start"):
        tp.weather_window(weather, n_minutes, 10)
    with pytest.raises(TypeError, match="start"):
        tp.weather_window(weather, 1.5, 10)


def test_simulate_torch_rejects_bad_shapes():
    params = _params(PRESETS["paper"])
    one = torch.ones(5, dtype=torch.float64)
    with pytest.raises(ValueError, match="fan_power_kw"):
        tp.simulate_torch(torch.tensor(30.0), torch.ones(5, 3), one, one, one, one, params)
    with pytest.raises(ValueError, match="dry_bulb_c"):
        tp.simulate_torch(torch.tensor(30.0), torch.ones(5, 2), torch.ones(4), one, one, one, params)
    with pytest.raises(ValueError, match="params"):
        tp.basin_temp_rate_k_s(*[one] * 7, params[None])


@pytest.mark.parametrize("name", ["paper-e1", "package", "package-merkel"])
def test_gradients_finite_at_fans_off_and_triple_point(name):
    tower = TOWERS[name]
    p_max = tower.fan_power_max_kw
    offset = tower.range_k if tower.heat_rejection == "saturated_hot_water" else 0.0
    # T_b where the evaluated saturation temperature crosses 0.01 °C, and T_b itself at 0.01 °C
    basin = torch.tensor([0.01 - offset - 1e-9, 0.01 - offset, 0.01 - offset + 1e-9, 0.01, 0.01 + 1e-12, 20.0, 20.0],
                         dtype=torch.float64, requires_grad=True)
    fan1 = torch.tensor([0.0, 0.0, 0.5 * p_max, 0.0, p_max, 0.0, 1e-9], dtype=torch.float64, requires_grad=True)
    fan2 = torch.tensor([0.0, p_max, 0.0, 0.0, 0.0, 0.0, 0.0], dtype=torch.float64, requires_grad=True)
    weather = [torch.full((7,), value, dtype=torch.float64, requires_grad=True) for value in (5.0, 0.004, 101_325.0)]
    heat = torch.full((7,), tower.process_heat_w, dtype=torch.float64)
    rate = tp.basin_temp_rate_k_s(basin, fan1, fan2, *weather, heat, _params(tower))
    step = tp.rk4_step(basin, fan1, fan2, *weather, heat, 60.0, _params(tower))
    for output in (rate, step):
        grads = torch.autograd.grad(output.sum(), [basin, fan1, fan2, *weather], retain_graph=True)
        for grad in grads:
            assert torch.isfinite(grad).all(), grad
    # a fan at 0 W beside a running one still shows the (capped) benefit of switching it on
    fan_off = torch.tensor(0.0, dtype=torch.float64, requires_grad=True)
    warm = tp.basin_temp_rate_k_s(torch.tensor(30.0, dtype=torch.float64), fan_off,
                                  torch.tensor(p_max, dtype=torch.float64), *[w.detach()[0] for w in weather],
                                  heat[0], _params(tower))
    (d_rate_d_fan,) = torch.autograd.grad(warm, fan_off)
    assert torch.isfinite(d_rate_d_fan) and d_rate_d_fan < 0.0


def test_cbrt_value_and_gradient():
    x = torch.tensor([-8.0, -1e-5, 0.0, 1e-5, 27.0, 1e6], dtype=torch.float64, requires_grad=True)
    y = tp.cbrt(x)
    np.testing.assert_allclose(y.detach().numpy(), np.cbrt(x.detach().numpy()), rtol=1e-15, atol=0.0)
    (grad,) = torch.autograd.grad(y.sum(), x)
    capped = 1.0 / (3.0 * tp.CBRT_GRAD_EPS_W ** (2.0 / 3.0))
    np.testing.assert_allclose(grad.numpy(), [1 / 12, capped, capped, capped, 1 / 27, 1 / 3e4], rtol=1e-12)
    assert torch.autograd.gradcheck(tp.cbrt, (torch.tensor([0.5, 3.0, 250e3], dtype=torch.float64,
                                                            requires_grad=True),))


@pytest.mark.parametrize("name", TOWERS)
def test_gradcheck_rate_wrt_basin_temp(name):
    tower = TOWERS[name]
    basin, fan1, fan2, dry_bulb, hum_ratio, pressure, heat = _torch(_states(tower, seed=6, n=16))
    basin = basin.clone().requires_grad_(True)
    params = _params(tower)

    def rate(temp):
        return tp.basin_temp_rate_k_s(temp, fan1, fan2, dry_bulb, hum_ratio, pressure, heat, params)

    # states a finite-difference step (1e-6 K) from the ice/liquid switch would see its jump
    offset = tower.range_k if tower.heat_rejection == "saturated_hot_water" else 0.0
    assert torch.all((basin + offset - 0.01).abs() > 1e-3)
    assert torch.autograd.gradcheck(rate, (basin,), eps=1e-6, atol=1e-10, rtol=1e-6)
