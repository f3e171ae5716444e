"""The "merkel" heat rejection (issue 38): the kernel against scipy's quad and brentq with psychrolib's h_sat, its
physics (bounds, monotonicity, e-NTU within a few %, the fallback continuous), torch equal to numba, the envs and
a GreyBox and a calibration on a Merkel tower."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import psychrolib
import pytest
import torch
from scipy.integrate import quad
from scipy.optimize import brentq, minimize_scalar

import coolingtower_env  # noqa: F401  (registers the envs)
from coolingtower_env.data.generate import generate_dataset
from coolingtower_env.tower import physics
from coolingtower_env.tower import psychrometrics as psy
from coolingtower_env.tower.presets import TowerPreset, load_preset, save_preset
from helpers import MERKEL_PACKAGE, MERKEL_PLANT, gapped_plant_log
from surrogates import torch_physics as tp
from surrogates.calibration import STRUCTURES, calibrate
from surrogates.greybox import GreyBox, calibration_names, parameter_names

psychrolib.SetUnitSystem(psychrolib.SI)
torch.set_num_threads(1)

PRESSURE_PA = 101_325.0


def _inlet(dry_bulb_c: float, rel_humidity: float, pressure_pa: float = PRESSURE_PA) -> tuple[float, float, float]:
    """(humidity ratio, enthalpy [J/kg_da], wet bulb [°C]) of the inlet air, by psychrolib."""
    hum_ratio = psychrolib.GetHumRatioFromRelHum(dry_bulb_c, rel_humidity, pressure_pa)
    wet_bulb = psychrolib.GetTWetBulbFromHumRatio(dry_bulb_c, hum_ratio, pressure_pa)
    return hum_ratio, psychrolib.GetMoistAirEnthalpy(dry_bulb_c, hum_ratio), wet_bulb


def _heat(tower: TowerPreset, basin_c: float, flow_kg_s: float, enthalpy: float, load_w: float,
          pressure_pa: float = PRESSURE_PA) -> float:
    return physics.heat_rejection_w(basin_c, flow_kg_s, enthalpy, pressure_pa, load_w, tower.as_vector())


def _reference_heat_w(tower: TowerPreset, basin_c: float, flow_kg_s: float, enthalpy: float, load_w: float,
                      pressure_pa: float = PRESSURE_PA) -> float:
    """Merkel's Q_t [W] by scipy: quad for the integral, brentq for T_wo, psychrolib's h_sat (no project numerics)."""
    capacity = tower.water_flow_kg_s * tower.water_specific_heat_j_kg_k
    water_in = basin_c + load_w / capacity
    slope = capacity / flow_kg_s
    merkel_number = tower.ntu_c * (tower.water_flow_kg_s / flow_kg_s) ** tower.ntu_n

    def sat(temp_c: float) -> float:
        return psychrolib.GetSatAirEnthalpy(temp_c, pressure_pa)

    def excess(range_k: float) -> float:
        water_out = water_in - range_k
        integral, _ = quad(lambda t: tower.water_specific_heat_j_kg_k / (sat(t) - enthalpy - slope * (t - water_out)),
                           water_out, water_in, epsabs=0.0, epsrel=1e-12, limit=200)
        return integral - merkel_number

    def least_force(range_k: float) -> float:
        """The driving force's minimum over the fill (it is convex in T: one minimum, maybe inside)."""
        water_out = water_in - range_k
        lowest = minimize_scalar(lambda t: sat(t) - enthalpy - slope * (t - water_out), bounds=(water_out, water_in),
                                 method="bounded", options={"xatol": 1e-10})
        return min(lowest.fun, sat(water_out) - enthalpy, sat(water_in) - enthalpy - slope * range_k)

    # the range ends where the driving force first vanishes somewhere (a pinch), at the latest where the air would
    # leave saturated at T_wi
    top = (sat(water_in) - enthalpy) / slope
    if least_force(top) < 0:
        top = brentq(least_force, 1e-9 * top, top, xtol=1e-13)
    return capacity * brentq(excess, 1e-9 * top, top * (1.0 - 1e-9), xtol=1e-14, rtol=1e-14)


