"""CoolingTower-v0 (and -v1): the white-box induced-draft evaporative cooling tower as a Gymnasium env.

The same module holds :class:`CoolingTowerVectorEnv`, its native batched twin (the
``vector_entry_point``), which advances all sub-envs in one compiled parallel call.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space
from gymnasium.vector.vector_env import AutoresetMode

from coolingtower_env.tower import physics
from coolingtower_env.envs.autoreset import add_infos, parse_autoreset_mode, reset_mask_index
from coolingtower_env.envs.info import single_env_info
from coolingtower_env.envs.task import EpisodeWeather, PlantStep, TowerTask, physics_range_message


class CoolingTowerEnv(gym.Env):
    """Control the two fans of an induced-draft evaporative cooling tower.

    A process rejects heat Q_p (33 MW in the default "paper" preset) into the basin water;
    the fans draw ambient air through the tower and evaporative cooling removes Q_t.
    The basin temperature T_b follows C dT_b/dt = Q_p - Q_t (SPEC §2), integrated by RK4
    at 60 s steps with the action held for the 15-minute control interval.

    ## Action space
    ``Box(0, P_max, (2,), float32)``: electric power of fan 1 and fan 2 [kW]
    (P_max = 250 kW in the "paper" preset, 0.25 kW in "package"). Out-of-range values are
    clipped and ``info["action_clipped"]`` is True; NaN/inf or a wrong shape raise
    ValueError. ``CoolingTowerDiscrete-v0`` uses ``MultiDiscrete([5, 5])`` over the
    levels {0 (off), 100, 150, 200, 250} kW.

    ## Observation space
    ``Box(float32, (12,))``, names in ``env.unwrapped.observation_names``:

    | index | name | unit | range |
    |---|---|---|---|
    | 0 | dry_bulb_c | °C | [-70, 70] |
    | 1 | rel_humidity | - | [0, 1] |
    | 2 | pressure_kpa | kPa | [0, 120] |
    | 3 | wet_bulb_c | °C | [-70, 70] |
    | 4 | basin_temp_c | °C | [-100, 150] |
    | 5 | state_of_charge | - | k (T_b - T_b,min), [0, 16.2] inside the band |
    | 6 | rate_of_charge | - | k dT_b/dt [K/h] at the applied fans, (-inf, inf), typically [-10, 10] |
    | 7 | time_of_day_sin | - | [-1, 1] |
    | 8 | time_of_day_cos | - | [-1, 1] |
    | 9 | price_eur_per_mwh | EUR/MWh | (-inf, inf) |
    | 10 | price_in_1h_eur_per_mwh | EUR/MWh | (-inf, inf) |
    | 11 | price_in_4h_eur_per_mwh | EUR/MWh | (-inf, inf) |

    Weather and prices are those of the current minute; RoC after a step uses the fans just applied,
    at reset the mid fan power that defines the start state.

    Observation v1 (``CoolingTower-v1``, ``CoolingTowerDiscrete-v1``, ``CoolingTowerSurrogate-v1``, or
    ``observation="v1"``): ``Box(float32, (20,))``, v0's 12 columns and then

    | index | name | unit | range |
    |---|---|---|---|
    | 12 | dry_bulb_in_1h_c | °C | [-70, 70] |
    | 13 | dry_bulb_in_4h_c | °C | [-70, 70] |
    | 14 | wet_bulb_in_1h_c | °C | [-70, 70] |
    | 15 | wet_bulb_in_4h_c | °C | [-70, 70] |
    | 16 | hours_to_price_change | h | [0, 24] (24: no change within a day) |
    | 17 | next_price_eur_per_mwh | EUR/MWh | the price from that change on |
    | 18 | day_of_week | - | 0 (Monday) ... 6 (Sunday) |
    | 19 | is_weekend | - | 0 or 1 |

    The forecasts are perfect (read from the weather file, as the price forecasts are from the signal).
    Actions, reward, dynamics and starts are v0's, so scores of v0 and v1 agents compare directly.

    ## Weather variability
    ``weather_variability=WeatherVariability(...)`` (or a dict of its fields, e.g.
    ``{"dry_bulb_sigma_k": 1.0, "dew_point_sigma_k": 1.0, "tau_h": 24.0}``; default None = off) runs
    every episode in its own seeded Ornstein-Uhlenbeck perturbation of the dry bulb and dew point
    (:mod:`coolingtower_env.inputs.weather_variability`), drawn at reset from the env's generator: the
    observation, its forecasts, the start state and the plant all see the perturbed weather.

    ## Reward
    Default "cost" [EUR per step]: -(price x (fan energy + process energy)) - 500 EUR per K·h
    outside [9, 36] °C, where the process energy is k_proc (T_b - 9 °C)+ integrated over the
    step (k_proc = 0.0042/K x Q_p, 139 kW/K for the paper tower). The price paid is the one
    observed at the step's start. Variants "fan_energy" and "demand_response", see
    :mod:`coolingtower_env.envs.rewards`; their terms are in ``info``.

    ## Starting state
    Midnight of a day drawn uniformly from the allowed days (all weather days less
    ``exclude_dates``), or ``reset(options={"start": "2017-07-01 06:00"})`` (date-like or minute
    index). T_b starts at the steady state Q_t = Q_p of the start minute's weather with both fans
    at P_max / 2 (``options={"basin_temp_c": ...}`` overrides it).

    ## Episode end
    ``terminated`` is always False. The env truncates after ``episode_days`` (default 1 day = 96
    steps); the episode length follows ``control_interval_s`` instead of a fixed TimeLimit.
    It also truncates, with a warning and ``info["outside_physics_range"]`` True, after a step whose T_b
    ends outside the physics' range of validity, [-100, 80] °C
    (:data:`~coolingtower_env.envs.task.PHYSICS_BASIN_RANGE_C`): below, the psychrometric fits end; above,
    the saturated air at the hot water holds more than 0.5 kg of water per kg of dry air, which the
    enthalpy-potential heat rejection does not describe, and towards the boiling point its humidity ratio
    diverges until T_b turns NaN (the observation then reads the Box's hot end). Such a state only comes of
    fans held (nearly) off for hours on a tower whose free convection cannot carry the load, as a
    calibrated plant's can; a reset's ``options["basin_temp_c"]`` outside the range is refused.

    ## Info
    The same keys at reset and after every step, each a number, a flag or a fixed-shape array, so that
    generic clients (TorchRL, skrl, Gymnasium's vector envs) infer one spec from any of them
    (:mod:`coolingtower_env.envs.info` says why each choice):

    - ``time`` (int64): the current minute, in minutes since the Unix epoch;
      :func:`coolingtower_env.info_datetime` gives its ``datetime64[m]``. ``start_minute`` (int64): the
      episode's start as a weather minute index.
    - the step's ``fan_power_kw`` (applied, per fan), ``action_clipped``, ``air_flow_kg_s``,
      ``heat_rejection_w`` and ``process_heat_w`` (step means; ``process_heat_w`` the load as given, as the
      reward's process energy takes it: with a preset's load meter, ``load_scale`` and ``load_offset_w``, the
      water takes max(scale Q + offset, 0) of it), ``price_eur_per_mwh`` (paid),
      ``fan_energy_kwh``, ``process_energy_kwh``, ``cost_eur``, ``violation_kh`` and the reward's terms:
      0 (False) at reset, where nothing was applied yet.
    - ``basin_temp_c`` and ``basin_temp_rate_k_per_h``: T_b and dT_b/dt now, unclipped (at reset the start
      state's, the rate at mid fan power).
    - ``outside_physics_range`` (bool): the step's T_b left the physics' range of validity (Episode end);
      False at reset.

    ## Arguments
    See :class:`coolingtower_env.envs.task.TowerTask` for ``preset``, ``weather``, ``price``, ``reward``,
    ``control_interval_s``, ``physics_dt_s``, ``episode_days``, ``method``, ``process_heat_w``,
    ``exclude_dates``, ``start_dates``, ``discrete``, ``observation``, ``weather_variability``; ``render_mode``
    may be "rgb_array".
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **task_kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        self.task = TowerTask(**task_kwargs)
        self.action_space = self.task.action_space
        self.observation_space = self.task.observation_space
        self.observation_names = self.task.observation_names
        self._minute = 0
        self._start_minute = 0
        self._basin_temp_c = 0.0
        self._steps = 0
        self._episode: EpisodeWeather | None = None
        self._history: list[tuple[float, float, float, float]] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        minute, temp = self.task.resolve_start(options, self.np_random)
        self._episode = self.task.episode_weather(minute, self.np_random)
        mid_w = 500.0 * self.task.preset.fan_power_max_kw
        if self._episode is None:
            dry_bulb, hum_ratio, pressure, heat = self.task.inlet_conditions(minute)
        else:
            dry_bulb, hum_ratio, pressure, heat = self._episode.inlet_weather(minute)
        if temp is None:
            temp = physics.steady_basin_temp_c(mid_w, mid_w, dry_bulb, hum_ratio, pressure, heat, self.task.params)
        rate = physics.basin_temp_rate_k_s(temp, mid_w, mid_w, dry_bulb, hum_ratio, pressure, heat, self.task.params)
        self._minute, self._start_minute, self._basin_temp_c, self._steps = minute, minute, temp, 0
        self._start_plant(minute, temp)
        self._history = [(minute, temp, np.nan, np.nan)] if self.render_mode else []
        info = single_env_info({**self.task.reset_info(minute, temp, rate),
                                **{key: value[0] for key, value in self._plant_reset_infos(1).items()}})
        return self.task.observe(minute, temp, rate, self._exogenous()), info

    def _exogenous(self) -> np.ndarray | None:
        """The current minute's row of the episode's perturbed exogenous table; None: the year's."""
        return None if self._episode is None else self._episode.obs_table[self._episode.row(self._minute)]

    def _weather_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """(inlet-air table, pressure [Pa], process heat [W], the current minute's row in them): the
        episode's or the year's."""
        if self._episode is None:
            return self.task.air_table, self.task.pressure_pa, self.task.process_heat_w, self._minute
        episode = self._episode
        return episode.air_table, episode.weather.pressure_pa, episode.process_heat_w, episode.row(self._minute)

    def step(self, action):
        fan_kw, clipped = self.task.fan_power_kw(action)
        task = self.task
        if self._episode is not None and self._steps >= task.episode_steps:
            raise gym.error.ResetNeeded("the episode was truncated and its perturbed weather (weather_variability) "
                                        "ends with it: call reset()")
        plant = self._advance_plant(fan_kw)
        result = task.step_result(self._minute, fan_kw, bool(clipped), plant, self._start_minute)
        info = single_env_info({**result.info, **{key: value[0] for key, value
                                                  in self._plant_infos(fan_kw[None, :]).items()}})
        self._minute += task.control_minutes
        self._basin_temp_c = plant.basin_temp_c
        self._steps += 1
        if self.render_mode:
            self._history.append((self._minute, plant.basin_temp_c, fan_kw[0], fan_kw[1]))
        truncated = self._steps >= task.episode_steps
        if info["outside_physics_range"]:
            truncated = True
            warnings.warn(physics_range_message(plant.basin_temp_c, task.time_at(self._minute)), stacklevel=2)
        observation = task.observe(self._minute, plant.basin_temp_c, plant.rate_k_s, self._exogenous())
        return observation, float(result.reward), False, truncated, info

    def _start_plant(self, minute: int, basin_temp_c: float) -> None:
        """Hook for plants with internal state (the surrogate's model); the truth has none."""

    def _plant_infos(self, fan_kw: np.ndarray) -> dict[str, np.ndarray]:
        """Hook for a plant's own step infos, arrays of length 1 (applied fans ``fan_kw`` [kW], shape
        (1, n_fans)); the truth has none."""
        return {}

    def _plant_reset_infos(self, count: int) -> dict[str, np.ndarray]:
        """Hook for a plant's own infos at a reset of ``count`` towers (the keys of :meth:`_plant_infos`)."""
        return {}

    def _advance_plant(self, fan_kw: np.ndarray) -> PlantStep:
        """One control interval with ``fan_kw`` held, as :func:`coolingtower_env.tower.physics.advance_control_step`."""
        task = self.task
        air_table, pressure_pa, process_heat_w, row = self._weather_tables()
        return PlantStep(*physics.advance_control_step(
            self._basin_temp_c, fan_kw[0] * 1000.0, fan_kw[1] * 1000.0, air_table, pressure_pa,
            row, task.n_physics_steps, task.physics_dt_s, process_heat_w,
            physics.METHODS[task.method], task.params, task.preset.basin_temp_min_c,
            task.preset.basin_temp_min_c, task.preset.basin_temp_max_c))

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from coolingtower_env.envs.render import episode_figure
        from coolingtower_env.utils.figures import figure_to_rgb

        minutes, temps, fan1, fan2 = (np.array(column) for column in zip(*self._history))
        figure = episode_figure(self.task.time_at(minutes.astype(np.int64)), temps, fan1, fan2,
                                self.task.price[minutes.astype(np.int64) % len(self.task.weather)],
                                self.task.preset)
        return figure_to_rgb(figure)


class CoolingTowerVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` cooling towers stepped together (numba ``prange`` over the sub-envs).

    Sub-env i seeded with ``seed + i`` reproduces ``CoolingTowerEnv`` seeded with ``seed + i``
    bit for bit in every autoreset mode, and the whole env reproduces Gymnasium's
    ``SyncVectorEnv`` of single envs (``gym.make_vec(..., vectorization_mode="sync",
    vector_kwargs={"autoreset_mode": mode})``): observations, rewards, flags and ``infos``.

    ``autoreset_mode`` (an :class:`~gymnasium.vector.AutoresetMode` or its value, also in
    ``metadata["autoreset_mode"]``):

    - ``NEXT_STEP`` (default): the step after a sub-env's episode ended resets it; that step
      ignores its action and gives reward 0, ``terminated`` and ``truncated`` False and the reset's
      observation and infos. The default because it is Gymnasium's (SyncVectorEnv and
      AsyncVectorEnv default to it) and Gymnasium's observation wrappers (``TransformObservation``,
      ``NormalizeObservation``, ...) refuse SAME_STEP.
    - ``SAME_STEP``: a sub-env whose episode ends is reset within the same ``step``; its last
      observation is in ``infos["final_obs"]`` (object array) and that step's infos in
      ``infos["final_info"]`` (masks ``_final_obs``, ``_final_info``), its top-level entries are
      the reset's. SB3 works this way: :class:`coolingtower_env.envs.sb3.SB3VecEnv` requires it.
    - ``DISABLED``: no automatic reset; reset finished sub-envs with
      ``reset(options={"reset_mask": mask})`` before the next step (else ``ResetNeeded``).

    ``infos`` are laid out as SyncVectorEnv's: one array over sub-envs per key and a bool mask
    ``infos["_<key>"]`` of the sub-envs that have it (the others hold zero). Every key is in every
    info (the single env's layout), so in NEXT_STEP and SAME_STEP every mask is all True.
    Actions of sub-envs being reset are ignored but still checked.

    Args:
        num_envs: number of sub-envs (towers).
        autoreset_mode: NEXT_STEP (default), SAME_STEP or DISABLED, as above.
        **task_kwargs: as CoolingTower-v0 (:class:`coolingtower_env.envs.task.TowerTask`).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **task_kwargs: Any) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        task_kwargs.pop("render_mode", None)  # the native vector env does not render
        self.num_envs = int(num_envs)
        self.task = TowerTask(**task_kwargs)
        self.single_action_space = self.task.action_space
        self.single_observation_space = self.task.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.observation_names = self.task.observation_names
        self._rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.num_envs)]
        self._minute = np.zeros(self.num_envs, dtype=np.int64)
        self._start_minute = np.zeros(self.num_envs, dtype=np.int64)
        self._basin_temp_c = np.zeros(self.num_envs)
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._out = np.empty((self.num_envs, physics.N_STEP_RESULTS))
        # a reset of some sub-envs (options["reset_mask"]) returns the others' last observations
        self._observations = np.zeros(self.observation_space.shape, dtype=self.observation_space.dtype)
        # episodes that ended in the last step: NEXT_STEP resets them in the next, DISABLED waits for reset()
        self._ended = np.zeros(self.num_envs, dtype=bool)
        # with weather_variability: each sub-env's episode weather, stacked so that one kernel call reads
        # sub-env i's rows at i x window + (minute - first minute)
        self._episodes: list[EpisodeWeather | None] = [None] * self.num_envs
        self._stacked: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._first_minute = np.zeros(self.num_envs, dtype=np.int64)

    def _reset_envs(self, index: np.ndarray, options: dict | None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Reset sub-envs ``index`` and store their start state; returns their observations and
        reset infos (arrays over ``index``, the single env's reset info per sub-env)."""
        starts = [self.task.resolve_start(options, self._rngs[i]) for i in index]
        minute = np.array([start[0] for start in starts], dtype=np.int64)
        mid_w = np.full((len(index), 2), 500.0 * self.task.preset.fan_power_max_kw)
        if self.task.weather_variability is None:
            dry_bulb, hum_ratio, pressure, heat = self.task.inlet_conditions(minute)
        else:
            dry_bulb, hum_ratio, pressure, heat = self._start_episodes(index, minute)
        temp = physics.steady_basin_temp_batch(mid_w, dry_bulb, hum_ratio, pressure, heat, self.task.params)
        for j, (_, given) in enumerate(starts):
            if given is not None:
                temp[j] = given
        rate = np.array([physics.basin_temp_rate_k_s(temp[j], mid_w[j, 0], mid_w[j, 1], dry_bulb[j],
                                                     hum_ratio[j], pressure[j], heat[j], self.task.params)
                         for j in range(len(index))])
        self._minute[index], self._basin_temp_c[index], self._steps[index] = minute, temp, 0
        self._start_minute[index] = minute
        self._start_plants(index, minute, temp)
        infos = {**self.task.reset_info(minute, temp, rate), **self._plant_reset_infos(len(index))}
        return self.task.observe(minute, temp, rate, self._exogenous(index)), infos

    def _start_episodes(self, index: np.ndarray, minute: np.ndarray) -> tuple[np.ndarray, ...]:
        """Draw the perturbed weather of sub-envs ``index`` starting at ``minute`` (each from its own
        generator, as the single env does) into the stacked tables; returns their start (T_db, W, p, Q_p)."""
        episodes = [self.task.episode_weather(int(start), self._rngs[i]) for i, start in zip(index, minute)]
        if self._stacked is None:
            window = episodes[0].n_minutes
            self._stacked = (np.empty((self.num_envs, window, 2)), np.empty((self.num_envs, window)),
                             np.empty((self.num_envs, window)),
                             np.empty((self.num_envs, window, episodes[0].obs_table.shape[1]), dtype=np.float32))
        air, pressure, heat, exogenous = self._stacked
        start = np.empty((4, len(index)))
        for j, (i, episode) in enumerate(zip(index, episodes)):
            self._episodes[i] = episode
            self._first_minute[i] = episode.first_minute
            air[i], pressure[i], heat[i] = episode.air_table, episode.weather.pressure_pa, episode.process_heat_w
            exogenous[i] = episode.obs_table
            start[:, j] = episode.inlet_weather(minute[j])
        return start[0], start[1], start[2], start[3]

    def _exogenous(self, index: np.ndarray) -> np.ndarray | None:
        """Sub-envs ``index``' rows of their episodes' exogenous tables at their current minutes; None: the year's."""
        if self._stacked is None:
            return None
        return self._stacked[3][index, self._minute[index] - self._first_minute[index]]

    def _weather_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(inlet-air table, pressure [Pa], process heat [W], each sub-env's row in them now): the stacked
        episodes' or the year's."""
        if self._stacked is None:
            return self.task.air_table, self.task.pressure_pa, self.task.process_heat_w, self._minute
        air, pressure, heat, _ = self._stacked
        window = pressure.shape[1]
        rows = np.arange(self.num_envs) * window + (self._minute - self._first_minute)
        return air.reshape(-1, 2), pressure.reshape(-1), heat.reshape(-1), rows

    def _start_plants(self, index: np.ndarray, minute: np.ndarray, basin_temp_c: np.ndarray) -> None:
        """Hook for plants with internal state (the surrogate's model); the truth has none."""

    def _advance_plants(self, fan_kw: np.ndarray) -> PlantStep:
        """:meth:`CoolingTowerEnv._advance_plant` for all sub-envs: arrays of shape (num_envs,)."""
        task = self.task
        out = self._out
        air_table, pressure_pa, process_heat_w, rows = self._weather_tables()
        physics.advance_control_step_batch(
            self._basin_temp_c, np.ascontiguousarray(fan_kw * 1000.0), air_table, pressure_pa, rows,
            task.n_physics_steps, task.physics_dt_s, process_heat_w, physics.METHODS[task.method],
            task.params, task.preset.basin_temp_min_c, task.preset.basin_temp_min_c,
            task.preset.basin_temp_max_c, out)
        return PlantStep(*(out[:, j].copy() for j in range(physics.N_STEP_RESULTS)))

    def _plant_infos(self, fan_kw: np.ndarray) -> dict[str, np.ndarray]:
        """Hook for a plant's own step infos (arrays over sub-envs, given the applied fans [kW]); the truth has none."""
        return {}

    def _plant_reset_infos(self, count: int) -> dict[str, np.ndarray]:
        """Hook for a plant's own infos at a reset of ``count`` sub-envs (the keys of :meth:`_plant_infos`)."""
        return {}

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if seed is None or isinstance(seed, (int, np.integer)):
            super().reset(seed=None if seed is None else int(seed))
            seeds = [None] * self.num_envs if seed is None else [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or a list of {self.num_envs} seeds, got {len(seeds)}")
        options = dict(options or {})
        reset_mask = options.pop("reset_mask", None)
        index = np.arange(self.num_envs) if reset_mask is None else reset_mask_index(reset_mask, self.num_envs)
        # like SyncVectorEnv: sub-env i gets seed + i; an unseeded sub-env keeps its generator
        for i in index:
            if seeds[i] is not None:
                self._rngs[i] = gym.utils.seeding.np_random(int(seeds[i]))[0]
        observations, reset_infos = self._reset_envs(index, options)
        self._observations[index] = observations
        self._ended[index] = False
        return self._observations.copy(), add_infos({}, reset_infos, index, self.num_envs)

    def step(self, actions):
        if self.autoreset_mode is AutoresetMode.DISABLED and self._ended.any():
            ended = np.flatnonzero(self._ended)
            raise gym.error.ResetNeeded(
                f"{len(ended)} sub-env(s) ended (first {ended[:5].tolist()}) and autoreset_mode is DISABLED: "
                "reset them with reset(options={'reset_mask': mask}) before the next step")
        task = self.task
        fan_kw, clipped = task.fan_power_kw(actions, self.num_envs)
        plant = self._advance_plants(fan_kw)
        result = task.step_result(self._minute, fan_kw, clipped, plant, self._start_minute.copy())
        self._minute += task.control_minutes
        self._basin_temp_c[:] = plant.basin_temp_c
        self._steps += 1
        step_infos = {key: np.broadcast_to(value, (self.num_envs, *np.shape(value)[1:])).copy()
                      if np.ndim(value) else np.full(self.num_envs, value)
                      for key, value in result.info.items()}
        step_infos.update(self._plant_infos(fan_kw))
        observations = task.observe(self._minute, plant.basin_temp_c, plant.rate_k_s,
                                    self._exogenous(np.arange(self.num_envs)))
        rewards = np.array(result.reward, dtype=np.float64)
        terminations = np.zeros(self.num_envs, dtype=bool)
        outside = np.asarray(result.info["outside_physics_range"])
        truncations = (self._steps >= task.episode_steps) | outside
        if outside.any():
            first = int(np.flatnonzero(outside)[0])
            others = f" (and {int(outside.sum()) - 1} more)" if outside.sum() > 1 else ""
            warnings.warn(f"sub-env {first}{others}: " + physics_range_message(plant.basin_temp_c[first], task.time_at(self._minute[first])),
                          stacklevel=2)
        infos = self._autoreset(observations, rewards, terminations, truncations, step_infos)
        self._observations[:] = observations
        return observations, rewards, terminations, truncations, infos

    def _autoreset(self, observations: np.ndarray, rewards: np.ndarray, terminations: np.ndarray,
                   truncations: np.ndarray, step_infos: dict[str, np.ndarray]) -> dict[str, Any]:
        """Apply the autoreset mode to a step's results (the arrays in place); returns the step's infos."""
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            restart = self._ended
            rewards[restart], terminations[restart], truncations[restart] = 0.0, False, False
        elif self.autoreset_mode is AutoresetMode.SAME_STEP:
            restart = terminations | truncations
        else:
            restart = np.zeros(self.num_envs, dtype=bool)
        index = np.flatnonzero(restart)
        same_step = self.autoreset_mode is AutoresetMode.SAME_STEP
        infos = self._final_infos(observations, step_infos, index) if same_step and len(index) else {}
        add_infos(infos, step_infos, np.flatnonzero(~restart), self.num_envs)
        if len(index):
            observations[index], reset_infos = self._reset_envs(index, None)
            add_infos(infos, reset_infos, index, self.num_envs)
        self._ended = terminations | truncations
        return infos

    def _final_infos(self, observations: np.ndarray, step_infos: dict[str, np.ndarray],
                     index: np.ndarray) -> dict[str, Any]:
        """SAME_STEP's record of the sub-envs ``index`` whose episodes end in this step, before their
        reset: ``final_obs`` (an object array of observations) and ``final_info``, with masks."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in index:
            final_obs[i] = observations[i].copy()
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[index] = True
        return {"final_obs": final_obs, "_final_obs": mask,
                "final_info": add_infos({}, step_infos, index, self.num_envs), "_final_info": mask.copy()}
