"""The Gymnasium environment and the batched environment share one step."""

import numpy as np
import pytest

from fieldste.config import load_env_config
from fieldste.env import BatchSTEEnv, STEEnv
from fieldste.episode import next_position, outcome, wrap_angle
from fieldste.rewards import active_perception_reward, distance_term, extrinsic_reward
from fieldste.scenarios import Scenario

gym = pytest.importorskip("gymnasium")
CFG = load_env_config("env1")


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_single_env_passes_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env
    check_env(STEEnv("env1"), skip_render_check=True)


def test_heading_moves_one_step_and_wraps():
    np.testing.assert_allclose(next_position([1.0, 1.0], np.pi / 2, 2.0), [1.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(next_position([0.0, 0.0], 2 * np.pi + 0.3, 1.0),
                               next_position([0.0, 0.0], 0.3, 1.0))
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_leaving_the_area_terminates_with_minus_five():
    sc = Scenario((30.0, 30.0), (1.0, 30.0), 1000.0, 1000.0, 5.0, 1.0, 0.0, 1)
    env = STEEnv("env1", scenario=sc)
    env.reset(seed=0)
    _, r, terminated, truncated, info = env.step(np.array([np.pi]))  # west, out of the area
    assert terminated and not truncated and r == -5.0
    assert info["failure"] == "out_of_bounds" and not info["success"]


def test_step_limit_truncates_rather_than_terminates():
    import dataclasses
    cfg = dataclasses.replace(CFG, max_steps=3)
    sc = Scenario((50.0, 50.0), (10.0, 10.0), 1000.0, 1000.0, 5.0, 1.0, 0.0, 1)
    env = STEEnv(cfg, scenario=sc)
    env.reset(seed=0)
    flags = [env.step(np.array([0.0]))[2:4] for _ in range(3)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_reward_terms_follow_eq_20_to_23():
    d = distance_term(np.array([[3.0, 4.0]]), np.array([[0.0, 0.0]]))
    assert d[0] == pytest.approx(-5.0)
    r = active_perception_reward(np.array([0.2]), np.array([10.0]), d, CFG.reward)
    assert r[0] == pytest.approx(0.2 - 0.5)
    r_small = active_perception_reward(np.array([0.2]), np.array([1e-6]), d, CFG.reward)
    assert r_small[0] == pytest.approx(0.2 - 5.0 / CFG.reward.trace_floor_m2)
    e = extrinsic_reward(np.array([0.1, 0.1, 0.1]), np.array([True, False, False]),
                         np.array([False, True, False]), CFG.reward)
    np.testing.assert_allclose(e, [10.0, -5.0, 0.1])


def test_outcome_classification():
    assert outcome(True, False, 0.1, 1.0) == (False, "out_of_bounds")
    assert outcome(False, True, 0.5, 1.0) == (True, None)
    assert outcome(False, True, 3.0, 1.0) == (False, "wrong_estimate")
    assert outcome(False, False, 3.0, 1.0) == (False, "timeout")


def test_batch_env_steps_in_lockstep_and_autoresets():
    env = BatchSTEEnv("env1", 4, seed=1)
    obs, info = env.reset()
    assert obs.shape == (4, 35)
    first = list(info["scenario"])
    west = np.full(4, np.pi)
    finished = 0
    for _ in range(40):
        obs, r, te, tr, info = env.step(west)
        assert obs.shape == (4, 35) and r.shape == (4,)
        if info["done_rows"].size:
            finished += info["done_rows"].size
            assert info["final_obs"].shape == (info["done_rows"].size, 35)
            for b in info["done_rows"]:
                assert env.steps[b] == 0 and env.scenarios[b] is not first[b]
    assert finished >= 4  # heading west leaves a 60 m area within 30 steps


def test_batch_of_one_matches_the_single_env():
    sc = Scenario((40.0, 20.0), (20.0, 30.0), 2000.0, 1000.0, 6.0, 2.0, 45.0, 5)
    single = STEEnv("env1", scenario=sc)
    o1, _ = single.reset(seed=3)
    batch = BatchSTEEnv("env1", 1, seed=3, autoreset=False)
    o2, _ = batch.reset(scenarios=[sc])
    np.testing.assert_allclose(o1, o2[0])
    for a in (0.3, 1.2, -2.0):
        s = single.step(np.array([a]))
        b = batch.step(np.array([a]))
        np.testing.assert_allclose(s[0], b[0][0])
        assert s[1] == pytest.approx(b[1][0])
