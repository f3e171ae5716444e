"""CoolingTowerSurrogate-v0: the truth's env with T_b advanced by a trained PhyLSTM_WF.

The env classes are the truth's (:class:`coolingtower_env.cooling_tower.CoolingTowerEnv` and its
vector twin) with one thing replaced, the plant: :class:`SurrogatePlant` holds the LSTM state of
every tower and advances it minute by minute with the control interval's fans held. Spaces,
``observation_names``, rewards, prices, weather, info keys, episode rules and the start-state rule
all come from the shared :class:`~coolingtower_env.task.TowerTask`, so code written for
CoolingTower-v0 runs unchanged here.

Start state: T_b0 is the truth's (steady state Q_t = Q_p of the start minute's weather at
P_max / 2 per fan, or ``options["basin_temp_c"]``), and the model's K = 60 minute history is that
state held: the 60 minutes before the start with both fans at P_max / 2 and T_b = T_b0 at the end
of every minute. Truth and surrogate therefore start from the same observation for the same seed
and start (RoC at reset is the truth's rate at that state, as in the truth env).

Per control step, from the predicted minute ends T_1..T_n (n = 15) and the step's start T_0:
T_b = T_n; mean Q_t = Q_p - C (T_n - T_0) / interval (the basin balance, exact for the predicted
path); mean air flow from the preset's fan law with the minute's weather (known physics, not
learned); the K·s integrals by the trapezoid rule over the minute grid; dT_b/dt at the end =
(T_n - T_{n-1}) / 60 s. The truth integrates RK4 at 60 s with the same bookkeeping.

Trust: actions outside the fan range seen in the model's training data are applied, but flagged
with ``info["outside_training_range"]``. A checkpoint whose preset, input set or action range does
not fit the env is refused (ValueError naming both sides).

Everything per tower runs in one compiled kernel (``prange`` over towers, float64), so a vector
env of N towers gives the same bits as N single envs, and one call advances all of them.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Any

import numba
import numpy as np

from coolingtower_env import physics
from coolingtower_env.cooling_tower import CoolingTowerEnv, CoolingTowerVectorEnv
from coolingtower_env.presets import P_THERMAL_MASS
from coolingtower_env.task import TowerTask
from surrogates.checkpoint import load
from surrogates.features import weather_features
from surrogates.lstm_kernel import kernel_scales, kernel_weights, lstm_minute
from surrogates.models import RecurrentSurrogate

__all__ = ["BUNDLED_CHECKPOINT", "CoolingTowerSurrogateEnv", "CoolingTowerSurrogateVectorEnv", "SurrogatePlant",
           "bundled_checkpoint_path", "load_env_model"]

BUNDLED_CHECKPOINT = "phylstm_wf_weather_rich.safetensors"
"""File name of the default PhyLSTM_WF inside ``surrogates/checkpoints`` (README: how it was made)."""


def bundled_checkpoint_path() -> Path:
    """Path of the bundled default checkpoint shipped inside the package."""
    return Path(str(resources.files("surrogates") / "checkpoints" / BUNDLED_CHECKPOINT))


def load_env_model(model_path: str | os.PathLike[str] | None, task: TowerTask,
                   input_set: str = "weather") -> RecurrentSurrogate:
    """Load a checkpoint for a surrogate env on ``task``, refusing one that does not fit it.

    The model must be recurrent (it is stepped minute by minute), trained for the task's preset
    (same physical constants, hence the same action range) and on ``input_set``.
    """
    path = bundled_checkpoint_path() if model_path is None else Path(model_path)
    model = load(path)
    if not isinstance(model, RecurrentSurrogate):
        raise ValueError(f"{path}: a surrogate env needs a recurrent model (PhyLSTM_WF, PhyLSTM_WOF or LSTM), "
                         f"got {type(model).__name__}")
    # a preset of the same name with another fan range would otherwise be refused as
    # "preset 'paper' ... other constants", which does not say what differs
    if model.preset.name == task.preset.name and model.preset.fan_power_max_kw != task.preset.fan_power_max_kw:
        raise ValueError(f"{path}: the model's action range is 0-{model.preset.fan_power_max_kw:g} kW per fan, "
                         f"the env's is 0-{task.preset.fan_power_max_kw:g} kW")
    if model.preset != task.preset:
        raise ValueError(f"{path}: the model was trained on preset {model.preset.name!r}, the env uses "
                         f"preset {task.preset.name!r} with other constants; train a model for this preset")
    if model.input_set != input_set:
        raise ValueError(f"{path}: the model uses input set {model.input_set!r}, the env is configured for "
                         f"input_set={input_set!r}")
    return model


def _warm_up_batch(state: np.ndarray, features: np.ndarray, temp_c: np.ndarray, weights: tuple, feedback: bool,
                   sigmoid: bool, scales: np.ndarray) -> None:
    """Run each tower's LSTM from a zero state over its history, feeding back the held T_b."""
    for b in numba.prange(state.shape[0]):
        state[b] = 0.0
        gates = np.empty(state.shape[2] * 4)
        for k in range(features.shape[1]):
            lstm_minute(features[b, k], temp_c[b], state[b], gates, weights, feedback, sigmoid, scales)


