"""The native vector env: bit-equal to single envs, SAME_STEP autoreset, and the SB3 adapter
(the other autoreset modes: test_vector_autoreset.py)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import coolingtower_env  # noqa: F401
from coolingtower_env import CoolingTowerVectorEnv
from coolingtower_env.envs.sb3 import SB3VecEnv
from helpers import MERKEL_PACKAGE, actor_parameters, assert_ppo_trained

N_ENVS = 6


def make_vec(env_id="CoolingTower-v0", num_envs=N_ENVS, **kwargs):
    """The native vector env in SAME_STEP autoreset (this file's tests rely on it; SB3 needs it)."""
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)


@pytest.mark.parametrize("env_id, kwargs", [("CoolingTower-v0", {}), ("CoolingTowerDiscrete-v0", {}),
                                            ("CoolingTower-v0", {"preset": "package", "reward": "demand_response"}),
                                            ("CoolingTower-v0", {"preset": MERKEL_PACKAGE})])
def test_vector_env_reproduces_single_envs_bit_for_bit(env_id, kwargs):
    vector = make_vec(env_id, **kwargs)
    assert isinstance(vector, CoolingTowerVectorEnv)
    singles = [gym.make(env_id, **kwargs) for _ in range(N_ENVS)]
    obs_vec, info_vec = vector.reset(seed=100)
    obs_single = np.stack([env.reset(seed=100 + i)[0] for i, env in enumerate(singles)])
    assert np.array_equal(obs_vec, obs_single)
    vector.action_space.seed(5)
    n_resets = 0
    for _ in range(2 * 96 + 7):
        actions = vector.action_space.sample()
        if env_id == "CoolingTower-v0":  # also exercise clipping
            actions = actions * 1.2 - 0.05 * vector.single_action_space.high
        obs_vec, rew_vec, term_vec, trunc_vec, info_vec = vector.step(actions)
        for i, env in enumerate(singles):
            obs, reward, terminated, truncated, info = env.step(actions[i])
            assert reward == rew_vec[i] and terminated == term_vec[i] and truncated == trunc_vec[i]
            # as in SyncVectorEnv, a sub-env reset within the step has that step's infos in final_info
            step_info = info_vec["final_info"] if truncated else info_vec
            assert info["basin_temp_c"] == step_info["basin_temp_c"][i]
            assert info["action_clipped"] == step_info["action_clipped"][i]
            if truncated:
                n_resets += 1
                assert np.array_equal(info_vec["final_obs"][i], obs)
                assert info_vec["_final_obs"][i]
                assert info_vec["final_info"]["cost_eur"][i] == info["cost_eur"]
                obs, _ = env.reset()
            assert np.array_equal(obs_vec[i], obs)
    assert n_resets == 2 * N_ENVS


def test_vector_env_metadata_spaces_and_errors():
    vector = make_vec()
    assert vector.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert vector.observation_space.shape == (N_ENVS, 12)
    assert vector.action_space.shape == (N_ENVS, 2)
    vector.reset(seed=0)
    with pytest.raises(ValueError, match="actions must have shape"):
        vector.step(np.zeros((N_ENVS + 1, 2)))
    with pytest.raises(ValueError, match="finite"):
        vector.step(np.full((N_ENVS, 2), np.nan))
    with pytest.raises(ValueError, match="num_envs"):
        CoolingTowerVectorEnv(num_envs=0)
    obs, infos = vector.reset(options={"start": "2017-05-05"})
    assert np.all(infos["start_minute"] == 124 * 1440)
    assert np.all(obs == obs[0])


def test_vector_env_seeding_is_deterministic():
    def run(seed):
        vector = make_vec()
        obs, _ = vector.reset(seed=seed)
        vector.action_space.seed(seed)
        rewards = [vector.step(vector.action_space.sample())[1] for _ in range(30)]
        return obs, np.array(rewards)

    (obs_a, rew_a), (obs_b, rew_b) = run(3), run(3)
    assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b)
    assert not np.array_equal(run(4)[0], obs_a)


