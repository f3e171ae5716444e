"""Uncertainty that is true and a calibration that survives bad days (issues 36 and 38): the covariance,
the correlations, the AR(1) inflation, unknowns at a bound or without sensitivity, the day bootstrap, the
exclusion of days by rule and by hand, and the structure chosen on validation days."""

from __future__ import annotations

import datetime as dt
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from coolingtower.cli import main
from coolingtower_env import PRESETS, load_weather, simulate
from coolingtower_env.data.format import save_dataset
from coolingtower_env.data.generate import generate_dataset
from coolingtower_env.plant.faults import first_order_lag
from helpers import SAND_POINT, gapped_plant_log
import surrogates.calibration as calibration_module
from surrogates.calibration import _non_identifiable, _structure_checked, calibrate
from surrogates.exclusion import (NEIGHBOUR_SHARE, STUCK_MIN_MINUTES, drop_rows, excluded_days, excluded_intervals,
                                  exclusion_mask, flagged, parse_interval, stuck_spans)
from surrogates.greybox import GreyBox
from surrogates.uncertainty import correlation, covariance

TRUTH = PRESETS["synthetic_plant"]
BAD_DAYS = [dt.date(2017, 6, 3), dt.date(2017, 6, 4), dt.date(2017, 6, 5)]


def _plant(days: float, gap_from_day: float, seed: int = 5, noise_std_k: float = 0.05):
    """The synthetic plant's log with a gap (:func:`helpers.gapped_plant_log`)."""
    return gapped_plant_log(TRUTH, days, gap_from_day, seed, noise_std_k)


def _resimulated(frame, truth, fans=None, noise=None):
    """``frame`` with T_b simulated anew for ``truth`` (and ``fans`` if given), per segment."""
    out = frame.copy()
    out.attrs["metadata"] = frame.attrs["metadata"]
    weather = load_weather(SAND_POINT)
    fans = frame[["fan1_kw", "fan2_kw"]].to_numpy() if fans is None else fans
    rows = frame["segment"].to_numpy()
    for segment in np.unique(rows):
        part = np.flatnonzero(rows == segment)
        temps = simulate(fans[part], weather, preset=truth, start=int(weather.index_of(frame["time"].iloc[part[0]])),
                         process_heat_w=frame["process_heat_w"].to_numpy()[part])
        out.loc[part, "basin_temp_c"] = temps
        out.loc[part, "basin_temp_noisy_c"] = temps + np.random.default_rng(int(segment)).normal(0, 0.05, len(part))
    out[["fan1_kw", "fan2_kw"]] = fans
    return out


@pytest.fixture(scope="module")
def plant_frame():
    return _plant(6, 3.5)


@pytest.fixture(scope="module")
def plant_fit(plant_frame):
    """The five unknowns reported, none held (so every correlation of the fit is there)."""
    return calibrate(plant_frame, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s,
                     fix_non_identifiable=False, bootstrap=0)


# ------------------------------------------------------------------ covariance and correlations
def test_a_straight_line_fit_has_the_correlation_computed_by_hand():
    """y = a + b x at x = 0, 1, 2, 3: JᵀJ = [[4, 6], [6, 14]], its inverse [[0.7, -0.3], [-0.3, 0.2]],
    so corr(a, b) = -0.3 / sqrt(0.7 x 0.2) = -3 / sqrt(14)."""
    jacobian = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0], [1.0, 3.0]])
    cov = covariance(jacobian, 0.25)
    np.testing.assert_allclose(cov.matrix, 0.25 * np.array([[0.7, -0.3], [-0.3, 0.2]]), rtol=1e-12)
    np.testing.assert_allclose(correlation(cov), [[1.0, -3 / math.sqrt(14)], [-3 / math.sqrt(14), 1.0]], rtol=1e-12)
    assert cov.determined.all() and cov.rank == 2


def test_a_degenerate_jacobian_gives_a_psd_covariance_and_names_what_the_data_do_not_fix(rng):
    """Columns: a, b, a + b (exactly, as from a sum the data fix), and one with no sensitivity: the pseudo-
    inverse of JᵀJ would give all four small variances; three are undetermined, the fourth stays."""
    a, b, c = rng.normal(size=(3, 500))
    jacobian = np.stack([a, b, a + b, np.zeros(500), c], axis=1)
    cov = covariance(jacobian, 1.0)
    assert cov.determined.tolist() == [False, False, False, False, True]
    # what is not fixed: one combination of a, b and a + b (their shares sum to 1), all of the zero column
    assert cov.null_weight[3] == 1.0 and cov.null_weight[4] < 1e-12
    assert (0 < cov.null_weight[:3]).all() and cov.null_weight[:3].sum() == pytest.approx(1.0, rel=1e-9)
    assert cov.null_weight[2] == pytest.approx(0.5, abs=0.05)  # a + b has twice the others' column norm squared
    assert np.isnan(cov.matrix[:4]).all() and np.isnan(cov.matrix[:, :4]).all()
    # c's variance is that of the full-rank fit on the columns a, b, c (the same range)
    reduced = np.stack([a, b, c], axis=1)
    assert cov.matrix[4, 4] == pytest.approx(np.linalg.inv(reduced.T @ reduced)[2, 2], rel=1e-9)
    # nearly degenerate but determined: a correlation near 1, inside [-1, 1], PSD
    near = covariance(np.stack([a, -a + 1e-3 * b, c], axis=1), 1.0)
    assert near.determined.all()
    assert np.linalg.eigvalsh(near.matrix).min() >= -1e-12 * np.abs(near.matrix).max()
    corr = correlation(near)
    # columns a and -a: the estimates move together (their correlation is near +1)
    assert 0.999 < corr[0, 1] <= 1.0 and np.array_equal(corr, corr.T) and np.all(np.diag(corr) == 1.0)


