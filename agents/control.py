"""The interface every controller of the tower fans shares: :class:`Controller`, and what a controller
knows of an env (:class:`ControlSpec`: fans, band, observation layout) with the map of its fan powers
onto the env's action space (:func:`to_env_action`).

The rule baselines (:mod:`agents.baselines`), the MPC (:mod:`agents.mpc`) and the trained agents
(:mod:`agents.rl`) all build on it; it imports none of them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["ControlSpec", "Controller", "control_spec", "controller_days", "to_env_action"]


@runtime_checkable
class Controller(Protocol):
    """A feedback controller of the tower fans.

    ``reset()`` clears any internal state (call it at the start of an evaluation, not between
    the days of one continuous run); ``act(obs, info)`` returns the fan powers [kW] for the next
    control step, shape (n_fans,), inside [0, P_max]. ``info`` is the dict the env returned with
    ``obs`` (from ``reset`` or the last ``step``); rule-based controllers may ignore it.

    A controller that cannot run on some days names them (ISO dates) in an ``excluded_days`` attribute
    (the plant's logged control, :mod:`agents.logged`); :func:`controller_days` leaves them out.
    """

    def reset(self) -> None: ...

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class ControlSpec:
    """What a controller needs to know about an env: fans, band and observation layout."""

    n_fans: int
    fan_power_max_kw: float
    """P_max, the upper bound of each fan's power [kW]."""
    basin_temp_min_c: float
    basin_temp_max_c: float
    observation_names: tuple[str, ...]
    discrete_levels_kw: tuple[float, ...] | None = None
    """The fan levels of a MultiDiscrete env (action = level index), None for a Box env in kW."""
    flat_actions: bool = False
    """A flat Discrete env (``discrete="flat"``): the action is one index over all fans' levels."""

    def index(self, name: str) -> int:
        """Position of observation ``name``; ValueError naming the available ones."""
        try:
            return self.observation_names.index(name)
        except ValueError:
            raise ValueError(f"observation {name!r} not in the env's observation_names "
                             f"{list(self.observation_names)}") from None


def control_spec(source: Any) -> ControlSpec:
    """The :class:`ControlSpec` of an env (wrapped or not), a task, or a ControlSpec passed through.

    Looks for ``unwrapped``, then ``task`` (a :class:`~coolingtower_env.envs.task.TowerTask` with
    ``preset`` and ``observation_names``); without a task falls back to the env's own
    ``observation_names`` and ``action_space.high``.
    """
    if isinstance(source, ControlSpec):
        return source
    base = getattr(source, "unwrapped", source)
    task = getattr(base, "task", base)
    names = getattr(task, "observation_names", None) or getattr(base, "observation_names", None)
    if names is None:
        raise TypeError(f"cannot build a controller from {source!r}: it has no observation_names "
                        "(pass a CoolingTower env, its unwrapped env or its task)")
    preset = getattr(task, "preset", None)
    action_space = getattr(task, "action_space", None) or getattr(base, "action_space", None)
    discrete = bool(getattr(task, "discrete", False))
    if preset is not None:
        p_max, n_fans = float(preset.fan_power_max_kw), int(preset.n_fans)
        band = (float(preset.basin_temp_min_c), float(preset.basin_temp_max_c))
        levels = tuple(float(level) for level in preset.fan_levels_kw) if discrete else None
    else:
        if action_space is None or not hasattr(action_space, "high"):
            raise TypeError(f"cannot find P_max of {source!r}: no task.preset and no Box action_space")
        p_max, n_fans = float(np.max(action_space.high)), int(action_space.shape[0])
        band, levels = (9.0, 36.0), None
    if not (math.isfinite(p_max) and p_max > 0):
        raise ValueError(f"fan_power_max_kw must be a positive finite number, got {p_max!r}")
    return ControlSpec(n_fans=n_fans, fan_power_max_kw=p_max, basin_temp_min_c=band[0],
                       basin_temp_max_c=band[1], observation_names=tuple(names), discrete_levels_kw=levels,
                       flat_actions=bool(getattr(task, "flat_actions", False)))


def controller_days(controller: Any, days: Iterable[Any]) -> tuple[list[str], list[str]]:
    """(the days of ``days`` that ``controller`` runs on, those it skips: its ``excluded_days``), each as given
    (as str), in order; a day is compared by its date (its first 10 characters)."""
    excluded = set(getattr(controller, "excluded_days", ()))
    days = [str(day) for day in days]
    return [day for day in days if day[:10] not in excluded], [day for day in days if day[:10] in excluded]


def to_env_action(spec: ControlSpec | Any, fan_kw: np.ndarray) -> np.ndarray:
    """Fan powers [kW] as the env's action: float32 kW for a Box env, nearest level index if discrete."""
    spec = control_spec(spec)
    power = np.asarray(fan_kw, dtype=np.float64)
    if spec.discrete_levels_kw is None:
        return power.astype(np.float32)
    levels = np.asarray(spec.discrete_levels_kw)
    index = np.abs(power[..., None] - levels).argmin(axis=-1).astype(np.int64)
    if spec.flat_actions:
        return np.ravel_multi_index(tuple(np.moveaxis(index, -1, 0)), (len(levels),) * spec.n_fans).astype(np.int64)
    return index
