"""The controller benchmark: entries x train env x seeds, each run scored on the truth's evaluation days.

    coolingtower benchmark --out runs/benchmark                       # 9 entries x 2 envs x 5 seeds
    coolingtower benchmark --quick --out runs/benchmark_quick         # what the tests run (~1 min)
    coolingtower benchmark --ray auto --out runs/benchmark            # the runs as Ray tasks
    coolingtower benchmark --weather-variability '{}' --out runs/benchmark_wv   # training in perturbed weather
    coolingtower benchmark --quick --plant-log data/plant.parquet --preset runs/plant/calibration/preset.json \
        --model runs/plant/phylstm_wf/model.safetensors --out runs/plant/benchmark_quick   # a plant's pair

Entries (:data:`ENTRIES`): the algorithms of :data:`ALGORITHMS`, and ``<algo>+residual``, the
algorithm's residual policy on the wet-bulb-approach rule (:mod:`agents.residual`). Jobs
(:class:`BenchmarkJob`): one per entry, train env ("truth", "surrogate") and seed, and one per rule
baseline and the MPC (:data:`agents.fidelity.closed_loop.CONTROLLERS`, computed once: the MPC takes ~35 s of
CPU per day), on a plant also ``logged``, the plant's own control (:mod:`agents.logged`). An agent job
trains with :func:`agents.rl.train_agent` (the shipped tuned hyper-parameters and budget of its
algorithm) with an EvalCallback on the truth's :data:`agents.evaluation.VALIDATION_DAYS` at
``eval_points`` points of the run; its ``best_model`` (the checkpoint chosen on the validation days, so
also the budget) runs deterministically on the truth (CoolingTower-<env_version>, continuous fans in kW;
DQN's flat levels are exact kW values there) on each day of :data:`agents.evaluation.EVALUATION_DAYS`
from the shared start state, in every climate of :data:`CLIMATES` (the second one is never trained on).
Its :data:`CURVE_POINTS` checkpoints and final model run on the same days in the training climate for
the learning curve, which only the report shows. With ``weather_variability`` every agent trains in
weather perturbed per episode (:mod:`coolingtower_env.inputs.weather_variability`); validation and
scoring stay in the plain weather.

On a plant (:func:`plant_config`) the pair is the plant's: the truth is the calibrated white box
(CoolingTowerLoad-v0 with its ``plant_log`` and ``preset``), the surrogate env the model trained on the log
(``model_path``); the one climate is :data:`PLANT_CLIMATE` (the log's weather and load), the days are
the log's (:func:`agents.evaluation.plant_days`: its last segment scores, every 5th earlier day
validates, the rest are training starts). The ``logged`` job replays the plant's fans on the days its
calibration did not exclude (the ``excluded_days.json`` next to the preset; its result lists the skipped
ones) and measures the replay's T_b against the logged one
(:func:`agents.fidelity.logged_replay.replay_agreement`).

Files in ``out_dir``:

- ``jobs/<name>.json``: each job's result, written atomically by the parent as the job ends; a
  job with a result is not recomputed (an interrupted benchmark resumes), a damaged file is redone
  with a warning, a file from another :class:`BenchmarkConfig` is a ValueError
  (:mod:`coolingtower_env.utils.jobs`, the study's runner);
- ``runs/<name>/logs/...``: the agents' train-agent runs (on the machine that trained them);
- ``results.csv``: one row per controller run, climate and day, :data:`RESULT_COLUMNS`
  (``train_env`` and ``seed`` empty for the baselines; on a plant ``outside_log_share``, the share of the day's
  steps outside the log's support);
- ``curves.csv``: per agent run, checkpoint (``steps``, env steps) and day the ``reward_sum``;
- ``selection.csv``: per agent run the env steps of its best model and its validation reward total;
- ``run_info.json``: wall seconds of each computed job and of the whole call, workers, executor.

A job that fails (e.g. its basin left the physics' range: :class:`agents.evaluation.PhysicsRangeError`) does not
stop the others: the tables above are written from the jobs that finished, and then
:class:`coolingtower_env.utils.jobs.JobsFailed` names the failed jobs and their errors (a rerun computes only them).

Each job's result also holds its CPU seconds (``cpu_s``, of its one process: what it costs on an idle
core) and an agent's the hyper-parameters it trained with (the shipped defaults when it ran).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.control import controller_days
from agents.controllers import LOGGED, PLANT_BASELINES
from agents.fidelity.closed_loop import CONTROLLERS, QUICK_DAYS, QUICK_MPC_KWARGS
from agents.evaluation import ENV_IDS, EVALUATION_DAYS, VALIDATION_DAYS, env_id, plant_days
from coolingtower_env.tower.presets import get_preset
from coolingtower_env.utils.files import atomic_write
from coolingtower_env.utils.jobs import read_result, run_jobs, store_results
from coolingtower_env.inputs.weather_variability import make_weather_variability
from surrogates.exclusion import plant_exclude

__all__ = ["ALGORITHMS", "BASELINE_CONTROLLERS", "BEST_ENTRY", "BEST_TIMESTEPS", "CLIMATES", "CURVE_POINTS", "ENTRIES", "FULL_CONFIG",
           "OUTSIDE_LOG_SHARE", "PLANT_BASELINE_CONTROLLERS", "PLANT_CLIMATE", "QUICK_CONFIG", "RESIDUAL_SUFFIX",
           "RESULT_COLUMNS",
           "BenchmarkConfig", "BenchmarkJob", "benchmark_jobs", "check_per_algorithm", "compute_job", "entry_algorithm",
           "plant_config", "run_benchmark", "training_climate"]

ALGORITHMS = ("ppo", "sac", "td3", "tqc", "dqn")
"""Benchmarked algorithms (:data:`agents.rl.ALGOS`; DQN acts on the flat Discrete fan levels)."""
RESIDUAL_SUFFIX = "+residual"
RESIDUAL_RULE = "wet-bulb-approach"
RESIDUAL_ENTRIES = tuple(f"{algo}{RESIDUAL_SUFFIX}" for algo in ALGORITHMS if algo != "dqn")
"""``<algo>+residual``: the algorithm's policy corrects :data:`RESIDUAL_RULE` (continuous algorithms only)."""
ENTRIES = (*ALGORITHMS, *RESIDUAL_ENTRIES)
"""The default entries: every algorithm and every residual policy."""
BEST_ENTRY = "td3"
BEST_TIMESTEPS = 150_000
"""The benchmark's best configuration (docs/agents/benchmark: TD3 at 150k env steps, IQM 0.583): what a plant's
benchmark runs without ``--quick`` unless its entries or budgets are given."""
TRAIN_ENVS = tuple(ENV_IDS)
BASELINE_CONTROLLERS = CONTROLLERS
PLANT_BASELINE_CONTROLLERS = PLANT_BASELINES
"""The baseline jobs of a benchmark on a plant only (after :data:`BASELINE_CONTROLLERS`)."""
DEFAULT_SEEDS = 5
CURVE_POINTS = 5
"""Checkpoints per agent run for the learning curve (every timesteps / CURVE_POINTS env steps)."""
EVAL_POINTS = 10
"""EvalCallback evaluations on the validation days per agent run, as in the tuning trials (:mod:`agents.tuning`)."""
TRAINING_CLIMATE = "greensboro"
CLIMATES: dict[str, str | None] = {
    TRAINING_CLIMATE: None,  # the default weather: Greensboro NC TMY3 (pvlib), what the agents train on
    "sand-point": "pvlib:703165TY.csv",  # Sand Point AK TMY3 (pvlib), cold and coastal: no retraining
}
"""Climate name -> weather file (``pvlib:<name>`` = a file of pvlib's data folder; None = default)."""
PLANT_CLIMATE = "plant"
"""The one climate of a benchmark on a plant (:attr:`BenchmarkConfig.plant`): its log's weather and load."""
KPI_COLUMNS = ("reward_sum", "cost_eur", "violation_kh", "fan_energy_mwh", "process_energy_mwh", "peak_fan_power_kw")
OUTSIDE_LOG_SHARE = "outside_log_share"
"""The result column of the share [0-1] of a run-day's steps outside the log's support (on a plant:
``info["outside_log_range"]``, :func:`agents.kpi.outside_log_shares`); NaN off a plant, and in the rows of results
stored before it existed (they stay valid: the report says the share is not recorded)."""
RESULT_COLUMNS = ("controller", "train_env", "seed", "climate", "day", *KPI_COLUMNS, OUTSIDE_LOG_SHARE)
CURVE_COLUMNS = ("controller", "train_env", "seed", "steps", "day", "reward_sum")


