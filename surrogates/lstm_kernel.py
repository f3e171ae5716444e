"""The recurrent surrogates' minute step as compiled scalar code (float64), for rollouts and envs.

One minute of :class:`surrogates.models.RecurrentSurrogate` for one tower: the same arithmetic as
its torch ``_step_projected`` (gate order input, forget, cell, output; layer 2 reads [h1, h2]),
written as loops so that a batch is a ``prange`` over towers of the same scalar code. That gives
the same bits for a tower whether it runs alone or among 1024 others, and costs a few µs per
tower-minute instead of the ~10 µs per torch op that dominates one small LSTM step.
"""

from __future__ import annotations

import math

import numba
import numpy as np

KernelWeights = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""(w_in (F [+1], 4U), b1 (4U,), w_rec1 (U, 4U), w2 (2U, 4U), b2 (4U,), head_w (U,), head_b (1,)) float64;
the last row of w_in is the feedback weight of PhyLSTM_WF."""


def kernel_weights(model) -> KernelWeights:
    """Float64 copies of a recurrent surrogate's weights in the kernel's layout."""
    w = {name: value.detach().double().numpy() for name, value in model.named_parameters()}
    return tuple(np.ascontiguousarray(array) for array in (
        w["weight_in1"], w["bias1"], w["weight_rec1"], w["weight2"], w["bias2"], w["head.weight"][0], w["head.bias"]))


def kernel_scales(model) -> np.ndarray:
    """(T_b mean [°C], T_b std [K], one-minute increment std [K]) of the model's normalisation."""
    norm = model.normalization
    return np.array([norm.basin_temp_mean_c, norm.basin_temp_std_k, norm.increment_std_k])


@numba.njit(cache=True, nogil=True)
def _gate(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


@numba.njit(cache=True, nogil=True)
def _cell(gates: np.ndarray, h: np.ndarray, c: np.ndarray, sigmoid: bool) -> None:
    """LSTM cell update in place; ``sigmoid``: the paper's sigmoid cell activation, else tanh."""
    units = h.shape[0]
    for j in range(units):
        g = _gate(gates[2 * units + j]) if sigmoid else math.tanh(gates[2 * units + j])
        c[j] = _gate(gates[units + j]) * c[j] + _gate(gates[j]) * g
        h[j] = _gate(gates[3 * units + j]) * (_gate(c[j]) if sigmoid else math.tanh(c[j]))


@numba.njit(cache=True, nogil=True)
def lstm_minute(features: np.ndarray, prev_temp_c: float, state: np.ndarray, gates: np.ndarray,
                weights: KernelWeights, feedback: bool, sigmoid: bool, scales: np.ndarray) -> float:
    """Advance one tower by one minute; returns T_b at the minute's end [°C].

    features: the minute's z-scored inputs (F,); prev_temp_c: T_b at the previous minute's end
    (PhyLSTM_WF's feedback input and the base of its increment); state (4, U): h1, c1, h2, c2,
    updated in place; gates: a (4U,) work buffer.
    """
    w_in, b1, w_rec1, w2, b2, head_w, head_b = weights
    units = state.shape[1]
    n_features = features.shape[0]
    prev_z = (prev_temp_c - scales[0]) / scales[1] if feedback else 0.0
    n_gates = 4 * units
    # Row-wise accumulation (gates innermost, contiguous) lets LLVM vectorise the small mat-vecs.
    for g in range(n_gates):
        gates[g] = b1[g] + prev_z * w_in[n_features, g] if feedback else b1[g]
    for i in range(n_features):
        x = features[i]
        for g in range(n_gates):
            gates[g] += x * w_in[i, g]
    for j in range(units):
        h = state[0, j]
        for g in range(n_gates):
            gates[g] += h * w_rec1[j, g]
    _cell(gates, state[0], state[1], sigmoid)
    for g in range(n_gates):
        gates[g] = b2[g]
    for j in range(2 * units):
        h = state[0, j] if j < units else state[2, j - units]
        for g in range(n_gates):
            gates[g] += h * w2[j, g]
    _cell(gates, state[2], state[3], sigmoid)
    out = head_b[0]
    for j in range(units):
        out += head_w[j] * state[2, j]
    return prev_temp_c + scales[2] * out if feedback else scales[0] + scales[1] * out


@numba.njit(cache=True, nogil=True, parallel=True)
def rollout_batch(features: np.ndarray, history_c: np.ndarray, weights: KernelWeights, feedback: bool,
                  sigmoid: bool, scales: np.ndarray, out: np.ndarray) -> None:
    """Free-run rollouts: per row, warm up from a zero state on the K history minutes (measured
    T_b fed back; the first minute uses its own value as "previous"), then feed back predictions.

    features (B, K + h, F) z-scored; history_c (B, K) [°C]; out (B, h) gets T_b [°C].
    """
    n_rows, n_minutes = features.shape[:2]
    k_hist = history_c.shape[1]
    units = weights[2].shape[0]
    for b in numba.prange(n_rows):
        state = np.zeros((4, units))
        gates = np.empty(4 * units)
        prev = history_c[b, 0]
        for k in range(n_minutes):
            if 1 <= k <= k_hist:
                prev = history_c[b, k - 1]
            temp = lstm_minute(features[b, k], prev, state, gates, weights, feedback, sigmoid, scales)
            if k >= k_hist:
                out[b, k - k_hist] = temp
                prev = temp
