"""surrogates.greybox: parameter recovery, rollout against the truth, checkpoint and input errors."""

import json

import numpy as np
import pytest
import torch

from coolingtower_env import PRESETS, simulate
from coolingtower_env.data.generate import generate_dataset
from coolingtower_env.plant.synthetic import synthetic_plant
from surrogates.greybox import INITIAL_GUESS, GreyBox, _SegmentProblem

torch.set_num_threads(1)

TRAIN_DAYS = 4
EVAL_MINUTES = 5 * 1440
TRUE_PAPER = {"airflow_scale": 1.0, "range_k": 9.0, "thermal_mass_scale": 1.0}
TRUE_PACKAGE = {"airflow_scale": 1.0, "ntu_c": 1.534, "thermal_mass_scale": 1.0}


@pytest.fixture(scope="module")
def paper_rich(weather):
    """Four training days and the five days after them (one dataset: a shorter one is its prefix)."""
    return generate_dataset(schedule="rich", days=TRAIN_DAYS + 5, seed=0, preset="paper", weather=weather,
                            start=100 * 1440)


@pytest.fixture(scope="module")
def paper_fit(paper_rich):
    return GreyBox("paper").fit(paper_rich.iloc[:TRAIN_DAYS * 1440])


def _assert_within(parameters, truth, rel):
    assert set(parameters) == set(truth)
    for name, value in truth.items():
        assert parameters[name] == pytest.approx(value, rel=rel), (name, parameters)


def test_fit_recovers_paper_parameters_rich_schedule(paper_fit):
    _assert_within(paper_fit.parameters, TRUE_PAPER, 0.01)
    report = paper_fit.fit_report
    assert report["n_segments"] == TRAIN_DAYS and report["segment_minutes"] == 1440
    assert report["rmse_k"] == pytest.approx(0.05, rel=0.1)  # the measurement noise, nothing more
    assert paper_fit.cost == report["cost"] > 0 and paper_fit.nfev == report["nfev"] >= 1
    json.dumps(report, allow_nan=False)


def test_fit_recovers_paper_parameters_paper_schedule(weather):
    frame = generate_dataset(schedule="paper", days=5, seed=1, preset="paper", weather=weather, start=30 * 1440)
    _assert_within(GreyBox("paper").fit(frame).parameters, TRUE_PAPER, 0.01)


def test_fit_recovers_package_ntu_constant(weather):
    frame = generate_dataset(schedule="rich", days=TRAIN_DAYS, seed=2, preset="package", weather=weather,
                             start=200 * 1440)
    model = GreyBox("package").fit(frame)
    assert model.names == ("airflow_scale", "ntu_c", "thermal_mass_scale")
    _assert_within(model.parameters, TRUE_PACKAGE, 0.01)


def test_fit_recovers_a_non_nominal_tower(weather):
    """Data of a tower unlike the preset (more air, smaller range, more water): the unknowns move to it.

    The flow coefficient goes as (eta_fan)^(1/3), so eta x 1.1^3 is 10 % more air.
    """
    base = PRESETS["paper"]
    truth = base.replace(fan_efficiency=base.fan_efficiency * 1.1**3,
                         natural_air_flow_kg_s=base.natural_air_flow_kg_s * 1.1,
                         range_k=7.5, basin_volume_m3=base.basin_volume_m3 * 1.3)
    frame = generate_dataset(schedule="rich", days=TRAIN_DAYS, seed=3, preset=truth, weather=weather)
    model = GreyBox("paper").fit(frame, segment_minutes=720)
    _assert_within(model.parameters, {"airflow_scale": 1.1, "range_k": 7.5, "thermal_mass_scale": 1.3}, 0.01)
    assert model.fit_report["n_segments"] == 2 * TRAIN_DAYS


def test_fit_recovers_cells_that_cool_unequally(weather):
    """Fan 2 moving 0.7 of fan 1's air at the same power (``fan2_flow_ratio``): the fit finds the ratio, and the
    fitted preset carries it."""
    truth = PRESETS["package"].replace(fan2_flow_ratio=0.7)
    frame = generate_dataset(schedule="rich", days=TRAIN_DAYS, seed=5, preset=truth, weather=weather, start=200 * 1440)
    model = GreyBox("package", unknowns=("airflow_scale", "fan2_flow_ratio", "ntu_c", "thermal_mass_scale")).fit(frame)
    _assert_within(model.parameters, {**TRUE_PACKAGE, "fan2_flow_ratio": 0.7}, 0.01)
    assert model.fitted_preset().fan2_flow_ratio == model.parameters["fan2_flow_ratio"]


@pytest.fixture(scope="module")
def fouled_plant():
    """The 12-day synthetic plant whose fill loses 25 % of its NTU per 30 days (no other fault), its truth frame."""
    return synthetic_plant(seed=0, days=12, faults="fouling=0.25").truth