@dataclasses.dataclass(frozen=True)
class BenchmarkConfig:
    """What every job of a benchmark shares (stored in each result; results of two configs never mix).

    Attributes:
        timesteps: env steps per algorithm; an algorithm not named trains for its default budget.
        n_envs: sub-envs per algorithm; not named = the algorithm's default.
        days: the evaluation days.
        climates: names in :data:`CLIMATES` every run is scored in.
        mpc_kwargs: constructor arguments of the MPC baseline.
        curve_points: checkpoints per agent run for the learning curve.
        env_version: the envs' version (the observation): agents train and every controller is scored
            on it; the reward, and so the score, is the same in every version.
        validation_days: the days of each agent's EvalCallback, which picks the scored best model.
        eval_points: EvalCallback evaluations per agent run (every timesteps / eval_points env steps).
        weather_variability: None, or the fields of a
            :class:`~coolingtower_env.inputs.weather_variability.WeatherVariability` every agent trains with.
        plant: None, or the plant pair's env kwargs (:func:`plant_config`): ``plant_log`` and ``preset``
            of both envs, ``plant_exclude`` (the excluded spans of a calibration's preset file,
            :func:`surrogates.exclusion.preset_exclusions`, when it has any), ``model_path`` of the
            surrogate (absent: the bundled PhyLSTM_WF); the climates
            are then (:data:`PLANT_CLIMATE`,).
        price: None (the time-of-use tariff), or the env's ``price`` of every run (a constant [EUR/MWh] or the
            absolute path of a price CSV): the tariff agents train for and every controller is scored on.
    """

    timesteps: Mapping[str, int] = dataclasses.field(default_factory=dict)
    n_envs: Mapping[str, int] = dataclasses.field(default_factory=dict)
    days: tuple[str, ...] = EVALUATION_DAYS
    climates: tuple[str, ...] = tuple(CLIMATES)
    mpc_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    curve_points: int = CURVE_POINTS
    env_version: str = "v1"
    validation_days: tuple[str, ...] = VALIDATION_DAYS
    eval_points: int = EVAL_POINTS
    weather_variability: Mapping[str, float] | None = None
    plant: Mapping[str, Any] | None = None
    price: float | str | None = None

    def __post_init__(self) -> None:
        check_per_algorithm("BenchmarkConfig.timesteps", self.timesteps, "env steps")
        check_per_algorithm("BenchmarkConfig.n_envs", self.n_envs, "sub-envs")

    @property
    def training_climate(self) -> str:
        """The climate the agents train in (:func:`training_climate` of the climates)."""
        return training_climate(self.climates)

    def as_json(self) -> dict[str, Any]:
        """The config as plain JSON data (what a result file stores); without ``plant`` and ``price`` when None,
        so that results stored before those fields existed still match."""
        data = json.loads(json.dumps(dataclasses.asdict(self)))
        for field in ("plant", "price"):
            if data[field] is None:
                del data[field]
        return data


