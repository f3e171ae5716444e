"""Shadow mode: a trained agent beside the plant's own control over a window of the plant's log.

    coolingtower advise --agent runs/plant/agents --plant-log data/plant.parquet \
        --preset runs/plant/calibration/preset.json --out runs/plant/advise          # the held-out days
    coolingtower advise --agent "$RUN" --plant-log data/plant.parquet --preset runs/plant/calibration/preset.json \
        --from 2017-08-01 --to 2017-08-08 --out runs/plant/advise_august

For each 15-minute step of the window: the fan powers the agent would have set, next to those the plant's
BMS set (``logged``, :mod:`agents.logged`: each fan's mean logged power over the step), and the cost [EUR]
and T_b [°C] the plant's truth env predicts under each. The truth env is the calibrated white box of the
observation the agent was trained for (``CoolingTowerLoad-v0`` for an agent of ``CoolingTowerSurrogateLoad-v0``
or ``CoolingTowerLoad-v0``) on the log (``plant_log``), with the preset, the agent's tariff and the
calibration's excluded spans (``plant_exclude``, as the benchmark builds it).

How the truth env runs (the choice, and why): two closed-loop rollouts of the truth env over the window,
one under the agent's actions and one under the logged ones, day by day: each day starts at its midnight
from the env's shared start state (the steady state of its first minute at mid fan power) with the
controller reset, as :func:`agents.evaluation.run_on_days` runs a day for ``closed-loop`` and the benchmark.
Each controller so reacts to the basin its own actions produced, and the totals of a window of whole days
are those of ``coolingtower closed-loop`` (its truth columns) and of the benchmark on the same days. The
measured T_b is shown beside them, not fed in: the logged rollout differs from it by the calibration's error
and, early in each day, by the start state (:func:`agents.fidelity.logged_replay.replay_agreement` measures
both). A window whose ends are not midnights still runs its days from midnight (the state at ``start`` is the
closed loop's, not a restart); only the steps that start inside [start, stop) are reported.

Days: every day the window touches must be a whole day inside one segment of the log (a day across a gap
cannot run from midnight); a day the calibration excluded (``excluded_days.json`` next to the preset file,
:func:`surrogates.exclusion.preset_exclusions`) is skipped, since the env does not describe the plant there,
and :attr:`Advice.skipped_days` names it. Default window: the log's last segment (the held-out days of
:func:`agents.evaluation.plant_days`).

Files of :func:`write_advice` (each atomic): ``advise.csv`` (one row per step, :data:`STEP_COLUMNS`),
``totals.csv`` (one row per controller: :func:`agents.kpi.kpis` of its steps and the share of steps outside
the log's support, ``info["outside_log_range"]``: :func:`agents.kpi.outside_log_shares`) and ``advise.png``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.control import control_spec, controller_days
from agents.controllers import LOGGED, make_controller
from agents.evaluation import env_id, plant_days, run_on_days
from agents.fidelity.logged_replay import logged_basin_temp_c
from agents.kpi import EpisodeLog, kpis, markdown_table, outside_log_shares
from surrogates.exclusion import preset_excluded_days
from coolingtower_env.envs.ids import LOAD_OBSERVATION, observation_of
from coolingtower_env.plant.log_source import covered_start_minutes, describe_days
from coolingtower_env.utils.figures import pyplot, save_figure
from coolingtower_env.utils.files import atomic_write

__all__ = ["AGENT", "CONTROLLERS", "STEP_COLUMNS", "TOTAL_COLUMNS", "Advice", "advise", "check_agent_fits",
           "totals_text", "write_advice"]

AGENT = "agent"
"""The agent's prefix in :data:`STEP_COLUMNS` and its row in the totals (its run's name is :attr:`Advice.agent`)."""
CONTROLLERS = (LOGGED, AGENT)
"""The two rollouts: the plant's own control and the agent."""
_PER_CONTROLLER = ("fan1_kw", "fan2_kw", "basin_temp_c", "cost_eur", "fan_energy_kwh", "violation_kh",
                   "outside_log_range")
STEP_COLUMNS = ("time", "day", "price_eur_per_mwh", "measured_basin_temp_c",
                *(f"{controller}_{field}" for controller in CONTROLLERS for field in _PER_CONTROLLER))
