"""Checks shared by several test files (not a test module: pytest collects only ``test_*.py``).

- :func:`run_recorded` / :func:`assert_acted_in_range`: a controller's *own* fan powers, taken
  before the env sees them. The env clips out-of-range actions (and logs the clipped power), so
  a range check on the logged ``fan1_kw`` / ``fan2_kw`` could never fail.
- :func:`checker_warnings`: the warnings of Gymnasium's and SB3's env checkers, per checker.
- :func:`actor_parameters` / :func:`assert_ppo_trained`: that a short PPO run really trained.
- :func:`tiny_ensemble`: checkpoints of a few PhyLSTM_WF trained a few Adam steps (an ensemble).
- :func:`load_agent_unpickling_nothing`: ``load_agent`` with every unpickler made to fail.
- :func:`load_script`: a file of scripts/ as a module (scripts/ is not a package).
- :func:`plant_with_excluded_day` / :func:`tiny_plant_surrogate`: a plant's log, its calibration's preset file with
  an excluded day, and a surrogate trained on them in seconds.
- :data:`MERKEL_PACKAGE`: a tower of the third heat-rejection mode, for the tests parametrised over the modes.
- :func:`gapped_plant_log`: the synthetic plant's log of a few days with a gap, for calibrations.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import pickle
import sys
import warnings
from pathlib import Path
from typing import Any

import cloudpickle
import numpy as np
import pandas as pd
import pvlib
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from agents.baselines import Controller, control_spec
from agents.evaluation import run_controller
from agents.kpi import EpisodeLog
from coolingtower_env.data.format import save_dataset
from coolingtower_env.data.generate import generate_dataset
from coolingtower_env.tower.presets import PRESETS, save_preset
from surrogates import save
from surrogates.exclusion import EXCLUDED_FILE, record
from surrogates.training import TrainingConfig, fit

TINY_TRAINING = TrainingConfig(adam_iterations=4, lbfgs_max_evaluations=2, batch_windows=4, lbfgs_windows=4,
                               segment_minutes=8, progress=False)
"""A training budget of a fraction of a second: enough to give members that differ."""

ACTION_SPACE_ADVICE = "symmetric and normalized"
"""The one warning both checkers give (README): the action is in kW, not [-1, 1]."""


class _Recorder:
    """A controller that passes ``act`` through and keeps every fan-power vector [kW] it returned."""

    def __init__(self, controller: Controller) -> None:
        self.controller = controller
        self.actions: list[np.ndarray] = []

    def reset(self) -> None:
        self.controller.reset()

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        action = np.asarray(self.controller.act(obs, info), dtype=np.float64)
        self.actions.append(action.copy())
        return action


def run_recorded(env: Any, controller: Controller, **kwargs: Any) -> tuple[EpisodeLog, np.ndarray]:
    """:func:`~agents.evaluation.run_controller` plus the controller's own actions, shape (steps, n_fans) [kW]."""
    recorder = _Recorder(controller)
    log = run_controller(env, recorder, **kwargs)
    return log, np.array(recorder.actions)


def assert_acted_in_range(env: Any, log: EpisodeLog, actions: np.ndarray, name: str = "") -> None:
    """The controller asked for fan powers inside [0, P_max], and the env applied exactly those.

    On a Box env the logged powers are the asked ones in float32 (so nothing was clipped); on a
    MultiDiscrete env they are the level nearest to each asked power.
    """
    spec = control_spec(env)
    assert actions.shape == (len(log), spec.n_fans), name
    assert np.all((actions >= 0.0) & (actions <= spec.fan_power_max_kw)), (name, actions.min(), actions.max())
    applied = np.column_stack([log.column("fan1_kw"), log.column("fan2_kw")])
    if spec.discrete_levels_kw is None:
        expected = actions.astype(np.float32)
    else:
        levels = np.asarray(spec.discrete_levels_kw)
        expected = levels[np.abs(actions[..., None] - levels).argmin(axis=-1)]
    np.testing.assert_array_equal(applied, expected, err_msg=name)


def checker_warnings(make_env) -> dict[str, list[str]]:
    """The warning messages of each env checker on a fresh ``make_env()`` (unwrapped), by checker.

    The env is made outside the record: ``gym.make`` of a ``-v0`` id warns that a ``-v1`` exists, which
    is Gymnasium's, not a checker's."""
    messages = {}
    for checker, run in (("gymnasium", lambda env: gym_check_env(env, skip_render_check=False)),
                         ("sb3", sb3_check_env)):
        env = make_env().unwrapped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.simplefilter("ignore", ResourceWarning)  # files other tests left to the garbage collector
            run(env)
        messages[checker] = [str(warning.message) for warning in caught]
    return messages


