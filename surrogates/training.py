"""Training of the identified models, as in the paper (§V-B): Adam, then L-BFGS, MSE + physics + L2.

Loss (units: K² and (K/min)²):

    L = MSE(T_b^n - T_b_hat) + physics_weight * MSE(f) + l2_lambda * sum(theta²)

with the physics term only for PhyNN, PhyLSTM_WOF and PhyLSTM_WF. The residual is taken on
the minute grid (see :func:`physics_residual_k_per_min`): f_k = (T_hat_k - T_prev_k) / 1 min
minus the truth's mean rate over that minute from T_prev_k, both in K/min. The published code
compared a per-minute difference with a per-second rate (a factor 60); here both sides are K/min.

Samples are windows of consecutive minutes of the training frame, each inside one segment (a
frame with a ``segment`` column, :mod:`surrogates.segments`; without it the frame is one): for the recurrent models
K = 60 warm-up minutes from a zero state (measured T_b fed back to PhyLSTM_WF) plus a predicted
segment of ``segment_minutes``, the loss on the segment only (the mode :meth:`rollout` predicts
in); for NN/PhyNN one lead minute (the "previous" prediction of the residual) plus the segment.
Adam draws ``batch_windows`` windows per iteration from a seeded generator; L-BFGS works on one
fixed seeded subset of ``lbfgs_windows`` windows (a deterministic objective, as L-BFGS needs).

``training_mode="free_run"`` (PhyLSTM_WF only, beyond the paper) feeds the model's own
predictions back over the segment instead of the measured T_b (teacher forcing, the paper's
default). A horizon curriculum grows the free-run segment from ``curriculum_start_minutes`` to
``segment_minutes`` over the Adam iterations (short horizons first keep early gradients sane);
L-BFGS uses the full segment.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
from typing import Any

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from coolingtower_env.data.columns import SEGMENT_COLUMN

from coolingtower_env.data.format import segment_bounds
from coolingtower_env.tower.presets import TowerPreset
import surrogates.torch_physics as torch_physics
from surrogates.features import frame_features, frame_physics_inputs
from surrogates.segments import describe, window_counts, window_start_rows
from surrogates.models import (
    Normalization,
    UNROLL_ENGINES,
    RecurrentSurrogate,
    SurrogateModel,
    make_model,
)
from coolingtower_env.tower.presets import preset_from_fields

MINUTE_S = 60.0
PHYSICS_TEMP_RANGE_C = (-100.0, 70.0)
"""T_b [°C] range in which the physics residual evaluates the truth's step: a previous T_b outside is
clamped into it (no gradient through the physics beyond the bound; the data term still has one).
Above ~88 °C at 96.5 kPa saturated air's humidity ratio diverges and the step is NaN, an L-BFGS
trial point can predict there (91.6 °C, measured in a 25-evaluation test run of PhyLSTM_WOF), and
one NaN loss poisons L-BFGS's line search and every later step. Data stay far inside."""
TRAINING_MODES = ("teacher_forcing", "free_run")