def check_per_algorithm(field: str, values: Mapping[str, int], unit: str) -> None:
    """ValueError naming ``field`` unless ``values`` maps algorithms of :data:`ALGORITHMS` to whole numbers
    of ``unit`` >= 1 (a misspelt algorithm would otherwise be silently left at its default)."""
    if not isinstance(values, Mapping):
        raise ValueError(f"{field} must map algorithms to {unit}, got {values!r}")
    for algo, value in values.items():
        if algo not in ALGORITHMS:
            raise ValueError(f"{field}: {algo!r} is not an algorithm; expected one of {', '.join(ALGORITHMS)}")
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{field}: {algo} must have a whole number of {unit} >= 1, got {value!r}")


def training_climate(climates: Iterable[str]) -> str:
    """The climate agents train in among ``climates``: :data:`PLANT_CLIMATE` on a plant (its only one),
    else :data:`TRAINING_CLIMATE`."""
    return PLANT_CLIMATE if PLANT_CLIMATE in tuple(climates) else TRAINING_CLIMATE


FULL_CONFIG = BenchmarkConfig()
QUICK_CONFIG = BenchmarkConfig(timesteps={algo: 2048 if algo == "ppo" else 1280 for algo in ALGORITHMS},
                               n_envs={"ppo": 8}, days=QUICK_DAYS, mpc_kwargs=QUICK_MPC_KWARGS, curve_points=2,
                               validation_days=VALIDATION_DAYS[:2], eval_points=2)
