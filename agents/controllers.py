"""Every controller by name: the one registry that the CLI, evaluation, closed loop, the benchmark and tuning read.

| name | controller |
|---|---|
| "constant-min", "constant-mid", "constant-max" | both fans at 0, P_max / 2 or P_max (:mod:`agents.baselines`) |
| "constant-<fraction>" | both fans at that fraction of P_max, e.g. "constant-0.2" |
| "thermostat", "wet-bulb-approach" | the rule baselines of :mod:`agents.baselines` |
| "mpc" | the reference optimum: receding horizon over 24 h with perfect forecasts on the truth model (:mod:`agents.mpc`) |
| "logged" | on a plant's log only: the plant's own control, the mean logged fans per step (:mod:`agents.logged`) |

The rules (:data:`RULES`) and the MPC (:data:`MPC`) stand apart: a benchmark's score runs from the best rule
(0; on a plant the better of it and "logged") to the MPC (1). "logged" (:data:`PLANT_BASELINES`) needs an env
on a plant's log, so it is not among :data:`BASELINES`. Trained agents are loaded from their runs
(:func:`agents.rl.load_agent`), not named here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from agents.baselines import ConstantPower, Thermostat, WetBulbApproach, constant_max, constant_mid, constant_min
from agents.control import Controller
from agents.logged import LOGGED, LoggedControl

__all__ = ["BASELINES", "COMPARED_CONTROLLERS", "COMPARED_RULES", "CONTROLLER_NAMES", "LOGGED", "MPC",
           "PLANT_BASELINES", "REFERENCE_BASELINE", "RULES", "make_controller", "model_predictive_control"]

RULES: Mapping[str, Callable[..., Controller]] = {
    "constant-min": constant_min,
    "constant-mid": constant_mid,
    "constant-max": constant_max,
    "thermostat": Thermostat,
    "wet-bulb-approach": WetBulbApproach,
}
"""Rule name -> factory ``(env, **kwargs) -> Controller``."""
MPC = "mpc"
"""The name of the reference optimum."""
BASELINES: tuple[str, ...] = (*RULES, MPC)
"""Every named baseline, the rules first and the MPC last."""
COMPARED_RULES: tuple[str, ...] = ("constant-0.1", "constant-0.2", "constant-0.3", "constant-0.5", "thermostat",
                                   "wet-bulb-approach")
"""The rules that every comparison runs (closed loop, the benchmark's score, tuning): a score's 0 is the best of them."""
COMPARED_CONTROLLERS: tuple[str, ...] = (*COMPARED_RULES, MPC)
"""The baselines of closed loop and the benchmark: :data:`COMPARED_RULES` and the MPC (a score's 1)."""
PLANT_BASELINES: tuple[str, ...] = (LOGGED,)
"""The baselines of an env on a plant's log only."""
CONTROLLER_NAMES: tuple[str, ...] = (*BASELINES, *PLANT_BASELINES)
"""Every name of the table above but the constant-<fraction> family."""
REFERENCE_BASELINE = "constant-mid"
"""The baseline all KPI ratios refer to."""
_CONSTANT_PREFIX = "constant-"


def model_predictive_control(env: Any, **kwargs: Any) -> Controller:
    """Receding-horizon MPC with perfect forecasts on the truth model (:mod:`agents.mpc`)."""
    from agents.mpc import ModelPredictiveControl  # scipy's optimiser only when an MPC is built

    return ModelPredictiveControl(env, **kwargs)


def _constant_fraction(name: str) -> float | None:
    if not name.startswith(_CONSTANT_PREFIX):
        return None
    try:
        fraction = float(name[len(_CONSTANT_PREFIX):])
    except ValueError:
        return None
    return fraction if 0.0 <= fraction <= 1.0 else None


def make_controller(name: str, env: Any, *, mpc_kwargs: Mapping[str, Any] | None = None,
                    logged_kwargs: Mapping[str, Any] | None = None, **kwargs: Any) -> Controller:
    """Controller ``name`` (a name of the table above) for ``env`` (an env, wrapped or not, or its task).

    ``kwargs`` go to the controller's constructor (e.g. ``on_above_c=`` for "thermostat"; the constants take
    none); ``mpc_kwargs`` go to the MPC's alone and ``logged_kwargs`` to "logged"'s alone (e.g. its
    ``excluded_days``), so one call can build any name (e.g. ``QUICK_MPC_KWARGS``).
    An unknown name, or arguments the controller does not take, raise ValueError naming them.
    """
    if name == MPC:
        factory, kwargs = model_predictive_control, {**(mpc_kwargs or {}), **kwargs}
    elif name == LOGGED:
        factory, kwargs = LoggedControl, {**(logged_kwargs or {}), **kwargs}
    elif name in RULES:
        factory = RULES[name]
    elif (fraction := _constant_fraction(name)) is not None and not kwargs:
        return ConstantPower(env, fraction)
    else:
        raise ValueError(f"unknown controller {name!r}: expected constant-<fraction in [0, 1]> (e.g. constant-0.2) "
                         f"or a baseline ({', '.join(CONTROLLER_NAMES)})")
    try:
        return factory(env, **kwargs)
    except TypeError as error:
        if kwargs and "argument" in str(error):
            raise ValueError(f"controller {name!r} does not accept {sorted(kwargs)}: {error}") from None
        raise
