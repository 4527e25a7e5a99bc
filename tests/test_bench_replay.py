"""bench/replay_failures.py: a failed episode replayed in its evaluation chunk is the evaluation's episode."""

from __future__ import annotations

import json

import pytest

from fieldste.evaluate import evaluate, load_scenarios_for
from tests.bench_scripts import ROOT, load_bench

LAB_MODEL = ROOT / "models" / "cig-sac-lab.onnx"


@pytest.fixture(scope="module")
def short_lab_evaluation(tmp_path_factory):
    """The shipped lab model on 12 lab scenarios with a 12-step limit: most episodes time out."""
    pytest.importorskip("onnxruntime")
    summary = evaluate("lab", f"onnx:{LAB_MODEL}", load_scenarios_for("lab", 12, 0, None), seed=0, workers=1,
                       progress=False, max_steps=12)
    path = tmp_path_factory.mktemp("replay") / "eval.json"
    path.write_text(json.dumps(summary))
    return summary, path


def test_a_failure_replayed_in_its_chunk_repeats_the_evaluation(short_lab_evaluation):
    summary, _ = short_lab_evaluation
    bench = load_bench("replay_failures")
    fails = [e for e in summary["episodes_detail"] if not e["success"]]
    assert any(e["index"] % bench.CHUNK for e in fails), "the test needs a failure after a chunk's first episode"
    for e in fails:
        r = bench.replay(summary, e["index"], chunk=True)
        assert (r["steps"], r["success"], r["estimate_xyq"]) == (e["steps"], e["success"], e["estimate_xyq"])


def test_a_chunks_first_episode_replayed_alone_is_the_evaluations(short_lab_evaluation):
    summary, _ = short_lab_evaluation
    bench = load_bench("replay_failures")
    for e in summary["episodes_detail"][::bench.CHUNK]:
        r = bench.replay(summary, e["index"], chunk=False)
        assert (r["steps"], r["estimate_xyq"]) == (e["steps"], e["estimate_xyq"])


def test_the_script_reports_each_failure_and_the_count(short_lab_evaluation, capsys):
    summary, path = short_lab_evaluation
    assert load_bench("replay_failures").main([str(path), "--chunk"]) == 0
    out = capsys.readouterr().out.splitlines()
    n = sum(not e["success"] for e in summary["episodes_detail"])
    assert len(out) == n + 1 and out[-1].startswith(f"0 of {n} failures succeed replayed in their chunk")
