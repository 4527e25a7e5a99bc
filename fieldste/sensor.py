"""Gaussian sensor model (eq. 3-8): one formula for the simulator's measurement generator and the filter's
log-likelihood.

sigma_T = sqrt((beta C)^2 + sigma_env^2) (eq. 6, 8). With ``clip_at_zero`` (a real sensor cannot read below zero)
the generator returns ``max(z, 0)`` and the likelihood of a zero reading is the censored mass
``P(z <= 0) = Phi(-C / sigma_T)``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import log_ndtr

_HALF_LOG_2PI = 0.5 * np.log(2.0 * np.pi)


def sigma_total(c, sigma_env: float, beta: float):
    """Eq. 8: total noise std for mean concentration ``c`` (same units as ``c``)."""
    c = np.asarray(c, dtype=float)
    return np.sqrt((beta * c) ** 2 + sigma_env**2)


def sample_measurement(c, sigma_env: float, beta: float, rng: np.random.Generator, clip_at_zero: bool = False):
    """Eq. 3-6: one noisy reading per element of ``c``."""
    c = np.asarray(c, dtype=float)
    z = c + sigma_total(c, sigma_env, beta) * rng.standard_normal(c.shape)
    return np.maximum(z, 0.0) if clip_at_zero else z


def log_likelihood(z, c, sigma_env: float, beta: float, clip_at_zero: bool = False):
    """Eq. 7 in the log domain: log p(z | C = c). Broadcasts ``z`` against ``c``.

    With ``clip_at_zero`` a reading ``z <= 0`` is censored: log Phi(-c / sigma_T).
    """
    c = np.asarray(c, dtype=float)
    z = np.asarray(z, dtype=float)
    s = sigma_total(c, sigma_env, beta)
    u = (z - c) / s
    ll = -0.5 * u * u - np.log(s) - _HALF_LOG_2PI
    if clip_at_zero:
        ll = np.where(z <= 0.0, log_ndtr(-c / s), ll)
    return ll
