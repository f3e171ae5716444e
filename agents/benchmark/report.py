"""report.md and figures of a benchmark directory (:mod:`agents.benchmark`, :mod:`agents.benchmark.stats`).

Files written (atomically) into the benchmark's ``out_dir``:

- ``scores.csv``: per controller run and climate the reward total and score;
- ``aggregates.csv``: per algorithm, train env and climate the IQM score with its 95 % CI;
- ``report.md``: the reference totals, the IQM table per climate, P(surrogate-trained beats
  truth-trained), wall time per run and in total, and the figures;
- ``iqm.png`` (IQM and CI per algorithm and train env), ``performance_profile.png`` (fraction of
  runs above each score, training climate), ``learning_curves.png`` (IQM score vs env steps with the
  CI band over seeds);
- on a plant (a ``logged`` run), the savings against the plant's own control
  (:mod:`agents.benchmark.plant_report`: ``savings.csv``, ``replay.csv``, ``savings.png``), and every table
  over the days ``logged`` ran (:func:`agents.benchmark.stats.logged_days`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coolingtower_env.utils.figures import pyplot, save_figure
from agents.benchmark.plant_report import write_plant_section
from agents.benchmark.run import job_path, training_climate
from agents.benchmark.stats import (LOGGED, TARGET_IQM, TRANSFER_IQM_GAP, aggregate_scores, best_rule, bootstrap_ci,
                                    improvement_probabilities, iqm, learning_curve_scores, logged_days,
                                    performance_profile, probability_of_improvement, reference_totals, run_scores,
                                    target_check)
from agents.kpi import markdown_table
from coolingtower_env.utils.files import atomic_write, atomic_write_text
from coolingtower_env.utils.jobs import run_info_calls

__all__ = ["write_comparison", "write_report"]

_COLORS = {"truth": "tab:blue", "surrogate": "tab:orange"}


def _number(value: float | str) -> str:
    """Three decimals below 1000 in magnitude (scores of -14.121 keep theirs), whole numbers from there."""
    if isinstance(value, str):
        return value
    return f"{value:,.3f}" if abs(value) < 1000 else f"{value:,.0f}"


def _seconds(value: float | str) -> str:
    """Wall seconds: whole seconds from 10 s on (timings here vary by more than that); text as it is."""
    if isinstance(value, str):
        return value
    return f"{value:,.3f}" if abs(value) < 10 else f"{value:,.0f}"


def _by_run(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` indexed "controller (train env)", its integer ``runs`` as text (not 5.000)."""
    labelled = frame.assign(label=frame["controller"] + " (" + frame["train_env"] + ")")
    if "runs" in labelled:
        labelled["runs"] = labelled["runs"].astype(int).astype(str)
    return labelled.drop(columns=["controller", "train_env"]).set_index("label")


def _iqm_figure(aggregates: pd.DataFrame, path: Path, zero_label: str = "best rule") -> None:
    plt = pyplot()

    climates = list(dict.fromkeys(aggregates["climate"]))
    figure, axes = plt.subplots(1, len(climates), figsize=(5.5 * len(climates), 0.6 * aggregates["controller"].nunique()
                                                           + 2.0), squeeze=False)
    for axis, climate in zip(axes[0], climates):
        rows = aggregates[aggregates["climate"] == climate]
        controllers = sorted(set(rows["controller"]))
        for offset, (train_env, group) in zip((-0.15, 0.15), rows.groupby("train_env", sort=False)):
            y = np.array([controllers.index(name) for name in group["controller"]]) + offset
            axis.errorbar(group["iqm"], y, xerr=[group["iqm"] - group["ci_low"], group["ci_high"] - group["iqm"]],
                          fmt="o", capsize=3, color=_COLORS.get(train_env), label=f"trained on {train_env}")
        axis.set_yticks(range(len(controllers)), controllers)
        for x, label in ((0.0, zero_label), (1.0, "MPC")):
            axis.axvline(x, color="grey", lw=0.8, ls="--")
            axis.annotate(label, (x, 1.0), xycoords=("data", "axes fraction"), fontsize=8, ha="center", va="bottom")
        axis.set_xlabel("IQM score (95 % CI)")
        axis.set_title(f"evaluated in {climate}", pad=14)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8, loc="best")
    figure.tight_layout()
    save_figure(figure, path)