def _assert_correlations(correlations: dict, std_errors: dict) -> None:
    """Every reported correlation in [-1, 1], symmetric, 1 on the diagonal; None exactly in the rows of a
    parameter without a standard error."""
    for a in std_errors:
        for b in std_errors:
            value = correlations[a][b]
            assert (value is None) == (std_errors[a] is None or std_errors[b] is None), (a, b, value)
            assert value is None or -1.0 <= value <= 1.0, (a, b, value)
            assert value == correlations[b][a], (a, b)
        assert correlations[a][a] == (None if std_errors[a] is None else 1.0), a


def _std_errors(report: dict) -> dict:
    return {field: entry["std_error"] for field, entry in report["fitted"].items()}


def test_the_calibrations_correlations_lie_in_the_unit_interval(plant_fit):
    _, report, _ = plant_fit
    fields = list(report["fitted"])
    _assert_correlations(report["correlation"], _std_errors(report))
    large = {tuple(pair["pair"]): pair["correlation"] for pair in report["correlated_pairs"]}
    # the pairs listed are exactly the matrix's entries beyond 0.95, with their values
    assert large == {(a, b): report["correlation"][a][b] for i, a in enumerate(fields) for b in fields[i + 1:]
                     if abs(report["correlation"][a][b]) > 0.95}
    assert large  # the design air flow and c trade off on this plant: the test has a large one to check


def _log_jacobian(model: GreyBox, frame, step: float = 1e-5) -> np.ndarray:
    """Central differences of the fit's residuals in ln(value) of each unknown, by the test's own hand."""
    columns = []
    for name in model.names:
        pair = []
        for sign in (1.0, -1.0):
            values = {**model.parameters, name: model.parameters[name] * math.exp(sign * step)}
            pair.append(GreyBox(model.preset, parameters=values, unknowns=model.names)
                        .stretch_residuals(frame, segment_minutes=720)[1])
        columns.append((pair[0] - pair[1]) / (2 * step))
    return np.stack(columns, axis=1)


def test_a_two_unknown_fit_reports_the_correlation_and_errors_of_its_jacobian(weather):
    """Two unknowns: corr = -m12 / sqrt(m11 m22) of M = JᵀJ, std(ln v1) = s sqrt(m22 / det M)."""
    frame = generate_dataset(schedule="rich", days=2, seed=11, preset="paper", weather=weather, start=40 * 1440)
    model = GreyBox("paper", unknowns=("airflow_scale", "thermal_mass_scale")).fit(frame, segment_minutes=720)
    jacobian = _log_jacobian(model, frame)
    (m11, m12), (_, m22) = jacobian.T @ jacobian
    residual = model.stretch_residuals(frame, segment_minutes=720)[1]
    s2 = residual @ residual / (residual.size - 2)
    report = model.fit_report
    assert report["correlation"]["airflow_scale"]["thermal_mass_scale"] == pytest.approx(-m12 / math.sqrt(m11 * m22),
                                                                                         abs=1e-4)
    assert report["std_error_iid"]["airflow_scale"] == pytest.approx(
        model.parameters["airflow_scale"] * math.sqrt(s2 * m22 / (m11 * m22 - m12**2)), rel=1e-3)
    _assert_correlations(report["correlation"], report["std_error"])


# ------------------------------------------------------------------ the AR(1) inflation and the bootstrap
@pytest.fixture(scope="module")
def ar1_fit(weather):
    """Ten days of the paper tower measured with AR(1) noise: lag-1 correlation 0.6, std 0.05 K."""
    frame = generate_dataset(schedule="rich", days=10, seed=12, preset="paper", weather=weather, start=60 * 1440,
                             noise_std_k=0.0)
    rng = np.random.default_rng(3)
    phi, noise = 0.6, np.empty(len(frame))
    shocks = rng.normal(0.0, 0.05 * math.sqrt(1 - 0.6**2), len(frame))
    noise[0] = rng.normal(0.0, 0.05)
    for t in range(1, len(frame)):
        noise[t] = phi * noise[t - 1] + shocks[t]
    frame["basin_temp_noisy_c"] = frame["basin_temp_c"] + noise
    return frame, GreyBox("paper").fit(frame, segment_minutes=720)


def test_the_standard_errors_are_inflated_by_the_ar1_formula(ar1_fit):
    _, model = ar1_fit
    report = model.fit_report
    rho = report["residual_lag1_autocorrelation"]
    assert rho == pytest.approx(0.6, abs=0.03)  # the noise's own, the right model leaves only it
    factor = math.sqrt((1 + rho) / (1 - rho))
    assert factor == pytest.approx(2.0, rel=0.1) and report["std_inflation"] == pytest.approx(factor, rel=1e-12)
    for name in model.names:
        assert report["std_error"][name] == pytest.approx(factor * report["std_error_iid"][name], rel=1e-12), name


