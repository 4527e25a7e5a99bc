"""TEMPORARY adapter to the env in main before the lead's reward=/final_obs change lands; delete after merging.

New interface: ``BatchSTEEnv(cfg, batch_size, seed, autoreset=True, reward=...)``; ``info["final_obs"] (B, F)``
with mask ``info["_final_obs"] (B,)``. Old one: no ``reward=``; ``final_obs`` only for ``info["done_rows"]``.
"""

from __future__ import annotations

import numpy as np

from fieldste.env import BatchSTEEnv


def make_env(cfg, batch_size: int, seed: int, reward: str) -> BatchSTEEnv:
    try:
        return BatchSTEEnv(cfg, batch_size=batch_size, seed=seed, autoreset=True, reward=reward)
    except TypeError:
        env = BatchSTEEnv(cfg, batch_size=batch_size, seed=seed, autoreset=True)
        env._compat_reward = reward
        return env


def step(env: BatchSTEEnv, headings):
    obs, reward, term, trunc, info = env.step(headings)
    if "_final_obs" not in info:
        full = np.zeros_like(obs)
        mask = np.zeros(env.batch, bool)
        rows = info["done_rows"]
        if rows.size:
            full[rows] = info["final_obs"]
            mask[rows] = True
            for k in ("final_success", "final_steps", "final_travel_m", "final_error_m"):
                v = np.zeros(env.batch, info[k].dtype)
                v[rows] = info[k]
                info[k] = v
            fail = [None] * env.batch
            for j, r in enumerate(rows):
                fail[r] = info["final_failure"][j]
            info["final_failure"] = fail
        info["final_obs"], info["_final_obs"] = full, mask
        if getattr(env, "_compat_reward", "active") == "sparse":
            reward = np.where(info["found"], env.cfg.reward.found,
                              np.where(info["out_of_bounds"], env.cfg.reward.out_of_bounds, 0.0))
    return obs, reward, term, trunc, info


def feature_layout() -> int:
    from fieldste import features
    return int(getattr(features, "FEATURE_LAYOUT", 1))
