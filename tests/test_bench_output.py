"""bench/bench_core.py prints its figures beside their targets (the figures themselves are not tested here)."""

from __future__ import annotations

from tests.bench_scripts import load_bench


def _bench():
    return load_bench("bench_core")


def _result(decision_ms: float, steps_per_s: float) -> dict:
    return {"env": "env1", "n_particles": 2000, "repeats": 30,
            "machine": {"python": "3.8.10", "numpy": "1.24.4", "cpu_count": 6, "processor": "aarch64"},
            "median_ms": {"likelihood_update": 0.08, "resample_move_t50": 1.7, "resample_move_t150": 3.4,
                          "resample_move_t300": 12.5, "belief_features_warm": 0.97, "mi_one_candidate": 0.76,
                          "infotaxis_decision_8_headings": decision_ms},
            "batched_env": {b: {"env_steps_per_s": steps_per_s, "ms_per_scenario_step": 1e3 / steps_per_s}
                            for b in ("1", "16", "64")}}


def test_table_shows_each_target_and_whether_it_is_met():
    bench = _bench()
    text = bench.format_table(_result(4.85, 1154.0))
    assert "| one infotaxis decision (8 headings)" in text and "| 4.85 ms" in text and "<= 10 ms" in text
    assert ">= 1,000 env-steps/s" in text and "1154 env-steps/s" in text and "NO" not in text
    slow = bench.format_table(_result(12.0, 800.0))
    assert slow.count("| NO ") == 2 and "<= 2 ms" in slow
    assert bench.verdicts(_result(12.0, 800.0)) == {"median_ms.infotaxis_decision_8_headings": False,
                                                    "batched_env.64.env_steps_per_s": False,
                                                    "batched_env.64.ms_per_scenario_step": True}
