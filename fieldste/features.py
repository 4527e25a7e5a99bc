"""Belief features (eq. 13): a weighted Gaussian mixture over the particles, batched, warm-started between steps.

scikit-learn's ``GaussianMixture`` takes no sample weights, so this is a small weighted EM: the E-step computes
log-responsibilities with logsumexp; the M-step weights each particle by its filter weight; a ridge keeps the
covariances positive definite; a component whose mass collapses is re-seeded (weighted k-means++ draw). The first
fit of an episode starts from weighted k-means++ and runs ``em_iterations_cold``; later steps warm-start from the
previous mixture and run ``em_iterations`` (3).

The mixture is fitted to a deterministic systematic subsample of ``n_particles`` particles (all with 0), which
represents the same weighted distribution at a quarter of the cost.

The state vector (docs/conventions.md, "Belief features"): particles are normalised to
``u = (x_s / W, y_s / H, q_s / q_max)``; components are sorted by weight (descending, ties by mean x) so the state
does not depend on EM's ordering; per component ``[mean (3), std (3), correlation xy, xq, yq (3), weight (1)]``,
then the weighted mean of all particles (3, normalised) and the agent position ``(x / W, y / H)`` (2).
Length ``10 K + 5`` (35 for K = 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from fieldste.config import EnvConfig
from fieldste.information import subsample
from fieldste.numerics import logsumexp

_DIM = 3
_PAIRS = ((0, 1), (0, 2), (1, 2))


def feature_size(n_components: int) -> int:
    return 10 * n_components + 5


@dataclass
class Mixture:
    """A batch of K-component Gaussian mixtures in normalised particle space."""

    weights: np.ndarray   # (B, K)
    means: np.ndarray     # (B, K, 3)
    covs: np.ndarray      # (B, K, 3, 3)


def normalise_particles(theta: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    w, h = cfg.area_m
    return theta / np.array([w, h, cfg.plume.q_mg_s[1]])


def _kmeanspp(u: np.ndarray, w: np.ndarray, k: int, ridge: float, rng: np.random.Generator) -> Mixture:
    """Weighted k-means++ seeding, batched: ``u (B, N, 3)``, ``w (B, N)``."""
    b, n, _ = u.shape
    rows = np.arange(b)
    first = np.array([rng.choice(n, p=wi / wi.sum()) for wi in w])
    centres = [u[rows, first]]
    d2 = ((u - centres[0][:, None]) ** 2).sum(-1)
    for _ in range(1, k):
        p = w * d2 + 1e-300
        p /= p.sum(axis=1, keepdims=True)
        nxt = np.array([rng.choice(n, p=pi) for pi in p])
        centres.append(u[rows, nxt])
        d2 = np.minimum(d2, ((u - centres[-1][:, None]) ** 2).sum(-1))
    means = np.stack(centres, axis=1)
    var = np.einsum("bn,bni->bi", w, (u - np.einsum("bn,bni->bi", w, u)[:, None]) ** 2) + ridge
    covs = np.broadcast_to(np.eye(_DIM) * (var[:, None, :, None] / k), (b, k, _DIM, _DIM)).copy()
    return Mixture(np.full((b, k), 1.0 / k), means, covs)


def _deviations(ut: np.ndarray, means: np.ndarray):
    """Per-axis deviations ``d_i = u_i - mu_ki`` as three ``(B, K, N)`` arrays, from ``ut (B, 3, N)``."""
    return [ut[:, None, i, :] - means[:, :, i, None] for i in range(_DIM)]


def _log_gauss(ut: np.ndarray, mix: Mixture) -> np.ndarray:
    """log N(u_n | mu_k, Sigma_k): ``(B, K, N)``, from transposed particles ``ut (B, 3, N)``.

    The 3 x 3 quadratic form is written out (six products), which is several times faster than a batched matmul
    with an inner dimension of three."""
    prec = np.linalg.inv(mix.covs)
    _, logdet = np.linalg.slogdet(mix.covs)
    d0, d1, d2 = _deviations(ut, mix.means)
    p = [[prec[:, :, i, j, None] for j in range(_DIM)] for i in range(_DIM)]
    maha = (d0 * (p[0][0] * d0 + 2.0 * (p[0][1] * d1 + p[0][2] * d2))
            + d1 * (p[1][1] * d1 + 2.0 * p[1][2] * d2) + p[2][2] * d2 * d2)
    return -0.5 * (maha + logdet[..., None] + _DIM * np.log(2.0 * np.pi))


def em(u: np.ndarray, w: np.ndarray, mix: Mixture, iterations: int, ridge: float,
       rng: Optional[np.random.Generator] = None) -> Mixture:
    """Weighted EM on ``u (B, N, 3)`` with weights ``w (B, N)`` (rows sum to one), from ``mix``."""
    ut = np.ascontiguousarray(u.transpose(0, 2, 1))                            # (B, 3, N)
    eye = np.eye(_DIM) * ridge
    for _ in range(iterations):
        logp = _log_gauss(ut, mix) + np.log(np.maximum(mix.weights, 1e-300))[..., None]
        resp = np.exp(logp - logsumexp(logp, axis=1, keepdims=True))          # (B, K, N)
        wr = resp * w[:, None, :]
        nk = wr.sum(axis=2)                                                  # (B, K)
        safe = np.maximum(nk, 1e-12)
        means = (wr @ u) / safe[..., None]
        d = _deviations(ut, means)
        wd = [wr * di for di in d]
        covs = np.empty(means.shape + (_DIM,))
        for i in range(_DIM):
            for j in range(i, _DIM):
                covs[..., i, j] = covs[..., j, i] = (wd[i] * d[j]).sum(axis=-1) / safe
        covs += eye
        mix = Mixture(nk / nk.sum(axis=1, keepdims=True), means, covs)
        collapsed = nk < 1e-4
        if collapsed.any():
            _reseed(u, w, mix, collapsed, ridge, rng)
    return mix


def _reseed(u, w, mix: Mixture, collapsed: np.ndarray, ridge: float, rng) -> None:
    """Move collapsed components onto a particle far from the others (weighted k-means++ style draw)."""
    for bi, ki in zip(*np.nonzero(collapsed)):
        d2 = ((u[bi][:, None, :] - mix.means[bi][None]) ** 2).sum(-1).min(axis=1)
        p = w[bi] * d2 + 1e-300
        j = int(np.argmax(p)) if rng is None else int(rng.choice(len(p), p=p / p.sum()))
        mix.means[bi, ki] = u[bi, j]
        mix.covs[bi, ki] = np.eye(_DIM) * max(ridge, 1e-3)
        mix.weights[bi, ki] = 1e-3
    mix.weights /= mix.weights.sum(axis=1, keepdims=True)


def sort_components(mix: Mixture) -> Mixture:
    """Order components by weight (descending), ties by mean x, so the state is permutation-stable."""
    key = -mix.weights + 1e-9 * mix.means[..., 0]
    order = np.argsort(key, axis=1, kind="stable")
    return Mixture(np.take_along_axis(mix.weights, order, axis=1),
                   np.take_along_axis(mix.means, order[..., None], axis=1),
                   np.take_along_axis(mix.covs, order[..., None, None], axis=1))


def mixture_features(mix: Mixture) -> np.ndarray:
    """Per component [mean (3), std (3), correlations (3), weight (1)] -> ``(B, 10 K)``."""
    std = np.sqrt(np.maximum(np.diagonal(mix.covs, axis1=-2, axis2=-1), 1e-18))
    corr = np.stack([mix.covs[..., i, j] / (std[..., i] * std[..., j]) for i, j in _PAIRS], axis=-1)
    per = np.concatenate([mix.means, std, np.clip(corr, -1.0, 1.0), mix.weights[..., None]], axis=-1)
    return per.reshape(per.shape[0], -1)


class BeliefFeatures:
    """Stateful, batched feature extractor: keeps each environment's mixture to warm-start the next step."""

    def __init__(self, cfg: EnvConfig, batch: int, rng: np.random.Generator):
        self.cfg = cfg
        self.batch = batch
        self.rng = rng
        self.mix: Optional[Mixture] = None
        self._fresh = np.ones(batch, dtype=bool)

    @property
    def size(self) -> int:
        return feature_size(self.cfg.features.n_components)

    def reset(self, rows=None) -> None:
        """Forget the mixtures of ``rows`` (all by default): their next fit starts cold."""
        if rows is None:
            self._fresh[:] = True
        else:
            self._fresh[np.asarray(rows)] = True

    def __call__(self, theta: np.ndarray, logw: np.ndarray, position_xy: np.ndarray,
                 rows: Optional[np.ndarray] = None) -> np.ndarray:
        """Features ``(R, 10 K + 5)`` for particles ``theta (R, Np, 3)``, ``logw (R, Np)``, agent ``(R, 2)`` of
        the environments ``rows`` (all ``batch`` environments by default)."""
        fc = self.cfg.features
        rows = np.arange(self.batch) if rows is None else np.asarray(rows)
        theta, logw = subsample(theta, logw, fc.n_particles)
        u = normalise_particles(theta, self.cfg)
        w = np.exp(logw)
        w /= w.sum(axis=1, keepdims=True)
        if self.mix is None:
            k = fc.n_components
            self.mix = Mixture(np.full((self.batch, k), 1.0 / k), np.zeros((self.batch, k, _DIM)),
                               np.broadcast_to(np.eye(_DIM), (self.batch, k, _DIM, _DIM)).copy())
        cold = self._fresh[rows]
        mix = Mixture(self.mix.weights[rows], self.mix.means[rows], self.mix.covs[rows])
        if cold.any():
            c = np.nonzero(cold)[0]
            init = em(u[c], w[c], _kmeanspp(u[c], w[c], fc.n_components, fc.ridge, self.rng),
                      fc.em_iterations_cold - fc.em_iterations, fc.ridge, self.rng)
            mix.weights[c], mix.means[c], mix.covs[c] = init.weights, init.means, init.covs
        mix = em(u, w, mix, fc.em_iterations, fc.ridge, self.rng)
        self.mix.weights[rows], self.mix.means[rows], self.mix.covs[rows] = mix.weights, mix.means, mix.covs
        self._fresh[rows] = False
        mean = np.einsum("bn,bni->bi", w, u)
        w_area, h_area = self.cfg.area_m
        pos = np.asarray(position_xy, float) / np.array([w_area, h_area])
        return np.concatenate([mixture_features(sort_components(mix)), mean, pos], axis=1).astype(np.float32)
