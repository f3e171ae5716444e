"""A plant's own tariff and band (issue 39, item 2): --price on train-agent, closed-loop and benchmark, recorded
with a run and used when it is evaluated; a plant's price CSV must cover its log without gaps; the band lives in
the preset, calibrate proposes it from the log or takes --band."""

from __future__ import annotations

import json
import shutil

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import yaml

import coolingtower_env  # noqa: F401  (registers the ids)
from agents import rl
from agents.benchmark.run import FULL_CONFIG, _truth_kwargs
from coolingtower.cli import main
from coolingtower_env.data.format import save_dataset
from coolingtower_env.tower.presets import PRESETS, TowerPreset, preset_from_fields, preset_to_fields
from helpers import PLANT_SPANS, plant_log
from surrogates.calibration import check_band, proposed_band

LOG_START = "2017-05-01"


@pytest.fixture(scope="module")
def log_file(tmp_path_factory):
    """An 8-day plant log from 1 May 2017 in two segments (the last one held out: 6-8 May)."""
    log, _, _ = plant_log(PLANT_SPANS)
    return save_dataset(log, tmp_path_factory.mktemp("log") / "plant.parquet")


def _price_csv(path, drop=(), start="2017-04-30", end="2017-05-10"):
    hours = pd.date_range(start, end, freq="h")
    frame = pd.DataFrame({"time": hours.strftime("%Y-%m-%d %H:%M"), "price_eur_per_mwh": 40.0 + hours.hour})
    frame.drop(index=list(drop)).to_csv(path, index=False)
    return path


def test_a_plants_price_csv_with_a_gap_or_too_short_is_refused_by_name(log_file, tmp_path):
    good = _price_csv(tmp_path / "tariff.csv")
    env = gym.make("CoolingTowerLoad-v0", plant_log=str(log_file), price=str(good))
    minute = env.unwrapped.task.weather.index_of("2017-05-02 17:30")
    assert env.unwrapped.task.price[minute] == 57.0
    gap = _price_csv(tmp_path / "gappy.csv", drop=(40, 41))
    with pytest.raises(ValueError, match=r"price CSV '.*gappy.csv': a gap: row 40 \(2017-05-01T18:00\) comes 3 h after "
                                         r"row 39 .*the file's step of 1 h; the plant log .*plant.parquet"):
        gym.make("CoolingTowerLoad-v0", plant_log=str(log_file), price=str(gap))
    short = _price_csv(tmp_path / "short.csv", start="2017-05-01 06:00")
    with pytest.raises(ValueError, match=r"short.csv' covers 2017-05-01T06:00 to .* but the plant log .* runs "
                                         r"2017-05-01T00:00 to 2017-05-08T23:59"):
        gym.make("CoolingTowerLoad-v0", plant_log=str(log_file), price=str(short))
    # the CLI names it too (train-agent fails before it writes a run)
    assert main(["train-agent", "--out", str(tmp_path / "runs"), "--plant-log", str(log_file), "--price", str(gap),
                 "--timesteps", "8", "--no-progress", "--verbose", "0"]) == 2
    assert not (tmp_path / "runs" / "logs").exists() or not any((tmp_path / "runs" / "logs").rglob("args.yml"))
    # the year's envs keep the periodic rule: a short CSV repeats there
    gym.make("CoolingTower-v0", price=str(short))


def test_a_band_with_min_not_below_max_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match=r"--band: MIN \(30 °C\) must be below MAX \(20 °C\)"):
        check_band([30.0, 20.0], "--band")
    with pytest.raises(ValueError, match=r"--band must be two finite temperatures"):
        check_band([30.0], "--band")
    with pytest.raises(ValueError, match=r"basin_temp_min_c \(36.0\) must be below basin_temp_max_c \(36.0\)"):
        PRESETS["paper"].replace(basin_temp_min_c=36.0)
    with pytest.raises(ValueError, match=r"plant.json: basin_temp_min_c \(40.0\) must be below"):
        preset_from_fields({**preset_to_fields(PRESETS["paper"]), "basin_temp_min_c": 40.0}, source="plant.json")
    assert main(["calibrate", "--data", str(tmp_path / "none.parquet"), "--rated-fan-kw", "11", "--band", "30,20",
                 "--out", str(tmp_path / "calibration")]) == 2
    assert main(["calibrate", "--data", str(tmp_path / "none.parquet"), "--rated-fan-kw", "11", "--band", "warm",
                 "--out", str(tmp_path / "calibration")]) == 2
    assert not (tmp_path / "calibration").exists()


