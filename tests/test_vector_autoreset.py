"""The native vector envs in Gymnasium's three autoreset modes: bit for bit Gymnasium's own
SyncVectorEnv of single envs, and Gymnasium's vector wrappers on them."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import vector as vector_wrappers

import coolingtower_env  # noqa: F401  (registers the ids)
from coolingtower_env import CoolingTowerVectorEnv

TRUTH, DISCRETE, SURROGATE = "CoolingTower-v0", "CoolingTowerDiscrete-v0", "CoolingTowerSurrogate-v0"
N_ENVS = 4
EPISODE_DAYS = 0.25  # 24 steps: a short run crosses several episode ends
VECTOR_GUIDE = Path(__file__).resolve().parents[1] / "docs" / "guide" / "vector.md"


def make_native(env_id: str, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(env_id, num_envs=N_ENVS, vectorization_mode="vector_entry_point",
                        episode_days=EPISODE_DAYS, **kwargs)


def make_sync(env_id: str, autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP) -> gym.vector.VectorEnv:
    """Gymnasium's SyncVectorEnv of single envs (make_vec passes its own kwargs to the single envs,
    so the vectoriser's autoreset_mode goes in vector_kwargs)."""
    return gym.make_vec(env_id, num_envs=N_ENVS, vectorization_mode="sync", episode_days=EPISODE_DAYS,
                        vector_kwargs={"autoreset_mode": autoreset_mode})


def assert_bit_equal(actual: Any, expected: Any, where: str = "") -> None:
    """``actual`` (native env) is ``expected`` (SyncVectorEnv) to the bit, through dicts and lists.

    Both keep ``final_obs`` in an object array (None where a sub-env has no entry); everything else
    must have the same dtype, shape and bytes.
    """
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and actual.keys() == expected.keys(), (where, sorted(actual), sorted(expected))
        for key, value in expected.items():
            assert_bit_equal(actual[key], value, f"{where}[{key!r}]")
    elif isinstance(expected, (list, tuple)):
        assert len(actual) == len(expected), where
        for i, (item, expected_item) in enumerate(zip(actual, expected)):
            assert_bit_equal(item, expected_item, f"{where}[{i}]")
    elif isinstance(expected, np.ndarray) and expected.dtype == object:
        assert len(actual) == len(expected), where
        for i, (item, expected_item) in enumerate(zip(actual, expected)):
            if expected_item is None:
                assert item is None, f"{where}[{i}]"
            else:
                assert_bit_equal(item, expected_item, f"{where}[{i}]")
    else:
        actual, expected = np.asarray(actual), np.asarray(expected)
        assert (actual.dtype, actual.shape) == (expected.dtype, expected.shape), (where, actual.dtype, expected.dtype)
        assert actual.tobytes() == expected.tobytes(), (where, actual, expected)


def random_actions(env: gym.vector.VectorEnv, n_steps: int, seed: int) -> list[np.ndarray]:
    """Actions of ``env``'s batch space; fan powers reach beyond the bounds to exercise clipping."""
    rng = np.random.default_rng(seed)
    space = env.single_action_space
    if isinstance(space, gym.spaces.MultiDiscrete):
        return [rng.integers(0, space.nvec, (N_ENVS, len(space.nvec))) for _ in range(n_steps)]
    return [rng.uniform(-0.1 * space.high, 1.1 * space.high, (N_ENVS, *space.shape)).astype(np.float32)
            for _ in range(n_steps)]


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("env_id", [TRUTH, DISCRETE, SURROGATE, "CoolingTower-v1", "CoolingTowerSurrogate-v1"])
def test_native_vector_env_equals_sync_vector_env_bit_for_bit(env_id, mode):
    """Same seeds and actions, across episode ends, partial resets (options["reset_mask"]) included:
    observations, rewards, flags and infos (final_obs / final_info in SAME_STEP) as SyncVectorEnv's."""
    native, sync = make_native(env_id, autoreset_mode=mode), make_sync(env_id, mode)
    assert native.metadata["autoreset_mode"] is mode and sync.metadata["autoreset_mode"] is mode
    assert_bit_equal(native.reset(seed=30), sync.reset(seed=30), "reset")
    half = np.arange(N_ENVS) % 2 == 0
    n_ends = np.zeros(N_ENVS, dtype=int)
    for step, actions in enumerate(random_actions(native, 60, seed=1)):
        if step == 5:  # desynchronise the episodes, re-seeding and setting T_b of half the sub-envs
            assert_bit_equal(native.reset(seed=70, options={"reset_mask": half.copy(), "basin_temp_c": 20.0}),
                             sync.reset(seed=70, options={"reset_mask": half.copy(), "basin_temp_c": 20.0}),
                             "partial reset")
        result = native.step(actions)
        assert_bit_equal(result, sync.step(actions), f"step {step}")
        ended = result[2] | result[3]
        n_ends += ended
        if mode is AutoresetMode.DISABLED and ended.any():
            assert_bit_equal(native.reset(options={"reset_mask": ended}), sync.reset(options={"reset_mask": ended}),
                             f"reset after step {step}")
    assert np.all(n_ends >= 2), n_ends  # every sub-env crossed at least two episode ends


