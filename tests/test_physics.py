"""The truth tower: conservation, integrator accuracy, steady state, monotonicity, presets."""

import numpy as np
import psychrolib
import pytest
from scipy.integrate import solve_ivp

from coolingtower_env import PRESETS, simulate
from coolingtower_env.tower import physics
from coolingtower_env.tower import psychrometrics as psy
from coolingtower_env.tower.presets import TowerPreset, get_preset
from helpers import MERKEL_PACKAGE

JULY = 181 * 1440
TOWERS = ["paper", "package", pytest.param(MERKEL_PACKAGE, id="package_merkel")]
"""A tower of each heat-rejection mode."""
psychrolib.SetUnitSystem(psychrolib.SI)


def stepped_fans(rng, n_minutes, p_max_kw, hold_minutes=180):
    levels = rng.uniform(0.0, p_max_kw, (n_minutes // hold_minutes + 1, 2))
    return np.repeat(levels, hold_minutes, axis=0)[:n_minutes]


@pytest.mark.parametrize("preset", TOWERS)
@pytest.mark.parametrize("method", ["rk4", "euler"])
def test_energy_bookkeeping_closes(weather, rng, preset, method):
    """Bookkeeping: the reported step-mean Q_t, times dt, accounts for the stored heat C dT_b,
    step by step and over two days. physics_step returns its own stage weighting of Q_t, so
    this holds by construction; it guards units, dt and sums, not the physics (the next test
    checks the reported Q_t against an independent integral)."""
    tower = get_preset(preset)
    fans = stepped_fans(rng, 2 * 1440, tower.fan_power_max_kw)
    temp0 = 34.0
    traj = simulate(fans, weather, preset=preset, basin_temp0_c=temp0, start=JULY, method=method,
                    return_details=True)
    heat_in_j = np.sum((tower.process_heat_w - traj.heat_rejection_w) * 60.0)
    stored_j = tower.thermal_mass_j_k * (traj.basin_temp_c[-1] - temp0)
    assert abs(stored_j) > 1e3 * tower.thermal_mass_j_k * 1e-3  # a real temperature change
    assert heat_in_j == pytest.approx(stored_j, rel=1e-9)
    # and step by step
    steps = np.diff(np.r_[temp0, traj.basin_temp_c]) * tower.thermal_mass_j_k
    np.testing.assert_allclose(steps, (tower.process_heat_w - traj.heat_rejection_w) * 60.0,
                               rtol=1e-9, atol=1e-9 * np.abs(steps).max())


def _air(weather, minute, fan_kw, params):
    """(dry-air flow [kg/s], inlet enthalpy [J/kg_da]) of one weather minute and fan setting."""
    factor, enthalpy = physics.inlet_air(weather.dry_bulb_c[minute], weather.hum_ratio[minute],
                                         weather.pressure_pa[minute], params)
    flow = physics.dry_air_flow_kg_s(physics.fan_term(fan_kw[0] * 1e3, fan_kw[1] * 1e3, params), factor, params)
    return flow, enthalpy


@pytest.mark.parametrize("preset", TOWERS)
def test_step_heat_is_the_integral_of_q_t_along_the_step(weather, rng, preset):
    """Energy balance against an independent integral: each RK4 step's reported Q_t x 60 s equals
    the integral of Q_t(T_b(t)) over that minute along the exact solution from the step's start
    (scipy's DOP853 with the heat as a second state), within 1e-5 Q_p dt (RK4's own error is ~5e-7)."""
    tower = get_preset(preset)
    params = tower.as_vector()
    fans = stepped_fans(rng, 240, tower.fan_power_max_kw, hold_minutes=60)
    traj = simulate(fans, weather, preset=preset, basin_temp0_c=34.0, start=JULY, return_details=True)
    step_starts = np.r_[34.0, traj.basin_temp_c[:-1]]
    pressure = weather.pressure_pa
    integrals = np.empty(len(fans))
    for k, temp in enumerate(step_starts):
        flow, enthalpy = _air(weather, JULY + k, fans[k], params)

        def rates(_, y, flow=flow, enthalpy=enthalpy, k=k):
            heat = physics.heat_rejection_w(y[0], flow, enthalpy, pressure[JULY + k], tower.process_heat_w, params)
            return [(tower.process_heat_w - heat) / tower.thermal_mass_j_k, heat]

        solution = solve_ivp(rates, (0.0, 60.0), [temp, 0.0], method="DOP853", rtol=1e-11, atol=1e-9)
        integrals[k] = solution.y[1, -1]
    assert np.ptp(step_starts) > 0.5  # the basin moves: Q_t changes within and between steps
    np.testing.assert_allclose(traj.heat_rejection_w * 60.0, integrals, rtol=0.0,
                               atol=1e-5 * tower.process_heat_w * 60.0)


@pytest.mark.parametrize("preset", TOWERS)
def test_rk4_matches_solve_ivp_over_a_week(weather, rng, preset):
    tower = get_preset(preset)
    params = tower.as_vector()
    n_minutes = 7 * 1440
    fans_kw = stepped_fans(rng, n_minutes, tower.fan_power_max_kw, hold_minutes=240)
    ours = simulate(fans_kw, weather, preset=preset, basin_temp0_c=30.0, start=JULY)
    temp = 30.0
    reference = np.empty(n_minutes)
    for k in range(n_minutes):
        m = JULY + k
        args = (fans_kw[k, 0] * 1e3, fans_kw[k, 1] * 1e3, weather.dry_bulb_c[m], weather.hum_ratio[m],
                weather.pressure_pa[m], tower.process_heat_w, params)
        solution = solve_ivp(lambda t, y: [physics.basin_temp_rate_k_s(y[0], *args)], (0.0, 60.0), [temp],
                             method="DOP853", rtol=1e-10, atol=1e-12)
        temp = solution.y[0, -1]
        reference[k] = temp
    assert np.max(np.abs(ours - reference)) <= 1e-6


@pytest.mark.parametrize("preset", TOWERS)
def test_steady_state_balances_heat(weather, preset):
    tower = get_preset(preset)
    params = tower.as_vector()
    fan_w = 0.5 * tower.fan_power_max_kw * 1e3
    m = JULY + 600
    args = (weather.dry_bulb_c[m], weather.hum_ratio[m], weather.pressure_pa[m], tower.process_heat_w, params)
    steady = physics.steady_basin_temp_c(fan_w, fan_w, *args)
    rate = physics.basin_temp_rate_k_s(steady, fan_w, fan_w, *args)
    # |dT/dt| x C is the heat imbalance: below a watt per MW of process heat
    assert abs(rate) * tower.thermal_mass_j_k <= 1e-6 * tower.process_heat_w
    assert physics.basin_temp_rate_k_s(steady + 1.0, fan_w, fan_w, *args) < 0
    assert physics.basin_temp_rate_k_s(steady - 1.0, fan_w, fan_w, *args) > 0
    # held weather: the steady state does not move
    constant = type(weather)(time=weather.time[:100], dry_bulb_c=np.full(100, args[0]),
                             dew_point_c=np.full(100, weather.dew_point_c[m]),
                             rel_humidity=np.full(100, weather.rel_humidity[m]),
                             hum_ratio=np.full(100, args[1]), pressure_pa=np.full(100, args[2]),
                             wet_bulb_c=np.full(100, weather.wet_bulb_c[m]), source="constant")
    temps = simulate(np.full((100, 2), 0.5 * tower.fan_power_max_kw), constant, preset=preset,
                     basin_temp0_c=steady)
    assert np.max(np.abs(temps - steady)) <= 1e-8
    default = simulate(np.full((5, 2), 0.5 * tower.fan_power_max_kw), constant, preset=preset)
    np.testing.assert_allclose(default, steady, atol=1e-8)


@pytest.mark.parametrize("preset", TOWERS)
def test_more_fan_power_gives_colder_water(weather, preset):
    tower = get_preset(preset)
    settings = np.linspace(0.0, tower.fan_power_max_kw, 6)
    fans = np.repeat(settings[:, None, None], 2, axis=2) * np.ones((1, 3 * 1440, 1))
    temps = simulate(fans, weather, preset=preset, basin_temp0_c=25.0, start=np.full(len(settings), JULY))
    assert np.all(np.diff(temps, axis=0) < 0)


@pytest.mark.parametrize("preset", TOWERS)
def test_a_year_at_any_constant_fan_setting_stays_finite(weather, preset):
    tower = get_preset(preset)
    settings = np.r_[np.asarray(tower.fan_levels_kw), 0.37 * tower.fan_power_max_kw]
    if tower.heat_rejection == "merkel":
        # 7x the e-NTU step's cost: the extremes of the air flow only (the free-convection pinch, the most air);
        # test_merkel holds the kernel finite over every state between them
        settings = settings[[0, -2]]
    fans = np.repeat(settings[:, None, None], 2, axis=2) * np.ones((1, len(weather), 1))
    temps = simulate(fans, weather, preset=preset, start=np.zeros(len(settings), dtype=int))
    assert np.all(np.isfinite(temps))
    assert np.all((temps > -30.0) & (temps < 80.0))


def test_paper_tower_magnitudes(weather):
    tower = PRESETS["paper"]
    params = tower.as_vector()
    m = JULY + 720  # a July noon
    factor, _ = physics.inlet_air(weather.dry_bulb_c[m], weather.hum_ratio[m], weather.pressure_pa[m], params)
    one_fan = physics.dry_air_flow_kg_s(physics.fan_term(150e3, 0.0, params), factor, params)
    assert 400.0 < one_fan < 430.0  # SPEC: ~415 kg/s of air per fan at 150 kW
    # fans off: free convection only, the constant floor of the README (see the next test)
    off = physics.dry_air_flow_kg_s(physics.fan_term(0.0, 0.0, params), factor, params)
    assert off == pytest.approx(_readme_free_convection_kg_s(), rel=1e-12)
    # fans off, the tower sits in the low-to-high 30s
    temps = simulate(np.zeros((30 * 1440, 2)), weather, start=JULY)
    assert 29.0 < temps.min() and temps.max() < 40.0


@pytest.mark.parametrize("name", ["paper", "synthetic_plant"])
def test_fan2_flow_ratio_scales_fan_2s_air_only(name, weather):
    """r = fan2_flow_ratio: fan 2 alone moves r times fan 1's air at the same power, fan 1 alone as with r = 1."""
    tower = PRESETS[name]
    unequal = tower.replace(fan2_flow_ratio=0.7).as_vector()
    params = tower.as_vector()
    power_w = 0.8 * tower.fan_power_max_kw * 1e3
    factor, _ = physics.inlet_air(weather.dry_bulb_c[JULY], weather.hum_ratio[JULY], weather.pressure_pa[JULY], params)

    def flow(fan1_w, fan2_w, vector):
        return physics.dry_air_flow_kg_s(physics.fan_term(fan1_w, fan2_w, vector), factor, vector)

    assert flow(0.0, power_w, unequal) == pytest.approx(0.7 * flow(power_w, 0.0, unequal), rel=1e-12)
    assert flow(power_w, 0.0, unequal) == flow(power_w, 0.0, params) == flow(0.0, power_w, params)
    assert flow(power_w, power_w, unequal) == pytest.approx(1.7 / 2.0 * flow(power_w, power_w, params), rel=1e-12)
    fans = np.zeros((1440, 2))
    fans[:, 1] = tower.fan_power_max_kw
    lagging = simulate(fans, weather, preset=tower.replace(fan2_flow_ratio=0.7), start=JULY)
    assert lagging[-1] > simulate(fans, weather, preset=tower, start=JULY)[-1] + 0.1  # less air: a warmer basin


def _readme_free_convection_kg_s() -> float:
    """The README's free convection worked out by hand: 0.5 x the dry-air flow of one paper fan at
    110 kW, at 20 °C, 50 % RH, 101,325 Pa. Fan law (SPEC §2): V = (2 eta_fan eta_motor A_fr² P / (K rho))^(1/3),
    K = 6.5 + K_el + 2 (A_fr / A_fan)², A_fan = pi d_fan² / 4; dry air m_a = rho V / (1 + W).
    rho and W from psychrolib, the test oracle."""
    pressure, temp = 101_325.0, 20.0
    hum_ratio = psychrolib.GetHumRatioFromRelHum(temp, 0.5, pressure)
    density = psychrolib.GetMoistAirDensity(temp, hum_ratio, pressure)
    loss = 6.5 + 1.0 + 2.0 * (132.0 / (np.pi * 6.2**2 / 4.0)) ** 2
    volume_flow = (2.0 * 0.55 * 0.95 * 132.0**2 * 110e3 / (loss * density)) ** (1.0 / 3.0)
    return 0.5 * density * volume_flow / (1.0 + hum_ratio)


def test_free_convection_is_the_readmes_constant_floor(weather):
    """README: fans off leave 0.5 x one fan's flow at 110 kW under 20 °C / 50 % RH / 101,325 Pa, 197 kg/s,
    evaluated once and not re-evaluated with the weather."""
    expected = _readme_free_convection_kg_s()
    assert expected == pytest.approx(197.0, abs=0.5)
    params = PRESETS["paper"].as_vector()
    for minute in (0, JULY + 720, len(weather) - 1):  # a January night, a July noon, New Year's Eve
        flow, _ = _air(weather, minute, (0.0, 0.0), params)
        assert flow == pytest.approx(expected, rel=1e-12), minute


def test_fan_law_matches_its_closed_form(weather):
    tower = PRESETS["paper"]
    params = tower.as_vector()
    m = 1000
    density = psy.moist_air_density_scalar(weather.dry_bulb_c[m], weather.hum_ratio[m], weather.pressure_pa[m])
    fan_area = np.pi * 6.2**2 / 4
    loss = 6.5 + 1.0 + 2 * (132.0 / fan_area) ** 2
    volume_flow = (2 * 0.55 * 0.95 * 132.0**2 * 200e3 / (loss * density)) ** (1 / 3)
    factor, _ = physics.inlet_air(weather.dry_bulb_c[m], weather.hum_ratio[m], weather.pressure_pa[m], params)
    flow = physics.dry_air_flow_kg_s(physics.fan_term(200e3, 200e3, params), factor, params)
    assert flow == pytest.approx(2 * density * volume_flow / (1 + weather.hum_ratio[m]), rel=1e-12)
    # the authors' density exponent 1 scales the flow by rho^(-1/3)
    authors = tower.replace(density_exponent=1.0).as_vector()
    factor1, _ = physics.inlet_air(weather.dry_bulb_c[m], weather.hum_ratio[m], weather.pressure_pa[m], authors)
    flow1 = physics.dry_air_flow_kg_s(physics.fan_term(200e3, 200e3, authors), factor1, authors)
    assert flow1 == pytest.approx(flow * density ** (-1 / 3), rel=1e-12)


def test_package_design_point_and_effectiveness():
    tower = PRESETS["package"]
    params = tower.as_vector()
    pressure = 101_325.0
    hum_ratio = psy.hum_ratio_from_wet_bulb_scalar(35.0, 25.56, pressure)
    factor, enthalpy = physics.inlet_air(35.0, hum_ratio, pressure, params)
    flow = physics.dry_air_flow_kg_s(physics.fan_term(250.0, 250.0, params), factor, params)
    assert flow == pytest.approx(1.468, rel=1e-12)
    # Braun's effectiveness stays within [0, 1] and Q_t is bounded by the ideal exchange
    for basin in (20.0, 30.0, 40.0):
        heat = physics.heat_rejection_w(basin, flow, enthalpy, pressure, tower.process_heat_w, params)
        water_in = basin + tower.process_heat_w / (tower.water_flow_kg_s * 4186.0)
        ideal = flow * (psy.sat_air_enthalpy_scalar(water_in, pressure) - enthalpy)
        assert 0.0 <= heat / ideal <= 1.0


@pytest.mark.parametrize("method, order", [("euler", 1), ("rk4", 4)])
def test_integrators_converge_at_their_order(weather, rng, method, order):
    """Halving dt divides the error after a day by 2^order (Euler 1st, classic RK4 4th order), the
    error taken against RK4 at dt = 3.75 s; fans and weather are held per minute throughout."""
    fans = stepped_fans(rng, 1440, 250.0)

    def at_minute_ends(dt_s, integrator):
        per_minute = round(60.0 / dt_s)
        temps = simulate(np.repeat(fans, per_minute, axis=0), weather, basin_temp0_c=30.0, start=JULY,
                         dt_s=dt_s, method=integrator)
        return temps[per_minute - 1::per_minute]

    reference = at_minute_ends(3.75, "rk4")
    errors = [np.max(np.abs(at_minute_ends(dt_s, method) - reference)) for dt_s in (60.0, 30.0, 15.0)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 2.0**order, rtol=0.15)


def test_batched_simulation_equals_single_runs_bit_for_bit(weather, rng):
    fans = rng.uniform(0, 250, (3, 500, 2))
    starts = np.array([0, JULY, len(weather) - 100])  # the last one wraps into January
    batch = simulate(fans, weather, start=starts, basin_temp0_c=[20.0, 25.0, 30.0])
    for b in range(3):
        single = simulate(fans[b], weather, start=int(starts[b]), basin_temp0_c=[20.0, 25.0, 30.0][b])
        assert np.array_equal(batch[b], single)


def test_process_heat_series_and_dt(weather):
    fans = np.full((120, 2), 150.0)
    steady = simulate(fans, weather, basin_temp0_c=25.0, start=JULY)
    more_heat = simulate(fans, weather, basin_temp0_c=25.0, start=JULY, process_heat_w=np.full(120, 40e6))
    assert np.all(more_heat > steady)
    half = simulate(np.repeat(fans, 2, axis=0), weather, basin_temp0_c=25.0, start=JULY, dt_s=30.0)
    assert np.max(np.abs(half[1::2] - steady)) < 1e-4


@pytest.mark.parametrize("kwargs, match", [
    ({"fan_power_kw": np.full((5, 3), 100.0)}, "shape"),
    ({"fan_power_kw": np.full((5, 2), np.nan)}, "fan_power_kw must be finite"),
    ({"fan_power_kw": np.full((5, 2), -1.0)}, ">= 0"),
    ({"start": 10**7}, "start must lie"),
    ({"start": 1.5}, "start must be an int"),
    ({"method": "rk45"}, "method"),
    ({"dt_s": 0.0}, "dt_s"),
    ({"preset": "huge"}, "preset"),
    ({"process_heat_w": np.ones(4)}, "process_heat_w must broadcast"),
    ({"basin_temp0_c": np.inf}, "basin_temp0_c must be finite"),
])
def test_simulate_rejects_bad_input(weather, kwargs, match):
    call = {"fan_power_kw": np.full((5, 2), 100.0), **kwargs}
    fans = call.pop("fan_power_kw")
    error = TypeError if match == "start must be an int" else ValueError
    with pytest.raises(error, match=match):
        simulate(fans, weather, **call)


def test_preset_validation_names_the_field():
    with pytest.raises(ValueError, match="basin_volume_m3"):
        PRESETS["paper"].replace(basin_volume_m3=-1.0)
    with pytest.raises(ValueError, match="heat_rejection"):
        PRESETS["paper"].replace(heat_rejection="magic")
    with pytest.raises(ValueError, match="fan_levels_kw"):
        PRESETS["paper"].replace(fan_levels_kw=(0.0, 300.0))
    assert isinstance(PRESETS["package"], TowerPreset)
    with pytest.raises(AttributeError):
        PRESETS["paper"].basin_volume_m3 = 1.0


@pytest.mark.parametrize("preset", TOWERS)
def test_a_load_meter_is_the_same_tower_given_the_true_load(weather, rng, preset):
    """load_scale and load_offset_w: every step function takes the load as a meter gives it, and equals the
    tower without the meter given Q_p = max(s Q + b, 0), bit for bit (the offset zeroes the smallest loads)."""
    tower = get_preset(preset)
    metered = tower.replace(load_scale=0.7, load_offset_w=-0.05 * tower.process_heat_w)
    params, plain = metered.as_vector(), tower.as_vector()
    meter_w = tower.process_heat_w * rng.uniform(0.0, 1.5, 300)
    meter_w[:20] = 0.0
    true_w = np.maximum(0.7 * meter_w - 0.05 * tower.process_heat_w, 0.0)
    assert np.count_nonzero(true_w == 0.0) > 20
    fans = stepped_fans(rng, 300, tower.fan_power_max_kw, hold_minutes=30)
    start = JULY + 600
    assert np.array_equal(simulate(fans, weather, preset=metered, start=start, process_heat_w=meter_w),
                          simulate(fans, weather, preset=tower, start=start, process_heat_w=true_w))
    table = physics.inlet_air_table(weather.dry_bulb_c, weather.hum_ratio, weather.pressure_pa, plain)
    load_table_w, true_table_w = np.zeros(len(weather)), np.zeros(len(weather))
    load_table_w[start:start + 300], true_table_w[start:start + 300] = meter_w, true_w
    for k in range(0, 300, 15):
        fan1_w, fan2_w = fans[k] * 1000.0
        got = physics.advance_control_step(24.0, fan1_w, fan2_w, table, weather.pressure_pa, start + k, 15, 60.0,
                                           load_table_w, physics.METHOD_RK4, params, 25.0, 10.0, 35.0)
        want = physics.advance_control_step(24.0, fan1_w, fan2_w, table, weather.pressure_pa, start + k, 15, 60.0,
                                            true_table_w, physics.METHOD_RK4, plain, 25.0, 10.0, 35.0)
        # T_b, Q_t, m_a, the band integrals and the end rate; the mean Q_p is reported as given
        assert got[:6] == want[:6]
        args = (fan1_w, fan2_w, weather.dry_bulb_c[start + k], weather.hum_ratio[start + k],
                weather.pressure_pa[start + k])
        assert physics.steady_basin_temp_c(*args, meter_w[k], params) == physics.steady_basin_temp_c(
            *args, true_w[k], plain)
    assert physics.true_load_w(1.0e6, PRESETS["paper"].as_vector()) == 1.0e6  # true loads pass unchanged
