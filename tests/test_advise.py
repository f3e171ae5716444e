"""Shadow mode (issue 39, item 4): ``advise`` runs a trained agent beside ``logged`` on the plant's truth env over
a window of its log; its totals are a closed-loop run's of the same days, and it refuses what does not fit."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from agents.advise import AGENT, STEP_COLUMNS, TOTAL_COLUMNS, advise
from agents.fidelity.closed_loop import run_closed_loop
from agents.logged import LOGGED
from agents.rl import load_agent, train_agent
from coolingtower.cli import main
from helpers import PLANT_PRESET, plant_with_excluded_day, tiny_plant_surrogate

EVALUATION_DAYS = ("2017-05-06", "2017-05-07", "2017-05-08")
"""The held-out days of the log of PLANT_SPANS (its last segment)."""
EXCLUDED_DAY = EVALUATION_DAYS[1]
"""The day the test's calibration excluded: advise skips it."""
STEPS_PER_DAY = 96


def _tiny_ppo(out, data, preset, version: str = "v2") -> str:
    """A PPO of 64 steps on the plant's truth env (observation ``version``), as a run directory."""
    return str(train_agent(out=out, env="truth", env_version=version, timesteps=64, n_envs=2, eval_freq=0,
                           checkpoint_freq=0, progress_bar=False, verbose=0,
                           env_kwargs={"plant_log": str(data), "preset": str(preset)}))


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """(log, preset file whose calibration excluded :data:`EXCLUDED_DAY`, the surrogate trained on the log, a tiny
    PPO of this plant)."""
    directory = tmp_path_factory.mktemp("plant")
    data, preset = plant_with_excluded_day(directory, EXCLUDED_DAY)
    return (data, preset, tiny_plant_surrogate(data, preset, directory / "wf"),
            _tiny_ppo(directory / "agent", data, preset))


def test_advise_totals_equal_a_closed_loop_run_of_the_same_days(plant):
    data, preset, model, run = plant
    agent = load_agent(run)
    advice = advise(agent, plant_log=data, preset=preset)
    assert advice.days == [EVALUATION_DAYS[0], EVALUATION_DAYS[2]] and advice.skipped_days == [EXCLUDED_DAY]
    assert advice.env_id == "CoolingTowerLoad-v0"
    steps = advice.steps
    assert list(steps.columns) == list(STEP_COLUMNS) and len(steps) == 2 * STEPS_PER_DAY
    assert set(steps["day"]) == set(advice.days)
    assert (steps["time"].diff().dropna() >= pd.Timedelta(minutes=15)).all()
    assert steps["time"].iloc[0] == pd.Timestamp(EVALUATION_DAYS[0])  # a step's start, midnight the first

    closed = run_closed_loop(controllers=[LOGGED], agents={agent.name: agent}, days=EVALUATION_DAYS, model_path=model,
                             env_kwargs={"plant_log": str(data), "preset": str(preset)}, env_version="v2")
    assert closed.config["skipped_days"] == [EXCLUDED_DAY]
    truth = closed.per_day.groupby("controller")[["truth_cost_eur", "truth_violation_kh"]].sum()
    for prefix, name in ((LOGGED, LOGGED), (AGENT, agent.name)):
        assert steps[f"{prefix}_cost_eur"].sum() == pytest.approx(truth.loc[name, "truth_cost_eur"], rel=1e-9)
        assert steps[f"{prefix}_violation_kh"].sum() == pytest.approx(truth.loc[name, "truth_violation_kh"], rel=1e-9,
                                                                      abs=1e-12)
        # the truth's T_b step by step, both days
        truth_temps = np.concatenate([closed.logs[name, day][0].column("basin_temp_c") for day in advice.days])
        np.testing.assert_array_equal(steps[f"{prefix}_basin_temp_c"].to_numpy(), truth_temps)
    totals = advice.totals.set_index("controller")
    assert list(advice.totals.columns) == list(TOTAL_COLUMNS) and list(totals.index) == [LOGGED, AGENT]
    assert totals.loc[AGENT, "cost_eur"] == pytest.approx(steps[f"{AGENT}_cost_eur"].sum(), rel=1e-12)
    assert advice.saving_eur == pytest.approx(totals.loc[LOGGED, "cost_eur"] - totals.loc[AGENT, "cost_eur"])

    # logged's fans are the log's per step, the measured T_b the log's at each step's end
    frame = pd.read_parquet(data).set_index("time")
    first = steps.iloc[5]
    minutes = frame.loc[first["time"]:first["time"] + pd.Timedelta(minutes=14)]
    assert len(minutes) == 15
    assert first[f"{LOGGED}_fan1_kw"] == pytest.approx(minutes["fan1_kw"].mean(), rel=1e-6)
    assert first["measured_basin_temp_c"] == frame.loc[first["time"] + pd.Timedelta(minutes=14), "basin_temp_c"]
    # the support flags are the env's: the agent's share is the mean of its flags
    assert totals.loc[AGENT, "outside_log_share"] == pytest.approx(steps[f"{AGENT}_outside_log_range"].mean())
    assert set(steps[f"{AGENT}_outside_log_range"].unique()) <= {0.0, 1.0}


