"""surrogates.training: physics residual units, determinism, loss decrease, free-run option, config errors."""

import numpy as np
import pytest
import torch

from coolingtower_env import get_preset
from coolingtower_env.data.generate import generate_dataset
from surrogates import torch_physics
from surrogates.features import frame_physics_inputs
from surrogates.training import PHYSICS_TEMP_RANGE_C, TrainingConfig, fit, physics_residual_k_per_min

torch.set_num_threads(1)

TINY = dict(adam_iterations=6, lbfgs_max_evaluations=6, batch_windows=6, lbfgs_windows=6, segment_minutes=8,
            progress=False, curriculum_start_minutes=2)


@pytest.fixture(scope="module")
def frame(weather):
    return generate_dataset(schedule="rich", days=1, seed=5, weather=weather, start=150 * 1440)


def _truth_pairs(frame):
    truth = torch.as_tensor(frame["basin_temp_c"].to_numpy(copy=True))
    inputs = torch.as_tensor(frame_physics_inputs(frame))
    return truth[1:], truth[:-1], inputs[1:]


def test_residual_of_the_true_trajectory_is_zero_in_k_per_min(frame):
    temp, prev, inputs = _truth_pairs(frame)
    params = torch.as_tensor(get_preset("paper").as_vector())
    residual = physics_residual_k_per_min(temp, prev, inputs, params)
    rate_k_per_min = temp - prev  # one-minute differences of the truth
    assert rate_k_per_min.abs().max() > 0.05  # the data moves: a unit error would show
    assert residual.abs().max() < 1e-9
    # H itself at the minute's midpoint state is the same K/min rate to O(dt²), not 1/60 or 60 times it
    fan1, fan2, dry_bulb, hum_ratio, pressure, heat = inputs.unbind(-1)
    midpoint_rate = torch_physics.basin_temp_rate_k_per_min(0.5 * (temp + prev), fan1, fan2, dry_bulb, hum_ratio,
                                                             pressure, heat, params)
    assert torch.allclose(midpoint_rate, rate_k_per_min, atol=2e-3 * rate_k_per_min.abs().max())


def test_residual_sees_a_wrong_prediction(frame):
    temp, prev, inputs = _truth_pairs(frame)
    params = torch.as_tensor(get_preset("paper").as_vector())
    residual = physics_residual_k_per_min(temp + 0.01, prev, inputs, params)
    np.testing.assert_allclose(residual.numpy(), 0.01, atol=1e-9)


def test_residual_stays_finite_for_a_wild_prediction(frame):
    """An L-BFGS trial point may predict near boiling, where the truth's step is NaN: beyond the bound
    of PHYSICS_TEMP_RANGE_C the physics is evaluated at the bound, with no gradient through it."""
    _, _, inputs = _truth_pairs(frame)
    params = torch.as_tensor(get_preset("paper").as_vector())
    high = PHYSICS_TEMP_RANGE_C[1]
    prev = torch.tensor([high + 21.6, 400.0, high], dtype=torch.float64, requires_grad=True)
    residual = physics_residual_k_per_min(torch.full((3,), 30.0, dtype=torch.float64), prev, inputs[:3], params)
    assert torch.isfinite(residual).all()
    # beyond the bound the physics term is that of the bound: d residual / d prev = -1 (the difference only)
    residual.sum().backward()
    assert prev.grad[:2].tolist() == [-1.0, -1.0] and prev.grad[2] != -1.0
    at_bound = physics_residual_k_per_min(torch.full((1,), 30.0, dtype=torch.float64), prev[2:].detach(), inputs[:1],
                                          params)
    increment_at_bound = 30.0 - high - at_bound
    assert torch.allclose(residual[0], 30.0 - prev[0].detach() - increment_at_bound)


