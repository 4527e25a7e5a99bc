"""Mutual information of the next measurement (eq. 19) and the predictive entropy (entrotaxis), batched.

The future reading z is discretised into ``n_bins`` inner bins plus two open outer bins, so every particle's row
P(b | i) sums to one (docs/conventions.md, "Discretised measurement"):

- edges are uniform in ``asinh(z / z0)`` with ``z0 = sigma_env / beta`` (noise is about ``beta`` in that
  coordinate for every C, so bins are about equally informative), from a low edge (``-z_sigmas * sigma_env``; 0 for
  a sensor that clips at zero, whose lower open bin is then exactly the censored mass at 0) to a high edge
  (the weighted ``high_quantile`` of the predicted C plus ``z_sigmas`` sigma_T there);
- P(b | i) = Phi((e_{b+1} - C_i) / s_i) - Phi((e_b - C_i) / s_i);
- I = sum_b sum_i w_i P(b|i) [log P(b|i) - log P(b)],  P(b) = sum_i w_i P(b|i)  (= H(w) - E_b H(w | b)),
  with log-weights in and logs of the probabilities (0 log 0 = 0).

Shapes: ``c (B, C, Np)`` predictions at C candidate positions, ``logw (B, Np)``; results ``(B, C)``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from fieldste import kernels
from fieldste.config import InfoConfig, SensorConfig
from fieldste.sensor import sigma_total

_MIN_BETA = 0.05


def _weighted_quantile(values: np.ndarray, w: np.ndarray, q: float) -> np.ndarray:
    """Per-row weighted quantile of ``values (B, N)`` with weights ``w (B, N)`` summing to one."""
    order = np.argsort(values, axis=1)
    v = np.take_along_axis(values, order, axis=1)
    cw = np.cumsum(np.take_along_axis(w, order, axis=1), axis=1)
    k = np.minimum((cw < q * cw[:, -1:]).sum(axis=1), values.shape[1] - 1)
    return v[np.arange(values.shape[0]), k]


def bin_edges(c: np.ndarray, logw: np.ndarray, sensor: SensorConfig, info: InfoConfig) -> np.ndarray:
    """Inner bin edges ``(B, n_bins + 1)`` shared by all candidates of one decision."""
    w = np.exp(logw)
    cmax = c.max(axis=1)                                              # (B, Np): the highest over candidates
    top = _weighted_quantile(cmax, w, info.high_quantile)
    z_hi = top + info.z_sigmas * sigma_total(top, sensor.sigma_env, sensor.beta)
    z_lo = 0.0 if sensor.clip_at_zero else -info.z_sigmas * sensor.sigma_env
    z0 = sensor.sigma_env / max(sensor.beta, _MIN_BETA)
    u_lo = np.arcsinh(z_lo / z0)
    u_hi = np.arcsinh(np.maximum(z_hi, z_lo + 1e-9) / z0)
    t = np.linspace(0.0, 1.0, info.n_bins + 1)
    return np.sinh(u_lo + (u_hi - u_lo)[:, None] * t[None, :]) * z0


def bin_probabilities(c: np.ndarray, edges: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """P(b | i) for every candidate and particle: ``(B, C, Np, n_bins + 2)``; each row sums to one.

    Differences of the normal CDF at consecutive edges, with 0 and 1 at the open ends. The CDF is monotone, so no
    bin is negative; the absolute error of a bin is about 1e-16, far below what moves the information terms."""
    inv_s = 1.0 / sigma_total(c, sensor.sigma_env, sensor.beta)
    u = (edges[:, None, None, :] - c[..., None]) * inv_s[..., None]   # (B, C, Np, n_bins + 1)
    cdf = ndtr(u)
    b, k, n, m = u.shape
    p = np.empty((b, k, n, m + 1))
    p[..., 0] = cdf[..., 0]
    np.subtract(cdf[..., 1:], cdf[..., :-1], out=p[..., 1:-1])
    np.subtract(1.0, cdf[..., -1], out=p[..., -1])
    return p


def subsample(theta: np.ndarray, logw: np.ndarray, m: int):
    """Deterministic systematic subsample of ``m`` equally weighted particles per environment (``m <= 0`` or
    ``m >= Np`` keeps all). The information terms are evaluated on it: every candidate of a decision sees the
    same subsample, so comparisons between candidates stay consistent."""
    b, n = logw.shape
    if m <= 0 or m >= n:
        return theta, logw
    cdf = np.cumsum(np.exp(logw), axis=1)
    cdf /= cdf[:, -1:]
    u = (np.arange(m) + 0.5) / m
    if b == 1:                                  # the robot's decision: the same indices without the row offsets
        idx = np.minimum(np.searchsorted(cdf[0], u, side="right"), n - 1)
        return theta[:, idx], np.full((1, m), -np.log(m))
    offs = np.arange(b)[:, None]
    flat = np.searchsorted((cdf + offs).ravel(), (u[None, :] + offs).ravel(), side="right")
    idx = np.minimum(flat.reshape(b, m) - offs * n, n - 1)
    return np.take_along_axis(theta, idx[..., None], axis=1), np.full((b, m), -np.log(m))


def _xlogx(p: np.ndarray) -> np.ndarray:
    return p * np.log(np.maximum(p, 1e-300))


def mutual_information_from_probs(p: np.ndarray, logw: np.ndarray) -> np.ndarray:
    """Eq. 19 from bin probabilities ``p (B, C, Np, M)``: I = H(P(b)) - sum_i w_i H(P(b | i)), in nats."""
    w = np.exp(logw)[:, None, None, :]                                # (B, 1, 1, Np)
    pb = (w @ p)[:, :, 0, :]                                          # (B, C, M)
    h_pred = -_xlogx(pb).sum(axis=-1)
    h_cond = -(w @ _xlogx(p).sum(axis=-1)[..., None])[..., 0, 0]     # (B, C)
    return np.maximum(h_pred - h_cond, 0.0)


def predictive_entropy_from_probs(p: np.ndarray, logw: np.ndarray) -> np.ndarray:
    """Entrotaxis: H(P(b)) of the predictive measurement distribution, in nats."""
    pb = (np.exp(logw)[:, None, None, :] @ p)[:, :, 0, :]
    return -_xlogx(pb).sum(axis=-1)


def variance_reduction_from_probs(p: np.ndarray, logw: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Expected reduction of the position variance tr Cov_xy (the quantity the stop rule thresholds) by the next
    binned reading, from ``p (B, C, Np, M)``, ``logw (B, Np)`` and particle positions ``xy (B, Np, 2)``, in m^2.

    With posterior weights w_i P(b|i) / P(b) after bin b, E_b[tr Cov_xy | b] = sum_i w_i |x_i|^2 -
    sum_b |m_b|^2 / P(b), m_b = sum_i w_i P(b|i) x_i; the reduction is sum_b |m_b|^2 / P(b) - |sum_i w_i x_i|^2
    (>= 0: the variance a reading is expected to remove)."""
    w = np.exp(logw)                                                  # (B, Np)
    pb = (w[:, None, None, :] @ p)[:, :, 0, :]                        # (B, C, M)
    wx = w[..., None] * xy                                            # (B, Np, 2)
    m = np.einsum("bcnm,bnk->bcmk", p, wx)                            # (B, C, M, 2)
    explained = ((m ** 2).sum(axis=-1) / np.maximum(pb, 1e-300)).sum(axis=-1)   # (B, C)
    mean2 = (wx.sum(axis=1) ** 2).sum(axis=-1)                        # (B,)
    return np.maximum(explained - mean2[:, None], 0.0)


