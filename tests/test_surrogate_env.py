"""CoolingTowerSurrogate-v0: the truth's interface with a learned plant."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO

import coolingtower_env  # noqa: F401  (registers the env ids)
from coolingtower_env import PRESETS
from coolingtower_env.data.generate import generate_dataset
from coolingtower_env.envs.sb3 import SB3VecEnv
from surrogates import GreyBox, Normalization, make_model, save
from surrogates.features import frame_features
from surrogates.surrogate_env import RANGE_MARGIN, TRUST_RANGES, CoolingTowerSurrogateEnv, bundled_checkpoint_path
from surrogates.training import TRAINING_RANGE_COLUMNS
from helpers import ACTION_SPACE_ADVICE, actor_parameters, assert_ppo_trained, checker_warnings, tiny_ensemble

TRUTH, SURROGATE = "CoolingTower-v0", "CoolingTowerSurrogate-v0"
TRUST_KEYS = ("outside_training_range", "outside_training_range_fans", "outside_training_range_basin_temp",
              "outside_training_range_dry_bulb", "outside_training_range_hum_ratio", "outside_training_range_pressure",
              "surrogate_spread_k")
"""The trust-signal step infos the surrogate adds to the truth's (env docstring, docs/guide/surrogate.md)."""


def _untrained(tmp_path, name: str, *, preset: str = "paper", input_set: str = "weather",
               data: dict[str, list[float]] | None = None, seed: int = 0, hidden_units: int = 16):
    """A randomly initialised PhyLSTM_WF with real normalisation: enough for the mechanics.

    ``data``: its ``training_info["data"]`` (the training ranges the env flags); None records none.
    """
    frame = generate_dataset(schedule="rich", days=1, seed=seed, preset=preset)
    normalization = Normalization.fit(frame_features(frame, input_set), frame["basin_temp_noisy_c"].to_numpy())
    model = make_model("PhyLSTM_WF", input_set, normalization, preset, seed=seed, hidden_units=hidden_units)
    if data is not None:
        model.training_info = {"data": data}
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
        # the truth's keys and the trust signal's, at reset as at every step
        assert set(info_truth) <= set(info_surrogate) and set(info_surrogate) - set(info_truth) == set(TRUST_KEYS)
        assert not any(info_surrogate[key] for key in TRUST_KEYS)
    action = np.array([100.0, 200.0], dtype=np.float32)
    _, _, _, _, info_truth = truth.step(action)
    _, _, _, _, info_surrogate = surrogate.step(action)
    assert set(info_truth) <= set(info_surrogate)
    assert set(info_surrogate) - set(info_truth) == set(TRUST_KEYS)


def test_step_bookkeeping_follows_the_basin_balance(model_path, tmp_path):
    env = gym.make(SURROGATE, model_path=model_path)
    _, info = env.reset(seed=1)
    temp0 = info["basin_temp_c"]
    _, _, _, _, info = env.step(np.array([150.0, 150.0], dtype=np.float32))
    task = env.unwrapped.task
    expected_heat = task.process_heat_w - task.preset.thermal_mass_j_k * (info["basin_temp_c"] - temp0) / 900.0
    assert info["heat_rejection_w"] == pytest.approx(expected_heat, rel=1e-12)
    assert info["air_flow_kg_s"] > task.preset.natural_air_flow_kg_s
    # with a load meter the balance takes the heat the water takes, as the truth's physics does
    metered = task.preset.replace(load_scale=0.8, load_offset_w=-1.0e6)
    env = gym.make(SURROGATE, model_path=_untrained(tmp_path, "metered", preset=metered), preset=metered)
    _, info = env.reset(seed=1)
    temp0 = info["basin_temp_c"]
    _, _, _, _, info = env.step(np.array([150.0, 150.0], dtype=np.float32))
    (load_w,) = np.unique(task.process_heat_w)  # the paper's constant load
    assert info["process_heat_w"] == load_w  # the load as given
    true_heat_w = 0.8 * load_w - 1.0e6
    expected_heat = true_heat_w - metered.thermal_mass_j_k * (info["basin_temp_c"] - temp0) / 900.0
    assert info["heat_rejection_w"] == pytest.approx(expected_heat, rel=1e-12)


