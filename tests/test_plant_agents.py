"""Agents on a plant's pair of envs: the log's day sets, train-agent --plant-log, closed-loop --agent and
benchmark --quick on the calibrated white box and the surrogate trained on the log (issue 27, item 4)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import yaml

from agents.benchmark import stats
from agents.benchmark.report import write_report
from agents.kpi import outside_log_shares
from agents.evaluation import PLANT_VALIDATION_EVERY, plant_days
from agents.rl import train_agent
from coolingtower.cli import main
from coolingtower_env.data.format import save_dataset
from helpers import LOG_SPANS, PLANT_PRESET, plant_log, plant_with_excluded_day, tiny_plant_surrogate

TRAINING_DAYS = ("2017-05-02", "2017-05-03", "2017-05-04")
EVALUATION_DAYS = ("2017-05-06", "2017-05-07", "2017-05-08")
EXCLUDED_DAY = EVALUATION_DAYS[1]
"""The day the test's calibration excluded: ``logged`` skips it."""


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """(log, preset file, the surrogate's checkpoint trained on the log with that preset); next to the preset
    the calibration's excluded_days.json names the evaluation day :data:`EXCLUDED_DAY`."""
    directory = tmp_path_factory.mktemp("plant")
    data, preset = plant_with_excluded_day(directory, EXCLUDED_DAY)
    return data, preset, tiny_plant_surrogate(data, preset, directory / "wf")


def test_the_log_splits_into_evaluation_validation_and_training_days(plant):
    data, _, _ = plant
    days = plant_days(data)
    assert days.evaluation == EVALUATION_DAYS  # the last segment's whole days
    assert days.validation == ("2017-05-01",)  # every 5th earlier day, the first one included
    assert PLANT_VALIDATION_EVERY == 5 and days.training == TRAINING_DAYS
    assert set(days.excluded) == set(EVALUATION_DAYS) | {"2017-05-01"}
    quick = plant_days(data, quick=True)
    assert quick.evaluation == EVALUATION_DAYS[:2] and quick.excluded == days.excluded  # quick scores on fewer days


def test_train_agent_on_the_plant_starts_only_on_training_days_and_validates_on_the_log(plant, tmp_path, capsys):
    data, preset, model = plant
    assert main(["train-agent", "--env", "surrogate", "--plant-log", str(data), "--preset", str(preset),
                 "--model", str(model), "--timesteps", "64", "--n-envs", "2", "--eval-freq", "32",
                 "--checkpoint-freq", "0", "--verbose", "0", "--no-progress", "--out", str(tmp_path)]) == 0
    run_dir = next((tmp_path / "logs" / "ppo").glob("CoolingTowerSurrogateLoad-v0_*"))
    args = yaml.safe_load((run_dir / "CoolingTowerSurrogateLoad-v0" / "args.yml").read_text())
    assert args["eval_days"] == ["2017-05-01"]
    assert args["eval_env_kwargs"]["plant_log"] == str(data) and "model_path" not in args["eval_env_kwargs"]
    env = gym.make("CoolingTowerSurrogateLoad-v0", **args["env_kwargs"])
    task = env.unwrapped.task
    starts = np.datetime_as_string(task.time_at(task.start_minutes), unit="D").tolist()
    assert tuple(starts) == TRAINING_DAYS  # neither the validation day nor the held-out segment
    agent = json.loads((run_dir / "CoolingTowerSurrogateLoad-v0" / "agent.json").read_text())
    assert agent["fan_power_high_kw"] == [200.0, 200.0]  # the plant's fan range
    evaluations = np.load(run_dir / "evaluations.npz")
    assert evaluations["results"].shape[1] == 1 and len(evaluations["timesteps"]) >= 2  # on the one validation day

    # the trained agent beside the rules on the plant's pair (its truth and its surrogate)
    out = tmp_path / "closed_loop"
    # the days given: the calibration's excluded one among them, which every env refuses and logged skips
    assert main(["closed-loop", "--quick", "--plant-log", str(data), "--preset", str(preset), "--model", str(model),
                 "--days", ",".join(EVALUATION_DAYS[:2]), "--controllers", "wet-bulb-approach,logged",
                 "--agent", str(run_dir), "--out", str(out)]) == 0
    assert f"left out {EXCLUDED_DAY}" in capsys.readouterr().out
    per_day = pd.read_csv(out / "per_day.csv")
    assert sorted(per_day["day"].unique()) == [EVALUATION_DAYS[0]]  # every controller without logged's skipped day
    assert per_day["controller"].nunique() == 3 and per_day["controller"].str.startswith("ppo-").any()
    assert f"Left out: {EXCLUDED_DAY}" in (out / "report.md").read_text()
    assert np.isfinite(per_day[["truth_cost_eur", "surrogate_cost_eur"]].to_numpy()).all()


