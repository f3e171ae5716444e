"""The chain rule through one minute's LSTM cell, compiled: the backward pass's element-wise core on CPU.

:class:`surrogates.lstm_autograd.TwoLayerUnroll` calls it once per minute and layer, where torch
needs ~10 element-wise passes over the batch for the same arithmetic (its
``_cell_backward_torch``, used on other devices). Both are tested equal to the autograd reference
of ``RecurrentSurrogate.unroll``. fastmath lets LLVM vectorise and reassociate; the results
agree with the torch ops to float32 rounding, not bit for bit.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, fastmath=True, inline="always")
def _act_grad(y, sigmoid: bool):
    """d act / dx in terms of y = act(x): sigmoid y (1 - y), tanh 1 - y²."""
    return y * (np.float32(1.0) - y) if sigmoid else np.float32(1.0) - y * y


@numba.njit(cache=True, nogil=True, fastmath=True)
def cell_backward(grad_z: np.ndarray, gates: np.ndarray, act_cell: np.ndarray, cell_prev: np.ndarray,
                  dh: np.ndarray, dc_next: np.ndarray, sigmoid: bool) -> None:
    """dz (B, 4U) of one minute into ``grad_z``, from its activated gates (B, 4U), act(c), c_{k-1} and dh (B, U).

    ``dc_next`` (B, U) holds dc of minute k + 1 times its forget gate and is replaced by this
    minute's dc times its forget gate, for minute k - 1.
    """
    batch, units = dh.shape
    for b in range(batch):
        for j in range(units):
            i = gates[b, j]
            f = gates[b, units + j]
            g = gates[b, 2 * units + j]
            o = gates[b, 3 * units + j]
            act = act_cell[b, j]
            dh_bj = dh[b, j]
            dc = dc_next[b, j] + dh_bj * (o * _act_grad(act, sigmoid))
            grad_z[b, j] = dc * g * _act_grad(i, True)
            grad_z[b, units + j] = dc * cell_prev[b, j] * _act_grad(f, True)
            grad_z[b, 2 * units + j] = dc * i * _act_grad(g, sigmoid)
            grad_z[b, 3 * units + j] = dh_bj * act * _act_grad(o, True)
            dc_next[b, j] = dc * f
