"""Replay every failed episode of an evaluation, each alone, and say which still fail (on demand).

    python bench/replay_failures.py results/eval_env2_cig-sac_1000_seed0.json

``fieldste evaluate`` makes one policy per chunk of 5 episodes, and a learned policy's GMM fit draws its k-means++
seeding from that policy's Generator (docs/conventions.md, "Feature seeding, and replaying one episode"). Here each
failure gets a fresh policy, so its seeding starts at the Generator's first draw: an episode that fails again is a
failure of the scenario, one that now succeeds failed on the draw. ``--chunk`` replays episodes 5*(i // 5) to i with
one policy instead, which is the evaluation itself (its steps and outcome match the JSON's).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fieldste.config import load_env_config  # noqa: E402
from fieldste.evaluate import filter_rng, run_episode, with_max_steps  # noqa: E402
from fieldste.policies import make_policy  # noqa: E402
from fieldste.scenarios import Scenario  # noqa: E402

CHUNK = 5   # fieldste.evaluate.evaluate's default chunk


def replay(result: dict, index: int, chunk: bool) -> dict:
    cfg = with_max_steps(load_env_config(result["env"]), result.get("max_steps"))
    detail = result["episodes_detail"]
    policy = make_policy(result["policy"], cfg)
    r = {}
    for j in range(index - index % CHUNK if chunk else index, index + 1):
        r = run_episode(cfg, Scenario.from_mapping(detail[j]["scenario"]), policy, filter_rng(result["seed"], j))
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result", help="an `fieldste evaluate --json` file")
    ap.add_argument("--chunk", action="store_true", help="replay each failure inside its evaluation chunk")
    args = ap.parse_args(argv)
    result = json.loads(Path(args.result).read_text())
    fails = [e for e in result["episodes_detail"] if not e["success"]]
    again = 0
    for e in fails:
        r = replay(result, e["index"], args.chunk)
        again += not r["success"]
        print(f"episode {e['index']:4d}: evaluation {e['failure']} after {e['steps']} steps; replayed "
              f"{'in its chunk' if args.chunk else 'alone'}: {r['failure'] or 'success'} after {r['steps']} steps, "
              f"std {r['std_xy_m']:.2f} m", flush=True)
    how = "in their chunk" if args.chunk else "alone"
    print(f"{len(fails) - again} of {len(fails)} failures succeed replayed {how} "
          f"({result['policy']}, {result['env']}, seed {result['seed']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
