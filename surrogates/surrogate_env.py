"""CoolingTowerSurrogate-v0: the truth's env with T_b advanced by a trained PhyLSTM_WF.

The env classes are the truth's (:class:`coolingtower_env.envs.cooling_tower.CoolingTowerEnv` and its
vector twin) with one thing replaced, the plant: :class:`SurrogatePlant` holds the LSTM state of
every tower and advances it minute by minute with the control interval's fans held. Spaces,
``observation_names``, rewards, prices, weather, info keys, episode rules and the start-state rule
all come from the shared :class:`~coolingtower_env.envs.task.TowerTask`, so code written for
CoolingTower-v0 runs unchanged here.

Start state: T_b0 is the truth's (steady state Q_t = Q_p of the start minute's weather at
P_max / 2 per fan, or ``options["basin_temp_c"]``), and the model's K = 60 minute history is that
state held: the 60 minutes before the start with both fans at P_max / 2 and T_b = T_b0 at the end
of every minute. Truth and surrogate therefore start from the same observation for the same seed
and start (RoC at reset is the truth's rate at that state, as in the truth env).

Per control step, from the predicted minute ends T_1..T_n (n = 15; an ensemble's: the members'
mean) and the step's start T_0:
T_b = T_n; mean Q_t = Q_p - C (T_n - T_0) / interval (the basin balance, exact for the predicted
path; Q_p the heat the water takes, the preset's load meter applied as the truth's physics does: the
reward and the reported mean Q_p are the load as given, in both envs); mean air flow from the preset's fan law with the minute's weather (known physics, not
learned); the K·s integrals by the trapezoid rule over the minute grid; dT_b/dt at the end =
(T_n - T_{n-1}) / 60 s. The truth integrates RK4 at 60 s with the same bookkeeping.

Trust: actions, weather and T_b outside the ranges of the model's training data are applied, but
flagged in ``info`` (``outside_training_range`` and one flag per quantity), and an ensemble of
models (``model_path=[...]``) reports the spread of its members' T_b (``surrogate_spread_k``);
keys and meaning in :class:`CoolingTowerSurrogateEnv`. A checkpoint whose preset, input set or
action range does not fit the env is refused (ValueError naming both sides).

Everything per tower runs in one compiled kernel (float64, ``prange`` over blocks of towers whose
LSTM arithmetic is vectorised across the towers, :mod:`surrogates.lstm_kernel`), so a vector env
of N towers gives the same bits as N single envs, and one call advances all of them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numba
import numpy as np

from coolingtower_env.data.columns import PROCESS_HEAT_COLUMN
from coolingtower_env.tower import physics
from coolingtower_env.envs.cooling_tower import CoolingTowerEnv, CoolingTowerVectorEnv
from coolingtower_env.tower.presets import P_THERMAL_MASS
from coolingtower_env.plant.support import RANGE_MARGIN, flag_bounds
from coolingtower_env.envs.task import EPISODE_HISTORY_MINUTES, EpisodeWeather, PlantStep, TowerTask
from surrogates.checkpoint import load
from surrogates.features import INPUT_SETS, cached_weather_columns, column_features, weather_columns
from surrogates.lstm_kernel import block_towers, free_run_block, kernel_scales, kernel_weights, n_blocks
from surrogates.models import RecurrentSurrogate

__all__ = ["BUNDLED_CHECKPOINT", "RANGE_MARGIN", "TRUST_RANGES", "CoolingTowerSurrogateEnv",
           "CoolingTowerSurrogateVectorEnv", "SurrogatePlant", "bundled_checkpoint_path", "flag_bounds", "load_env_model",
           "load_env_models", "training_ranges"]

BUNDLED_CHECKPOINT = "phylstm_wf_weather_rich.safetensors"
"""File name of the default PhyLSTM_WF inside ``surrogates/checkpoints`` (README: how it was made)."""


ModelPath = str | os.PathLike[str]
"""A checkpoint file; ``model_path`` is one, a sequence of them (an ensemble) or None (the bundled one)."""


def bundled_checkpoint_path() -> Path:
    """Path of the bundled default checkpoint shipped inside the package."""
    return Path(str(resources.files("surrogates") / "checkpoints" / BUNDLED_CHECKPOINT))


ENV_INPUT_SETS = ("weather", "weather_load")
"""The input sets a surrogate env can drive: the weather-aware ones (the env has their features every minute)."""


def load_env_model(model_path: ModelPath | None, task: TowerTask,
                   input_set: str | None = None) -> RecurrentSurrogate:
    """Load a checkpoint for a surrogate env on ``task``, refusing one that does not fit it.

    The model must be recurrent (it is stepped minute by minute), trained for the task's preset
    (same physical constants, hence the same action range), on ``input_set`` (None: any of
    :data:`ENV_INPUT_SETS`), and, when the task's process heat moves, on an input set with Q_p.
    """
    path = bundled_checkpoint_path() if model_path is None else Path(model_path)
    model = load(path)
    if not isinstance(model, RecurrentSurrogate) or getattr(model, "physics_in_step", False):
        # the env's compiled kernel steps the LSTM alone: a Hybrid's white-box step is not in it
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
    if (model.input_set not in ENV_INPUT_SETS) if input_set is None else (model.input_set != input_set):
        wanted = f"one of {list(ENV_INPUT_SETS)}" if input_set is None else f"input_set={input_set!r}"
        raise ValueError(f"{path}: the model uses input set {model.input_set!r}, the env is configured for {wanted}")
    if task.process_heat.constant_w is None and PROCESS_HEAT_COLUMN not in INPUT_SETS[model.input_set]:
        raise ValueError(f"{path}: the env's process heat moves ({task.process_heat!r}) but the model's input set "
                         f"{model.input_set!r} has no process heat: it cannot follow the load; train one on "
                         f"input set 'weather_load'")
    return model


TRUST_RANGES = {"fans": "fan_power_range_kw", "basin_temp": "basin_temp_range_c", "dry_bulb": "dry_bulb_range_c",
                "hum_ratio": "hum_ratio_range", "pressure": "pressure_range_pa"}
"""Flagged quantity -> its ``training_info["data"]`` range key (:data:`surrogates.training.TRAINING_RANGE_COLUMNS`);
the step info ``outside_training_range_<quantity>`` flags it."""
_BASIN_TEMP_FLAG = 1
_KERNEL_FLAGS = {"basin_temp": _BASIN_TEMP_FLAG, "dry_bulb": 2, "hum_ratio": 4, "pressure": 8}
"""Bits of the per-tower flags the advance kernel sets (the fans are held per step, checked outside it)."""
_WEATHER_INPUTS = {"dry_bulb": "dry_bulb_c", "hum_ratio": "hum_ratio", "pressure": "pressure_pa"}
"""Flagged weather quantity -> its :class:`~coolingtower_env.inputs.weather.Weather` attribute."""


def _model_paths(model_path: ModelPath | Sequence[ModelPath] | None) -> list[Path]:
    """The checkpoint files of ``model_path``: the bundled one for None, else one or several."""
    if model_path is None:
        return [bundled_checkpoint_path()]
    if isinstance(model_path, (str, os.PathLike)):
        return [Path(model_path)]
    paths = [Path(path) for path in model_path]
    if not paths:
        raise ValueError("model_path must name at least one checkpoint, got an empty sequence")
    return paths


def load_env_models(model_path: ModelPath | Sequence[ModelPath] | None, task: TowerTask,
                    input_set: str | None = None) -> tuple[RecurrentSurrogate, ...]:
    """The members of a surrogate env's ensemble (one model unless ``model_path`` is a sequence).

    Each must pass :func:`load_env_model`; members after the first must also have its kind, hidden
    units, activation and history length (they run in one kernel), else ValueError naming the file.
    """
    paths = _model_paths(model_path)
    models = tuple(load_env_model(path, task, input_set) for path in paths)
    first = models[0]
    for path, model in zip(paths[1:], models[1:]):
        for field in ("hidden_units", "activation", "history_minutes", "input_set"):
            if getattr(model, field) != getattr(first, field):
                raise ValueError(f"{path}: ensemble member has {field}={getattr(model, field)!r}, the first member "
                                 f"({paths[0]}) has {getattr(first, field)!r}")
        if type(model) is not type(first):
            raise ValueError(f"{path}: ensemble member is a {type(model).__name__}, the first member ({paths[0]}) "
                             f"is a {type(first).__name__}")
    return models


def training_ranges(models: Sequence[RecurrentSurrogate]) -> dict[str, tuple[float, float] | None]:
    """Per :data:`TRUST_RANGES` quantity the range every member was trained on (the intersection
    of the members that recorded it), or None where no member's checkpoint records it."""
    ranges: dict[str, tuple[float, float] | None] = {}
    for name, key in TRUST_RANGES.items():
        known = [model.training_info.get("data", {}).get(key) for model in models]
        known = [value for value in known if value is not None]
        ranges[name] = (max(low for low, _ in known), min(high for _, high in known)) if known else None
    return ranges


