"""Eq. 13: weighted, warm-started, permutation-stable GMM belief features."""

import numpy as np
import pytest
from sklearn.mixture import GaussianMixture

from fieldste.config import load_env_config
from fieldste.features import BeliefFeatures, Mixture, em, feature_size, sort_components

CFG = load_env_config("env1")


def _blobs(rng, n=600):
    centres = np.array([[10.0, 10.0, 1000.0], [40.0, 30.0, 2000.0], [20.0, 50.0, 2800.0]])
    lab = rng.integers(0, 3, n)
    theta = centres[lab] + rng.normal(0, 1, (n, 3)) * np.array([2.0, 2.0, 100.0])
    return theta, lab


def test_feature_vector_has_ten_per_component_plus_mean_and_position():
    assert feature_size(3) == 35
    rng = np.random.default_rng(0)
    theta, _ = _blobs(rng)
    f = BeliefFeatures(CFG, 1, rng)(theta[None], np.full((1, len(theta)), -np.log(len(theta))),
                                    np.array([[30.0, 15.0]]))
    assert f.shape == (1, 35) and f.dtype == np.float32
    np.testing.assert_allclose(f[0, -2:], [0.5, 0.25])
    weights = f[0, 9:30:10]
    assert np.all(np.diff(weights) <= 1e-7) and weights.sum() == pytest.approx(1.0, abs=1e-5)


def test_components_are_sorted_so_the_state_does_not_depend_on_em_order():
    rng = np.random.default_rng(1)
    mix = Mixture(np.array([[0.2, 0.5, 0.3]]), rng.random((1, 3, 3)), np.broadcast_to(np.eye(3), (1, 3, 3, 3)))
    perm = Mixture(mix.weights[:, [2, 0, 1]], mix.means[:, [2, 0, 1]], mix.covs[:, [2, 0, 1]])
    a, b = sort_components(mix), sort_components(perm)
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.weights, [[0.5, 0.3, 0.2]])


def test_weights_act_like_repeated_particles():
    rng = np.random.default_rng(2)
    theta, _ = _blobs(rng, 300)
    u = theta / np.array([60, 60, 3000.0])
    counts = rng.integers(1, 4, len(u))
    rep = np.repeat(u, counts, axis=0)
    init = Mixture(np.full((1, 3), 1 / 3), u[[0, 1, 2]][None], np.broadcast_to(np.eye(3) * 0.01, (1, 3, 3, 3)).copy())
    a = em(u[None], (counts / counts.sum())[None], init, 20, 1e-6)
    init2 = Mixture(init.weights.copy(), init.means.copy(), init.covs.copy())
    b = em(rep[None], np.full((1, len(rep)), 1 / len(rep)), init2, 20, 1e-6)
    np.testing.assert_allclose(a.means, b.means, atol=1e-9)
    np.testing.assert_allclose(a.covs, b.covs, atol=1e-9)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_weighted_em_with_equal_weights_matches_scikit_learn():
    rng = np.random.default_rng(3)
    theta, _ = _blobs(rng, 500)
    u = theta / np.array([60, 60, 3000.0])
    means0 = u[rng.choice(len(u), 3, replace=False)]
    covs0 = np.broadcast_to(np.cov(u.T) / 3, (3, 3, 3)).copy()
    ours = em(u[None], np.full((1, len(u)), 1 / len(u)),
              Mixture(np.full((1, 3), 1 / 3), means0[None].copy(), covs0[None].copy()), 30, 1e-6)
    sk = GaussianMixture(3, covariance_type="full", reg_covar=1e-6, max_iter=30, tol=0.0,
                         weights_init=np.full(3, 1 / 3), means_init=means0,
                         precisions_init=np.linalg.inv(covs0)).fit(u)
    order_ours = np.argsort(ours.means[0, :, 0])
    order_sk = np.argsort(sk.means_[:, 0])
    np.testing.assert_allclose(ours.means[0][order_ours], sk.means_[order_sk], atol=1e-5)
    np.testing.assert_allclose(ours.weights[0][order_ours], sk.weights_[order_sk], atol=1e-5)


def test_warm_start_tracks_a_moving_belief_and_reset_restarts_cold():
    rng = np.random.default_rng(4)
    theta, _ = _blobs(rng)
    logw = np.full((1, len(theta)), -np.log(len(theta)))
    fx = BeliefFeatures(CFG, 1, rng)
    f1 = fx(theta[None], logw, np.array([[0.0, 0.0]]))
    f2 = fx((theta + np.array([1.0, 0, 0]))[None], logw, np.array([[0.0, 0.0]]))
    # means shift by 1 m / 60 m in x, everything else about the same
    np.testing.assert_allclose(f2[0, 0:30:10], f1[0, 0:30:10] + 1 / 60, atol=2e-3)
    fx.reset()
    assert fx._fresh.all()
