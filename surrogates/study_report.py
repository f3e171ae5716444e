"""Figures and a Markdown summary of a walk-forward study directory (:mod:`surrogates.study`).

    write_report("runs/study")   # -> runs/study/report.md and runs/study/figures/*.png

Figures (as in the paper, from the per-fold free-run MAEs of ``results.csv`` and the loss
histories of ``jobs/*.json``): box plots of MAE per model for 1 h, 24 h and 5 days at the
longest training period; MAE over 24 h vs training period with the 25-75 % band over folds;
training loss vs iteration per model (fold 0, longest period). The report tabulates the mean
MAE per model and horizon for every period and the seconds per Adam iteration.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from coolingtower_env.files import atomic_write, atomic_write_text

__all__ = ["write_report"]

HORIZON_LABELS = {60: "1 h", 1440: "24 h", 7200: "5 days"}


def _save(figure, path: Path) -> None:
    import matplotlib.pyplot as plt

    try:
        atomic_write({path: lambda temp: figure.savefig(temp, dpi=110, format="png")})
    finally:
        plt.close(figure)


def _box_plots(results: pd.DataFrame, path: Path) -> None:
    import matplotlib.pyplot as plt

    period = results["period_months"].max()
    data = results[results["period_months"] == period]
    models = list(dict.fromkeys(data["model"]))
    horizons = sorted(data["horizon_min"].unique())
    figure, axes = plt.subplots(1, len(horizons), figsize=(4.5 * len(horizons), 4.5), sharey=False)
    for axis, horizon in zip(np.atleast_1d(axes), horizons):
        values = [data[(data["model"] == model) & (data["horizon_min"] == horizon)]["mae_k"].to_numpy()
                  for model in models]
        axis.boxplot(values, tick_labels=models)
        axis.set_yscale("log")
        axis.set_title(f"{HORIZON_LABELS.get(horizon, f'{horizon} min')}, {period}-month training")
        axis.set_ylabel("free-run MAE [K]")
        axis.tick_params(axis="x", rotation=60)
        axis.grid(alpha=0.3, axis="y")
    figure.tight_layout()
    _save(figure, path)


def _error_vs_period(results: pd.DataFrame, path: Path, horizon: int = 1440) -> None:
    import matplotlib.pyplot as plt

    data = results[results["horizon_min"] == horizon]
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for model, rows in data.groupby("model", sort=False):
        stats = rows.groupby("period_months")["mae_k"].quantile([0.25, 0.5, 0.75]).unstack()
        line, = axis.plot(stats.index, stats[0.5], marker="o", label=model)
        axis.fill_between(stats.index, stats[0.25], stats[0.75], color=line.get_color(), alpha=0.15)
    axis.set_yscale("log")
    axis.set_xlabel("training period [months of 30 days]")
    axis.set_ylabel(f"free-run MAE over {HORIZON_LABELS.get(horizon, horizon)} [K] (median, 25-75 %)")
    axis.legend(fontsize=8)
    axis.grid(alpha=0.3)
    figure.tight_layout()
    _save(figure, path)


def _loss_curves(jobs: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    longest = max(job["period_months"] for job in jobs)
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for job in jobs:
        if job["period_months"] == longest and job["fold"] == 0 and job.get("loss_history"):
            axis.plot(np.arange(len(job["loss_history"]["loss"])), job["loss_history"]["loss"], lw=1.0,
                      label=job["model"])
    axis.set_yscale("log")
    axis.set_xlabel("iteration (Adam, then L-BFGS evaluations)")
    axis.set_ylabel("training loss")
    axis.set_title(f"{longest}-month training, fold 0")
    axis.legend(fontsize=8)
    axis.grid(alpha=0.3)
    figure.tight_layout()
    _save(figure, path)


def write_report(study_dir: str | Path) -> Path:
    """Write ``report.md`` and ``figures/*.png`` for a study directory; returns the report path."""
    study_dir = Path(study_dir)
    results_path = study_dir / "results.csv"
    if not results_path.is_file():
        raise FileNotFoundError(f"no results.csv in {study_dir}: run the study first")
    results = pd.read_csv(results_path)
    jobs = [json.loads(path.read_text(encoding="utf-8")) for path in sorted((study_dir / "jobs").glob("*.json"))]
    figures = study_dir / "figures"
    _box_plots(results, figures / "mae_box_plots.png")
    _error_vs_period(results, figures / "mae_24h_vs_training_period.png")
    _loss_curves(jobs, figures / "training_loss.png")

    lines = [f"# Walk-forward study: {study_dir.name}", "",
             f"{len(jobs)} jobs, {results['model'].nunique()} models, training periods "
             f"{sorted(results['period_months'].unique())} months, "
             f"{results['fold'].nunique()} folds; free-run MAE against the noise-free truth.", ""]
    for period, rows in results.groupby("period_months"):
        table = rows.groupby(["model", "horizon_min"], sort=False)["mae_k"].mean().unstack()
        lines += [f"## Mean MAE [K], {period}-month training", "",
                  "| model | " + " | ".join(HORIZON_LABELS.get(h, str(h)) for h in table.columns) + " |",
                  "|---|" + "---:|" * len(table.columns)]
        lines += [f"| {model} | " + " | ".join(f"{value:.4f}" for value in row) + " |"
                  for model, row in table.iterrows()]
        lines.append("")
    speeds = pd.DataFrame([{"model": job["model"], "s_per_adam_iteration": job["adam_seconds_per_iteration"]}
                           for job in jobs if job.get("adam_seconds_per_iteration")])
    if not speeds.empty:
        lines += ["## Seconds per Adam iteration (mean over jobs)", "", "| model | s |", "|---|---:|"]
        lines += [f"| {model} | {value:.4f} |" for model, value in speeds.groupby("model")["s_per_adam_iteration"].mean().items()]
        lines.append("")
    lines += ["![MAE box plots](figures/mae_box_plots.png)", "",
              "![MAE over 24 h vs training period](figures/mae_24h_vs_training_period.png)", "",
              "![training loss](figures/training_loss.png)", ""]
    report = study_dir / "report.md"
    atomic_write_text(report, "\n".join(lines))
    return report
