"""Small numerical helpers shared by the filter and the features."""

from __future__ import annotations

import numpy as np


def logsumexp(a: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """log(sum(exp(a))) along ``axis``, stable; rows that are all ``-inf`` give ``-inf``.

    (scipy.special.logsumexp does the same with more generality and several times the overhead on the
    small batched arrays of the environment step; at the robot's B = 1 the cost is the count of NumPy calls and
    arrays, which this keeps low without changing a bit of the result.)"""
    a = np.asarray(a)
    m = a.max(axis=axis, keepdims=True)
    if not np.isfinite(m).all():
        m = np.where(np.isfinite(m), m, 0.0)
    e = a - m
    e = np.exp(e, out=e) if e.dtype.kind == "f" else np.exp(e)      # in place: the same values, one array fewer
    out = np.log(e.sum(axis=axis, keepdims=True))
    out += m
    return out if keepdims else np.squeeze(out, axis=axis)


def weighted_choice(rng: np.random.Generator, p: np.ndarray) -> int:
    """``rng.choice(len(p), p=p)`` for probabilities ``p`` that sum to one: the same index from the same single
    ``rng.random()`` draw (NumPy's algorithm: the normalised cumulative sum, searched to the right), without
    ``choice``'s argument checks, which cost twice the draw (a test pins it to ``choice``)."""
    cdf = np.cumsum(p)
    cdf /= cdf[-1]
    return int(cdf.searchsorted(rng.random(), side="right"))