@dataclasses.dataclass(frozen=True)
class TrainingConfig:
    """Budgets and hyper-parameters; the defaults are the paper's (Adam 1000 x 1e-3, L-BFGS <= 5000 evals).

    Window sizes are in minutes; ``torch_threads`` None leaves torch's setting alone (1 is much
    faster here for these small nets). ``device``: where the model and the windows live while
    training (the trained model is returned on CPU); ``unroll_engine``: how the recurrent models'
    loss gradient is computed (:data:`surrogates.models.UNROLL_ENGINES`; "fused" is the fast one,
    "autograd" the reference it is tested against). The L-BFGS subset must be large: with 128 windows
    (7,680 predicted minutes of 302,400) PhyLSTM_WF reached a loss 40x lower on its subset than
    on unseen windows; 1024 windows generalise. One PhyLSTM_WF L-BFGS evaluation on 1024
    windows costs ~0.1 s of one core here with the fused engine (``scripts/bench.py``). ``torch.optim.LBFGS`` checks ``max_eval`` between iterations, so its last line search
    may add a few evaluations.

    ``lbfgs_snapshot_evaluations``: smaller L-BFGS budgets at which a copy of the weights is kept
    (``TrainingResult.lbfgs_snapshots``), so that one run answers what each budget of the ladder
    gives. L-BFGS then runs in chunks up to each budget; its state carries over, so the path is
    the one of a single run, but each resumed chunk re-evaluates its start point once (counted).

    ``approach_map`` (the Hybrid only): before the network trains, fit the white box's approach map on the training
    rows (:meth:`surrogates.hybrid.Hybrid.fit_approach_map`); the network then corrects the mapped white box.

    Early stopping of Adam (off when ``adam_plateau_window`` is 0, the paper's fixed budget):
    the mean loss of each block of ``adam_plateau_window`` iterations is compared with the best
    block so far; after ``adam_plateau_patience`` blocks in a row without a relative improvement
    of ``adam_plateau_min_improvement``, Adam stops and L-BFGS starts. It judges the training
    loss (no data are held out), so it saves time where the loss has flattened and changes
    nothing where it is still falling. Free-run training grows its horizon over the Adam budget
    (its loss rises by design), so the plateau rule is refused there.
    """

    adam_iterations: int = 1000
    learning_rate: float = 1e-3
    lbfgs_max_evaluations: int = 5000
    lbfgs_tolerance_grad: float = 1e-9
    lbfgs_tolerance_change: float = 1e-12
    lbfgs_history_size: int = 50
    l2_lambda: float = 1e-7
    physics_weight: float = 1.0
    batch_windows: int = 128
    lbfgs_windows: int = 1024
    segment_minutes: int = 60
    training_mode: str = "teacher_forcing"
    curriculum_start_minutes: int = 5
    adam_plateau_window: int = 0
    adam_plateau_patience: int = 4
    adam_plateau_min_improvement: float = 0.005
    lbfgs_snapshot_evaluations: tuple[int, ...] = ()
    approach_map: bool = False
    seed: int = 0
    torch_threads: int | None = 1
    device: str = "cpu"
    unroll_engine: str = "fused"
    progress: bool = True

    def __post_init__(self) -> None:
        counts = {"adam_iterations": 0, "lbfgs_max_evaluations": 0, "lbfgs_history_size": 1, "batch_windows": 1,
                  "lbfgs_windows": 1, "segment_minutes": 1, "curriculum_start_minutes": 1, "adam_plateau_window": 0,
                  "adam_plateau_patience": 1, "seed": 0}
        for name, low in counts.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
                raise ValueError(f"TrainingConfig.{name} must be an int >= {low}, got {value!r}")
        for name in ("learning_rate", "lbfgs_tolerance_grad", "lbfgs_tolerance_change", "l2_lambda",
                     "physics_weight", "adam_plateau_min_improvement"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value < 0:
                raise ValueError(f"TrainingConfig.{name} must be a finite number >= 0, got {value!r}")
        snapshots = self.lbfgs_snapshot_evaluations
        if (not isinstance(snapshots, tuple) or any(isinstance(n, bool) or not isinstance(n, numbers.Integral)
                                                    or not 0 < n < self.lbfgs_max_evaluations for n in snapshots)):
            raise ValueError("TrainingConfig.lbfgs_snapshot_evaluations must be a tuple of ints in (0, "
                             f"lbfgs_max_evaluations={self.lbfgs_max_evaluations}), got {snapshots!r}")
        if self.training_mode not in TRAINING_MODES:
            raise ValueError(f"TrainingConfig.training_mode must be one of {TRAINING_MODES}, got {self.training_mode!r}")
        if self.training_mode == "free_run" and self.adam_plateau_window:
            raise ValueError("TrainingConfig.adam_plateau_window must be 0 with training_mode 'free_run' (its "
                             f"horizon curriculum raises the loss by design), got {self.adam_plateau_window}")
        if not isinstance(self.approach_map, bool):
            raise ValueError(f"TrainingConfig.approach_map must be a bool, got {self.approach_map!r}")
        if self.torch_threads is not None and (not isinstance(self.torch_threads, int) or self.torch_threads < 1):
            raise ValueError(f"TrainingConfig.torch_threads must be None or an int >= 1, got {self.torch_threads!r}")
        try:
            torch.device(self.device)
        except (RuntimeError, TypeError) as error:
            raise ValueError(f"TrainingConfig.device must be a torch device such as 'cpu' or 'cuda', "
                             f"got {self.device!r}") from error
        if self.unroll_engine not in UNROLL_ENGINES:
            raise ValueError(f"TrainingConfig.unroll_engine must be one of {UNROLL_ENGINES}, got {self.unroll_engine!r}")


@dataclasses.dataclass
class TrainingResult:
    """Per optimiser step (Adam iteration or L-BFGS loss evaluation): phase and loss terms.

    loss = data_mse_k2 + physics_weight * physics_mse + L2 term; seconds per phase are wall time.
    ``lbfgs_snapshots``: the weights (state dict) after each budget of
    ``TrainingConfig.lbfgs_snapshot_evaluations``, by that budget.
    """

    phase: list[str]
    loss: list[float]
    data_mse_k2: list[float]
    physics_mse_k2_per_min2: list[float]
    adam_seconds: float = 0.0
    lbfgs_seconds: float = 0.0
    lbfgs_snapshots: dict[int, dict[str, torch.Tensor]] = dataclasses.field(default_factory=dict)

    @property
    def adam_seconds_per_iteration(self) -> float:
        n = self.phase.count("adam")
        return self.adam_seconds / n if n else float("nan")

    @property
    def lbfgs_seconds_per_evaluation(self) -> float:
        n = self.phase.count("lbfgs")
        return self.lbfgs_seconds / n if n else float("nan")

    def summary(self) -> dict[str, Any]:
        """JSON-ready totals for the checkpoint metadata."""
        return {"adam_iterations": self.phase.count("adam"), "lbfgs_evaluations": self.phase.count("lbfgs"),
                "final_loss": self.loss[-1] if self.loss else None,
                # None for a phase that did not run (the Hybrid's white box alone): JSON has no NaN
                **{name: None if math.isnan(value) else value for name, value in (
                    ("adam_seconds_per_iteration", self.adam_seconds_per_iteration),
                    ("lbfgs_seconds_per_evaluation", self.lbfgs_seconds_per_evaluation))},
                "seconds": self.adam_seconds + self.lbfgs_seconds}


def air_inputs(physics_inputs: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """(..., 4) float64 (dry-air flow [kg/s], inlet enthalpy [J/kg_da], pressure [Pa], Q_p [W]) of each minute.

    ``physics_inputs[..., :]``: the minute's fans, weather and Q_p in the order of
    :data:`surrogates.features.PHYSICS_COLUMNS`. The air side does not depend on T_b, so the
    training data compute it once.
    """
    fan1, fan2, dry_bulb, hum_ratio, pressure, heat = physics_inputs.double().unbind(-1)
    flow, enthalpy = torch_physics.air_side(fan1, fan2, dry_bulb, hum_ratio, pressure, params)
    return torch.stack([flow, enthalpy, pressure, heat], dim=-1)


def _increment_at_air_k(prev_basin_temp_c: torch.Tensor, air: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """The truth's one-minute change of T_b [K] from ``prev_basin_temp_c`` (clamped into
    :data:`PHYSICS_TEMP_RANGE_C`), given :func:`air_inputs`.

    Float64: the heat balance is a difference of ~33 MW terms.
    """
    prev = prev_basin_temp_c.double().clamp(*PHYSICS_TEMP_RANGE_C)
    flow, enthalpy, pressure, heat = air.unbind(-1)
    return torch_physics.rk4_step_at_air(prev, flow, enthalpy, pressure, heat, MINUTE_S, params) - prev


def _residual_at_air(basin_temp_c: torch.Tensor, prev_basin_temp_c: torch.Tensor, air: torch.Tensor,
                     params: torch.Tensor) -> torch.Tensor:
    increment = basin_temp_c.double() - prev_basin_temp_c.double()
    return (increment - _increment_at_air_k(prev_basin_temp_c, air, params)).to(basin_temp_c.dtype)


def physics_residual_k_per_min(basin_temp_c: torch.Tensor, prev_basin_temp_c: torch.Tensor,
                               physics_inputs: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """f = dT_b/dt - H on the minute grid [K/min].

    dT_b/dt is the one-minute difference (T_b[k] - T_prev[k]) / 1 min; H is the truth's mean rate
    over minute k from T_prev[k]: (one 60 s RK4 step of the truth from T_prev[k]) - T_prev[k], / 1 min. The truth integrates with the
    same RK4 step, so the residual of the true trajectory is zero to rounding; a point value
    H(T_prev) would leave an O(1 min²) discretisation residual.
    """
    return _residual_at_air(basin_temp_c, prev_basin_temp_c, air_inputs(physics_inputs, params), params)


def _physics_params(preset: TowerPreset) -> torch.Tensor:
    return torch.as_tensor(preset.as_vector(), dtype=torch.float64)


class WindowData:
    """A training frame as tensors, and windows (B, lead + segment minutes) gathered from it."""

    def __init__(self, frame: pd.DataFrame, input_set: str, preset: TowerPreset,
                 device: torch.device | str = "cpu") -> None:
        self.n_minutes = len(frame)
        self.features = torch.as_tensor(frame_features(frame, input_set), dtype=torch.float32)
        self.measured_c = torch.as_tensor(frame["basin_temp_noisy_c"].to_numpy(dtype=np.float64, copy=True),
                                          dtype=torch.float32)
        self.physics_inputs = torch.as_tensor(frame_physics_inputs(frame), dtype=torch.float64)
        params = _physics_params(preset)
        self.air_inputs = air_inputs(self.physics_inputs, params)
        # (at a segment's first row this "previous" value is the last of the segment before; no window
        # uses it: windows start inside a segment and the residual skips their lead minutes)
        measured_prev = torch.cat([self.measured_c[:1], self.measured_c[:-1]])
        # Teacher-forced PhyLSTM_WF gets the measured previous T_b, so its residual's physics
        # part depends on data only: computed once here instead of 4 H calls per loss evaluation.
        self.measured_truth_increment_k = _increment_at_air_k(measured_prev, self.air_inputs, params).float()
        for name in ("features", "measured_c", "physics_inputs", "air_inputs", "measured_truth_increment_k"):
            setattr(self, name, getattr(self, name).to(device))

    def gather(self, starts: np.ndarray, length: int) -> dict[str, torch.Tensor]:
        """Windows of ``length`` minutes starting at rows ``starts``."""
        index = torch.as_tensor(starts[:, None] + np.arange(length), device=self.features.device)
        return {"features": self.features[index], "measured_c": self.measured_c[index],
                "physics_inputs": self.physics_inputs[index], "air_inputs": self.air_inputs[index],
                "measured_truth_increment_k": self.measured_truth_increment_k[index]}


def window_loss(model: SurrogateModel, windows: dict[str, torch.Tensor], lead: int, free_run: bool,
                config: TrainingConfig, params: torch.Tensor) -> tuple[torch.Tensor, float, float]:
    """(total loss, data MSE [K²], physics MSE [(K/min)²]) over the segment after ``lead`` minutes."""
    measured = windows["measured_c"]
    if isinstance(model, RecurrentSurrogate):
        predicted, prev = model.unroll(windows["features"], measured, lead, free_run=free_run,
                                       engine=config.unroll_engine)
    else:
        outputs = model(windows["features"])
        predicted, prev = outputs[:, lead:], outputs[:, lead - 1:-1]
    data_mse = torch.mean((predicted - measured[:, lead:]) ** 2)
    loss = data_mse
    physics_mse = torch.zeros(())
    if model.physics_informed and config.physics_weight > 0:
        if getattr(model, "physics_in_step", False):  # the Hybrid: the residual is its correction of the step
            residual = model.correction(predicted, prev, windows["features"][:, lead:])
        elif model.feedback and not free_run:
            residual = (predicted - prev) - windows["measured_truth_increment_k"][:, lead:]
        else:
            residual = _residual_at_air(predicted, prev, windows["air_inputs"][:, lead:], params)
        physics_mse = torch.mean(residual ** 2)
        loss = loss + config.physics_weight * physics_mse
    if config.l2_lambda > 0:
        loss = loss + config.l2_lambda * sum(torch.sum(p ** 2) for p in model.parameters())
    return loss, float(data_mse.detach()), float(physics_mse.detach())


class _WindowStarts:
    """The rows where a training window of a given length may start: inside one segment (:mod:`surrogates.segments`)."""

    def __init__(self, frame: pd.DataFrame) -> None:
        self.bounds = segment_bounds(frame)

    def draw(self, rng: np.random.Generator, length: int, count: int, replace: bool) -> np.ndarray:
        """``count`` sorted start rows of windows of ``length`` minutes, drawn uniformly over the possible ones."""
        n_starts = int(window_counts(self.bounds, length).sum())
        if n_starts < 1:
            if len(self.bounds) == 1:
                raise ValueError(f"training data has {int(self.bounds[0, 1])} minutes, fewer than one window of "
                                 f"{length}")
            raise ValueError(f"every segment of the training data is shorter than one window of {length} minutes "
                             f"(warm-up/lead + segment_minutes): {describe(self.bounds)}")
        # for one segment the row is the number drawn: the draw of before segments existed
        picks = rng.choice(n_starts, size=count, replace=replace or count > n_starts)
        return np.sort(window_start_rows(self.bounds, length, picks))


def _free_run_horizon(iteration: int, config: TrainingConfig) -> int:
    """Curriculum: free-run segment length at Adam iteration ``iteration``, geometric in between."""
    first, last = min(config.curriculum_start_minutes, config.segment_minutes), config.segment_minutes
    fraction = iteration / max(config.adam_iterations - 1, 1)
    return int(round(first * (last / first) ** fraction))


class _Plateau:
    """The early-stopping rule of :class:`TrainingConfig` (``adam_plateau_*``) over the Adam losses."""

    def __init__(self, config: TrainingConfig) -> None:
        self.window, self.patience = config.adam_plateau_window, config.adam_plateau_patience
        self.min_improvement = config.adam_plateau_min_improvement
        self.best, self.stale = math.inf, 0

    def reached(self, losses: list[float]) -> bool:
        """True when ``losses`` (all so far) end a block that makes ``patience`` stale blocks in a row."""
        if not self.window or len(losses) % self.window:
            return False
        block_mean = float(np.mean(losses[-self.window:]))
        if math.isinf(self.best) or block_mean < self.best * (1.0 - self.min_improvement):
            self.best, self.stale = block_mean, 0
        else:
            self.stale += 1
        return self.stale >= self.patience


def _preset_of(frame: pd.DataFrame, preset: str | TowerPreset | None) -> str | TowerPreset:
    if preset is not None:
        return preset
    fields = frame.attrs.get("metadata", {}).get("preset_fields")
    return preset_from_fields(fields, complete=False) if fields else "paper"


def train_model(model: SurrogateModel, frame: pd.DataFrame, config: TrainingConfig = TrainingConfig()
                ) -> TrainingResult:
    """Train ``model`` in place on all rows of a dataset frame; returns the loss history.

    Adam (``adam_iterations`` mini-batches) then L-BFGS (``torch.optim.LBFGS`` with a strong
    Wolfe line search, up to ``lbfgs_max_evaluations`` loss evaluations or its tolerances).
    Deterministic for ``config.seed`` (and the model's init seed) with a fixed thread count.
    """
    if config.training_mode == "free_run" and not model.feedback:
        raise ValueError(f"training_mode 'free_run' needs output feedback (PhyLSTM_WF), got {model.kind}")
    if config.torch_threads is not None:
        torch.set_num_threads(config.torch_threads)
    free_run = config.training_mode == "free_run"
    lead = model.history_minutes if isinstance(model, RecurrentSurrogate) else 1
    device = torch.device(config.device)
    model.to(device)
    data = WindowData(frame, model.input_set, model.preset, device)
    window_rows = _WindowStarts(frame)
    params = _physics_params(model.preset).to(device)
    rng = np.random.default_rng(config.seed)
    result = TrainingResult([], [], [], [])
    bar = tqdm(total=config.adam_iterations + config.lbfgs_max_evaluations, disable=not config.progress,
               desc=f"train {model.kind}", unit="step")

    def record(phase: str, loss: torch.Tensor, data_mse: float, physics_mse: float) -> None:
        result.phase.append(phase)
        result.loss.append(float(loss.detach()))
        result.data_mse_k2.append(data_mse)
        result.physics_mse_k2_per_min2.append(physics_mse)
        bar.update(1)
        bar.set_postfix(phase=phase, loss=f"{result.loss[-1]:.3g}", refresh=False)

    model.train()
    adam = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    plateau = _Plateau(config)
    started = time.perf_counter()
    for iteration in range(config.adam_iterations):
        segment = _free_run_horizon(iteration, config) if free_run else config.segment_minutes
        starts = window_rows.draw(rng, lead + segment, config.batch_windows, replace=True)
        loss, data_mse, physics_mse = window_loss(model, data.gather(starts, lead + segment), lead, free_run,
                                                  config, params)
        adam.zero_grad(set_to_none=True)
        loss.backward()
        adam.step()
        record("adam", loss, data_mse, physics_mse)
        if plateau.reached(result.loss):
            bar.total -= config.adam_iterations - iteration - 1
            break
    result.adam_seconds = time.perf_counter() - started

    if config.lbfgs_max_evaluations:
        length = lead + config.segment_minutes
        windows = data.gather(window_rows.draw(rng, length, config.lbfgs_windows, replace=False), length)
        lbfgs = torch.optim.LBFGS(model.parameters(), lr=1.0, max_iter=config.lbfgs_max_evaluations,
                                  max_eval=config.lbfgs_max_evaluations, tolerance_grad=config.lbfgs_tolerance_grad,
                                  tolerance_change=config.lbfgs_tolerance_change,
                                  history_size=config.lbfgs_history_size, line_search_fn="strong_wolfe")

        def closure() -> torch.Tensor:
            lbfgs.zero_grad(set_to_none=True)
            loss, data_mse, physics_mse = window_loss(model, windows, lead, free_run, config, params)
            loss.backward()
            record("lbfgs", loss, data_mse, physics_mse)
            return loss

        started = time.perf_counter()
        converged = False
        for budget in sorted({*config.lbfgs_snapshot_evaluations, config.lbfgs_max_evaluations}):
            remaining = budget - result.phase.count("lbfgs")
            # remaining <= 0: torch's last line search overshot a small step of the ladder
            if remaining > 0 and not converged:
                lbfgs.param_groups[0].update(max_iter=remaining, max_eval=remaining)
                lbfgs.step(closure)
                # a chunk that ends short of its budget met a tolerance: a single run would have stopped too
                converged = result.phase.count("lbfgs") < budget
            if budget in config.lbfgs_snapshot_evaluations:
                result.lbfgs_snapshots[budget] = {name: value.detach().to("cpu", copy=True)
                                                  for name, value in model.state_dict().items()}
        result.lbfgs_seconds = time.perf_counter() - started
    bar.close()
    model.to("cpu")  # rollouts, the env and checkpoints work on CPU tensors
    model.eval()
    return result


TRAINING_RANGE_COLUMNS = {"fan_power_range_kw": ("fan1_kw", "fan2_kw"), "basin_temp_range_c": ("basin_temp_noisy_c",),
                          "dry_bulb_range_c": ("dry_bulb_c",), "hum_ratio_range": ("hum_ratio",),
                          "pressure_range_pa": ("pressure_pa",)}
"""``training_info["data"]`` key -> the frame columns whose [min, max] it records: fan power [kW] (both
fans), measured T_b [°C], dry bulb [°C], humidity ratio [kg/kg_da], pressure [Pa]. The surrogate env
flags steps outside them; checkpoints written before the T_b and weather ranges were recorded have
only ``fan_power_range_kw``."""


def _data_range(frame: pd.DataFrame) -> dict[str, Any]:
    """What ``training_info["data"]`` records of the training frame: its span, the ranges of
    :data:`TRAINING_RANGE_COLUMNS` and the generator's description (schedule, seed, ...) if any."""
    time_column = frame["time"].to_numpy()
    metadata = frame.attrs.get("metadata", {})
    segments = {"n_segments": len(segment_bounds(frame))} if SEGMENT_COLUMN in frame.columns else {}
    return {"first_minute": str(np.datetime_as_string(time_column[0], unit="m")),
            "last_minute": str(np.datetime_as_string(time_column[-1], unit="m")), "n_minutes": len(frame), **segments,
            # the surrogate env flags steps outside these ranges (the model was not trained there)
            **{key: [float(frame[list(columns)].to_numpy().min()), float(frame[list(columns)].to_numpy().max())]
               for key, columns in TRAINING_RANGE_COLUMNS.items()},
            **{key: metadata[key] for key in ("schedule", "seed", "weather_source", "noise_std_k", "start_index")
               if key in metadata}}


def fit(kind: str, frame: pd.DataFrame, *, input_set: str = "weather", config: TrainingConfig = TrainingConfig(),
        preset: str | TowerPreset | None = None, model_seed: int | None = None,
        approach_map: dict[str, Any] | None = None, **hyperparameters: Any) -> tuple[SurrogateModel, TrainingResult]:
    """A new model of ``kind`` z-scored on ``frame`` and trained on it; returns (model, loss history).

    ``preset`` (the physics of the residual) defaults to the frame's metadata preset;
    ``model_seed`` (the weight init) to ``config.seed``. With ``config.approach_map``, ``approach_map`` (a record of
    :meth:`surrogates.hybrid.Hybrid.fit_approach_map` on the same rows) is used instead of fitting the map again.
    ``model.training_info`` records the data range, the configuration and the timings for the checkpoint.
    """
    features = frame_features(frame, input_set)
    normalization = Normalization.fit(features, frame["basin_temp_noisy_c"].to_numpy(dtype=np.float64),
                                      segment_bounds(frame))
    model = make_model(kind, input_set, normalization, _preset_of(frame, preset),
                       seed=config.seed if model_seed is None else model_seed, **hyperparameters)
    if config.approach_map:
        if not hasattr(model, "fit_approach_map"):
            raise ValueError(f"TrainingConfig.approach_map is the Hybrid's (its white box's approach map), not {kind}'s")
        if approach_map is None:
            approach_map = model.fit_approach_map(frame)
        else:
            model.set_approach_map(approach_map["gain"], approach_map["offset_k"])
    else:
        approach_map = None
    result = train_model(model, frame, config)
    model.training_info = {"data": _data_range(frame), "config": dataclasses.asdict(config), **result.summary(),
                           **({"approach_map": approach_map} if approach_map is not None else {})}
    return model, result
