"""The part of a benchmark's report that only a plant has: what the agents save against the plant's own control.

:func:`agents.benchmark.report.write_report` calls :func:`write_plant_section` when the results hold a
``logged`` run (the plant's logged control, :mod:`agents.logged`, a baseline job of every benchmark on a
plant). It writes into the benchmark's ``out_dir``:

- ``savings.csv``: per controller (agent entry and train env, or baseline) the saving against ``logged``
  and against the best rule (:func:`agents.benchmark.stats.savings`: mean over seeds, EUR and %, 95 %
  bootstrap CIs; ``against`` names the reference) and ``outside_log_share`` (:func:`outside_log_share`);
- ``replay.csv``: per day ``logged`` ran, the MAE of its T_b on the truth against the logged T_b
  (:func:`agents.fidelity.logged_replay.replay_agreement`);
- ``savings.png``: the savings in % with their CIs;

and returns the report's lines: the days ``logged`` skipped, the replay's agreement next to the
calibration's held-out 24-h free-run MAE (``calibration.json`` next to the preset, when there is one), the
savings table with each controller's share of steps outside the log's support, and P(surrogate-trained >=
truth-trained) per entry.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.benchmark.run import OUTSIDE_LOG_SHARE, BenchmarkJob, job_path
from agents.benchmark.stats import best_rule, savings
from agents.kpi import markdown_table
from agents.logged import LOGGED
from coolingtower_env.utils.figures import pyplot, save_figure
from coolingtower_env.utils.files import atomic_write

__all__ = ["REPLAY_MAE_RATIO_TARGET", "calibration_held_out_mae", "outside_log_share", "write_plant_section"]

REPLAY_MAE_RATIO_TARGET = 1.2
"""The replay's T_b MAE on the truth may be at most this times the calibration's held-out 24-h MAE."""


def calibration_held_out_mae(preset: str | None) -> float | None:
    """The held-out 24-h free-run MAE [K] of the calibration that wrote the preset file ``preset``
    (``calibration.json`` next to it), None without one."""
    path = None if preset is None else Path(preset).parent / "calibration.json"
    if path is None or not path.is_file():
        return None
    return float(json.loads(path.read_text(encoding="utf-8"))["mae_held_out"]["mae_1440min_k"])


def outside_log_share(results: pd.DataFrame, climate: str) -> pd.DataFrame:
    """Per controller and train env in ``climate``: the share [0-1] of its steps outside the log's support over all its
    days and seeds (each run-day has the same steps, so the mean of the rows' :data:`OUTSIDE_LOG_SHARE`); NaN for a
    controller whose rows do not record it (results stored before the column existed)."""
    rows = results[results["climate"] == climate]
    shares = rows[OUTSIDE_LOG_SHARE] if OUTSIDE_LOG_SHARE in rows else pd.Series(np.nan, index=rows.index)
    return (rows.assign(**{OUTSIDE_LOG_SHARE: shares}).groupby(["controller", "train_env"], dropna=False, sort=False)
            [OUTSIDE_LOG_SHARE].mean().reset_index())


def _share(value: float) -> str:
    return "not recorded" if pd.isna(value) else f"{100.0 * value:.1f} %"


def _label(row: Any) -> str:
    return row.controller if pd.isna(row.train_env) else f"{row.controller} ({row.train_env})"


def _ci(value: float, low: float, high: float, unit: str) -> str:
    return f"{value:,.1f}{unit} ({low:,.1f} to {high:,.1f})" if low != high else f"{value:,.1f}{unit}"


def _savings_figure(table: pd.DataFrame, path: Path) -> None:
    plt = pyplot()

    references = list(dict.fromkeys(table["against"]))
    labels = list(dict.fromkeys(table["label"]))
    figure, axis = plt.subplots(figsize=(8, 0.45 * len(labels) + 1.8))
    for offset, against in zip((-0.15, 0.15), references):
        rows = table[table["against"] == against].set_index("label").reindex(labels).dropna(subset=["saving_pct"])
        y = np.array([labels.index(label) for label in rows.index]) + offset
        axis.errorbar(rows["saving_pct"], y, xerr=[rows["saving_pct"] - rows["ci_low_pct"],
                                                   rows["ci_high_pct"] - rows["saving_pct"]],
                      fmt="o", capsize=3, label=f"against {against}")
    axis.axvline(0.0, color="grey", lw=0.8)
    axis.set_yticks(range(len(labels)), labels)
    axis.invert_yaxis()
    axis.set_xlabel("cost saved over the scored days [%] (mean over seeds, 95 % CI)")
    axis.set_title("Savings on the plant's truth env")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8, loc="best")
    figure.tight_layout()
    save_figure(figure, path)


def write_plant_section(out: Path, results: pd.DataFrame, climate: str, improvement: pd.DataFrame) -> list[str]:
    """Write savings.csv, replay.csv and savings.png into ``out`` (module docstring) and return the lines of the
    report's section. ``results`` are on the days ``logged`` ran (:func:`agents.benchmark.stats.logged_days`);
    ``improvement`` is :func:`agents.benchmark.stats.improvement_probabilities` of the scores."""
    stored = json.loads(job_path(out, BenchmarkJob(LOGGED)).read_text(encoding="utf-8"))
    rule, _ = best_rule(results, climate)
    table = pd.concat([savings(results, climate, reference).assign(against=reference) for reference in (LOGGED, rule)],
                      ignore_index=True)
    table = table.merge(outside_log_share(results, climate), on=["controller", "train_env"], how="left")
    table["label"] = [_label(row) for row in table.itertuples()]
    replay = pd.DataFrame(stored["agreement"])
    atomic_write({out / "savings.csv": lambda temp: table.drop(columns="label").to_csv(temp, index=False),
                  out / "replay.csv": lambda temp: replay.to_csv(temp, index=False)})
    _savings_figure(table, out / "savings.png")

    days, skipped = results.loc[results["climate"] == climate, "day"].nunique(), stored["skipped_days"]
    excluded = stored["calibration_excluded_days"]
    lines = ["## Savings against the plant's own control", "",
             f"`logged` replays the plant's logged fan powers (the mean of each 15-minute step) on the truth. "
             + (f"It skipped {len(skipped)} evaluation day(s) its calibration excluded ({', '.join(skipped)}; the "
                f"calibration excluded {len(excluded)} day(s) in all): every score, total and saving of this report is "
                f"over the {days} day(s) it ran." if skipped else
                f"It ran on all {days} evaluation days (its calibration excluded "
                + (f"{len(excluded)} day(s), none of them scored)." if excluded else "none)."))]
    calibration_mae = calibration_held_out_mae(stored["benchmark_config"]["plant"]["preset"])
    measured, shared = replay["mae_measured_start_k"].mean(), replay["mae_shared_start_k"].mean()
    agreement = (f"Its T_b on the truth against the logged T_b (each step's end, {len(replay)} day(s)): MAE "
                 f"{measured:.3f} K with each day started from the measured T_b, {shared:.3f} K from the benchmark's "
                 "shared start state (replay.csv)")
    if calibration_mae is not None:
        ratio = measured / calibration_mae
        verdict = "met" if ratio <= REPLAY_MAE_RATIO_TARGET else "not met"
        agreement += (f"; the calibration's held-out 24-h free-run MAE is {calibration_mae:.3f} K, so the ratio is "
                      f"{ratio:.2f} (target <= {REPLAY_MAE_RATIO_TARGET}: {verdict})")
    lines += ["", agreement + ".", ""]
    shown = table.assign(saving=[_ci(r.saving_eur, r.ci_low_eur, r.ci_high_eur, "") for r in table.itertuples()],
                         share=[_ci(r.saving_pct, r.ci_low_pct, r.ci_high_pct, " %") for r in table.itertuples()])
    wide = shown.pivot(index="label", columns="against", values=["saving", "share"]).reindex(
        list(dict.fromkeys(table["label"])))
    wide.columns = [f"{'EUR' if kind == 'saving' else '%'} vs {against}" for kind, against in wide.columns]
    wide = wide[[f"{unit} vs {against}" for against in (LOGGED, rule) for unit in ("EUR", "%")]].fillna("-")
    violation = table.drop_duplicates("label").set_index("label")["violation_kh"]
    wide["violation K·h"] = violation.reindex(wide.index).map(lambda value: f"{value:,.2f}")
    support = table.drop_duplicates("label").set_index("label")[OUTSIDE_LOG_SHARE]
    wide["steps outside the log's support"] = support.reindex(wide.index).map(_share)
    costs = table.groupby("against")["reference_cost_eur"].first()
    lines += [f"Cost saved over the {days} day(s) against `logged` ({costs[LOGGED]:,.0f} EUR) and against the best "
              f"rule, {rule} ({costs[rule]:,.0f} EUR): per agent entry the mean over its seeds with the 95 % "
              "bootstrap CI of that mean (savings.csv, savings.png); a baseline is one run. Negative: it costs "
              "more. The last column is the share of its steps (all days and seeds) whose fans, weather or load lay "
              "outside what the log covered (coolingtower_env.plant.support), where neither env of the pair was "
              "compared with the plant.", "",
              markdown_table(wide, "controller (train env)", str), ""]
    if not improvement.empty:
        lines += ["P(a surrogate-trained run scores at least as well as a truth-trained run of the same entry), ties "
                  "half, 95 % bootstrap CI: "
                  + "; ".join(f"{row.controller} {row.p_surrogate_beats_truth:.2f} ({row.ci_low:.2f} to "
                              f"{row.ci_high:.2f})" for row in improvement.itertuples()) + ".", ""]
    return lines + ["![savings](savings.png)", ""]
