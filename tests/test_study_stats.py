"""Statistics behind the study's claims (surrogates.study.stats) on inputs with known answers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from surrogates.study.stats import (
    convergence_iteration,
    convergence_table,
    flexibility_points,
    hull_area,
    order_reversals,
    paired_wilcoxon,
)


def _results(differences: np.ndarray) -> pd.DataFrame:
    rows = []
    for index, difference in enumerate(differences):
        period, fold = (1, 3, 5, 7)[index // 5], index % 5
        base = 0.1 + 0.01 * index
        rows += [{"model": "a", "period_months": period, "fold": fold, "horizon_min": 60, "mae_k": base + difference},
                 {"model": "b", "period_months": period, "fold": fold, "horizon_min": 60, "mae_k": base}]
    return pd.DataFrame(rows)


def test_wilcoxon_pairs_on_period_and_fold():
    worse = paired_wilcoxon(_results(np.linspace(0.01, 0.05, 20)), "a", "b", 60)
    assert worse["n_pairs"] == 20 and worse["median_difference_k"] == pytest.approx(0.03)
    assert worse["p_value"] < 1e-4  # a is worse on every pair
    assert paired_wilcoxon(_results(np.linspace(0.01, 0.05, 20)), "a", "b", 60, "less")["p_value"] > 0.99
    mixed = paired_wilcoxon(_results(np.tile([0.01, -0.01], 10) * np.arange(1, 21)), "a", "b", 60)
    assert mixed["p_value"] > 0.5
    assert paired_wilcoxon(_results(np.zeros(20)), "a", "b", 60)["p_value"] == 1.0
    with pytest.raises(ValueError, match="model 'c'"):
        paired_wilcoxon(_results(np.zeros(20)), "a", "c", 60)


def test_order_reversals_tell_a_swap_of_separated_models_from_a_swap_of_ties():
    """5 folds (period 1): a is worse than b on every fold after, not before; then a swap of two models
    that each win on some folds."""
    before = _results(np.array([-0.01, -0.01, 0.01, -0.01, -0.01]))  # a better on average, not on every fold
    after = _results(np.full(5, 0.02))  # a worse on every fold: p = 1/32
    assert order_reversals(["a", "b"], ["b", "a"], before, after, 60) == [("a", "b", True)]
    assert order_reversals(["a", "b"], ["b", "a"], before, after, 60, alpha=0.01) == [("a", "b", False)]
    assert order_reversals(["b", "a"], ["b", "a"], after, after, 60) == []
    mixed = np.array([0.01, -0.01, 0.01, -0.01, 0.005])  # b better on average, a on 2 of 5 folds
    assert order_reversals(["b", "a"], ["a", "b"], _results(mixed), _results(-mixed), 60) == [("b", "a", False)]


def test_convergence_iteration_of_a_step_and_of_a_flat_curve():
    step = np.r_[np.full(100, 10.0), np.ones(900)]
    # one decade of fall; 95 % of it in log10 is reached by the first value 1 after the step
    assert convergence_iteration(step, window=1) == 101
    # smoothed over 25 the mean only gets within 10^0.05 of 1 once its window holds no 10
    assert convergence_iteration(step, window=25) == 125
    noisy_flat = 1.0 + 0.05 * np.random.default_rng(0).standard_normal(1000)
    assert convergence_iteration(noisy_flat) == 25  # falls < 0.1 decade: converged at its first point
    with pytest.raises(ValueError, match="finite positive"):
        convergence_iteration([1.0, float("nan")])
    jobs = [{"model": "m", "period_months": 1, "fold": fold,
             "loss_history": {"phase": ["adam"] * 1000 + ["lbfgs"] * 5,
                              "loss": [10.0] * 100 + [1.0] * 900 + [0.5] * 5}}
            for fold in range(2)] + [{"model": "g", "period_months": 1, "fold": 0, "loss_history": None}]
    table = convergence_table(jobs)
    assert table.to_dict("records") == [{"model": "m", "period_months": 1, "converged_at": 125,
                                         "adam_iterations": 1000}]


def test_flexibility_points_and_hull_area():
    ramp = 20.0 + np.arange(61) / 60.0  # +1 K per hour
    points = flexibility_points(ramp)
    assert points.shape == (60, 2)
    np.testing.assert_allclose(points[:, 0], 0.6)  # RoC = 0.6 x 1 K/h
    np.testing.assert_allclose(points[:, 1], 0.6 * (ramp[1:] - 9.0))
    assert hull_area(points) < 1e-12  # collinear (rounding leaves a sliver)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float)
    assert hull_area(square) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="basin_temp_c"):
        flexibility_points(np.array([20.0]))
