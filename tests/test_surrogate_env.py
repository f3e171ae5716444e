"""CoolingTowerSurrogate-v0: the truth's interface with a learned plant."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO

import coolingtower_env  # noqa: F401  (registers the env ids)
from coolingtower_env import PRESETS
from coolingtower_env.datagen import generate_dataset
from coolingtower_env.sb3 import SB3VecEnv
from surrogates import GreyBox, Normalization, make_model, save
from surrogates.features import frame_features
from surrogates.surrogate_env import CoolingTowerSurrogateEnv, bundled_checkpoint_path
from helpers import ACTION_SPACE_ADVICE, actor_parameters, assert_ppo_trained, checker_warnings

TRUTH, SURROGATE = "CoolingTower-v0", "CoolingTowerSurrogate-v0"


def _untrained(tmp_path, name: str, *, preset: str = "paper", input_set: str = "weather",
               fan_range_kw: tuple[float, float] | None = None, seed: int = 0):
    """A randomly initialised PhyLSTM_WF with real normalisation: enough for the mechanics."""
    frame = generate_dataset(schedule="rich", days=1, seed=seed, preset=preset)
    normalization = Normalization.fit(frame_features(frame, input_set), frame["basin_temp_noisy_c"].to_numpy())
    model = make_model("PhyLSTM_WF", input_set, normalization, preset, seed=seed)
    if fan_range_kw is not None:
        model.training_info = {"data": {"fan_power_range_kw": list(fan_range_kw)}}
    return save(model, tmp_path / f"{name}.safetensors")


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return _untrained(tmp_path_factory.mktemp("models"), "untrained")


def _random_actions(n_steps: int, shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 250.0, (n_steps, *shape)).astype(np.float32)


def test_checkers_pass_with_only_the_documented_warning(model_path):
    """README: each checker gives exactly one warning, the normalised-action advice, as on the truth."""
    for checker, caught in checker_warnings(lambda: gym.make(SURROGATE, model_path=model_path)).items():
        assert len(caught) == 1 and ACTION_SPACE_ADVICE in caught[0], (checker, caught)


def test_same_spaces_names_and_start_observation_as_the_truth(model_path):
    truth, surrogate = gym.make(TRUTH), gym.make(SURROGATE, model_path=model_path)
    assert truth.observation_space == surrogate.observation_space
    assert truth.action_space == surrogate.action_space
    assert truth.unwrapped.observation_names == surrogate.unwrapped.observation_names
    for options in (None, {"start": "2017-07-01 06:00", "basin_temp_c": 25.0}):
        obs_truth, info_truth = truth.reset(seed=7, options=options)
        obs_surrogate, info_surrogate = surrogate.reset(seed=7, options=options)
        np.testing.assert_array_equal(obs_truth, obs_surrogate)
        assert info_truth.keys() == info_surrogate.keys()
    action = np.array([100.0, 200.0], dtype=np.float32)
    _, _, _, _, info_truth = truth.step(action)
    _, _, _, _, info_surrogate = surrogate.step(action)
    assert set(info_truth) <= set(info_surrogate)
    assert set(info_surrogate) - set(info_truth) == {"outside_training_range"}


def test_step_bookkeeping_follows_the_basin_balance(model_path):
    env = gym.make(SURROGATE, model_path=model_path)
    _, info = env.reset(seed=1)
    temp0 = info["basin_temp_c"]
    _, _, _, _, info = env.step(np.array([150.0, 150.0], dtype=np.float32))
    task = env.unwrapped.task
    expected_heat = task.process_heat_w - task.preset.thermal_mass_j_k * (info["basin_temp_c"] - temp0) / 900.0
    assert info["heat_rejection_w"] == pytest.approx(expected_heat, rel=1e-12)
    assert info["air_flow_kg_s"] > task.preset.natural_air_flow_kg_s


@pytest.mark.parametrize("n_envs", [3, 64])  # 64: the threaded build of the kernels (PARALLEL_MIN_TOWERS)
def test_deterministic_and_vector_equals_single_envs_bit_for_bit(model_path, n_envs):
    n_steps = 110  # past the 96-step episode end: autoreset included
    actions = _random_actions(n_steps, (n_envs, 2))
    vector = gym.make_vec(SURROGATE, num_envs=n_envs, vectorization_mode="vector_entry_point", model_path=model_path,
                          autoreset_mode=AutoresetMode.SAME_STEP)  # the single envs below reset within the step
    obs_v, _ = vector.reset(seed=10)
    trajectory_v = [obs_v]
    for action in actions:
        obs_v, reward_v, _, truncated_v, _ = vector.step(action)
        trajectory_v.append(np.concatenate([obs_v, reward_v[:, None]], axis=1))
    for i in sorted({0, 1, n_envs - 1}):
        runs = []
        for _ in range(2):  # twice: the same seed gives the same bits
            env = gym.make(SURROGATE, model_path=model_path)
            obs, _ = env.reset(seed=10 + i)
            rows = [obs]
            for action in actions[:, i]:
                obs, reward, _, truncated, _ = env.step(action)
                rows.append(np.concatenate([obs, [reward]]))
                if truncated:
                    obs, _ = env.reset()
                    rows[-1] = np.concatenate([obs, [reward]])
            runs.append(np.array(rows[1:]))
        np.testing.assert_array_equal(runs[0], runs[1])
        np.testing.assert_array_equal(runs[0], np.array([step[i] for step in trajectory_v[1:]]))


def test_mismatched_checkpoints_are_refused(tmp_path):
    package_model = _untrained(tmp_path, "package", preset="package")
    with pytest.raises(ValueError, match="preset 'package'"):
        gym.make(SURROGATE, model_path=package_model)
    paper_inputs = _untrained(tmp_path, "paper_inputs", input_set="paper")
    with pytest.raises(ValueError, match="input set 'paper'"):
        gym.make(SURROGATE, model_path=paper_inputs)
    greybox = save(GreyBox("paper", parameters={"airflow_scale": 1.0, "range_k": 9.0, "thermal_mass_scale": 1.0}),
                   tmp_path / "greybox.safetensors")
    with pytest.raises(ValueError, match="recurrent model"):
        gym.make(SURROGATE, model_path=greybox)
    wider_fans = _untrained(tmp_path, "wider_fans", preset=PRESETS["paper"].replace(fan_power_max_kw=300.0))
    with pytest.raises(ValueError, match="action range is 0-300 kW per fan, the env's is 0-250 kW"):
        gym.make(SURROGATE, model_path=wider_fans)
    with pytest.raises(FileNotFoundError):
        gym.make(SURROGATE, model_path=tmp_path / "missing.safetensors")


def test_actions_outside_the_training_range_are_flagged(tmp_path):
    path = _untrained(tmp_path, "narrow", fan_range_kw=(100.0, 250.0))
    env = gym.make(SURROGATE, model_path=path)
    env.reset(seed=0)
    assert env.step(np.array([150.0, 250.0], dtype=np.float32))[4]["outside_training_range"] is False
    assert env.step(np.array([50.0, 250.0], dtype=np.float32))[4]["outside_training_range"] is True
    vector = gym.make_vec(SURROGATE, num_envs=2, vectorization_mode="vector_entry_point", model_path=path)
    vector.reset(seed=0)
    infos = vector.step(np.array([[150.0, 150.0], [0.0, 150.0]], dtype=np.float32))[4]
    assert infos["outside_training_range"].tolist() == [False, True]


def test_bundled_model_tracks_the_truth_over_a_day():
    """The documented accuracy (README, BENCHMARKS.md) on one day of random actions per step."""
    assert bundled_checkpoint_path().is_file()
    truth, surrogate = gym.make(TRUTH), gym.make(SURROGATE)
    actions = _random_actions(96, (2,), seed=3)
    for start in ("2017-09-01", "2017-11-15"):  # both after the bundled model's training window
        truth.reset(options={"start": start})
        surrogate.reset(options={"start": start})
        errors, costs = [], []
        for action in actions:
            _, reward_truth, _, _, info_truth = truth.step(action)
            _, reward_surrogate, _, _, info_surrogate = surrogate.step(action)
            errors.append(abs(info_truth["basin_temp_c"] - info_surrogate["basin_temp_c"]))
            costs.append((info_truth["cost_eur"], info_surrogate["cost_eur"]))
        costs = np.array(costs).sum(axis=0)
        assert np.mean(errors) < 0.3, (start, np.mean(errors))
        assert abs(costs[1] - costs[0]) < 0.03 * costs[0], (start, costs)


@pytest.mark.parametrize("env_id", [TRUTH, SURROGATE])
def test_code_written_for_the_truth_runs_unchanged_on_the_surrogate(env_id):
    vec_env = SB3VecEnv(gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point",
                                     autoreset_mode=AutoresetMode.SAME_STEP))
    model = PPO("MlpPolicy", vec_env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    initial_actor = actor_parameters(model)
    model.learn(256)
    assert_ppo_trained(model, initial_actor, 256)
    action, _ = model.predict(vec_env.reset(), deterministic=True)
    assert action.shape == (4, 2)


def test_surrogate_env_class_is_a_truth_env(model_path):
    env = gym.make(SURROGATE, model_path=model_path)
    assert isinstance(env.unwrapped, CoolingTowerSurrogateEnv)
    assert isinstance(env.unwrapped, coolingtower_env.CoolingTowerEnv)


def test_env_steps_are_the_models_free_run_prediction(model_path):
    """The env's T_b after each step is the model's rollout from the documented steady history
    (to the last bit or so: the two compiled loops may round one operation differently)."""
    env = gym.make(SURROGATE, model_path=model_path)
    _, info = env.reset(options={"start": "2017-05-02 06:00"})
    start, temp0 = info["start_minute"], info["basin_temp_c"]
    actions = _random_actions(8, (2,), seed=5)
    temps = [env.step(action)[4]["basin_temp_c"] for action in actions]
    model = env.unwrapped.model
    fans = np.repeat(actions.astype(np.float64), 15, axis=0)
    mid = np.full((60, 2), 125.0)
    predicted = model.rollout(fans, env.unwrapped.task.weather, start, len(fans), np.full(60, temp0),
                              history_fan_power_kw=mid)
    np.testing.assert_allclose(temps, predicted[14::15], rtol=1e-13, atol=0.0)