# the rule of a range's flag is the plant log support's (coolingtower_env.plant.support), shared


@numba.njit(cache=True, nogil=True)
def _member(weights: tuple, m: int) -> tuple:
    """Member ``m``'s kernel weights from the members' stacked weights."""
    w_in, b1, w_rec1, w2, b2, head_w, head_b = weights
    return w_in[m], b1[m], w_rec1[m], w2[m], b2[m], head_w[m], head_b[m]


def _warm_up_batch(state: np.ndarray, features: np.ndarray, temp_c: np.ndarray, weights: tuple, feedback: bool,
                   sigmoid: bool, scales: np.ndarray) -> None:
    """Run each tower's members' LSTMs from a zero state over its history, feeding back the held T_b.

    state (M, 4, U, B); features (M, B, K, F) z-scored per member; scales (M, 3).
    """
    n_members, _, units, n_towers = state.shape
    for block in numba.prange(n_blocks(n_towers)):
        first, lanes = block_towers(block, n_towers)
        held = np.empty((features.shape[2] - 1, lanes))
        held[:] = temp_c[first:first + lanes]
        path = np.empty((features.shape[2], lanes))
        for m in range(n_members):
            block_state = np.zeros((4, units, lanes))
            free_run_block(features[m], first, temp_c[first:first + lanes], held, block_state, _member(weights, m),
                           feedback, sigmoid, scales[m], path)
            state[m, :, :, first:first + lanes] = block_state