def test_the_bootstrap_over_days_agrees_with_the_inflated_errors(ar1_fit):
    frame, model = ar1_fit
    boot = model.bootstrap(frame, n_resamples=100, seed=4)
    assert boot["n_days"] == 10 and boot["refit"] is False
    for name in model.names:
        ratio = boot["std_error"][name] / model.fit_report["std_error"][name]
        assert 0.5 < ratio < 1.6, (name, ratio)  # 100 resamples of 10 days: a loose band, but the iid errors
        assert boot["std_error"][name] > 1.2 * model.fit_report["std_error_iid"][name]  # are 2x too small
    assert model.bootstrap(frame, n_resamples=100, seed=4) == boot  # seeded: bit for bit
    refitted = model.bootstrap(frame, n_resamples=5, seed=4, refit=True)
    stepped = model.bootstrap(frame, n_resamples=5, seed=4)
    for name in model.names:  # the Gauss-Newton step is the refit to first order
        assert stepped["std_error"][name] == pytest.approx(refitted["std_error"][name], rel=0.1), name


# ------------------------------------------------------------------ bounds and sensitivity
def test_an_unknown_at_its_bound_is_never_called_identifiable(plant_frame):
    """A basin of 600 m³ (the nameplate guesses 25.6, the bound is 20x that): the volume runs to its bound."""
    heavy = _resimulated(plant_frame, TRUTH.replace(basin_volume_m3=600.0))
    _, report, _ = calibrate(heavy, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s,
                             fix_non_identifiable=False, bootstrap=0)
    volume = report["fitted"]["basin_volume_m3"]
    assert volume["value"] == pytest.approx(volume["bounds"][1], rel=1e-5)
    assert volume["status"] == "at bound" and not volume["identifiable"] and "bound" in volume["why_not"]
    assert volume["std_error"] is None and "basin_volume_m3" not in report["identifiability"]["identifiable"]
    _assert_correlations(report["correlation"], _std_errors(report))
    # by design: held at the nameplate start, the rest refitted, and the report says so
    _, held, _ = calibrate(heavy, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, bootstrap=0)
    volume = held["fitted"]["basin_volume_m3"]
    assert volume["status"] == "fixed" and volume["value"] == volume["initial"] and not volume["identifiable"]
    assert "bound" in held["identifiability"]["fixed"]["basin_volume_m3"]["why"]
    assert held["fitted"]["ntu_c"]["value"] != report["fitted"]["ntu_c"]["value"]


def test_an_unknown_without_sensitivity_has_no_standard_error(plant_frame):
    """Fans never below 40 %: the air flow never falls to the free-convection floor, so nothing depends on it."""
    fans = np.random.default_rng(2).uniform(4.4, 11.0, (len(plant_frame), 2))
    busy = _resimulated(plant_frame, TRUTH, fans=fans)
    _, report, _ = calibrate(busy, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s,
                             fix_non_identifiable=False, bootstrap=0)
    floor = report["fitted"]["natural_air_flow_kg_s"]
    assert floor["status"] == "insensitive" and floor["std_error"] is None and not floor["identifiable"]
    _assert_correlations(report["correlation"], _std_errors(report))
    _, held, _ = calibrate(busy, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, bootstrap=0)
    assert held["fitted"]["natural_air_flow_kg_s"]["status"] == "fixed"
    assert "do not depend" in held["identifiability"]["fixed"]["natural_air_flow_kg_s"]["why"]


def test_the_other_one_of_a_correlated_pair_is_held_relative_to_it():
    """NTU c and the meter's scale at +0.998 (the faulty plant's e-NTU fit with its meter): c, the worse determined,
    is held, and the scale is then a value relative to c's nameplate start, never identifiable on its own."""
    names = ("ntu_c", "load_scale", "ntu_n")
    correlation = {a: {b: 1.0 if a == b else 0.1 for b in names} for a in names}
    correlation["ntu_c"]["load_scale"] = correlation["load_scale"]["ntu_c"] = 0.998
    model = SimpleNamespace(names=names, fit_report={
        "at_bound": [], "insensitive": [], "null_space_weight": dict.fromkeys(names, 0.0), "correlation": correlation,
        "relative_std": {"ntu_c": 0.2, "load_scale": 0.01, "ntu_n": 0.05}})
    held, given = _non_identifiable(model)
    assert list(held) == ["ntu_c"] and "+0.998 with load_scale" in held["ntu_c"]
    assert given == {"load_scale": "ntu_c"}


