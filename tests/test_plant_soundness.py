"""Sound on a plant's pair (issue 39, item 6): the MPC's plans against the plant env's rollouts, a plan that
boils is never the best one, the envs end an episode whose basin leaves the physics' range, and the runners
keep what finished before a failure and name the run that failed."""

from __future__ import annotations

import subprocess
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import coolingtower_env  # noqa: F401  (registers the ids)
from agents.controllers import make_controller
from agents.evaluation import PhysicsRangeError, run_controller
from agents.fidelity.closed_loop import QUICK_DAYS, run_closed_loop, write_report
from agents.mpc import INVALID_STEP_REWARD, ModelPredictiveControl
from coolingtower_env.data.format import save_dataset
from coolingtower_env.envs.task import PHYSICS_BASIN_RANGE_C
from coolingtower_env.tower import physics
from coolingtower_env.tower.presets import PRESETS, save_preset
from coolingtower_env.utils.jobs import JobsFailed, run_jobs, store_results
from helpers import PLANT_PRESET, plant_log

PLANT = PLANT_PRESET
"""A plant whose free convection carries part of its load (the paper tower's floor)."""
WEAK = PRESETS["synthetic_plant"].replace(name="weak", basin_volume_m3=600.0, process_heat_w=32e6, fan_power_max_kw=200.0,
                                          fan_levels_kw=(0.0, 50.0, 100.0, 150.0, 200.0), design_fan_power_kw=200.0,
                                          design_air_flow_kg_s=1000.0, water_flow_kg_s=850.0, natural_air_flow_kg_s=2.0)
"""An effectiveness-NTU plant for the log's ~32 MW whose free convection carries almost nothing: with the fans off
its basin boils within hours and its simulated T_b turns NaN (as a calibrated plant's did in issue 39)."""
SPANS = ((0, 3 * 1440),)
START = "2017-05-02"


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """(the log, the PLANT preset file, the WEAK preset file)."""
    directory = tmp_path_factory.mktemp("plant")
    log, _, _ = plant_log(SPANS)
    return (save_dataset(log, directory / "plant.parquet"), save_preset(PLANT, directory / "plant.json"),
            save_preset(WEAK, directory / "weak.json"))


def _env(plant, preset_index: int):
    return gym.make("CoolingTowerLoad-v0", plant_log=str(plant[0]), preset=str(plant[preset_index]))


@pytest.mark.parametrize("preset_index", [1, 2])
def test_the_mpcs_planned_reward_is_the_plant_envs_rollout(plant, preset_index):
    """On the plant's env (its log's weather and load, its preset) a plan's value is the env's own reward."""
    env = _env(plant, preset_index)
    mpc = ModelPredictiveControl(env, horizon_h=2.0, block_steps=1)
    plan_kw = np.array([200.0, 40.0, 125.0, 80.0, 160.0, 10.0, 100.0, 150.0])
    _, info = env.reset(options={"start": f"{START} 05:00"})
    planned = mpc._rewards(info["basin_temp_c"], info["start_minute"], plan_kw[None, :])[0]
    rolled = []
    for power in plan_kw:
        _, reward, _, _, step_info = env.step(np.full(2, power, dtype=np.float32))
        assert not step_info["outside_physics_range"]
        rolled.append(reward)
    assert planned == pytest.approx(sum(rolled), rel=1e-12)


def test_a_plan_that_boils_is_worth_less_than_every_valid_one_and_is_not_chosen(plant):
    env = _env(plant, 2)
    mpc = ModelPredictiveControl(env)
    _, info = env.reset(options={"start": START})
    minute, temp = info["start_minute"], float(info["basin_temp_c"])
    # the physics itself: 24 h with the fans off turns T_b NaN on this tower
    task = env.unwrapped.task
    out = np.empty((1, mpc.horizon_steps, physics.N_STEP_RESULTS))
    physics.control_sequences_batch(temp, np.zeros((1, mpc.horizon_steps, 2)), task.air_table, task.pressure_pa, minute,
                                    task.control_minutes, task.n_physics_steps, task.physics_dt_s, task.process_heat_w,
                                    physics.METHODS[task.method], task.params, 9.0, 9.0, 36.0, out)
    assert np.isnan(out[0, :, 0]).any()
    constant = np.array([np.full(mpc.n_blocks, fraction * WEAK.fan_power_max_kw) for fraction in (0.0, 0.5, 1.0)])
    rewards = mpc._rewards(temp, minute, constant)
    assert np.all(np.isfinite(rewards))
    assert rewards[0] < rewards[1:].min() + INVALID_STEP_REWARD  # below every valid plan by a step's penalty
    assert rewards[0] <= INVALID_STEP_REWARD
    assert mpc._initial_plan(temp, minute, None)[0] > 0.0  # numpy's argmax took the NaN of the fans-off plan
    plan = mpc.plan(temp, minute, iterations=5)
    assert plan[0] > 0.05 * WEAK.fan_power_max_kw, plan
    # the MPC on the env: a few hours from a hot basin never leave the range
    quick = make_controller("mpc", env, mpc_kwargs={"horizon_h": 6.0, "max_iterations": 5, "first_iterations": 10})
    log = run_controller(env, quick, start=START, days=0.25, basin_temp_c=70.0)
    assert log.column("basin_temp_c").max() < PHYSICS_BASIN_RANGE_C[1]
    assert log.column("fan1_kw")[0] > 0.5 * WEAK.fan_power_max_kw