"""``--quick``: one PPO rollout (8 x 256 steps), 320 env steps of the off-policy algorithms after their
learning starts (20 vector steps of their 16 sub-envs, so that the checkpoints fall on the half and the end),
2 days, a cheap MPC, 2 validation days."""
QUICK_ENTRIES = ("ppo", "dqn", "ppo+residual")
QUICK_SEEDS = 1


def _absolute(value: str | os.PathLike[str]) -> str:
    """A file's absolute path (the jobs may run elsewhere), anything else (a preset name) as given."""
    return str(Path(value).resolve()) if Path(value).is_file() else str(value)


def plant_config(plant_log: str | os.PathLike[str], *, preset: str | os.PathLike[str] = "paper",
                 model_path: str | os.PathLike[str] | None = None, quick: bool = False,
                 base: BenchmarkConfig | None = None) -> BenchmarkConfig:
    """``base`` (default :data:`QUICK_CONFIG` or :data:`FULL_CONFIG`) on a plant: its pair of envs
    (:attr:`BenchmarkConfig.plant`), v2 (the observation with the load), the log's evaluation and
    validation days (:func:`agents.evaluation.plant_days`; ``quick``: two of each)."""
    if model_path is not None and not Path(model_path).is_file():
        raise FileNotFoundError(f"model_path: file not found: {model_path}")
    get_preset(preset)  # a missing or bad preset is refused here, not by each of the jobs it would start
    # a calibration's preset file carries its excluded days: no episode of either env touches them
    exclude = plant_exclude(preset)
    days = plant_days(plant_log, quick=quick, exclude=exclude)
    if not days.validation or not days.training:
        raise ValueError(f"plant_log {plant_log}: before its last segment it covers {len(days.validation)} validation "
                         f"and {len(days.training)} training day(s); the benchmark needs one of each")
    plant = {"plant_log": _absolute(plant_log), "preset": _absolute(preset),
             **({"plant_exclude": exclude} if exclude else {}),
             **({} if model_path is None else {"model_path": _absolute(model_path)})}
    base = base if base is not None else (QUICK_CONFIG if quick else FULL_CONFIG)
    return dataclasses.replace(base, plant=plant, climates=(PLANT_CLIMATE,), days=days.evaluation,
                               validation_days=days.validation, env_version="v2")