"""advise.csv's columns: ``time`` the step's start (the 15 minutes it advises for), ``day`` its run's day, the price
[EUR/MWh], the T_b the log holds at the step's end [°C], and per controller (``logged_``, ``agent_``) the applied
fan powers [kW], the truth's T_b at the step's end [°C], cost [EUR], fan energy [kWh], band violation [K·h] and
whether the step lies outside the log's support (0/1, :mod:`coolingtower_env.plant.support`)."""
TOTAL_COLUMNS = ("controller", "cost_eur", "fan_energy_mwh", "process_energy_mwh", "violation_kh", "reward_sum",
                 "steps", "outside_log_steps", "outside_log_share")
"""totals.csv's columns: the window's totals per controller, and its steps outside the log's support (share 0-1)."""
_FAN_RANGE_ATOL_KW = 1e-3
"""How far (kW) an agent's fan bounds may be from the plant env's: agent.json stores them from float32."""


@dataclasses.dataclass
class Advice:
    """What :func:`advise` measured.

    Attributes:
        steps: one row per step of the window (:data:`STEP_COLUMNS`).
        totals: one row per controller (:data:`TOTAL_COLUMNS`), ``logged`` first.
        agent: the agent's name (its run).
        env_id: the truth env's id.
        start, stop: the window [start, stop) (datetime64[m]).
        days: the days run; skipped_days: those of the window the calibration excluded.
        preset: the env's tower preset (the band, for the figure).
    """

    steps: pd.DataFrame
    totals: pd.DataFrame
    agent: str
    env_id: str
    start: np.datetime64
    stop: np.datetime64
    days: list[str]
    skipped_days: list[str]
    preset: Any

    @property
    def saving_eur(self) -> float:
        """What the agent saves against ``logged`` over the window [EUR] (negative: it costs more)."""
        cost = self.totals.set_index("controller")["cost_eur"]
        return float(cost[LOGGED] - cost[AGENT])

    @property
    def saving_pct(self) -> float:
        """:attr:`saving_eur` in % of ``logged``'s cost (NaN if that is 0)."""
        logged = float(self.totals.set_index("controller").loc[LOGGED, "cost_eur"])
        return 100.0 * self.saving_eur / logged if logged else math.nan


def _fan_bounds_kw(env: Any) -> tuple[float, float]:
    """An env's action bounds per fan [kW] (the same for every fan)."""
    task = env.unwrapped.task
    return float(task.fan_low_kw), float(task.fan_high_kw)


def check_agent_fits(agent: Any, envs: Mapping[str, Any]) -> str:
    """The ``fan_range`` (a key of ``envs``: the plant's truth env built with that ``fan_range``, e.g. "preset" and
    "log") whose env ``agent`` (:class:`agents.rl.controller.AgentController`) fits; ValueError naming the field
    unless its ``env_id`` has the load observation (v2, the ``...Load-v0`` ids: a plant's load moves), its
    ``observation`` the envs' shape, ``n_fans`` the plant's, and its fan bounds (``fan_power_low_kw`` and
    ``fan_power_high_kw`` of its agent.json) those of one of the envs (else it was trained for another plant)."""
    trained_on = getattr(agent, "env_id", None)
    if trained_on is None:
        raise ValueError(f"env_id: agent {agent!r} records no env id; advise runs agents of train-agent --plant-log")
    version = observation_of(trained_on)
    if version != LOAD_OBSERVATION:
        raise ValueError(f"env_id: agent {agent.name} was trained on {trained_on} (observation {version}), which does "
                         f"not observe the plant's load; a plant's agent has observation {LOAD_OBSERVATION} (the "
                         "...Load-v0 ids: train-agent --plant-log, whose default it is)")
    env = next(iter(envs.values()))
    shape = tuple(env.observation_space.shape)
    if tuple(agent.observation_shape) != shape:
        raise ValueError(f"observation: agent {agent.name} takes observations of shape "
                         f"{tuple(agent.observation_shape)}, the plant's env gives {shape}")
    n_fans = control_spec(env).n_fans
    if len(agent.low_kw) != n_fans:
        raise ValueError(f"n_fans: agent {agent.name} sets {len(agent.low_kw)} fan(s), the plant has {n_fans}")
    low, high = np.asarray(agent.low_kw, dtype=np.float64), np.asarray(agent.high_kw, dtype=np.float64)
    for fan_range, candidate in envs.items():
        range_low, range_high = _fan_bounds_kw(candidate)
        if np.allclose(low, range_low, atol=_FAN_RANGE_ATOL_KW, rtol=0) and \
                np.allclose(high, range_high, atol=_FAN_RANGE_ATOL_KW, rtol=0):
            return fan_range
    ranges = " or ".join("[{:g}, {:g}] kW (fan_range {!r})".format(*_fan_bounds_kw(candidate), fan_range)
                         for fan_range, candidate in envs.items())
    raise ValueError(f"fan_power_low_kw/fan_power_high_kw: agent {agent.name} acts on fans of "
                     f"[{low.min():g}, {high.max():g}] kW, the plant's env (preset "
                     f"{env.unwrapped.task.preset.name!r}) on {ranges}: it was trained for another plant; train it "
                     "on this one (train-agent --plant-log ... --preset ...)")