@pytest.mark.parametrize("n_envs, members", [(3, 1), (64, 1), (64, 3)])  # 64: the threaded build (PARALLEL_MIN_TOWERS)
def test_deterministic_and_vector_equals_single_envs_bit_for_bit(request, n_envs, members):
    """Observations, rewards and the trust-signal infos, for one model and for an ensemble."""
    model_path = request.getfixturevalue("model_path") if members == 1 else request.getfixturevalue("ensemble")[1]
    n_steps = 110  # past the 96-step episode end: autoreset included
    actions = _random_actions(n_steps, (n_envs, 2))
    vector = gym.make_vec(SURROGATE, num_envs=n_envs, vectorization_mode="vector_entry_point", model_path=model_path,
                          autoreset_mode=AutoresetMode.SAME_STEP)  # the single envs below reset within the step
    obs_v, _ = vector.reset(seed=10)
    trajectory_v, trust_v = [obs_v], []
    for action in actions:
        obs_v, reward_v, _, truncated_v, infos = vector.step(action)
        trajectory_v.append(np.concatenate([obs_v, reward_v[:, None]], axis=1))
        # a sub-env whose episode ended has the reset's infos at the top and the step's in final_info
        ended = infos.get("_final_info", np.zeros(n_envs, dtype=bool))
        trust_v.append(np.stack([np.where(ended, infos["final_info"][key] if ended.any() else 0, infos[key])
                                 .astype(np.float64) for key in TRUST_KEYS], axis=1))
    trust_v = np.array(trust_v)
    assert (members > 1) == bool((trust_v[..., -1] > 0).all())
    for i in sorted({0, 1, n_envs - 1}):
        runs, trusts = [], []
        for _ in range(2):  # twice: the same seed gives the same bits
            env = gym.make(SURROGATE, model_path=model_path)
            obs, _ = env.reset(seed=10 + i)
            rows, trust = [obs], []
            for action in actions[:, i]:
                obs, reward, _, truncated, info = env.step(action)
                rows.append(np.concatenate([obs, [reward]]))
                trust.append([float(info[key]) for key in TRUST_KEYS])
                if truncated:
                    obs, _ = env.reset()
                    rows[-1] = np.concatenate([obs, [reward]])
            runs.append(np.array(rows[1:]))
            trusts.append(np.array(trust))
        np.testing.assert_array_equal(runs[0], runs[1])
        np.testing.assert_array_equal(trusts[0], trusts[1])
        np.testing.assert_array_equal(runs[0], np.array([step[i] for step in trajectory_v[1:]]))
        np.testing.assert_array_equal(trusts[0], trust_v[:, i])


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
    """A checkpoint that records only the fan range (as those written before the T_b and weather
    ranges were): only the fans are flagged, beyond a margin of 0.1 % of the range."""
    path = _untrained(tmp_path, "narrow", data={"fan_power_range_kw": [100.0, 249.98]})
    env = gym.make(SURROGATE, model_path=path)
    assert env.unwrapped.plant.training_ranges == {"fans": (100.0, 249.98), "basin_temp": None, "dry_bulb": None,
                                                   "hum_ratio": None, "pressure": None}
    env.reset(seed=0)
    inside = env.step(np.array([150.0, 250.0], dtype=np.float32))[4]  # 250 kW: within the margin
    assert not inside["outside_training_range"] and not inside["outside_training_range_fans"]
    assert inside["outside_training_range"].dtype == bool and inside["outside_training_range"].shape == ()
    outside = env.step(np.array([99.8, 250.0], dtype=np.float32))[4]  # 0.2 kW below: beyond the 0.15 kW margin
    assert outside["outside_training_range"] and outside["outside_training_range_fans"]
    assert not any(outside[f"outside_training_range_{name}"] for name in TRUST_RANGES if name != "fans")
    vector = gym.make_vec(SURROGATE, num_envs=2, vectorization_mode="vector_entry_point", model_path=path)
    vector.reset(seed=0)
    infos = vector.step(np.array([[150.0, 150.0], [0.0, 150.0]], dtype=np.float32))[4]
    assert infos["outside_training_range"].tolist() == [False, True]
    assert infos["outside_training_range_fans"].tolist() == [False, True]
    assert infos["_outside_training_range_fans"].tolist() == [True, True]  # Gymnasium's presence mask: both have the key


