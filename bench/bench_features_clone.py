"""How much of infotaxis's choice the belief features carry (run on demand, not part of the tests).

    python bench/bench_features_clone.py --env lab --steps 2000 --seed 0 [--json bench/results/clone_lab.json] [--quick]

Runs infotaxis (8 headings) on ``--steps`` steps of B = 16 scenarios of the batched env with the look-ahead
features on (layout 3; its first 37 floats are layout 2), recording each decision's observation and infotaxis's
heading index. Then, for each input set, an MLP of the actor's size (256/64, ReLU, Adam 1e-3, 40 epochs, minibatch
256, cross-entropy over the 8 headings; torch seeded) is fitted on the decisions of 4 in 5 episodes and tested on
the fifth (episode id % 5 == 0). Reported per input set: held-out accuracy (infotaxis's heading exactly) and the
mean ratio of the chosen heading's eq. 19 score to the best one's. Also: how often the argmax of the look-ahead
information term alone is infotaxis's heading. docs/conventions.md ("Belief features") quotes its figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from bench.quick import parse_args  # noqa: E402
from fieldste.config import load_env_config  # noqa: E402
from fieldste.env import BatchSTEEnv  # noqa: E402
from fieldste.features import LOOKAHEAD_HEADINGS, feature_size, with_lookahead  # noqa: E402
from fieldste.learn.collector import row_filter  # noqa: E402
from fieldste.policies import make_policy  # noqa: E402

B = 16


def collect(env_name: str, steps: int, seed: int):
    """Infotaxis's decisions: observations (layout 3), its scores (8) and heading index, episode ids."""
    cfg = with_lookahead(load_env_config(env_name), True)
    env = BatchSTEEnv(cfg, batch_size=B, seed=seed, autoreset=True, reward="sparse")
    obs, _ = env.reset()
    info = make_policy("infotaxis", cfg)
    assert len(info.headings) == LOOKAHEAD_HEADINGS
    rows = {"obs": [], "scores": [], "act": [], "ep": []}
    ep, nxt, successes = np.arange(B), B, []
    for _ in range(steps):
        sc, h = np.zeros((B, LOOKAHEAD_HEADINGS)), np.zeros(B)
        for i in range(B):
            h[i] = info.act(row_filter(env, i), env.pos[i])
            sc[i] = info.last_scores
        rows["obs"].append(obs.copy())
        rows["scores"].append(sc)
        rows["act"].append(np.argmax(sc, axis=1))
        rows["ep"].append(ep.copy())
        obs, _r, _term, _trunc, inf = env.step(h)
        for b in inf["done_rows"]:
            successes.append(bool(inf["final_success"][b]))
            ep[b], nxt = nxt, nxt + 1
    return {k: np.concatenate(v) for k, v in rows.items()}, successes


def fit(x: np.ndarray, act: np.ndarray, scores: np.ndarray, test: np.ndarray, seed: int):
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    xt, yt = torch.tensor(x, dtype=torch.float32), torch.tensor(act)
    n = LOOKAHEAD_HEADINGS
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 64),
                              torch.nn.ReLU(), torch.nn.Linear(64, n))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    train = np.nonzero(~test)[0]
    for _ in range(40):
        perm = train[torch.randperm(len(train), generator=g).numpy()]
        for i in range(0, len(perm), 256):
            b = perm[i:i + 256]
            loss = torch.nn.functional.cross_entropy(net(xt[b]), yt[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        pred = net(xt).argmax(1).numpy()
    s = np.where(np.isfinite(scores), scores, 0.0)
    ratio = s[np.arange(len(s)), pred] / np.maximum(s.max(axis=1), 1e-12)
    return {"train_accuracy": float(np.mean(pred[~test] == act[~test])),
            "test_accuracy": float(np.mean(pred[test] == act[test])), "test_score_ratio": float(np.mean(ratio[test]))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="lab")
    ap.add_argument("--steps", type=int, default=2000, help="batch steps of 16 scenarios")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = parse_args(ap, argv, steps=6)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    d, successes = collect(a.env, a.steps, a.seed)
    k = load_env_config(a.env).features.n_components
    f2 = feature_size(k)
    info_term = d["obs"][:, f2 + LOOKAHEAD_HEADINGS:]
    test = d["ep"] % 5 == 0
    sets = {"layout 2 (37 floats)": d["obs"][:, :f2],
            "layout 2 + information terms": np.concatenate([d["obs"][:, :f2], info_term], axis=1),
            "layout 3 (53 floats)": d["obs"]}
    out = {"env": a.env, "steps": a.steps, "seed": a.seed, "decisions": int(len(d["act"])),
           "episodes_finished": len(successes), "infotaxis_success": float(np.mean(successes)) if successes else None,
           "information_term_argmax_is_infotaxis": float(np.mean(np.argmax(info_term, axis=1) == d["act"])),
           "fits": {}}
    for name, x in sets.items():
        out["fits"][name] = fit(x, d["act"], d["scores"], test, a.seed)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(f"{a.env}: {out['decisions']} infotaxis decisions ({out['episodes_finished']} episodes ended), seed {a.seed}")
    print(f"argmax of the look-ahead information term = infotaxis's heading: "
          f"{100 * out['information_term_argmax_is_infotaxis']:.1f} %")
    for name, r in out["fits"].items():
        print(f"{name:32s} held-out accuracy {100 * r['test_accuracy']:.1f} % "
              f"(train {100 * r['train_accuracy']:.1f} %), score ratio {r['test_score_ratio']:.3f}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
