"""Isotropic plume model (eq. 1-2).

Convention (docs/conventions.md): ``a = 1 / (4 pi D)``, so for ``q`` in mg/s the concentration is in mg/m^3;
the distance is floored at :data:`MIN_DISTANCE_M`; eq. 2's ``U`` is the wind speed ``V``. The exponent
``V/(2D) (r - r_s) . (sin chi, -cos chi)`` puts the plume along ``(sin chi, -cos chi)``: chi = 0 sends it toward
-y, chi = 90 deg toward +x.

All functions broadcast over leading axes (particles, environments, candidate positions).
"""

from __future__ import annotations

import numpy as np

MIN_DISTANCE_M = 0.1


def plume_length_scale(tau_s, D_m2_s, V_m_s):
    """Eq. 2: lambda = sqrt(D tau / (1 + V^2 tau / (4 D))), in metres."""
    tau_s = np.asarray(tau_s, dtype=float)
    D_m2_s = np.asarray(D_m2_s, dtype=float)
    V_m_s = np.asarray(V_m_s, dtype=float)
    return np.sqrt(D_m2_s * tau_s / (1.0 + V_m_s**2 * tau_s / (4.0 * D_m2_s)))


def concentration(x_m, y_m, xs_m, ys_m, q_mg_s, tau_s, D_m2_s, V_m_s, chi_rad):
    """Eq. 1: mean concentration (mg/m^3) at sensor ``(x, y)`` from a source ``(xs, ys, q)``.

    Every argument broadcasts; ``chi_rad`` is the wind direction in radians.
    """
    dx = np.subtract(x_m, xs_m)
    dy = np.subtract(y_m, ys_m)
    dist = np.maximum(np.sqrt(dx * dx + dy * dy), MIN_DISTANCE_M)
    lam = plume_length_scale(tau_s, D_m2_s, V_m_s)
    adv = (np.asarray(V_m_s) / (2.0 * np.asarray(D_m2_s))) * (dx * np.sin(chi_rad) - dy * np.cos(chi_rad))
    return np.asarray(q_mg_s) / (4.0 * np.pi * np.asarray(D_m2_s) * dist) * np.exp(adv - dist / lam)


def concentration_constants(tau_s, D_m2_s, V_m_s, chi_rad) -> np.ndarray:
    """``(..., 5)``: the factors of eq. 1 that depend on the plume alone, in the order the compiled kernels
    (:mod:`fieldste.kernels`) take them: lambda (eq. 2), V / (2 D), 4 pi D, sin chi, cos chi; each computed as
    :func:`concentration` computes it."""
    tau_s, D_m2_s, V_m_s, chi_rad = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                                          for a in (tau_s, D_m2_s, V_m_s, chi_rad)))
    out = np.empty(D_m2_s.shape + (5,))
    out[..., 0] = plume_length_scale(tau_s, D_m2_s, V_m_s)
    out[..., 1] = V_m_s / (2.0 * D_m2_s)
    out[..., 2] = 4.0 * np.pi * D_m2_s
    out[..., 3] = np.sin(chi_rad)
    out[..., 4] = np.cos(chi_rad)
    return out