def test_holding_a_guess_leaves_the_rest_no_better_known(monkeypatch):
    """A stand-in fit: NTU c and the meter's scale at +0.998, so c is held at its nameplate start; n moved with c
    (+0.90), and its standard error falls from 0.05 to 0.02 once c is held, only because c's error is no longer
    counted. Its reported error is the larger one, 0.05: 6.7 % of -0.75, not identifiable; the volume, which did
    not move with c, keeps its refit's error."""
    names = ("ntu_c", "load_scale", "ntu_n", "thermal_mass_scale")

    class Fit:
        def __init__(self, start, unknowns):
            self.names = unknowns

        def fit(self, rows, fixed=None, **kwargs):
            held = "ntu_c" in (fixed or {})
            free = [name for name in self.names if not (held and name == "ntu_c")]
            correlation = {a: {b: (1.0 if a == b else 0.1) if a in free and b in free else None for b in self.names}
                           for a in self.names}
            if not held:
                correlation["ntu_c"]["load_scale"] = correlation["load_scale"]["ntu_c"] = 0.998
                correlation["ntu_c"]["ntu_n"] = correlation["ntu_n"]["ntu_c"] = 0.90
            std = {"ntu_c": None if held else 0.3, "load_scale": 0.01, "ntu_n": 0.02 if held else 0.05,
                   "thermal_mass_scale": 0.01}
            self.parameters = {"ntu_c": 1.0, "load_scale": 0.7, "ntu_n": -0.75, "thermal_mass_scale": 1.0}
            self.fit_report = {"at_bound": [], "insensitive": [], "null_space_weight": dict.fromkeys(self.names, 0.0),
                               "correlation": correlation, "std_error": std, "initial": dict(self.parameters),
                               "relative_std": {name: abs((std[name] or 0.0) / self.parameters[name])
                                                for name in self.names}}

    monkeypatch.setattr(calibration_module, "GreyBox", Fit)
    model, fixed_why, given, free_std = calibration_module._identified_fit(
        SimpleNamespace(), TRUTH, names, stretch_minutes=360, loss="linear", f_scale_k=0.5, fix=True)
    assert list(fixed_why) == ["ntu_c"] and given == {"load_scale": "ntu_c"}
    assert free_std["ntu_n"] == (0.05, "ntu_c")
    physical = calibration_module._physical(model, TRUTH, fixed_why, given, free_std, None)
    assert physical["ntu_n"]["std_error"] == pytest.approx(0.05) and not physical["ntu_n"]["identifiable"]
    assert "6.7% of the value (its fit's with ntu_c free)" in physical["ntu_n"]["why_not"]
    assert physical["basin_volume_m3"]["std_error"] == pytest.approx(0.01 * TRUTH.basin_volume_m3)
    assert physical["basin_volume_m3"]["identifiable"]
    # a day bootstrap that spreads the volume 6x wider: its error is the bootstrap's, 6 %, not identifiable; one
    # narrower than the covariance's leaves that one
    boot = {"std_error": {"thermal_mass_scale": 0.06, "load_scale": 0.001, "ntu_n": 0.01}}
    physical = calibration_module._physical(model, TRUTH, fixed_why, given, free_std, boot)
    volume = physical["basin_volume_m3"]
    assert volume["std_error"] == pytest.approx(0.06 * TRUTH.basin_volume_m3) and volume["std_error_from"] == "bootstrap"
    assert volume["std_error_covariance"] == pytest.approx(0.01 * TRUTH.basin_volume_m3) and not volume["identifiable"]
    assert "6.0% of the value (the bootstrap's)" in volume["why_not"]
    assert physical["ntu_n"]["std_error"] == pytest.approx(0.05) and physical["ntu_n"]["std_error_from"] == "covariance"


@pytest.mark.parametrize("lag_fitted_min", [0.05, 0.9])
def test_a_sensor_lag_the_data_do_not_fix_is_held_at_none_and_a_tower_unknown_at_its_start(monkeypatch,
                                                                                           lag_fitted_min):
    """A stand-in fit where the lag and NTU c are not identifiable (NTU c where it started): the refit holds c at its
    nameplate start, and the sensor at its nameplate, no lag (the lower bound), not at the few minutes its fit starts
    from. When the fit left both where they are held (the lag at its floor), the refit starts from the first fit's
    volume; else from the nameplate."""
    names = ("ntu_c", "thermal_mass_scale", "sensor_lag_min")
    fixed_seen, starts = [], []

    class Fit:
        def __init__(self, start, unknowns):
            self.names = unknowns

        def fit(self, rows, fixed=None, initial=None, **kwargs):
            fixed_seen.append(dict(fixed or {}))
            starts.append(dict(initial))
            self.parameters = {**initial, "thermal_mass_scale": 2.0 * initial["thermal_mass_scale"],
                               "sensor_lag_min": lag_fitted_min, **(fixed or {})}
            self.fit_report = {"at_bound": [] if fixed else ["ntu_c", "sensor_lag_min"], "insensitive": [],
                               "null_space_weight": dict.fromkeys(self.names, 0.0),
                               "correlation": {a: {b: float(a == b) for b in self.names} for a in self.names},
                               "std_error": {name: None if name in (fixed or {}) else 0.001 for name in self.names},
                               "initial": dict(initial), "relative_std": dict.fromkeys(self.names, 0.001)}

    monkeypatch.setattr(calibration_module, "GreyBox", Fit)
    model, fixed_why, _, _ = calibration_module._identified_fit(
        SimpleNamespace(), TRUTH, names, stretch_minutes=360, loss="linear", f_scale_k=0.5, fix=True)
    assert fixed_seen == [{}, {"ntu_c": TRUTH.ntu_c, "sensor_lag_min": 0.05}]
    assert [start["thermal_mass_scale"] for start in starts] == [1.0, 2.0 if lag_fitted_min == 0.05 else 1.0]
    physical = calibration_module._physical(model, TRUTH, fixed_why, {}, {}, None)
    assert physical["sensor_lag_min"]["initial"] == 3.0  # the start reported is the nameplate's, not the refit's
    assert physical["sensor_lag_min"]["value"] == 0.05 and physical["sensor_lag_min"]["status"] == "fixed"
    assert physical["sensor_lag_min"]["why_not"].startswith("fixed at no delay or lag")
    assert physical["ntu_c"]["why_not"].startswith("fixed at its nameplate start")


# ------------------------------------------------------------------ exclusion
@pytest.fixture(scope="module")
def regime_frames():
    """Twelve days (the last 2.9 held out) clean, and the same with T_b 2.5 K high over three whole days."""
    clean = _plant(12, 9.0, seed=6)
    bad = clean.copy()
    bad.attrs["metadata"] = clean.attrs["metadata"]
    days = bad["time"].dt.date
    for column in ("basin_temp_c", "basin_temp_noisy_c"):
        bad.loc[days.isin(BAD_DAYS), column] += 2.5
    return clean, bad


