"""The log's support (issue 39, item 7): on a plant, every step of both envs says whether its fans, weather and
load lie inside what the log covered; the share of such steps per controller; ``fan_range="log"``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import coolingtower_env  # noqa: F401  (registers the ids)
from agents.controllers import make_controller
from agents.evaluation import run_controller
from agents.kpi import outside_log_shares
from agents.mpc import ModelPredictiveControl
from coolingtower.cli import main
from coolingtower_env.data.format import save_dataset
from coolingtower_env.plant.support import FAN_QUANTILES, SUPPORT_QUANTITIES
from coolingtower_env.tower.presets import save_preset
from helpers import PLANT_PRESET, PLANT_SPANS, TINY_SURROGATE_ARGS, plant_log

PLANT = PLANT_PRESET
DAY = "2017-05-06"
KEYS = ["outside_log_range", *(f"outside_log_range_{name}" for name in SUPPORT_QUANTITIES)]


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """(log, preset file, the surrogate trained on the log): the BMS ran each fan between 40 and 160 kW."""
    directory = tmp_path_factory.mktemp("plant")
    log, _, _ = plant_log(PLANT_SPANS, preset=PLANT)
    for column in ("fan1_kw", "fan2_kw"):
        log[column] = 40.0 + 0.6 * log[column]
    data = save_dataset(log, directory / "plant.parquet")
    preset = save_preset(PLANT, directory / "plant.json")
    assert main(["train-surrogate", "--model", "phylstm_wf", "--data", str(data), "--preset", str(preset),
                 "--inputs", "weather_load", *TINY_SURROGATE_ARGS, "--out", str(directory / "wf")]) == 0
    return data, preset, directory / "wf" / "model.safetensors", log


def _pair(plant, **kwargs):
    data, preset, model, _ = plant
    return {"truth": gym.make("CoolingTowerLoad-v0", plant_log=str(data), preset=str(preset), **kwargs),
            "surrogate": gym.make("CoolingTowerSurrogateLoad-v0", plant_log=str(data), preset=str(preset),
                                  model_path=str(model), **kwargs)}


def test_the_logs_ranges(plant):
    log = plant[3]
    support = gym.make("CoolingTowerLoad-v0", plant_log=str(plant[0]), preset=str(plant[1])).unwrapped.task.log_support
    fans = log[["fan1_kw", "fan2_kw"]].to_numpy()
    assert support.ranges["fans"] == pytest.approx(tuple(np.quantile(fans, FAN_QUANTILES)))
    assert support.ranges["fan_total"] == pytest.approx(tuple(np.quantile(fans.sum(axis=1), FAN_QUANTILES)))
    assert support.ranges["dry_bulb"] == (log["dry_bulb_c"].min(), log["dry_bulb_c"].max())
    assert support.ranges["process_heat"] == (log["process_heat_w"].min(), log["process_heat_w"].max())
    assert 40.0 <= support.ranges["fans"][0] < 45.0 and 155.0 < support.ranges["fans"][1] <= 160.0


@pytest.mark.parametrize("side", ["truth", "surrogate"])
def test_each_step_of_both_envs_says_whether_it_stayed_inside_the_log(plant, side):
    env = _pair(plant)[side]
    _, info = env.reset(options={"start": DAY})
    assert all(key in info and not info[key] for key in KEYS)
    flags = {}
    for fans in ((0.0, 0.0), (100.0, 100.0), (200.0, 200.0), (100.0, 10.0)):
        _, _, _, _, info = env.step(np.array(fans, dtype=np.float32))
        flags[fans] = {key.removeprefix("outside_log_range_"): bool(info[key]) for key in KEYS}
    assert flags[0.0, 0.0]["fans"] and flags[0.0, 0.0]["fan_total"] and flags[0.0, 0.0]["outside_log_range"]
    assert not any(flags[100.0, 100.0].values())
    assert flags[200.0, 200.0]["fans"] and flags[200.0, 200.0]["fan_total"]
    assert flags[100.0, 10.0]["fans"] and not flags[100.0, 10.0]["fan_total"]
    assert not any(flags[fans][name] for fans in flags for name in ("dry_bulb", "hum_ratio", "pressure", "process_heat"))
    # the year's envs have no such keys
    assert not any(key.startswith("outside_log_range") for key in gym.make("CoolingTowerLoad-v0").reset()[1])


def test_the_vector_env_flags_as_the_single_one(plant):
    data, preset, _, _ = plant
    vector = gym.make_vec("CoolingTowerLoad-v0", num_envs=3, vectorization_mode="vector_entry_point", plant_log=str(data),
                          preset=str(preset))
    _, infos = vector.reset(options={"start": DAY})
    assert infos["outside_log_range"].tolist() == [False] * 3
    _, _, _, _, infos = vector.step(np.array([[0.0, 0.0], [100.0, 100.0], [200.0, 200.0]], dtype=np.float32))
    assert infos["outside_log_range"].tolist() == [True, False, True]
    assert infos["outside_log_range_fan_total"].tolist() == [True, False, True]


def test_the_share_of_steps_outside_per_controller(plant):
    env = _pair(plant)["truth"]
    logs = {name: [run_controller(env, make_controller(name, env), start=DAY, days=0.5, name=name)]
            for name in ("constant-min", "constant-0.5")}
    shares = outside_log_shares(logs)
    assert shares["constant-min"] == {"steps": 48.0, "outside_steps": 48.0, "share": 1.0}
    assert shares["constant-0.5"] == {"steps": 48.0, "outside_steps": 0.0, "share": 0.0}
    year = gym.make("CoolingTower-v0")
    assert np.isnan(outside_log_shares({"x": [run_controller(year, make_controller("constant-min", year),
                                                             start="2017-05-06", days=0.25)]})["x"]["share"])


def test_fan_range_log_keeps_the_actions_inside_the_logs_fan_range(plant):
    pair = _pair(plant, fan_range="log")
    support = pair["truth"].unwrapped.task.log_support
    low, high = support.ranges["fans"]
    for env in pair.values():
        assert env.action_space.low.tolist() == pytest.approx([low] * 2)
        assert env.action_space.high.tolist() == pytest.approx([high] * 2)
        env.reset(options={"start": DAY})
        _, _, _, _, info = env.step(np.array([0.0, 200.0], dtype=np.float32))
        assert info["action_clipped"] and info["fan_power_kw"].tolist() == pytest.approx([low, high])
        assert not info["outside_log_range_fans"]
    mpc = ModelPredictiveControl(pair["truth"], horizon_h=4.0)
    _, info = pair["truth"].reset(options={"start": DAY})
    plan = mpc.plan(info["basin_temp_c"], info["start_minute"], iterations=3)
    assert np.all((plan >= np.float32(low) - 1e-9) & (plan <= np.float32(high) + 1e-9))
    with pytest.raises(ValueError, match="fan_range='log' keeps the actions inside a plant log's fan range"):
        gym.make("CoolingTowerLoad-v0", fan_range="log")
    with pytest.raises(ValueError, match="a discrete action has the preset's levels"):
        gym.make("CoolingTowerLoad-v0", plant_log=str(plant[0]), preset=str(plant[1]), fan_range="log", discrete=True)
    with pytest.raises(ValueError, match="fan_range must be one of preset, log"):
        gym.make("CoolingTowerLoad-v0", plant_log=str(plant[0]), preset=str(plant[1]), fan_range="logged")
