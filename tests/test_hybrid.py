"""The Hybrid (issue 38): the white box's RK4 step plus an LSTM correction, against its references."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import surrogates
from coolingtower_env.data.generate import generate_dataset
from coolingtower_env.tower.presets import PRESETS, get_preset
from helpers import MERKEL_PLANT, TINY_TRAINING
from surrogates.features import frame_features, weather_features
from surrogates.greybox import GreyBox
from surrogates.hybrid import Hybrid, physics_next_c
from surrogates.models import Normalization, make_model
from surrogates.surrogate_env import load_env_model
from surrogates.torch_physics import air_side, rk4_step
from surrogates.training import TrainingConfig, WindowData, _physics_params, fit, window_loss

torch.set_num_threads(1)
START_INDEX = 40 * 1440 + 7
PRESET_NAMES = ("paper", "synthetic_plant", pytest.param(MERKEL_PLANT, id="synthetic_plant_merkel"),
                pytest.param(PRESETS["synthetic_plant"].replace(load_scale=0.75, load_offset_w=-5e4), id="metered"))
"""A saturated-hot-water tower, an e-NTU one and a Merkel one: the branches of the step's slope (exact; a difference);
and one with a calibrated load meter."""


@pytest.fixture(scope="module")
def frame(weather):
    return generate_dataset(schedule="rich", days=1, seed=3, weather=weather, start=START_INDEX)


def _hybrid(frame, preset="paper", input_set="weather", head_seed=None):
    norm = Normalization.fit(frame_features(frame, input_set), frame["basin_temp_noisy_c"].to_numpy())
    model = make_model("Hybrid", input_set, norm, preset)
    if head_seed is not None:  # a trained-like correction: the zero head would hide the network
        generator = torch.Generator().manual_seed(head_seed)
        with torch.no_grad():
            model.head.weight.copy_(0.3 * torch.randn(model.head.weight.shape, generator=generator))
            model.head.bias.fill_(0.05)
    return model


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_an_untrained_hybrid_is_the_white_box(preset, frame, weather, rng):
    """The head starts at zero: the rollout is GreyBox's on the same preset (the same RK4), to float64 rounding."""
    tower = get_preset(preset)
    model = _hybrid(frame, tower, "weather_load")
    fans = rng.uniform(0.0, tower.fan_power_max_kw, (3, 90, 2))
    heat = rng.uniform(0.5, 1.5, (3, 90)) * tower.process_heat_w
    starts, history = np.array([100, 5000, 90_000]), rng.uniform(24.0, 32.0, (3, 60))
    white_box = GreyBox(tower, unknowns=("thermal_mass_scale",), parameters={"thermal_mass_scale": 1.0})
    np.testing.assert_allclose(model.rollout(fans, weather, starts, 90, history, process_heat_w=heat),
                               white_box.rollout(fans, weather, starts, 90, history, process_heat_w=heat),
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_the_steps_value_and_slope_are_the_torch_physics(preset):
    """physics_next_c is torch_physics.rk4_step, and its gradient autograd's through that step."""
    params = torch.as_tensor(get_preset(preset).as_vector())
    temp = torch.tensor([12.0, 25.0, 31.5, 38.0], dtype=torch.float64, requires_grad=True)
    fan1, fan2 = torch.tensor([0.0, 50.0, 120.0, 11.0]) * get_preset(preset).fan_power_max_kw / 250, torch.full((4,), 3.0)
    dry_bulb, hum_ratio = torch.tensor([5.0, 20.0, 28.0, 33.0]), torch.tensor([0.004, 0.010, 0.014, 0.020])
    pressure, heat = torch.full((4,), 100_000.0), torch.full((4,), get_preset(preset).process_heat_w)
    inputs = [value.double() for value in (fan1, fan2, dry_bulb, hum_ratio, pressure)]
    reference = rk4_step(temp, *inputs[:2], *inputs[2:], heat.double(), 60.0, params)
    (slope,) = torch.autograd.grad(reference.sum(), temp)
    flow, enthalpy = air_side(*inputs, params)
    value = physics_next_c(temp, (flow, enthalpy, inputs[4], heat.double()), params.numpy())
    (ours,) = torch.autograd.grad(value.sum(), temp)
    np.testing.assert_allclose(value.detach().numpy(), reference.detach().numpy(), rtol=0, atol=1e-10)
    np.testing.assert_allclose(ours.numpy(), slope.numpy(), rtol=1e-6)


def test_the_rollout_is_the_float32_training_unroll_in_free_run(frame, weather, rng):
    """The fast path (float64, no autograd) against the reference the loss trains (float32 autograd)."""
    model = _hybrid(frame, head_seed=1)
    rows = np.array([0, 300, 900])
    window = rows[:, None] + np.arange(150)
    features = frame_features(frame, "weather")[window]
    measured = frame["basin_temp_noisy_c"].to_numpy()[window]
    unrolled, _ = model.unroll(torch.as_tensor(features, dtype=torch.float32),
                               torch.as_tensor(measured, dtype=torch.float32), 60, free_run=True)
    fans = frame[["fan1_kw", "fan2_kw"]].to_numpy()[window]
    rolled = model.rollout(fans[:, 60:], weather, START_INDEX + rows + 60, 90, measured[:, :60],
                           history_fan_power_kw=fans[:, :60])
    assert np.abs(rolled - unrolled.detach().numpy()).max() < 2e-4
    white_box = _hybrid(frame).rollout(fans[:, 60:], weather, START_INDEX + rows + 60, 90, measured[:, :60])
    assert np.abs(rolled - white_box).max() > 0.05, "the correction moves the prediction"
    features_k = torch.as_tensor(weather_features(fans[:, 60], weather, START_INDEX + rows + 60, "weather"),
                                 dtype=torch.float32)
    prev = torch.as_tensor(measured[:, 59], dtype=torch.float32)
    stepped, _ = model.step(model.initial_state(3), features_k, prev)
    corrected, _ = super(Hybrid, model).step(model.initial_state(3), features_k, prev)
    assert torch.allclose(stepped - corrected, physics_next_c(prev, model.air(features_k), model._params) - prev,
                          rtol=0, atol=1e-5)


def test_a_tiny_free_run_training_lowers_the_loss_below_the_white_box(frame):
    """On data of another tower than its preset, training in free run learns a correction of the white box."""
    config = dataclasses.replace(TINY_TRAINING, adam_iterations=100, lbfgs_max_evaluations=50, batch_windows=16,
                                 lbfgs_windows=16, segment_minutes=30, training_mode="free_run", learning_rate=3e-3,
                                 physics_weight=0.0)
    wrong = PRESETS["paper"].replace(name="wrong", basin_volume_m3=PRESETS["paper"].basin_volume_m3 * 0.6)
    model, _ = fit("Hybrid", frame, config=config, preset=wrong)
    assert float(model.head.weight.detach().abs().sum()) > 0
    windows = WindowData(frame, "weather", wrong).gather(np.arange(0, 1300, 50), 90)
    loss = TrainingConfig(physics_weight=0.0, l2_lambda=0.0)
    _, trained, _ = window_loss(model, windows, 60, True, loss, _physics_params(wrong))
    _, white_box, _ = window_loss(_hybrid(frame, wrong), windows, 60, True, loss, _physics_params(wrong))
    assert white_box > 0.01 and trained < 0.7 * white_box  # data MSE [K²] of 30-min free runs


def test_the_surrogate_env_refuses_a_hybrid(frame, tmp_path):
    """Its compiled kernel steps the LSTM alone: a Hybrid would run there without its white box."""
    path = surrogates.save(_hybrid(frame), tmp_path / "hybrid.safetensors")
    assert type(surrogates.load(path)) is Hybrid
    with pytest.raises(ValueError, match="a surrogate env needs a recurrent model .* got Hybrid"):
        load_env_model(path, None)


def test_the_physics_weight_penalises_the_correction(frame):
    """The residual of the loss is the correction itself: zero for an untrained Hybrid, the head's size otherwise."""
    data = WindowData(frame, "weather", PRESETS["paper"])
    windows = data.gather(np.array([0, 400]), 90)
    config = TrainingConfig(physics_weight=1.0, l2_lambda=0.0)
    params = _physics_params(PRESETS["paper"])
    _, _, untrained = window_loss(_hybrid(frame), windows, 60, True, config, params)
    assert untrained < 1e-12
    model = _hybrid(frame, head_seed=2)
    _, _, trained = window_loss(model, windows, 60, True, config, params)
    predicted, prev = model.unroll(windows["features"], windows["measured_c"], 60, free_run=True)
    prev = prev.detach()
    correction = predicted.detach() - physics_next_c(prev, model.air(windows["features"][:, 60:]), model._params)
    assert trained == pytest.approx(float(torch.mean(correction ** 2)), rel=1e-5)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_the_fused_free_run_equals_the_autograd_reference_in_value_and_gradient(preset, weather):
    """Training's engine (the white box inside the fused unroll) against autograd through each minute's step, with
    the physics residual (the correction, from the unroll's cached steps) in the loss."""
    tower = get_preset(preset)
    frame = generate_dataset(schedule="rich", days=1, seed=4, preset=tower, weather=weather, start=START_INDEX)
    model = _hybrid(frame, tower, "weather_load", head_seed=3)
    windows = WindowData(frame, "weather_load", tower).gather(np.array([0, 333, 800]), 100)
    config = TrainingConfig(physics_weight=50.0, l2_lambda=0.0)
    results = {}
    for engine in ("fused", "fused_torch", "autograd"):
        model.zero_grad()
        loss, _, physics_mse = window_loss(model, windows, 60, True, dataclasses.replace(config, unroll_engine=engine),
                                           _physics_params(tower))
        loss.backward()
        predicted, _ = model.unroll(windows["features"], windows["measured_c"], 60, free_run=True, engine=engine)
        results[engine] = (predicted.detach(), physics_mse, [p.grad.clone() for p in model.parameters()])
    reference = results["autograd"]
    assert reference[1] > 1e-6
    for engine in ("fused", "fused_torch"):
        np.testing.assert_allclose(results[engine][0], reference[0], atol=2e-4)
        assert results[engine][1] == pytest.approx(reference[1], rel=1e-3)
        for ours, theirs in zip(results[engine][2], reference[2]):
            np.testing.assert_allclose(ours, theirs, rtol=2e-3, atol=1e-6 * float(theirs.abs().max()))


# The approach map: T_b - T_wb = gain (x - T_wb) + offset around the white box's step (surrogates/hybrid.py).

MAP = (0.9, 0.5)


def _mapped(frame, head_seed=1, preset="paper"):
    model = _hybrid(frame, preset, head_seed=head_seed)
    model.set_approach_map(*MAP)
    return model


def test_the_approach_map_is_applied_around_the_step_and_keeps_its_slope(frame):
    """One minute: T_b -> x = T_wb + (T_b - T_wb - c) / g, the RK4 step, back; d/dT_b is the step's slope."""
    model = _mapped(frame)
    features = torch.as_tensor(frame_features(frame, "weather")[[10, 500, 1200]])
    approach = model.approach(features)
    wet_bulb = approach[0].numpy()
    np.testing.assert_allclose(wet_bulb, frame["wet_bulb_c"].to_numpy()[[10, 500, 1200]], atol=1e-6)
    temp = torch.tensor([24.0, 28.0, 33.0], dtype=torch.float64, requires_grad=True)
    air = model.air(features)
    mapped = physics_next_c(temp, air, model._params, approach)
    (slope,) = torch.autograd.grad(mapped.sum(), temp)
    inside = torch.as_tensor(wet_bulb) + (temp.detach() - torch.as_tensor(wet_bulb) - MAP[1]) / MAP[0]
    plain = physics_next_c(inside.requires_grad_(), air, model._params)
    (plain_slope,) = torch.autograd.grad(plain.sum(), inside)
    expected = torch.as_tensor(wet_bulb) + MAP[0] * (plain.detach() - torch.as_tensor(wet_bulb)) + MAP[1]
    np.testing.assert_allclose(mapped.detach().numpy(), expected.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(slope.numpy(), plain_slope.numpy(), rtol=0, atol=1e-12)
    assert np.abs(mapped.detach().numpy() - physics_next_c(temp.detach(), air, model._params).numpy()).min() > 0.01


def test_a_mapped_hybrid_s_rollout_step_and_engines_agree(frame, weather):
    """The rollout (float64) is the float32 unroll of every engine, and step is the mapped white box's step."""
    model = _mapped(frame)
    rows = np.array([0, 300, 900])
    window = rows[:, None] + np.arange(150)
    features = torch.as_tensor(frame_features(frame, "weather")[window], dtype=torch.float32)
    measured = frame["basin_temp_noisy_c"].to_numpy()[window]
    fans = frame[["fan1_kw", "fan2_kw"]].to_numpy()[window]
    rolled = model.rollout(fans[:, 60:], weather, START_INDEX + rows + 60, 90, measured[:, :60],
                           history_fan_power_kw=fans[:, :60])
    for engine in ("fused", "fused_torch", "autograd"):
        unrolled, _ = model.unroll(features, torch.as_tensor(measured, dtype=torch.float32), 60, free_run=True,
                                   engine=engine)
        assert np.abs(rolled - unrolled.detach().numpy()).max() < 2e-4, engine
    unmapped = _hybrid(frame, head_seed=1).rollout(fans[:, 60:], weather, START_INDEX + rows + 60, 90,
                                                   measured[:, :60], history_fan_power_kw=fans[:, :60])
    assert np.abs(rolled - unmapped).max() > 0.05, "the map moves the prediction"
    features_k = features[:, 60]
    prev = torch.as_tensor(measured[:, 59], dtype=torch.float32)
    stepped, _ = model.step(model.initial_state(3), features_k, prev)
    corrected, _ = super(Hybrid, model).step(model.initial_state(3), features_k, prev)
    expected = physics_next_c(prev, model.air(features_k), model._params, model.approach(features_k)) - prev
    assert torch.allclose(stepped - corrected, expected, rtol=0, atol=1e-5)
    assert torch.abs(expected - (physics_next_c(prev, model.air(features_k), model._params) - prev)).min() > 1e-3


def test_the_approach_map_is_fitted_from_the_white_box_s_free_runs(weather):
    """On a log whose T_b is the white box's own with its approach scaled by 0.9 and shifted by +0.5 K (plus
    noise), the fit finds that map, and the mapped white box then misses by far less."""
    tower = get_preset("synthetic_plant")
    frame = generate_dataset(schedule="rich", days=4, seed=5, weather=weather, start=START_INDEX, preset=tower)
    truth, wet_bulb = frame["basin_temp_c"].to_numpy(), frame["wet_bulb_c"].to_numpy()
    noise = np.random.default_rng(0).normal(0.0, 0.1, len(frame))
    frame["basin_temp_noisy_c"] = wet_bulb + MAP[0] * (truth - wet_bulb) + MAP[1] + noise
    frame["basin_temp_c"] = frame["basin_temp_noisy_c"]
    model = make_model("Hybrid", "weather", Normalization.fit(frame_features(frame, "weather"), truth), tower)
    cross_validation = model.cross_validate_approach_map(frame, folds=2)
    assert model.approach_map is None and cross_validation["mapped_better"]
    record = model.fit_approach_map(frame)
    assert cross_validation["fit"] == record  # the recipe's final model takes the cross-validation's instead
    assert model.approach_map == (record["gain"], record["offset_k"])
    assert record["gain"] == pytest.approx(MAP[0], abs=0.02) and record["offset_k"] == pytest.approx(MAP[1], abs=0.15)
    assert record["fit_mae_after_k"] < 0.5 * record["fit_mae_before_k"]
    with pytest.raises(ValueError, match="already has an approach map"):
        model.fit_approach_map(frame)


def test_the_approach_map_travels_in_the_checkpoint_and_is_checked(frame, weather, tmp_path, rng):
    model = _mapped(frame)
    loaded = surrogates.load(surrogates.save(model, tmp_path / "mapped.safetensors"))
    assert loaded.approach_map == MAP
    fans, history = rng.uniform(0.0, 150.0, (2, 90, 2)), rng.uniform(24.0, 30.0, (2, 60))
    np.testing.assert_array_equal(loaded.rollout(fans, weather, [100, 9000], 90, history),
                                  model.rollout(fans, weather, [100, 9000], 90, history))
    tensors, metadata = model.to_checkpoint()
    assert Hybrid.from_checkpoint(tensors, {**metadata, "approach_map": None}).approach_map is None
    assert Hybrid.from_checkpoint(tensors, {k: v for k, v in metadata.items() if k != "approach_map"}).approach_map is None
    with pytest.raises(ValueError, match="approach_map must be null or have gain and offset_k"):
        Hybrid.from_checkpoint(tensors, {**metadata, "approach_map": {"gain": 0.9}})
    for gain, offset, field in ((0.0, 0.0, "gain"), (float("nan"), 0.0, "gain"), (1.0, float("inf"), "offset_k")):
        with pytest.raises(ValueError, match=f"approach map {field}"):
            model.set_approach_map(gain, offset)


def test_training_config_approach_map_is_the_hybrid_s_only(frame):
    with pytest.raises(ValueError, match="TrainingConfig.approach_map must be a bool"):
        TrainingConfig(approach_map="yes")
    with pytest.raises(ValueError, match="approach_map is the Hybrid's"):
        fit("LSTM", frame, config=dataclasses.replace(TINY_TRAINING, approach_map=True))
    model, _ = fit("Hybrid", frame, config=dataclasses.replace(TINY_TRAINING, approach_map=True, adam_iterations=0,
                                                               lbfgs_max_evaluations=0), preset="paper")
    assert model.approach_map is not None and model.training_info["approach_map"]["gain"] == model.approach_map[0]