def _calibrated(frame: pd.DataFrame, tmp_path: Path, name: str, *options: str) -> tuple[Path, dict]:
    """``coolingtower calibrate`` of ``frame`` (saved as NAME.parquet) into tmp_path/NAME with the plant's nameplate,
    no bootstrap and ``options``: (the directory, its calibration.json)."""
    data = save_dataset(frame, tmp_path / f"{name}.parquet")
    out = tmp_path / name
    assert main(["calibrate", "--data", str(data), "--rated-fan-kw", "11", "--water-flow-kg-s", "85", "--bootstrap",
                 "0", "--out", str(out), *options]) == 0
    return out, json.loads((out / "calibration.json").read_text())


def test_calibrate_reports_the_larger_of_the_covariance_s_and_the_bootstrap_s_error(plant_frame, tmp_path, capsys):
    """The command with a bootstrap: each error is the larger of the two, the ratio is the bootstrap's over the
    covariance's, and each line prints both."""
    data = save_dataset(plant_frame, tmp_path / "plant.parquet")
    assert main(["calibrate", "--data", str(data), "--rated-fan-kw", "11", "--water-flow-kg-s", "85", "--bootstrap",
                 "5", "--out", str(tmp_path / "calibration")]) == 0
    report = json.loads((tmp_path / "calibration" / "calibration.json").read_text())
    printed = capsys.readouterr().out
    assert report["fit"]["status"] > 0 and "NOT CONVERGED" not in printed
    with_both = 0
    for field, entry in report["fitted"].items():
        covariance, boot = entry["std_error_covariance"], entry["std_error_bootstrap"]
        line = next(text for text in printed.splitlines() if text.strip().startswith(field + " "))
        assert "(covariance " in line and " bootstrap " in line
        if covariance is None or boot is None:
            continue
        with_both += 1
        assert entry["std_error"] == max(covariance, boot)
        assert entry["std_error_from"] == ("bootstrap" if boot > covariance else "covariance")
        assert report["bootstrap"]["ratio_to_covariance_std_error"][field] == pytest.approx(boot / covariance)
    assert with_both >= 3


def test_calibrate_says_when_its_fit_stopped_at_the_evaluation_cap(plant_frame, tmp_path, capsys, monkeypatch):
    """A fit that scipy stops at its evaluation cap (status 0; here a cap of 2) is reported as not converged."""
    import functools

    import surrogates.greybox as greybox_module

    monkeypatch.setattr(greybox_module, "least_squares", functools.partial(greybox_module.least_squares, max_nfev=2))
    _, report = _calibrated(plant_frame, tmp_path, "capped")
    assert report["fit"]["status"] == 0
    assert "NOT CONVERGED: the fit stopped at its cap of" in capsys.readouterr().out


def test_a_faults_weaker_days_are_flagged_beside_its_strong_ones():
    """Limits 1 K: day 5 is beyond them; days 4, 6 and 7 are beyond NEIGHBOUR_SHARE of them with the same sign, so the
    flag grows from day 5 to all three; day 8 has the other sign, day 2 has no flagged neighbour, and day 12 lies
    after a gap of days; a short piece is never judged."""
    assert NEIGHBOUR_SHARE == 0.75
    days = [f"2017-06-{day:02d}" for day in (1, 2, 3, 4, 5, 6, 7, 8, 12)]
    bias = np.array([0.1, 0.8, 0.1, 0.8, 1.2, 0.8, 0.8, -0.8, 0.8])
    table = pd.DataFrame({"day": days, "first": [f"{day}T00:00" for day in days], "minutes": 1440,
                          "rmse_k": np.abs(bias), "bias_k": bias})
    limits = {"rmse_k": 5.0, "abs_bias_k": 1.0}
    expected = [False, False, False, True, True, True, True, False, False]
    assert flagged(table, limits).tolist() == expected
    # training and held-out pieces are never neighbours, and a piece too short to judge is never flagged
    parts = table.assign(part=["train"] * 4 + ["held_out"] * 5)
    assert flagged(parts, limits).tolist()[3] is False
    assert not flagged(table.assign(minutes=60), limits).any()


def test_exclude_auto_flags_an_injected_regime_and_the_refit_is_the_clean_one(regime_frames, tmp_path, capsys):
    clean, bad = regime_frames
    _, clean_report, _ = calibrate(clean, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, bootstrap=0)
    _, through, _ = calibrate(bad, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, bootstrap=0)
    out, report = _calibrated(bad, tmp_path, "bad", "--exclude", "auto")
    printed = capsys.readouterr().out
    assert excluded_days(out) == excluded_days(out / "preset.json") == BAD_DAYS
    assert report["exclusion"]["days"] == [day.isoformat() for day in BAD_DAYS]
    assert all(item["why"] == "auto" and item["part"] == "train" for item in report["exclusion"]["intervals"])
    assert report["exclusion"]["excluded_train_minutes"] == 3 * 1440
    assert "EXCLUDED (auto)" in printed and "2017-06-04" in printed
    days = pd.read_csv(out / "residual_days.csv")
    assert sorted(days.loc[days["excluded"] == "auto", "day"]) == [day.isoformat() for day in BAD_DAYS]
    # the conditions are listed: the sensor's 2.5 K is in the approach of those days, not of the others
    clean_days = pd.DataFrame(clean_report["residual_days"])
    shift = (days["approach_k"] - clean_days["approach_k"]).groupby(days["excluded"].fillna("kept")).agg(["min", "max"])
    np.testing.assert_allclose(shift.loc["auto"], 2.5, rtol=1e-9)
    np.testing.assert_allclose(shift.loc["kept"], 0.0, atol=1e-9)
    for field, entry in report["fitted"].items():
        expected = clean_report["fitted"][field]["value"]
        # the fouling's rate is ~0 on this clean plant: 1e-3 of NTU per 30 days is nothing
        assert entry["value"] == pytest.approx(expected, rel=0.02, abs=1e-3), field
    # fitting through the regime moves the volume by far more than that
    volume = through["fitted"]["basin_volume_m3"]["value"] / clean_report["fitted"]["basin_volume_m3"]["value"]
    assert abs(volume - 1.0) > 0.05
    # the clean log flags nothing
    _, none_flagged, _ = calibrate(clean, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, exclude="auto",
                                   bootstrap=0)
    assert none_flagged["exclusion"]["days"] == []