def _advance_batch(state: np.ndarray, member_temp_c: np.ndarray, basin_temp_c: np.ndarray, features: np.ndarray,
                   weights: tuple, feedback: bool, sigmoid: bool, scales: np.ndarray, fan_w: np.ndarray,
                   air_table: np.ndarray, minute: np.ndarray, params: np.ndarray, process_heat_w: np.ndarray,
                   reference_temp_c: float, band_low_c: float, band_high_c: float, weather_flags: np.ndarray,
                   basin_range_c: np.ndarray, out: np.ndarray, flags: np.ndarray, spread_k: np.ndarray) -> None:
    """One control interval per tower in free run; ``out[b]`` as physics.advance_control_step's results
    (``process_heat_w`` [W] indexed like ``air_table``, its load sums computed the same way).

    Every member m advances its own T_b (``member_temp_c[b, m]``, fed back to itself); the tower's
    T_b is the members' mean at each minute end. ``flags[b]``: the :data:`_KERNEL_FLAGS` bits of the
    step (``weather_flags`` per weather minute, the mean T_b against ``basin_range_c``);
    ``spread_k[b]``: the members' T_b standard deviation at the step's end (0 for one member).
    """
    n_members, n_minutes = features.shape[0], features.shape[2]
    n_weather = air_table.shape[0]
    n_towers = state.shape[3]
    path_sums = np.zeros((n_towers, n_minutes))  # per tower, the sum over the members of T_b at each minute end
    no_forcing = np.empty((0, 1))
    for block in numba.prange(n_blocks(n_towers)):
        first, lanes = block_towers(block, n_towers)
        path = np.empty((n_minutes, lanes))
        for m in range(n_members):
            block_state = np.ascontiguousarray(state[m, :, :, first:first + lanes])
            free_run_block(features[m], first, np.ascontiguousarray(member_temp_c[first:first + lanes, m]), no_forcing,
                           block_state, _member(weights, m), feedback, sigmoid, scales[m], path)
            state[m, :, :, first:first + lanes] = block_state
            path_sums[first:first + lanes] += path.T
            member_temp_c[first:first + lanes, m] = path[n_minutes - 1]
    for b in numba.prange(n_towers):
        path_sum = path_sums[b]
        fans = physics.fan_term(fan_w[b, 0], fan_w[b, 1], params)
        temp0 = basin_temp_c[b]
        prev = temp0
        last_prev = temp0
        flow_sum = 0.0
        excess_ks = 0.0
        violation_ks = 0.0
        first_load_w = process_heat_w[minute[b] % n_weather]
        first_true_w = physics.true_load_w(first_load_w, params)
        load_deviation_sum = 0.0
        true_deviation_sum = 0.0  # of the heat the water takes (the preset's load meter applied)
        excess_load_deviation = 0.0
        bits = 0
        excess_prev, violation_prev = physics.band_terms(prev, reference_temp_c, band_low_c, band_high_c)
        for k in range(n_minutes):
            weather_minute = (minute[b] + k) % n_weather
            flow_sum += physics.dry_air_flow_kg_s(fans, air_table[weather_minute, 0], params)
            bits |= weather_flags[weather_minute]
            last_prev = prev
            prev = path_sum[k] / n_members
            if prev < basin_range_c[0] or prev > basin_range_c[1]:
                bits |= _BASIN_TEMP_FLAG
            excess, violation = physics.band_terms(prev, reference_temp_c, band_low_c, band_high_c)
            step_excess_ks = 30.0 * (excess_prev + excess)
            excess_ks += step_excess_ks
            violation_ks += 30.0 * (violation_prev + violation)
            load_deviation = process_heat_w[weather_minute] - first_load_w
            load_deviation_sum += load_deviation
            true_deviation_sum += physics.true_load_w(process_heat_w[weather_minute], params) - first_true_w
            excess_load_deviation += step_excess_ks * load_deviation
            excess_prev = excess
            violation_prev = violation
        interval_s = 60.0 * n_minutes
        mean_load_w = first_load_w + load_deviation_sum / n_minutes
        out[b, 0] = prev
        mean_true_w = first_true_w + true_deviation_sum / n_minutes
        out[b, 1] = mean_true_w - params[P_THERMAL_MASS] * (prev - temp0) / interval_s
        out[b, 2] = flow_sum / n_minutes
        out[b, 3] = excess_ks
        out[b, 4] = violation_ks
        out[b, 5] = (prev - last_prev) / 60.0
        out[b, 6] = mean_load_w
        out[b, 7] = excess_load_deviation
        flags[b] = bits
        squares = 0.0
        for m in range(n_members):
            squares += (member_temp_c[b, m] - prev) ** 2
        spread_k[b] = math.sqrt(squares / n_members)


