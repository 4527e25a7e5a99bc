"""A short real training run on the small lab set-up clearly beats random headings (slow: a few minutes)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fieldste.env import BatchSTEEnv  # noqa: E402
from fieldste.learn import checkpoint as ckpt  # noqa: E402
from fieldste.learn.collector import action_headings, sample_actions, training_env_config  # noqa: E402
from fieldste.learn.config import TrainConfig  # noqa: E402
from fieldste.learn.trainer import Trainer  # noqa: E402
from fieldste.scenarios import generate_scenarios  # noqa: E402


def success_rate(cfg, heading_fn, n: int, seed: int) -> float:
    """Success rate of ``heading_fn(obs) -> headings`` over the first ``n`` scenarios of ``seed`` (B = n)."""
    env = BatchSTEEnv(cfg, batch_size=n, seed=seed, scenarios=generate_scenarios(cfg, n, seed), autoreset=False)
    obs, _ = env.reset()
    alive = np.ones(n, bool)
    success = np.zeros(n, bool)
    while alive.any():
        obs, _, term, trunc, info = env.step(heading_fn(obs))
        ended = alive & (term | trunc)
        if ended.any():
            success[ended] = info["final_success"][ended]
        alive &= ~ended
    return float(success.mean())


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_short_run_on_the_lab_beats_random_headings(tmp_path):
    cfg = TrainConfig(envs=8, n_particles=200, warmup_steps=2000, updates_per_step=0.125, checkpoint_minutes=60.0,
                      log_every_episodes=50)
    run = tmp_path / "lab"
    Trainer("lab", "cig-sac", 400, 0, run, cfg, log=print).run()
    params = {k: v.numpy() for k, v in ckpt.load(run / "checkpoint.pt")["agent"]["modules"]["actor"].items()}
    env_cfg = training_env_config("lab", 2000)
    rng = np.random.default_rng(1)
    learned = success_rate(env_cfg, lambda o: action_headings(sample_actions(params, o, rng, deterministic=True)),
                           60, seed=7)
    random = success_rate(env_cfg, lambda o: rng.uniform(-np.pi, np.pi, o.shape[0]), 60, seed=7)
    print(f"success rate: learned {learned:.3f}, random headings {random:.3f}")
    assert learned >= random + 0.15
