"""Statistics of the controller benchmark (pure functions on the tables of :mod:`agents.benchmark`).

- Score of a run: its reward total R over the evaluation days, normalised
  (R - R_best_rule) / (R_mpc - R_best_rule): 0 = the best rule baseline (constant powers,
  thermostat, wet-bulb approach; the highest total), 1 = the MPC. On a plant with a ``logged`` run
  (the plant's own control, :mod:`agents.logged`) 0 is the better of the best rule and ``logged``,
  and every run counts only the days ``logged`` ran (:func:`logged_days`: it skips the days its
  calibration excluded).
- Savings (:func:`savings`): per agent entry and train env the mean over seeds of the cost a run saves
  against a reference run (``logged``, the best rule) over the same days, in EUR and %, with the
  bootstrap CI of that mean.
- Aggregates as rliable defines them (Agarwal et al., NeurIPS 2021), computed with scipy: the IQM
  (``scipy.stats.trim_mean`` with 25 % cut at each end, rliable's ``aggregate_iqm``) and the
  probability of improvement P(X > Y) + half the ties (the Mann-Whitney U of X over Y divided by
  n_X n_Y, rliable's ``probability_of_improvement``).
- 95 % CIs by the percentile stratified bootstrap (runs resampled with replacement within each
  task; one task here, the 20-day total, so it resamples the seeds), seeded.
- rliable itself is not a dependency: rliable 1.2 pins arch < 8, arch 7 does not import with
  pandas 3, and once rliable is installed rl_zoo3's CLI imports it (through ``rliable.library``)
  and crashes, so installing it broke ``rl_zoo3 train`` here.
- Performance profile: the fraction of runs with a score above tau, with bootstrap CIs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from scipy import stats

from agents.controllers import COMPARED_RULES, LOGGED, MPC  # LOGGED: on a plant, a candidate for the score's 0

__all__ = ["BOOTSTRAP_REPS", "RULE_BASELINES", "aggregate_scores", "best_rule", "bootstrap_ci",
           "improvement_probabilities", "iqm", "learning_curve_scores", "logged_days", "normalised_score",
           "performance_profile", "probability_of_improvement", "reference_totals", "run_scores", "savings",
           "target_check", "transfer_holds"]

RULE_BASELINES = COMPARED_RULES
BOOTSTRAP_REPS = 2000
TARGET_IQM = 0.5
"""The benchmark's target: the best surrogate-trained entry reaches this IQM score, with its CI above 0."""
TRANSFER_IQM_GAP = 0.1
"""The largest |IQM surrogate-trained - IQM truth-trained| for which the surrogate stands in (:func:`transfer_holds`)."""
RUN_KEYS = ["controller", "train_env", "seed"]


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean of ``scores``: trimmed mean, 25 % off each end (rliable's ``aggregate_iqm``)."""
    values = np.asarray(scores, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("iqm needs at least one score")
    return float(stats.trim_mean(values, proportiontocut=0.25))


def probability_of_improvement(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """P(a run of X scores above a run of Y), ties counted half (rliable's ``probability_of_improvement``)."""
    x_values, y_values = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x_values.size == 0 or y_values.size == 0:
        raise ValueError("probability_of_improvement needs at least one score on each side")
    u_statistic = stats.mannwhitneyu(x_values.reshape(-1), y_values.reshape(-1), alternative="greater").statistic
    return float(u_statistic) / (x_values.size * y_values.size)


def bootstrap_ci(samples: Sequence[np.ndarray], statistic: Callable[..., float], *, reps: int = BOOTSTRAP_REPS,
                 seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of ``statistic(*samples)``, each sample resampled (with replacement) on its own."""
    arrays = [np.asarray(sample, dtype=np.float64) for sample in samples]
    if any(array.size == 0 for array in arrays):
        raise ValueError("bootstrap_ci needs at least one value in every sample")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    rng = np.random.default_rng(seed)
    values = np.array([statistic(*(array[rng.integers(len(array), size=len(array))] for array in arrays))
                       for _ in range(reps)])
    tail = 100.0 * (1.0 - level) / 2.0
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def normalised_score(total: float | np.ndarray, best_rule: float, mpc: float) -> float | np.ndarray:
    """(R - R_best_rule) / (R_mpc - R_best_rule); ValueError if the two references are equal.

    A cheap MPC (``--quick``) can fall below the best rule; the score is then still this formula,
    with the scale reversed (the report says so).
    """
    if not (np.isfinite(mpc) and np.isfinite(best_rule)) or mpc == best_rule:
        raise ValueError(f"the MPC's reward total ({mpc!r}) must differ from the best rule's ({best_rule!r}) "
                         "for the score to be defined")
    return (total - best_rule) / (mpc - best_rule)


def _totals(results: pd.DataFrame, climate: str) -> pd.DataFrame:
    rows = results[results["climate"] == climate]
    if rows.empty:
        raise ValueError(f"results have no rows for climate {climate!r}")
    return rows.groupby(RUN_KEYS, dropna=False, sort=False)["reward_sum"].agg(["sum", "count"]).reset_index()


def logged_days(results: pd.DataFrame) -> pd.DataFrame:
    """``results`` on the days every baseline ran: with ``logged`` rows, the rows of the (climate, day) pairs
    that ``logged`` ran on (it skips the days its calibration excluded), else all of them."""
    logged = results.loc[results["controller"] == LOGGED, ["climate", "day"]]
    if logged.empty:
        return results
    kept = pd.MultiIndex.from_frame(results[["climate", "day"]]).isin(pd.MultiIndex.from_frame(logged))
    return results[kept]


def best_rule(results: pd.DataFrame, climate: str) -> tuple[str, float]:
    """(the rule baseline with the highest reward total in ``climate``, that total)."""
    totals = _totals(results, climate).set_index("controller")["sum"]
    missing = [name for name in (*RULE_BASELINES, MPC) if name not in totals.index]
    if missing:
        raise ValueError(f"results lack the baselines {missing} in climate {climate!r}")
    rules = totals[list(RULE_BASELINES)]
    return str(rules.idxmax()), float(rules.max())


def reference_totals(results: pd.DataFrame, climate: str) -> tuple[str, float, float]:
    """(the score's 0: the best rule's name, or ``logged`` where it has a higher reward total; that total;
    the MPC's total) in ``climate``."""
    name, total = best_rule(results, climate)
    totals = _totals(results, climate).set_index("controller")["sum"]
    if LOGGED in totals.index and totals[LOGGED] > total:
        name, total = LOGGED, float(totals[LOGGED])
    return name, total, float(totals[MPC])


def run_scores(results: pd.DataFrame, climate: str) -> pd.DataFrame:
    """One row per controller run in ``climate``: ``reward_total``, ``days`` and ``score``."""
    _, best_rule, mpc = reference_totals(results, climate)
    totals = _totals(results, climate).rename(columns={"sum": "reward_total", "count": "days"})
    day_counts = set(totals["days"])
    if len(day_counts) != 1:
        raise ValueError(f"runs in climate {climate!r} cover different numbers of days: {sorted(day_counts)}")
    totals["score"] = normalised_score(totals["reward_total"].to_numpy(), best_rule, mpc)
    return totals


def aggregate_scores(scores: pd.DataFrame, *, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> pd.DataFrame:
    """Per agent controller and train env: runs, IQM, its 95 % CI, mean, min and max of the scores."""
    agents = scores.dropna(subset=["train_env"])
    rows = []
    for (controller, train_env), group in agents.groupby(["controller", "train_env"], sort=True):
        values = group["score"].to_numpy()
        low, high = bootstrap_ci([values], iqm, reps=reps, seed=seed)
        rows.append({"controller": controller, "train_env": train_env, "runs": len(values), "iqm": iqm(values),
                     "ci_low": low, "ci_high": high, "mean": float(values.mean()), "min": float(values.min()),
                     "max": float(values.max())})
    return pd.DataFrame(rows)


def improvement_probabilities(scores: pd.DataFrame, *, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> pd.DataFrame:
    """Per algorithm trained on both envs: P(surrogate-trained run beats truth-trained run) and its 95 % CI."""
    rows = []
    for controller, group in scores.dropna(subset=["train_env"]).groupby("controller", sort=True):
        surrogate = group.loc[group["train_env"] == "surrogate", "score"].to_numpy()
        truth = group.loc[group["train_env"] == "truth", "score"].to_numpy()
        if surrogate.size and truth.size:
            low, high = bootstrap_ci([surrogate, truth], probability_of_improvement, reps=reps, seed=seed)
            rows.append({"controller": controller, "p_surrogate_beats_truth": probability_of_improvement(surrogate, truth),
                         "ci_low": low, "ci_high": high})
    return pd.DataFrame(rows, columns=["controller", "p_surrogate_beats_truth", "ci_low", "ci_high"])


def performance_profile(scores: np.ndarray, taus: np.ndarray, *, reps: int = BOOTSTRAP_REPS,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fraction of runs with score > tau, CI low, CI high) for each tau."""
    values = np.asarray(scores, dtype=np.float64)
    profile = np.array([(values > tau).mean() for tau in taus])
    bounds = np.array([bootstrap_ci([values], lambda sample, tau=tau: float((sample > tau).mean()), reps=reps,
                                    seed=seed) for tau in taus])
    return profile, bounds[:, 0], bounds[:, 1]


def learning_curve_scores(curves: pd.DataFrame, results: pd.DataFrame, climate: str, *,
                          reps: int = BOOTSTRAP_REPS, seed: int = 0) -> pd.DataFrame:
    """Per agent controller, train env and checkpoint ``steps``: IQM score over seeds and its 95 % CI."""
    _, best_rule, mpc = reference_totals(results, climate)
    totals = curves.groupby([*RUN_KEYS, "steps"], sort=True)["reward_sum"].sum().reset_index()
    totals["score"] = normalised_score(totals["reward_sum"].to_numpy(), best_rule, mpc)
    rows = []
    for (controller, train_env, steps), group in totals.groupby(["controller", "train_env", "steps"], sort=True):
        values = group["score"].to_numpy()
        low, high = bootstrap_ci([values], iqm, reps=reps, seed=seed)
        rows.append({"controller": controller, "train_env": train_env, "steps": int(steps), "runs": len(values),
                     "iqm": iqm(values), "ci_low": low, "ci_high": high})
    return pd.DataFrame(rows)


def transfer_holds(p_ci_low: float, p_ci_high: float, surrogate_iqm: float, truth_iqm: float) -> bool:
    """"The surrogate stands in for the truth": the CI of P(surrogate-trained > truth-trained) contains 0.5
    and the two IQMs differ by at most :data:`TRANSFER_IQM_GAP`."""
    return bool(p_ci_low <= 0.5 <= p_ci_high and abs(surrogate_iqm - truth_iqm) <= TRANSFER_IQM_GAP)


def target_check(aggregates: pd.DataFrame, improvement: pd.DataFrame) -> pd.DataFrame:
    """The target on one climate's :func:`aggregate_scores` and :func:`improvement_probabilities`, per entry
    trained on both envs: the surrogate-trained IQM and CI, whether it reaches :data:`TARGET_IQM` with
    ``ci_low`` > 0 (``meets_target``), the truth-trained IQM, P(surrogate-trained > truth-trained) with its
    CI, and whether the surrogate stands in (``transfer_holds``, :func:`transfer_holds`).
    Sorted by the surrogate-trained IQM, best first."""
    probabilities = improvement.set_index("controller")
    rows = []
    for controller, group in aggregates.groupby("controller", sort=True):
        by_env = group.set_index("train_env")
        if not {"truth", "surrogate"} <= set(by_env.index):
            continue
        surrogate, truth = by_env.loc["surrogate"], by_env.loc["truth"]
        p = probabilities.loc[controller]
        rows.append({"controller": controller, "surrogate_iqm": surrogate["iqm"], "surrogate_ci_low": surrogate["ci_low"],
                     "surrogate_ci_high": surrogate["ci_high"], "truth_iqm": truth["iqm"],
                     "p_surrogate_beats_truth": p["p_surrogate_beats_truth"], "p_ci_low": p["ci_low"],
                     "p_ci_high": p["ci_high"],
                     "meets_target": bool(surrogate["iqm"] >= TARGET_IQM and surrogate["ci_low"] > 0.0),
                     "transfer_holds": transfer_holds(p["ci_low"], p["ci_high"], surrogate["iqm"], truth["iqm"])})
    columns = ["controller", "surrogate_iqm", "surrogate_ci_low", "surrogate_ci_high", "truth_iqm",
               "p_surrogate_beats_truth", "p_ci_low", "p_ci_high", "meets_target", "transfer_holds"]
    return pd.DataFrame(rows, columns=columns).sort_values("surrogate_iqm", ascending=False, ignore_index=True)


def savings(results: pd.DataFrame, climate: str, reference: str, *, reps: int = BOOTSTRAP_REPS,
            seed: int = 0) -> pd.DataFrame:
    """What each controller saves against the baseline ``reference`` in ``climate``, over the days of
    ``results`` (:func:`logged_days` first, so that every run covers the reference's days).

    Per controller and train env (empty for a baseline): ``runs``, the mean over runs of the saved cost
    (reference's ``cost_eur`` total - the run's) with its 95 % bootstrap CI (``saving_eur``, ``ci_low_eur``,
    ``ci_high_eur``), the same in % of the reference's cost (``saving_pct``...), the mean band violation
    [K·h] and the reference's cost [EUR]. One run (a baseline): the CI is its value.
    """
    rows = results[results["climate"] == climate]
    totals = rows.groupby(RUN_KEYS, dropna=False, sort=False)[["cost_eur", "violation_kh"]].sum().reset_index()
    base = totals[totals["controller"] == reference]
    if len(base) != 1:
        raise ValueError(f"reference {reference!r} must be one baseline run in climate {climate!r}, found {len(base)}")
    base_cost = float(base["cost_eur"].iloc[0])
    if not base_cost > 0:
        raise ValueError(f"reference {reference!r} costs {base_cost!r} EUR in climate {climate!r}: no saving in % "
                         "of it")
    table = []
    for (controller, train_env), group in totals.groupby(["controller", "train_env"], dropna=False, sort=True):
        if controller == reference:
            continue
        saved = base_cost - group["cost_eur"].to_numpy()
        low, high = bootstrap_ci([saved], np.mean, reps=reps, seed=seed)
        table.append({"controller": controller, "train_env": train_env, "runs": len(saved),
                      "saving_eur": float(saved.mean()), "ci_low_eur": low, "ci_high_eur": high,
                      "saving_pct": 100.0 * float(saved.mean()) / base_cost, "ci_low_pct": 100.0 * low / base_cost,
                      "ci_high_pct": 100.0 * high / base_cost, "violation_kh": float(group["violation_kh"].mean()),
                      "reference_cost_eur": base_cost})
    return pd.DataFrame(table, columns=["controller", "train_env", "runs", "saving_eur", "ci_low_eur", "ci_high_eur",
                                        "saving_pct", "ci_low_pct", "ci_high_pct", "violation_kh",
                                        "reference_cost_eur"])
