"""Sensor models (eq. 3-8): one formula for the simulator's measurement generator and the filter's
log-likelihood, per model.

``gaussian`` (the paper's, default): sigma_T = sqrt((beta C)^2 + sigma_env^2) (eq. 6, 8). With ``clip_at_zero``
(a real sensor cannot read below zero) the generator returns ``max(z, 0)`` and the likelihood of a zero reading is
the censored mass ``P(z <= 0) = Phi(-C / sigma_T)``.

``park_truncated`` (Park et al. 2022's generator, docs/conventions.md "park2022"): the truth is
``C' = max(C - offset, 0)``; then ``c1 ~ N(C', sigma_env)`` redrawn until ``c1 >= 0`` and ``z ~ N(c1, beta c1)``
redrawn until ``z >= 0``. Its likelihood is the exact marginal

    p(z | C') = 1 / (Phi(C' / sigma_env) Phi(1 / beta)) * int_0^inf phi_sigma_env(c - C') phi((z - c) / (beta c))
                / (beta c) dc

(the second truncation's normaliser P(z >= 0 | c1) = Phi(1 / beta) is the same for every c1 > 0). The integral is
computed by Gauss-Hermite quadrature centred on the integrand's mode (:func:`park_log_likelihood_quadrature`) once
per (sigma_env, beta) on a grid, and interpolated from that table (:func:`park_log_likelihood`); errors against
direct integration are pinned by the tests (docs/conventions.md, "park2022").

:func:`measure` and :func:`sensor_log_likelihood` dispatch on a :class:`fieldste.config.SensorConfig`; the
``gaussian`` functions keep their scalar signatures.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.special import log_ndtr

_HALF_LOG_2PI = 0.5 * np.log(2.0 * np.pi)

PARK_NODES = 12
"""Gauss-Hermite nodes of the ``park_truncated`` likelihood."""
PARK_NEWTON = 4
"""Newton steps that centre the quadrature on the mode of the integrand."""

_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(PARK_NODES)
_GH_A = np.log(_GH_W / _GH_W.sum()) + 0.5 * _GH_X * _GH_X
_Z_FLOOR = 1e-9      # readings are >= 0; a zero reading (probability 0 under the model) is read as 1e-9
_C_FLOOR = 1e-12     # quadrature nodes at or below zero (far tails) are evaluated at this c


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


def _redraw_negative(mean: np.ndarray, std: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``N(mean, std)`` per element, each negative draw redrawn until it is not (vectorised, in element order)."""
    x = mean + std * rng.standard_normal(mean.shape)
    bad = np.nonzero(x < 0.0)[0]
    while bad.size:
        x[bad] = mean[bad] + std[bad] * rng.standard_normal(bad.size)
        bad = bad[x[bad] < 0.0]
    return x


def sample_park_truncated(c, sigma_env: float, beta: float, offset: float, rng: np.random.Generator):
    """Park et al.'s generator: ``C' = max(c - offset, 0)``, ``c1 ~ N(C', sigma_env)`` redrawn until >= 0,
    ``z ~ N(c1, beta c1)`` redrawn until >= 0. Returns an array shaped like ``c``."""
    c = np.asarray(c, dtype=float)
    flat = np.maximum(c.ravel() - offset, 0.0)
    c1 = _redraw_negative(flat, np.full(flat.shape, float(sigma_env)), rng)
    z = _redraw_negative(c1, beta * c1, rng)
    return z.reshape(c.shape)