# (tower, dry bulb [°C], RH, T_b [°C], air flow / design, load / design)
OPERATING_POINTS = {
    "cool dry, design air, load": (MERKEL_PACKAGE, 10.0, 0.3, 18.0, 1.0, 1.0),
    "warm humid, design air, load": (MERKEL_PACKAGE, 32.0, 0.8, 31.0, 1.0, 1.0),
    "warm dry, free convection, load": (MERKEL_PACKAGE, 30.0, 0.2, 28.0, 0.1, 1.0),
    "cool humid, high air, no load": (MERKEL_PACKAGE, 8.0, 0.9, 15.0, 1.2, 0.0),
    "hot humid, low air, no load": (MERKEL_PACKAGE, 35.0, 0.6, 33.0, 0.3, 0.0),
    "plant, mild, design air, 1.3 x load": (MERKEL_PLANT, 20.0, 0.5, 24.0, 1.0, 1.3),
    "plant, warm humid, low air, load": (MERKEL_PLANT, 28.0, 0.85, 30.0, 0.3, 1.0),
    "plant, cool dry, high air, half load": (MERKEL_PLANT, 5.0, 0.4, 12.0, 1.2, 0.5),
}


def _point(name: str) -> tuple[TowerPreset, float, float, float, float]:
    """(tower, T_b, air flow [kg/s], inlet enthalpy, load [W]) of an operating point."""
    tower, dry_bulb, rel_humidity, basin, flow_fraction, load_fraction = OPERATING_POINTS[name]
    _, enthalpy, _ = _inlet(dry_bulb, rel_humidity)
    return tower, basin, flow_fraction * tower.design_air_flow_kg_s, enthalpy, load_fraction * tower.process_heat_w


@pytest.mark.parametrize("name", OPERATING_POINTS)
def test_the_kernel_equals_quad_and_brentq(name):
    tower, basin, flow, enthalpy, load = _point(name)
    reference = _reference_heat_w(tower, basin, flow, enthalpy, load)
    assert reference > 0.0
    assert _heat(tower, basin, flow, enthalpy, load) == pytest.approx(reference, rel=1e-6)


def test_more_air_and_more_ntu_reject_more_heat_within_the_ideal_limits():
    for name in OPERATING_POINTS:
        tower, dry_bulb, rel_humidity, basin, _, load_fraction = OPERATING_POINTS[name]
        _, enthalpy, wet_bulb = _inlet(dry_bulb, rel_humidity)
        load = load_fraction * tower.process_heat_w
        capacity = tower.water_flow_kg_s * tower.water_specific_heat_j_kg_k
        water_in = basin + load / capacity
        flows = np.linspace(0.1, 2.0, 12) * tower.design_air_flow_kg_s
        heats = np.array([_heat(tower, basin, flow, enthalpy, load) for flow in flows])
        assert np.all(np.diff(heats) > 0), name
        potential = psychrolib.GetSatAirEnthalpy(water_in, PRESSURE_PA) - enthalpy
        # the air leaving saturated at the hot water, and the water cooled to the wet bulb
        assert np.all((heats > 0) & (heats <= flows * potential) & (heats <= capacity * (water_in - wet_bulb))), name
        by_ntu = [_heat(tower.replace(ntu_c=c), basin, tower.design_air_flow_kg_s, enthalpy, load)
                  for c in (0.5, 1.0, 2.0, 4.0, 8.0)]
        assert np.all(np.diff(by_ntu) > 0), name


def test_merkel_and_effectiveness_ntu_agree_within_a_few_percent():
    """At the same c and n at typical points (design air, a warm and a cool day, the design load) the two
    models differ by the curvature of h_sat that e-NTU's chord ignores: 0.5-1.8 % here, e-NTU the higher."""
    ratios = []
    for tower in (MERKEL_PACKAGE, MERKEL_PLANT):
        braun = tower.replace(heat_rejection="effectiveness_ntu")
        for dry_bulb, rel_humidity, approach_k in ((30.0, 0.5, 5.0), (15.0, 0.6, 6.0), (22.0, 0.7, 4.0)):
            _, enthalpy, wet_bulb = _inlet(dry_bulb, rel_humidity)
            args = (wet_bulb + approach_k, tower.design_air_flow_kg_s, enthalpy, tower.process_heat_w)
            ratios.append(_heat(braun, *args) / _heat(tower, *args))
    assert np.all(np.abs(np.array(ratios) - 1.0) < 0.05), ratios
    assert np.all(np.array(ratios) > 1.0), ratios