def _advance_batch(state: np.ndarray, basin_temp_c: np.ndarray, features: np.ndarray, weights: tuple,
                   feedback: bool, sigmoid: bool, scales: np.ndarray, fan_w: np.ndarray, air_table: np.ndarray,
                   minute: np.ndarray, params: np.ndarray, process_heat_w: float, reference_temp_c: float,
                   band_low_c: float, band_high_c: float, out: np.ndarray) -> None:
    """One control interval per tower in free run; ``out[b]`` as physics.advance_control_step's six."""
    n_minutes = features.shape[1]
    n_weather = air_table.shape[0]
    for b in numba.prange(state.shape[0]):
        gates = np.empty(state.shape[2] * 4)
        fans = physics.fan_term(fan_w[b, 0], fan_w[b, 1], params)
        temp0 = basin_temp_c[b]
        prev = temp0
        last_prev = temp0
        flow_sum = 0.0
        excess_ks = 0.0
        violation_ks = 0.0
        excess_prev, violation_prev = physics.band_terms(prev, reference_temp_c, band_low_c, band_high_c)
        for k in range(n_minutes):
            flow_sum += physics.dry_air_flow_kg_s(fans, air_table[(minute[b] + k) % n_weather, 0], params)
            last_prev = prev
            prev = lstm_minute(features[b, k], prev, state[b], gates, weights, feedback, sigmoid, scales)
            excess, violation = physics.band_terms(prev, reference_temp_c, band_low_c, band_high_c)
            excess_ks += 30.0 * (excess_prev + excess)
            violation_ks += 30.0 * (violation_prev + violation)
            excess_prev = excess
            violation_prev = violation
        interval_s = 60.0 * n_minutes
        out[b, 0] = prev
        out[b, 1] = process_heat_w - params[P_THERMAL_MASS] * (prev - temp0) / interval_s
        out[b, 2] = flow_sum / n_minutes
        out[b, 3] = excess_ks
        out[b, 4] = violation_ks
        out[b, 5] = (prev - last_prev) / 60.0


PARALLEL_MIN_TOWERS = 64
"""From this many towers on the kernels run threaded; below, thread start-up costs more than it
saves (and a loaded machine makes it worse). Both builds run the same per-tower code, same bits."""
_KERNELS = {parallel: tuple(numba.njit(cache=True, nogil=True, parallel=parallel)(function)
                            for function in (_warm_up_batch, _advance_batch))
            for parallel in (False, True)}


class SurrogatePlant:
    """The LSTM states of ``num_envs`` towers and their minute-by-minute advance.

    Args:
        model: a recurrent surrogate (its preset must be the task's, see :func:`load_env_model`).
        task: the env's task (weather, preset, control interval).
        num_envs: number of towers.
    """

    def __init__(self, model: RecurrentSurrogate, task: TowerTask, num_envs: int) -> None:
        if task.physics_dt_s != 60.0:
            raise ValueError(f"the surrogate steps minute by minute: physics_dt_s must be 60, got {task.physics_dt_s}")
        self.model = model
        self.task = task
        self.weights = kernel_weights(model)
        self.scales = kernel_scales(model)
        self.sigmoid = model.activation == "sigmoid"
        self.state = np.zeros((num_envs, 4, model.hidden_units))
        self.feature_mean = np.asarray(model.normalization.feature_mean)
        self.feature_std = np.asarray(model.normalization.feature_std)
        self.out = np.empty((num_envs, 6))
        fan_range = model.training_info.get("data", {}).get("fan_power_range_kw")
        self.trained_fan_range_kw = (0.0, model.preset.fan_power_max_kw) if fan_range is None else tuple(fan_range)

    def _features(self, fan_kw: np.ndarray, first_minute: np.ndarray, n_minutes: int) -> np.ndarray:
        """z-scored inputs of ``n_minutes`` minutes from ``first_minute`` per tower, fans held."""
        minutes = first_minute[:, None] + np.arange(n_minutes)
        fans = np.broadcast_to(fan_kw[:, None, :], (len(first_minute), n_minutes, 2))
        features = weather_features(fans, self.task.weather, minutes, self.model.input_set)
        return np.ascontiguousarray((features - self.feature_mean) / self.feature_std)

    def start(self, index: np.ndarray, minute: np.ndarray, basin_temp_c: np.ndarray) -> None:
        """Warm up towers ``index`` on the documented steady history ending at ``minute``."""
        history = self.model.history_minutes
        mid_kw = np.full((len(index), 2), 0.5 * self.task.preset.fan_power_max_kw)
        features = self._features(mid_kw, np.asarray(minute, dtype=np.int64) - history, history)
        state = np.zeros((len(index), 4, self.model.hidden_units))
        _KERNELS[len(index) >= PARALLEL_MIN_TOWERS][0](state, features, np.asarray(basin_temp_c, dtype=np.float64), self.weights,
                       self.model.feedback, self.sigmoid, self.scales)
        self.state[index] = state

    def advance(self, basin_temp_c: np.ndarray, fan_kw: np.ndarray, minute: np.ndarray) -> tuple[np.ndarray, ...]:
        """One control interval for all towers: six arrays as the truth's advance_control_step_batch."""
        task = self.task
        features = self._features(fan_kw, minute, task.control_minutes)
        _KERNELS[len(minute) >= PARALLEL_MIN_TOWERS][1](self.state, np.asarray(basin_temp_c, dtype=np.float64), features, self.weights,
                       self.model.feedback, self.sigmoid, self.scales, np.ascontiguousarray(fan_kw * 1000.0),
                       task.air_table, np.asarray(minute, dtype=np.int64), task.params, task.process_heat_w,
                       task.preset.basin_temp_min_c, task.preset.basin_temp_min_c, task.preset.basin_temp_max_c,
                       self.out)
        return tuple(self.out[:, j].copy() for j in range(6))

    def outside_training_range(self, fan_kw: np.ndarray) -> np.ndarray:
        """Per tower: is any fan power outside the range the model saw in training?"""
        low, high = self.trained_fan_range_kw
        return np.any((fan_kw < low - 1e-9) | (fan_kw > high + 1e-9), axis=-1)