def actor_parameters(model: Any) -> dict[str, torch.Tensor]:
    """A copy of the policy (actor) parameters of an SB3 PPO model: its policy net, action head, log-std."""
    return {name: value.detach().clone() for name, value in model.policy.named_parameters()
            if name.startswith(("mlp_extractor.policy_net", "action_net", "log_std"))}


def assert_ppo_trained(model: Any, initial_actor: dict[str, torch.Tensor], timesteps: int) -> None:
    """``model.learn(timesteps)`` ran: it took the steps, its last rollout holds finite negative costs
    (the "cost" reward), and gradient steps moved the actor away from its initial parameters."""
    assert model.num_timesteps == timesteps
    rewards = model.rollout_buffer.rewards
    assert np.all(np.isfinite(rewards)) and np.all(rewards < 0.0), (rewards.min(), rewards.max())
    after = actor_parameters(model)
    assert set(after) == set(initial_actor) and after
    assert any(not torch.equal(after[name], initial_actor[name]) for name in after), "PPO never updated its policy"


def tiny_ensemble(out_dir: Path, members: int = 3):
    """(training frame, checkpoint paths): ``members`` PhyLSTM_WF trained with :data:`TINY_TRAINING` on one
    day of April, seeds 0, 1, ... (weight init and window order)."""
    frame = generate_dataset(schedule="rich", days=1, seed=3, start="2017-04-01")
    paths = []
    for seed in range(members):
        model, _ = fit("PhyLSTM_WF", frame, config=dataclasses.replace(TINY_TRAINING, seed=seed))
        paths.append(save(model, Path(out_dir) / f"member{seed}.safetensors"))
    return frame, paths


MERKEL_PACKAGE = PRESETS["package"].replace(name="package_merkel", heat_rejection="merkel")
"""The "package" tower with the Merkel fill in place of Braun's e-NTU (the same c and n)."""
MERKEL_PLANT = PRESETS["synthetic_plant"].replace(name="synthetic_plant_merkel", heat_rejection="merkel")
"""The synthetic plant's tower with the Merkel fill (the same c and n)."""
SAND_POINT = Path(pvlib.__file__).parent / "data" / "703165TY.csv"
"""The TMY3 file of Seattle Sand Point that ships with pvlib: the calibration tests' weather."""


def gapped_plant_log(truth: Any, days: float, gap_from_day: float, seed: int = 5,
                     noise_std_k: float = 0.05) -> pd.DataFrame:
    """A plant of tower ``truth`` (rich fans, chiller load, Sand Point, from 2017-06-01) with the minutes of one
    tenth of a day removed from ``gap_from_day`` on: segments 0 and 1 (the held-out one)."""
    frame = generate_dataset(schedule="rich", days=days, seed=seed, preset=truth, start="2017-06-01",
                             noise_std_k=noise_std_k, load_profile="chiller", weather=SAND_POINT)
    minutes = np.arange(len(frame))
    keep = (minutes < gap_from_day * 1440) | (minutes >= (gap_from_day + 0.1) * 1440)
    cut = frame[keep].reset_index(drop=True).assign(segment=(minutes[keep] >= gap_from_day * 1440).astype(np.int64))
    cut.attrs["metadata"] = frame.attrs["metadata"]
    return cut


PLANT_PRESET = PRESETS["paper"].replace(name="plant", basin_volume_m3=600.0, fan_power_max_kw=200.0,
                                        fan_levels_kw=(0.0, 50.0, 100.0, 150.0, 200.0))
"""The tower of the tests' plant logs: not the paper's (a smaller basin, 200 kW fans)."""
PLANT_SPANS = ((0, 4 * 1440 + 100), (4 * 1440 + 400, 8 * 1440))
"""Two segments from 2017-05-01: the first covers 4 whole days, the last (held out) 3."""
TINY_SURROGATE_ARGS = ["--adam-iterations", "3", "--lbfgs-evaluations", "2", "--batch-windows", "8", "--lbfgs-windows",
                       "8", "--segment-minutes", "10", "--no-progress"]
"""train-surrogate's options of a surrogate trained in seconds (for the plumbing, not the fit)."""

