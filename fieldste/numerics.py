"""Small numerical helpers shared by the filter and the features."""

from __future__ import annotations

import numpy as np


def logsumexp(a: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """log(sum(exp(a))) along ``axis``, stable; rows that are all ``-inf`` give ``-inf``.

    (scipy.special.logsumexp does the same with more generality and several times the overhead on the
    small batched arrays of the environment step.)"""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out if keepdims else np.squeeze(out, axis=axis)
