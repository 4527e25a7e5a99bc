"""Throughput of the batched environment (MI reward and features on), with a random and an in-plume policy.

The in-plume policy heads toward the true source +-30 deg, so its episodes resample, temper and move the filter as
a good searcher's do; the random policy mostly wanders outside the plume. One thread; medians of ``--repeats``
timed blocks of ``--steps`` batched steps each.

    python bench/bench_env.py --batch 16 64 --particles 2000 --json bench/results/env_env1_seed0.json
    python bench/bench_env.py --batch 64 --particles 2000 --kernels numpy numba \
        --json bench/results/env_env1_B64_np2000_kernels.json      # the numpy path and the numba kernels, one run
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.quick import parse_args  # noqa: E402
from fieldste import kernels  # noqa: E402
from fieldste.config import load_env_config  # noqa: E402
from fieldste.env import BatchSTEEnv  # noqa: E402


def headings(env: BatchSTEEnv, kind: str, rng: np.random.Generator) -> np.ndarray:
    if kind == "random":
        return rng.uniform(-np.pi, np.pi, env.batch)
    d = env.source - env.pos
    return np.arctan2(d[:, 1], d[:, 0]) + rng.uniform(-np.pi / 6, np.pi / 6, env.batch)


def measure(cfg, batch: int, kind: str, steps: int, repeats: int, seed: int):
    env = BatchSTEEnv(cfg, batch, seed=seed)
    env.reset()
    rng = np.random.default_rng(seed)
    for _ in range(10):
        env.step(headings(env, kind, rng))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(headings(env, kind, rng))
        rates.append(steps * batch / (time.perf_counter() - t0))
    return float(np.median(rates))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="env1")
    ap.add_argument("--batch", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--particles", type=int, nargs="+", default=[2000])
    ap.add_argument("--policy", nargs="+", default=["random", "in-plume"], choices=["random", "in-plume"])
    ap.add_argument("--steps", type=int, default=20, help="batched steps per timed block")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kernels", nargs="+", default=[kernels.backend()], choices=["numpy", "numba"],
                    help="paths to time, one after the other (fieldste/kernels.py; default: the active one)")
    ap.add_argument("--json", default=None)
    a = parse_args(ap, argv, batch=[2], particles=[200], steps=2, repeats=1)
    base = load_env_config(a.env)
    rows = []
    print(f"{'Np':>6} {'B':>4} {'policy':>9} {'kernels':>8} {'env-steps/s':>12}   (goal >= 2,000 random, >= 1,000 "
          "in-plume at Np 2000, B 64, MI + features)")
    for n in a.particles:
        cfg = dataclasses.replace(base, filter=dataclasses.replace(base.filter, n_particles=n))
        for b in a.batch:
            for kind in a.policy:
                for backend in a.kernels:
                    with kernels.using(backend):
                        r = measure(cfg, b, kind, a.steps, a.repeats, a.seed)
                    rows.append({"n_particles": n, "batch": b, "policy": kind, "kernels": backend,
                                 "env_steps_per_s": r})
                    print(f"{n:>6} {b:>4} {kind:>9} {backend:>8} {r:>12.0f}", flush=True)
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"args": vars(a), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