def _profile_figure(scores: pd.DataFrame, climate: str, path: Path, zero_label: str = "best rule") -> None:
    plt = pyplot()

    agents = scores.dropna(subset=["train_env"])
    taus = np.linspace(min(-1.0, agents["score"].min()), max(1.0, agents["score"].max()), 81)
    figure, axis = plt.subplots(figsize=(8, 5))
    for (controller, train_env), group in agents.groupby(["controller", "train_env"], sort=True):
        profile, low, high = performance_profile(group["score"].to_numpy(), taus)
        (line,) = axis.plot(taus, profile, ls="-" if train_env == "truth" else "--", label=f"{controller} ({train_env})")
        axis.fill_between(taus, low, high, color=line.get_color(), alpha=0.12)
    axis.axvline(0.0, color="grey", lw=0.8)
    axis.set_xlabel(f"score tau (0 = {zero_label}, 1 = MPC)")
    axis.set_ylabel("fraction of runs with score > tau")
    axis.set_title(f"Performance profiles ({climate}, 95 % CI)")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8, ncol=2)
    figure.tight_layout()
    save_figure(figure, path)


def _curve_figure(curves: pd.DataFrame, path: Path) -> None:
    plt = pyplot()

    controllers = sorted(set(curves["controller"]))
    columns = min(len(controllers), 3)  # a grid, so that nine entries stay readable
    rows = -(-len(controllers) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(4.5 * columns, 3.6 * rows), squeeze=False)
    for axis in axes.flat[len(controllers):]:
        axis.set_visible(False)
    for axis, controller in zip(axes.flat, controllers):
        for train_env, group in curves[curves["controller"] == controller].groupby("train_env", sort=True):
            axis.plot(group["steps"], group["iqm"], marker="o", color=_COLORS.get(train_env), label=f"trained on {train_env}")
            axis.fill_between(group["steps"], group["ci_low"], group["ci_high"], color=_COLORS.get(train_env), alpha=0.2)
        axis.axhline(0.0, color="grey", lw=0.8, ls="--")
        axis.set_title(controller)
        axis.set_xlabel("env steps (15 min)")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    for row in axes:
        row[0].set_ylabel("IQM score on the truth's days\n(95 % CI)")
    figure.tight_layout()
    save_figure(figure, path)


def _wall_times(out: Path, scores: pd.DataFrame, climate: str) -> pd.DataFrame:
    """Per job: wall and training seconds, and for an agent the env steps of its best model (its result file)."""
    from agents.benchmark.run import BenchmarkJob

    rows = []
    for run in scores[scores["climate"] == climate].itertuples():
        job = BenchmarkJob(run.controller, None if pd.isna(run.train_env) else run.train_env,
                           None if pd.isna(run.seed) else int(run.seed))
        stored = json.loads(job_path(out, job).read_text(encoding="utf-8"))
        best_steps = stored["selection"]["best_steps"] if "selection" in stored else "-"
        rows.append({"run": job.name, "wall_s": stored["wall_s"], "train_s": stored["train_s"],
                     "cpu_s": stored.get("cpu_s", float("nan")), "best_model_steps": str(best_steps)})
    return pd.DataFrame(rows)


def _run_info(out: Path) -> dict[str, Any] | None:
    """The benchmark's run_info.json (:func:`coolingtower_env.utils.jobs.store_results`), None if it is missing."""
    path = out / "run_info.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def _computed_here(info: dict[str, Any] | None, runs: pd.Series) -> pd.Series:
    """Per run: whether a call of this directory computed it (the job_wall_s of every call), not a result copied
    from another benchmark, such as its baselines; all runs without a run_info."""
    if info is None:
        return pd.Series(True, index=runs.index)
    return runs.isin({name for call in run_info_calls(info) for name in call.get("job_wall_s", {})})


def _whole_run(info: dict[str, Any] | None) -> str:
    """The benchmark's wall time over all its calls, and its workers, or nothing without a run_info."""
    if info is None:
        return ""
    calls = run_info_calls(info)
    wall_s, jobs = sum(call["wall_s"] for call in calls), sum(call["jobs_computed"] for call in calls)
    return (f"The whole benchmark: {wall_s:,.0f} s ({wall_s / 60:.1f} min) of wall time for {jobs} jobs on "
            f"{info['workers']} workers ({info['executor']})"
            + (f", over {len(calls)} calls (resumed). " if len(calls) > 1 else ". "))