@pytest.mark.parametrize("env_id", [TRUTH, SURROGATE])
def test_autoreset_mode_defaults_to_next_step_and_takes_members_and_values(env_id):
    default = make_native(env_id)
    assert default.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP is default.autoreset_mode
    for mode in AutoresetMode:
        for given in (mode, mode.value):
            assert make_native(env_id, autoreset_mode=given).metadata["autoreset_mode"] is mode
    assert type(default).metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP  # instances do not write to the class
    for bad in ("NEXT_STEP", "next_step", 1, None):
        with pytest.raises(ValueError, match=re.escape(f"autoreset_mode must be an AutoresetMode or one of "
                                                       f"['NextStep', 'SameStep', 'Disabled'], got {bad!r}")):
            make_native(env_id, autoreset_mode=bad)


def test_next_step_spends_a_step_on_the_reset_and_ignores_its_action():
    results = []
    for reset_step_action_kw in (0.0, 250.0):
        vector = make_native(TRUTH)
        vector.reset(seed=4)
        for _ in range(24):
            final_obs, _, _, truncated, step_infos = vector.step(np.full((N_ENVS, 2), 150.0, dtype=np.float32))
        assert truncated.all()
        results.append(vector.step(np.full((N_ENVS, 2), reset_step_action_kw, dtype=np.float32)))
    assert_bit_equal(results[0], results[1])  # the action of the reset step changes nothing
    obs, rewards, terminated, truncated, infos = results[0]
    assert not (terminated.any() or truncated.any()) and np.all(rewards == 0.0)
    assert not np.array_equal(obs, final_obs)
    # the reset's infos: a step's keys, nothing applied yet
    assert infos.keys() == step_infos.keys() and np.all(infos["fan_power_kw"] == 0.0)
    fresh = make_native(TRUTH)
    fresh.reset(seed=4)
    # the autoreset is each sub-env's second reset since the seed: the same start as a second reset()
    assert_bit_equal(infos, fresh.reset()[1])


def test_disabled_mode_needs_a_reset_of_the_finished_sub_envs():
    vector = make_native(TRUTH, autoreset_mode="Disabled")
    vector.reset(seed=0)
    actions = np.full((N_ENVS, 2), 100.0, dtype=np.float32)
    for _ in range(24):
        truncated = vector.step(actions)[3]
    assert truncated.all()
    with pytest.raises(gym.error.ResetNeeded, match=r"4 sub-env\(s\) ended .*reset_mask"):
        vector.step(actions)
    mask = np.array([True, True, False, False])
    vector.reset(options={"reset_mask": mask})
    with pytest.raises(gym.error.ResetNeeded, match=r"2 sub-env\(s\) ended \(first \[2, 3\]\)"):
        vector.step(actions)
    vector.reset(options={"reset_mask": ~mask})
    assert not vector.step(actions)[3].any()


def test_bad_reset_masks_are_refused_as_sync_vector_env_refuses_them():
    vector = make_native(TRUTH)
    vector.reset(seed=0)
    with pytest.raises(TypeError, match="reset_mask.*numpy array"):
        vector.reset(options={"reset_mask": [True] * N_ENVS})
    with pytest.raises(ValueError, match=r"reset_mask.*shape \(4,\), got \(3,\)"):
        vector.reset(options={"reset_mask": np.ones(3, dtype=bool)})
    with pytest.raises(TypeError, match="reset_mask.*dtype bool"):
        vector.reset(options={"reset_mask": np.ones(N_ENVS)})
    with pytest.raises(ValueError, match="reset_mask.*at least one"):
        vector.reset(options={"reset_mask": np.zeros(N_ENVS, dtype=bool)})


