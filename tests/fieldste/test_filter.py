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
    predict,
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


def test_predict_at_candidate_positions_equals_predict_at_each_position():
    """``xy (B, C, 2)`` (the information terms' candidates) gives, per candidate, what ``xy (B, 2)`` gives."""
    rng = np.random.default_rng(11)
    st = init_state(CFG, 2, rng)
    other = Scenario((10.0, 40.0), (5.0, 5.0), 900.0, 400.0, 2.0, 3.0, -60.0, 1)
    plume = PlumeParams.from_scenarios([SC, other])
    cand = rng.uniform(0.0, 50.0, (2, 4, 2))
    c = predict(st.theta, cand, plume)
    assert c.shape == (2, 4, st.n_particles)
    for k in range(4):
        np.testing.assert_allclose(c[:, k], predict(st.theta, cand[:, k], plume), rtol=1e-12)
    src = np.array([[t[0], t[1]] for t in st.theta[1, :3]])        # row 1 uses its own plume (other's wind)
    want = [Scenario((x, y), (0, 0), q, other.tau_s, other.D_m2_s, other.V_m_s, other.chi_deg, 0)
            .concentration(*cand[1, 2]) for (x, y), q in zip(src, st.theta[1, :3, 2])]
    np.testing.assert_allclose(c[1, 2, :3], want, rtol=1e-9)


def test_plume_params_set_copies_one_row_of_another_into_row_b():
    dst = PlumeParams.from_scenarios([SC, SC, SC])
    src = PlumeParams.from_scenarios([Scenario((1.0, 2.0), (3.0, 4.0), 900.0, 400.0, 2.0, 3.0, -60.0, 1), SC])
    dst.set(1, src)                                                   # j defaults to src's first row
    assert dst.tau_s.tolist() == [SC.tau_s, 400.0, SC.tau_s] and dst.D_m2_s[1] == 2.0 and dst.V_m_s[1] == 3.0
    assert dst.chi_rad[1] == pytest.approx(np.radians(-60.0))
    dst.set(2, src, j=1)
    assert [float(getattr(dst, f)[2]) for f in ("tau_s", "D_m2_s", "V_m_s", "chi_rad")] == [
        SC.tau_s, SC.D_m2_s, SC.V_m_s, SC.chi_rad]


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


# ------------------------------------------------------------------ a sharp reading never collapses the cloud
def _one_reading_filters(n, seed=123):
    """``n`` fresh env1 filters, each given one reading 0.2-3 m from the source (the near-field case)."""
    from fieldste.scenarios import sample_scenario
    rng = np.random.default_rng(seed)
    for i in range(n):
        sc = sample_scenario(CFG, rng)
        r, a = rng.uniform(0.2, 3.0), rng.uniform(0, 2 * np.pi)
        x = float(np.clip(sc.source_xy_m[0] + r * np.cos(a), 0, 60))
        y = float(np.clip(sc.source_xy_m[1] + r * np.sin(a), 0, 60))
        z = float(sample_measurement(sc.concentration(x, y), CFG.sensor.sigma_env, CFG.sensor.beta, rng))
        pf = ParticleFilter.for_scenario(CFG, sc, np.random.default_rng(i))
        pf.update(x, y, z)
        yield pf, sc


def test_one_near_field_reading_almost_never_converges_and_never_on_a_wrong_estimate():
    converged = wrong = 0
    n = 300
    for pf, sc in _one_reading_filters(n):
        if pf.converged:
            converged += 1
            e = pf.estimate()
            wrong += np.hypot(e.mean_xyq[0] - sc.source_xy_m[0], e.mean_xyq[1] - sc.source_xy_m[1]) > 1.0
    assert converged <= 0.01 * n and wrong == 0