PARALLEL_MIN_TOWERS = 64
"""From this many towers on the kernels run threaded; below, thread start-up costs more than it
saves (and a loaded machine makes it worse). Both builds run the same per-tower code, same bits."""
_KERNELS = {parallel: tuple(numba.njit(cache=True, nogil=True, parallel=parallel)(function)
                            for function in (_warm_up_batch, _advance_batch))
            for parallel in (False, True)}


class SurrogatePlant:
    """The LSTM states of ``num_envs`` towers (one per ensemble member) and their minute-by-minute advance.

    Args:
        models: the ensemble's members, one or more recurrent surrogates with the same architecture
            (see :func:`load_env_models`).
        task: the env's task (weather, preset, control interval).
        num_envs: number of towers.

    Attributes:
        training_ranges: :func:`training_ranges` of the members (None: not recorded, not flagged).
        flag_bounds: per quantity the bounds beyond which a step is flagged (:func:`flag_bounds`).
    """

    def __init__(self, models: Sequence[RecurrentSurrogate], task: TowerTask, num_envs: int) -> None:
        if task.physics_dt_s != 60.0:
            raise ValueError(f"the surrogate steps minute by minute: physics_dt_s must be 60, got {task.physics_dt_s}")
        self.models = tuple(models)
        self.model = self.models[0]
        self.task = task
        members = [kernel_weights(model) for model in self.models]
        self.weights = tuple(np.ascontiguousarray(np.stack(arrays)) for arrays in zip(*members))
        self.scales = np.stack([kernel_scales(model) for model in self.models])
        self.sigmoid = self.model.activation == "sigmoid"
        # towers innermost: the kernel's SIMD lanes
        self.state = np.zeros((len(self.models), 4, self.model.hidden_units, num_envs))
        self.member_temp_c = np.zeros((num_envs, len(self.models)))
        self.feature_mean = np.stack([np.asarray(model.normalization.feature_mean) for model in self.models])
        self.feature_std = np.stack([np.asarray(model.normalization.feature_std) for model in self.models])
        self.out = np.empty((num_envs, physics.N_STEP_RESULTS))
        self.flags = np.zeros(num_envs, dtype=np.int64)
        self.spread_k = np.zeros(num_envs)
        self.training_ranges = training_ranges(self.models)
        self.flag_bounds = {name: flag_bounds(bounds) for name, bounds in self.training_ranges.items()}
        self.basin_range_c = np.array(self.flag_bounds["basin_temp"])
        self.weather_flags = self._weather_flags(task.weather)
        self.columns = {**cached_weather_columns(task.weather), PROCESS_HEAT_COLUMN: task.process_heat_w}
        if task.weather_variability is not None and self.model.history_minutes > EPISODE_HISTORY_MINUTES:
            raise ValueError(f"the model's history ({self.model.history_minutes} min) is longer than an episode "
                             f"window's ({EPISODE_HISTORY_MINUTES} min): weather_variability cannot warm it up")
        # with weather_variability: per tower its episode's window (set_episodes), stacked as the truth's vector env
        self._stacked: tuple[dict[str, np.ndarray], np.ndarray, np.ndarray] | None = None
        self._first_minute = np.zeros(num_envs, dtype=np.int64)

    def _weather_flags(self, weather: Any) -> np.ndarray:
        """Per minute of ``weather``: the :data:`_KERNEL_FLAGS` bits of its inputs outside the training ranges."""
        flags = np.zeros(len(weather), dtype=np.int64)
        for name, attribute in _WEATHER_INPUTS.items():
            low, high = self.flag_bounds[name]
            values = getattr(weather, attribute)
            flags[(values < low) | (values > high)] |= _KERNEL_FLAGS[name]
        return flags

    def set_episodes(self, index: np.ndarray, episodes: Sequence[EpisodeWeather]) -> None:
        """Towers ``index`` run in these perturbed episode windows (the task's ``weather_variability``) from now on."""
        if self._stacked is None:
            towers, window = len(self._first_minute), episodes[0].n_minutes
            self._stacked = ({name: np.empty((towers, window)) for name in self.columns},
                             np.empty((towers, window, 2)), np.empty((towers, window), dtype=np.int64))
        columns, air, flags = self._stacked
        for i, episode in zip(index, episodes):
            episode_columns = {**weather_columns(episode.weather), PROCESS_HEAT_COLUMN: episode.process_heat_w}
            for name, values in episode_columns.items():
                columns[name][i] = values
            air[i], flags[i] = episode.air_table, self._weather_flags(episode.weather)
            self._first_minute[i] = episode.first_minute

    def _tables(self, towers: np.ndarray, minute: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray,
                                                                         np.ndarray, np.ndarray]:
        """(feature columns, inlet-air table, weather flags, rows of ``minute`` (towers x ...) in them): the
        year's, or the stacked episode windows'."""
        if self._stacked is None:
            return self.columns, self.task.air_table, self.weather_flags, minute % len(self.task.weather)
        columns, air, flags = self._stacked
        window = flags.shape[1]
        offset = (towers * window - self._first_minute[towers]).reshape(-1, *([1] * (np.ndim(minute) - 1)))
        return ({name: values.reshape(-1) for name, values in columns.items()}, air.reshape(-1, 2),
                flags.reshape(-1), minute + offset)

    def _features(self, fan_kw: np.ndarray, towers: np.ndarray, first_minute: np.ndarray, n_minutes: int) -> np.ndarray:
        """Per member, z-scored inputs of ``n_minutes`` minutes from ``first_minute`` per tower, fans
        held: shape (members, towers, n_minutes, features)."""
        columns, _, _, rows = self._tables(towers, first_minute[:, None] + np.arange(n_minutes))
        fans = np.broadcast_to(fan_kw[:, None, :], (len(first_minute), n_minutes, 2))
        features = column_features(fans, columns, rows, self.model.input_set)
        return np.ascontiguousarray((features[None] - self.feature_mean[:, None, None])
                                    / self.feature_std[:, None, None])

    def start(self, index: np.ndarray, minute: np.ndarray, basin_temp_c: np.ndarray) -> None:
        """Warm up towers ``index`` on the documented steady history ending at ``minute``."""
        history = self.model.history_minutes
        mid_kw = np.full((len(index), 2), 0.5 * self.task.preset.fan_power_max_kw)
        features = self._features(mid_kw, np.asarray(index), np.asarray(minute, dtype=np.int64) - history, history)
        state = np.zeros((*self.state.shape[:-1], len(index)))
        temp = np.asarray(basin_temp_c, dtype=np.float64)
        _KERNELS[len(index) >= PARALLEL_MIN_TOWERS][0](state, features, temp, self.weights, self.model.feedback,
                                                      self.sigmoid, self.scales)
        self.state[..., index] = state
        self.member_temp_c[index] = temp[:, None]

    def advance(self, basin_temp_c: np.ndarray, fan_kw: np.ndarray, minute: np.ndarray) -> PlantStep:
        """One control interval for all towers, as the truth's advance_control_step_batch (the ensemble
        mean's); the step's flags and spread are kept for :meth:`infos`."""
        task = self.task
        towers = np.arange(len(minute))
        features = self._features(fan_kw, towers, minute, task.control_minutes)
        columns, air_table, weather_flags, rows = self._tables(towers, np.asarray(minute, dtype=np.int64))
        _KERNELS[len(minute) >= PARALLEL_MIN_TOWERS][1](
            self.state, self.member_temp_c, np.asarray(basin_temp_c, dtype=np.float64), features, self.weights,
            self.model.feedback, self.sigmoid, self.scales, np.ascontiguousarray(fan_kw * 1000.0), air_table,
            rows, task.params, columns[PROCESS_HEAT_COLUMN], task.preset.basin_temp_min_c,
            task.preset.basin_temp_min_c, task.preset.basin_temp_max_c, weather_flags, self.basin_range_c,
            self.out, self.flags, self.spread_k)
        return PlantStep(*(self.out[:, j].copy() for j in range(physics.N_STEP_RESULTS)))

    def outside_training_range(self, fan_kw: np.ndarray) -> np.ndarray:
        """Per tower: is any fan power [kW] outside the members' training range (with :data:`RANGE_MARGIN`)?"""
        low, high = self.flag_bounds["fans"]
        return np.any((fan_kw < low) | (fan_kw > high), axis=-1)

    def infos(self, fan_kw: np.ndarray) -> dict[str, np.ndarray]:
        """The trust-signal step infos of the last :meth:`advance` (applied fans ``fan_kw`` [kW]), arrays
        over towers: ``outside_training_range`` (any of the next), ``outside_training_range_<quantity>``
        per :data:`TRUST_RANGES` quantity, and ``surrogate_spread_k`` [K]."""
        each = {"fans": self.outside_training_range(fan_kw),
                **{name: (self.flags & bit) != 0 for name, bit in _KERNEL_FLAGS.items()}}
        return _trust_infos(each, self.spread_k.copy())

    def reset_infos(self, count: int) -> dict[str, np.ndarray]:
        """The keys of :meth:`infos` at a reset of ``count`` towers: no flag (no step was done) and no spread
        (every member starts from the same T_b0)."""
        return _trust_infos({name: np.zeros(count, dtype=bool) for name in TRUST_RANGES}, np.zeros(count))