def test_the_fallback_where_the_air_cannot_cool_the_water_is_continuous():
    """T_b swept across the point where h_in = h_sat(T_wi): below it Q_t is e-NTU's (negative), above it Merkel's;
    both vanish there, so the sweep shows no jump (each step's change stays near its neighbours')."""
    tower = MERKEL_PACKAGE
    _, enthalpy, _ = _inlet(30.0, 0.7)
    load = 0.5 * tower.process_heat_w
    capacity = tower.water_flow_kg_s * tower.water_specific_heat_j_kg_k
    threshold_c = brentq(lambda t: psy.sat_air_enthalpy_scalar(t + load / capacity, PRESSURE_PA) - enthalpy, 0.0, 60.0)
    basins = threshold_c + np.linspace(-0.02, 0.02, 401)
    flow = tower.design_air_flow_kg_s
    heats = np.array([_heat(tower, basin, flow, enthalpy, load) for basin in basins])
    potentials = np.array([psy.sat_air_enthalpy_scalar(b + load / capacity, PRESSURE_PA) for b in basins]) - enthalpy
    assert heats[0] < 0 < heats[-1] and np.all(np.sign(heats) == np.sign(potentials))
    assert np.all(np.abs(heats) <= flow * np.abs(potentials))
    steps = np.abs(np.diff(heats))
    assert steps.max() <= 1.5 * np.median(steps)


def test_the_heat_is_finite_wherever_the_other_modes_are():
    """Random states beyond the envs' range (T_b -60 to 85 °C, dry bulb -40 to 50 °C, 80-105 kPa, any humidity,
    5 % to 3 x the design air, loads 0 to 2 x design): Merkel's Q_t is finite wherever e-NTU's is (which fails
    near boiling, where saturated air stops being defined)."""
    rng = np.random.default_rng(7)
    n = 4000
    basin, dry_bulb = rng.uniform(-60.0, 85.0, n), rng.uniform(-40.0, 50.0, n)
    pressure = rng.uniform(80e3, 105e3, n)
    enthalpy = psy.moist_air_enthalpy(dry_bulb, psy.hum_ratio_from_rel_humidity(dry_bulb, rng.uniform(0.01, 1.0, n),
                                                                                 pressure))
    flow = MERKEL_PACKAGE.design_air_flow_kg_s * rng.uniform(0.05, 3.0, n)
    load = MERKEL_PACKAGE.process_heat_w * rng.uniform(0.0, 2.0, n)
    braun = MERKEL_PACKAGE.replace(heat_rejection="effectiveness_ntu")
    finite = 0
    for i in range(n):
        args = (basin[i], flow[i], enthalpy[i], load[i], pressure[i])
        if math.isfinite(_heat(braun, *args)):
            finite += 1
            assert math.isfinite(_heat(MERKEL_PACKAGE, *args)), args
    assert finite > 0.95 * n


def _grid() -> list[np.ndarray]:
    """T_b, air flow, weather and load on a grid of the plant's Merkel tower: the states of the torch checks."""
    tower = MERKEL_PLANT
    rows = []
    for basin, flow_fraction, (dry_bulb, rel_humidity), load_fraction in itertools.product(
            (8.0, 20.0, 32.0, 45.0), (0.1, 0.5, 1.0, 1.6), ((0.0, 0.5), (15.0, 0.9), (30.0, 0.3), (38.0, 0.8)),
            (0.0, 1.0, 2.0)):
        _, enthalpy, _ = _inlet(dry_bulb, rel_humidity)
        rows.append((basin, flow_fraction * tower.design_air_flow_kg_s, enthalpy, PRESSURE_PA,
                     load_fraction * tower.process_heat_w))
    return [np.array(column) for column in zip(*rows)]


def test_torch_equals_numba_and_its_gradient_the_finite_difference():
    tower, params = MERKEL_PLANT, MERKEL_PLANT.as_vector()
    basin, flow, enthalpy, pressure, load = _grid()
    expected = np.array([physics.heat_rejection_w(*row, params) for row in zip(basin, flow, enthalpy, pressure, load)])
    assert np.any(expected < 0) and np.any(expected > 0)  # both branches: Merkel and the fallback
    temp = torch.tensor(basin, dtype=torch.float64, requires_grad=True)
    got = tp.heat_rejection_w(temp, *(torch.tensor(a, dtype=torch.float64) for a in (flow, enthalpy, pressure, load)),
                              torch.as_tensor(params))
    np.testing.assert_allclose(got.detach().numpy(), expected, rtol=1e-9, atol=1e-9 * tower.process_heat_w)
    (gradient,) = torch.autograd.grad(got.sum(), temp)
    step_k = 1e-5
    central = np.array([(physics.heat_rejection_w(b + step_k, *row, params)
                         - physics.heat_rejection_w(b - step_k, *row, params)) / (2 * step_k)
                        for b, *row in zip(basin, flow, enthalpy, pressure, load)])
    assert torch.isfinite(gradient).all()
    np.testing.assert_allclose(gradient.numpy(), central, rtol=1e-5, atol=1e-6 * np.abs(central).max())