def test_fit_finds_the_fouling_and_c_as_of_the_fits_last_minute(fouled_plant):
    """The truth's NTU is c0 (1 - 0.25 t / 30 d). Fitted on 10 days, the rate is its log-slope there and c the
    tower's as of the last fitted minute; the stretches after it run on with the fouling, and a fit without the
    rate misses by more. A frame without its time cannot be fitted with a fouling."""
    fit_rows, after = fouled_plant.iloc[:10 * 1440], fouled_plant.iloc[10 * 1440:]
    names = ("airflow_scale", "ntu_c", "fouling_per_30d", "thermal_mass_scale")
    model = GreyBox("synthetic_plant", unknowns=names).fit(fit_rows, segment_minutes=360)
    end_factor = fit_rows["ntu_factor"].iloc[-1]
    mid_slope = 0.25 / fit_rows["ntu_factor"].iloc[len(fit_rows) // 2]
    assert model.parameters["fouling_per_30d"] == pytest.approx(mid_slope, rel=0.1)
    assert model.parameters["ntu_c"] == pytest.approx(PRESETS["synthetic_plant"].ntu_c * end_factor, rel=0.02)
    assert model.fit_report["data_end"] == str(fit_rows["time"].iloc[-1])[:16].replace(" ", "T")
    assert model.fitted_preset().ntu_c == model.parameters["ntu_c"]
    _, later = model.stretch_residuals(after, segment_minutes=360)
    clean = GreyBox("synthetic_plant", unknowns=tuple(name for name in names if name != "fouling_per_30d"))
    clean.fit(fit_rows, segment_minutes=360)
    _, later_clean = clean.stretch_residuals(after, segment_minutes=360)
    assert model.fit_report["rmse_k"] < 0.8 * clean.fit_report["rmse_k"]
    assert np.sqrt(np.mean(later**2)) < 0.8 * np.sqrt(np.mean(later_clean**2))
    with pytest.raises(ValueError, match="fouling_per_30d needs the frame's 'time' column"):
        GreyBox("synthetic_plant", unknowns=names).fit(fit_rows.drop(columns="time"), segment_minutes=360)


def test_fit_on_noise_free_data_is_exact(weather):
    """Without noise the segments reproduce the data exactly at the truth: any misalignment of a
    segment's start value, inputs or targets by a minute would leave a residual."""
    frame = generate_dataset(schedule="rich", days=2, seed=4, preset="paper", weather=weather, noise_std_k=0.0)
    model = GreyBox("paper").fit(frame, segment_minutes=600)
    assert model.fit_report["rmse_k"] < 1e-7
    _assert_within(model.parameters, TRUE_PAPER, 1e-6)


def test_diverging_simulation_gives_finite_residuals(paper_rich):
    """Huge air flow on a tiny water mass makes RK4 at 60 s blow up; least_squares needs finite residuals."""
    model = GreyBox("paper")
    problem = _SegmentProblem(model._fit_data(paper_rich.iloc[:1440]), 1440, model, None)
    residuals = problem.residuals(np.log([20.0, 0.5, 0.05]))
    assert np.all(np.isfinite(residuals)) and np.max(residuals) == 1e3
    assert np.all(np.abs(problem.residuals(np.log([1.0, 9.0, 1.0]))) < 0.5)


def test_fit_does_not_depend_on_the_start(paper_rich, paper_fit):
    far = {"airflow_scale": 3.0, "range_k": 20.0, "thermal_mass_scale": 0.3}
    model = GreyBox("paper").fit(paper_rich.iloc[:TRAIN_DAYS * 1440], initial=far)
    assert model.fit_report["initial"] == far
    for name, value in paper_fit.parameters.items():
        assert model.parameters[name] == pytest.approx(value, rel=1e-5)
    assert paper_fit.fit_report["initial"] == {name: INITIAL_GUESS[name] for name in paper_fit.names}


def test_rollout_with_true_parameters_equals_simulate(weather, rng):
    for preset, truth in (("paper", TRUE_PAPER), ("package", TRUE_PACKAGE)):
        model = GreyBox(preset, parameters=truth)
        p_max = PRESETS[preset].fan_power_max_kw
        fans = rng.uniform(0.0, p_max, (3, 500, 2))
        fans[0, :100] = 0.0
        starts = np.array([0, 4000, len(weather) - 200])  # the last crosses the year's end
        history = rng.uniform(15.0, 35.0, (3, 60))
        heat = PRESETS[preset].process_heat_w * rng.uniform(0.5, 1.2, (3, 500))
        got = model.rollout(fans, weather, starts, 500, history, process_heat_w=heat)
        expected = simulate(fans, weather, preset=preset, basin_temp0_c=history[:, -1], start=starts,
                            process_heat_w=heat)
        np.testing.assert_array_equal(got, expected)
        single = model.rollout(fans[1], weather, int(starts[1]), 500, history[1], process_heat_w=heat[1])
        np.testing.assert_array_equal(single, expected[1])
        default_heat = model.rollout(fans[1], weather, int(starts[1]), 500, history[1, -1:])
        np.testing.assert_array_equal(default_heat, simulate(fans[1], weather, preset=preset,
                                                             basin_temp0_c=history[1, -1], start=int(starts[1])))


def test_batched_rollout_equals_per_start(paper_fit, weather, rng):
    fans = rng.uniform(0.0, 250.0, (4, 300, 2))
    starts = rng.integers(0, len(weather), 4)
    history = rng.uniform(20.0, 35.0, (4, 10))
    batched = paper_fit.rollout(fans, weather, starts, 300, history)
    for b in range(4):
        np.testing.assert_array_equal(batched[b], paper_fit.rollout(fans[b], weather, int(starts[b]), 300, history[b]))
    # rows differ, so the comparison above is not between copies of one trajectory
    assert np.ptp(batched[:, -1]) > 0.1
    # unbatched arguments broadcast against batched ones (the contract of surrogates.models)
    same_start = paper_fit.rollout(fans, weather, int(starts[0]), 300, history)
    np.testing.assert_array_equal(same_start[0], batched[0])
    same_fans = paper_fit.rollout(fans[2], weather, starts, 300, history)
    assert same_fans.shape == (4, 300)
    np.testing.assert_array_equal(same_fans[2], batched[2])
    np.testing.assert_array_equal(same_fans[1], paper_fit.rollout(fans[2], weather, int(starts[1]), 300, history[1]))


def test_free_run_error_after_training_window(paper_rich, paper_fit, weather):
    """Five days free run after the training window, against the noise-free truth (paper §V-C horizons)."""
    n = TRAIN_DAYS * 1440
    test = paper_rich.iloc[n:n + EVAL_MINUTES]
    start = paper_rich.attrs["metadata"]["start_index"] + n
    prediction = paper_fit.rollout(test[["fan1_kw", "fan2_kw"]].to_numpy(), weather, start, EVAL_MINUTES,
                                   paper_rich["basin_temp_noisy_c"].to_numpy()[n - 60:n],
                                   process_heat_w=test["process_heat_w"].to_numpy())
    error = np.abs(prediction - test["basin_temp_c"].to_numpy())
    for horizon in (60, 1440, 7200):
        assert error[:horizon].mean() <= 0.05, (horizon, error[:horizon].mean())
    # the fans move T_b by kelvins over these days: a flat prediction would fail the bound
    assert np.ptp(test["basin_temp_c"].to_numpy()) > 2.0


def test_checkpoint_round_trip(paper_fit, weather, rng):
    tensors, metadata = paper_fit.to_checkpoint()
    assert metadata["kind"] == "greybox" and metadata["preset"] == "paper"
    assert metadata["parameter_names"] == ["airflow_scale", "range_k", "thermal_mass_scale"]
    metadata = json.loads(json.dumps(metadata, allow_nan=False))  # JSON-able, and survives it
    assert all(isinstance(t, torch.Tensor) for t in tensors.values())
    loaded = GreyBox.from_checkpoint(tensors, metadata)
    assert loaded.parameters == paper_fit.parameters
    assert loaded.preset is PRESETS["paper"]
    assert loaded.fit_report == paper_fit.fit_report and loaded.cost == paper_fit.cost
    fans = rng.uniform(0.0, 250.0, (120, 2))
    np.testing.assert_array_equal(loaded.rollout(fans, weather, 10, 120, [30.0]),
                                  paper_fit.rollout(fans, weather, 10, 120, [30.0]))
    custom = GreyBox(PRESETS["paper"].replace(name="custom", basin_volume_m3=500.0), parameters=TRUE_PAPER)
    again = GreyBox.from_checkpoint(*custom.to_checkpoint())
    assert again.preset == custom.preset and again.parameters == TRUE_PAPER


def test_checkpoint_mismatch_errors(paper_fit):
    tensors, metadata = paper_fit.to_checkpoint()
    with pytest.raises(ValueError, match="kind"):
        GreyBox.from_checkpoint(tensors, {**metadata, "kind": "phylstm_wf"})
    with pytest.raises(ValueError, match="parameter_names"):
        GreyBox.from_checkpoint(tensors, {**metadata, "parameter_names": ["airflow_scale", "ntu_c",
                                                                          "thermal_mass_scale"]})
    with pytest.raises(ValueError, match="parameters"):
        GreyBox.from_checkpoint({"parameters": torch.ones(2, dtype=torch.float64)}, metadata)
    with pytest.raises(ValueError, match="preset_fields"):
        GreyBox.from_checkpoint(tensors, {**metadata, "preset_fields": {"name": "paper"}})
    with pytest.raises(ValueError, match="range_k"):
        GreyBox.from_checkpoint({"parameters": torch.tensor([1.0, float("nan"), 1.0])}, metadata)


def test_fit_input_errors(paper_rich):
    model = GreyBox("paper")
    frame = paper_rich.iloc[:1440].copy()
    frame.attrs = dict(paper_rich.attrs)
    with pytest.raises(TypeError, match="DataFrame"):
        model.fit(frame.to_numpy())
    with pytest.raises(ValueError, match="basin_temp_noisy_c"):
        model.fit(frame.drop(columns="basin_temp_noisy_c"))
    bad = frame.copy()
    bad.loc[bad.index[17], "hum_ratio"] = np.nan
    with pytest.raises(ValueError, match=r"hum_ratio.*row 17"):
        model.fit(bad)
    bad = frame.copy()
    bad.loc[bad.index[3], "fan2_kw"] = -1.0
    with pytest.raises(ValueError, match="fan2_kw"):
        model.fit(bad)
    with pytest.raises(ValueError, match="at least 61"):
        model.fit(frame.iloc[:60])
    with pytest.raises(ValueError, match="time"):
        model.fit(frame.drop(index=frame.index[500]))
    with pytest.raises(ValueError, match="preset"):
        GreyBox("package").fit(frame)
    with pytest.raises(ValueError, match="segment_minutes"):
        model.fit(frame, segment_minutes=1)
    with pytest.raises(ValueError, match="initial"):
        model.fit(frame, initial={"airflow_scale": 1.0})
    with pytest.raises(ValueError, match="initial.*range_k.*bounds"):
        model.fit(frame, initial={**TRUE_PAPER, "range_k": 40.0})
    assert model._values is None  # nothing was fitted by the failed calls


def test_construction_and_rollout_errors(paper_fit, weather):
    with pytest.raises(ValueError, match="preset"):
        GreyBox("no-such-tower")
    with pytest.raises(ValueError, match="keys"):
        GreyBox("package", parameters=TRUE_PAPER)
    with pytest.raises(ValueError, match="thermal_mass_scale"):
        GreyBox("paper", parameters={**TRUE_PAPER, "thermal_mass_scale": -1.0})
    with pytest.raises(RuntimeError, match="fit"):
        GreyBox("paper").rollout(np.zeros((5, 2)), weather, 0, 5, [30.0])
    with pytest.raises(RuntimeError, match="fit"):
        GreyBox("paper").parameters
    fans = np.full((5, 2), 100.0)
    rollout = paper_fit.rollout
    with pytest.raises(ValueError, match="fan_power_kw"):
        rollout(fans, weather, 0, 6, [30.0])
    with pytest.raises(ValueError, match="fan_power_kw"):
        rollout(np.full((5, 3), 100.0), weather, 0, 5, [30.0])
    with pytest.raises(ValueError, match="fan_power_kw.*finite"):
        rollout(np.where(np.arange(10).reshape(5, 2) == 7, np.nan, fans), weather, 0, 5, [30.0])
    with pytest.raises(ValueError, match="fan_power_kw"):
        rollout(-fans, weather, 0, 5, [30.0])
    with pytest.raises(ValueError, match="history"):
        rollout(fans, weather, 0, 5, np.zeros((1, 1, 3)))
    with pytest.raises(ValueError, match="history"):
        rollout(fans, weather, 0, 5, [])
    with pytest.raises(ValueError, match="history.*finite"):
        rollout(fans, weather, 0, 5, [np.nan])
    with pytest.raises(ValueError, match="batch size"):
        rollout(np.stack([fans, fans]), weather, 0, 5, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="history_fan_power_kw"):
        rollout(fans, weather, 0, 5, [30.0, 30.0], history_fan_power_kw=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="start"):
        rollout(fans, weather, len(weather), 5, [30.0])
    with pytest.raises(ValueError, match="batch size"):
        rollout(np.stack([fans, fans]), weather, np.array([0, 1, 2]), 5, np.zeros((2, 4)))
    with pytest.raises(TypeError, match="start"):
        rollout(fans, weather, 1.5, 5, [30.0])
    with pytest.raises(TypeError, match="weather"):
        rollout(fans, "greensboro", 0, 5, [30.0])
    with pytest.raises(ValueError, match="process_heat_w"):
        rollout(fans, weather, 0, 5, [30.0], process_heat_w=np.ones(4))
    with pytest.raises(ValueError, match="horizon"):
        rollout(fans[:0], weather, 0, 0, [30.0])
    # the contract's optional history fans are accepted when their shape fits
    assert rollout(fans, weather, 0, 5, [30.0, 30.0], history_fan_power_kw=np.zeros((2, 2))).shape == (5,)
