"""``logged``, the plant's own control as a controller (issue 39, item 1): a direct replay of the log, the
days its calibration excluded, its refusals, and the benchmark statistics it enters (the score's 0, savings)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import coolingtower_env  # noqa: F401  (registers the env ids)
from agents.benchmark import stats
from coolingtower.cli import main
from agents.control import controller_days, to_env_action
from agents.controllers import CONTROLLER_NAMES, LOGGED, make_controller
from agents.evaluation import run_controller
from agents.fidelity.logged_replay import replay_agreement
from agents.logged import LoggedControl
from surrogates.exclusion import preset_excluded_days
from coolingtower_env.data.format import load_dataset
from helpers import plant_with_excluded_day

SPANS = ((0, 2 * 1440 + 100), (2 * 1440 + 400, 5 * 1440))
"""Two segments from 2017-05-01: the first covers 2017-05-01 and -02, the last -04 and -05 (and a part of -03)."""
EXCLUDED = "2017-05-05"


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """(log file, preset file with an excluded_days.json naming 2017-05-05 next to it)."""
    return plant_with_excluded_day(tmp_path_factory.mktemp("logged"), EXCLUDED, SPANS)


def test_logged_equals_a_direct_replay_of_the_logged_fans(plant):
    data, preset = plant
    env = gym.make("CoolingTower-v2", plant_log=str(data), preset=str(preset))
    logged = make_controller(LOGGED, env)
    replay = run_controller(env, logged, start="2017-05-04", days=1.0).to_dataframe()

    # the same env stepped by hand with the mean of the logged minutes of each step, read from the file itself
    frame = load_dataset(data).set_index("time")
    spec = env.unwrapped.task
    obs, info = env.reset(options={"start": "2017-05-04"})
    direct, varied = [], 0
    for step in range(96):
        start = pd.Timestamp("2017-05-04") + pd.Timedelta(minutes=15 * step)
        minutes = frame.loc[start:start + pd.Timedelta(minutes=14), ["fan1_kw", "fan2_kw"]]
        assert len(minutes) == 15
        varied += int((minutes.nunique() > 1).any())
        action = to_env_action(env, np.clip(minutes.to_numpy(), 0.0, spec.preset.fan_power_max_kw).mean(axis=0))
        obs, reward, _, _, info = env.step(action)
        direct.append((float(info["basin_temp_c"]), float(reward), float(info["cost_eur"]), *info["fan_power_kw"]))
    direct = np.array(direct)
    assert varied > 10  # the fans change inside many steps: the mean is what is tested, not a sample
    columns = ["basin_temp_c", "reward", "cost_eur", "fan1_kw", "fan2_kw"]
    np.testing.assert_array_equal(replay[columns].to_numpy(), direct)  # bit for bit

    # on the surrogate env of the pair too: it reads the same log
    assert isinstance(make_controller(LOGGED, gym.make("CoolingTower-v2", plant_log=str(data))), LoggedControl)


def test_the_days_the_calibration_excluded_are_skipped(plant):
    data, preset = plant
    assert preset_excluded_days(preset) == (EXCLUDED,)
    assert preset_excluded_days("paper") == () and preset_excluded_days(None) == ()
    env = gym.make("CoolingTower-v2", plant_log=str(data), preset=str(preset))
    logged = make_controller(LOGGED, env, logged_kwargs={"excluded_days": preset_excluded_days(preset)})
    assert controller_days(logged, ["2017-05-04", "2017-05-05"]) == (["2017-05-04"], ["2017-05-05"])
    assert controller_days(make_controller("thermostat", env), ["2017-05-05"]) == (["2017-05-05"], [])
    with pytest.raises(ValueError, match="2017-05-05 is a day the calibration excluded"):
        run_controller(env, logged, start=EXCLUDED, days=1.0)
    agreement = replay_agreement(env, logged, ["2017-05-04", "2017-05-05"])
    assert agreement["day"].tolist() == ["2017-05-04"]
    # the log is the tower's own simulation with 0.05 K noise: the replay agrees to about the noise
    assert 0.0 < agreement["mae_measured_start_k"].item() < 0.2
    assert agreement["mae_shared_start_k"].item() >= agreement["mae_measured_start_k"].item() - 1e-9


def test_evaluate_runs_logged_and_refuses_a_period_over_an_excluded_day(plant, tmp_path, capsys):
    data, preset = plant
    common = ["evaluate", "--plant-log", str(data), "--preset", str(preset), "--env-version", "v2",
              "--baseline", "logged"]
    assert main([*common, "--start", "2017-05-04", "--days", "1", "--out", str(tmp_path)]) == 0
    kpis = pd.read_csv(tmp_path / "kpis.csv").set_index("controller")
    assert set(kpis.index) == {"logged", "constant-mid"}
    assert main([*common, "--start", "2017-05-04", "--days", "2"]) == 2
    assert "controller 'logged' skips 2017-05-05" in capsys.readouterr().err


def test_logged_refuses_what_it_cannot_replay(plant):
    data, preset = plant
    assert LOGGED in CONTROLLER_NAMES
    with pytest.raises(ValueError, match="build its env with plant_log="):
        make_controller(LOGGED, gym.make("CoolingTower-v2"))
    env = gym.make("CoolingTower-v2", plant_log=str(data), preset=str(preset))
    obs, info = env.reset(options={"start": "2017-05-04"})
    logged = make_controller(LOGGED, env)
    assert logged.act(obs, info).shape == (2,)
    # a step the log has no minutes for (e.g. an env on another log): 2017-05-03 03:00 lies in the gap (01:40 to 06:40)
    gap = {**info, "time": np.datetime64("2017-05-03T03:00", "m").astype(np.int64)}
    with pytest.raises(ValueError, match="the step from 2017-05-03T03:00 is not inside one segment"):
        logged.act(obs, gap)
    with pytest.raises(TypeError, match="excluded_days must be a collection of dates"):
        LoggedControl(env, excluded_days="2017-05-05")
    with pytest.raises(ValueError, match="excluded_days: expected dates"):
        LoggedControl(env, excluded_days=["not a day"])


def _results(totals: dict[str, tuple[float, float]], days: int = 2, skip: int = 0) -> pd.DataFrame:
    """A results table: per controller (name or (name, env, seed)) its (reward, cost) per day on ``days`` days;
    ``logged`` misses the last ``skip`` of them."""
    rows = []
    for key, (reward, cost) in totals.items():
        name, env, seed = (key, None, None) if isinstance(key, str) else key
        count = days - skip if name == LOGGED else days
        rows += [{"controller": name, "train_env": env, "seed": seed, "climate": "plant", "day": f"2017-08-0{day + 1}",
                  "reward_sum": reward, "cost_eur": cost, "violation_kh": 0.0} for day in range(count)]
    return pd.DataFrame(rows)


def test_the_score_s_zero_is_the_better_of_logged_and_the_best_rule_over_the_days_logged_ran():
    rules = {name: (-12.0, 12.0) for name in stats.RULE_BASELINES}
    frame = _results({**rules, "thermostat": (-11.0, 11.0), "mpc": (-8.0, 8.0), LOGGED: (-10.0, 10.0),
                      ("td3", "truth", 0): (-9.0, 9.0)}, days=3, skip=1)
    with pytest.raises(ValueError, match="different numbers of days"):
        stats.run_scores(frame, "plant")
    kept = stats.logged_days(frame)
    assert sorted(kept["day"].unique()) == ["2017-08-01", "2017-08-02"]
    assert stats.best_rule(kept, "plant") == ("thermostat", -22.0)
    assert stats.reference_totals(kept, "plant") == (LOGGED, -20.0, -16.0)
    scores = stats.run_scores(kept, "plant").set_index("controller")["score"]
    assert scores["td3"] == pytest.approx((-18.0 + 20.0) / (-16.0 + 20.0))
    # a worse logged leaves the best rule as the 0; no logged: every day counts
    worse = stats.logged_days(_results({**rules, "mpc": (-8.0, 8.0), LOGGED: (-13.0, 13.0)}))
    assert stats.reference_totals(worse, "plant") == ("constant-0.1", -24.0, -16.0)
    assert stats.logged_days(frame[frame["controller"] != LOGGED]).equals(frame[frame["controller"] != LOGGED])


def test_savings_are_the_reference_s_cost_minus_each_run_s_with_a_bootstrap_ci():
    rules = {name: (-12.0, 12.0) for name in stats.RULE_BASELINES}
    runs = {("td3", "truth", seed): (-float(cost), float(cost)) for seed, cost in enumerate((9, 8, 10, 9, 7))}
    frame = _results({**rules, "mpc": (-6.0, 6.0), LOGGED: (-10.0, 10.0), **runs})
    table = stats.savings(frame, "plant", LOGGED, reps=500).set_index("controller")
    saved = 20.0 - 2.0 * np.array([9, 8, 10, 9, 7])  # two days each
    td3 = table.loc["td3"]
    assert td3["runs"] == 5 and td3["saving_eur"] == pytest.approx(saved.mean())
    assert td3["saving_pct"] == pytest.approx(100.0 * saved.mean() / 20.0)
    assert td3["ci_low_eur"] < td3["saving_eur"] < td3["ci_high_eur"]
    assert saved.min() <= td3["ci_low_eur"] and td3["ci_high_eur"] <= saved.max()
    assert td3["ci_low_pct"] == pytest.approx(100.0 * td3["ci_low_eur"] / 20.0)
    mpc = table.loc["mpc"]  # a baseline is one run: its CI is its value
    assert mpc["saving_eur"] == mpc["ci_low_eur"] == mpc["ci_high_eur"] == pytest.approx(8.0)
    assert LOGGED not in table.index
    with pytest.raises(ValueError, match="reference 'nobody' must be one baseline run"):
        stats.savings(frame, "plant", "nobody")
