"""bench/bench_oracle.py: vartaxis told the true source, the travel reference of the README (run on demand)."""

from __future__ import annotations

import json

import numpy as np

from fieldste.information import variance_reduction_from_probs
from tests.bench_scripts import load_bench


def _bench():
    return load_bench("bench_oracle")


def test_the_oracle_told_the_beliefs_own_prediction_scores_as_vartaxis():
    """With the belief's predictive P(b) in place of the truth's, the oracle's expected posterior tr Cov_xy is the
    prior's minus vartaxis's expected reduction, candidate by candidate."""
    rng = np.random.default_rng(0)
    c, n, m = 5, 300, 7
    p = rng.random((c, n, m))
    p /= p.sum(axis=-1, keepdims=True)
    logw = rng.normal(size=n)
    logw -= np.log(np.exp(logw).sum())
    xy = rng.uniform(0, 8, size=(n, 2))
    w = np.exp(logw)
    predictive = np.einsum("n,cnm->cm", w, p)
    prior = (w * (xy ** 2).sum(axis=1)).sum() - ((w[:, None] * xy).sum(axis=0) ** 2).sum()
    oracle = _bench().expected_posterior_variance(p, predictive, logw, xy)
    vartaxis = variance_reduction_from_probs(p[None], logw[None], xy[None])[0]
    np.testing.assert_allclose(oracle, prior - vartaxis, rtol=1e-9, atol=1e-12)


def test_a_reading_the_truth_makes_certain_leaves_the_variance_of_the_matching_particles():
    """Two clusters the reading tells apart: if the truth's reading is bin 0, the posterior keeps cluster 0 only."""
    xy = np.array([[0.0, 0.0], [0.2, 0.0], [5.0, 5.0], [5.0, 5.2]])
    p = np.array([[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]]])          # (C=1, Np=4, M=2)
    logw = np.log(np.full(4, 0.25))
    v = _bench().expected_posterior_variance(p, np.array([[1.0, 0.0]]), logw, xy)
    np.testing.assert_allclose(v, [0.01])                                      # var of {0, 0.2} in x


def test_the_oracle_writes_an_evaluation_json_that_compare_pairs(tmp_path):
    out = tmp_path / "oracle.json"
    assert _bench().main(["--env", "lab", "--episodes", "2", "--seed", "0", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert (d["env"], d["policy"], d["episodes"], d["seed"]) == ("lab", "oracle-vartaxis", 2, 0)
    assert [e["index"] for e in d["episodes_detail"]] == [0, 1]
