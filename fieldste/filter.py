"""Particle filter over theta = (x_s, y_s, q_s) (eq. 9-12), batched over environments.

State arrays are shaped ``(B, Np, ...)``: ``theta (B, Np, 3)``, normalised log-weights ``logw (B, Np)``, and each
particle's cumulative log-likelihood of every measurement so far ``loglik (B, Np)``, which makes the full
log-posterior of a particle free and lets the MCMC move target it (docs/conventions.md, "MCMC move").

- Update (eq. 10-11): ``logw += log p(z | theta)``, renormalised by logsumexp.
- Resampling: systematic, when N_eff = 1 / sum w^2 (eq. 12) < ``resample_threshold * Np``.
- Move: after resampling, ``mcmc_steps`` Metropolis-Hastings sweeps with a Gaussian random walk whose covariance is
  ``mcmc_scale`` (2.38^2 / 3 by default) times the weighted particle covariance, accepted with
  ``min(1, exp(lpost' - lpost))`` where lpost is the uniform prior plus the likelihood of ALL measurements so far.
- Estimate: weighted mean and covariance (eq. 21); convergence when sqrt(var_x + var_y) < ``stop_std_m``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from fieldste.config import EnvConfig, SensorConfig
from fieldste.numerics import logsumexp
from fieldste.plume import concentration
from fieldste.sensor import log_likelihood


@dataclass
class PlumeParams:
    """The plume parameters the agent knows (wind is measured): arrays shaped ``(B,)``."""

    tau_s: np.ndarray
    D_m2_s: np.ndarray
    V_m_s: np.ndarray
    chi_rad: np.ndarray

    @classmethod
    def from_scenarios(cls, scenarios) -> PlumeParams:
        return cls(np.array([s.tau_s for s in scenarios], float), np.array([s.D_m2_s for s in scenarios], float),
                   np.array([s.V_m_s for s in scenarios], float), np.array([s.chi_rad for s in scenarios], float))

    def take(self, idx) -> PlumeParams:
        return PlumeParams(self.tau_s[idx], self.D_m2_s[idx], self.V_m_s[idx], self.chi_rad[idx])

    def set(self, b: int, other: PlumeParams, j: int = 0) -> None:
        for name in ("tau_s", "D_m2_s", "V_m_s", "chi_rad"):
            getattr(self, name)[b] = getattr(other, name)[j]


def predict(theta: np.ndarray, xy: np.ndarray, plume: PlumeParams) -> np.ndarray:
    """Mean concentration each particle predicts at each env's position.

    ``theta (B, Np, 3)``, ``xy (B, 2)`` or ``(B, C, 2)`` for C candidate positions -> ``(B, Np)`` or ``(B, C, Np)``.
    """
    if xy.ndim == 2:
        x, y = xy[:, 0:1], xy[:, 1:2]
        xs, ys, q = theta[..., 0], theta[..., 1], theta[..., 2]
        p = [a[:, None] for a in (plume.tau_s, plume.D_m2_s, plume.V_m_s, plume.chi_rad)]
    else:
        x, y = xy[:, :, 0:1], xy[:, :, 1:2]
        xs, ys, q = theta[:, None, :, 0], theta[:, None, :, 1], theta[:, None, :, 2]
        p = [a[:, None, None] for a in (plume.tau_s, plume.D_m2_s, plume.V_m_s, plume.chi_rad)]
    return concentration(x, y, xs, ys, q, *p)


@dataclass
class FilterState:
    """Batched particle-filter state, plus the measurement history the MCMC move re-evaluates."""

    theta: np.ndarray          # (B, Np, 3)  x_s [m], y_s [m], q_s [mg/s]
    logw: np.ndarray           # (B, Np)     normalised log-weights
    loglik: np.ndarray         # (B, Np)     cumulative log-likelihood of all measurements
    hist: np.ndarray           # (B, T, 3)   measurement x [m], y [m], z [mg/m^3]
    n_meas: np.ndarray         # (B,)        number of measurements so far

    @property
    def batch(self) -> int:
        return self.theta.shape[0]

    @property
    def n_particles(self) -> int:
        return self.theta.shape[1]

    def weights(self) -> np.ndarray:
        return np.exp(self.logw)


def prior_bounds(cfg: EnvConfig) -> Tuple[np.ndarray, np.ndarray]:
    """Uniform prior box over (x_s, y_s, q_s): the area and the config's q range."""
    w, h = cfg.area_m
    return (np.array([0.0, 0.0, cfg.plume.q_mg_s[0]]), np.array([w, h, cfg.plume.q_mg_s[1]]))


