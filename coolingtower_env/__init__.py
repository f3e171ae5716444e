"""coolingtower_env: the white-box induced-draft evaporative cooling tower ("the truth").

Importing the package registers the Gymnasium ids ``CoolingTower-v0`` (continuous fan
powers in kW), ``CoolingTowerDiscrete-v0`` (the paper's fan levels) and
``CoolingTowerSurrogate-v0`` (the same task with T_b predicted by a trained PhyLSTM_WF, from the
``surrogates`` package, imported only when that env is made), each with a native batched
``vector_entry_point``; their ``-v1`` twins, the same envs with observation v1 (weather forecasts, time
to the next price change, weekday; :data:`coolingtower_env.envs.task.OBSERVATION_VERSIONS`), the
recommended one; and ``CoolingTowerLoad-v0``, ``CoolingTowerDiscreteLoad-v0`` and
``CoolingTowerSurrogateLoad-v0``, observation v1 plus the process load (named apart: it is no successor of
v1; :mod:`coolingtower_env.envs.ids`), also under their old ids ``CoolingTower-v2`` and so on.
"""

import os

# The numba kernels' OpenMP threads otherwise spin after each parallel step and starve the
# learner (torch) of the second core: measured 4x slower PPO training on 2 cores. libgomp reads
# this when it loads, so it only helps if set before torch or numba start their threads; an
# explicit setting of the user's wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# numba's cache of the kernels follows all their sources, not only the file of each (the module docstring)
from coolingtower_env.utils.kernel_cache import configure_kernel_cache  # noqa: E402

configure_kernel_cache()

import gymnasium as gym  # noqa: E402

from coolingtower_env.envs.ids import ENV_NAMES, LEGACY_ENV_IDS, env_id  # noqa: E402
from coolingtower_env.envs.observations import OBSERVATION_VERSIONS  # noqa: E402
from coolingtower_env.utils.lazy import lazy_attributes  # noqa: E402
from coolingtower_env.version import __version__  # noqa: E402

# The public names, each loaded from its module on first use (PEP 562): importing the package only
# registers the ids, so that a vector worker or `coolingtower --help` does not pay for scipy and pandas.
_PUBLIC = {
    "CoolingTowerEnv": "coolingtower_env.envs.cooling_tower",
    "CoolingTowerVectorEnv": "coolingtower_env.envs.cooling_tower",
    "SB3VecEnv": "coolingtower_env.envs.sb3",
    "info_datetime": "coolingtower_env.envs.info",
    "PRESETS": "coolingtower_env.tower.presets",
    "TowerPreset": "coolingtower_env.tower.presets",
    "get_preset": "coolingtower_env.tower.presets",
    "load_preset": "coolingtower_env.tower.presets",
    "save_preset": "coolingtower_env.tower.presets",
    "Trajectory": "coolingtower_env.tower.simulation",
    "simulate": "coolingtower_env.tower.simulation",
    "Weather": "coolingtower_env.inputs.weather",
    "load_weather": "coolingtower_env.inputs.weather",
    "generate_dataset": "coolingtower_env.data.generate",
    "load_dataset": "coolingtower_env.data.format",
    "save_dataset": "coolingtower_env.data.format",
    "import_log": "coolingtower_env.plant.log_import",
    "write_synthetic_plant": "coolingtower_env.plant.synthetic",
}
__all__ = ["OBSERVATION_VERSIONS", "REGISTERED_ENV_IDS", "__version__", *_PUBLIC]


__getattr__, __dir__ = lazy_attributes(__name__, _PUBLIC)


def _register() -> tuple[str, ...]:
    """Register every id (an id already in Gymnasium's registry is kept) and return them all."""
    truth = ("coolingtower_env.envs.cooling_tower:CoolingTowerEnv", "coolingtower_env.envs.cooling_tower:CoolingTowerVectorEnv")
    # A string entry point: coolingtower_env never imports surrogates (which builds on it).
    surrogate = ("surrogates.surrogate_env:CoolingTowerSurrogateEnv",
                 "surrogates.surrogate_env:CoolingTowerSurrogateVectorEnv")
    entries = dict(zip(ENV_NAMES, ((truth, {}), (truth, {"discrete": True}), (surrogate, {}))))
    ids = []
    for version in OBSERVATION_VERSIONS:
        observation = {} if version == "v0" else {"observation": version}
        for name, ((entry, vector_entry), kwargs) in entries.items():
            ids.append(env_id(name, version))
            if ids[-1] not in gym.registry:
                gym.register(ids[-1], entry_point=entry, vector_entry_point=vector_entry,
                             kwargs={**kwargs, **observation}, disable_env_checker=False)
    for legacy, current in LEGACY_ENV_IDS.items():
        ids.append(legacy)
        if legacy not in gym.registry:
            spec = gym.registry[current]
            gym.register(legacy, entry_point=spec.entry_point, vector_entry_point=spec.vector_entry_point,
                         kwargs=dict(spec.kwargs), disable_env_checker=False)
            # Gymnasium warns on CoolingTower-v1 "out of date, upgrade to v2" whenever a CoolingTower-v2 is
            # registered (it takes the highest version of a name for the successor), but the old -v2 id is
            # another observation, not v1's successor. Its spec's name is the one field that lookup reads:
            # renamed, the old id still makes (by its id) and no -v1 warns. A warnings filter could not do
            # this: `simplefilter("always")` in the user's code overrides it.
            gym.registry[legacy].name = f"{legacy} (the old id of {current})"
    return tuple(ids)


REGISTERED_ENV_IDS = _register()
"""Every Gymnasium id this package registers (all envs, all versions, and the legacy ids of
:data:`coolingtower_env.envs.ids.LEGACY_ENV_IDS`): the ids a shared agent run may name."""