@dataclasses.dataclass(frozen=True)
class BenchmarkJob:
    """An agent run (``controller`` an algorithm, ``train_env`` and ``seed`` set) or a baseline (both None)."""

    controller: str
    train_env: str | None = None
    seed: int | None = None

    def __post_init__(self) -> None:
        if self.controller in ALGORITHMS + RESIDUAL_ENTRIES:
            if self.train_env not in TRAIN_ENVS:
                raise ValueError(f"BenchmarkJob.train_env must be one of {TRAIN_ENVS}, got {self.train_env!r}")
            if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
                raise ValueError(f"BenchmarkJob.seed must be an int >= 0, got {self.seed!r}")
        elif self.controller in BASELINE_CONTROLLERS + PLANT_BASELINE_CONTROLLERS:
            if self.train_env is not None or self.seed is not None:
                raise ValueError(f"BenchmarkJob of baseline {self.controller!r} takes no train_env or seed")
        else:
            raise ValueError(f"BenchmarkJob.controller must be one of "
                             f"{ALGORITHMS + RESIDUAL_ENTRIES + BASELINE_CONTROLLERS + PLANT_BASELINE_CONTROLLERS}, "
                             f"got {self.controller!r}")

    @property
    def name(self) -> str:
        """File stem of the job's result and run folder."""
        return self.controller if self.train_env is None else f"{self.controller}_{self.train_env}_seed{self.seed}"


def entry_algorithm(entry: str) -> tuple[str, str | None]:
    """(algorithm, residual rule or None) of a benchmark entry, e.g. "ppo+residual" -> ("ppo", "wet-bulb-approach")."""
    if entry.endswith(RESIDUAL_SUFFIX):
        return entry.removesuffix(RESIDUAL_SUFFIX), RESIDUAL_RULE
    return entry, None


def benchmark_jobs(algorithms: Iterable[str] = ENTRIES, train_envs: Iterable[str] = TRAIN_ENVS,
                   seeds: Iterable[int] = range(DEFAULT_SEEDS), *, plant: bool = False) -> list[BenchmarkJob]:
    """The baselines first (the MPC's days are the longest single jobs; ``plant``: then
    :data:`PLANT_BASELINE_CONTROLLERS`), then entry x env x seed."""
    algorithms, train_envs, seeds = tuple(algorithms), tuple(train_envs), tuple(seeds)
    for field, values in (("algorithms", algorithms), ("train_envs", train_envs), ("seeds", seeds)):
        if not values:
            raise ValueError(f"{field} must not be empty")
    baselines = BASELINE_CONTROLLERS + (PLANT_BASELINE_CONTROLLERS if plant else ())
    return [BenchmarkJob(name) for name in baselines] + [
        BenchmarkJob(algo, env, seed) for algo in algorithms for env in train_envs for seed in seeds]


def job_path(out_dir: str | os.PathLike[str], job: BenchmarkJob) -> Path:
    """``<out_dir>/jobs/<name>.json``."""
    return Path(out_dir) / "jobs" / f"{job.name}.json"


def _weather(climate: str) -> str | None:
    if climate not in CLIMATES:
        raise ValueError(f"climate must be one of {list(CLIMATES)}, got {climate!r}")
    source = CLIMATES[climate]
    if source is not None and source.startswith("pvlib:"):
        import pvlib

        return str(Path(pvlib.__file__).parent / "data" / source.removeprefix("pvlib:"))
    return source


def _truth_kwargs(climate: str, config: BenchmarkConfig) -> dict[str, Any]:
    """The truth's env kwargs in ``climate``: its weather file, or on a plant its log and preset; the price if set."""
    price = {} if config.price is None else {"price": config.price}
    if climate == PLANT_CLIMATE and config.plant is not None:
        return {**{key: value for key, value in config.plant.items() if key != "model_path"}, **price}
    weather = _weather(climate)
    return ({} if weather is None else {"weather": weather}) | price


def _truth(climate: str, config: BenchmarkConfig) -> Any:
    import gymnasium as gym

    return gym.make(env_id("truth", config.env_version), **_truth_kwargs(climate, config))