def test_a_day_flagged_only_by_the_fit_through_a_fault_is_cleared_by_the_refit(monkeypatch):
    """The exclusion rounds with a stand-in fit: day 2 is a fault under every fit; day 5 is missed by 3 K only by a
    fit that holds day 2 (pulled through the fault). The first round flags both, the refit without them judges day
    5 ordinary, and the rule settles on day 2 alone (flags that only accumulated would keep day 5 out)."""
    days = pd.date_range("2017-06-01", periods=8, freq="D")
    times = pd.date_range(days[0], periods=8 * 1440, freq="min")
    frame = pd.DataFrame({"time": times, "segment": 0, "basin_temp_noisy_c": np.random.default_rng(0).normal(
        20.0, 0.1, len(times))})
    train, held_out = frame.iloc[:7 * 1440].reset_index(drop=True), frame.iloc[7 * 1440:].reset_index(drop=True)
    fits = []

    def fit(rows, start, names, **kwargs):
        fits.append(frozenset(rows["time"].dt.date))
        return fits[-1], {}, {}, {}

    def tables(fitted_days, parts, stretch_minutes):
        rmse = 0.3 + 0.01 * np.arange(8)
        rmse[1] = 5.0
        if days[1].date() in fitted_days:
            rmse[4] = 3.0
        return pd.DataFrame({"part": ["train"] * 7 + ["held_out"], "segment": 0, "day": days.strftime("%Y-%m-%d"),
                             "first": days.strftime("%Y-%m-%dT00:00"), "last": days.strftime("%Y-%m-%dT23:59"),
                             "minutes": 1440, "rmse_k": rmse, "bias_k": np.where(np.arange(8) % 2, 0.05, -0.05),
                             "approach_k": 4.0, "load_mw": 1.0, "fan_kw": 10.0})

    monkeypatch.setattr(calibration_module, "_identified_fit", fit)
    monkeypatch.setattr(calibration_module, "_tables", tables)
    result = calibration_module._fit_structure(train, held_out, TRUTH, fit_load=False, sensor_lag="none",
                                               stretch_minutes=360, loss="linear", f_scale_k=0.5, by_hand=[],
                                               auto=True, fix=True)
    assert [item["from"].date() for item in result["intervals"]] == [days[1].date()]
    assert result["converged"] and result["rounds"] == 2
    assert days[4].date() in fits[-1] and days[1].date() not in fits[-1]
    assert result["table"].loc[result["table"]["flagged"], "day"].tolist() == ["2017-06-02"]


def _series(values, segment=None):
    times = pd.date_range("2017-06-01", periods=len(values), freq="min")
    return pd.DataFrame({"time": times, "basin_temp_noisy_c": values,
                         "segment": np.zeros(len(values), np.int64) if segment is None else segment})


def test_a_frozen_reading_is_stuck_and_a_quiet_or_coarse_one_is_not(rng):
    noisy = 20.0 + rng.normal(0.0, 0.1, 2000).round(2)  # a logged 0.01 K resolution: short flat runs of its own
    frozen = noisy.copy()
    frozen[500:500 + 180] = frozen[499]
    frozen[1200:1200 + STUCK_MIN_MINUTES - 2] = frozen[1199]  # with minute 1199: one minute short
    spans = stuck_spans(_series(frozen))
    # the reading froze at minute 499: the run holds that minute and the 180 after it; the shorter run is no verdict
    assert [(span["from"], span["to"], span["minutes"]) for span in spans] == [
        (pd.Timestamp("2017-06-01 08:19"), pd.Timestamp("2017-06-01 11:20"), 181)]
    assert spans[0]["value_c"] == frozen[499] and spans[0]["why"] == "stuck sensor"
    assert stuck_spans(_series(noisy)) == []
    # a run across a gap of the log is two runs, each judged alone
    split = np.where(np.arange(2000) < 590, 0, 1)
    assert [span["minutes"] for span in stuck_spans(_series(frozen, split))] == []
    # a coarse log (0.5 K steps, a value held for an hour) has long flat runs of its own: three flat hours are
    # ordinary there, two frozen days are not
    coarse = np.repeat(np.round((20.0 + np.cumsum(rng.normal(0.0, 0.3, 150))) * 2) / 2, 60)
    coarse[1000:1180] = coarse[999]
    assert stuck_spans(_series(coarse)) == []
    coarse[1000:3880] = coarse[999]
    (span,) = stuck_spans(_series(coarse))
    assert span["from"] <= pd.Timestamp("2017-06-01") + pd.Timedelta(minutes=999) and span["minutes"] >= 2881


