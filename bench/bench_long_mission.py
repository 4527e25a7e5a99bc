"""Worst-case decision time of a long mission: the filter update grows with the number of stored readings
(the full-posterior move re-evaluates the whole history), so the step limit bounds the worst case (run on demand).

    python bench/bench_long_mission.py [--envs lab env1 env2] [--n 1000] [--seeds 0 1 2] [--json FILE] [--quick]

For each env and seed, a stream of ``--n`` readings at random positions in the area (noisy readings of a drawn
scenario's plume: a wide posterior, the adversarial case for the move) goes through one ParticleFilter; every
update is timed, plus one infotaxis decision per step. Reports, per tenth of the stream, the worst update, and
the bound ``mission.config.DECISION_WORST_MS`` (a + b n) the mission config checks against
``failsafe.decision_budget_ms``: the bench says whether every measured worst case lies under it.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.quick import parse_args  # noqa: E402
from fieldste.config import load_env_config  # noqa: E402
from fieldste.policies import make_policy  # noqa: E402
from fieldste.scenarios import generate_scenarios  # noqa: E402
from fieldste.sensor import sample_measurement  # noqa: E402
from mission.config import DECISION_WORST_MS, worst_decision_ms  # noqa: E402
from mission.replay import filter_seed, make_filter  # noqa: E402


def stream(env_name: str, n: int, seed: int):
    env = load_env_config(env_name)
    sc = generate_scenarios(env, 1, seed)[0]
    plume = {"tau_s": sc.tau_s, "D_m2_s": sc.D_m2_s, "V_m_s": sc.V_m_s, "chi_deg": sc.chi_deg}
    pf = make_filter(env, plume, filter_seed(seed))
    policy = make_policy("infotaxis", env)
    rng = np.random.default_rng([seed, 99])
    upd, act = [], []
    for _ in range(n):
        x, y = rng.uniform(0, env.area_m[0]), rng.uniform(0, env.area_m[1])
        z = float(sample_measurement(sc.concentration(x, y), env.sensor.sigma_env, env.sensor.beta, rng,
                                     env.sensor.clip_at_zero))
        t0 = time.perf_counter()
        pf.update(x, y, z)
        t1 = time.perf_counter()
        policy.act(pf, (x, y))
        t2 = time.perf_counter()
        upd.append((t1 - t0) * 1e3)
        act.append((t2 - t1) * 1e3)
    return np.array(upd), np.array(act), env.max_steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["lab", "env1", "env2"])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--json", default=None)
    args = parse_args(ap, argv, envs=["lab"], n=20, seeds=[0])
    a, b = DECISION_WORST_MS
    out = {"machine": platform.machine(), "python": platform.python_version(), "n": args.n, "seeds": args.seeds,
           "bound_ms": {"a": a, "b_per_reading": b}, "envs": {}}
    print(f"bound: worst decision <= {a:g} + {b:g} x n ms (mission.config.DECISION_WORST_MS)")
    print("| env | readings | worst update (ms) | worst update + decision (ms) | bound (ms) |")
    print("|---|---|---|---|---|")
    all_under = True
    stream(args.envs[0], 2, args.seeds[0])     # untimed: the first decision loads the compiled kernels (numba's cache)
    for env_name in args.envs:
        rows = []
        upd = np.zeros((len(args.seeds), args.n))
        dec = np.zeros_like(upd)
        max_steps = None
        for i, seed in enumerate(args.seeds):
            u, p, max_steps = stream(env_name, args.n, seed)
            upd[i], dec[i] = u, u + p
        w = max(1, args.n // 10)
        for lo in range(0, args.n, w):
            hi = min(args.n, lo + w)
            worst_u, worst_d = float(upd[:, lo:hi].max()), float(dec[:, lo:hi].max())
            bound = worst_decision_ms(hi)
            all_under &= worst_d <= bound
            rows.append({"n_from": lo + 1, "n_to": hi, "worst_update_ms": worst_u, "worst_decision_ms": worst_d,
                         "bound_ms": bound})
            print(f"| {env_name} | {lo + 1}-{hi} | {worst_u:.1f} | {worst_d:.1f} | {bound:.0f} |")
        at_limit = dec[:, :max_steps + 1].max() if max_steps is not None else None
        out["envs"][env_name] = {"max_steps": max_steps, "windows": rows,
                                 "worst_decision_ms_up_to_max_steps": float(at_limit),
                                 "median_update_ms": float(np.median(upd)), "median_decision_ms": float(np.median(dec))}
        print(f"| {env_name} | up to its step limit {max_steps} + 1 | | {at_limit:.1f} | "
              f"{worst_decision_ms(max_steps + 1):.0f} |")
    out["all_under_bound"] = bool(all_under)
    print("every measured worst case is under the bound" if all_under else "A WORST CASE EXCEEDS THE BOUND")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0 if all_under else 1


if __name__ == "__main__":
    sys.exit(main())
