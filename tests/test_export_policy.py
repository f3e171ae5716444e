"""A policy a BMS can run (issue 39, item 5): ``export-policy`` writes the whole controller as ONNX, and its
actions equal SB3's (``load_agent(...).act``) on 1,000 observations of a plant's env."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnx
import pytest

import coolingtower_env  # noqa: F401  (registers the ids)
from agents import rl
from agents.rl.export import INPUT_NAME, OUTPUT_NAME, export_policy, policy_session
from coolingtower.cli import main
from coolingtower_env.data.format import save_dataset
from coolingtower_env.envs.observations import OBSERVATION_VERSIONS
from coolingtower_env.tower.presets import PRESETS, save_preset
from helpers import PLANT_SPANS, plant_log

ROOT = Path(__file__).parents[1]
PLANT = PRESETS["synthetic_plant"].replace(name="plant", basin_temp_min_c=12.0, basin_temp_max_c=30.0)
SPANS = PLANT_SPANS
TOLERANCE_KW = 1e-5


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """(log file, preset file) of a small plant whose fans run 0-11 kW."""
    directory = tmp_path_factory.mktemp("plant")
    log, _, _ = plant_log(SPANS)
    log["process_heat_w"] = 2e6 + 0.3e6 * np.sin(np.arange(len(log)) / 300.0)  # the plant's own load (the log's T_b
    # is the paper tower's: the envs read only the log's weather and load)
    return save_dataset(log, directory / "plant.parquet"), save_preset(PLANT, directory / "plant.json")


def _plant_env(plant) -> gym.Env:
    return gym.make("CoolingTowerLoad-v0", plant_log=str(plant[0]), preset=str(plant[1]))


def _observations(plant, count: int = 1000) -> np.ndarray:
    """``count`` observations of the plant's env under random fan powers, across episodes."""
    env = _plant_env(plant)
    rng = np.random.default_rng(5)
    obs, _ = env.reset(seed=5)
    rows = []
    while len(rows) < count:
        rows.append(obs)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(0.0, PLANT.fan_power_max_kw, 2).astype(np.float32))
        if terminated or truncated:
            obs, _ = env.reset()
    return np.asarray(rows, dtype=np.float32)


def _train(plant, out: Path, algo: str, timesteps: int, **hyperparams) -> Path:
    return rl.train_agent(out=out, algo=algo, env_version="v2", timesteps=timesteps, n_envs=2, eval_freq=0,
                          checkpoint_freq=0, hyperparams=hyperparams, progress_bar=False, verbose=0,
                          env_kwargs={"plant_log": str(plant[0]), "preset": str(plant[1]), "price": 70.0})


def _assert_equal_to_sb3(path: Path, run: Path, observations: np.ndarray) -> None:
    session = policy_session(path)
    agent = rl.load_agent(run)
    expected = np.array([agent.act(row, {}) for row in observations])
    batched = session.run(None, {INPUT_NAME: observations})[0]
    single = np.array([session.run(None, {INPUT_NAME: row[None, :]})[0][0] for row in observations[:50]])
    assert batched.shape == expected.shape and batched.dtype == np.float64
    np.testing.assert_allclose(batched, expected, rtol=0.0, atol=TOLERANCE_KW)
    np.testing.assert_allclose(single, expected[:50], rtol=0.0, atol=TOLERANCE_KW)
    # the actions span the fans' range: the check is not made on a constant policy
    assert np.ptp(expected) > 0.1


def test_the_exported_td3_acts_as_sb3_on_a_thousand_observations_of_the_plant(plant, tmp_path, capsys):
    run = _train(plant, tmp_path / "td3", "td3", 400, learning_starts=350)  # 25 updates: its actions still vary
    assert main(["export-policy", str(run), "--format", "onnx"]) == 0
    path = run / "policy.onnx"
    assert f"wrote {path}" in capsys.readouterr().out
    observations = _observations(plant)
    _assert_equal_to_sb3(path, run, observations)
    model = onnx.load(str(path))
    meta = {item.key: item.value for item in model.metadata_props}
    assert json.loads(meta["observation_names"]) == list(OBSERVATION_VERSIONS["v2"])
    assert meta["env_id"] == "CoolingTowerLoad-v0" and json.loads(meta["fan_power_high_kw"]) == [11.0, 11.0]
    assert json.loads(meta["price"]) == 70.0
    assert [item.name for item in model.graph.input] == [INPUT_NAME]
    assert [item.name for item in model.graph.output] == [OUTPUT_NAME]


@pytest.mark.parametrize(("algo", "timesteps", "hyperparams"), [
    ("ppo", 32, {"n_steps": 16, "batch_size": 32}),
    ("sac", 200, {"learning_starts": 100}),
    ("dqn", 200, {"learning_starts": 100}),
])
def test_every_algorithm_exports_as_sb3_acts(plant, tmp_path, algo, timesteps, hyperparams):
    run = _train(plant, tmp_path / algo, algo, timesteps, **hyperparams)
    path = export_policy(run / "CoolingTowerLoad-v0.zip", tmp_path / f"{algo}.onnx")
    _assert_equal_to_sb3(path, run, _observations(plant, 300))


def test_a_residual_policy_is_not_exported(plant, tmp_path):
    run = rl.train_agent(out=tmp_path, algo="ppo", timesteps=32, n_envs=2, eval_freq=0, checkpoint_freq=0,
                         hyperparams={"n_steps": 16, "batch_size": 32}, progress_bar=False, verbose=0,
                         residual="wet-bulb-approach")
    with pytest.raises(ValueError, match="a residual policy corrects a rule's fan powers"):
        export_policy(run)
    assert not (run / "policy.onnx").exists()
    with pytest.raises(SystemExit):
        main(["export-policy", str(run), "--format", "tflite"])


def test_bench_policy_quick_measures_both_sides(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_policy.py"), "--quick", "--json", str(out)],
                            cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    measured = json.loads(out.read_text())
    assert measured["onnx_us_per_observation"] > 0 and measured["sb3_us_per_observation"] > 0
    assert measured["ratio_onnx_to_sb3"] == pytest.approx(measured["onnx_us_per_observation"]
                                                          / measured["sb3_us_per_observation"])
    assert measured["max_abs_difference_kw"] <= TOLERANCE_KW
