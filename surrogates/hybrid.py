"""Hybrid: the calibrated white box's step, through an approach map where it helps, plus an LSTM correction (issue 38).

One minute k, from the previous T_b (measured in the warm-up and under teacher forcing, its own
prediction in free run):

    T_b[k] = RK4(T_b[k-1], the minute's inputs; preset) + s * LSTM(inputs of minute k, T_b[k-1])

RK4 is the truth's one-minute step (:func:`coolingtower_env.tower.physics.physics_step`, the step GreyBox
integrates and :mod:`surrogates.torch_physics` restates) on the model's preset, normally a calibration's
``preset.json``; the LSTM is PhyLSTM_WF's network (two layers of 16 cells, the previous T_b as an extra
input, s its one-minute increment scale). The head starts at zero, so an untrained Hybrid is the white box
itself and training learns only what the white box misses. It tests directly whether learning closes the
white box's gap on a log.

The physics reads its inputs from the model's input features (the fans, dry bulb, humidity ratio and
pressure of the input sets "weather" and "weather_load"; Q_p from "weather_load", else the preset's
constant), so the same arithmetic serves training (:meth:`Hybrid.unroll`), the env's one-minute
:meth:`Hybrid.step` and :meth:`~surrogates.models.SurrogateModel.rollout`. The input set "paper" has no
weather and is refused.

The physics residual of the training loss (``physics_weight``) is the correction itself,
T_b[k] - RK4(T_b[k-1]): the weight penalises departing from the white box. The gradient runs through the
RK4 step in free run: its derivative dT_new/dT_b comes from the compiled step (exact in the saturated mode,
a forward difference of 1e-4 K in the e-NTU and Merkel modes), not from autograd through the heat balance.

The approach map (optional, :meth:`Hybrid.fit_approach_map`, ``TrainingConfig.approach_map``): a gain g and an
offset c [K] between the white box's approach to the wet bulb T_wb and the measured one, T_b - T_wb = g (x - T_wb) + c,
x the white box's own T_b. Each minute maps the fed T_b to x (with that minute's T_wb), takes the RK4 step there and
maps back; the step's slope is unchanged (the gain cancels). Fitted by a robust (soft_l1) line through the white
box's free runs on the training rows before the network trains (on a log the recipe keeps it where it predicts the
training days better, :meth:`Hybrid.cross_validate_approach_map`). It is what a white box of the wrong structure leaves
in its steady state: on the faulty synthetic plant (two cells with unequal fills) the white box's approach varies
about 10 % too much with the conditions (docs/real_plant, BENCHMARKS.md). Without a map (the default) the step is
the white box's, bit for bit.

Engines: in free run the fused engines of :mod:`surrogates.lstm_autograd` (what training uses) carry the white
box's step in their recursion (:class:`WindowPhysics`: the step's value forward, its slope in the backward
chain); "autograd", the reference, records each minute's LSTM step and :func:`physics_next_c` (and serves
teacher forcing); :meth:`rollout` runs the reference in float64 without autograd. The tests hold them equal.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
import torch
from scipy.optimize import least_squares

from coolingtower_env.tower import physics
from coolingtower_env.tower import psychrometrics as psy
from surrogates.features import INPUT_SETS, LOAD_FEATURE
from surrogates.held_out import held_out_errors
from surrogates.models import UNROLL_ENGINES, RecurrentSurrogate
from surrogates.torch_physics import air_side

__all__ = ["APPROACH_MAP_F_SCALE_K", "APPROACH_MAP_FOLDS", "Hybrid", "WindowPhysics", "physics_next_c",
           "white_box_step"]

DT_S = 60.0
PHYSICS_TEMP_RANGE_C = (-100.0, 70.0)
"""T_b [°C] the step is taken from: a previous T_b outside is clamped (slope 0 there), as the residual of
:mod:`surrogates.training` clamps it: saturated air's humidity diverges near boiling and one NaN poisons L-BFGS."""
SLOPE_STEP_K = 1e-4
"""Step of the forward difference of dT_new/dT_b in the e-NTU and Merkel modes [K]: truncation ~1e-6 of the slope (its
curvature is ~1e-2 /K), rounding ~1e-11."""
_PHYSICS_FEATURES = ("fan1_kw", "fan2_kw", "dry_bulb_c", "hum_ratio", "pressure_pa")
APPROACH_MAP_F_SCALE_K = 0.5
"""Residual scale of the approach map's soft_l1 fit [K], calibrate's default: the log's spikes weigh less."""
APPROACH_MAP_FOLDS = 5
"""Blocks of consecutive days the approach map is cross-validated over (:meth:`Hybrid.cross_validate_approach_map`)."""
Approach = tuple[torch.Tensor, float, float]
"""(T_wb [°C] of each minute, gain, offset [K]) of an approach map, broadcastable to the T_b it maps."""


