"""Rewards (eq. 20-23), vectorised over environments.

Conventions (docs/conventions.md, "Rewards"): the distance term is d = -|r_hat_s - r_{t+1}| (eq. 20) at the
position the action leads to, with the estimate of the belief the action was chosen on; eq. 22 is applied in
units of the step length k: ``I + (d / k) / max(tr Cov_xy / k^2, trace_floor_steps2)`` (= k d / tr, eq. 22 up to the
constant k, while the belief is wider than the floor). The distance is a penalty that grows as the position variance
shrinks; tr is taken over the position block and floored at ``trace_floor_steps2`` step^2 (2.5 steps squared), so
that near convergence a step costs at most (steps to the estimate) / 6.25: a search that ends in success is then
worth far more than leaving the area (docs/conventions.md, "Rewards").
Eq. 23: +10 when the filter converges with the estimate within the success radius, -5 on leaving the area,
otherwise the step reward.
"""

from __future__ import annotations

import numpy as np

from fieldste.config import RewardConfig


def distance_term(estimate_xy: np.ndarray, position_xy: np.ndarray) -> np.ndarray:
    """Eq. 20: d = -|r_hat_s - r| (m), ``(..., 2)`` each -> ``(...)`` (``(B, 2)`` -> ``(B,)``)."""
    return -np.linalg.norm(np.asarray(estimate_xy) - np.asarray(position_xy), axis=-1)


def active_perception_reward(mi: np.ndarray, trace_xy_m2: np.ndarray, d: np.ndarray, step_m: float,
                             cfg: RewardConfig) -> np.ndarray:
    """Eq. 22 in step units: r = I + (d / k) / max(tr Cov_xy / k^2, trace_floor_steps2), ``d`` in m (<= 0),
    ``trace_xy_m2`` in m^2, ``step_m`` = k."""
    k = float(step_m)
    return np.asarray(mi) + (np.asarray(d) / k) / np.maximum(np.asarray(trace_xy_m2) / k**2, cfg.trace_floor_steps2)


def extrinsic_reward(step_reward: np.ndarray, found: np.ndarray, out_of_bounds: np.ndarray,
                     cfg: RewardConfig) -> np.ndarray:
    """Eq. 23: +found when the source is found, out_of_bounds on leaving the area, else the step reward."""
    return np.where(found, cfg.found, np.where(out_of_bounds, cfg.out_of_bounds, step_reward))