def _target_lines(check: pd.DataFrame, climate: str) -> list[str]:
    """The target's section: met or not, and by how much, from :func:`agents.benchmark.stats.target_check`."""
    lines = ["## Target", "",
             f"The best entry trained on the surrogate reaches an IQM score of at least {TARGET_IQM} on the truth "
             f"({climate}), with the lower end of its CI above 0, and the surrogate stands in for the truth "
             f"for it: the CI of P(surrogate-trained > truth-trained) contains 0.5 and the two IQMs differ by at most "
             f"{TRANSFER_IQM_GAP}. Hyper-parameters, checkpoints (best_model) and budgets were chosen on the "
             "validation days only.", ""]
    if check.empty:
        return lines + ["No entry was trained on both envs: the target cannot be checked.", ""]
    best = check.iloc[0]
    passed = check.loc[check["transfer_holds"], "controller"].tolist()
    transfer = (f"The surrogate stands in for {', '.join(passed)}" if passed else "The surrogate stands in for no entry")
    transfer += f" ({len(passed)} of {len(check)} entries)."
    score = (f"{best['controller']}, the best surrogate-trained entry, has IQM {_number(best['surrogate_iqm'])} "
             f"(CI {_number(best['surrogate_ci_low'])} to {_number(best['surrogate_ci_high'])})")
    misses = []
    if best["surrogate_iqm"] < TARGET_IQM:
        misses.append(f"{_number(TARGET_IQM - best['surrogate_iqm'])} short of {TARGET_IQM}")
    if best["surrogate_ci_low"] <= 0:
        misses.append("its CI reaches 0 or below")
    if not best["transfer_holds"]:
        misses.append(f"the surrogate does not stand in for it (P = {_number(best['p_surrogate_beats_truth'])}, CI "
                      f"{_number(best['p_ci_low'])} to {_number(best['p_ci_high'])}; truth-trained IQM "
                      f"{_number(best['truth_iqm'])})")
    verdict = ("**Met**: " if not misses else "**Not met.** ") + score + (
        f": {'; '.join(misses)}." if misses else ".")
    columns = ["surrogate_iqm", "surrogate_ci_low", "surrogate_ci_high", "truth_iqm", "meets_target", "transfer_holds"]
    return lines + [verdict + " " + transfer, "", _check_table(check, columns), ""]


def _check_table(check: pd.DataFrame, columns: list[str]) -> str:
    return markdown_table(check.set_index("controller")[columns], "controller",
                          lambda value: str(bool(value)) if isinstance(value, (bool, np.bool_)) else _number(value))


def _transfer_lines(check: pd.DataFrame) -> list[str]:
    """Per entry: P(surrogate-trained > truth-trained) with its CI, the IQM gap, and whether the surrogate stands in."""
    table = check.assign(iqm_gap=(check["surrogate_iqm"] - check["truth_iqm"]).abs())
    return ["## Transfer: does the surrogate stand in for the truth?", "",
            "P(a surrogate-trained run scores above a truth-trained run of the same entry), ties half, with its 95 % "
            f"bootstrap CI. The surrogate stands in where that CI contains 0.5 and the IQMs differ by at most "
            f"{TRANSFER_IQM_GAP}:", "",
            _check_table(table, ["p_surrogate_beats_truth", "p_ci_low", "p_ci_high", "iqm_gap", "transfer_holds"]), ""]


