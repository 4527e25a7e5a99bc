"""bench/travel_excess.py: steps beyond the straight line, on the scenarios every evaluation solves."""

import json

import pytest

from tests.bench_scripts import load_bench


def _eval(policy, steps, success):
    eps = [{"index": i, "success": ok, "steps": n,
            "scenario": {"start_xy_m": [0.0, 0.0], "source_xy_m": [6.0, 8.0] if i == 0 else [0.0, 4.0]}}
           for i, (n, ok) in enumerate(zip(steps, success))]
    return {"env": "lab", "seed": 3, "policy": policy, "step_m": 2.0, "episodes_detail": eps}


def test_only_scenarios_all_solve_count_and_the_excess_is_over_the_straight_line(tmp_path, capsys):
    te = load_bench("travel_excess")
    a = _eval("a", [9, 4, 7], [True, True, False])     # lines: 5 steps (10 m) and 2 steps (4 m)
    b = _eval("b", [11, 2, 3], [True, True, True])
    r = te.excess({"a": a, "b": b})
    assert r["solved_by_all"] == 2 and r["straight_line_steps"] == pytest.approx(3.5)
    assert r["runs"]["a"] == pytest.approx({"mean_steps": 6.5, "excess_steps": 3.0})
    assert r["runs"]["b"] == pytest.approx({"mean_steps": 6.5, "excess_steps": 3.0})
    for name, d in (("a.json", a), ("b.json", b)):
        (tmp_path / name).write_text(json.dumps(d))
    assert te.main([str(tmp_path / "a.json"), str(tmp_path / "b.json")]) == 0
    assert "2 scenarios solved by all" in capsys.readouterr().out


def test_evaluations_of_different_seeds_are_refused():
    te = load_bench("travel_excess")
    other = dict(_eval("b", [1, 1, 1], [True] * 3), seed=4)
    with pytest.raises(SystemExit, match="different envs or seeds"):
        te.excess({"a": _eval("a", [1, 1, 1], [True] * 3), "b": other})


def test_evaluations_of_the_same_seed_but_other_scenarios_are_refused():
    te = load_bench("travel_excess")
    other = _eval("b", [1, 1, 1], [True] * 3)
    other["episodes_detail"][2]["scenario"] = {"start_xy_m": [1.0, 0.0], "source_xy_m": [0.0, 4.0]}
    with pytest.raises(SystemExit, match="not the same scenarios .first differing index 2"):
        te.excess({"a": _eval("a", [1, 1, 1], [True] * 3), "b": other})
    with pytest.raises(SystemExit, match="not the same scenarios"):   # a file with fewer episodes
        te.excess({"a": _eval("a", [1, 1, 1], [True] * 3), "b": _eval("b", [1, 1], [True] * 2)})
