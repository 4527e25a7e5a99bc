"""Eq. 19: mutual information of the next, discretised measurement."""

import dataclasses

import numpy as np
import pytest

from fieldste.config import load_env_config
from fieldste.information import (
    bin_edges,
    bin_probabilities,
    mutual_information,
    mutual_information_from_probs,
    predictive_entropy,
    subsample,
    variance_reduction_from_probs,
)

CFG = load_env_config("env1")


def _belief(rng, b=2, c=3, n=400):
    logw = np.log(rng.dirichlet(np.ones(n), size=b))
    conc = rng.gamma(0.5, 4.0, (b, c, n))
    return conc, logw


def test_each_particles_bin_probabilities_sum_to_one():
    rng = np.random.default_rng(0)
    c, logw = _belief(rng)
    for sensor in (CFG.sensor, dataclasses.replace(CFG.sensor, clip_at_zero=True)):
        p = bin_probabilities(c, bin_edges(c, logw, sensor, CFG.info), sensor)
        assert p.shape[-1] == CFG.info.n_bins + 2
        np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-12)
        assert (p >= 0).all()


def test_mi_is_between_zero_and_log_of_the_number_of_bins():
    rng = np.random.default_rng(1)
    for _ in range(5):
        c, logw = _belief(rng)
        mi = mutual_information(c, logw, CFG.sensor, CFG.info)
        assert (mi >= 0).all() and (mi <= np.log(CFG.info.n_bins + 2)).all()


def test_mi_vanishes_where_every_particle_predicts_the_same_reading():
    rng = np.random.default_rng(2)
    _, logw = _belief(rng)
    c = np.full((2, 3, 400), 2.0)
    np.testing.assert_allclose(mutual_information(c, logw, CFG.sensor, CFG.info), 0.0, atol=1e-12)


def test_mi_equals_prior_entropy_minus_expected_posterior_entropy():
    rng = np.random.default_rng(3)
    c, logw = _belief(rng, b=1, c=1, n=300)
    p = bin_probabilities(c, bin_edges(c, logw, CFG.sensor, CFG.info), CFG.sensor)[0, 0]  # (N, M)
    w = np.exp(logw[0])
    h = -(w * np.log(w)).sum()
    pb = w @ p
    post = (w[:, None] * p) / pb[None, :]
    h_post = -(post * np.log(np.maximum(post, 1e-300))).sum(axis=0)
    expected = h - (pb * h_post).sum()
    assert mutual_information_from_probs(p[None, None], logw)[0, 0] == pytest.approx(expected, abs=1e-9)


def test_variance_reduction_equals_prior_minus_expected_posterior_position_variance():
    rng = np.random.default_rng(5)
    c, logw = _belief(rng, b=1, c=1, n=300)
    xy = rng.uniform(0, 10, (1, 300, 2))
    p = bin_probabilities(c, bin_edges(c, logw, CFG.sensor, CFG.info), CFG.sensor)[0, 0]  # (N, M)
    w = np.exp(logw[0])

    def tr_cov(wts):
        mean = wts @ xy[0]
        return float(wts @ ((xy[0] - mean) ** 2).sum(axis=1))

    pb = w @ p
    expected_post = sum(pb[b] * tr_cov(w * p[:, b] / pb[b]) for b in range(p.shape[1]))
    got = variance_reduction_from_probs(p[None, None], logw, xy)[0, 0]
    assert got == pytest.approx(tr_cov(w) - expected_post, abs=1e-9)
    assert got > 0


def test_variance_reduction_vanishes_where_a_reading_cannot_tell_positions_apart():
    rng = np.random.default_rng(6)
    _, logw = _belief(rng, b=1, c=1, n=200)
    xy = rng.uniform(0, 10, (1, 200, 2))
    c = np.full((1, 1, 200), 3.0)   # every particle predicts the same reading
    p = bin_probabilities(c, bin_edges(c, logw, CFG.sensor, CFG.info), CFG.sensor)
    assert variance_reduction_from_probs(p, logw, xy)[0, 0] == pytest.approx(0.0, abs=1e-9)
    split = np.where(xy[0, :, 0] < 5, 0.0, 20.0)[None, None]   # the reading tells west from east
    p = bin_probabilities(split, bin_edges(split, logw, CFG.sensor, CFG.info), CFG.sensor)
    assert variance_reduction_from_probs(p, logw, xy)[0, 0] > 1.0


