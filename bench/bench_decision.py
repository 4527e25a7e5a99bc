"""Decision time of a learned policy against infotaxis on the same beliefs, one core (run on demand).

    python bench/bench_decision.py --model models/cig-sac-lab.onnx [--env lab] [--seed 0] [--beliefs 30]
        [--repeats 20] [--json bench/results/decision_lab_seed0.json] [--quick]

A decision is what the robot computes between a reading and the next heading. Two figures per policy, medians in
ms over ``--beliefs`` filters (each after 1-60 readings of a random scenario of the seed) x ``--repeats``:
``policy`` = the policy alone (an ONNX policy: belief features + ONNX + boundary guard; infotaxis: its 8
candidates' mutual information) and ``with_update`` = the filter's update with the reading plus the policy (what
``fieldste evaluate`` reports as ``decision_ms``). Each timed decision follows an untimed one on the belief before
the reading, as in a mission, where the mixture of the features warm-starts from the previous step. BLAS and
onnxruntime run on one thread; both policies are timed in the same process, interleaved, so their ratio holds on a
shared machine. Targets (issue 8): the learned
policy <= 2 ms median and >= 5 x faster than infotaxis.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.quick import parse_args  # noqa: E402
from fieldste import kernels  # noqa: E402
from fieldste.config import load_env_config  # noqa: E402
from fieldste.filter import ParticleFilter  # noqa: E402
from fieldste.policies import make_policy  # noqa: E402
from fieldste.provenance import git_commit  # noqa: E402
from fieldste.scenarios import generate_scenarios  # noqa: E402
from fieldste.sensor import measure  # noqa: E402

TARGET_MS = 2.0
TARGET_SPEEDUP = 5.0


def beliefs(cfg, n: int, seed: int):
    """``n`` (filter, position, next reading) triples: filters after 1-60 readings along random walks."""
    rng = np.random.default_rng(seed)
    out = []
    for i, sc in enumerate(generate_scenarios(cfg, n, seed)):
        pf = ParticleFilter.for_scenario(cfg, sc, np.random.default_rng([seed, i]))
        noise = np.random.default_rng(sc.seed)
        pos = np.array(sc.start_xy_m, float)
        for _ in range(int(rng.integers(1, 61))):
            pf.update(pos[0], pos[1], float(measure(sc.concentration(*pos), cfg.sensor, noise)))
            step = cfg.step_m * np.array([np.cos(h := rng.uniform(0, 2 * np.pi)), np.sin(h)])
            pos = np.clip(pos + step, 0.0, np.asarray(cfg.area_m, float))
        out.append((pf, pos, float(measure(sc.concentration(*pos), cfg.sensor, noise))))
    return out


def machine() -> dict:
    """What the figures depend on: the CPU, its vector units as NumPy uses them (exp and log run several times
    faster with AVX-512), NumPy's version and the commit."""
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else \
        platform.processor()
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats
    except ImportError:                                      # NumPy < 2
        feats = {}
    commit = git_commit(Path(__file__).resolve().parents[1], short=True)
    return {"machine": f"{platform.machine()} {cpu or ''}".strip(), "numpy": np.__version__,
            "avx2": bool(feats.get("AVX2")), "avx512f": bool(feats.get("AVX512F")), "commit": commit}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="an ONNX policy (fieldste export)")
    ap.add_argument("--env", default="lab")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--beliefs", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--json", default=None)
    a = parse_args(ap, None, beliefs=2, repeats=1)
    from threadpoolctl import threadpool_limits
    threadpool_limits(1)
    cfg = load_env_config(a.env)
    learned = make_policy(f"onnx:{a.model}", cfg)
    info = make_policy("infotaxis", cfg)
    times = {("learned", "policy"): [], ("learned", "with_update"): [], ("infotaxis", "policy"): [],
             ("infotaxis", "with_update"): []}
    for pf, pos, z in beliefs(cfg, a.beliefs, a.seed):
        for _ in range(a.repeats):
            for name, pol in (("learned", learned), ("infotaxis", info)):
                pol.reset()
                pol.act(pf, pos)               # the previous decision (untimed): a mission's features warm-start
                f = copy.deepcopy(pf)          # the update changes the filter: each timing starts from the same one
                t0 = time.perf_counter()
                f.update(pos[0], pos[1], z)
                t1 = time.perf_counter()
                pol.act(f, pos)
                t2 = time.perf_counter()
                times[(name, "policy")].append((t2 - t1) * 1e3)
                times[(name, "with_update")].append((t2 - t0) * 1e3)
    med = {f"{n}_{k}_ms": statistics.median(v) for (n, k), v in times.items()}
    res = {"env": a.env, "model": a.model, "seed": a.seed, "beliefs": a.beliefs, "repeats": a.repeats,
           **machine(), "kernels": kernels.backend(), **med,
           "speedup_policy": med["infotaxis_policy_ms"] / med["learned_policy_ms"],
           "speedup_with_update": med["infotaxis_with_update_ms"] / med["learned_with_update_ms"]}
    res["meets_2ms"] = med["learned_policy_ms"] <= TARGET_MS
    res["meets_5x"] = res["speedup_policy"] >= TARGET_SPEEDUP
    print(f"{a.env}, {a.beliefs} beliefs x {a.repeats}, seed {a.seed}, one thread, {kernels.backend()} kernels "
          "(FIELDSTE_KERNELS); medians in ms")
    print("| policy | policy alone | filter update + policy |")
    print("|---|---|---|")
    print(f"| {Path(a.model).name} | {med['learned_policy_ms']:.3f} | {med['learned_with_update_ms']:.3f} |")
    print(f"| infotaxis | {med['infotaxis_policy_ms']:.3f} | {med['infotaxis_with_update_ms']:.3f} |")
    print(f"| infotaxis / learned | {res['speedup_policy']:.1f} x | {res['speedup_with_update']:.1f} x |")
    print(f"targets: <= {TARGET_MS} ms: {'met' if res['meets_2ms'] else 'NOT met'}; >= {TARGET_SPEEDUP} x "
          f"faster: {'met' if res['meets_5x'] else 'NOT met'}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