def _approach_line(runs: dict[str, np.ndarray]) -> tuple[float, float]:
    """(gain, offset [K]) of the soft_l1 line T_b - T_wb = gain (predicted - T_wb) + offset through ``runs``."""
    approach = runs["predicted_c"] - runs["wet_bulb_c"]
    fitted = least_squares(lambda c: runs["wet_bulb_c"] + c[0] * approach + c[1] - runs["measured_c"],
                           np.array([1.0, 0.0]), loss="soft_l1", f_scale=APPROACH_MAP_F_SCALE_K)
    return float(fitted.x[0]), float(fitted.x[1])


def _approach_mae(runs: dict[str, np.ndarray], gain: float, offset_k: float) -> float:
    """MAE [K] of ``runs``' predictions through the approach map (gain, offset) applied to their output."""
    wet_bulb = runs["wet_bulb_c"]
    return float(np.abs(wet_bulb + gain * (runs["predicted_c"] - wet_bulb) + offset_k - runs["measured_c"]).mean())


def _fitted_map(runs: dict[str, np.ndarray]) -> dict[str, Any]:
    """The approach map's record fitted on ``runs``: gain, offset, the runs' minutes and their MAE [K] before and
    after, against the noisy T_b."""
    gain, offset_k = _approach_line(runs)
    return {"gain": gain, "offset_k": offset_k, "minutes": int(runs["measured_c"].size),
            "fit_mae_before_k": _approach_mae(runs, 1.0, 0.0), "fit_mae_after_k": _approach_mae(runs, gain, offset_k),
            "f_scale_k": APPROACH_MAP_F_SCALE_K}


def _at_minute(approach: Approach | None, k: int) -> Approach | None:
    """``approach`` of every minute (minutes first) at minute ``k``; None stays None."""
    return None if approach is None else (approach[0][k], *approach[1:])