def sample_prior(cfg: EnvConfig, shape: Tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    lo, hi = prior_bounds(cfg)
    return lo + (hi - lo) * rng.random(shape + (3,))


def init_state(cfg: EnvConfig, batch: int, rng: np.random.Generator, history: Optional[int] = None) -> FilterState:
    """``batch`` fresh filters with ``cfg.filter.n_particles`` particles drawn from the uniform prior."""
    n = cfg.filter.n_particles
    t = (cfg.max_steps + 1) if history is None else history
    return FilterState(
        theta=sample_prior(cfg, (batch, n), rng),
        logw=np.full((batch, n), -np.log(n)),
        loglik=np.zeros((batch, n)),
        hist=np.zeros((batch, t, 3)),
        n_meas=np.zeros(batch, dtype=np.int64),
    )


def reset_rows(state: FilterState, rows: np.ndarray, cfg: EnvConfig, rng: np.random.Generator) -> None:
    """Re-initialise the filters of the environments in ``rows`` (auto-reset)."""
    rows = np.asarray(rows)
    if rows.size == 0:
        return
    n = state.n_particles
    state.theta[rows] = sample_prior(cfg, (rows.size, n), rng)
    state.logw[rows] = -np.log(n)
    state.loglik[rows] = 0.0
    state.n_meas[rows] = 0


def _grow_history(state: FilterState) -> None:
    extra = np.zeros((state.batch, state.hist.shape[1], 3))
    state.hist = np.concatenate([state.hist, extra], axis=1)


def update(state: FilterState, xy: np.ndarray, z: np.ndarray, plume: PlumeParams, sensor: SensorConfig,
           rows: Optional[np.ndarray] = None) -> None:
    """Eq. 10-11: fold one measurement ``z (B,)`` taken at ``xy (B, 2)`` into the filters (in place).

    ``rows`` restricts the update to some environments (``xy`` and ``z`` then have ``len(rows)`` rows).
    """
    if rows is None:
        rows = np.arange(state.batch)
    theta = state.theta[rows]
    c = predict(theta, xy, plume.take(rows))
    ll = log_likelihood(np.asarray(z, float)[:, None], c, sensor.sigma_env, sensor.beta, sensor.clip_at_zero)
    logw = state.logw[rows] + ll
    state.logw[rows] = logw - logsumexp(logw, axis=1, keepdims=True)
    state.loglik[rows] += ll
    if np.any(state.n_meas[rows] >= state.hist.shape[1]):
        _grow_history(state)
    k = state.n_meas[rows]
    state.hist[rows, k, 0] = xy[:, 0]
    state.hist[rows, k, 1] = xy[:, 1]
    state.hist[rows, k, 2] = z
    state.n_meas[rows] = k + 1


def effective_sample_size(logw: np.ndarray) -> np.ndarray:
    """Eq. 12: N_eff = 1 / sum w^2, per environment."""
    return np.exp(-logsumexp(2.0 * logw, axis=-1))


def systematic_indices(logw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling indices, batched: ``logw (B, Np)`` -> ``(B, Np)`` ancestor indices."""
    b, n = logw.shape
    cdf = np.cumsum(np.exp(logw), axis=1)
    cdf /= cdf[:, -1:]
    cdf[:, -1] = 1.0
    u = (rng.random((b, 1)) + np.arange(n)) / n
    offs = np.arange(b)[:, None]
    flat = np.searchsorted((cdf + offs).ravel(), (u + offs).ravel(), side="right")
    return np.minimum(flat.reshape(b, n) - offs * n, n - 1)


def weighted_mean_cov(theta: np.ndarray, logw: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Eq. 21: weighted mean ``(B, 3)`` and covariance ``(B, 3, 3)`` of the particles."""
    w = np.exp(logw)[:, None, :]                                      # (B, 1, Np)
    mean = (w @ theta)[:, 0, :]
    d = theta - mean[:, None, :]
    cov = (w * d.swapaxes(1, 2)) @ d
    return mean, cov


HISTORY_BLOCK = 16
"""Measurements evaluated per block in :func:`history_loglik`: small blocks keep the (block, N) temporaries in
cache, about twice as fast as one (T, N) pass."""


def history_loglik(theta: np.ndarray, hist: np.ndarray, plume: PlumeParams, sensor: SensorConfig) -> np.ndarray:
    """Sum over the measurements ``hist (T, 3)`` of log p(z_t | theta) for one environment: ``theta (N, 3)`` ->
    ``(N,)``. ``plume`` holds that environment's parameters as shape-(1,) arrays."""
    xs, ys, q = theta[None, :, 0], theta[None, :, 1], theta[None, :, 2]
    p = (plume.tau_s[0], plume.D_m2_s[0], plume.V_m_s[0], plume.chi_rad[0])
    total = np.zeros(len(theta))
    for i in range(0, len(hist), HISTORY_BLOCK):
        h = hist[i:i + HISTORY_BLOCK]
        c = concentration(h[:, 0:1], h[:, 1:2], xs, ys, q, *p)
        total += log_likelihood(h[:, 2:3], c, sensor.sigma_env, sensor.beta, sensor.clip_at_zero).sum(axis=0)
    return total


def mcmc_move(state: FilterState, rows: np.ndarray, plume: PlumeParams, cfg: EnvConfig,
              rng: np.random.Generator) -> np.ndarray:
    """Metropolis-Hastings move on the FULL posterior for the (just resampled, equally weighted) filters in
    ``rows``. Returns the acceptance rate per row."""
    lo, hi = prior_bounds(cfg)
    fc = cfg.filter
    span2 = (hi - lo) ** 2
    rates = np.zeros(len(rows))
    for j, b in enumerate(rows):
        theta = state.theta[b]
        loglik = state.loglik[b]
        hist = state.hist[b, : state.n_meas[b]]
        pl = plume.take([b])
        _, cov = weighted_mean_cov(theta[None], state.logw[b][None])
        cov = fc.mcmc_scale * cov[0] + np.diag(1e-10 * span2)
        chol = np.linalg.cholesky(cov)
        accepted = 0
        for _ in range(fc.mcmc_steps):
            prop = theta + rng.standard_normal(theta.shape) @ chol.T
            inside = np.all((prop >= lo) & (prop <= hi), axis=1)
            ll_prop = np.full(len(theta), -np.inf)
            if inside.any():
                ll_prop[inside] = history_loglik(prop[inside], hist, pl, cfg.sensor)
            accept = np.log(rng.random(len(theta))) < (ll_prop - loglik)
            theta = np.where(accept[:, None], prop, theta)
            loglik = np.where(accept, ll_prop, loglik)
            accepted += int(accept.sum())
        state.theta[b] = theta
        state.loglik[b] = loglik
        rates[j] = accepted / max(1, fc.mcmc_steps * len(theta))
    return rates


def resample_move(state: FilterState, plume: PlumeParams, cfg: EnvConfig, rng: np.random.Generator,
                  rows: Optional[np.ndarray] = None) -> np.ndarray:
    """Resample (systematic) and move (MCMC) the filters among ``rows`` whose N_eff has fallen below the
    threshold. Returns the indices of the environments that were resampled."""
    if rows is None:
        rows = np.arange(state.batch)
    rows = np.asarray(rows)
    n = state.n_particles
    need = rows[effective_sample_size(state.logw[rows]) < cfg.filter.resample_threshold * n]
    if need.size == 0:
        return need
    idx = systematic_indices(state.logw[need], rng)
    state.theta[need] = np.take_along_axis(state.theta[need], idx[..., None], axis=1)
    state.loglik[need] = np.take_along_axis(state.loglik[need], idx, axis=1)
    state.logw[need] = -np.log(n)
    if cfg.filter.mcmc_steps > 0:
        mcmc_move(state, need, plume, cfg, rng)
    return need


@dataclass(frozen=True)
class Estimate:
    """The filter's summary for one environment: weighted mean and covariance of (x_s, y_s, q_s) (eq. 21)."""

    mean_xyq: Tuple[float, float, float]
    cov: Tuple[Tuple[float, float, float], ...]
    std_xy_m: float

    @property
    def xy(self) -> Tuple[float, float]:
        return (self.mean_xyq[0], self.mean_xyq[1])


def std_xy(cov: np.ndarray) -> np.ndarray:
    """The stopping statistic: sqrt(var_x + var_y) of the weighted particle positions, metres."""
    return np.sqrt(np.maximum(cov[..., 0, 0] + cov[..., 1, 1], 0.0))


class ParticleFilter:
    """One environment's filter (B = 1 view of the batched functions) for policies, evaluation and missions."""

    def __init__(self, cfg: EnvConfig, plume: PlumeParams, rng: np.random.Generator):
        if plume.tau_s.shape != (1,):
            raise ValueError("ParticleFilter takes PlumeParams of one environment (arrays of shape (1,))")
        self.cfg = cfg
        self.plume = plume
        self.rng = rng
        self.state = init_state(cfg, 1, rng)
        self.n_resamples = 0
        self._est: Optional[Estimate] = None

    @classmethod
    def for_scenario(cls, cfg: EnvConfig, scenario, rng: np.random.Generator) -> ParticleFilter:
        return cls(cfg, PlumeParams.from_scenarios([scenario]), rng)

    @property
    def particles(self) -> np.ndarray:
        return self.state.theta[0]

    @property
    def log_weights(self) -> np.ndarray:
        return self.state.logw[0]

    @property
    def weights(self) -> np.ndarray:
        return np.exp(self.state.logw[0])

    @property
    def n_measurements(self) -> int:
        return int(self.state.n_meas[0])

    def update(self, x_m: float, y_m: float, z: float) -> Estimate:
        """Fold in one measurement, resample + move if needed, and return the new estimate."""
        update(self.state, np.array([[x_m, y_m]], float), np.array([z], float), self.plume, self.cfg.sensor)
        if resample_move(self.state, self.plume, self.cfg, self.rng).size:
            self.n_resamples += 1
        self._est = None
        return self.estimate()

    def estimate(self) -> Estimate:
        if self._est is None:
            mean, cov = weighted_mean_cov(self.state.theta, self.state.logw)
            self._est = Estimate(tuple(float(v) for v in mean[0]),
                                 tuple(tuple(float(v) for v in row) for row in cov[0]),
                                 float(std_xy(cov[0])))
        return self._est

    @property
    def converged(self) -> bool:
        return self.estimate().std_xy_m < self.cfg.filter.stop_std_m