def test_the_envs_end_an_episode_whose_basin_leaves_the_physics_range(plant):
    env = _env(plant, 2)
    _, info = env.reset(options={"start": START, "basin_temp_c": 30.0})
    assert not info["outside_physics_range"]
    with pytest.warns(UserWarning, match=r"left the physics' range of validity \(-100.0, 80.0\)"):
        for step in range(96):
            obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
            if truncated:
                break
    assert step < 95 and info["outside_physics_range"] and not terminated
    assert info["basin_temp_c"] > PHYSICS_BASIN_RANGE_C[1] and np.all(np.isfinite(obs)) and np.isfinite(reward)
    with pytest.raises(ValueError, match=r"options\['basin_temp_c'\].*physics' range of validity"):
        env.reset(options={"start": START, "basin_temp_c": 85.0})
    vector = gym.make_vec("CoolingTowerLoad-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          plant_log=str(plant[0]), preset=str(plant[2]))
    vector.reset(options={"start": START, "basin_temp_c": 30.0})
    actions = np.array([[0.0, 0.0], [200.0, 200.0]], dtype=np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for vector_step in range(step + 1):
            _, _, _, truncations, infos = vector.step(actions)
    assert vector_step == step and truncations.tolist() == [True, False]
    assert infos["outside_physics_range"].tolist() == [True, False]


def test_run_controller_names_the_run_that_left_the_range(plant):
    env = _env(plant, 2)
    with warnings.catch_warnings(), pytest.raises(PhysicsRangeError, match=r"'constant-min', run from 2017-05-02: "
                                                                          r"the basin temperature 8\d\.\d °C at 2017-05"):
        warnings.simplefilter("ignore")
        run_controller(env, make_controller("constant-min", env), start=START, name="constant-min")


class _FailsOnSecondDay:
    """A controller that raises on the second of the quick days (as an agent whose observation is refused)."""

    def reset(self) -> None:
        pass

    def act(self, obs, info):
        if str(coolingtower_env.info_datetime(info["time"]))[:10] == QUICK_DAYS[1]:
            raise ValueError("refused on the second day")
        return np.full(2, 125.0)


def test_closed_loop_keeps_what_finished_and_names_the_failed_run(tmp_path):
    result = run_closed_loop(controllers=["constant-0.5"], agents={"flaky": _FailsOnSecondDay()}, days=QUICK_DAYS)
    assert result.per_day[["controller", "day"]].values.tolist() == [
        ["constant-0.5", QUICK_DAYS[0]], ["constant-0.5", QUICK_DAYS[1]], ["flaky", QUICK_DAYS[0]]]
    assert result.config["failures"] == [{"controller": "flaky", "day": QUICK_DAYS[1], "env": "truth",
                                          "error": "ValueError: refused on the second day"}]
    write_report(result, tmp_path, worst_count=1)
    report = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert "## Failed runs" in report and f"flaky on {QUICK_DAYS[1]} (truth env): ValueError" in report
    with pytest.raises(RuntimeError, match="every run failed: flaky on"):
        run_closed_loop(controllers=[], agents={"flaky": _FailsOnSecondDay()}, days=QUICK_DAYS[1:])


def _half(job: int, shared: object) -> dict:
    """A job function: fails for job 1."""
    if job == 1:
        raise ValueError("job one cannot")
    return {"half": job / 2}


def test_the_job_runner_stores_the_others_and_names_the_failed_job(tmp_path):
    results = {job: None for job in range(3)}
    with pytest.raises(JobsFailed, match=r"1 job\(s\) failed .*: 1: ValueError: job one cannot") as failed:
        store_results(run_jobs(_half, list(results), workers=1), results, lambda job: tmp_path / f"{job}.json",
                      tmp_path, workers=1, ray_address=None, label="test")
    assert results == {0: {"half": 0.0}, 1: None, 2: {"half": 1.0}}
    assert sorted(path.name for path in tmp_path.glob("?.json")) == ["0.json", "2.json"]
    assert "job one cannot" in failed.value.failures["1"].traceback


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (Linux /proc)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


def test_a_killed_runner_leaves_no_worker_running_its_job(tmp_path):
    pid_file = tmp_path / "worker.pid"
    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
              "from helpers import tell_pid_and_sleep\nfrom coolingtower_env.utils.jobs import run_jobs\n"
              f"list(run_jobs(tell_pid_and_sleep, [{str(pid_file)!r}], workers=1))")
    runner = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 120.0
        while not pid_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        worker = int(pid_file.read_text())
        assert _running(worker)
    finally:
        runner.kill()
        runner.wait()
    deadline = time.monotonic() + 20.0
    while _running(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _running(worker)