def _day_rows(env: Any, controller: Any, days: Sequence[str]) -> list[dict[str, float]]:
    """Per day of ``days`` (one run each, :func:`agents.evaluation.run_on_days`): its :data:`KPI_COLUMNS` and
    :data:`OUTSIDE_LOG_SHARE`."""
    from agents.evaluation import run_on_days
    from agents.kpi import kpis, outside_log_shares

    rows = []
    for day, log in zip(days, run_on_days(env, controller, days)):
        values = kpis(log)
        rows.append({"day": str(day), **{kpi: values[kpi] for kpi in KPI_COLUMNS},
                     OUTSIDE_LOG_SHARE: outside_log_shares({"run": [log]})["run"]["share"]})
    return rows


def _scored_rows(job: BenchmarkJob, make_controller: Any, config: BenchmarkConfig) -> list[dict[str, Any]]:
    """Rows of :data:`RESULT_COLUMNS` of ``make_controller(env)`` on the days of every climate that the
    controller runs on (:func:`agents.control.controller_days`)."""
    rows = []
    for climate in config.climates:
        env = _truth(climate, config)
        try:
            controller = make_controller(env)
            days, _ = controller_days(controller, config.days)
            rows += [{"controller": job.controller, "train_env": job.train_env, "seed": job.seed, "climate": climate,
                      **row} for row in _day_rows(env, controller, days)]
        finally:
            env.close()
    return rows


def _logged_replay(config: BenchmarkConfig) -> dict[str, Any]:
    """The ``logged`` job's extras: the days it skipped (the calibration's) and per day it ran the replay's
    T_b MAE against the logged one (:func:`agents.fidelity.logged_replay.replay_agreement`)."""
    from agents.controllers import make_controller
    from agents.fidelity.logged_replay import replay_agreement

    env = _truth(PLANT_CLIMATE, config)
    try:
        controller = make_controller(LOGGED, env, logged_kwargs=_logged_kwargs(config))
        agreement = replay_agreement(env, controller, config.days)
        return {"skipped_days": controller_days(controller, config.days)[1],
                "calibration_excluded_days": list(controller.excluded_days),
                "agreement": agreement.to_dict(orient="records")}
    finally:
        env.close()


def _logged_kwargs(config: BenchmarkConfig) -> dict[str, Any]:
    """``logged``'s constructor arguments on the plant of ``config``: the days its calibration excluded."""
    from surrogates.exclusion import preset_excluded_days

    if config.plant is None:
        raise ValueError(f"controller {LOGGED!r} runs on a plant only: the benchmark has no config.plant")
    return {"excluded_days": preset_excluded_days(config.plant["preset"])}


def _learning_curve(run_dir: Path, job: BenchmarkJob, config: BenchmarkConfig, timesteps: int) -> list[dict[str, Any]]:
    """Rows of :data:`CURVE_COLUMNS`: each checkpoint of ``run_dir`` before the final model on ``config.days``."""
    from agents.rl import load_agent

    checkpoints = sorted((path for path in run_dir.glob("rl_model_*_steps.zip")
                          if int(path.stem.split("_")[2]) < timesteps), key=lambda path: int(path.stem.split("_")[2]))
    env = _truth(config.training_climate, config)
    try:
        rows = []
        for path in checkpoints:
            steps = int(path.stem.split("_")[2])
            rows += [{"controller": job.controller, "train_env": job.train_env, "seed": job.seed, "steps": steps,
                      "day": row["day"], "reward_sum": row["reward_sum"]}
                     for row in _day_rows(env, load_agent(path), config.days)]
        return rows
    finally:
        env.close()


