"""Bit-for-bit record of the belief features, to check that a change to the decision path changes no result.

    python bench/feature_bits.py save OUT.npz        # in each tree: python TREE/bench/feature_bits.py save ...
    python bench/feature_bits.py compare A.npz B.npz  # exit 1 and the names of the arrays that differ

``save`` computes, for 25 beliefs of each of env1, env2 and lab (bench_decision's beliefs, seed 3), the features at
B = 1 (a cold start, then two warm steps on the updated filter), a B = 16 batch (all rows, after a reset of two
rows, then an explicit subset of rows), the boundary guard on 17 headings, logsumexp on a batch with a -inf row and
the systematic subsample: the paths the robot, the evaluation and training take. The tree imported is the one the
script lies in (its bench/bench_decision.py puts that tree first on sys.path). ``save --quick``: one env, three
beliefs, for the tests.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_decision import beliefs  # noqa: E402  (puts this tree first on sys.path)

from fieldste.config import load_env_config  # noqa: E402
from fieldste.features import BeliefFeatures  # noqa: E402
from fieldste.filter import PlumeParams  # noqa: E402
from fieldste.information import subsample  # noqa: E402
from fieldste.numerics import logsumexp  # noqa: E402
from fieldste.onnx_policy import keep_inside  # noqa: E402

QUICK = {"envs": ("lab",), "n": 3}
"""The sizes of ``save --quick``: one env, three beliefs."""


def _rows(plume: PlumeParams, sl) -> PlumeParams:
    return PlumeParams(*[getattr(plume, f.name)[sl] for f in dataclasses.fields(PlumeParams)])


def record(envs=("env2", "lab", "env1"), n: int = 25, seed: int = 3) -> dict:
    out = {}
    for env in envs:
        cfg = load_env_config(env)
        bs = beliefs(cfg, n, seed)
        bf = BeliefFeatures(cfg, 1, np.random.default_rng(5))
        rows = []
        for i, (pf, pos, z) in enumerate(bs):
            bf.reset()
            xy = np.asarray(pos, float)[None]
            rows.append(bf(pf.state.theta, pf.state.logw, xy, pf.plume))
            f = copy.deepcopy(pf)
            f.update(pos[0], pos[1], z)
            rows += [bf(f.state.theta, f.state.logw, xy, f.plume) for _ in range(2)]
            out[f"{env}_guard_{i}"] = np.array([keep_inside(h, pos, cfg) for h in np.linspace(-4, 4, 17)])
        out[f"{env}_b1"] = np.concatenate(rows)
        k = min(16, n)
        th = np.concatenate([pf.state.theta for pf, _, _ in bs[:k]])
        lw = np.concatenate([pf.state.logw for pf, _, _ in bs[:k]])
        plume = PlumeParams(*[np.concatenate([getattr(pf.plume, f.name) for pf, _, _ in bs[:k]])
                              for f in dataclasses.fields(PlumeParams)])
        xy = np.array([p for _, p, _ in bs[:k]], float)
        bb = BeliefFeatures(cfg, k, [np.random.default_rng([5, j]) for j in range(k)])
        r = [bb(th, lw, xy, plume)]
        bb.reset(np.array([0, k - 1]))
        r.append(bb(th, lw, xy, plume))
        sub = slice(1, k - 1)
        r.append(bb(th[sub], lw[sub], xy[sub], _rows(plume, sub), rows=np.arange(k)[sub]))
        out[f"{env}_batch"] = np.concatenate(r)
        a = np.random.default_rng(1).normal(size=(4, 3, 50)) * 40
        a[1] = -np.inf
        with np.errstate(divide="ignore"):
            out[f"{env}_logsumexp"] = np.concatenate([logsumexp(a, 1, True).ravel(), logsumexp(a, 2).ravel()])
        s, s1 = subsample(th, lw, 500), subsample(th[:1], lw[:1], 500)
        out[f"{env}_subsample"] = np.concatenate([s[0].ravel(), s[1].ravel(), s1[0].ravel(), s1[1].ravel()])
    return out


def differing(a: dict, b: dict) -> list:
    """Names whose arrays are not bit for bit equal (or present in one record only)."""
    return sorted(k for k in set(a) | set(b)
                  if k not in a or k not in b or not np.array_equal(a[k], b[k], equal_nan=True))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    save = sub.add_parser("save")
    save.add_argument("out")
    save.add_argument("--quick", action="store_true", help="tiny sizes for a smoke test (lab only, 3 beliefs); "
                      "the record is comparable with another quick one only")
    cmp = sub.add_parser("compare")
    cmp.add_argument("a")
    cmp.add_argument("b")
    args = ap.parse_args(argv)
    if args.cmd == "save":
        rec = record(**QUICK) if args.quick else record()
        np.savez(args.out, **rec)
        print(f"{args.out}: {len(rec)} arrays from {sys.modules['fieldste'].__file__}")
        return 0
    a, b = (dict(np.load(p)) for p in (args.a, args.b))
    bad = differing(a, b)
    print(f"{len(set(a) | set(b))} arrays; differing: {', '.join(bad) if bad else 'none'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
