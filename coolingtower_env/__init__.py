"""coolingtower_env: the white-box induced-draft evaporative cooling tower ("the truth").

Importing the package registers the Gymnasium ids ``CoolingTower-v0`` (continuous fan
powers in kW) and ``CoolingTowerDiscrete-v0`` (the paper's fan levels), each with a native
batched ``vector_entry_point``.
"""

import gymnasium as gym

from coolingtower_env.cooling_tower import CoolingTowerEnv, CoolingTowerVectorEnv
from coolingtower_env.presets import PRESETS, TowerPreset, get_preset
from coolingtower_env.simulation import Trajectory, simulate
from coolingtower_env.weather import Weather, load_weather

__all__ = ["PRESETS", "TowerPreset", "Trajectory", "Weather", "get_preset", "load_weather", "simulate",
           "CoolingTowerEnv", "CoolingTowerVectorEnv"]
__version__ = "0.1.0"


def _register() -> None:
    entry = "coolingtower_env.cooling_tower:CoolingTowerEnv"
    vector_entry = "coolingtower_env.cooling_tower:CoolingTowerVectorEnv"
    for env_id, kwargs in (("CoolingTower-v0", {}), ("CoolingTowerDiscrete-v0", {"discrete": True})):
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry, vector_entry_point=vector_entry, kwargs=kwargs,
                         disable_env_checker=False)


_register()
