"""The README's figure: one day of the truth env under the MPC and the wet-bulb-approach rule.

    python scripts/readme_figure.py                          # docs/figures/day_mpc_wet_bulb.png and .json, ~1 min
    python scripts/readme_figure.py --day 2017-01-27 --out runs/winter.png

Both controllers start from the env's steady state at midnight (CoolingTower-v0, reward "cost",
the time-of-use price); the figure shows the basin temperature with its band, the total fan power
and the price. The title gives each controller's cost [EUR] and time outside the band [K·h]. The numbers the README
quotes about the figure go to a JSON beside the PNG (:func:`figure_numbers`; scripts/doc_numbers.py reads it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import gymnasium as gym
import torch

import coolingtower_env  # noqa: F401  (registers the env ids)
from agents.controllers import make_controller
from agents.evaluation import run_controller, save_comparison_figure
from agents.kpi import EpisodeLog, kpis
from coolingtower_env.utils.files import atomic_write_text

FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "day_mpc_wet_bulb.png"
CONTROLLERS = ("mpc", "wet-bulb-approach")
WINDOWS = {"before_07": ("06:00", "07:00"), "before_17": ("16:00", "17:00"), "late_peak": ("19:30", "21:00")}
"""Times of day (start, end] whose steps' mean fan power :func:`figure_numbers` reports: the hours before the
price rises at 07:00 and 17:00, and the end of the evening peak."""


def figure_numbers(logs: dict[str, EpisodeLog]) -> dict[str, dict[str, float]]:
    """Per controller: its KPIs, its mean total fan power [kW] over the day and over each of :data:`WINDOWS`
    (the steps that end in the window), and the least and the most its T_b is below the rule's [K]."""
    columns = {name: log.columns() for name, log in logs.items()}
    numbers = {}
    for name, col in columns.items():
        fans_kw = col["fan1_kw"] + col["fan2_kw"]
        clock = np.array([str(t)[11:16] for t in col["time"]])
        clock = np.where(clock == "00:00", "24:00", clock)  # the step that ends at midnight ends the day
        numbers[name] = {**kpis(logs[name]), "mean_fan_power_kw": float(fans_kw.mean())}
        for window, (start, end) in WINDOWS.items():
            numbers[name][f"mean_fan_power_kw_{window}"] = float(fans_kw[(clock > start) & (clock <= end)].mean())
    cooler_k = columns["wet-bulb-approach"]["basin_temp_c"] - columns["mpc"]["basin_temp_c"]
    numbers["mpc"]["cooler_than_rule_min_k"] = float(cooler_k.min())
    numbers["mpc"]["cooler_than_rule_max_k"] = float(cooler_k.max())
    return numbers


def day_figure(day: str, out: Path, mpc_kwargs: dict | None = None) -> dict[str, dict[str, float]]:
    """Run :data:`CONTROLLERS` for one ``day`` on the truth env, write the figure to ``out`` and its
    :func:`figure_numbers` to ``out`` with the suffix ``.json``; returns those numbers."""
    env = gym.make("CoolingTower-v0")
    try:
        kwargs = {"mpc": dict(mpc_kwargs or {})}
        logs = {name: run_controller(env, make_controller(name, env, **kwargs.get(name, {})), start=day, name=name)
                for name in CONTROLLERS}
        results = {name: kpis(log) for name, log in logs.items()}
        summary = "; ".join(f"{name} {result['cost_eur']:,.0f} EUR, {result['violation_kh']:.2f} K·h outside"
                            for name, result in results.items())
        save_comparison_figure(logs, env.unwrapped.task.preset, out, title=f"{day}, truth env: {summary}",
                               with_price=True)
    finally:
        env.close()
    numbers = figure_numbers(logs)
    atomic_write_text(out.with_suffix(".json"), json.dumps({"day": day, **numbers}, indent=1) + "\n")
    return numbers


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--day", default="2017-07-11", help="the day (default 2017-07-11, a summer weekday)")
    parser.add_argument("--out", type=Path, default=FIGURE, help=f"PNG to write (default {FIGURE})")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    results = day_figure(args.day, args.out)
    for name, result in results.items():
        print(f"{name}: cost {result['cost_eur']:,.0f} EUR, fans {result['fan_energy_mwh']:.2f} MWh, "
              f"{result['violation_kh']:.2f} K·h outside the band")
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