def _trust_infos(each: dict[str, np.ndarray], spread_k: np.ndarray) -> dict[str, np.ndarray]:
    """The trust-signal infos from the per-quantity flags ``each`` and the members' spread [K]."""
    return {"outside_training_range": np.logical_or.reduce(list(each.values())),
            **{f"outside_training_range_{name}": flag for name, flag in each.items()},
            "surrogate_spread_k": spread_k}


class _TrustInfos:
    """The env hooks that add the plant's trust signal to every info, at steps and at resets."""

    plant: SurrogatePlant

    def _plant_infos(self, fan_kw: np.ndarray) -> dict[str, np.ndarray]:
        return self.plant.infos(fan_kw)

    def _plant_reset_infos(self, count: int) -> dict[str, np.ndarray]:
        return self.plant.reset_infos(count)


class CoolingTowerSurrogateEnv(_TrustInfos, CoolingTowerEnv):
    """CoolingTower-v0 with the basin temperature predicted by a trained PhyLSTM_WF (or an ensemble).

    Spaces, observation table (index, name, unit, range), reward, starting state and episode end
    are exactly those of :class:`coolingtower_env.envs.cooling_tower.CoolingTowerEnv`; the start
    history of the model and the per-step bookkeeping are in this module's docstring.

    ## Trust signal (``info``, besides the truth's keys; at reset every flag False and the spread 0)
    - ``outside_training_range`` (bool): any of the five flags below.
    - ``outside_training_range_fans`` (bool): a fan power of the action is outside the training
      data's fan range.
    - ``outside_training_range_basin_temp`` (bool): the env's T_b at the end of some minute of the
      step is outside the measured T_b range of the training data.
    - ``outside_training_range_dry_bulb``, ``outside_training_range_hum_ratio``,
      ``outside_training_range_pressure`` (bool): that weather input of some minute of the step
      is outside the training data's range.
    - ``surrogate_spread_k`` (float, K): the population standard deviation of the ensemble
      members' T_b at the step's end; 0.0 with a single model (no ensemble, hence no spread
      information: 0.0 rather than NaN keeps infos comparable, as Gymnasium's env checker needs).

    Ranges come from the checkpoint (``training_info["data"]``, see
    :data:`surrogates.training.TRAINING_RANGE_COLUMNS`; ``env.unwrapped.plant.training_ranges``);
    a value is outside beyond a margin of 0.1 % of the range's width (:data:`RANGE_MARGIN`).
    A range the checkpoint does not record is never flagged: checkpoints written before the T_b
    and weather ranges were recorded flag only the fans. The bundled checkpoint records all five
    (its 360 training days of 2017). With an ensemble a range is the intersection of the members'.

    ## Ensemble
    ``model_path=[p1, p2, ...]``: each member runs its own free run from the shared start state
    (its own T_b fed back to it), and the env's T_b is the members' mean at every minute end, from
    which the step's bookkeeping follows. Members must fit the env (preset, input set, action range)
    and each other (kind, hidden units, activation, history), else ValueError naming the file.

    Args:
        model_path: a checkpoint from ``coolingtower train-surrogate``, a sequence of them (an
            ensemble) or None = the bundled PhyLSTM_WF.
        input_set: the input set the env expects of the model; None (default) takes the model's if the
            env can drive it (:data:`ENV_INPUT_SETS`: "weather", or "weather_load", which also reads the
            process heat and is needed when ``process_heat`` moves).
        render_mode, **task_kwargs: as CoolingTower-v0 (``preset``, ``weather``, ``price``, ...).
    """

    def __init__(self, render_mode: str | None = None, model_path: ModelPath | Sequence[ModelPath] | None = None,
                 input_set: str | None = None, **task_kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **task_kwargs)
        self.models = load_env_models(model_path, self.task, input_set)
        self.model = self.models[0]
        self.plant = SurrogatePlant(self.models, self.task, 1)

    def _start_plant(self, minute: int, basin_temp_c: float) -> None:
        if self._episode is not None:
            self.plant.set_episodes(np.array([0]), [self._episode])
        self.plant.start(np.array([0]), np.array([minute]), np.array([basin_temp_c]))

    def _advance_plant(self, fan_kw: np.ndarray) -> PlantStep:
        results = self.plant.advance(np.array([self._basin_temp_c]), fan_kw[None, :], np.array([self._minute]))
        return PlantStep(*(float(value[0]) for value in results))


