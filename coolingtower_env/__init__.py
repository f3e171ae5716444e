"""coolingtower_env: the white-box induced-draft evaporative cooling tower ("the truth").

Importing the package registers the Gymnasium ids ``CoolingTower-v0`` (continuous fan
powers in kW), ``CoolingTowerDiscrete-v0`` (the paper's fan levels) and
``CoolingTowerSurrogate-v0`` (the same task with T_b predicted by a trained PhyLSTM_WF, from the
``surrogates`` package, imported only when that env is made), each with a native batched
``vector_entry_point``; and their ``-v1`` twins, the same envs with observation v1 (weather
forecasts, time to the next price change, weekday; :data:`coolingtower_env.task.OBSERVATION_VERSIONS`).
"""

import os

# The numba kernels' OpenMP threads otherwise spin after each parallel step and starve the
# learner (torch) of the second core: measured 4x slower PPO training on 2 cores. libgomp reads
# this when it loads, so it only helps if set before torch or numba start their threads; an
# explicit setting of the user's wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium as gym  # noqa: E402

from coolingtower_env.cooling_tower import CoolingTowerEnv, CoolingTowerVectorEnv  # noqa: E402
from coolingtower_env.info import info_datetime  # noqa: E402
from coolingtower_env.presets import PRESETS, TowerPreset, get_preset  # noqa: E402
from coolingtower_env.simulation import Trajectory, simulate  # noqa: E402
from coolingtower_env.task import OBSERVATION_VERSIONS  # noqa: E402
from coolingtower_env.weather import Weather, load_weather  # noqa: E402

__all__ = ["PRESETS", "REGISTERED_ENV_IDS", "TowerPreset", "Trajectory", "Weather", "get_preset", "info_datetime",
           "load_weather", "simulate", "CoolingTowerEnv", "CoolingTowerVectorEnv"]
__version__ = "0.1.0"


def _register() -> tuple[str, ...]:
    """Register every id (an id already in Gymnasium's registry is kept) and return them all."""
    truth = ("coolingtower_env.cooling_tower:CoolingTowerEnv", "coolingtower_env.cooling_tower:CoolingTowerVectorEnv")
    # A string entry point: coolingtower_env never imports surrogates (which builds on it).
    surrogate = ("surrogates.surrogate_env:CoolingTowerSurrogateEnv",
                 "surrogates.surrogate_env:CoolingTowerSurrogateVectorEnv")
    ids = []
    for version in OBSERVATION_VERSIONS:
        observation = {} if version == "v0" else {"observation": version}
        for name, (entry, vector_entry), kwargs in (("CoolingTower", truth, {}),
                                                     ("CoolingTowerDiscrete", truth, {"discrete": True}),
                                                     ("CoolingTowerSurrogate", surrogate, {})):
            env_id = f"{name}-{version}"
            ids.append(env_id)
            if env_id not in gym.registry:
                gym.register(env_id, entry_point=entry, vector_entry_point=vector_entry,
                             kwargs={**kwargs, **observation}, disable_env_checker=False)
    return tuple(ids)


REGISTERED_ENV_IDS = _register()
"""Every Gymnasium id this package registers (all envs, all versions): the ids a shared agent run may name."""