@pytest.mark.parametrize("kind", ["NN", "PhyLSTM_WF"])
def test_same_seed_same_loss_history_and_weights(kind, frame):
    config = TrainingConfig(**TINY, seed=7)
    first, result1 = fit(kind, frame, config=config)
    second, result2 = fit(kind, frame, config=config)
    assert result1.loss == result2.loss and len(result1.loss) >= 7
    for (name, a), (_, b) in zip(first.state_dict().items(), second.state_dict().items()):
        assert torch.equal(a, b), name
    third, result3 = fit(kind, frame, config=TrainingConfig(**TINY, seed=8))
    assert result3.loss != result1.loss


@pytest.mark.parametrize("kind", ["NN", "LSTM", "PhyNN", "PhyLSTM_WOF", "PhyLSTM_WF"])
def test_training_reduces_the_loss(kind, frame):
    config = TrainingConfig(**(TINY | dict(adam_iterations=30, lbfgs_max_evaluations=25)))
    model, result = fit(kind, frame, config=config, input_set="paper")
    # torch's L-BFGS checks max_eval between iterations; its last strong-Wolfe line search may add up
    # to max_ls = 25 evaluations (26 happened here on an AMD EPYC, whose rounding took another path)
    assert result.phase.count("adam") == 30 and 1 <= result.phase.count("lbfgs") <= 25 + 25
    lbfgs = [loss for loss, phase in zip(result.loss, result.phase) if phase == "lbfgs"]
    assert min(lbfgs) < 0.9 * lbfgs[0]  # L-BFGS on its fixed subset
    assert np.mean(result.loss[-5:]) < np.mean(result.loss[:5])
    physics = np.array(result.physics_mse_k2_per_min2)
    assert (physics > 0).all() if model.physics_informed else (physics == 0).all()
    info = model.training_info
    assert info["data"]["n_minutes"] == len(frame) and info["config"]["adam_iterations"] == 30
    assert info["adam_seconds_per_iteration"] > 0


def test_free_run_training_runs_and_differs_from_teacher_forcing(frame, weather):
    teacher, teacher_result = fit("PhyLSTM_WF", frame, config=TrainingConfig(**TINY))
    free, free_result = fit("PhyLSTM_WF", frame, config=TrainingConfig(**TINY, training_mode="free_run"))
    assert free_result.loss != teacher_result.loss
    assert np.all(np.isfinite(free_result.loss))
    history = frame["basin_temp_noisy_c"].to_numpy()[:60]
    fans = frame[["fan1_kw", "fan2_kw"]].to_numpy()[60:120]
    start = frame.attrs["metadata"]["start_index"] + 60
    assert not np.allclose(teacher.rollout(fans, weather, start, 60, history),
                           free.rollout(fans, weather, start, 60, history))
    with pytest.raises(ValueError, match="free_run.*PhyLSTM_WF"):
        fit("PhyLSTM_WOF", frame, config=TrainingConfig(**TINY, training_mode="free_run"))


def test_zero_budgets_leave_the_initial_model(frame):
    model, result = fit("PhyNN", frame, config=TrainingConfig(**(TINY | dict(adam_iterations=0,
                                                                           lbfgs_max_evaluations=0))))
    reference, _ = fit("PhyNN", frame, config=TrainingConfig(**(TINY | dict(adam_iterations=0,
                                                                           lbfgs_max_evaluations=0))))
    assert result.loss == []
    assert all(torch.equal(a, b) for a, b in zip(model.parameters(), reference.parameters()))


@pytest.mark.parametrize("field, value", [("adam_iterations", -1), ("learning_rate", float("nan")),
                                          ("segment_minutes", 0), ("training_mode", "scheduled"),
                                          ("torch_threads", 0), ("batch_windows", 1.5),
                                          ("adam_plateau_window", -1), ("adam_plateau_patience", 0),
                                          ("adam_plateau_min_improvement", -0.1)])
def test_config_errors_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"TrainingConfig.{field}"):
        TrainingConfig(**{field: value})


