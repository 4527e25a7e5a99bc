"""Eq. 1-2 and the conventions pinned in docs/conventions.md."""

import math

import numpy as np
import pytest

from fieldste.plume import MIN_DISTANCE_M, concentration, plume_length_scale


@pytest.mark.parametrize("chi_deg", [0.0, 37.0, 90.0, 180.0, 233.0, 315.0])
def test_downwind_reads_more_than_upwind(chi_deg):
    chi = math.radians(chi_deg)
    down = (math.sin(chi), -math.cos(chi))  # eq. 1 puts the plume along (sin chi, -cos chi)
    args = (30.0, 30.0, 1000.0, 1000.0, 5.0, 2.0, chi)
    c_down = concentration(30 + 5 * down[0], 30 + 5 * down[1], *args)
    c_up = concentration(30 - 5 * down[0], 30 - 5 * down[1], *args)
    assert c_down > 3 * c_up


def test_chi_zero_blows_toward_minus_y_and_ninety_toward_plus_x():
    args = (1000.0, 1000.0, 5.0, 3.0)
    assert concentration(0, -5, 0, 0, *args, 0.0) > concentration(0, 5, 0, 0, *args, 0.0)
    assert concentration(5, 0, 0, 0, *args, math.pi / 2) > concentration(-5, 0, 0, 0, *args, math.pi / 2)


def test_constant_is_one_over_four_pi_d_in_mg_per_m3():
    # no wind, infinite lifetime: C = q / (4 pi D r)
    c = concentration(3.0, 4.0, 0.0, 0.0, 100.0, 1e12, 2.0, 0.0, 0.0)
    assert c == pytest.approx(100.0 / (4 * math.pi * 2.0 * 5.0), rel=1e-5)


def test_length_scale_reads_u_as_the_wind_speed():
    lam = plume_length_scale(1000.0, 5.0, 2.0)
    assert lam == pytest.approx(math.sqrt(5.0 * 1000.0 / (1 + 4.0 * 1000.0 / 20.0)))


def test_distance_is_floored_at_the_source():
    at = concentration(0.0, 0.0, 0.0, 0.0, 1000.0, 1000.0, 5.0, 0.0, 0.0)
    near = concentration(MIN_DISTANCE_M, 0.0, 0.0, 0.0, 1000.0, 1000.0, 5.0, 0.0, 0.0)
    assert np.isfinite(at) and at == pytest.approx(near)


def test_broadcasts_over_particles_and_positions():
    xs = np.linspace(0, 60, 7)[None, :]
    x = np.array([[10.0], [20.0]])
    c = concentration(x, 5.0, xs, 5.0, 1000.0, 1000.0, 5.0, 1.0, 0.3)
    assert c.shape == (2, 7)
    assert c[0, 1] == pytest.approx(float(concentration(10.0, 5.0, 10.0, 5.0, 1000.0, 1000.0, 5.0, 1.0, 0.3)))