def white_box_step(temp_c: torch.Tensor, air: tuple[torch.Tensor, ...], params: np.ndarray, slope: bool = True,
                   approach: Approach | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """(T_b [°C] one minute after ``temp_c`` under the white box of ``params``, d of it / d ``temp_c`` or None),
    in ``temp_c``'s dtype, no autograd; ``air`` as :func:`physics_next_c`'s; ``approach``: through that approach map
    (module docstring), None: none."""
    if approach is not None:
        wet_bulb, gain, offset_k = approach
        wet_bulb = wet_bulb.to(temp_c.dtype)
        value, slopes = white_box_step(wet_bulb + (temp_c - wet_bulb - offset_k) / gain, air, params, slope)
        return wet_bulb + gain * (value - wet_bulb) + offset_k, slopes
    shape = temp_c.shape
    arrays = [np.ascontiguousarray(torch.broadcast_to(t.detach(), shape).reshape(-1).cpu().numpy(), dtype=np.float64)
              for t in (temp_c, *air)]
    value, slopes = np.empty_like(arrays[0]), np.empty_like(arrays[0]) if slope else np.empty(0)
    physics.rk4_minutes_and_slopes(*arrays, DT_S, params, slope, PHYSICS_TEMP_RANGE_C[0], PHYSICS_TEMP_RANGE_C[1],
                                   SLOPE_STEP_K, value, slopes)

    def tensor(array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(array).view(shape).to(temp_c.dtype)

    return tensor(value), tensor(slopes) if slope else None


class _PhysicsStep(torch.autograd.Function):
    """T_b after the white box's RK4 minute, differentiable w.r.t. the start T_b only."""

    @staticmethod
    def forward(ctx, temp_c, flow, enthalpy, pressure, heat, params, approach):  # noqa: D102
        value, slope = white_box_step(temp_c, (flow, enthalpy, pressure, heat), params,
                                      slope=ctx.needs_input_grad[0], approach=approach)
        ctx.save_for_backward(slope if slope is not None else torch.zeros(()))
        return value

    @staticmethod
    def backward(ctx, grad):  # noqa: D102
        (slope,) = ctx.saved_tensors
        return grad * slope, None, None, None, None, None, None


class WindowPhysics:
    """The white box inside one fused free-run unroll (:class:`surrogates.lstm_autograd.UnrollSpec`'s ``physics``):
    the air of every minute of the windows, and per minute k the step's value and slope at the T_b fed to it."""

    def __init__(self, model: Hybrid, features: torch.Tensor) -> None:
        self.air = model.air(features.transpose(0, 1))
        self.approach = model.approach(features.transpose(0, 1))
        self.params = model._params
        self.values: dict[int, torch.Tensor] = {}
        self.slopes: dict[int, torch.Tensor] = {}

    def step(self, fed_c: torch.Tensor, k: int) -> torch.Tensor:
        """T_b after minute k's white-box step from ``fed_c`` (B,); keeps the value and its slope."""
        self.values[k], self.slopes[k] = white_box_step(fed_c, tuple(value[k] for value in self.air), self.params,
                                                        approach=_at_minute(self.approach, k))
        return self.values[k]


def physics_next_c(temp_c: torch.Tensor, air: tuple[torch.Tensor, ...], params: np.ndarray,
                   approach: Approach | None = None) -> torch.Tensor:
    """T_b [°C] one minute after ``temp_c`` under the white box of ``params`` (the preset vector); ``air``: the
    minute's (dry-air flow [kg/s], inlet enthalpy [J/kg_da], pressure [Pa], Q_p [W]), broadcastable to it;
    ``approach``: through that approach map (module docstring)."""
    return _PhysicsStep.apply(temp_c, *air, params, approach)


class Hybrid(RecurrentSurrogate):
    """The white box's RK4 step plus PhyLSTM_WF's network as a correction (module docstring)."""

    kind = "Hybrid"
    physics_informed = True
    feedback = True
    physics_in_step = True
    """The physics is part of the step: the residual of training is the correction (:meth:`correction`)."""

    def _build(self, generator: torch.Generator) -> None:
        missing = [name for name in _PHYSICS_FEATURES if name not in INPUT_SETS[self.input_set]]
        if missing:
            raise ValueError(f"Hybrid needs the weather in its inputs for the white box's step (input set 'weather' "
                             f"or 'weather_load'), input set {self.input_set!r} lacks {missing}")
        super()._build(generator)
        with torch.no_grad():  # an untrained Hybrid is the white box
            self.head.weight.zero_()
            self.head.bias.zero_()
        names = INPUT_SETS[self.input_set]
        self._physics_columns = [names.index(name) for name in _PHYSICS_FEATURES]
        self._load_column = names.index(LOAD_FEATURE) if LOAD_FEATURE in names else None
        self._params = self.preset.as_vector()
        self._params_tensor = torch.as_tensor(self._params, dtype=torch.float64)
        self.approach_map: tuple[float, float] | None = None
        """(gain, offset [K]) of the approach map (module docstring); None: none."""

    def air(self, features: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(dry-air flow [kg/s], inlet enthalpy [J/kg_da], pressure [Pa], Q_p [W]) of each minute of ``features``
        (..., n_features) in physical units, float64; no gradient (the inputs are data)."""
        with torch.no_grad():
            columns = features.detach().double()[..., self._physics_columns].unbind(-1)
            fan1, fan2, dry_bulb, hum_ratio, pressure = columns
            flow, enthalpy = air_side(fan1, fan2, dry_bulb, hum_ratio, pressure, self._params_tensor)
            heat = (features.detach().double()[..., self._load_column] if self._load_column is not None
                    else torch.full_like(flow, self.preset.process_heat_w))
        return flow, enthalpy, pressure, heat

    def to_checkpoint(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """:meth:`SurrogateModel.to_checkpoint`, the approach map in the metadata (null: none)."""
        tensors, metadata = super().to_checkpoint()
        gain_offset = None if self.approach_map is None else dict(zip(("gain", "offset_k"), self.approach_map))
        return tensors, {**metadata, "approach_map": gain_offset}

    @classmethod
    def from_checkpoint(cls, tensors: dict[str, torch.Tensor], metadata: dict[str, Any]) -> Hybrid:
        """:meth:`SurrogateModel.from_checkpoint` with the approach map (a checkpoint without the field has none)."""
        model = super().from_checkpoint(tensors, metadata)
        gain_offset = metadata.get("approach_map")
        if gain_offset is not None:
            if not isinstance(gain_offset, dict) or set(gain_offset) != {"gain", "offset_k"}:
                raise ValueError(f"metadata approach_map must be null or have gain and offset_k, got {gain_offset!r}")
            model.set_approach_map(gain_offset["gain"], gain_offset["offset_k"])
        return model

    def approach(self, features: torch.Tensor) -> Approach | None:
        """The approach map's (T_wb [°C] of each minute of ``features`` (..., n_features) in physical units, gain,
        offset [K]), None without a map."""
        if self.approach_map is None:
            return None
        columns = features.detach().double()[..., self._physics_columns].numpy()
        wet_bulb = psy.wet_bulb_from_hum_ratio(columns[..., 2], columns[..., 3], columns[..., 4])
        return torch.from_numpy(np.asarray(wet_bulb, dtype=np.float64)), *self.approach_map

    def set_approach_map(self, gain: float, offset_k: float) -> None:
        """Use the approach map T_b - T_wb = ``gain`` (x - T_wb) + ``offset_k`` (module docstring)."""
        if not (isinstance(gain, float | int) and math.isfinite(gain) and gain > 0):
            raise ValueError(f"approach map gain must be a finite number > 0, got {gain!r}")
        if not (isinstance(offset_k, float | int) and math.isfinite(offset_k)):
            raise ValueError(f"approach map offset_k must be a finite number [K], got {offset_k!r}")
        self.approach_map = (float(gain), float(offset_k))

    def _white_box_runs(self, frame: pd.DataFrame) -> dict[str, np.ndarray]:
        """The free runs the approach map is fitted on: per minute of ``frame``'s segments after their first 60, the
        wet bulb [°C], the noisy T_b [°C], the model's T_b [°C] (each segment one run) and the day."""
        if self.approach_map is not None:
            raise ValueError("the Hybrid already has an approach map: fit it on the white box alone")
        _, runs = held_out_errors(self, frame)
        rows = frame.set_index("time").loc[runs["time"].to_numpy()]
        wet_bulb = psy.wet_bulb_from_hum_ratio(rows["dry_bulb_c"].to_numpy(), rows["hum_ratio"].to_numpy(),
                                               rows["pressure_pa"].to_numpy())
        return {"wet_bulb_c": np.asarray(wet_bulb, dtype=np.float64),
                "measured_c": rows["basin_temp_noisy_c"].to_numpy(dtype=np.float64),
                "predicted_c": runs["basin_temp_predicted_c"].to_numpy(dtype=np.float64),
                "day": runs["time"].dt.floor("D").to_numpy()}

    def fit_approach_map(self, frame: pd.DataFrame) -> dict[str, Any]:
        """Fit and set the approach map on ``frame``'s rows (a training frame with segments) from the free runs of
        the model as it is (normally untrained: its white box), each segment's from its first 60 measured minutes;
        returns the record (gain, offset, the runs' minutes and MAE [K] before and after, against the noisy T_b)."""
        record = _fitted_map(self._white_box_runs(frame))
        self.set_approach_map(record["gain"], record["offset_k"])
        return record

    def cross_validate_approach_map(self, frame: pd.DataFrame, folds: int = APPROACH_MAP_FOLDS) -> dict[str, Any]:
        """Whether the approach map predicts days it was not fitted on: ``frame``'s days cut into ``folds`` blocks
        of consecutive days, each block scored (MAE [K] against the noisy T_b) with the map fitted on the others and
        without a map, all on one set of the model's free runs (the map applied to their output). The model is not
        changed. ``mapped_better``: the map's mean over the blocks is the lower; ``fit``: the map on every day, the
        record :meth:`fit_approach_map` would give on ``frame`` (from the same runs).

        The fit and this score apply the map to the white box's output, while the model applies it around each step
        with that minute's wet bulb (``step`` has no other); the two differ where the wet bulb moves faster than the
        basin follows: on the faulty plant's held-out segments the map on the output scores 0.175 and 0.187 K, the
        model 0.177 and 0.188 K (BENCHMARKS.md, issue 38's eighth round)."""
        if isinstance(folds, bool) or not isinstance(folds, int) or folds < 2:
            raise ValueError(f"folds must be an int >= 2 (blocks of days, each scored with a map fitted on the "
                             f"others), got {folds!r}")
        runs = self._white_box_runs(frame)
        blocks = np.array_split(np.unique(runs["day"]), folds)
        if min(len(block) for block in blocks) < 1:
            raise ValueError(f"the approach map's cross-validation needs at least {folds} days of free runs, got "
                             f"{len(np.unique(runs['day']))}")
        plain, mapped = [], []
        for block in blocks:
            inside = np.isin(runs["day"], block)
            fitted = _approach_line({name: values[~inside] for name, values in runs.items()})
            scored = {name: values[inside] for name, values in runs.items()}
            plain.append(_approach_mae(scored, 1.0, 0.0))
            mapped.append(_approach_mae(scored, *fitted))
        return {"folds": folds, "days": int(sum(len(block) for block in blocks)), "fold_mae_white_box_k": plain,
                "fold_mae_mapped_k": mapped, "mae_white_box_k": float(np.mean(plain)),
                "mae_mapped_k": float(np.mean(mapped)), "mapped_better": bool(np.mean(mapped) < np.mean(plain)),
                "fit": _fitted_map(runs)}

    def correction(self, predicted_c: torch.Tensor, prev_c: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """T_b[k] - RK4(T_b[k-1]) [K]: what the network added to the white box's step (the physics residual).

        For the ``prev_c`` of the last fused unroll, its steps' values and slopes (a first-order expansion: the same
        value and gradient) stand in for a second pass of the white box."""
        cached = getattr(self, "_last_unroll", None)
        if cached is not None and cached[0] is prev_c:
            _, physics, warmup = cached
            minutes = range(warmup, warmup + prev_c.shape[1])
            values = torch.stack([physics.values[k] for k in minutes], dim=1)
            slopes = torch.stack([physics.slopes[k] for k in minutes], dim=1)
            return predicted_c - (values + slopes * (prev_c - prev_c.detach()))
        return predicted_c - physics_next_c(prev_c, self.air(features), self._params, self.approach(features))

    def step(self, state, features_k: torch.Tensor, prev_basin_temp_c: torch.Tensor | None = None):
        """:meth:`RecurrentSurrogate.step` with the white box's step under the correction."""
        corrected, state = super().step(state, features_k, prev_basin_temp_c)
        white_box = physics_next_c(prev_basin_temp_c, self.air(features_k), self._params, self.approach(features_k))
        return white_box + (corrected - prev_basin_temp_c), state

    def unroll(self, features: torch.Tensor, measured_c: torch.Tensor, warmup: int, free_run: bool = False,
               engine: str = "fused") -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`RecurrentSurrogate.unroll` (the same arguments and returns), the white box's step in each predicted
        minute (module docstring: the engines)."""
        if isinstance(warmup, bool) or not isinstance(warmup, int) or not 1 <= warmup < features.shape[1]:
            raise ValueError(f"warmup must be an int in [1, {features.shape[1]}) minutes, got {warmup!r}")
        if engine not in UNROLL_ENGINES:
            raise ValueError(f"engine must be one of {UNROLL_ENGINES}, got {engine!r}")
        if free_run and engine != "autograd":
            physics = WindowPhysics(self, features)
            predicted, prev = self._unroll_fused(features, measured_c, warmup, True,
                                                 compiled_backward=engine == "fused", physics=physics)
            self._last_unroll = (prev, physics, warmup)
            return predicted, prev
        features_t = features.transpose(0, 1)
        projected = self._project(self.normalize_features(features_t))
        air = self.air(features_t[warmup:])
        approach = self.approach(features_t[warmup:])
        measured_t = measured_c.t()
        measured_prev = torch.cat([measured_t[:1], measured_t[:-1]])
        state = self.initial_state(features.shape[0])
        temp, temps, prevs = measured_t[0], [], []
        for k in range(features.shape[1]):
            fed = temp if (free_run and k > warmup) else measured_prev[k]
            corrected, state = self._step_projected(state, projected[k], fed)
            if k >= warmup:  # the warm-up minutes' outputs are discarded: no physics there
                minute = tuple(value[k - warmup] for value in air)
                temp = physics_next_c(fed, minute, self._params, _at_minute(approach, k - warmup)) + (corrected - fed)
                temps.append(temp)
                prevs.append(fed)
        return torch.stack(temps, dim=1), torch.stack(prevs, dim=1)

    def _rollout_normalized(self, features: np.ndarray, history_c: np.ndarray) -> np.ndarray:
        """The free run of :meth:`unroll` in float64 without autograd (the features back in physical units)."""
        physical = features * np.asarray(self.normalization.feature_std) + np.asarray(self.normalization.feature_mean)
        k = history_c.shape[1]
        measured = np.concatenate([history_c, np.zeros((history_c.shape[0], features.shape[1] - k))], axis=1)
        double = type(self)(self.input_set, self.normalization, self.preset, **self.hyperparameters()).double()
        double.load_state_dict(self.state_dict())
        double.approach_map = self.approach_map
        with torch.inference_mode():
            out, _ = double.unroll(torch.from_numpy(np.ascontiguousarray(physical)), torch.from_numpy(measured), k,
                                   free_run=True)
        return out.numpy()
