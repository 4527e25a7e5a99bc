"""Infotaxis and entrotaxis through the policy interface a learned policy uses."""

import numpy as np
import pytest

from fieldste.config import load_env_config
from fieldste.evaluate import filter_rng, run_episode
from fieldste.filter import ParticleFilter
from fieldste.policies import InformationPolicy, Policy, make_policy
from fieldste.scenarios import Scenario, generate_scenarios

CFG = load_env_config("env1")


def test_policies_implement_the_protocol_and_unknown_names_fail():
    for name in ("infotaxis", "entrotaxis", "vartaxis"):
        assert isinstance(make_policy(name, CFG), Policy)
        assert make_policy(name, CFG).name == name
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        make_policy("nope", CFG)


def test_candidates_that_leave_the_area_are_excluded():
    sc = Scenario((30.0, 30.0), (0.5, 0.5), 1000.0, 1000.0, 5.0, 1.0, 0.0, 1)
    pf = ParticleFilter.for_scenario(CFG, sc, np.random.default_rng(0))
    pf.update(0.5, 0.5, 0.1)
    pol = InformationPolicy(CFG, n_headings=8)
    s = pol.scores(pf, (0.5, 0.5))
    assert np.isneginf(s[[3, 4, 5, 6]]).all() and np.isfinite(s[[0, 1, 2]]).all()
    h = pol.act(pf, (0.5, 0.5))
    assert h in pol.headings[[0, 1, 2, 7]]


@pytest.mark.parametrize("name", ["infotaxis", "entrotaxis", "vartaxis"])
def test_information_search_finds_the_source_on_fixed_seeds(name):
    pol = make_policy(name, CFG)
    results = [run_episode(CFG, sc, pol, filter_rng(0, i)) for i, sc in enumerate(generate_scenarios(CFG, 3, 11))]
    assert sum(r["success"] for r in results) >= 2
    for r in results:
        if r["success"]:
            assert r["error_m"] <= 1.0 and r["steps"] < CFG.max_steps
