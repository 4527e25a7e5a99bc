"""Eq. 3-8: the generator and the likelihood are one formula."""

import numpy as np
import pytest
from scipy.stats import norm

from fieldste.sensor import log_likelihood, sample_measurement, sigma_total


def test_sigma_total_combines_multiplicative_and_environmental_noise():
    assert sigma_total(4.0, 0.4, 0.25) == pytest.approx(np.hypot(1.0, 0.4))


def test_likelihood_is_the_gaussian_density_of_eq7():
    z, c = 2.7, 3.1
    s = sigma_total(c, 0.5, 0.4)
    assert log_likelihood(z, c, 0.5, 0.4) == pytest.approx(norm.logpdf(z, c, s))


def test_generator_matches_likelihood_moments():
    rng = np.random.default_rng(0)
    c = np.full(200_000, 3.0)
    z = sample_measurement(c, 0.4, 0.25, rng)
    assert z.mean() == pytest.approx(3.0, abs=0.01)
    assert z.std() == pytest.approx(float(sigma_total(3.0, 0.4, 0.25)), rel=0.01)


def test_generator_does_not_clip_unless_configured():
    rng = np.random.default_rng(1)
    z = sample_measurement(np.zeros(1000), 0.4, 0.25, rng)
    assert (z < 0).any()
    zc = sample_measurement(np.zeros(1000), 0.4, 0.25, np.random.default_rng(1), clip_at_zero=True)
    assert (zc >= 0).all() and (zc == 0).any()


def test_censored_likelihood_of_a_zero_reading_is_the_mass_below_zero():
    c = 0.3
    s = sigma_total(c, 0.4, 0.25)
    assert log_likelihood(0.0, c, 0.4, 0.25, clip_at_zero=True) == pytest.approx(norm.logcdf(-c / s))
    # positive readings keep the density
    assert log_likelihood(1.0, c, 0.4, 0.25, clip_at_zero=True) == pytest.approx(norm.logpdf(1.0, c, s))