def test_a_sharp_reading_is_tempered_so_n_eff_never_drops_below_the_threshold():
    from fieldste.filter import assimilate
    for pf, _ in _one_reading_filters(20, seed=7):
        # after the step N_eff is at least the threshold, and the cloud keeps many distinct particles
        assert effective_sample_size(pf.state.logw)[0] >= CFG.filter.resample_threshold * pf.state.n_particles - 1e-6
        assert len(np.unique(pf.particles[:, 0])) > 0.3 * pf.state.n_particles
    # without tempering the same kind of reading leaves a handful of ancestors
    cfg = dataclasses.replace(CFG, filter=dataclasses.replace(CFG.filter, tempering=False, mcmc_steps=0))
    rng = np.random.default_rng(0)
    st = init_state(cfg, 1, rng)
    plume = PlumeParams.from_scenarios([SC])
    z = float(SC.concentration(30.5, 25.0))
    assimilate(st, np.array([[30.5, 25.0]]), np.array([z]), plume, cfg, rng)
    assert len(np.unique(st.theta[0, :, 0])) < 0.05 * st.n_particles


def test_when_the_tempering_stages_run_out_the_rest_enters_at_once_and_a_low_n_eff_resamples():
    from fieldste.filter import assimilate
    one = dataclasses.replace(CFG, filter=dataclasses.replace(CFG.filter, max_temper_stages=1))
    rng = np.random.default_rng(0)
    st = init_state(one, 1, rng)
    z = float(SC.concentration(30.5, 25.0))                           # sharp: N_eff falls far below Np / 2
    done = assimilate(st, np.array([[30.5, 25.0]]), np.array([z]), PlumeParams.from_scenarios([SC]), one, rng)
    assert done.tolist() == [0]
    assert np.allclose(st.logw[0], -np.log(st.n_particles))         # resampled: equal weights again
    st = init_state(one, 1, rng)                                      # a vague reading keeps N_eff: no resampling
    vague = assimilate(st, np.array([[5.0, 55.0]]), np.array([0.0]), PlumeParams.from_scenarios([SC]), one, rng)
    assert vague.size == 0 and effective_sample_size(st.logw)[0] >= 0.5 * st.n_particles


def test_tempered_filter_matches_the_exact_posterior_after_a_sequence_of_readings():
    """The whole filter step (tempering, resampling, moves) against an importance-sampling reference."""
    rng = np.random.default_rng(11)
    pos, z = _measurements(8, rng, radius=6.0)
    hist = np.column_stack([pos, z])
    plume = PlumeParams.from_scenarios([SC])
    pf = ParticleFilter.for_scenario(CFG, SC, rng)
    for (x, y), zi in zip(pos, z):
        est = pf.update(x, y, zi)
    # the prior is uniform, so a uniform reference over a box holding all the posterior mass is exact: the box is
    # the filter's particle extent widened by its own size on each side (and the reference checks its edges)
    p_lo, p_hi = pf.particles.min(axis=0), pf.particles.max(axis=0)
    lo = np.maximum(p_lo - (p_hi - p_lo), [0.0, 0.0, 500.0])
    hi = np.minimum(p_hi + (p_hi - p_lo), [60.0, 60.0, 3000.0])
    ref = lo + (hi - lo) * rng.random((1_000_000, 3))
    ll = np.concatenate([history_loglik(ref[i:i + 50_000], hist, plume, CFG.sensor)
                         for i in range(0, len(ref), 50_000)])
    w = np.exp(ll - ll.max())
    w /= w.sum()
    assert 1.0 / np.sum(w ** 2) > 2000                      # the reference itself is accurate (mean to 0.02 std)
    inner = np.all((ref > np.maximum(p_lo - 0.5 * (p_hi - p_lo), [0.0, 0.0, 500.0]))
                   & (ref < np.minimum(p_hi + 0.5 * (p_hi - p_lo), [60.0, 60.0, 3000.0])), axis=1)
    assert w[inner].sum() > 0.999                           # and holds the whole posterior
    ref_mean = w @ ref[:, :2]
    ref_std = np.sqrt(w @ (ref[:, :2] - ref_mean) ** 2)
    assert np.linalg.norm(np.array(est.xy) - ref_mean) < 0.2 * ref_std.mean()
    np.testing.assert_allclose(np.sqrt(np.diag(np.array(est.cov))[:2]), ref_std, rtol=0.2)


