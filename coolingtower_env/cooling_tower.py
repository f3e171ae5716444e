"""CoolingTower-v0: the white-box induced-draft evaporative cooling tower as a Gymnasium env.

The same module holds :class:`CoolingTowerVectorEnv`, its native batched twin (the
``vector_entry_point``), which advances all sub-envs in one compiled parallel call.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space
from gymnasium.vector.vector_env import AutoresetMode

from coolingtower_env import physics
from coolingtower_env.task import TowerTask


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
    | 2 | pressure_kpa | kPa | [30, 120] |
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

    ## Reward
    Default "cost" [EUR per step]: -(price x (fan energy + process energy)) - 500 EUR per K·h
    outside [9, 36] °C, where the process energy is k_proc (T_b - 9 °C)+ integrated over the
    step (k_proc = 0.0042/K x Q_p, 139 kW/K for the paper tower). The price paid is the one
    observed at the step's start. Variants "fan_energy" and "demand_response", see
    :mod:`coolingtower_env.rewards`; their terms are in ``info``.

    ## Starting state
    Midnight of a day drawn uniformly from the allowed days (all weather days less
    ``exclude_dates``), or ``reset(options={"start": "2017-07-01 06:00"})`` (date-like or minute
    index). T_b starts at the steady state Q_t = Q_p of the start minute's weather with both fans
    at P_max / 2 (``options={"basin_temp_c": ...}`` overrides it).

    ## Episode end
    ``terminated`` is always False. The env truncates after ``episode_days`` (default 1 day = 96
    steps); the episode length follows ``control_interval_s`` instead of a fixed TimeLimit.

    ## Arguments
    See :class:`coolingtower_env.task.TowerTask` for ``preset``, ``weather``, ``price``, ``reward``,
    ``control_interval_s``, ``physics_dt_s``, ``episode_days``, ``method``, ``process_heat_w``,
    ``exclude_dates``, ``start_dates``, ``discrete``; ``render_mode`` may be "rgb_array".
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
        self._weather_arrays = (np.ascontiguousarray(self.task.weather.dry_bulb_c),
                                np.ascontiguousarray(self.task.weather.hum_ratio),
                                np.ascontiguousarray(self.task.weather.pressure_pa))
        self._minute = 0
        self._basin_temp_c = 0.0
        self._steps = 0
        self._history: list[tuple[float, float, float, float]] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        minute, temp = self.task.resolve_start(options, self.np_random)
        mid_w = 500.0 * self.task.preset.fan_power_max_kw
        dry_bulb, hum_ratio, pressure = (array[minute] for array in self._weather_arrays)
        if temp is None:
            temp = physics.steady_basin_temp_c(mid_w, mid_w, dry_bulb, hum_ratio, pressure,
                                               self.task.process_heat_w, self.task.params)
        rate = physics.basin_temp_rate_k_s(temp, mid_w, mid_w, dry_bulb, hum_ratio, pressure,
                                           self.task.process_heat_w, self.task.params)
        self._minute, self._basin_temp_c, self._steps = minute, temp, 0
        self._start_plant(minute, temp)
        self._history = [(minute, temp, np.nan, np.nan)] if self.render_mode else []
        info = {"basin_temp_c": temp, "time": self.task.time_at(minute), "start_minute": minute}
        return self.task.observe(minute, temp, rate), info

    def step(self, action):
        fan_kw, clipped = self.task.fan_power_kw(action)
        task = self.task
        temp, heat, flow, excess_ks, violation_ks, rate = self._advance_plant(fan_kw)
        result = task.step_result(self._minute, fan_kw, bool(clipped), temp, heat, flow,
                                  excess_ks, violation_ks, rate)
        self._minute += task.control_minutes
        self._basin_temp_c = temp
        self._steps += 1
        result.info["time"] = task.time_at(self._minute)
        if self.render_mode:
            self._history.append((self._minute, temp, fan_kw[0], fan_kw[1]))
        truncated = self._steps >= task.episode_steps
        return task.observe(self._minute, temp, rate), float(result.reward), False, truncated, result.info

    def _start_plant(self, minute: int, basin_temp_c: float) -> None:
        """Hook for plants with internal state (the surrogate's model); the truth has none."""

    def _advance_plant(self, fan_kw: np.ndarray) -> tuple[float, float, float, float, float, float]:
        """One control interval with ``fan_kw`` held: (T_b [°C], mean Q_t [W], mean m_a [kg/s],
        (T_b - T_ref)+ [K·s], band violation [K·s], dT_b/dt at the end [K/s]), as
        :func:`coolingtower_env.physics.advance_control_step`."""
        task = self.task
        return physics.advance_control_step(
            self._basin_temp_c, fan_kw[0] * 1000.0, fan_kw[1] * 1000.0, task.air_table, task.pressure_pa,
            self._minute, task.n_physics_steps, task.physics_dt_s, task.process_heat_w,
            physics.METHODS[task.method], task.params, task.preset.basin_temp_min_c,
            task.preset.basin_temp_min_c, task.preset.basin_temp_max_c)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from coolingtower_env.plotting import episode_figure, figure_to_rgb

        minutes, temps, fan1, fan2 = (np.array(column) for column in zip(*self._history))
        figure = episode_figure(self.task.time_at(minutes.astype(np.int64)), temps, fan1, fan2,
                                self.task.price[minutes.astype(np.int64) % len(self.task.weather)],
                                self.task.preset)
        return figure_to_rgb(figure)


class CoolingTowerVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` cooling towers stepped together (numba ``prange`` over the sub-envs).

    Sub-env i seeded with ``seed + i`` reproduces ``CoolingTowerEnv`` seeded with ``seed + i``
    bit for bit. Autoreset mode SAME_STEP: a sub-env that truncates is reset within the same
    ``step``; its last observation is in ``infos["final_obs"]`` (object array, mask
    ``infos["_final_obs"]``) and that step's info in ``infos["final_info"]``. The other ``infos``
    entries are arrays over sub-envs holding the step's values for every sub-env.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, **task_kwargs: Any) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        task_kwargs.pop("render_mode", None)  # the native vector env does not render
        self.num_envs = int(num_envs)
        self.task = TowerTask(**task_kwargs)
        self.single_action_space = self.task.action_space
        self.single_observation_space = self.task.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.observation_names = self.task.observation_names
        self._weather_arrays = (np.ascontiguousarray(self.task.weather.dry_bulb_c),
                                np.ascontiguousarray(self.task.weather.hum_ratio),
                                np.ascontiguousarray(self.task.weather.pressure_pa))
        self._rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.num_envs)]
        self._minute = np.zeros(self.num_envs, dtype=np.int64)
        self._basin_temp_c = np.zeros(self.num_envs)
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._out = np.empty((self.num_envs, 6))

    def _reset_envs(self, index: np.ndarray, options: dict | None) -> tuple[np.ndarray, np.ndarray]:
        """Reset sub-envs ``index``; returns their (T_b, dT_b/dt) and stores the start state."""
        starts = [self.task.resolve_start(options, self._rngs[i]) for i in index]
        minute = np.array([start[0] for start in starts], dtype=np.int64)
        mid_w = np.full((len(index), 2), 500.0 * self.task.preset.fan_power_max_kw)
        dry_bulb, hum_ratio, pressure = (array[minute] for array in self._weather_arrays)
        heat = np.full(len(index), self.task.process_heat_w)
        temp = physics.steady_basin_temp_batch(mid_w, dry_bulb, hum_ratio, pressure, heat, self.task.params)
        for j, (_, given) in enumerate(starts):
            if given is not None:
                temp[j] = given
        rate = np.array([physics.basin_temp_rate_k_s(temp[j], mid_w[j, 0], mid_w[j, 1], dry_bulb[j],
                                                     hum_ratio[j], pressure[j], heat[j], self.task.params)
                         for j in range(len(index))])
        self._minute[index], self._basin_temp_c[index], self._steps[index] = minute, temp, 0
        self._start_plants(index, minute, temp)
        return temp, rate

    def _start_plants(self, index: np.ndarray, minute: np.ndarray, basin_temp_c: np.ndarray) -> None:
        """Hook for plants with internal state (the surrogate's model); the truth has none."""

    def _advance_plants(self, fan_kw: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`CoolingTowerEnv._advance_plant` for all sub-envs: six arrays of shape (num_envs,)."""
        task = self.task
        out = self._out
        physics.advance_control_step_batch(
            self._basin_temp_c, np.ascontiguousarray(fan_kw * 1000.0), task.air_table, task.pressure_pa, self._minute,
            task.n_physics_steps, task.physics_dt_s, task.process_heat_w, physics.METHODS[task.method],
            task.params, task.preset.basin_temp_min_c, task.preset.basin_temp_min_c,
            task.preset.basin_temp_max_c, out)
        return tuple(out[:, j].copy() for j in range(6))

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if seed is None or isinstance(seed, (int, np.integer)):
            super().reset(seed=None if seed is None else int(seed))
            seeds = [None] * self.num_envs if seed is None else [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or a list of {self.num_envs} seeds, got {len(seeds)}")
        # like SyncVectorEnv: sub-env i gets seed + i; an unseeded sub-env keeps its generator
        self._rngs = [self._rngs[i] if s is None else gym.utils.seeding.np_random(int(s))[0]
                      for i, s in enumerate(seeds)]
        index = np.arange(self.num_envs)
        temp, rate = self._reset_envs(index, options)
        infos = {"basin_temp_c": temp, "time": self.task.time_at(self._minute),
                 "start_minute": self._minute.copy()}
        return self.task.observe(self._minute, temp, rate), infos

    def step(self, actions):
        task = self.task
        fan_kw, clipped = task.fan_power_kw(actions, self.num_envs)
        temp, heat, flow, excess_ks, violation_ks, rate = self._advance_plants(fan_kw)
        result = task.step_result(self._minute, fan_kw, clipped, temp, heat, flow, excess_ks, violation_ks, rate)
        self._minute += task.control_minutes
        self._basin_temp_c[:] = temp
        self._steps += 1
        infos = {key: np.broadcast_to(value, (self.num_envs, *np.shape(value)[1:])).copy()
                 if np.ndim(value) else np.full(self.num_envs, value)
                 for key, value in result.info.items()}
        infos["time"] = task.time_at(self._minute)
        observations = task.observe(self._minute, temp, rate)
        rewards = np.asarray(result.reward, dtype=np.float64)
        truncations = self._steps >= task.episode_steps
        terminations = np.zeros(self.num_envs, dtype=bool)
        done = np.flatnonzero(truncations)
        if len(done):
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in done:
                final_obs[i] = observations[i].copy()
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[done] = True
            infos["final_info"] = {**{key: value.copy() for key, value in infos.items()},
                                   **{f"_{key}": mask.copy() for key in infos}}
            infos["final_obs"], infos["_final_obs"], infos["_final_info"] = final_obs, mask, mask.copy()
            new_temp, new_rate = self._reset_envs(done, None)
            observations[done] = task.observe(self._minute[done], new_temp, new_rate)
        return observations, rewards, terminations, truncations, infos
