"""`fieldste evaluate` on Ray against local processes, on this machine (run on demand; issue 14).

    python bench/bench_ray.py [--env lab] [--episodes 60] [--seed 4] [--cpus 2] [--json bench/results/ray_lab.json]
        [--quick]

Runs the same evaluation three ways, each as its own `fieldste evaluate` process (so each pays its own start-up):
``--workers 1``, ``--workers CPUS`` and ``--ray ADDRESS`` on a local cluster of CPUS CPUs started here (loopback,
the same helper the tests use), and reports the wall time of each, the speed-ups, and whether the three JSON files
are the same timings aside. Run it on an otherwise idle machine: the figures are only as good as the machine's
quiet.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.quick import parse_args  # noqa: E402

TIMING_KEYS = ("decision_ms", "decision_ms_median", "wall_s")


def strip_timings(x):
    if isinstance(x, dict):
        return {k: strip_timings(v) for k, v in x.items() if k not in TIMING_KEYS}
    if isinstance(x, list):
        return [strip_timings(v) for v in x]
    return x


def run(args, env=None) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mission.cli", *args], check=True, cwd=str(ROOT), env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="lab")
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--cpus", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = parse_args(ap, None, episodes=5)
    from tests.test_ray import LocalCluster
    tmp = Path(tempfile.mkdtemp(prefix="bench-ray-"))
    base = ["evaluate", "--env", a.env, "--policy", "infotaxis", "--episodes", str(a.episodes), "--seed",
            str(a.seed), "--no-progress"]
    walls = {}
    walls["workers_1"] = run(base + ["--workers", "1", "--json", str(tmp / "w1.json")])
    walls[f"workers_{a.cpus}"] = run(base + ["--workers", str(a.cpus), "--json", str(tmp / "wn.json")])
    t0 = time.perf_counter()
    cluster = LocalCluster(cpus=a.cpus)
    walls["cluster_start"] = time.perf_counter() - t0
    try:
        walls["ray"] = run(base + ["--ray", cluster.address, "--json", str(tmp / "ray.json")], env=cluster.env)
    finally:
        cluster.close()
    docs = [strip_timings(json.loads((tmp / f).read_text())) for f in ("w1.json", "wn.json", "ray.json")]
    res = {"env": a.env, "episodes": a.episodes, "seed": a.seed, "cpus": a.cpus, "machine": platform.machine(),
           "cores": os.cpu_count(), "load_average_1min_at_end": os.getloadavg()[0], "wall_s": walls,
           "speedup_workers": walls["workers_1"] / walls[f"workers_{a.cpus}"],
           "speedup_ray": walls["workers_1"] / walls["ray"],
           "ray_vs_workers": walls[f"workers_{a.cpus}"] / walls["ray"],
           "same_json_timings_aside": docs[0] == docs[1] == docs[2]}
    print(f"{a.env}, {a.episodes} infotaxis episodes, seed {a.seed}, {a.cpus} CPUs; wall seconds per process")
    print("| run | wall (s) | speed-up vs --workers 1 |")
    print("|---|---|---|")
    for k in ("workers_1", f"workers_{a.cpus}", "ray"):
        print(f"| {k.replace('_', ' ')} | {walls[k]:.1f} | {walls['workers_1'] / walls[k]:.2f} x |")
    print(f"local cluster start-up (not in the ray row): {walls['cluster_start']:.1f} s; the same JSON timings "
          f"aside: {res['same_json_timings_aside']}; load average at the end {res['load_average_1min_at_end']:.2f}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
