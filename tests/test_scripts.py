"""The scripts in scripts/, each run once as a user runs it (a subprocess) in a tiny configuration.

scripts/reproduce_paper.py is run in test_study.py, over the module's quick study.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pandas as pd
import pytest

import coolingtower_env  # noqa: F401  (registers the env ids)
from agents.baselines import ConstantPower
from agents.evaluation import EVALUATION_DAYS, run_controller
from agents.kpi import kpis
from agents.rl import load_agent
from helpers import load_script

ROOT = Path(__file__).parents[1]
TASK_CHECK_CSV = ROOT / "docs" / "agents" / "task_check" / "task_check.csv"


def run_script(name: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``python scripts/<name> ARGS`` in ``cwd``; fails the test with its stderr if it exits non-zero."""
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], cwd=cwd, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def test_bench_quick_measures_every_rate(tmp_path):
    """``bench.py --quick --json FILE``: every benchmark gives a finite positive number, and the derived
    surrogate figures are the measured rates in other units (15 simulated minutes per step)."""
    out = tmp_path / "bench.json"
    printed = run_script("bench.py", "--quick", "--json", str(out), cwd=tmp_path).stdout
    results = json.loads(out.read_text())
    measured = {"single_env_steps_per_s", "cartpole_single_steps_per_s", "vector_1024_env_steps_per_s",
                "vector_4096_env_steps_per_s", "cartpole_vector_64_env_steps_per_s", "year_simulation_s",
                "dataset_year_s", "surrogate_single_steps_per_s", "surrogate_vector_1024_env_steps_per_s",
                "surrogate_ensemble_vector_1024_env_steps_per_s", "moving_load_single_steps_per_s",
                "moving_load_vector_1024_env_steps_per_s"}
    assert measured <= set(results)
    assert all(math.isfinite(results[key]) and results[key] > 0 for key in measured), results
    assert results["surrogate_single_ms_per_minute"] == pytest.approx(
        1000.0 / (15 * results["surrogate_single_steps_per_s"]))
    assert results["surrogate_vector_1024_env_minutes_per_s"] == pytest.approx(
        15 * results["surrogate_vector_1024_env_steps_per_s"])
    assert results["surrogate_ensemble_vector_1024_env_minutes_per_s"] == pytest.approx(
        15 * results["surrogate_ensemble_vector_1024_env_steps_per_s"])
    assert results["moving_load_vector_1024_env_steps_per_s_vs_constant"] == pytest.approx(
        results["moving_load_vector_1024_env_steps_per_s"] / results["vector_1024_env_steps_per_s"])
    assert "3-member ensemble" in printed and "the ensemble may be the default:" in printed
    assert "targets met:" in printed
    training = {f"{kind}_{mode}_lbfgs_eval_ms" for kind, mode in (("NN", "teacher_forcing"), ("PhyNN", "teacher_forcing"),
                                                                 ("LSTM", "teacher_forcing"),
                                                                 ("PhyLSTM_WOF", "teacher_forcing"),
                                                                 ("PhyLSTM_WF", "teacher_forcing"),
                                                                 ("PhyLSTM_WF", "free_run"))}
    assert training | {"plain_loop_ms"} <= set(results)
    assert all(math.isfinite(results[key]) and results[key] > 0 for key in training | {"plain_loop_ms"}), results
    assert "surrogate training" in printed and "vs plain loop" in printed
    assert results["log_rows"] > 100_000 and all(results[key] > 0 for key in ("year_log_import_s", "year_log_read_csv_s"))
    assert "plant log import: a year of 5-minute rows" in printed and "round trip of the synthetic plant" in printed
    startup = {"python_pass_s", "import_coolingtower_env_s", "make_v1_reset_s", "help_s", "help_train-agent_s"}
    assert startup <= set(results) and all(0 < results[key] < 60 for key in startup), results
    assert results["import_coolingtower_env_s"] > results["python_pass_s"]  # a real import, not a cached no-op
    assert "start-up (fresh interpreter" in printed and "coolingtower train-agent --help" in printed


def test_task_check_quick_compares_every_controller(tmp_path):
    """``task_check.py --quick``: every controller on the first evaluation day; the rows are the
    controllers' own runs (constant-mid re-run here) and the verdict names the best constant."""
    out = tmp_path / "task_check"
    run_script("task_check.py", "--quick", "--out", str(out), cwd=tmp_path)
    frame = pd.read_csv(out / "task_check.csv")
    constants = [f"constant-{fraction / 10:.1f}" for fraction in range(11)]
    assert frame["controller"].tolist() == [*constants, "thermostat", "wet-bulb-approach", "mpc"]
    assert set(frame["day"]) == {EVALUATION_DAYS[0]} and (frame["steps"] == 96).all()
    env = gym.make("CoolingTower-v0")
    mid = kpis(run_controller(env, ConstantPower(env, 0.5), start=EVALUATION_DAYS[0], days=1))
    row = frame.set_index("controller").loc["constant-0.5"]
    assert row["reward_sum"] == pytest.approx(mid["reward_sum"], rel=1e-12)
    best = frame[frame["controller"].isin(constants)].set_index("controller")["reward_sum"].idxmax()
    report = (out / "task_check.md").read_text()
    assert f"Best constant policy (highest total reward): **{best}**" in report
    assert "Criterion (MPC >= 5 % cheaper at no more violation than both)" in report