def test_a_cloud_of_copies_does_not_converge_however_small_its_spread():
    from fieldste.filter import converged
    cov = np.zeros((1, 3, 3))
    assert not converged(cov, np.array([5]), CFG)[0]
    assert converged(cov, np.array([CFG.filter.n_particles]), CFG)[0]
    assert not converged(np.diag([0.01, 0.01, 1.0])[None], np.array([CFG.filter.n_particles]), CFG)[0]  # 0.141 m
    least = CFG.filter.min_distinct_frac * CFG.filter.n_particles          # 200 of 2000: enough, 199 is not
    assert least == 200 and converged(cov, np.array([200]), CFG)[0] and not converged(cov, np.array([199]), CFG)[0]


def test_proposal_has_a_floor_and_survives_a_singular_cloud():
    from fieldste.filter import proposal_cholesky
    n = CFG.filter.n_particles
    line = np.column_stack([np.linspace(10, 20, n), np.linspace(10, 20, n), np.full(n, 1000.0)])  # rank one
    chol = proposal_cholesky(line, np.full(n, -np.log(n)), CFG)
    assert np.all(np.isfinite(chol))
    same = np.tile([[30.0, 25.0, 1500.0]], (n, 1))
    chol = proposal_cholesky(same, np.full(n, -np.log(n)), CFG)
    std = np.sqrt(np.diag(chol @ chol.T))
    floor = CFG.filter.mcmc_min_std_frac * CFG.filter.stop_std_m
    np.testing.assert_allclose(std[:2], floor)
    assert std[2] > 0


def test_adaptive_sweeps_reach_one_accepted_move_per_particle():
    rng = np.random.default_rng(2)
    pos, z = _measurements(6, rng)
    pf = ParticleFilter.for_scenario(CFG, SC, rng)
    for (x, y), zi in zip(pos, z):
        pf.update(x, y, zi)
    def moved_fraction(cfg):
        st = dataclasses.replace(pf.state, theta=pf.state.theta.copy(), loglik=pf.state.loglik.copy())
        rate = mcmc_move(st, np.array([0]), pf.plume, cfg, np.random.default_rng(0))
        assert 0.02 < rate[0] < 0.9
        return np.any(st.theta[0] != pf.state.theta[0], axis=1).mean(), rate[0]

    one_sweep = dataclasses.replace(CFG, filter=dataclasses.replace(CFG.filter, mcmc_max_steps=1))
    single, rate1 = moved_fraction(one_sweep)
    adaptive, _ = moved_fraction(CFG)
    assert single == pytest.approx(rate1, abs=1e-12)
    # sweeps continue until the accepted moves reach one per particle: many more particles have moved
    assert adaptive > 0.4 and adaptive > 1.5 * single


def test_resample_counter_counts_each_resampled_reading_once():
    from fieldste.filter import assimilate
    rng = np.random.default_rng(1)
    pos, z = _measurements(25, rng, radius=4.0)
    pf = ParticleFilter.for_scenario(CFG, SC, np.random.default_rng(9))
    twin_rng = np.random.default_rng(9)
    twin = init_state(CFG, 1, twin_rng)
    resampled = 0
    for (x, y), zi in zip(pos, z):
        pf.update(x, y, zi)
        resampled += int(assimilate(twin, np.array([[x, y]]), np.array([zi]), pf.plume, CFG, twin_rng).size > 0)
        assert pf.n_resamples == resampled
    assert 0 < resampled < len(z)
    np.testing.assert_array_equal(twin.theta, pf.state.theta)


def test_reset_rows_restarts_a_filter_from_the_prior():
    from fieldste.filter import reset_rows
    rng = np.random.default_rng(3)
    st = init_state(CFG, 2, rng)
    plume = PlumeParams.from_scenarios([SC, SC])
    update(st, np.array([[30.0, 24.0], [29.0, 25.0]]), np.array([3.0, 4.0]), plume, CFG.sensor)
    other = st.theta[1].copy()
    old = st.theta[0].copy()
    reset_rows(st, np.array([0]), CFG, rng)
    assert st.n_meas.tolist() == [0, 1]
    assert np.all(st.logw[0] == -np.log(st.n_particles)) and np.all(st.loglik[0] == 0.0)
    assert not np.any(st.theta[0] == old)                   # a fresh prior draw
    np.testing.assert_array_equal(st.theta[1], other)       # other rows untouched
    lo, hi = np.array([0, 0, 500.0]), np.array([60, 60, 3000.0])
    assert np.all((st.theta[0] >= lo) & (st.theta[0] <= hi))
