"""surrogates.lstm_kernel: its exp, the same bits for a tower alone as among up to 4096, agreement with torch."""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numba
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

import coolingtower_env  # noqa: F401  (registers the env ids)
from surrogates.checkpoint import load
from surrogates.features import weather_features
from surrogates.lstm_kernel import BLOCK_TOWERS, exp_lanes
from surrogates.models import Normalization, make_model
from surrogates.surrogate_env import bundled_checkpoint_path

torch.set_num_threads(1)

FIVE_DAYS_MIN = 5 * 1440


@numba.njit(error_model="numpy")
def _exp_loop(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):  # vectorised by LLVM: four values per instruction
        out[i] = exp_lanes(x[i])


def test_exp_lanes_is_within_one_ulp_of_libm_and_the_same_in_simd_lanes_as_alone(rng):
    x = np.concatenate([rng.uniform(-708.0, 709.0, 100_000), rng.uniform(-40.0, 40.0, 100_000),
                        [0.0, -0.0, 1e-300, -1e-300, 0.5 * math.log(2.0), -708.0, 709.0]])
    vectorised = np.empty_like(x)
    _exp_loop(x, vectorised)
    libm = np.array([math.exp(value) for value in x])
    assert np.max(np.abs(vectorised - libm) / np.spacing(libm)) <= 1.0
    # the scalar build (one call per value) rounds as the SIMD lanes do
    some = x[::997]
    np.testing.assert_array_equal([exp_lanes(value) for value in some], vectorised[::997])
    assert exp_lanes(-1000.0) == exp_lanes(-708.0) > 0.0 and exp_lanes(1000.0) == exp_lanes(709.0) < math.inf
    assert math.isnan(exp_lanes(math.nan))


def _rollout_case(model, weather, rng, n_rows: int, horizon: int):
    """Random fans (held 15 min - 6 h, as the rich schedule), starts and histories for ``n_rows`` rollouts."""
    history_min = model.history_minutes
    fans = np.repeat(rng.uniform(0.0, 250.0, (n_rows, (history_min + horizon) // 15 + 1, 2)), 15, axis=1)
    fans = fans[:, :history_min + horizon]
    starts = rng.integers(0, len(weather), n_rows)
    history = rng.uniform(20.0, 35.0, (n_rows, 1)) + np.cumsum(rng.normal(0.0, 0.02, (n_rows, history_min)), axis=1)
    return fans, starts, history


def _rollout(model, weather, case, rows):
    fans, starts, history = case
    history_min = model.history_minutes
    return model.rollout(fans[rows, history_min:], weather, starts[rows], fans.shape[1] - history_min, history[rows],
                         history_fan_power_kw=fans[rows, :history_min])


def test_a_tower_gives_the_same_bits_alone_as_among_up_to_4096_towers(weather, rng):
    """Rollouts of 1 to 4096 rows, blocks full and partial, a row at every lane of a block."""
    model = load(bundled_checkpoint_path())
    case = _rollout_case(model, weather, rng, 4096, 15)
    together = _rollout(model, weather, case, np.arange(4096))
    for n_rows in (1, 2, 3, 5, BLOCK_TOWERS - 1, BLOCK_TOWERS, BLOCK_TOWERS + 1, 100, 1024):
        np.testing.assert_array_equal(_rollout(model, weather, case, np.arange(n_rows)), together[:n_rows], str(n_rows))
    for row in (0, 1, BLOCK_TOWERS - 1, BLOCK_TOWERS, 4095):
        np.testing.assert_array_equal(_rollout(model, weather, case, np.array([row]))[0], together[row], str(row))
    reversed_rows = np.arange(4096)[::-1]
    np.testing.assert_array_equal(_rollout(model, weather, case, reversed_rows), together[reversed_rows])


def test_a_sub_env_of_a_4096_env_vector_env_is_the_single_env_bit_for_bit(rng):
    """The env kernels (warm-up, then threaded steps over 128 blocks) against the single env's one-tower block."""
    n_envs, n_steps = 4096, 3
    actions = rng.uniform(0.0, 250.0, (n_steps, n_envs, 2)).astype(np.float32)
    vector = gym.make_vec("CoolingTowerSurrogate-v0", num_envs=n_envs, vectorization_mode="vector_entry_point",
                          autoreset_mode=AutoresetMode.SAME_STEP)
    vector.reset(seed=3)
    observations = np.array([vector.step(action)[0] for action in actions])
    for i in (0, BLOCK_TOWERS + 1, n_envs - 1):
        env = gym.make("CoolingTowerSurrogate-v0")
        env.reset(seed=3 + i)
        np.testing.assert_array_equal([env.step(action)[0] for action in actions[:, i]], observations[:, i])


def _torch_float64_free_run(model, weather, case) -> np.ndarray:
    """The rollout as torch steps of the model in float64: the reference arithmetic in another order."""
    fans, starts, history = case
    history_min = model.history_minutes
    features = weather_features(fans, weather, starts[:, None] + np.arange(-history_min, fans.shape[1] - history_min),
                                model.input_set)
    norm = model.normalization  # z-scored in float64 as rollout does (the model's buffers are float32)
    normalized = (features - np.asarray(norm.feature_mean)) / np.asarray(norm.feature_std)
    reference = copy.deepcopy(model).double()
    with torch.no_grad():
        projected = reference._project(torch.as_tensor(normalized))
        measured = torch.as_tensor(history)
        state, prev, out = reference.initial_state(len(starts)), measured[:, 0], []
        for k in range(fans.shape[1]):
            if 1 <= k <= history_min:
                prev = measured[:, k - 1]
            temp, state = reference._step_projected(state, projected[:, k], prev if reference.feedback else None)
            if k >= history_min:
                out.append(temp)
                prev = temp
    return torch.stack(out, dim=1).numpy()


NORMALIZATION = Normalization(feature_mean=(120.0, 120.0, 12.0, 18.0, 0.01, 99_000.0, 0.0, 0.0),
                              feature_std=(70.0, 70.0, 7.0, 8.0, 0.004, 900.0, 0.7, 0.7),
                              basin_temp_mean_c=27.0, basin_temp_std_k=3.0, increment_std_k=0.03)


@pytest.mark.parametrize("name", ["bundled PhyLSTM_WF", "tanh PhyLSTM_WF", "tanh PhyLSTM_WOF"])
def test_a_five_day_free_run_agrees_with_the_float64_torch_model_to_1e_12_kelvin(name, weather, rng):
    """The kernel against the model's own torch step in float64 (a different summation order):
    the 5-day free runs agree to 1e-12 K (measured: 4e-14 K for the bundled model; the scalar
    libm kernel this one replaced gave the same)."""
    if name.startswith("bundled"):
        model = load(bundled_checkpoint_path())
    else:
        model = make_model(name.split()[1], "weather", NORMALIZATION, "paper", activation="tanh", seed=4)
    case = _rollout_case(model, weather, rng, 3, FIVE_DAYS_MIN)
    predicted = _rollout(model, weather, case, np.arange(3))
    reference = _torch_float64_free_run(model, weather, case)
    assert np.ptp(reference) > 0.1  # the runs move: a frozen output would agree trivially
    np.testing.assert_allclose(predicted, reference, rtol=0.0, atol=1e-12)