def park_log_likelihood_quadrature(z, c, sigma_env: float, beta: float, offset: float):
    """log p(z | C = c) of :func:`sample_park_truncated` (the exact marginal over c1, by quadrature; see the
    module docstring). Broadcasts ``z`` against ``c``.

    The integrand f(c) = phi_sigma_env(c - C') phi((z - c) / (beta c)) / (beta c) is log-concave near its mode;
    :data:`PARK_NEWTON` Newton steps on log f from the product of the two factors' Gaussian approximations find the
    mode m and the curvature there gives a width s (Laplace); the integral is then sum_k w_k f(m + s x_k) /
    N(m + s x_k; m, s^2) over :data:`PARK_NODES` Gauss-Hermite nodes."""
    c = np.asarray(c, dtype=float)
    z = np.maximum(np.asarray(z, dtype=float), _Z_FLOOR)
    cp = np.maximum(c - offset, 0.0)
    z, cp = np.broadcast_arrays(z, cp)
    inv_se2 = 1.0 / (sigma_env * sigma_env)
    inv_b2 = 1.0 / (beta * beta)
    inv_sz2 = inv_b2 / (z * z)                      # the second factor is about N(c; z, (beta z)^2)
    m = (cp * inv_se2 + z * inv_sz2) / (inv_se2 + inv_sz2)
    floor = 0.05 * z
    for i in range(PARK_NEWTON + 1):
        m = np.maximum(m, floor)
        im = 1.0 / m
        zr = z * im
        r = zr - 1.0
        h = im * im * (1.0 - (zr * zr + 2.0 * r * zr) * inv_b2) - inv_se2      # d2 log f / dc2
        if i == PARK_NEWTON:
            break
        g = (cp - m) * inv_se2 + (r * zr * inv_b2 - 1.0) * im                   # d log f / dc
        m = m - g / np.minimum(h, -0.5 * inv_se2)
    tau = 1.0 / np.sqrt(np.maximum(-h, inv_se2))
    ck = np.maximum(m + tau * _GH_X.reshape((-1,) + (1,) * m.ndim), _C_FLOOR)     # (K, ...)
    u1 = (ck - cp) / sigma_env
    u2 = (z / ck - 1.0) / beta
    # log f(ck) - log N(ck; m, tau^2) + log w_k (the Gaussian's exponent at the node is -x^2 / 2)
    t = _GH_A.reshape((-1,) + (1,) * m.ndim) - 0.5 * (u1 * u1 + u2 * u2) - np.log(ck)
    top = t.max(axis=0)
    out = np.log(np.exp(t - top).sum(axis=0)) + top
    return out + np.log(tau) - (np.log(sigma_env * beta) + _HALF_LOG_2PI + log_ndtr(1.0 / beta)) \
        - log_ndtr(cp / sigma_env)


PARK_TABLE_Z_MAX = 2000.0
"""Largest reading / concentration (mg/m^3) the likelihood table covers; beyond it the Gaussian of the same mean
and variance is used (the truncations no longer matter there)."""
PARK_TABLE_STEPS_PER_BETA = 8
"""Grid spacing of the likelihood table, in asinh(z / z0) units: beta / this (interpolation error ~ 1 / (8 n^2))."""


@functools.lru_cache(maxsize=8)
def _park_table(sigma_env: float, beta: float):
    """``(z0, h, table)``: log p(z | C') from :func:`park_log_likelihood_quadrature` on the grid
    ``u = asinh(z / z0), v = asinh(C' / z0)``, both ``0, h, 2h, ...`` up to asinh(:data:`PARK_TABLE_Z_MAX` / z0),
    with ``z0 = sigma_env / beta`` (in those coordinates the noise is about beta wide everywhere)."""
    z0 = sigma_env / beta
    h = beta / PARK_TABLE_STEPS_PER_BETA
    n = int(np.ceil(np.arcsinh(PARK_TABLE_Z_MAX / z0) / h)) + 2
    grid = np.sinh(h * np.arange(n)) * z0
    table = np.empty((n, n), np.float64)
    for i in range(0, n, 64):
        table[i:i + 64] = park_log_likelihood_quadrature(grid[i:i + 64, None], grid[None, :], sigma_env, beta, 0.0)
    return z0, h, table