def test_exclude_auto_leaves_a_stuck_sensor_out_before_any_fit(regime_frames, tmp_path, capsys):
    clean, _ = regime_frames
    stuck = clean.copy()
    stuck.attrs["metadata"] = clean.attrs["metadata"]
    frozen = np.flatnonzero(((stuck["time"] >= "2017-06-04 10:00") & (stuck["time"] < "2017-06-04 14:00")).to_numpy())
    stuck.loc[frozen, "basin_temp_noisy_c"] = stuck.loc[frozen[0] - 1, "basin_temp_noisy_c"]
    out, report = _calibrated(stuck, tmp_path, "stuck", "--exclude", "auto")
    printed = capsys.readouterr().out
    spans = report["exclusion"]["intervals"]
    assert [(span["from"], span["to"], span["why"], span["part"]) for span in spans] == [
        ("2017-06-04T09:59:00", "2017-06-04T14:00:00", "stuck sensor", "train")]
    assert excluded_intervals(out) == [(pd.Timestamp("2017-06-04 09:59"), pd.Timestamp("2017-06-04 14:00"))]
    assert report["exclusion"]["excluded_train_minutes"] == 241 and excluded_days(out) == [dt.date(2017, 6, 4)]
    days = pd.read_csv(out / "residual_days.csv")
    assert days.loc[days["excluded"].notna(), ["day", "excluded"]].values.tolist() == [["2017-06-04", "stuck sensor"]]
    assert "stuck sensor: T_b held at" in printed and "for 241 min from 2017-06-04T09:59 (train)" in printed
    # without the rule the frozen span is fitted on
    _, kept, _ = calibrate(stuck, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, bootstrap=0)
    assert kept["exclusion"]["intervals"] == [] and kept["exclusion"]["excluded_train_minutes"] == 0


def _structures(rival_rmse_k: float, rival: dict) -> dict:
    return {"chosen": "saturated_hot_water", "candidates": {
        "saturated_hot_water": {"validation_rmse_k": 1.0, "fitted": {
            "design_air_flow_kg_s": {"value": 50.0, "identifiable": True},
            "range_k": {"value": 5.0, "identifiable": True}}},
        "effectiveness_ntu": {"validation_rmse_k": rival_rmse_k, "fitted": rival}}}


@pytest.mark.parametrize("rival_rmse_k, rival_flow, identifiable", [
    (1.2, {"value": 85.0, "identifiable": True}, False),   # tied, disagree
    (1.2, {"value": 52.0, "identifiable": False}, False),  # tied, the rival does not identify it
    (1.2, {"value": 52.0, "identifiable": True}, True),    # tied, agree within 10 %
    (1.3, {"value": 85.0, "identifiable": True}, True)])   # the data rule the rival out
def test_a_value_that_hinges_on_an_unresolved_structure_is_not_identifiable(rival_rmse_k, rival_flow, identifiable):
    physical = {field: {"value": value, "identifiable": True, "why_not": None}
                for field, value in (("design_air_flow_kg_s", 51.0), ("range_k", 5.0))}
    checked = _structure_checked(physical, _structures(rival_rmse_k, {"design_air_flow_kg_s": rival_flow}))
    assert checked["design_air_flow_kg_s"]["identifiable"] is identifiable
    assert checked["range_k"]["identifiable"]  # only the chosen structure has it: judged by its own
    if not identifiable:
        assert "depends on a structure the data do not single out" in checked["design_air_flow_kg_s"]["why_not"]
    assert _structure_checked(physical, None) == physical


# ------------------------------------------------------------------ sensor lag
LAG_MIN = 8.0
DELAY_MIN = 2


@pytest.fixture(scope="module")
def lagged_frame(plant_frame):
    """The 6-day plant logged by a sensor 2 min behind the basin with an 8-min first-order lag (the noise on the
    reading; the noise-free column, which the held-out protocol scores against, is the sensor's reading too, as in
    an imported log)."""
    clean = plant_frame
    lagged = clean.copy()
    lagged.attrs["metadata"] = clean.attrs["metadata"]
    noise = (clean["basin_temp_noisy_c"] - clean["basin_temp_c"]).to_numpy()
    for segment in np.unique(clean["segment"]):
        rows = np.flatnonzero(clean["segment"].to_numpy() == segment)
        basin = clean["basin_temp_c"].to_numpy()[rows]
        reading = first_order_lag(np.r_[np.full(DELAY_MIN, basin[0]), basin[:-DELAY_MIN]], basin[0], LAG_MIN)
        lagged.loc[rows, "basin_temp_c"] = reading
        lagged.loc[rows, "basin_temp_noisy_c"] = reading + noise[rows]
    return lagged


def test_the_sensor_lag_is_fitted_and_the_tower_is_found_behind_it(lagged_frame, tmp_path, capsys):
    fits = {mode: _calibrated(lagged_frame, tmp_path, f"lag_{mode}", *([] if mode == "none" else ["--sensor-lag", mode]))[1]
            for mode in ("none", "delay_lag", "lag")}
    assert "sensor_lag_min" in capsys.readouterr().out
    lag_fit, delay_fit = fits["delay_lag"]["fitted"]["sensor_lag_min"], fits["delay_lag"]["fitted"]["sensor_delay_min"]
    assert lag_fit["value"] == pytest.approx(LAG_MIN, rel=0.15) and lag_fit["std_error"] > 0
    assert delay_fit["value"] == pytest.approx(DELAY_MIN, abs=0.5) and delay_fit["std_error"] > 0
    # one lag stands for both: its time constant is about their sum (the reading's mean delay)
    folded = fits["lag"]["fitted"]
    assert "sensor_delay_min" not in folded and folded["sensor_lag_min"]["std_error"] > 0
    assert folded["sensor_lag_min"]["value"] == pytest.approx(LAG_MIN + DELAY_MIN, rel=0.15)
    assert all("sensor_lag_min" not in fit["preset"] for fit in fits.values())
    assert "sensor_lag_min" not in fits["none"]["fitted"]
    volume = {mode: fit["preset"]["basin_volume_m3"] / TRUTH.basin_volume_m3 - 1.0 for mode, fit in fits.items()}
    # the lag fitted, the volume is the tower's; without it the fit slows the basin to mimic the sensor
    assert max(abs(volume["delay_lag"]), abs(volume["lag"])) < 0.05 < abs(volume["none"])
    for mode in ("delay_lag", "lag"):
        assert fits[mode]["mae_held_out"]["mae_1440min_k"] < fits["none"]["mae_held_out"]["mae_1440min_k"]


