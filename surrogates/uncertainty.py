"""Uncertainty of a least-squares fit that can be trusted: a covariance that is positive semi-definite,
parameters the data do not fix named as such, the AR(1) inflation of the standard errors, and the
correlations (used by :meth:`surrogates.greybox.GreyBox.fit`).

Covariance (:func:`covariance`): s² (JᵀJ)⁺ with the pseudo-inverse taken through the SVD of the
column-normalised Jacobian J D⁻¹ (D the column norms, so that the rank test does not depend on the
parameters' units): singular values below :data:`RANK_RTOL` of the largest count as zero. The result,
V diag(1/σ²) Vᵀ over the kept singular vectors, is PSD by construction, so every correlation lies in
[-1, 1]. A parameter whose Jacobian column is ~0 (:data:`INSENSITIVE_RTOL` of the largest column), or
whose unit vector has more than :data:`NULL_SPACE_WEIGHT` of its squared length in the dropped singular
vectors (the data fix a combination of it with others, not it), is *insensitive*: its variance is
unbounded, and it gets no standard error (NaN here, None in reports), never the pseudo-inverse's
meaningless small one.

Inflation (:func:`ar1_inflation`): free-run residuals carry one minute's error into the next. For
residuals with lag-1 autocorrelation rho, an AR(1) process has var(mean) = var/n x (1 + rho) / (1 - rho)
for long series, so the standard errors are multiplied by sqrt((1 + rho) / (1 - rho)).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["INSENSITIVE_RTOL", "NULL_SPACE_WEIGHT", "RANK_RTOL", "Covariance", "ar1_inflation", "correlation",
           "covariance"]

RANK_RTOL = 1e-6
"""Singular values of the column-normalised Jacobian below this fraction of the largest count as zero: a
2-point finite-difference Jacobian is good to ~1e-8 relative, and a pair of parameters correlated at
1 - 1e-12 (a singular value of ~1e-6) is exactly degenerate for any data."""
INSENSITIVE_RTOL = 1e-8
"""A Jacobian column whose norm is at most this fraction of the largest column's is ~0: no sensitivity."""
NULL_SPACE_WEIGHT = 0.01
"""A parameter with more than this squared weight in the dropped singular vectors is not fixed by the data."""


@dataclasses.dataclass(frozen=True)
class Covariance:
    """A parameter covariance and which parameters the data determine."""

    matrix: np.ndarray
    """(p, p), PSD on the determined parameters; NaN in the rows and columns of the others."""
    determined: np.ndarray
    """(p,) bool: the parameter has a finite variance."""
    rank: int
    """Number of singular values kept."""
    singular_values: np.ndarray
    """Of the column-normalised Jacobian, descending."""
    null_weight: np.ndarray
    """(p,) the squared length of each parameter's unit vector in the dropped singular vectors: 0 when the data
    fix it alone, 1 when they do not depend on it at all (a ~0 Jacobian column), between when they fix only a
    combination of it with others."""


def covariance(jacobian: np.ndarray, residual_variance: float) -> Covariance:
    """The Gauss-Newton covariance ``residual_variance`` x (JᵀJ)⁺ of ``jacobian`` (n, p) (module docstring)."""
    jacobian = np.asarray(jacobian, dtype=np.float64)
    if jacobian.ndim != 2 or not np.isfinite(jacobian).all():
        raise ValueError(f"jacobian must be a finite 2-D array, got shape {jacobian.shape}")
    if not (math.isfinite(residual_variance) and residual_variance >= 0):
        raise ValueError(f"residual_variance must be a finite number >= 0, got {residual_variance!r}")
    p = jacobian.shape[1]
    norms = np.linalg.norm(jacobian, axis=0)
    sensitive = norms > INSENSITIVE_RTOL * norms.max() if p and norms.max() > 0 else np.zeros(p, dtype=bool)
    matrix = np.full((p, p), np.nan)
    determined = sensitive.copy()
    null_weight = np.where(sensitive, 0.0, 1.0)
    singular = np.zeros(0)
    rank = 0
    if sensitive.any():
        scaled = jacobian[:, sensitive] / norms[sensitive]
        _, singular, vt = np.linalg.svd(scaled, full_matrices=False)
        keep = singular > RANK_RTOL * singular[0]
        rank = int(keep.sum())
        v_kept, v_null = vt[keep].T, vt[~keep].T
        inner = (v_kept / singular[keep] ** 2) @ v_kept.T / np.outer(norms[sensitive], norms[sensitive])
        weight = np.sum(v_null**2, axis=1)
        fixed_by_data = weight <= NULL_SPACE_WEIGHT
        columns = np.flatnonzero(sensitive)
        null_weight[columns] = weight
        determined[columns[~fixed_by_data]] = False
        ok = columns[fixed_by_data]
        matrix[np.ix_(ok, ok)] = residual_variance * inner[np.ix_(fixed_by_data, fixed_by_data)]
    return Covariance(matrix=matrix, determined=determined, rank=rank, singular_values=singular,
                      null_weight=null_weight)


def correlation(cov: Covariance) -> np.ndarray:
    """The correlation matrix of ``cov``: in [-1, 1], symmetric, 1 on the diagonal of the determined
    parameters; NaN for the undetermined ones (and for a parameter of zero variance)."""
    std = np.sqrt(np.clip(np.diag(cov.matrix), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = cov.matrix / np.outer(std, std)
    out = np.clip((out + out.T) / 2.0, -1.0, 1.0)  # rounding only: |c_ij| <= sqrt(c_ii c_jj) for a PSD matrix
    usable = np.isfinite(np.diag(out))
    out[np.diag_indices_from(out)] = np.where(usable, 1.0, np.nan)
    return out


def ar1_inflation(rho: float) -> float:
    """sqrt((1 + rho) / (1 - rho)): the factor on standard errors for residuals of lag-1 autocorrelation
    ``rho`` (module docstring); inf for rho >= 1."""
    if not (math.isfinite(rho) and -1.0 < rho):
        raise ValueError(f"rho must be a finite number in (-1, 1], got {rho!r}")
    return math.sqrt((1.0 + rho) / (1.0 - rho)) if rho < 1.0 else math.inf