def test_benchmark_quick_on_the_plant_pair(plant, tmp_path, capsys):
    data, preset, model = plant
    out = tmp_path / "benchmark"
    assert main(["benchmark", "--quick", "--algorithms", "ppo", "--workers", "1", "--plant-log", str(data),
                 "--preset", str(preset), "--model", str(model), "--out", str(out)]) == 0
    results = pd.read_csv(out / "results.csv", dtype={"train_env": "string"})
    # the calibration's excluded day is cut out of the pair's days: the held-out segment's other two score
    scored = (EVALUATION_DAYS[0], EVALUATION_DAYS[2])
    assert set(results["climate"]) == {"plant"} and tuple(sorted(results["day"].unique())) == scored
    assert set(results.loc[results["controller"] == "ppo", "train_env"]) == {"truth", "surrogate"}
    assert {"mpc", "wet-bulb-approach", "thermostat"} <= set(results["controller"])
    assert (results["peak_fan_power_kw"] <= 2 * 200.0 + 1e-6).all()
    assert results["outside_log_share"].between(0.0, 1.0).all()  # every step flagged or not: a share on a plant
    stored = json.loads((out / "jobs" / "ppo_surrogate_seed0.json").read_text())
    assert stored["benchmark_config"]["plant"] == {"plant_log": str(data.resolve()), "preset": str(preset.resolve()),
                                                    "model_path": str(model.resolve()),
                                                    "plant_exclude": [[f"{EXCLUDED_DAY}T00:00:00", "2017-05-08T00:00:00"]]}
    run_dir = next((out / "runs" / "ppo_surrogate_seed0" / "logs" / "ppo").glob("CoolingTowerSurrogateLoad-v0_*"))
    args = yaml.safe_load((run_dir / "CoolingTowerSurrogateLoad-v0" / "args.yml").read_text())
    assert args["eval_days"] == ["2017-05-01"] and args["env_kwargs"]["model_path"] == str(model.resolve())
    report = (out / "report.md").read_text()
    assert "climates plant (agents trained in plant only)" in report and "## plant" in report
    # each agent and each baseline scored on the truth of the plant: a direct run gives the same row
    wet_bulb = results[results["controller"] == "wet-bulb-approach"].set_index("day")
    from agents.evaluation import evaluate_on_days
    from agents.controllers import make_controller

    truth = gym.make("CoolingTowerLoad-v0", plant_log=str(data), preset=str(preset))
    per_day, combined = evaluate_on_days(truth, make_controller("wet-bulb-approach", truth), scored)
    for row in per_day:
        assert wet_bulb.loc[row["day"], "reward_sum"] == pytest.approx(row["reward_sum"], rel=1e-12)
    # each row's share of steps outside the log's support (issue 39, item 7): the env's flags of that run
    assert results["outside_log_share"].between(0.0, 1.0).all()
    direct = outside_log_shares({"wet-bulb-approach": [combined]})["wet-bulb-approach"]["share"]
    assert wet_bulb["outside_log_share"].mean() == pytest.approx(direct, rel=1e-12)

    # logged, the plant's own control: a baseline job on the same days
    logged = results[results["controller"] == "logged"]
    assert tuple(logged["day"]) == scored and logged["train_env"].isna().all()
    stored = json.loads((out / "jobs" / "logged.json").read_text())
    assert stored["skipped_days"] == [] and stored["calibration_excluded_days"] == [EXCLUDED_DAY]
    assert tuple(row["day"] for row in stored["agreement"]) == scored
    assert "It ran on all 2 evaluation days (its calibration excluded 1 day(s), none of them scored)." in report
    assert "P(a surrogate-trained run scores at least as well" in report and "steps outside the log" in report
    scores = pd.read_csv(out / "scores.csv")
    assert (scores["days"] == 2).all()
    savings = pd.read_csv(out / "savings.csv", dtype={"train_env": "string"})
    one_day = results
    costs = one_day.fillna({"train_env": ""}).groupby(["controller", "train_env"])["cost_eur"].sum()
    ppo = savings[(savings["controller"] == "ppo") & (savings["train_env"] == "truth")
                  & (savings["against"] == "logged")]
    assert ppo["saving_eur"].item() == pytest.approx(costs[("logged", "")] - costs[("ppo", "truth")], rel=1e-12)
    assert set(savings["against"]) == {"logged", stats.best_rule(one_day, "plant")[0]}
    assert (out / "savings.png").stat().st_size > 0 and (out / "replay.csv").is_file()
    shares = results.fillna({"train_env": ""}).groupby(["controller", "train_env"])["outside_log_share"].mean()
    ppo_share = ppo["outside_log_share"].item()
    assert ppo_share == pytest.approx(shares[("ppo", "truth")], rel=1e-12)
    assert savings.loc[savings["controller"] == "logged", "outside_log_share"].item() == pytest.approx(shares[("logged", "")])
    assert "steps outside the log's support" in report and f"{100 * ppo_share:.1f} %" in report

    # resumed after logged's job is gone (a benchmark from before it existed): only that job is computed
    (out / "jobs" / "logged.json").unlink()
    assert main(["benchmark", "--quick", "--algorithms", "ppo", "--workers", "1", "--plant-log", str(data),
                 "--preset", str(preset), "--model", str(model), "--out", str(out)]) == 0
    run_info = json.loads((out / "run_info.json").read_text())
    assert run_info["jobs_computed"] == 1 and list(run_info["job_wall_s"]) == ["logged"]
    resumed = pd.read_csv(out / "results.csv", dtype={"train_env": "string"})
    pd.testing.assert_frame_equal(resumed, results)  # the same rows, logged's recomputed bit for bit

    # results written before the share existed still make a report, which says it is not recorded
    resumed.drop(columns="outside_log_share").to_csv(out / "results.csv", index=False)
    write_report(out)
    assert "not recorded" in (out / "report.md").read_text()
    assert pd.read_csv(out / "savings.csv")["outside_log_share"].isna().all()