def test_a_candidate_that_separates_hypotheses_is_more_informative():
    logw = np.log(np.full((1, 200), 1 / 200))
    flat = np.full(200, 1.0)
    split = np.r_[np.full(100, 0.0), np.full(100, 20.0)]
    c = np.stack([flat, split])[None]
    mi = mutual_information(c, logw, CFG.sensor, CFG.info)[0]
    assert mi[1] > mi[0] + 0.5


def test_entropy_uses_shared_edges_and_is_nonnegative():
    rng = np.random.default_rng(4)
    c, logw = _belief(rng)
    h = predictive_entropy(c, logw, CFG.sensor, CFG.info)
    assert (h >= 0).all() and (h <= np.log(CFG.info.n_bins + 2) + 1e-12).all()


def test_subsample_is_deterministic_and_follows_the_weights():
    rng = np.random.default_rng(5)
    theta = rng.random((2, 1000, 3))
    w = np.zeros((2, 1000))
    w[:, :10] = 0.1
    with np.errstate(divide="ignore"):
        logw = np.log(w)
    t1, l1 = subsample(theta, logw, 100)
    t2, _ = subsample(theta, logw, 100)
    np.testing.assert_array_equal(t1, t2)
    assert t1.shape == (2, 100, 3) and np.allclose(l1, -np.log(100))
    assert set(map(tuple, t1[0])) <= set(map(tuple, theta[0, :10]))


def test_subsample_of_a_batch_equals_each_row_alone():
    rng = np.random.default_rng(5)
    theta = rng.random((3, 300, 3))
    logw = np.log(rng.dirichlet(np.ones(300), size=3))
    t, lw = subsample(theta, logw, 50)
    for b in range(3):
        tb, lwb = subsample(theta[b:b + 1], logw[b:b + 1], 50)
        np.testing.assert_array_equal(t[b], tb[0])
        np.testing.assert_array_equal(lw[b], lwb[0])
    assert len(np.unique(t[2, :, 0])) > 10          # no row collapses onto one particle
    for m in (0, 300, 500):                          # "all particles"
        t_all, lw_all = subsample(theta, logw, m)
        assert t_all is theta and lw_all is logw


def test_bin_edges_reach_the_weighted_high_quantile_and_start_at_the_documented_low_edge():
    from fieldste.information import _weighted_quantile
    rng = np.random.default_rng(6)
    c, logw = _belief(rng)
    w = np.exp(logw)
    q = _weighted_quantile(c.max(axis=1), w, CFG.info.high_quantile)
    for b in range(c.shape[0]):
        order = np.argsort(c.max(axis=1)[b])
        cw = np.cumsum(w[b][order])
        assert cw[np.searchsorted(c.max(axis=1)[b][order], q[b])] >= CFG.info.high_quantile - 1e-9
    e = bin_edges(c, logw, CFG.sensor, CFG.info)
    assert np.all(e[:, -1] >= q) and np.all(np.diff(e, axis=1) > 0)
    np.testing.assert_allclose(e[:, 0], -CFG.info.z_sigmas * CFG.sensor.sigma_env)
    clip = dataclasses.replace(CFG.sensor, clip_at_zero=True)
    np.testing.assert_allclose(bin_edges(c, logw, clip, CFG.info)[:, 0], 0.0, atol=1e-12)


def test_bin_edges_are_uniform_in_asinh_of_z_over_z0_up_to_z_sigmas_past_the_quantile():
    """z0 = sigma_env / max(beta, 0.05) (docs/conventions.md, "Discretised measurement"); the top edge is the
    weighted high quantile plus z_sigmas sigma_T there."""
    from fieldste.information import _weighted_quantile
    from fieldste.sensor import sigma_total
    rng = np.random.default_rng(7)
    c, logw = _belief(rng)
    q = _weighted_quantile(c.max(axis=1), np.exp(logw), CFG.info.high_quantile)
    for beta in (CFG.sensor.beta, 0.01, 0.0):                # below 0.05, z0 uses 0.05
        sensor = dataclasses.replace(CFG.sensor, beta=beta)
        e = bin_edges(c, logw, sensor, CFG.info)
        u = np.arcsinh(e / (sensor.sigma_env / max(beta, 0.05)))
        step = np.broadcast_to((u[:, -1:] - u[:, :1]) / CFG.info.n_bins, (len(u), CFG.info.n_bins))
        np.testing.assert_allclose(np.diff(u, axis=1), step, rtol=1e-9)
        np.testing.assert_allclose(e[:, -1], q + CFG.info.z_sigmas * sigma_total(q, sensor.sigma_env, beta),
                                   rtol=1e-12)