class CoolingTowerSurrogateEnv(CoolingTowerEnv):
    """CoolingTower-v0 with the basin temperature predicted by a trained PhyLSTM_WF.

    Spaces, observation table (index, name, unit, range), reward, starting state and episode end
    are exactly those of :class:`coolingtower_env.cooling_tower.CoolingTowerEnv`; the start
    history of the model and the per-step bookkeeping are in this module's docstring.
    ``info["outside_training_range"]`` flags actions the model was not trained on.

    Args:
        model_path: a checkpoint from ``coolingtower train-surrogate``; None = the bundled PhyLSTM_WF.
        input_set: the input set the env expects of the model ("weather": weather-aware).
        render_mode, **task_kwargs: as CoolingTower-v0 (``preset``, ``weather``, ``price``, ...).
    """

    def __init__(self, render_mode: str | None = None, model_path: str | os.PathLike[str] | None = None,
                 input_set: str = "weather", **task_kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **task_kwargs)
        self.model = load_env_model(model_path, self.task, input_set)
        self.plant = SurrogatePlant(self.model, self.task, 1)

    def _start_plant(self, minute: int, basin_temp_c: float) -> None:
        self.plant.start(np.array([0]), np.array([minute]), np.array([basin_temp_c]))

    def _advance_plant(self, fan_kw: np.ndarray) -> tuple[float, ...]:
        results = self.plant.advance(np.array([self._basin_temp_c]), fan_kw[None, :], np.array([self._minute]))
        return tuple(float(value[0]) for value in results)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["outside_training_range"] = bool(self.plant.outside_training_range(info["fan_power_kw"][None, :])[0])
        return obs, reward, terminated, truncated, info


class CoolingTowerSurrogateVectorEnv(CoolingTowerVectorEnv):
    """``num_envs`` surrogate towers advanced by one compiled call per control step.

    Sub-env i seeded with ``seed + i`` reproduces :class:`CoolingTowerSurrogateEnv` seeded with
    ``seed + i`` bit for bit (same kernel per tower). Autoreset modes (default NEXT_STEP,
    Gymnasium's, so that its vector wrappers apply; SAME_STEP for SB3) and infos are the truth's
    vector env's (:class:`~coolingtower_env.cooling_tower.CoolingTowerVectorEnv`), plus
    ``outside_training_range``.

    Args:
        num_envs: number of towers.
        model_path, input_set: as :class:`CoolingTowerSurrogateEnv`.
        **kwargs: ``autoreset_mode`` and the task's kwargs, as the truth's vector env.
    """

    def __init__(self, num_envs: int = 1, model_path: str | os.PathLike[str] | None = None,
                 input_set: str = "weather", **kwargs: Any) -> None:
        super().__init__(num_envs=num_envs, **kwargs)
        self.model = load_env_model(model_path, self.task, input_set)
        self.plant = SurrogatePlant(self.model, self.task, self.num_envs)

    def _start_plants(self, index: np.ndarray, minute: np.ndarray, basin_temp_c: np.ndarray) -> None:
        self.plant.start(index, minute, basin_temp_c)

    def _advance_plants(self, fan_kw: np.ndarray) -> tuple[np.ndarray, ...]:
        return self.plant.advance(self._basin_temp_c, fan_kw, self._minute)

    def _plant_infos(self, fan_kw: np.ndarray) -> dict[str, np.ndarray]:
        return {"outside_training_range": self.plant.outside_training_range(fan_kw)}