@pytest.mark.parametrize("name, attribute", [("dry_bulb", "dry_bulb_c"), ("hum_ratio", "hum_ratio"),
                                             ("pressure", "pressure_pa")])
def test_a_weather_input_outside_the_training_range_at_any_minute_flags_the_step(tmp_path, name, attribute):
    """A range that holds the step's first 14 minutes but not its 15th flags the step; one that
    holds all 15 does not (in the single and in the vector env alike)."""
    env = gym.make(SURROGATE, model_path=_untrained(tmp_path, "probe"))
    start = env.unwrapped.task.resolve_start({"start": "2017-03-10 07:00"}, None)[0]
    values = getattr(env.unwrapped.task.weather, attribute)[start:start + 15]
    assert values[14] > values[:14].max(), "the probe needs a morning minute that leaves the first 14's range"
    for high, expected in ((float(values[:14].max()), True), (float(values.max()), False)):
        path = _untrained(tmp_path, f"{name}_{expected}", data={TRUST_RANGES[name]: [float(values.min()), high]})
        env = gym.make(SURROGATE, model_path=path)
        env.reset(options={"start": start})
        info = env.step(np.array([100.0, 100.0], dtype=np.float32))[4]
        assert bool(info[f"outside_training_range_{name}"]) is expected and bool(info["outside_training_range"]) is expected
        assert not any(info[f"outside_training_range_{other}"] for other in TRUST_RANGES if other != name)
        vector = gym.make_vec(SURROGATE, num_envs=2, vectorization_mode="vector_entry_point", model_path=path)
        vector.reset(options={"start": start})
        infos = vector.step(np.full((2, 2), 100.0, dtype=np.float32))[4]
        assert infos[f"outside_training_range_{name}"].tolist() == [expected, expected]


def test_a_basin_temperature_outside_the_training_range_at_any_minute_flags_the_step(tmp_path):
    """The flag follows the env's per-minute T_b path (the model's free run, as in
    test_env_steps_are_the_models_free_run_prediction), not only the step ends: the cooling step
    after a warming one is flagged by its first minutes. The bundled model, given a T_b range."""
    env = gym.make(SURROGATE)
    _, info = env.reset(options={"start": "2017-05-02 06:00"})
    actions = np.array([[250.0, 250.0]] * 2 + [[0.0, 0.0]] + [[250.0, 250.0]] * 3, dtype=np.float32)
    model = env.unwrapped.model
    path = model.rollout(np.repeat(actions.astype(np.float64), 15, axis=0), env.unwrapped.task.weather,
                         info["start_minute"], 90, np.full(60, info["basin_temp_c"]),
                         history_fan_power_kw=np.full((60, 2), 125.0))
    steps = path.reshape(6, 15)
    inner, ends = steps[:, :14].max(axis=1), steps[:, 14]
    probe_step = int(np.argmax(inner - ends))
    assert inner[probe_step] > ends[probe_step], "the probe needs a step whose T_b peaks before its end"
    low, high = float(path.min()), 0.5 * (inner[probe_step] + ends[probe_step])
    margin = RANGE_MARGIN * (high - low)
    assert np.abs(path - (high + margin)).min() > 1e-9, "no minute may sit on the flag bound"
    expected = [bool((step > high + margin).any()) for step in steps]
    assert expected[probe_step] and ends[probe_step] < high + margin, "flagged by an inner minute only"
    assert False in expected
    model.training_info = {"data": {"basin_temp_range_c": [low, high]}}
    env = gym.make(SURROGATE, model_path=save(model, tmp_path / "basin.safetensors"))
    env.reset(options={"start": "2017-05-02 06:00"})
    infos = [env.step(action)[4] for action in actions]
    assert [info["outside_training_range_basin_temp"] for info in infos] == expected
    assert [info["outside_training_range"] for info in infos] == expected


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory):
    """(frame, three checkpoints) of :func:`helpers.tiny_ensemble`."""
    return tiny_ensemble(tmp_path_factory.mktemp("ensemble"))