def test_refusals_name_the_problem(plant, tmp_path, capsys):
    data, preset, model = plant
    assert main(["train-agent", "--plant-log", str(data), "--model", str(model), "--timesteps", "8",
                 "--out", str(tmp_path)]) == 2
    assert "needs --env surrogate" in capsys.readouterr().err
    assert main(["benchmark", "--quick", "--preset", str(preset), "--out", str(tmp_path / "b")]) == 2
    assert "give its --plant-log too" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"\['2017-05-07'\] are evaluation days \(the plant log's last segment\)"):
        train_agent(out=tmp_path, env="truth", env_version="v2", env_kwargs={"plant_log": str(data)},
                    eval_days=["2017-05-07"], timesteps=8)
    # the three-segment log of the other tests: one whole day before its last segment, none to train on
    short = save_dataset(plant_log(LOG_SPANS, preset=PLANT_PRESET)[0], tmp_path / "short.parquet")
    assert main(["benchmark", "--quick", "--plant-log", str(short), "--out", str(tmp_path / "c")]) == 2
    assert "covers 1 validation and 0 training day(s)" in capsys.readouterr().err
    assert main(["benchmark", "--quick", "--plant-log", str(data), "--preset", str(tmp_path / "missing.json"),
                 "--out", str(tmp_path / "d")]) == 2
    assert "missing.json" in capsys.readouterr().err
    assert not any((tmp_path / name).exists() for name in ("logs", "b", "c", "d"))


def test_on_a_log_only_its_own_last_segment_is_refused_as_an_eval_day():
    """A 2017 log's validation day may be one of the year's EVALUATION_DAYS (the default synthetic plant's
    92 days from 1 June hold 2017-06-23): it scores nothing on the log, so the EvalCallback may use it."""
    from agents.evaluation import EVALUATION_DAYS as YEAR_EVALUATION_DAYS, PlantDays
    from agents.rl.train import _check_eval_days

    assert "2017-06-23" in YEAR_EVALUATION_DAYS
    log = PlantDays(evaluation=("2017-08-30", "2017-08-31"), validation=("2017-06-23",), training=("2017-06-24",),
                    excluded=("2017-06-23", "2017-08-30", "2017-08-31"))
    assert _check_eval_days(["2017-06-23"], log) == ("2017-06-23",)
    with pytest.raises(ValueError, match=r"\['2017-08-31'\] are evaluation days \(the plant log's last segment\)"):
        _check_eval_days(["2017-06-23", "2017-08-31"], log)
    with pytest.raises(ValueError, match=r"agents\.evaluation\.EVALUATION_DAYS"):
        _check_eval_days(["2017-06-23"])  # the year's, without a log


def test_benchmark_on_a_plant_runs_the_best_configuration_unless_told_otherwise(plant, tmp_path, monkeypatch, capsys):
    """Without --quick, a plant's benchmark is TD3 at 150k env steps (hours per entry, not the 9-entry sweep);
    --algorithms or --timesteps given are kept."""
    data, preset, model = plant
    seen: dict = {}

    class Stop(Exception):
        pass

    def capture(out_dir, **kwargs):
        seen.clear()
        seen.update(kwargs)
        raise Stop

    monkeypatch.setattr("agents.benchmark.run.run_benchmark", capture)
    pair = ["benchmark", "--plant-log", str(data), "--preset", str(preset), "--model", str(model), "--out", str(tmp_path)]
    with pytest.raises(Stop):
        main(pair)
    assert seen["algorithms"] == ["td3"] and dict(seen["config"].timesteps) == {"td3": 150_000}
    assert "the benchmark's best configuration, td3 at 150,000 env steps" in capsys.readouterr().out
    with pytest.raises(Stop):
        main([*pair, "--timesteps", '{"td3": 1000}'])
    assert seen["algorithms"] == ["td3"] and dict(seen["config"].timesteps) == {"td3": 1000}
    with pytest.raises(Stop):
        main([*pair, "--timesteps", '{"sac": 1000}'])
    assert seen["algorithms"] == ["td3"] and dict(seen["config"].timesteps) == {"sac": 1000}
    assert "td3 at its shipped budget" in capsys.readouterr().out
    with pytest.raises(Stop):
        main([*pair, "--algorithms", "sac"])
    assert seen["algorithms"] == ["sac"] and dict(seen["config"].timesteps) == {}
    with pytest.raises(Stop):
        main(["benchmark", "--out", str(tmp_path / "greensboro")])  # off a plant: every entry, as before
    assert seen["algorithms"] is None