def write_report(out_dir: str | os.PathLike[str]) -> Path:
    """Write the tables and figures of a finished benchmark in ``out_dir`` (module docstring); returns report.md."""
    out = Path(out_dir)
    results = pd.read_csv(out / "results.csv", dtype={"train_env": "string"})
    curves = pd.read_csv(out / "curves.csv", dtype={"train_env": "string"})
    climates = list(dict.fromkeys(results["climate"]))
    trained_in = training_climate(climates)
    plant = LOGGED in set(results["controller"])
    if plant:  # every run over the days the plant's own control ran, the curves too (they are in trained_in)
        results = logged_days(results)
        curves = curves[curves["day"].isin(set(results.loc[results["climate"] == trained_in, "day"]))]
    zero = "best rule or logged" if plant else "best rule"
    scores = pd.concat([run_scores(results, climate).assign(climate=climate) for climate in climates],
                       ignore_index=True)
    aggregates = pd.concat([aggregate_scores(scores[scores["climate"] == climate]).assign(climate=climate)
                            for climate in climates], ignore_index=True)
    training = scores[scores["climate"] == trained_in]
    improvement = improvement_probabilities(training)
    curve_scores = learning_curve_scores(curves, results, trained_in)
    walls = _wall_times(out, scores, trained_in)
    atomic_write({out / "scores.csv": lambda temp: scores.to_csv(temp, index=False),
                  out / "aggregates.csv": lambda temp: aggregates.to_csv(temp, index=False)})
    _iqm_figure(aggregates, out / "iqm.png", zero)
    # the training climate only, as its title says
    _profile_figure(training, trained_in, out / "performance_profile.png", zero)
    _curve_figure(curve_scores, out / "learning_curves.png")

    lines = ["# Controller benchmark", "",
             f"{results['day'].nunique()} evaluation days on the truth, climates {', '.join(climates)} "
             f"(agents trained in {trained_in} only). Score = (R - R_0) / (R_mpc - R_0) of the reward total R "
             "over the days: 0 = the best rule baseline"
             + (" or `logged`, the plant's own control, whichever has the higher total" if plant else "")
             + ", 1 = the MPC. IQM and 95 % stratified-bootstrap CIs over seeds (agents.benchmark.stats).", ""]
    for climate in climates:
        best, best_total, mpc_total = reference_totals(results, climate)
        rule, rule_total = best_rule(results, climate)
        logged_total = (results.loc[(results["climate"] == climate) & (results["controller"] == LOGGED),
                                    "reward_sum"].sum() if plant else None)
        lines += [f"## {climate}", "",
                  f"Best rule: {rule} ({_number(rule_total)}); "
                  + (f"logged: {_number(logged_total)}; the score's 0: {best}; " if plant else "")
                  + f"MPC: {_number(mpc_total)} (reward totals, EUR)."
                  + ("" if mpc_total > best_total else " **The MPC does not beat the score's 0 here (a cheap "
                     "MPC?): the score scale is reversed.**"), "",
                  markdown_table(_by_run(aggregates[aggregates["climate"] == climate].drop(columns="climate")),
                                 "controller (train env)", _number), ""]
    if plant:
        lines += write_plant_section(out, results, trained_in, improvement)
    check = target_check(aggregates[aggregates["climate"] == trained_in], improvement)
    lines += _target_lines(check, trained_in)
    if not check.empty:
        lines += _transfer_lines(check)
    info = _run_info(out)
    here = walls[_computed_here(info, walls["run"])]
    copied = len(walls) - len(here)
    lines += ["## Wall time", "",
              _whole_run(info) +
              f"Total over the {len(here)} runs computed here: {here['wall_s'].sum():,.0f} s of job time "
              f"(training {here['train_s'].sum():,.0f} s) and {here['cpu_s'].sum():,.0f} s of CPU time, so at least "
              f"{here['cpu_s'].sum() / 7200:.2f} h on 2 idle cores (each job runs on one thread; a job without a "
              "recorded CPU time counts 0)"
              + (f"; {copied} results were copied from another benchmark and are left out of it" if copied else "")
              + ". Per run, with the env steps of the best model the EvalCallback chose on "
              "the validation days (the scored one):", "",
              markdown_table(walls.set_index("run"), "run", _seconds), "",
              "## Figures", "", "![IQM](iqm.png)", "", "![performance profiles](performance_profile.png)", "",
              "![learning curves](learning_curves.png)", ""]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path


def write_comparison(base_dir: str | os.PathLike[str], variant_dir: str | os.PathLike[str]) -> Path:
    """``comparison.md`` and ``comparison.csv`` in ``variant_dir``: per climate, entry and train env present in
    both finished benchmarks, the IQM score in each and P(a variant run beats a base run) with its 95 % CI
    (e.g. training with weather variability against plain training); returns comparison.md."""
    base, variant = Path(base_dir), Path(variant_dir)
    frames = {}
    for label, out in (("base", base), ("variant", variant)):
        scores = pd.read_csv(out / "scores.csv", dtype={"train_env": "string"})
        frames[label] = scores.dropna(subset=["train_env"])
    rows = []
    for (climate, controller, train_env), group in frames["variant"].groupby(["climate", "controller", "train_env"]):
        other = frames["base"]
        other = other[(other["climate"] == climate) & (other["controller"] == controller)
                      & (other["train_env"] == train_env)]["score"].to_numpy()
        if not other.size:
            continue
        values = group["score"].to_numpy()
        low, high = bootstrap_ci([values, other], probability_of_improvement)
        rows.append({"climate": climate, "controller": controller, "train_env": train_env, "iqm_base": iqm(other),
                     "iqm_variant": iqm(values), "p_variant_beats_base": probability_of_improvement(values, other),
                     "ci_low": low, "ci_high": high})
    table = pd.DataFrame(rows, columns=["climate", "controller", "train_env", "iqm_base", "iqm_variant",
                                        "p_variant_beats_base", "ci_low", "ci_high"])
    if table.empty:
        raise ValueError(f"{variant} and {base} share no entry, train env and climate: nothing to compare")
    atomic_write({variant / "comparison.csv": lambda temp: table.to_csv(temp, index=False)})
    labelled = table.assign(label=table["climate"] + ": " + table["controller"] + " (" + table["train_env"] + ")")
    lines = ["# Against another benchmark", "",
             f"This benchmark ({variant.name}, the variant) against {base} (the base): IQM scores over seeds on the "
             "same evaluation days, and P(a variant run scores above a base run), ties half, with its 95 % bootstrap "
             "CI (above 0.5 with a CI that excludes it: the variant helps).", "",
             markdown_table(labelled.drop(columns=["climate", "controller", "train_env"]).set_index("label"),
                            "climate: entry (train env)", _number), ""]
    path = variant / "comparison.md"
    atomic_write_text(path, "\n".join(lines))
    return path