def test_plateau_rule_stops_adam_on_a_flat_loss_and_is_refused_in_free_run(frame):
    budget = TINY | dict(adam_iterations=40, lbfgs_max_evaluations=0)
    # a 100 % improvement per block is never met: Adam stops after 1 + patience blocks
    _, stopped = fit("NN", frame, config=TrainingConfig(**budget, adam_plateau_window=5, adam_plateau_patience=2,
                                                          adam_plateau_min_improvement=1.0))
    assert stopped.phase.count("adam") == 15
    _, full = fit("NN", frame, config=TrainingConfig(**budget))
    assert full.phase.count("adam") == 40
    assert full.loss[:15] == stopped.loss  # the same run up to the stop
    with pytest.raises(ValueError, match="adam_plateau_window must be 0 with training_mode 'free_run'"):
        TrainingConfig(training_mode="free_run", adam_plateau_window=50)


def test_lbfgs_snapshots_are_the_weights_of_the_smaller_budgets_on_one_path(frame):
    """A run with snapshots at 6 and 12 evaluations follows the path of a single run (each resumed
    chunk re-evaluates its start point once), and its snapshot at 6 is a 6-evaluation run's weights."""
    budget = TINY | dict(lbfgs_max_evaluations=18)
    _, single = fit("LSTM", frame, config=TrainingConfig(**budget))
    _, laddered = fit("LSTM", frame, config=TrainingConfig(**budget, lbfgs_snapshot_evaluations=(6, 12)))
    six, six_result = fit("LSTM", frame, config=TrainingConfig(**(TINY | dict(lbfgs_max_evaluations=6))))
    assert sorted(laddered.lbfgs_snapshots) == [6, 12]
    for name, weights in six.state_dict().items():
        assert torch.equal(laddered.lbfgs_snapshots[6][name], weights), name
    assert any(not torch.equal(laddered.lbfgs_snapshots[6][name], weights)
               for name, weights in laddered.lbfgs_snapshots[12].items())
    single_lbfgs = [loss for loss, phase in zip(single.loss, single.phase) if phase == "lbfgs"]
    laddered_lbfgs = [loss for loss, phase in zip(laddered.loss, laddered.phase) if phase == "lbfgs"]
    assert 18 <= len(laddered_lbfgs) <= 18 + 2  # torch's L-BFGS may finish its last line search
    restart = six_result.phase.count("lbfgs")  # the second chunk's first evaluation: the first one's end point again
    assert laddered_lbfgs[restart] in laddered_lbfgs[:restart]
    resumed = laddered_lbfgs[:restart] + laddered_lbfgs[restart + 1:]
    assert resumed[:12] == single_lbfgs[:12]


@pytest.mark.parametrize("snapshots", [(6,), (0,), [3], (2.5,), (True,)])
def test_lbfgs_snapshots_must_lie_below_the_budget(snapshots):
    with pytest.raises(ValueError, match="TrainingConfig.lbfgs_snapshot_evaluations"):
        TrainingConfig(lbfgs_max_evaluations=6, lbfgs_snapshot_evaluations=snapshots)


def test_too_short_data_is_an_error(frame):
    with pytest.raises(ValueError, match="fewer than one window"):
        fit("LSTM", frame.iloc[:50], config=TrainingConfig(**TINY))


def test_precomputed_teacher_forcing_residual_equals_the_generic_one(frame):
    from surrogates.training import WindowData, window_loss

    model, _ = fit("PhyLSTM_WF", frame, config=TrainingConfig(**TINY))
    data = WindowData(frame, "weather", model.preset)
    windows = data.gather(np.array([0, 400, 1000]), 80)
    params = torch.as_tensor(get_preset("paper").as_vector())
    config = TrainingConfig(**TINY, l2_lambda=0.0)
    with torch.no_grad():
        _, _, physics_mse = window_loss(model, windows, 60, False, config, params)
        predicted, prev = model.unroll(windows["features"], windows["measured_c"], 60)
        direct = physics_residual_k_per_min(predicted, prev, windows["physics_inputs"][:, 60:], params)
    assert physics_mse == pytest.approx(float(torch.mean(direct ** 2)), rel=1e-4)
