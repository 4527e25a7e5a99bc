"""bench/bench_decision.py: the decision-time benchmark writes what its figures depend on."""

import json
import subprocess
import sys

from tests.bench_scripts import ROOT


def test_the_decision_benchmark_records_both_policies_the_ratio_and_the_machine(tmp_path):
    out = tmp_path / "decision.json"
    run = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_decision.py"), "--model",
                          str(ROOT / "models" / "cig-sac-lab.onnx"), "--env", "lab", "--quick", "--json", str(out)],
                         capture_output=True, text=True, timeout=300, cwd=str(out.parent))
    assert run.returncode == 0, run.stderr
    res = json.loads(out.read_text())
    assert (res["beliefs"], res["repeats"]) == (2, 1)                # the quick sizes
    for key in ("learned_policy_ms", "learned_with_update_ms", "infotaxis_policy_ms", "infotaxis_with_update_ms"):
        assert res[key] > 0
    assert res["speedup_policy"] == res["infotaxis_policy_ms"] / res["learned_policy_ms"]
    assert res["machine"].startswith(("x86_64", "aarch64", "arm64")) and res["numpy"]
    assert isinstance(res["avx512f"], bool) and isinstance(res["avx2"], bool) and res["commit"]
    assert "infotaxis / learned" in run.stdout