def test_an_unknown_sensor_model_is_refused_before_any_fit(lagged_frame):
    with pytest.raises(ValueError, match="sensor_lag must be one of .*'yes'"):
        calibration_module.calibrate(lagged_frame, rated_fan_kw=11.0, sensor_lag="yes")


def test_a_lagged_greybox_predicts_the_reading_through_its_lag(weather):
    model = GreyBox(TRUTH, parameters={"airflow_scale": 1.0, "thermal_mass_scale": 1.0, "ntu_c": TRUTH.ntu_c,
                                       "sensor_delay_min": 2.25, "sensor_lag_min": LAG_MIN},
                    unknowns=("airflow_scale", "ntu_c", "thermal_mass_scale", "sensor_delay_min", "sensor_lag_min"))
    basin = GreyBox(TRUTH, parameters={"airflow_scale": 1.0, "thermal_mass_scale": 1.0, "ntu_c": TRUTH.ntu_c})
    fans = np.tile([[11.0, 0.0]], (240, 1))
    history = np.array([30.0, 30.5])
    seen = model.rollout(fans, weather, 5000, 240, history)
    plain = basin.rollout(fans, weather, 5000, 240, history)
    # 2.25 min behind: a quarter of the way from 2 to 3 minutes back, the reading before the run standing for earlier
    behind = 0.75 * np.r_[30.5, 30.5, plain[:-2]] + 0.25 * np.r_[30.5, 30.5, 30.5, plain[:-3]]
    expected = first_order_lag(behind, 30.5, LAG_MIN)
    np.testing.assert_allclose(seen, expected, rtol=0, atol=1e-12)
    assert not np.allclose(seen, plain, atol=0.01)
    assert model.fitted_preset() == basin.fitted_preset()


def test_exclude_by_hand_and_the_file_later_steps_read(regime_frames, tmp_path):
    _, bad = regime_frames
    data = save_dataset(bad, tmp_path / "bad.parquet")
    out = tmp_path / "calibration"
    assert main(["calibrate", "--data", str(data), "--rated-fan-kw", "11", "--water-flow-kg-s", "85", "--bootstrap",
                 "0", "--exclude", "2017-06-03..2017-06-04", "--exclude", "2017-06-05T00:00..2017-06-06T00:00",
                 "--out", str(out)]) == 0
    assert excluded_days(out / "excluded_days.json") == BAD_DAYS
    intervals = excluded_intervals(out)
    assert intervals == [(pd.Timestamp("2017-06-03"), pd.Timestamp("2017-06-05")),
                         (pd.Timestamp("2017-06-05"), pd.Timestamp("2017-06-06"))]
    mask = exclusion_mask(bad["time"], intervals)
    assert mask.sum() == 3 * 1440 and set(bad.loc[mask, "time"].dt.date) == set(BAD_DAYS)
    kept = drop_rows(bad, mask)
    # the hole cuts segment 0 in two: three segments, none with a minute step across the hole
    assert kept["segment"].nunique() == 3 and len(kept) == len(bad) - 3 * 1440
    report = json.loads((out / "calibration.json").read_text())
    assert report["exclusion"]["excluded_train_minutes"] == 3 * 1440 and report["exclusion"]["rule"] is None
    assert sorted(path.name for path in out.iterdir()) == [
        "calibration.json", "calibration.png", "excluded_days.json", "held_out.csv", "preset.json",
        "residual_days.csv", "residual_segments.csv"]


@pytest.mark.parametrize("text, message", [
    ("2017-06-03", "FROM..TO"), ("2017-06-05..2017-06-03", "before"), ("June..July", "ISO dates or datetimes"),
    ("2017-06-03T00:00+01:00..2017-06-04", "naive")])
def test_bad_exclusions_are_refused(text, message):
    with pytest.raises(ValueError, match=message):
        parse_interval(text)


# ------------------------------------------------------------------ structure
def test_heat_rejection_auto_picks_the_plants_structure_on_validation_days(plant_frame):
    _, report, _ = calibrate(plant_frame, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s,
                             heat_rejection="auto", bootstrap=0)
    structure = report["structure"]
    assert structure["chosen"] == "effectiveness_ntu" == report["nameplate"]["heat_rejection"]
    candidates = structure["candidates"]
    assert candidates["effectiveness_ntu"]["validation_rmse_k"] < candidates["saturated_hot_water"]["validation_rmse_k"]
    assert structure["validation_days"] == ["2017-06-04"]  # the 4th training day; the held-out rows start later
    assert structure["validation_days"][0] < report["split"]["held_out_from"]
    assert "ntu_c" in report["fitted"]