def _minute(value: Any, field: str) -> np.datetime64:
    try:
        return np.datetime64(pd.Timestamp(value).to_datetime64(), "m")
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected a date or datetime, got {value!r}") from None


def _window(plant_log: Any, start: Any, stop: Any, step_minutes: int) -> tuple[np.datetime64, np.datetime64]:
    """[start, stop) as datetime64[m]: the given ends (both or neither), else the log's last segment's days."""
    if (start is None) != (stop is None):
        raise ValueError(f"start (--from) and stop (--to) go together: got start={start!r}, stop={stop!r}")
    if start is None:
        held_out = plant_days(plant_log).evaluation
        return np.datetime64(held_out[0], "m"), np.datetime64(held_out[-1], "m") + 1440
    first, last = _minute(start, "start (--from)"), _minute(stop, "stop (--to)")
    if first >= last:
        raise ValueError(f"start (--from) {first} must come before stop (--to) {last}")
    for field, when in (("start (--from)", first), ("stop (--to)", last)):
        if (when - when.astype("datetime64[D]")).astype(np.int64) % step_minutes:
            raise ValueError(f"{field} {when} is not on the {step_minutes}-minute step grid (steps start at "
                             f"midnight and every {step_minutes} minutes)")
    return first, last


def _window_days(env: Any, logged: Any, first: np.datetime64, last: np.datetime64) -> tuple[list[str], list[str]]:
    """(the days to run, the days skipped: the calibration excluded them); ValueError naming the window when a day
    is not a whole day inside one segment of the log."""
    task = env.unwrapped.task
    days = np.arange(first.astype("datetime64[D]"), (last - 1).astype("datetime64[D]") + 1).astype(str).tolist()
    kept, skipped = controller_days(logged, days)
    starts = covered_start_minutes(task.log, task.episode_minutes)
    covered = set(np.datetime_as_string(task.time_at(starts), unit="D").tolist())
    outside = [day for day in kept if day not in covered]
    if outside:
        raise ValueError(f"window (--from/--to) {first} to {last}: {', '.join(outside)} not a whole day inside one "
                         f"segment of the log {task.log.path}; whole days it covers: "
                         f"{describe_days(task.weather, starts)}")
    if not kept:
        raise ValueError(f"window (--from/--to) {first} to {last}: every day of it ({', '.join(skipped)}) is one the "
                         "calibration excluded; nothing to advise on")
    return kept, skipped


def _in_window(logs: list[EpisodeLog], first: np.datetime64, last: np.datetime64, step_minutes: int,
               name: str) -> EpisodeLog:
    """One log of the steps of ``logs`` that start inside [first, last)."""
    records = [record for log in logs for record in log.records
               if first <= np.datetime64(record["time"], "m") - step_minutes < last]
    return EpisodeLog(records=records, name=name, compute_time_s=sum(log.compute_time_s for log in logs))


def _totals_row(controller: str, log: EpisodeLog) -> dict[str, Any]:
    values, share = kpis(log), outside_log_shares({controller: [log]})[controller]
    return {"controller": controller, **{key: values[key] for key in TOTAL_COLUMNS[1:-2]},
            "outside_log_steps": share["outside_steps"], "outside_log_share": share["share"]}