def test_training_records_the_ranges_the_env_flags(ensemble):
    frame, paths = ensemble
    env = gym.make(SURROGATE, model_path=paths[0])
    data = env.unwrapped.model.training_info["data"]
    measured = {"fan_power_range_kw": ["fan1_kw", "fan2_kw"], "basin_temp_range_c": ["basin_temp_noisy_c"],
                "dry_bulb_range_c": ["dry_bulb_c"], "hum_ratio_range": ["hum_ratio"], "pressure_range_pa": ["pressure_pa"]}
    assert set(measured) == set(TRAINING_RANGE_COLUMNS) == set(TRUST_RANGES.values())
    for key, columns in measured.items():
        values = frame[columns].to_numpy()
        assert data[key] == [values.min(), values.max()], key
    assert env.unwrapped.plant.training_ranges == {name: tuple(data[key]) for name, key in TRUST_RANGES.items()}


def test_ensemble_is_the_members_mean_and_reports_their_spread(ensemble):
    """Each member runs its own free run: the ensemble's T_b is the mean of the members run alone,
    ``surrogate_spread_k`` their population standard deviation; 0 for one model."""
    _, paths = ensemble
    actions = _random_actions(12, (2,), seed=2)

    def run(model_path):
        env = gym.make(SURROGATE, model_path=model_path)
        env.reset(options={"start": "2017-04-02 03:00"})
        return [env.step(action)[4] for action in actions]

    members = np.array([[info["basin_temp_c"] for info in run(path)] for path in paths])
    assert all(info["surrogate_spread_k"] == 0.0 for info in run(paths[0]))
    infos = run(paths)
    np.testing.assert_array_equal([info["basin_temp_c"] for info in infos], (members[0] + members[1] + members[2]) / 3)
    spread = np.array([info["surrogate_spread_k"] for info in infos])
    np.testing.assert_allclose(spread, members.std(axis=0), rtol=1e-12)
    assert (spread > 0).all()


def test_ensemble_members_must_fit_the_env_and_each_other(tmp_path, ensemble):
    _, paths = ensemble
    wider = _untrained(tmp_path, "wide", hidden_units=8)
    with pytest.raises(ValueError, match=f"{wider}: ensemble member has hidden_units=8.*has 16"):
        gym.make(SURROGATE, model_path=[paths[0], wider])
    package_model = _untrained(tmp_path, "package", preset="package")
    with pytest.raises(ValueError, match=f"{package_model}: the model was trained on preset 'package'"):
        gym.make_vec(SURROGATE, num_envs=2, vectorization_mode="vector_entry_point",
                     model_path=[paths[0], package_model])
    with pytest.raises(ValueError, match="model_path must name at least one checkpoint"):
        gym.make(SURROGATE, model_path=[])


def test_trust_keys_are_documented():
    guide = (Path(__file__).resolve().parents[1] / "docs" / "guide" / "surrogate.md").read_text(encoding="utf-8")
    for key in TRUST_KEYS:
        assert f"``{key}``" in CoolingTowerSurrogateEnv.__doc__, key
        assert f"`{key}`" in guide, key


def test_bundled_model_tracks_the_truth_over_a_day():
    """The documented accuracy (README, BENCHMARKS.md) on one day of random actions per step."""
    assert bundled_checkpoint_path().is_file()
    truth, surrogate = gym.make(TRUTH), gym.make(SURROGATE)
    actions = _random_actions(96, (2,), seed=3)
    for start in ("2017-09-01", "2017-11-15"):  # random actions, which its rich-schedule training data never held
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
