"""The evaluation CLI: Table IV columns, JSON schema, reproducibility."""

import json

import pytest

from mission.cli import main

KEYS = {"env", "policy", "episodes", "seed", "success_rate", "mean_travel_distance_m", "mean_steps", "failures",
        "decision_ms", "episodes_detail"}


def _run(tmp_path, name, *extra):
    out = tmp_path / name
    assert main(["evaluate", "--env", "env1", "--policy", "infotaxis", "--episodes", "3", "--seed", "4",
                 "--json", str(out), "--no-progress", *extra]) == 0
    return json.loads(out.read_text())


def _strip_timing(d):
    d = dict(d)
    d.pop("decision_ms")
    d["episodes_detail"] = [{k: v for k, v in e.items() if k != "decision_ms_median"} for e in d["episodes_detail"]]
    return d


def test_json_has_the_documented_keys_and_table_is_printed(tmp_path, capsys):
    d = _run(tmp_path, "a.json")
    assert KEYS <= set(d)
    assert set(d["failures"]) == {"timeout", "out_of_bounds", "wrong_estimate"}
    assert set(d["decision_ms"]) == {"median", "p95"}
    assert 0.0 <= d["success_rate"] <= 1.0 and d["episodes"] == 3
    e = d["episodes_detail"][0]
    assert {"scenario", "success", "steps", "travel_m", "estimate_xyq", "error_m"} <= set(e)
    out = capsys.readouterr().out
    assert "SR (%)" in out and "MTD (m)" in out and "infotaxis (paper, Table IV)" in out


def test_same_seed_gives_the_same_json_with_any_number_of_workers(tmp_path):
    a = _run(tmp_path, "a.json")
    b = _run(tmp_path, "b.json", "--workers", "2")
    assert _strip_timing(a) == _strip_timing(b)


def test_a_scenario_file_replaces_the_seed_and_runs_whole(tmp_path):
    sc = tmp_path / "s.jsonl"
    assert main(["scenarios", "--env", "env1", "--n", "3", "--seed", "9", "--out", str(sc)]) == 0
    out = tmp_path / "c.json"
    assert main(["evaluate", "--env", "env1", "--scenarios", str(sc), "--json", str(out), "--no-progress"]) == 0
    d = json.loads(out.read_text())
    lines = [json.loads(x) for x in sc.read_text().splitlines()]
    assert d["episodes"] == 3 and [e["scenario"] for e in d["episodes_detail"]] == lines


def test_bad_scenario_file_is_a_clear_error(tmp_path, capsys):
    sc = tmp_path / "s.jsonl"
    sc.write_text('{"seed": 1}\n')
    assert main(["evaluate", "--env", "env1", "--scenarios", str(sc), "--no-progress"]) == 2
    assert "line 1: missing key" in capsys.readouterr().err


@pytest.mark.parametrize("parent_sigterm", ["default", "ignoring handler"])
def test_an_interrupted_evaluation_stops_its_workers_at_once(parent_sigterm):
    """Ctrl-C (or kill -INT) mid-run: the chunks a worker is computing or has queued are dropped with the workers,
    not computed first while the interrupted command waits (or outlives it); workers that inherited a SIGTERM
    handler that does not exit (through fork) are killed."""
    import signal
    import time
    from concurrent.futures import ProcessPoolExecutor

    from fieldste.evaluate import _stop_workers
    before = signal.getsignal(signal.SIGTERM)
    if parent_sigterm != "default":
        signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        pool = ProcessPoolExecutor(max_workers=2)
        futures = [pool.submit(time.sleep, 600) for _ in range(4)]
        while len(getattr(pool, "_processes", {})) < 2 or not any(f.running() for f in futures):
            time.sleep(0.05)
    finally:
        signal.signal(signal.SIGTERM, before)
    pids = list(pool._processes)
    manager = pool._executor_manager_thread
    _stop_workers(pool)
    assert len(pids) == 2 and not any(_running(pid) for pid in pids)
    # and the pool's own thread is over: left running, it races the interpreter's exit hook (a traceback after
    # the clean "interrupted" message, seen under load on Python 3.11)
    assert manager is not None and not manager.is_alive()


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (not gone, not a zombie), from /proc: the executor's own thread may reap
    a worker before this one does, so Process.is_alive() can read a dead worker as started."""
    import os
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except (ProcessLookupError, FileNotFoundError):
        return False


def test_failed_episodes_lists_each_failure_beside_what_the_other_policies_did_there():
    """`fieldste compare --failures`: every failed episode with its final belief (narrowed below 1 m or not), the
    scenario's start-to-source distance and release rate, and the other runs' steps or failure on it."""
    from fieldste.evaluate import LOCALISED_STD_M, failed_episodes, format_failures

    def ep(i, ok, steps, std, err, failure=None):
        return {"index": i, "success": ok, "steps": steps, "failure": failure, "std_xy_m": std, "error_m": err,
                "scenario": {"source_xy_m": [3.0, 4.0], "start_xy_m": [0.0, 0.0], "q_mg_s": 800.0 + i}}
    a = {"policy": "onnx:m.onnx", "env": "env2", "episodes_detail": [
        ep(0, True, 40, 0.05, 0.1), ep(1, False, 300, 0.12, 0.1, "timeout"), ep(2, False, 300, 20.0, 15.0, "timeout")]}
    b = {"policy": "infotaxis", "env": "env2", "episodes_detail": [
        ep(0, False, 300, 30.0, 9.0, "timeout"), ep(1, True, 95, 0.08, 0.1), ep(2, False, 12, 0.05, 6.0, "wrong")]}
    rows = failed_episodes([a, b])
    assert [(r["policy"], r["index"]) for r in rows] == [("onnx:m.onnx", 1), ("onnx:m.onnx", 2), ("infotaxis", 0),
                                                         ("infotaxis", 2)]
    stalled, lost = rows[0], rows[1]
    assert stalled["localised"] and not lost["localised"] and LOCALISED_STD_M == 1.0
    assert stalled["others"] == {"infotaxis": 95} and lost["others"] == {"infotaxis": "wrong"}
    assert stalled["start_to_source_m"] == 5.0 and stalled["q_mg_s"] == 801.0
    assert rows[3]["localised"]                          # a wrong estimate narrows the belief too: onto a wrong place
    text = format_failures(rows)
    assert "env2, onnx:m.onnx: 2 failed; 1 with the belief narrowed (final std < 1 m), 1 never narrowed" in text
    assert "| 1 | timeout | 300 | 0.12 | 0.10 | 5.0 | 801 | infotaxis: 95 |" in text
    assert format_failures([]) == "no failed episodes"
