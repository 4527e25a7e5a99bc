"""Particle filter (eq. 9-12) with a Metropolis-Hastings move on the full posterior."""

import dataclasses

import numpy as np
import pytest

from fieldste.config import load_env_config
from fieldste.filter import (
    ParticleFilter,
    PlumeParams,
    effective_sample_size,
    history_loglik,
    init_state,
    mcmc_move,
    resample_move,
    std_xy,
    systematic_indices,
    update,
    weighted_mean_cov,
)
from fieldste.scenarios import Scenario
from fieldste.sensor import log_likelihood, sample_measurement

CFG = load_env_config("env1")
SC = Scenario((30.0, 25.0), (10.0, 10.0), 1500.0, 1000.0, 5.0, 2.0, 20.0, 7)


def _measurements(n, rng, radius=8.0):
    pos = np.array(SC.source_xy_m) + rng.uniform(-radius, radius, (n, 2))
    z = sample_measurement(SC.concentration(pos[:, 0], pos[:, 1]), CFG.sensor.sigma_env, CFG.sensor.beta, rng)
    return pos, z


def test_update_multiplies_weights_by_the_likelihood_and_normalises():
    rng = np.random.default_rng(0)
    st = init_state(CFG, 1, rng)
    plume = PlumeParams.from_scenarios([SC])
    theta0 = st.theta.copy()
    update(st, np.array([[28.0, 20.0]]), np.array([2.5]), plume, CFG.sensor)
    c = SC.concentration(28.0, 20.0) * 0 + np.array([
        float(Scenario((t[0], t[1]), (0, 0), t[2], SC.tau_s, SC.D_m2_s, SC.V_m_s, SC.chi_deg, 0)
              .concentration(28.0, 20.0)) for t in theta0[0]])
    expected = log_likelihood(2.5, c, CFG.sensor.sigma_env, CFG.sensor.beta)
    w = np.exp(expected - expected.max())
    np.testing.assert_allclose(np.exp(st.logw[0]), w / w.sum(), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(st.loglik[0], expected, rtol=1e-12)
    assert st.n_meas[0] == 1 and st.hist[0, 0].tolist() == [28.0, 20.0, 2.5]


def test_effective_sample_size_is_one_over_sum_of_squared_weights():
    w = np.array([[0.5, 0.25, 0.25, 0.0]])
    with np.errstate(divide="ignore"):
        assert effective_sample_size(np.log(w))[0] == pytest.approx(1 / (0.25 + 0.0625 * 2))


def test_systematic_resampling_keeps_each_particle_floor_or_ceil_of_n_w_times():
    rng = np.random.default_rng(3)
    w = rng.dirichlet(np.ones(50), size=4)
    idx = systematic_indices(np.log(w), rng)
    for b in range(4):
        counts = np.bincount(idx[b], minlength=50)
        assert np.all(counts >= np.floor(50 * w[b]) - 1e-9) and np.all(counts <= np.ceil(50 * w[b]) + 1e-9)


def test_cached_loglik_equals_the_likelihood_of_all_measurements_after_moves():
    rng = np.random.default_rng(1)
    pf = ParticleFilter.for_scenario(CFG, SC, rng)
    pos, z = _measurements(30, rng)
    for (x, y), zi in zip(pos, z):
        pf.update(x, y, zi)
    assert pf.n_resamples > 0
    hist = pf.state.hist[0, : pf.n_measurements]
    np.testing.assert_allclose(pf.state.loglik[0], history_loglik(pf.particles, hist, pf.plume, CFG.sensor),
                               rtol=1e-9, atol=1e-9)


def test_mcmc_move_samples_the_full_posterior_not_the_latest_likelihood():
    """After many sweeps, the cloud matches an importance-sampling reference of p(theta | z_1..z_t)."""
    rng = np.random.default_rng(2)
    pos, z = _measurements(12, rng)
    hist = np.column_stack([pos, z])
    plume = PlumeParams.from_scenarios([SC])
    # reference: 300k prior samples weighted by the full likelihood
    lo, hi = np.array([0, 0, 500.0]), np.array([60, 60, 3000.0])
    ref = lo + (hi - lo) * rng.random((300_000, 3))
    ll = np.concatenate([history_loglik(ref[i:i + 50_000], hist, plume, CFG.sensor)
                         for i in range(0, len(ref), 50_000)])
    w = np.exp(ll - ll.max())
    w /= w.sum()
    ref_mean = w @ ref[:, :2]
    ref_std = np.sqrt(w @ (ref[:, :2] - ref_mean) ** 2)
    # start from exact posterior draws (with their cached full log-likelihood) and sweep: the move must leave the
    # full posterior invariant. Accepting on the latest measurement alone would spread the cloud to that one
    # likelihood, several times wider.
    cfg = dataclasses.replace(CFG, filter=dataclasses.replace(CFG.filter, mcmc_steps=20))
    st = init_state(cfg, 1, rng)
    pick = rng.choice(len(ref), size=st.n_particles, p=w)
    st.theta[0] = ref[pick]
    st.loglik[0] = ll[pick]
    st.hist[0, : len(hist)] = hist
    st.n_meas[0] = len(hist)
    for _ in range(3):
        rate = mcmc_move(st, np.array([0]), plume, cfg, rng)
        assert 0.05 < rate[0] < 0.9
    mean, cov = weighted_mean_cov(st.theta, st.logw)
    assert np.linalg.norm(mean[0, :2] - ref_mean) < 0.3 * ref_std.mean()
    np.testing.assert_allclose(np.sqrt(np.diag(cov[0])[:2]), ref_std, rtol=0.2)
    assert len(np.unique(st.theta[0, :, 0])) > 0.8 * st.n_particles  # the move diversified the duplicates


def test_resample_move_only_touches_degenerate_filters():
    rng = np.random.default_rng(4)
    st = init_state(CFG, 2, rng)
    st.logw[0] = np.log(np.r_[np.full(10, 0.1), np.zeros(st.n_particles - 10)] + 1e-300)
    before = st.theta[1].copy()
    done = resample_move(st, PlumeParams.from_scenarios([SC, SC]), CFG, rng)
    assert done.tolist() == [0]
    np.testing.assert_array_equal(st.theta[1], before)
    assert np.allclose(st.logw[0], -np.log(st.n_particles))


def test_stopping_statistic_is_sqrt_of_var_x_plus_var_y_in_metres():
    cov = np.diag([0.003, 0.006, 1e5])
    assert std_xy(cov) == pytest.approx(np.sqrt(0.009))


def test_filter_converges_near_the_source_with_informative_measurements():
    rng = np.random.default_rng(5)
    pf = ParticleFilter.for_scenario(CFG, SC, rng)
    pos, z = _measurements(150, rng, radius=4.0)
    for (x, y), zi in zip(pos, z):
        est = pf.update(x, y, zi)
    assert np.hypot(est.mean_xyq[0] - 30.0, est.mean_xyq[1] - 25.0) < 1.0
    assert est.std_xy_m < 1.0