def test_a_window_inside_a_day_reports_the_closed_loop_steps_of_that_day(plant):
    data, preset, _, run = plant
    agent = load_agent(run)
    day = advise(agent, plant_log=data, preset=preset, start=EVALUATION_DAYS[0], stop=EVALUATION_DAYS[1])
    part = advise(agent, plant_log=data, preset=preset, start=f"{EVALUATION_DAYS[0]}T06:00",
                  stop=f"{EVALUATION_DAYS[0]} 18:15")
    assert len(day.steps) == STEPS_PER_DAY and len(part.steps) == 49 and part.days == [EVALUATION_DAYS[0]]
    # the day still runs from midnight: the window's steps are the day's, not a restart at 06:00
    pd.testing.assert_frame_equal(part.steps, day.steps.iloc[24:73].reset_index(drop=True))


def test_the_cli_prints_the_totals_and_writes_the_files(plant, tmp_path, capsys):
    data, preset, _, run = plant
    out = tmp_path / "advise"
    assert main(["advise", "--agent", run, "--plant-log", str(data), "--preset", str(preset), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    totals = pd.read_csv(out / "totals.csv").set_index("controller")
    steps = pd.read_csv(out / "advise.csv", parse_dates=["time"])
    assert f"skipped {EXCLUDED_DAY}" in printed and "CoolingTowerLoad-v0" in printed
    assert f"{totals.loc[AGENT, 'cost_eur']:,.2f}" in printed and f"{totals.loc[LOGGED, 'cost_eur']:,.2f}" in printed
    saving = totals.loc[LOGGED, "cost_eur"] - totals.loc[AGENT, "cost_eur"]
    assert f"saving against logged: {saving:,.2f} EUR ({100 * saving / totals.loc[LOGGED, 'cost_eur']:+.2f} %)" in printed
    assert "steps outside the log's support" in printed
    assert steps[f"{AGENT}_cost_eur"].sum() == pytest.approx(totals.loc[AGENT, "cost_eur"], rel=1e-12)
    assert steps["time"].iloc[0] == pd.Timestamp(EVALUATION_DAYS[0]) and len(steps) == 2 * STEPS_PER_DAY
    assert (out / "advise.png").stat().st_size > 10_000


@pytest.mark.parametrize(("window", "field"), [
    (("2017-05-07", "2017-05-06"), "start (--from) 2017-05-07T00:00 must come before stop (--to)"),
    (("2017-05-06", "2017-05-06"), "must come before"),
    (("2017-05-06T10:07", "2017-05-07"), "start (--from) 2017-05-06T10:07 is not on the 15-minute step grid"),
    (("2017-05-06", None), "start (--from) and stop (--to) go together"),
    (("2017-05-20", "2017-05-21"), "window (--from/--to) 2017-05-20T00:00 to 2017-05-21T00:00: 2017-05-20 not a whole day"),
    (("2017-05-04T12:00", "2017-05-06"), "2017-05-05 not a whole day inside one segment"),  # across the gap
    (("2017-05-07", "2017-05-08"), "every day of it (2017-05-07) is one the calibration excluded"),
    (("not a date", "2017-05-08"), "start (--from): expected a date or datetime"),
])
def test_a_bad_window_is_refused_by_name(plant, window, field):
    data, preset, _, run = plant
    with pytest.raises(ValueError) as error:
        advise(load_agent(run), plant_log=data, preset=preset, start=window[0], stop=window[1])
    assert field in str(error.value)


def test_an_agent_that_does_not_fit_the_plant_is_refused_by_name(plant, tmp_path, capsys):
    data, preset, _, _ = plant
    without_load = load_agent(_tiny_ppo(tmp_path / "v1", data, preset, version="v1"))
    with pytest.raises(ValueError, match=r"env_id: agent .* trained on CoolingTower-v1 \(observation v1\), which does "
                                         "not observe the plant's load"):
        advise(without_load, plant_log=data, preset=preset)
    other_plant = _tiny_ppo(tmp_path / "paper", data, "paper")  # the paper's 250 kW fans, not the plant's 200 kW
    with pytest.raises(ValueError, match=r"fan_power_low_kw/fan_power_high_kw: agent .* acts on fans of \[0, 250\] kW, "
                                         r"the plant's env \(preset 'plant'\) on \[0, 200\] kW \(fan_range 'preset'\) or"):
        advise(load_agent(other_plant), plant_log=data, preset=preset)
    assert main(["advise", "--agent", other_plant, "--plant-log", str(data), "--preset", str(preset),
                 "--out", str(tmp_path / "out")]) == 2
    assert "error: fan_power_low_kw/fan_power_high_kw" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_agent_at_full_fans_is_applied_unclipped_and_flagged_outside_the_log(plant, monkeypatch):
    """Both fans at P_max (the plant's 200 kW): above the log's fan range (its 99.5 % quantile, ~197 kW), so every
    step is outside the log's support, and the preset's env applies them as they are (no clip to the log's range)."""
    data, preset, _, run = plant
    agent = load_agent(run)
    monkeypatch.setattr(agent, "act", lambda obs, info: agent.high_kw.copy())
    advice = advise(agent, plant_log=data, preset=preset)
    steps = advice.steps
    assert (steps[[f"{AGENT}_fan1_kw", f"{AGENT}_fan2_kw"]] == PLANT_PRESET.fan_power_max_kw).all().all()
    totals = advice.totals.set_index("controller")
    assert totals.loc[AGENT, "outside_log_share"] == 1.0 and totals.loc[AGENT, "outside_log_steps"] == len(steps)
    assert totals.loc[LOGGED, "outside_log_share"] < 0.5


def test_an_agent_trained_inside_the_log_fan_range_runs_there_and_logged_does_not(plant, tmp_path):
    """An agent of ``fan_range="log"`` acts on the log's fan range; ``logged`` keeps the preset's (its replay is not
    clipped to the log's quantiles), so its rollout is the same as beside an agent of the preset's range."""
    data, preset, _, run = plant
    narrowed = load_agent(str(train_agent(
        out=tmp_path, env="truth", env_version="v2", timesteps=64, n_envs=2, eval_freq=0, checkpoint_freq=0,
        progress_bar=False, verbose=0, env_kwargs={"plant_log": str(data), "preset": str(preset), "fan_range": "log"})))
    assert narrowed.high_kw.max() < PLANT_PRESET.fan_power_max_kw
    advice, beside = (advise(agent, plant_log=data, preset=preset) for agent in (narrowed, load_agent(run)))
    fans = advice.steps[[f"{AGENT}_fan1_kw", f"{AGENT}_fan2_kw"]].to_numpy()
    assert fans.min() >= narrowed.low_kw.min() - 1e-3 and fans.max() <= narrowed.high_kw.max() + 1e-3
    logged = [column for column in STEP_COLUMNS if not column.startswith(AGENT)]
    pd.testing.assert_frame_equal(advice.steps[logged], beside.steps[logged])
