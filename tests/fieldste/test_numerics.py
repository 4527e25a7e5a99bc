"""logsumexp: the helper the filter, the information terms and the features share."""

import numpy as np
import pytest
from scipy.special import logsumexp as scipy_logsumexp

from fieldste.numerics import logsumexp


@pytest.mark.parametrize("axis", [0, 1, -1])
@pytest.mark.parametrize("keepdims", [False, True])
def test_logsumexp_matches_scipy_on_any_axis(axis, keepdims):
    a = np.random.default_rng(0).normal(size=(4, 3, 50)) * 40
    np.testing.assert_allclose(logsumexp(a, axis, keepdims), scipy_logsumexp(a, axis=axis, keepdims=keepdims),
                               rtol=1e-13)


def test_a_row_of_minus_infinity_gives_minus_infinity_and_leaves_the_others_alone():
    a = np.random.default_rng(1).normal(size=(3, 20))
    a[1] = -np.inf
    with np.errstate(divide="ignore"):
        out = logsumexp(a, axis=1)
    assert out[1] == -np.inf
    np.testing.assert_allclose(out[[0, 2]], scipy_logsumexp(a[[0, 2]], axis=1), rtol=1e-13)


def test_logsumexp_is_stable_far_from_zero_and_keeps_float32_and_takes_integers():
    assert logsumexp(np.array([1000.0, 1000.0])) == pytest.approx(1000.0 + np.log(2.0), rel=1e-15)
    assert logsumexp(np.array([-1000.0, -1000.0])) == pytest.approx(-1000.0 + np.log(2.0), rel=1e-15)
    assert logsumexp(np.zeros((2, 3), np.float32), axis=1).dtype == np.float32
    np.testing.assert_allclose(logsumexp(np.array([[0, 1, 2]]), axis=1), scipy_logsumexp([0, 1, 2]), rtol=1e-15)


def test_the_input_is_not_changed():
    a = np.random.default_rng(2).normal(size=(2, 10))
    before = a.copy()
    logsumexp(a, axis=1)
    np.testing.assert_array_equal(a, before)