def test_the_band_is_the_presets_with_the_papers_default_and_the_log_proposes_one():
    fields = {field.name: field.default for field in TowerPreset.__dataclass_fields__.values()}
    assert (fields["basin_temp_min_c"], fields["basin_temp_max_c"]) == (9.0, 36.0)
    assert all((preset.basin_temp_min_c, preset.basin_temp_max_c) == (9.0, 36.0) for preset in PRESETS.values())
    temps = np.concatenate([np.linspace(14.2, 29.7, 10_000), [60.0, -5.0]])  # two spikes, 0.02 % of the rows
    assert proposed_band(temps) == (14.0, 30.0)
    band = PRESETS["synthetic_plant"].replace(basin_temp_min_c=14.0, basin_temp_max_c=30.0)
    env = gym.make("CoolingTower-v0", preset=band)
    _, info = env.reset(options={"start": "2017-07-01", "basin_temp_c": 31.0})
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["violation_kh"] > 0.0  # above the preset's 30 °C, inside the paper's 36


def _train(tmp_path, **env_kwargs):
    return rl.train_agent(out=tmp_path, algo="ppo", timesteps=16, n_envs=2, eval_freq=0, checkpoint_freq=0,
                          hyperparams={"n_steps": 8, "batch_size": 16}, progress_bar=False, verbose=0,
                          env_kwargs=env_kwargs)


def test_a_runs_tariff_is_recorded_and_evaluation_uses_it(log_file, tmp_path, capsys):
    tariff = _price_csv(tmp_path / "tariff.csv")
    run = _train(tmp_path / "csv", plant_log=str(log_file), price=str(tariff))
    params = run / "CoolingTower-v0"
    meta = json.loads((params / "agent.json").read_text())
    assert meta["price"] == "price.csv" and (params / "price.csv").read_bytes() == tariff.read_bytes()
    for name in ("args.yml", "config.yml"):
        recorded = yaml.safe_load((params / name).read_text())["env_kwargs"]["price"]
        assert recorded == str((params / "price.csv").resolve()), name
    moved = tmp_path / "moved"
    shutil.move(str(run), moved)  # the run keeps its tariff wherever it goes
    agent = rl.load_agent(moved)
    assert agent.price == moved / "CoolingTower-v0" / "price.csv"
    # evaluate without --price: the agent's tariff; with another --price: used, with a note
    out = tmp_path / "evaluated"
    assert main(["evaluate", "--baseline", "constant-max", "--agent", str(moved), "--start", "2017-05-02", "--days", "1",
                 "--out", str(out)]) == 0
    steps = pd.read_csv(out / "steps_constant-max.csv")
    paid_hour = (pd.to_datetime(steps["time"]) - pd.Timedelta(minutes=15)).dt.hour
    np.testing.assert_array_equal(steps["price_eur_per_mwh"], 40.0 + paid_hour)  # the run's CSV, 40 + the hour
    constant = _train(tmp_path / "constant", price=42.0)
    assert json.loads((constant / "CoolingTower-v0" / "agent.json").read_text())["price"] == 42.0
    assert rl.load_agent(constant).price == 42.0
    assert main(["evaluate", "--baseline", "constant-max", "--agent", str(constant), "--start", "2017-05-02",
                 "--days", "1", "--out", str(out)]) == 0
    steps = pd.read_csv(out / "steps_constant-max.csv")
    assert set(steps["price_eur_per_mwh"]) == {42.0}
    assert main(["evaluate", "--baseline", "constant-max", "--agent", str(constant), "--price", "50", "--start",
                 "2017-05-02", "--days", "1", "--out", str(out)]) == 0
    assert "note: --price 50 is not the tariff" in capsys.readouterr().out
    assert set(pd.read_csv(out / "steps_constant-max.csv")["price_eur_per_mwh"]) == {50.0}
    default = _train(tmp_path / "constant")  # run _2 beside it: another name
    assert rl.load_agent(default).price is None
    with pytest.raises(SystemExit, match="trained for different tariffs"):  # evaluate them apart
        main(["evaluate", "--baseline", "constant-max", "--agent", str(constant), "--agent", str(default),
              "--start", "2017-05-02", "--days", "1"])


def test_benchmark_and_closed_loop_take_the_price(tmp_path):
    config = FULL_CONFIG.__class__(price=42.0)
    assert _truth_kwargs("greensboro", config) == {"price": 42.0}
    assert "price" not in FULL_CONFIG.as_json() and config.as_json()["price"] == 42.0
    assert main(["closed-loop", "--quick", "--controllers", "constant-0.5", "--days", "2017-01-27", "--price", "42",
                 "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["env_kwargs"]["price"] == "42.0"
    per_day = pd.read_csv(tmp_path / "per_day.csv")
    energy = per_day["truth_fan_energy_mwh"] + per_day["truth_process_energy_mwh"]
    np.testing.assert_allclose(per_day["truth_cost_eur"], 42.0 * energy, rtol=1e-9)