def advise(agent: Any, *, plant_log: str | os.PathLike[str], preset: str | os.PathLike[str], start: Any = None,
           stop: Any = None, price: float | str | None = None) -> Advice:
    """Run ``agent`` and ``logged`` on the plant's truth env over the window [start, stop) (module docstring).

    Args:
        agent: a trained agent (:func:`agents.rl.load_agent`) of this plant (:func:`check_agent_fits`).
        plant_log: the plant's log (``coolingtower import-log``).
        preset: the plant's tower: a calibration's ``preset.json`` (its excluded days are skipped) or a preset name.
        start, stop: the window's ends (dates or datetimes on the 15-minute grid, both or neither); None = the log's
            last segment.
        price: the env's tariff (None: time-of-use): the agent's own (:attr:`agents.rl.controller.AgentController.price`).
    """
    import gymnasium as gym

    import coolingtower_env  # noqa: F401  (registers the env ids)
    from surrogates.exclusion import plant_exclude

    truth_id = env_id("truth", LOAD_OBSERVATION)  # the only observation an agent that fits a plant has
    exclude = plant_exclude(preset)
    env_kwargs = {"plant_log": str(plant_log), "preset": str(preset), **({"plant_exclude": exclude} if exclude else {}),
                  **({} if price is None else {"price": price})}
    envs = {"preset": gym.make(truth_id, **env_kwargs)}
    try:
        with contextlib.suppress(ValueError):  # a log that held its fans at one power has no range to act in
            envs["log"] = gym.make(truth_id, **env_kwargs, fan_range="log")
        # logged keeps the preset's range: its replay must not be clipped into the log's quantiles
        envs = {LOGGED: envs["preset"], AGENT: envs[check_agent_fits(agent, envs)], **envs}
        task = envs[LOGGED].unwrapped.task
        step_minutes = int(task.control_minutes)
        first, last = _window(plant_log, start, stop, step_minutes)
        logged = make_controller(LOGGED, envs[LOGGED], logged_kwargs={"excluded_days": preset_excluded_days(preset)})
        days, skipped = _window_days(envs[LOGGED], logged, first, last)
        runs = {LOGGED: _in_window(run_on_days(envs[LOGGED], logged, days, name=LOGGED), first, last, step_minutes,
                                   LOGGED),
                AGENT: _in_window(run_on_days(envs[AGENT], agent, days, name=agent.name), first, last, step_minutes,
                                  agent.name)}
    finally:
        for env in {id(env): env for env in envs.values()}.values():
            env.close()
    frames = {controller: log.to_dataframe() for controller, log in runs.items()}
    ends = frames[LOGGED]["time"].to_numpy()
    steps = pd.DataFrame({"time": ends - np.timedelta64(step_minutes, "m"),
                          "day": (ends - np.timedelta64(step_minutes, "m")).astype("datetime64[D]").astype(str),
                          "price_eur_per_mwh": frames[LOGGED]["price_eur_per_mwh"].to_numpy(),
                          "measured_basin_temp_c": logged_basin_temp_c(logged, ends)})
    for controller, frame in frames.items():
        if not np.array_equal(frame["time"].to_numpy(), ends):
            raise RuntimeError(f"the {controller} rollout's steps are not logged's: {len(frame)} against {len(ends)}")
        for field in _PER_CONTROLLER:
            steps[f"{controller}_{field}"] = frame[field].to_numpy() if field in frame else math.nan
    totals = pd.DataFrame([_totals_row(controller, log) for controller, log in runs.items()], columns=TOTAL_COLUMNS)
    return Advice(steps=steps[list(STEP_COLUMNS)], totals=totals, agent=agent.name, env_id=truth_id, start=first,
                  stop=last, days=days, skipped_days=skipped, preset=task.preset)


def totals_text(advice: Advice) -> str:
    """The window's totals as Markdown: per controller cost, energy, K·h and the share outside the log's support,
    then the saving against ``logged``."""
    table = advice.totals.set_index("controller").rename(index={AGENT: f"agent ({advice.agent})"})
    shown = pd.DataFrame({"cost [EUR]": table["cost_eur"].map(lambda v: f"{v:,.2f}"),
                          "fan energy [MWh]": table["fan_energy_mwh"].map(lambda v: f"{v:,.3f}"),
                          "process energy [MWh]": table["process_energy_mwh"].map(lambda v: f"{v:,.3f}"),
                          "violation [K·h]": table["violation_kh"].map(lambda v: f"{v:,.2f}"),
                          "steps outside the log's support": [
                              f"{100 * share:.1f} % ({steps:.0f} of {count:.0f})" if math.isfinite(share) else "-"
                              for share, steps, count in zip(table["outside_log_share"], table["outside_log_steps"],
                                                             table["steps"])]})
    return (markdown_table(shown, "controller", str) + "\n\n"
            f"saving against logged: {advice.saving_eur:,.2f} EUR ({advice.saving_pct:+.2f} %)")


def _on_grid(steps: pd.DataFrame, advice: Advice) -> pd.DataFrame:
    """``steps`` on every step of the window (NaN on skipped days), indexed by the step's end."""
    step = steps["time"].diff().min() if len(steps) > 1 else pd.Timedelta(minutes=15)
    grid = pd.date_range(pd.Timestamp(advice.start), pd.Timestamp(advice.stop), freq=step, inclusive="left")
    frame = steps.set_index("time").reindex(grid)
    frame.index = frame.index + step
    return frame