# Every wrapper of gymnasium.wrappers.vector, built on a vector env with Box observations and actions
WRAPPERS = {
    "VectorizeTransformObservation": lambda env: vector_wrappers.VectorizeTransformObservation(
        env, gym.wrappers.TransformObservation, func=lambda obs: obs - 1.0, observation_space=None),
    "TransformObservation": lambda env: vector_wrappers.TransformObservation(env, lambda obs: obs * 2.0),
    "FlattenObservation": vector_wrappers.FlattenObservation,
    "ReshapeObservation": lambda env: vector_wrappers.ReshapeObservation(env, (3, 4)),
    "RescaleObservation": lambda env: vector_wrappers.RescaleObservation(env, -1.0, 1.0),
    "DtypeObservation": lambda env: vector_wrappers.DtypeObservation(env, np.float64),
    "NormalizeObservation": vector_wrappers.NormalizeObservation,
    "VectorizeTransformAction": lambda env: vector_wrappers.VectorizeTransformAction(
        env, gym.wrappers.TransformAction, func=lambda action: action * 0.5, action_space=None),
    "TransformAction": lambda env: vector_wrappers.TransformAction(env, lambda actions: actions * 0.5),
    "ClipAction": vector_wrappers.ClipAction,
    "RescaleAction": lambda env: vector_wrappers.RescaleAction(env, -1.0, 1.0),
    "VectorizeTransformReward": lambda env: vector_wrappers.VectorizeTransformReward(
        env, gym.wrappers.TransformReward, func=lambda reward: reward / 100.0),
    "TransformReward": lambda env: vector_wrappers.TransformReward(env, lambda rewards: rewards / 100.0),
    "ClipReward": lambda env: vector_wrappers.ClipReward(env, -30.0, -5.0),
    "NormalizeReward": vector_wrappers.NormalizeReward,
    "RecordEpisodeStatistics": vector_wrappers.RecordEpisodeStatistics,
    "DictInfoToList": vector_wrappers.DictInfoToList,
}
NOT_APPLICABLE = {
    "FilterObservation": "Dict or Tuple observations",
    "GrayscaleObservation": "RGB image observations",
    "ResizeObservation": "image observations",
    "RecordVideo": "rendering (the native vector envs do not render)",
    "HumanRendering": "rendering (the native vector envs do not render)",
    "ArrayConversion": "the array_api_compat package, not a dependency",
    "NumpyToTorch": "the array_api_compat package, not a dependency",
    "JaxToNumpy": "jax, not a dependency",
    "JaxToTorch": "jax, not a dependency",
}


def test_every_gymnasium_vector_wrapper_is_tested_or_does_not_apply():
    assert set(vector_wrappers.__all__) == set(WRAPPERS) | set(NOT_APPLICABLE)
    assert not set(WRAPPERS) & set(NOT_APPLICABLE)


def _without_wall_time(infos: dict[str, Any]) -> dict[str, Any]:
    """RecordEpisodeStatistics' episode time ``t`` is wall-clock time, which no two runs share."""
    if "episode" in infos:
        infos = {**infos, "episode": {key: value for key, value in infos["episode"].items() if key != "t"}}
    return infos


@pytest.mark.parametrize("name", sorted(WRAPPERS))
@pytest.mark.parametrize("env_id", [TRUTH, SURROGATE])
def test_gymnasium_vector_wrappers_work_on_the_native_envs_in_the_default_mode(env_id, name):
    """Each wrapper on the native env (default autoreset mode) gives what it gives on Gymnasium's
    SyncVectorEnv (default mode, NEXT_STEP) across episode ends, bit for bit."""
    native, sync = (WRAPPERS[name](env) for env in (make_native(env_id), make_sync(env_id)))
    assert native.observation_space == sync.observation_space and native.action_space == sync.action_space
    assert_bit_equal(native.reset(seed=8), sync.reset(seed=8), "reset")
    native.action_space.seed(3)
    n_ends = 0
    for step in range(30):
        actions = native.action_space.sample()
        # copies: VectorizeTransformAction writes the transformed actions into the array it is given
        (*native_step, native_infos), (*sync_step, sync_infos) = native.step(actions.copy()), sync.step(actions.copy())
        assert_bit_equal(native_step, sync_step, f"step {step}")
        if name == "DictInfoToList":
            assert len(native_infos) == N_ENVS
        else:
            native_infos, sync_infos = _without_wall_time(native_infos), _without_wall_time(sync_infos)
        assert_bit_equal(native_infos, sync_infos, f"step {step} infos")
        n_ends += int(np.sum(native_step[2] | native_step[3]))
    assert n_ends == N_ENVS  # the 24-step episodes ended, and the reset step after them was compared too
    if name == "RecordEpisodeStatistics":
        assert len(native.return_queue) == N_ENVS


def _guide_python_block(containing: str) -> str:
    blocks = re.findall(r"```python\n(.*?)```", VECTOR_GUIDE.read_text(encoding="utf-8"), flags=re.DOTALL)
    matching = [block for block in blocks if containing in block]
    assert len(matching) == 1, f"expected one python block with {containing!r} in {VECTOR_GUIDE}, found {len(matching)}"
    return matching[0]


def test_the_vector_guides_cleanrl_loop_runs(capsys):
    """The vector guide's CleanRL-style loop (NormalizeObservation and RecordEpisodeStatistics on the
    native vector env) runs as printed and reports every day that ended."""
    namespace: dict[str, Any] = {}
    exec(compile(_guide_python_block("NormalizeObservation("), str(VECTOR_GUIDE), "exec"), namespace)
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 2 and all("mean daily return" in line for line in printed), printed
    envs = namespace["envs"]
    assert isinstance(envs.unwrapped, CoolingTowerVectorEnv)
    assert envs.unwrapped.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    statistics = envs
    while not isinstance(statistics, vector_wrappers.RecordEpisodeStatistics):
        statistics = statistics.env
    assert len(statistics.return_queue) == 2 * envs.num_envs
    assert envs.obs_rms.count > 200 * envs.num_envs  # the normalisation saw every step's observations
    assert np.all(np.abs(namespace["obs"]) < 10.0)