def test_compare_agents_trains_both_agents_and_evaluates_them_on_the_truth(tmp_path):
    """``compare_agents.py`` with one PPO rollout per agent and one evaluation day: both agents are
    trained and evaluated next to the baselines, and the MPC's day comes from ``--mpc-csv``."""
    out, runs = tmp_path / "comparison", tmp_path / "runs"
    run_script("compare_agents.py", "--timesteps", "1536", "--days", "1", "--mpc-csv", str(TASK_CHECK_CSV),
               "--runs", str(runs), "--out", str(out), cwd=tmp_path)
    for env_id in ("CoolingTower-v0", "CoolingTowerSurrogate-v0"):
        assert (runs / "logs" / "ppo" / f"{env_id}_1" / f"{env_id}.zip").is_file(), env_id
    frame = pd.read_csv(out / "comparison.csv")
    assert set(frame["day"]) == {EVALUATION_DAYS[0]}
    assert frame["controller"].tolist() == ["ppo-truth-seed0", "ppo-surrogate-seed0", "constant-0.1", "constant-0.2",
                                            "constant-0.3", "constant-0.5", "thermostat", "wet-bulb-approach", "mpc"]
    # each agent's row is that run's agent on the truth, rerun here
    truth = gym.make("CoolingTower-v0")
    rewards = frame.set_index("controller")["reward_sum"]
    for name, run in (("ppo-truth-seed0", "CoolingTower-v0_1"), ("ppo-surrogate-seed0", "CoolingTowerSurrogate-v0_1")):
        agent = load_agent(runs / "logs" / "ppo" / run)
        expected = kpis(run_controller(truth, agent, start=EVALUATION_DAYS[0], days=1))["reward_sum"]
        assert rewards[name] == pytest.approx(expected, rel=1e-12), name
    assert rewards["ppo-truth-seed0"] != rewards["ppo-surrogate-seed0"]
    committed = pd.read_csv(TASK_CHECK_CSV).set_index(["controller", "day"])
    mpc = frame.set_index(["controller", "day"]).loc[("mpc", EVALUATION_DAYS[0])]
    assert mpc["reward_sum"] == committed.loc[("mpc", EVALUATION_DAYS[0]), "reward_sum"]
    assert "(1 days)" in (out / "report.md").read_text()
    assert (out / "comparison.png").read_bytes()[:4] == b"\x89PNG"


def test_evaluate_surrogate_script_compares_the_bundled_model_with_the_truth(tmp_path):
    """``evaluate_surrogate.py`` is ``coolingtower evaluate-surrogate``: 6 hours of random actions from
    1 August on both envs, with the bundled model within its documented accuracy (README: 0.2-0.3 K)."""
    out = tmp_path / "surrogate_eval"
    printed = run_script("evaluate_surrogate.py", "--days", "2017-08-01", "--length-days", "0.25",
                         "--sequences", "random", "--out", str(out), cwd=tmp_path).stdout
    assert "| random |" in printed
    metrics = pd.read_csv(out / "metrics.csv")
    assert metrics[["sequence", "day"]].values.tolist() == [["random", "2017-08-01"]]
    assert 0.0 < metrics.loc[0, "mae_basin_temp_k_run"] < 0.3
    assert (out / "overlay_random.png").read_bytes()[:4] == b"\x89PNG"


def test_readme_figure_draws_the_two_controllers_of_its_day(tmp_path):
    """scripts/readme_figure.py's day (with the closed-loop report's cheap MPC): a PNG, and KPIs that are
    those of the same controllers run directly on the truth."""
    from agents.controllers import make_controller
    from agents.fidelity.closed_loop import QUICK_MPC_KWARGS

    out = tmp_path / "day.png"
    results = load_script("readme_figure").day_figure("2017-07-11", out, mpc_kwargs=QUICK_MPC_KWARGS)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and list(results) == ["mpc", "wet-bulb-approach"]
    env = gym.make("CoolingTower-v0")
    temps = {}
    for name, kwargs in (("wet-bulb-approach", {}), ("mpc", QUICK_MPC_KWARGS)):
        log = run_controller(env, make_controller(name, env, **kwargs), start="2017-07-11")
        direct = kpis(log)
        assert results[name]["cost_eur"] == direct["cost_eur"]
        steps = log.to_dataframe().set_index("time")
        fans_kw = steps["fan1_kw"] + steps["fan2_kw"]
        assert results[name]["mean_fan_power_kw"] == pytest.approx(fans_kw.mean(), rel=1e-12)
        before_17 = fans_kw[(fans_kw.index > "2017-07-11 16:00") & (fans_kw.index <= "2017-07-11 17:00")]
        assert len(before_17) == 4 and results[name]["mean_fan_power_kw_before_17"] == pytest.approx(before_17.mean())
        late_peak = fans_kw[(fans_kw.index > "2017-07-11 19:30") & (fans_kw.index <= "2017-07-11 21:00")]
        assert len(late_peak) == 6 and results[name]["mean_fan_power_kw_late_peak"] == pytest.approx(late_peak.mean())
        temps[name] = steps["basin_temp_c"]
    cooler_k = temps["wet-bulb-approach"] - temps["mpc"]
    assert (results["mpc"]["cooler_than_rule_min_k"], results["mpc"]["cooler_than_rule_max_k"]) == \
        pytest.approx((cooler_k.min(), cooler_k.max()))
    assert json.loads(out.with_suffix(".json").read_text(encoding="utf-8")) == {"day": "2017-07-11", **results}