def _figure(advice: Advice, path: Path) -> None:
    plt = pyplot()

    frame, preset = _on_grid(advice.steps, advice), advice.preset
    figure, (ax_temp, ax_fan, ax_cost) = plt.subplots(3, 1, figsize=(14, 8), sharex=True,
                                                      gridspec_kw={"height_ratios": [2, 1.4, 1]})
    ax_temp.axhspan(preset.basin_temp_min_c, preset.basin_temp_max_c, color="tab:green", alpha=0.08,
                    label="allowed band")
    ax_temp.plot(frame.index, frame["measured_basin_temp_c"], color="black", lw=0.8, alpha=0.6, label="measured (log)")
    labels = {LOGGED: "logged (the BMS),\ntruth env", AGENT: f"agent {advice.agent},\ntruth env"}
    colors = {LOGGED: "tab:orange", AGENT: "tab:blue"}
    for controller in CONTROLLERS:
        ax_temp.plot(frame.index, frame[f"{controller}_basin_temp_c"], color=colors[controller], lw=1.2,
                     label=labels[controller])
        total = frame[f"{controller}_fan1_kw"] + frame[f"{controller}_fan2_kw"]
        ax_fan.step(frame.index, total, where="pre", color=colors[controller], lw=1.0, label=controller)
        cost = frame[f"{controller}_cost_eur"]
        ax_cost.plot(frame.index, cost.fillna(0.0).cumsum().where(cost.notna()), color=colors[controller], lw=1.2,
                     label=controller)
        outside = frame.index[frame[f"{controller}_outside_log_range"] == 1]
        share = advice.totals.set_index("controller").loc[controller, "outside_log_share"]
        ax_fan.plot(outside, np.full(len(outside), (-0.03 if controller == AGENT else -0.06) * 2
                                     * preset.fan_power_max_kw), "|", color=colors[controller], ms=6,
                    label=f"{controller}: outside the log's\nsupport ({100 * share:.0f} % of steps)")
    for bound in (preset.basin_temp_min_c, preset.basin_temp_max_c):
        ax_temp.axhline(bound, color="tab:green", lw=0.8, ls="--")
    temps = frame[["measured_basin_temp_c", *(f"{c}_basin_temp_c" for c in CONTROLLERS)]].to_numpy()
    if np.isfinite(temps).any():
        ax_temp.set_ylim(np.nanmin(temps) - 1.0, np.nanmax(temps) + 1.0)
    ax_temp.set_ylabel("T_b [°C]")
    ax_fan.set_ylabel("total fan power [kW]")
    ax_fan.set_ylim(-0.09 * 2 * preset.fan_power_max_kw, 1.08 * 2 * preset.fan_power_max_kw)
    ax_fan.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax_cost.set_ylabel("cumulative cost [EUR]")
    ax_cost.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax_cost.set_xlabel("time (local standard time)")
    for axis in (ax_temp, ax_fan, ax_cost):
        axis.grid(alpha=0.3)
    for number, day in enumerate(advice.skipped_days):
        for axis in (ax_temp, ax_fan, ax_cost):
            axis.axvspan(np.datetime64(day, "m"), np.datetime64(day, "m") + 1440, color="grey", alpha=0.15,
                         label="skipped: the calibration excluded it" if axis is ax_temp and not number else None)
    ax_temp.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax_temp.set_title(f"Shadow mode on {advice.env_id}, {advice.start} to {advice.stop}: the agent saves "
                      f"{advice.saving_eur:,.0f} EUR ({advice.saving_pct:+.1f} %) against logged\n(each day run from "
                      "midnight from the env's start state, as closed-loop does)", fontsize=10)
    figure.autofmt_xdate()
    figure.tight_layout()
    save_figure(figure, path)


def write_advice(advice: Advice, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write advise.csv, totals.csv and advise.png into ``out_dir`` (module docstring); returns their paths."""
    out = Path(out_dir)
    steps = advice.steps.assign(time=advice.steps["time"].dt.strftime("%Y-%m-%dT%H:%M"))
    paths = [out / "advise.csv", out / "totals.csv", out / "advise.png"]
    atomic_write({paths[0]: lambda temp: steps.to_csv(temp, index=False),
                  paths[1]: lambda temp: advice.totals.to_csv(temp, index=False)})
    _figure(advice, paths[2])
    return paths