def _compiled(c: np.ndarray, logw: np.ndarray, sensor: SensorConfig, info: InfoConfig):
    """``(mi, h_pred)`` from :func:`fieldste.kernels.binned_information` on this module's bin edges."""
    c = np.ascontiguousarray(c, dtype=float)
    edges = np.ascontiguousarray(bin_edges(c, logw, sensor, info))
    return kernels.binned_information(c, np.ascontiguousarray(logw, dtype=float), edges, float(sensor.sigma_env),
                                      float(sensor.beta), kernels.NDTR_UPPER_ONE)


def mutual_information(c: np.ndarray, logw: np.ndarray, sensor: SensorConfig, info: InfoConfig) -> np.ndarray:
    """Eq. 19 at each candidate: ``c (B, C, Np)`` predictions, ``logw (B, Np)`` -> ``(B, C)`` nats (compiled when
    :mod:`fieldste.kernels` is active; equal to rounding)."""
    if kernels.active():
        return _compiled(c, logw, sensor, info)[0]
    p = bin_probabilities(c, bin_edges(c, logw, sensor, info), sensor)
    return mutual_information_from_probs(p, logw)


def predictive_entropy(c: np.ndarray, logw: np.ndarray, sensor: SensorConfig, info: InfoConfig) -> np.ndarray:
    """Entropy of the predictive distribution of the binned reading at each candidate -> ``(B, C)`` nats."""
    if kernels.active():
        return _compiled(c, logw, sensor, info)[1]
    p = bin_probabilities(c, bin_edges(c, logw, sensor, info), sensor)
    return predictive_entropy_from_probs(p, logw)