def test_sb3_adapter_steps_resets_and_reports_terminal_observations():
    sb3_env = SB3VecEnv(make_vec(episode_days=0.25), info_keys=("cost_eur",))
    sb3_env.seed(9)
    obs = sb3_env.reset()
    assert obs.shape == (N_ENVS, 12)
    reference = make_vec(episode_days=0.25)
    ref_obs, _ = reference.reset(seed=9)
    assert np.array_equal(obs, ref_obs)
    actions = np.full((N_ENVS, 2), 100.0, dtype=np.float32)
    for step in range(24):
        obs, rewards, dones, infos = sb3_env.step(actions)
        assert rewards.dtype == np.float32 and len(infos) == N_ENVS and "cost_eur" in infos[0]
        assert dones.all() == (step == 23)
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"].shape == (12,) for info in infos)
    assert sb3_env.get_attr("num_envs") == [N_ENVS] * N_ENVS


def test_ppo_learns_a_few_steps_on_the_adapter():
    sb3_env = VecMonitor(SB3VecEnv(make_vec(num_envs=4, episode_days=0.25)))
    model = PPO("MlpPolicy", sb3_env, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    initial_actor = actor_parameters(model)
    model.learn(total_timesteps=256)
    assert_ppo_trained(model, initial_actor, 256)
    # 64 steps per sub-env: two whole 24-step episodes each, seen by VecMonitor through the adapter's dones
    assert [episode["l"] for episode in model.ep_info_buffer] == [24] * 8
    action, _ = model.predict(sb3_env.reset(), deterministic=True)
    assert action.shape == (4, 2)


def test_sb3_adapter_refuses_a_vector_env_in_another_autoreset_mode():
    with pytest.raises(ValueError, match="SAME_STEP.*got autoreset_mode <AutoresetMode.NEXT_STEP"):
        SB3VecEnv(gym.make_vec("CoolingTower-v0", num_envs=2, vectorization_mode="vector_entry_point"))


def test_sb3_adapter_equals_sb3s_own_dummy_vec_env_of_single_envs():
    """SB3 sees through the adapter exactly what its DummyVecEnv of single envs shows it (SAME_STEP
    autoreset, terminal observations, the last step's info of a finished sub-env), bit for bit."""
    info_keys = ("cost_eur", "basin_temp_c", "start_minute")
    adapter = SB3VecEnv(make_vec(episode_days=0.25), info_keys=info_keys)
    reference = DummyVecEnv([lambda: gym.make("CoolingTower-v0", episode_days=0.25) for _ in range(N_ENVS)])
    for env in (adapter, reference):
        env.seed(21)
    np.testing.assert_array_equal(adapter.reset(), reference.reset())
    actions = np.random.default_rng(2).uniform(-10.0, 260.0, (50, N_ENVS, 2)).astype(np.float32)
    n_done = 0
    for action in actions:
        obs, rewards, dones, infos = adapter.step(action)
        obs_ref, rewards_ref, dones_ref, infos_ref = reference.step(action)
        np.testing.assert_array_equal(obs, obs_ref)
        assert rewards.tobytes() == rewards_ref.tobytes() and np.array_equal(dones, dones_ref)
        for info, info_ref, done in zip(infos, infos_ref, dones):
            # DummyVecEnv sets TimeLimit.truncated on every step, the adapter where SB3 reads it (done)
            keys = (*info_keys, "TimeLimit.truncated") if done else info_keys
            expected = {key: info_ref[key] for key in keys if key in info_ref}
            assert {key: value for key, value in info.items() if key != "terminal_observation"} == expected
            if "terminal_observation" in info_ref:
                np.testing.assert_array_equal(info["terminal_observation"], info_ref["terminal_observation"])
            assert ("terminal_observation" in info) == ("terminal_observation" in info_ref)
        n_done += int(dones.sum())
    assert n_done == 2 * N_ENVS