def test_a_merkel_preset_round_trips_and_the_env_runs_it(tmp_path):
    path = save_preset(MERKEL_PACKAGE, tmp_path / "merkel.json")
    assert load_preset(path) == MERKEL_PACKAGE
    assert parameter_names(MERKEL_PACKAGE) == ("airflow_scale", "ntu_c", "thermal_mass_scale")
    assert calibration_names(MERKEL_PACKAGE) == ("airflow_scale", "fan2_flow_ratio", "natural_flow_scale", "ntu_c",
                                                 "ntu_n", "fouling_per_30d", "thermal_mass_scale")
    env = gym.make("CoolingTower-v0", preset=str(path))
    env.reset(seed=3)
    braun = gym.make("CoolingTower-v0", preset=MERKEL_PACKAGE.replace(heat_rejection="effectiveness_ntu"))
    braun.reset(seed=3)
    for _ in range(8):
        _, _, _, _, info = env.step(np.array([0.2, 0.1], dtype=np.float32))
        _, _, _, _, braun_info = braun.step(np.array([0.2, 0.1], dtype=np.float32))
    assert 0 < info["heat_rejection_w"] != braun_info["heat_rejection_w"]
    assert info["heat_rejection_w"] == pytest.approx(braun_info["heat_rejection_w"], rel=0.05)


def test_greybox_fits_a_merkel_towers_own_data_back(weather):
    frame = generate_dataset(schedule="rich", days=3, seed=2, preset=MERKEL_PACKAGE, weather=weather,
                             start=200 * 1440)
    model = GreyBox(MERKEL_PACKAGE).fit(frame)
    truth = {"airflow_scale": 1.0, "ntu_c": MERKEL_PACKAGE.ntu_c, "thermal_mass_scale": 1.0}
    for name, value in truth.items():
        assert model.parameters[name] == pytest.approx(value, rel=0.01), model.parameters
    assert model.fit_report["rmse_k"] == pytest.approx(0.05, rel=0.1)  # the measurement noise


@pytest.mark.parametrize("structures", [("merkel",), ("merkel", "merkel"), ("merkel", "poppe")])
def test_auto_needs_two_or_more_known_structures(structures):
    with pytest.raises(ValueError, match="structures must be two or more different ones"):
        calibrate(gapped_plant_log(MERKEL_PLANT, 1, 0.5), rated_fan_kw=11.0, heat_rejection="auto",
                  structures=structures)


def test_heat_rejection_auto_scores_three_structures_and_picks_merkel_on_a_merkel_plant():
    """Six days of the plant's Merkel tower (chiller load, Sand Point weather, 0.05 K noise; the held-out day and a
    half after a gap): auto fits each structure and the Merkel one wins on the validation day (0.051 K against
    e-NTU's 0.066 K and the saturated structure's 2.3 K when written), its c and n near the truth's."""
    _, report, _ = calibrate(gapped_plant_log(MERKEL_PLANT, 6, 3.5), rated_fan_kw=11.0,
                             water_flow_kg_s=MERKEL_PLANT.water_flow_kg_s,
                             heat_rejection="auto", structures=STRUCTURES, bootstrap=0)
    candidates = report["structure"]["candidates"]
    assert set(candidates) == set(STRUCTURES) == {"effectiveness_ntu", "saturated_hot_water", "merkel"}
    assert report["structure"]["chosen"] == "merkel" == report["nameplate"]["heat_rejection"]
    rmse = {mode: entry["validation_rmse_k"] for mode, entry in candidates.items()}
    assert rmse["merkel"] < 0.9 * rmse["effectiveness_ntu"] < rmse["saturated_hot_water"]
    assert report["preset"]["heat_rejection"] == "merkel"
    assert report["fitted"]["ntu_c"]["value"] == pytest.approx(MERKEL_PLANT.ntu_c, rel=0.05)
    assert report["fitted"]["ntu_n"]["value"] == pytest.approx(MERKEL_PLANT.ntu_n, abs=0.05)