def compute_job(job: BenchmarkJob, shared: Any = None, *, config: BenchmarkConfig,
                out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Run ``job`` (module docstring) and return its result; writes only the agent's training run.

    ``shared`` is unused (the :func:`coolingtower_env.utils.jobs.run_jobs` signature).
    """
    import coolingtower_env  # noqa: F401  (registers the env ids)
    from agents.controllers import make_controller

    began, cpu = time.perf_counter(), time.process_time()
    if job.train_env is None:
        logged_kwargs = _logged_kwargs(config) if job.controller == LOGGED else None
        rows = _scored_rows(job, lambda env: make_controller(job.controller, env, mpc_kwargs=config.mpc_kwargs,
                                                             logged_kwargs=logged_kwargs), config)
        extras = _logged_replay(config) if job.controller == LOGGED else {}
        return {"job": dataclasses.asdict(job), "benchmark_config": config.as_json(), "rows": rows, "curve": [],
                **extras, "train_s": 0.0, "wall_s": time.perf_counter() - began, "cpu_s": time.process_time() - cpu}

    from agents.rl import DEFAULT_HYPERPARAMS, load_agent, train_agent, validation_totals

    algo, residual = entry_algorithm(job.controller)
    timesteps = int(config.timesteps.get(algo, DEFAULT_HYPERPARAMS[algo]["n_timesteps"]))
    runs = Path(out_dir) / "runs" / job.name
    shutil.rmtree(runs, ignore_errors=True)  # a redone job starts clean (not as run _2 of a killed one)
    variability = {} if config.weather_variability is None else {"weather_variability": dict(config.weather_variability)}
    truth_kwargs = _truth_kwargs(config.training_climate, config)
    env_kwargs = {**truth_kwargs, **(dict(config.plant or {}) if job.train_env == "surrogate" else {}), **variability}
    run_dir = train_agent(out=runs, env=job.train_env, env_version=config.env_version, algo=algo, residual=residual,
                          timesteps=timesteps, seed=job.seed, n_envs=config.n_envs.get(algo), env_kwargs=env_kwargs,
                          eval_env_kwargs=truth_kwargs, eval_freq=max(timesteps // config.eval_points, 1),
                          eval_days=config.validation_days, checkpoint_freq=max(timesteps // config.curve_points, 1),
                          progress_bar=False, verbose=0)
    train_s = time.perf_counter() - began
    agent = load_agent(run_dir / "best_model.zip")
    rows = _scored_rows(job, lambda env: agent, config)
    curve = _learning_curve(run_dir, job, config, timesteps)
    env = _truth(config.training_climate, config)
    try:
        curve += [{"controller": job.controller, "train_env": job.train_env, "seed": job.seed, "steps": timesteps,
                   "day": row["day"], "reward_sum": row["reward_sum"]}
                  for row in _day_rows(env, load_agent(run_dir), config.days)]
    finally:
        env.close()
    steps, totals = validation_totals(run_dir)
    best = int(np.argmax(totals))  # EvalCallback's rule: the first of equal means
    selection = {"best_steps": int(steps[best]), "validation_reward": float(totals[best])}
    return {"job": dataclasses.asdict(job), "benchmark_config": config.as_json(), "rows": rows, "curve": curve,
            "selection": selection, "timesteps": timesteps, "hyperparams": DEFAULT_HYPERPARAMS[algo],
            "run_dir": str(run_dir), "train_s": train_s, "wall_s": time.perf_counter() - began,
            "cpu_s": time.process_time() - cpu}


BASELINE_FIELDS = ("days", "climates", "mpc_kwargs", "env_version", "plant", "price")
"""The fields of a :class:`BenchmarkConfig` a baseline's result depends on (the rest concern agents)."""


def _stored_result(path: Path, config: BenchmarkConfig, job: BenchmarkJob) -> dict[str, Any] | None:
    """The stored result of ``job`` if it was computed under ``config`` (a baseline: under the same
    :data:`BASELINE_FIELDS`, so that benchmarks of other agent settings can share its files); ValueError
    for one computed under another config."""
    stored = read_result(path)
    if stored is None:
        return None
    expected, found = config.as_json(), stored.get("benchmark_config")
    if job.train_env is None and isinstance(found, dict):
        expected, found = ({key: value[key] for key in BASELINE_FIELDS if key in value} for value in (expected, found))
    if found != expected:
        raise ValueError(f"{path}: stored with benchmark_config {stored.get('benchmark_config')}, not the current "
                         f"{config.as_json()}; use another out_dir")
    return stored


def _table(results: Iterable[Mapping[str, Any]], key: str, columns: Sequence[str]) -> pd.DataFrame:
    table = pd.DataFrame([row for result in results for row in result[key]], columns=list(columns))
    table["seed"] = table["seed"].astype("Int64")  # empty, not NaN or 0.0, for the baselines
    return table


def run_benchmark(out_dir: str | os.PathLike[str], *, quick: bool = False,
                  algorithms: Iterable[str] | None = None, train_envs: Iterable[str] = TRAIN_ENVS,
                  seeds: Iterable[int] | None = None, workers: int = 2, ray_address: str | None = None,
                  config: BenchmarkConfig | None = None) -> pd.DataFrame:
    """Run the benchmark into ``out_dir`` (resumable, module docstring) and return ``results.csv``'s table.

    Args:
        quick: :data:`QUICK_CONFIG`, entries ppo, dqn and ppo+residual and one seed unless given: the smoke test.
        algorithms, train_envs, seeds: the grid (default the entries of :data:`ENTRIES`, both envs, seeds 0-4).
        workers: parallel jobs (local processes, or the CPUs of ``ray_address="local"``).
        ray_address: run the jobs as Ray tasks: "local", "auto" or a cluster address ("ray://host:10001").
        config: the shared settings; None = :data:`QUICK_CONFIG` or :data:`FULL_CONFIG`.
    """
    config = config if config is not None else (QUICK_CONFIG if quick else FULL_CONFIG)
    if config.plant is not None:
        if tuple(config.climates) != (PLANT_CLIMATE,):
            raise ValueError(f"config.climates must be ({PLANT_CLIMATE!r},) on a plant (config.plant), got "
                             f"{config.climates}")
    else:
        unknown = sorted(set(config.climates) - set(CLIMATES))
        if unknown:
            raise ValueError(f"config.climates must be among {list(CLIMATES)}, got {unknown}")
        if TRAINING_CLIMATE not in config.climates:
            raise ValueError(f"config.climates must include the training climate {TRAINING_CLIMATE!r}")
    clash = sorted({day[:10] for day in config.validation_days} & {day[:10] for day in config.days})
    if clash:
        raise ValueError(f"config.validation_days {clash} are evaluation days (config.days): the best model must be "
                         "chosen on other days than those it is scored on")
    if config.weather_variability is not None:
        make_weather_variability(dict(config.weather_variability))  # a bad field fails here, not in every job
    algorithms = (QUICK_ENTRIES if quick else ENTRIES) if algorithms is None else tuple(algorithms)
    seeds = range(QUICK_SEEDS if quick else DEFAULT_SEEDS) if seeds is None else tuple(seeds)
    jobs = benchmark_jobs(algorithms, train_envs, seeds, plant=config.plant is not None)
    out = Path(out_dir)
    results = {job: _stored_result(job_path(out, job), config, job) for job in jobs}
    todo = [job for job, result in results.items() if result is None]
    computed = run_jobs(functools.partial(compute_job, config=config, out_dir=str(out.resolve())), todo,
                        workers=workers, ray_address=ray_address)
    try:
        store_results(computed, results, functools.partial(job_path, out), out, workers=workers,
                      ray_address=ray_address, label="benchmark", job_wall_s=lambda job, result: result["wall_s"])
    finally:  # the tables of what finished, also when some jobs failed (JobsFailed names them)
        finished = [result for result in results.values() if result is not None]
        table = _table(finished, "rows", RESULT_COLUMNS)
        curves = _table(finished, "curve", CURVE_COLUMNS)
        selection = pd.DataFrame([{**result["job"], **result["selection"], "timesteps": result["timesteps"]}
                                  for result in finished if "selection" in result],
                                 columns=["controller", "train_env", "seed", "best_steps", "validation_reward",
                                          "timesteps"])
        atomic_write({out / "results.csv": lambda temp: table.to_csv(temp, index=False),
                      out / "curves.csv": lambda temp: curves.to_csv(temp, index=False),
                      out / "selection.csv": lambda temp: selection.to_csv(temp, index=False)})
    return table