def park_log_likelihood(z, c, sigma_env: float, beta: float, offset: float):
    """log p(z | C = c) of :func:`sample_park_truncated`, broadcasting ``z`` against ``c``: bilinear
    interpolation in the table of :func:`_park_table` (built once per (sigma_env, beta) per process, about a
    second), so the filter pays a few array operations per term instead of the quadrature."""
    z0, h, table = _park_table(float(sigma_env), float(beta))
    n = table.shape[0]
    z = np.asarray(z, dtype=float)
    cp = np.maximum(np.asarray(c, dtype=float) - offset, 0.0)
    u = np.arcsinh(np.maximum(z, 0.0) / z0) / h
    v = np.arcsinh(cp / z0) / h
    iu = np.minimum(u.astype(np.int64), n - 2)
    iv = np.minimum(v.astype(np.int64), n - 2)
    fu = u - iu
    fv = v - iv
    t0 = table[iu, iv] + fv * (table[iu, iv + 1] - table[iu, iv])
    t1 = table[iu + 1, iv] + fv * (table[iu + 1, iv + 1] - table[iu + 1, iv])
    out = t0 + fu * (t1 - t0)
    far = (u > n - 2) | (v > n - 2)
    if np.any(far):
        zb, cb = np.broadcast_arrays(z, cp)
        far = np.broadcast_to(far, out.shape)
        var = sigma_env**2 + beta**2 * (cb[far] ** 2 + sigma_env**2)
        out = np.array(out, copy=True)
        out[far] = -0.5 * (zb[far] - cb[far]) ** 2 / var - 0.5 * np.log(var) - _HALF_LOG_2PI
    return out


def park_max_log_likelihood(sigma_env: float, beta: float) -> float:
    """An upper bound on :func:`park_log_likelihood`: the density of z is at most the largest density of c1,
    2 phi(0) / sigma_env (C' = 0), times E[1/W] for W = z / c1 ~ N(1, beta^2) (about 1 + beta^2); a factor 1.5
    covers the quadrature error (pinned by a test on a dense grid)."""
    return float(np.log(2.0) - np.log(sigma_env) - _HALF_LOG_2PI + np.log(1.5 * (1.0 + 3.0 * beta * beta)))


def measure(c, sensor, rng: np.random.Generator):
    """One reading per element of ``c`` from the generator of ``sensor`` (a :class:`SensorConfig`)."""
    if sensor.model == "park_truncated":
        return sample_park_truncated(c, sensor.sigma_env, sensor.beta, sensor.truth_offset, rng)
    return sample_measurement(c, sensor.sigma_env, sensor.beta, rng, sensor.clip_at_zero)


def sensor_log_likelihood(z, c, sensor):
    """log p(z | C = c) of the generator of ``sensor``: the filter's likelihood hook."""
    if sensor.model == "park_truncated":
        return park_log_likelihood(z, c, sensor.sigma_env, sensor.beta, sensor.truth_offset)
    return log_likelihood(z, c, sensor.sigma_env, sensor.beta, sensor.clip_at_zero)


def max_log_likelihood(sensor) -> float:
    """An upper bound on any single :func:`sensor_log_likelihood` term (for exact early rejection in the MCMC
    move): -log sigma_env - log sqrt(2 pi) for the Gaussian (sigma_T >= sigma_env; a censored zero reading is a
    probability, at most 1, log 0); :func:`park_max_log_likelihood` for Park's generator."""
    if sensor.model == "park_truncated":
        return park_max_log_likelihood(sensor.sigma_env, sensor.beta)
    top = -np.log(sensor.sigma_env) - _HALF_LOG_2PI
    return float(max(top, 0.0) if sensor.clip_at_zero else top)


WIND_STREAM = 0x57494E44
"""Spawn key of the wind-reading stream: an episode's wind readings come from ``SeedSequence([scenario seed,
WIND_STREAM])``, apart from its concentration readings (so switching the wind noise on or off leaves those as
they were)."""


def wind_rng(scenario_seed: int) -> np.random.Generator:
    """The generator of one episode's wind readings (see :data:`WIND_STREAM`)."""
    return np.random.default_rng(np.random.SeedSequence([int(scenario_seed), WIND_STREAM]))


def measure_wind(V_m_s: float, chi_rad: float, wind_noise, rng: np.random.Generator):
    """One wind reading ``(V, chi)``: the mean wind plus uniform errors of half-width ``wind_noise.speed_m_s`` and
    ``wind_noise.angle_deg`` (a :class:`fieldste.config.WindNoiseConfig`), the angle drawn first as in Park et
    al.'s ``_wind_sensor``; the speed is floored at 0 (an anemometer reads no negative speed)."""
    a = np.radians(wind_noise.angle_deg)
    chi = float(rng.uniform(chi_rad - a, chi_rad + a))
    v = float(rng.uniform(V_m_s - wind_noise.speed_m_s, V_m_s + wind_noise.speed_m_s))
    return max(v, 0.0), chi
