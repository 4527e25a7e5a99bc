"""Speed of the science core, single-threaded, Np = 2000 (run on demand, not part of the tests).

    python bench/bench_core.py [--env env1] [--seed 0] [--repeats 30] [--json bench/results/core.json] [--quick]

Reports medians (ms) of: the likelihood update, resample + MCMC move with 50 / 150 / 300 stored measurements,
the belief features, the mutual information of one candidate, one infotaxis decision (8 headings), and the
batched environment's throughput (env-steps/s, reward and features included) at B = 1, 16, 64. All timings of one
run are taken in one process, so ratios between them are meaningful even on a shared machine.

It prints a table of every figure beside its target (:data:`TARGETS`: one infotaxis decision <= 10 ms, the batched
env >= 1,000 env-steps/s and <= 2 ms per scenario-step at B = 64) and whether it is met; ``--json FILE`` also
writes the raw figures, the targets and the verdicts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.quick import parse_args  # noqa: E402
from fieldste.config import load_env_config  # noqa: E402
from fieldste.env import BatchSTEEnv  # noqa: E402
from fieldste.features import BeliefFeatures  # noqa: E402
from fieldste.filter import ParticleFilter, predict, resample_move, update  # noqa: E402
from fieldste.information import mutual_information, subsample  # noqa: E402
from fieldste.policies import make_policy  # noqa: E402
from fieldste.scenarios import generate_scenarios  # noqa: E402
from fieldste.sensor import sample_measurement  # noqa: E402


def median_ms(fn, repeats: int, setup=None) -> float:
    times = []
    for _ in range(repeats):
        arg = setup() if setup else None
        t0 = time.perf_counter()
        fn(arg) if setup else fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def filter_after(cfg, sc, n_meas: int, seed: int) -> ParticleFilter:
    """A filter that has taken ``n_meas`` measurements along a random walk near the source."""
    rng = np.random.default_rng(seed)
    pf = ParticleFilter.for_scenario(cfg, sc, rng)
    pos = np.array(sc.start_xy_m)
    for _ in range(n_meas):
        z = sample_measurement(sc.concentration(*pos), cfg.sensor.sigma_env, cfg.sensor.beta, rng)
        pf.update(pos[0], pos[1], float(z))
        pos = np.clip(pos + rng.normal(0, 2.0, 2), 0, cfg.area_m[0])
    return pf


# name -> (what, unit, "max" or "min", target); the keys are paths into the JSON
TARGETS = {
    "median_ms.infotaxis_decision_8_headings": ("one infotaxis decision (8 headings)", "ms", "max", 10.0),
    "batched_env.64.env_steps_per_s": ("batched env, B = 64", "env-steps/s", "min", 1000.0),
    "batched_env.64.ms_per_scenario_step": ("batched env at B = 64, per scenario-step", "ms", "max", 2.0),
}


def _get(out: dict, path: str):
    v = out
    for k in path.split("."):
        v = v[k]
    return v


def verdicts(out: dict) -> dict:
    """``path -> True/False``: is each target of :data:`TARGETS` met?"""
    res = {}
    for path, (_, _, kind, target) in TARGETS.items():
        v = _get(out, path)
        res[path] = bool(v <= target) if kind == "max" else bool(v >= target)
    return res


def format_table(out: dict) -> str:
    """The results as a markdown table: what, median, target, met."""
    m = out["median_ms"]
    rows = [("likelihood update (one measurement)", f"{m['likelihood_update']:.3f} ms", "", ""),
            ("resample + MCMC move, 50 / 150 / 300 stored measurements",
             " / ".join(f"{m[f'resample_move_t{t}']:.2f}" for t in (50, 150, 300)) + " ms", "", ""),
            ("belief features (warm-started weighted EM)", f"{m['belief_features_warm']:.3f} ms", "", ""),
            ("mutual information, one candidate", f"{m['mi_one_candidate']:.3f} ms", "", "")]
    ok = verdicts(out)
    for path, (what, unit, kind, target) in TARGETS.items():
        v = _get(out, path)
        text = f"{v:.0f} {unit}" if unit == "env-steps/s" else f"{v:.3g} {unit}"
        rows.append((what, text, f"{'<=' if kind == 'max' else '>='} {target:,.0f} {unit}".replace(".0 ", " "),
                     "yes" if ok[path] else "NO"))
    thr = out["batched_env"]
    rows.append(("batched env, B = 1 / 16 / 64 (reward and features included)",
                 " / ".join(f"{thr[b]['env_steps_per_s']:.0f}" for b in ("1", "16", "64")) + " env-steps/s", "", ""))
    head = ("what", "median", "target", "met")
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(4)]
    lines = [f"fieldste core speed: env {out['env']}, Np = {out['n_particles']}, {out['repeats']} repeats, "
             f"single-threaded; Python {out['machine']['python']}, numpy {out['machine']['numpy']}, "
             f"{out['machine']['cpu_count']} CPUs ({out['machine']['processor']})",
             "| " + " | ".join(h.ljust(w) for h, w in zip(head, widths)) + " |",
             "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    lines += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="env1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--env-steps", type=int, default=640, help="env-steps per batch-size measurement")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the raw figures, targets and verdicts")
    args = parse_args(ap, argv, repeats=2, env_steps=8)
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    except ImportError:  # the robot's runtime set has no threadpoolctl: say so, BLAS may use several threads
        print("note: threadpoolctl is not installed; BLAS may use several threads", file=sys.stderr)

    cfg = load_env_config(args.env)
    sc = generate_scenarios(cfg, 1, args.seed)[0]
    out = {"env": args.env, "seed": args.seed, "n_particles": cfg.filter.n_particles, "repeats": args.repeats,
           "machine": {"python": platform.python_version(), "numpy": np.__version__, "cpu_count": os.cpu_count(),
                       "processor": platform.processor() or platform.machine()},
           "median_ms": {}}
    res = out["median_ms"]

    pf = filter_after(cfg, sc, 20, args.seed)
    xy = np.array([[30.0, 30.0]])
    z = np.array([1.0])

    def do_update():
        st = pf.state
        update(st, xy, z, pf.plume, cfg.sensor)
        st.n_meas[0] -= 1  # keep the history length fixed across repeats
    res["likelihood_update"] = median_ms(do_update, args.repeats)

    for t in (50, 150, 300):
        pft = filter_after(cfg, sc, t, args.seed)
        saved = (pft.state.theta.copy(), pft.state.logw.copy(), pft.state.loglik.copy())

        def setup(pft=pft, saved=saved):
            pft.state.theta[:], pft.state.loglik[:] = saved[0], saved[2]
            pft.state.logw[:] = np.log(np.r_[np.full(10, 0.1), np.full(pft.state.n_particles - 10, 1e-300)])
        res[f"resample_move_t{t}"] = median_ms(lambda _, pft=pft: resample_move(pft.state, pft.plume, cfg, pft.rng),
                                               args.repeats, setup)

    pf50 = filter_after(cfg, sc, 50, args.seed)
    feats = BeliefFeatures(cfg, 1, np.random.default_rng(0))
    feats(pf50.state.theta, pf50.state.logw, xy, pf50.plume)
    res["belief_features_warm"] = median_ms(lambda: feats(pf50.state.theta, pf50.state.logw, xy, pf50.plume),
                                            args.repeats)

    def mi_one():
        th, lw = subsample(pf50.state.theta, pf50.state.logw, cfg.info.n_particles)
        c = predict(th, np.array([[[32.0, 30.0]]]), pf50.plume)
        return mutual_information(c, lw, cfg.sensor, cfg.info)
    res["mi_one_candidate"] = median_ms(mi_one, args.repeats)

    pol = make_policy("infotaxis", cfg)
    res["infotaxis_decision_8_headings"] = median_ms(lambda: pol.act(pf50, (30.0, 30.0)), args.repeats)

    thr = {}
    for b in (1, 16, 64):
        env = BatchSTEEnv(cfg, b, seed=args.seed)
        env.reset()
        rng = np.random.default_rng(args.seed)
        # a search-like driver: head roughly toward the current estimate, with noise
        for _ in range(3):
            env.step(rng.uniform(-np.pi, np.pi, b))
        n_batches = max(3, args.env_steps // b)
        per = []
        for _ in range(n_batches):
            a = np.arctan2(env.mean[:, 1] - env.pos[:, 1], env.mean[:, 0] - env.pos[:, 0]) + rng.normal(0, 0.7, b)
            t0 = time.perf_counter()
            env.step(a)
            per.append(time.perf_counter() - t0)
        med = statistics.median(per)
        thr[str(b)] = {"env_steps_per_s": b / med, "ms_per_scenario_step": med / b * 1e3,
                       "mean_env_steps_per_s": b * len(per) / sum(per)}
    out["batched_env"] = thr
    out["targets"] = {p: {"what": w, "unit": u, "kind": k, "target": t} for p, (w, u, k, t) in TARGETS.items()}
    out["met"] = verdicts(out)

    print(format_table(out))
    text = json.dumps(out, indent=1)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
