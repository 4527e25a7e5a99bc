"""Rewards (eq. 20-23), vectorised over environments.

Conventions (docs/conventions.md, "Rewards"): the distance term is d = -|r_hat_s - r_{t+1}| (eq. 20) at the
position the action leads to, with the estimate of the belief the action was chosen on; eq. 22 is applied as
``I + d / max(tr Cov_xy, trace_floor_m2)`` (the distance is a penalty that grows as the position variance
shrinks; tr is taken over the position block in m^2 and floored so the reward stays bounded near convergence).
Eq. 23: +10 when the filter converges with the estimate within the success radius, -5 on leaving the area,
otherwise the step reward.
"""

from __future__ import annotations

import numpy as np

from fieldste.config import RewardConfig


def distance_term(estimate_xy: np.ndarray, position_xy: np.ndarray) -> np.ndarray:
    """Eq. 20: d = -|r_hat_s - r| (m), ``(B, 2)`` each -> ``(B,)``."""
    return -np.linalg.norm(np.asarray(estimate_xy) - np.asarray(position_xy), axis=-1)


def active_perception_reward(mi: np.ndarray, trace_xy_m2: np.ndarray, d: np.ndarray,
                             cfg: RewardConfig) -> np.ndarray:
    """Eq. 22: r = I + d / max(tr Cov_xy, floor)."""
    return np.asarray(mi) + np.asarray(d) / np.maximum(np.asarray(trace_xy_m2), cfg.trace_floor_m2)


def extrinsic_reward(step_reward: np.ndarray, found: np.ndarray, out_of_bounds: np.ndarray,
                     cfg: RewardConfig) -> np.ndarray:
    """Eq. 23: +found when the source is found, out_of_bounds on leaving the area, else the step reward."""
    return np.where(found, cfg.found, np.where(out_of_bounds, cfg.out_of_bounds, step_reward))