class CoolingTowerSurrogateVectorEnv(_TrustInfos, CoolingTowerVectorEnv):
    """``num_envs`` surrogate towers advanced by one compiled call per control step.

    Sub-env i seeded with ``seed + i`` reproduces :class:`CoolingTowerSurrogateEnv` seeded with
    ``seed + i`` bit for bit (same kernel per tower). Autoreset modes (default NEXT_STEP,
    Gymnasium's, so that its vector wrappers apply; SAME_STEP for SB3) and infos are the truth's
    vector env's (:class:`~coolingtower_env.envs.cooling_tower.CoolingTowerVectorEnv`), plus the trust
    signal of :class:`CoolingTowerSurrogateEnv` (one array over sub-envs per key, with its
    ``_<key>`` mask).

    Args:
        num_envs: number of towers.
        model_path, input_set: as :class:`CoolingTowerSurrogateEnv`.
        **kwargs: ``autoreset_mode`` and the task's kwargs, as the truth's vector env.
    """

    def __init__(self, num_envs: int = 1, model_path: ModelPath | Sequence[ModelPath] | None = None,
                 input_set: str | None = None, **kwargs: Any) -> None:
        super().__init__(num_envs=num_envs, **kwargs)
        self.models = load_env_models(model_path, self.task, input_set)
        self.model = self.models[0]
        self.plant = SurrogatePlant(self.models, self.task, self.num_envs)

    def _start_plants(self, index: np.ndarray, minute: np.ndarray, basin_temp_c: np.ndarray) -> None:
        if self.task.weather_variability is not None:
            self.plant.set_episodes(index, [self._episodes[i] for i in index])
        self.plant.start(index, minute, basin_temp_c)

    def _advance_plants(self, fan_kw: np.ndarray) -> PlantStep:
        return self.plant.advance(self._basin_temp_c, fan_kw, self._minute)