LOG_SPANS = ((0, 2600), (2900, 4700), (4900, 7200))
"""Rows [start, stop) of a 5-day simulation that :func:`plant_log` keeps as its three segments (gaps of 5 h and
3 h 20 min); the last (2300 minutes) holds three 24-h runs of the held-out protocol."""


def moving_load_w(n_minutes: int) -> np.ndarray:
    """A process heat that moves with the hour [W]: 32 MW +- 7 MW, one sine period per day."""
    return 32e6 + 7e6 * np.sin(2.0 * np.pi * np.arange(n_minutes) / 1440.0)


def plant_log(spans=LOG_SPANS, *, seed: int = 11, preset: Any = "paper", start: str = "2017-05-01"):
    """(log, simulation, kept rows): a tiny measured log with holes, as ``import-log`` would write one.

    The truth (``generate_dataset``, rich schedule, 0.05 K noise, :func:`moving_load_w`) is cut to
    the row ``spans`` of the simulation, numbered as segments 0, 1, ...; the measured T_b is in both
    T_b columns and the metadata has no preset, schedule, seed or weather file (the weather is in the rows).
    """
    simulation = generate_dataset(schedule="rich", days=spans[-1][1] / 1440, seed=seed, preset=preset, start=start,
                                  process_heat_w=moving_load_w(spans[-1][1]))
    kept = np.concatenate([np.arange(first, stop) for first, stop in spans])
    log = simulation.iloc[kept].reset_index(drop=True)
    log["segment"] = np.repeat(np.arange(len(spans)), [stop - first for first, stop in spans])
    log["basin_temp_c"] = log["basin_temp_noisy_c"]
    keys = ("dt_s", "row_convention", "units", "coolingtower_version")
    log.attrs["metadata"] = {**{key: simulation.attrs["metadata"][key] for key in keys}, "source": "plant_log",
                             "segments": [{"segment": i, "minutes": stop - first} for i, (first, stop) in enumerate(spans)]}
    return log, simulation, kept


def plant_with_excluded_day(directory: Path, day: str, spans=PLANT_SPANS) -> tuple[Path, Path]:
    """(a plant's log file: :func:`plant_log` of ``spans`` on :data:`PLANT_PRESET`; a calibration's preset.json whose
    excluded_days.json beside it names the whole ``day``, as ``calibrate --exclude`` writes it) under ``directory``."""
    log, _, _ = plant_log(spans, preset=PLANT_PRESET)
    data = save_dataset(log, directory / "plant.parquet")
    preset = save_preset(PLANT_PRESET, directory / "calibration" / "preset.json")
    first = pd.Timestamp(day)
    (directory / "calibration" / EXCLUDED_FILE).write_text(json.dumps(record(
        [{"from": first, "to": first + pd.Timedelta(days=1), "why": "test"}], None)))
    return data, preset


def tiny_plant_surrogate(data: Path, preset: Path, out: Path) -> Path:
    """The checkpoint of a PhyLSTM_WF on weather_load trained on the log ``data`` with ``preset`` at
    :data:`TINY_SURROGATE_ARGS` (``train-surrogate`` in-process)."""
    from coolingtower.cli import main

    assert main(["train-surrogate", "--model", "phylstm_wf", "--data", str(data), "--preset", str(preset),
                 "--inputs", "weather_load", *TINY_SURROGATE_ARGS, "--out", str(out)]) == 0
    return out / "model.safetensors"


def load_agent_unpickling_nothing(path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    """:func:`agents.rl.load_agent` of ``path`` while pickle's and cloudpickle's loaders raise.

    It loads once unguarded first: numba loads its caches with pickle on first use, so that the guarded
    load meets only what load_agent itself would unpickle.
    """
    from agents.rl import load_agent

    load_agent(path)

    def refuse(*args, **kwargs):
        raise AssertionError("load_agent unpickled something")

    with monkeypatch.context() as patch:
        for module, name in ((pickle, "load"), (pickle, "loads"), (cloudpickle, "loads")):
            patch.setattr(module, name, refuse)
        return load_agent(path)


def load_script(name: str):
    """``scripts/<name>.py`` as a module, without running its ``main``."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def tell_pid_and_sleep(pid_file: str, shared: object) -> dict:
    """A job function for the job runner's tests: writes its process id to ``pid_file``, then sleeps two minutes."""
    import os
    import time

    Path(pid_file).write_text(str(os.getpid()), encoding="utf-8")
    time.sleep(120.0)
    return {}
