"""How many effective particles the filter's estimate rests on: the run-to-run spread of the posterior mean.

For fixed measurement sequences (infotaxis searches of env1 scenarios, recorded once), the filter is rerun R times
with different random streams. An ideal sampler of Np independent posterior draws has var(mean) = var(posterior)/Np;
the ratio var(posterior) / var(mean over runs) is the number of independent draws the estimate is worth
("effective particles"). Compared: this fieldste's filter (adaptive tempering, adaptive MH sweeps, proposal floor)
and the previous one (one sweep after each resampling, no tempering, no floor).

    python bench/bench_filter_quality.py --scenarios 6 --runs 24 --seed 0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.quick import parse_args  # noqa: E402
from fieldste.config import load_env_config  # noqa: E402
from fieldste.episode import next_position  # noqa: E402
from fieldste.evaluate import filter_rng  # noqa: E402
from fieldste.filter import ParticleFilter  # noqa: E402
from fieldste.policies import make_policy  # noqa: E402
from fieldste.scenarios import generate_scenarios  # noqa: E402
from fieldste.sensor import sample_measurement  # noqa: E402


def previous_filter(cfg):
    return dataclasses.replace(cfg, filter=dataclasses.replace(
        cfg.filter, tempering=False, mcmc_steps=1, mcmc_max_steps=1, mcmc_min_std_frac=0.0, min_distinct_frac=0.0))


def record(cfg, sc, seed, index, max_readings):
    """The readings of one infotaxis search (positions and values), cut at ``max_readings``."""
    policy = make_policy("infotaxis", cfg)
    pf = ParticleFilter.for_scenario(cfg, sc, filter_rng(seed, index))
    noise = np.random.default_rng(sc.seed)
    s = cfg.sensor
    pos = np.array(sc.start_xy_m, float)
    out = []
    for _ in range(max_readings):
        z = float(sample_measurement(sc.concentration(*pos), s.sigma_env, s.beta, noise, s.clip_at_zero))
        out.append((pos[0], pos[1], z))
        pf.update(pos[0], pos[1], z)
        if pf.converged:
            break
        pos = next_position(pos, policy.act(pf, pos), cfg.step_m)
        if not (0 <= pos[0] <= cfg.area_m[0] and 0 <= pos[1] <= cfg.area_m[1]):
            break
    return out


def effective_particles(cfg, sc, readings, runs, seed):
    means, variances = [], []
    t0 = time.perf_counter()
    for r in range(runs):
        pf = ParticleFilter.for_scenario(cfg, sc, np.random.default_rng([seed, 99, r]))
        for x, y, z in readings:
            est = pf.update(x, y, z)
        means.append(est.mean_xyq[:2])
        variances.append(np.diag(np.array(est.cov))[:2])
    ms = (time.perf_counter() - t0) * 1e3 / (runs * len(readings))
    means, variances = np.array(means), np.array(variances)
    return float(np.mean(variances.mean(0) / means.var(0, ddof=1))), ms


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="env1")
    ap.add_argument("--scenarios", type=int, default=6)
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--readings", type=int, default=40, help="readings per sequence (the search is cut there)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = parse_args(ap, argv, scenarios=2, runs=3, readings=5)
    cfg = load_env_config(a.env)
    rows = []
    for i, sc in enumerate(generate_scenarios(cfg, a.scenarios, a.seed)):
        readings = record(cfg, sc, a.seed, i, a.readings)
        new, new_ms = effective_particles(cfg, sc, readings, a.runs, a.seed)
        old, old_ms = effective_particles(previous_filter(cfg), sc, readings, a.runs, a.seed)
        rows.append({"scenario": i, "readings": len(readings), "effective_new": new, "effective_previous": old,
                     "ms_per_reading_new": new_ms, "ms_per_reading_previous": old_ms})
        print(f"scenario {i}: {len(readings)} readings, effective particles {new:.0f} (previous {old:.0f}), "
              f"{new_ms:.2f} ms/reading (previous {old_ms:.2f})", flush=True)
    med = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k not in ("scenario",)}
    print(f"median over {len(rows)} sequences of Np = {cfg.filter.n_particles}: effective particles "
          f"{med['effective_new']:.0f} (previous filter {med['effective_previous']:.0f}); "
          f"{med['ms_per_reading_new']:.2f} vs {med['ms_per_reading_previous']:.2f} ms per reading")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"args": vars(a), "rows": rows, "median": med}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
