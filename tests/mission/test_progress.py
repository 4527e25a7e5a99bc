"""What a run prints and leaves behind (issue 39, items 2, 7 and 8): the step lines, the SETTLE countdown on the
mission clock, the end sentence of demo and mission alike, the demo without matplotlib, the resume hint that
names every flag, a log another process is writing, and argument errors that name their option."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fieldste.config import to_dict
from mission import exits
from mission.cli import main
from mission.config import load_mission_config
from mission.demo import CONFIG_NAME, resume_command, run_demo
from mission.log import LOG_NAME, LogBusy, MissionLog, log_busy, read_log
from mission.progress import ERASE, LINE_WIDTH, ProgressPrinter, end_line, figure_skipped, step_line
from tests.mission.test_launch import _spawn, _wait_for_line

ROOT = Path(__file__).resolve().parents[2]

BLOCK_MATPLOTLIB = """
import sys, importlib.abc
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("matplotlib is hidden for this test (the robot's install: no plot extra)")
sys.meta_path.insert(0, Block())
"""


@pytest.fixture(scope="module")
def demo0(tmp_path_factory):
    """`fieldste demo` on seed 0, its printed lines and its run folder."""
    out = tmp_path_factory.mktemp("progress") / "demo0"
    buf = io.StringIO()
    result, folder = run_demo(out=str(out), stream=buf)
    return result, folder, buf.getvalue().splitlines()


# ------------------------------------------------------------------------------------------------ step lines


def test_the_demo_keeps_the_readme_figures(demo0):
    result, _, lines = demo0
    assert (result.reason, result.steps, round(result.error_m, 2), round(result.travel_m, 2)) == \
        ("converged", 45, 0.15, 21.34)
    assert lines[-2].startswith("end: converged after 45 steps; ") and "error to the true source 0.15 m" in lines[-2]


def test_step_lines_fit_100_columns_and_the_converging_update_has_its_own(demo0):
    result, _, lines = demo0
    steps = [ln for ln in lines if ln.startswith("step ")]
    assert len(steps) == 45 and max(len(ln) for ln in steps) <= 100 == LINE_WIDTH
    final = [ln for ln in lines if ln.startswith("converged ")]
    assert len(final) == 1 and len(final[0]) <= 100
    assert lines.index(final[0]) == lines.index(steps[-1]) + 1           # right after the last move's line
    ex, ey, q = result.estimate_xyq
    assert f"est ({ex:.2f}, {ey:.2f}) q {q:4.0f} mg/s  std {result.std_xy_m:.2f} m" in final[0]


def test_a_step_line_at_the_largest_set_up_still_fits_100_columns():
    worst = {"step": 300, "max_steps": 300, "t_s": 9999.0, "x_m": 59.99, "y_m": 59.99, "z_mg_m3": 9999.9,
             "estimate_xyq": (59.99, 59.99, 9999.0), "std_xy_m": 59.99}
    line = step_line(f"step {300:3d}/300", worst)
    assert len(line) <= 100, line
    assert line.startswith("step 300/300  t 9999 s  (59.99, 59.99)  z 9999.9 mg/m^3  est (59.99, 59.99) q 9999 mg/s")
    small = dict(worst, estimate_xyq=(1.0, 2.0, 3.456))                    # a small rate keeps its decimals
    assert "q 3.46 mg/s" in step_line("step   1/300", small)


def test_the_step_limit_update_is_labelled_as_such():
    buf = io.StringIO()
    d = {"step": 2, "max_steps": 2, "t_s": 30.0, "x_m": 1.0, "y_m": 2.0, "z_mg_m3": 3.0,
         "estimate_xyq": (4.0, 5.0, 60.0), "std_xy_m": 1.5}
    pr = ProgressPrinter(buf)
    pr("update", dict(d, converged=False, final=False))
    assert buf.getvalue() == ""                                      # an update with a move after it: the step line
    pr("update", dict(d, converged=False, final=True))
    assert buf.getvalue().startswith("step limit    t   30 s  (1.00, 2.00)")


# ------------------------------------------------------------------------------------------------ SETTLE


def test_settle_counts_down_one_line_per_10_s_of_the_simulated_clock(demo0):
    _, _, lines = demo0
    settle = [ln for ln in lines if " settle: " in ln]
    times = [float(re.match(r"t +([\d.]+) s", ln).group(1)) for ln in settle]
    left = [int(re.search(r"settle: +(\d+) s left of 240 s", ln).group(1)) for ln in settle]
    assert len(settle) == 24                                         # 240 s: one line per 10 s
    assert [t // 10 for t in times] == list(range(24)) and times[1:] == [10.0 * i for i in range(1, 24)]
    assert left[1:] == [240 - 10 * i for i in range(1, 24)] and left[0] == 240 - times[0]
    assert all("background" in ln and "ppm from" in ln for ln in settle)
    first, last = lines.index(settle[0]), lines.index(settle[-1])
    assert "phase SETTLE [start]" in lines[first - 1] and "phase SENSE [settled]" in lines[last + 1]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_countdown_is_one_live_line_that_gives_way_to_the_next():
    tty = _Tty()
    pr = ProgressPrinter(tty)
    for s in range(0, 30, 2):
        pr("settle", {"t_s": float(s), "left_s": 240.0 - s, "settle_s": 240.0, "samples": s // 2,
                      "background_ppm": 410.0 if s else None})
    text = tty.getvalue()
    assert "\n" not in text and text.count(ERASE) == 15                  # rewritten in place, every second given
    assert text.endswith(ERASE + "t    28.0 s  settle: 212 s left of 240 s; background 410.0 ppm from 14 readings")
    pr("phase", {"phase": "SENSE", "event": "settled", "t_s": 240.0})
    assert tty.getvalue()[len(text):] == ERASE + "t   240.0 s  phase SENSE [settled]\n"


def test_a_fixed_background_is_said_to_be_fixed():
    buf = io.StringIO()
    ProgressPrinter(buf)("settle", {"t_s": 0.0, "left_s": 5.0, "settle_s": 5.0, "samples": 0,
                                    "background_ppm": 420.0})
    assert buf.getvalue() == "t     0.0 s  settle:   5 s left of 5 s; background fixed at 420.0 ppm\n"


def test_mission_prints_the_countdown_and_ends_with_the_demo_sentence(tmp_path, capsys):
    cfg = tmp_path / "m.yaml"
    cfg.write_text("seed: 10\nmax_steps: 3\nsampling: {settle_s: 30}\n")
    assert main(["mission", "--config", str(cfg), "--out", str(tmp_path / "r")]) == exits.MISSED
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split("settle:")[1][:7] for ln in lines if " settle: " in ln] == ["  28 s ", "  20 s ", "  10 s "]
    assert not any(ln.startswith("{") for ln in lines)                  # no raw JSON dict
    result = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert lines[-2].startswith("end: step_limit after 3 steps; estimate (") and f"{result['travel_m']:.2f} m" in \
        lines[-2] and "success False; " in lines[-2] and lines[-2].endswith(" s wall")
    assert (tmp_path / "r" / "mission.png").stat().st_size > 10000


def test_the_end_sentence_leaves_out_what_a_real_mission_cannot_know():
    from mission.runner import MissionResult
    r = MissionResult("converged", "", None, True, (1.0, 2.0, 30.0), 0.08, None, 12, 5.5, 2.25, 13, "x")
    assert end_line(r) == ("end: converged after 12 steps; estimate (1.00, 2.00) q 30.0 mg/s, std 0.080 m; "
                           "travelled 5.50 m; decision median 2.2 ms")


# ------------------------------------------------------------------------------------------------ no matplotlib


def test_demo_and_mission_without_matplotlib_end_normally_and_say_how_to_get_the_figure(tmp_path):
    demo, mission = tmp_path / "demo", tmp_path / "mission"
    cfg = tmp_path / "m.yaml"
    cfg.write_text("seed: 10\nmax_steps: 40\n")
    code = BLOCK_MATPLOTLIB + f"""
from mission.cli import main
print("rc", main(["demo", "--out", {str(demo)!r}]))
print("rc", main(["mission", "--config", {str(cfg)!r}, "--out", {str(mission)!r}]))
assert "matplotlib" not in sys.modules
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240, cwd=str(ROOT),
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert "error" not in res.stderr
    out = res.stdout.splitlines()
    assert [ln for ln in out if ln.startswith("rc ")] == ["rc 0", "rc 0"]       # by outcome, as with the plot extra
    for folder in (demo, mission):
        skipped = figure_skipped(folder / LOG_NAME, folder / "mission.png")
        assert out.count(skipped) == 1 and not (folder / "mission.png").exists()
        assert "pip install 'fieldste[plot]'" in skipped and f"fieldste replay {folder / LOG_NAME} --png" in skipped
        end = out.index(skipped) - 1
        assert out[end].startswith("end: converged after ") and out[end + 2].startswith(f"run folder: {folder}  (")
        assert "mission.png" not in out[end + 2] and (folder / "summary.json").is_file()
    assert "end: converged after 45 steps; " in res.stdout and "error to the true source 0.15 m" in res.stdout


# ------------------------------------------------------------------------------------------------ resume hint


def test_the_resume_hint_names_the_config_the_demo_ran(demo0, tmp_path):
    _, folder, _ = demo0
    log = folder / LOG_NAME
    assert resume_command(str(log)) == f"fieldste mission --config {folder / CONFIG_NAME} --resume {log}"
    cfg = load_mission_config(folder / CONFIG_NAME)
    assert cfg.drivers.kind == "sim" and cfg.seed == 0 and cfg.sampling.settle_s == 240
    assert read_log(log).header["config"] == json.loads(json.dumps(to_dict(cfg)))       # the config it ran
    lone = tmp_path / "x" / LOG_NAME
    assert resume_command(str(lone)) == f"fieldste mission --resume {lone}"   # a log without its config: bare


def test_demo_telemetry_goes_into_its_config(tmp_path):
    from mission.config import default_mission_config
    from mission.demo import with_telemetry, write_config
    p = write_config(tmp_path, with_telemetry(default_mission_config(), "tcp/127.0.0.1:7999"))
    tel = load_mission_config(p).telemetry
    assert tel.enabled and tel.session.listen == ("tcp/127.0.0.1:7999",) and not tel.remote_commands


@pytest.mark.timeout(240)
def test_an_interrupted_hil_demo_resumes_on_the_hil_drivers_with_the_hinted_command(tmp_path):
    out = tmp_path / "hil"
    proc = _spawn(["demo", "--hil", "--max-steps", "1", "--seed", "27", "--out", str(out)], ROOT)
    try:
        _wait_for_line(proc, "phase SETTLE [start]", timeout_s=90.0)
        time.sleep(0.5)
        proc.send_signal(2)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    hint = stderr.split("resume with: ", 1)[1].strip()
    assert hint == f"fieldste mission --config {out / CONFIG_NAME} --resume {out / LOG_NAME}"
    res = subprocess.run([sys.executable, "-m", "mission.cli", *hint.split()[1:]], cwd=str(ROOT), capture_output=True,
                         text=True, timeout=180)
    assert res.returncode == exits.MISSED, res.stderr[-2000:]      # one step cannot find it: by outcome
    assert "real drivers against device emulators" in res.stdout and "settle:   " in res.stdout
    log = read_log(out / LOG_NAME)
    assert log.finished and log.last("resume") is not None
    opened = [r["drivers"] for r in log.of("drivers_open")]
    assert len(opened) == 2 and opened[1].keys() == opened[0].keys()
    assert "Sim" not in json.dumps(opened[1]) and opened[1]["clock"] == opened[0]["clock"]    # not sim, not SimClock
    assert json.loads((out / "summary.json").read_text())["steps"] == 1


# ------------------------------------------------------------------------------------------------ a live log


def test_a_log_another_run_is_writing_is_neither_reused_nor_offered_for_resume(tmp_path, capsys):
    folder = tmp_path / "run"
    held = MissionLog(folder / LOG_NAME).open()          # the winner, still writing
    try:
        held.write("header", 0.0, format="fieldste-mission-log/1")
        before = (folder / LOG_NAME).read_bytes()
        assert log_busy(folder / LOG_NAME)
        with pytest.raises(LogBusy):
            MissionLog(folder / LOG_NAME, append=True).open()
        assert main(["demo", "--out", str(folder)]) == exits.LOCKED
        err = capsys.readouterr().err
        assert f"is being written by process {os.getpid()} now" in err and "--resume" not in err
        assert main(["mission", "--resume", str(folder / LOG_NAME)]) == exits.LOCKED
        err = capsys.readouterr().err
        assert f"is being written by process {os.getpid()} now" in err and "resume with" not in err
        assert (folder / LOG_NAME).read_bytes() == before and not (folder / CONFIG_NAME).exists()
    finally:
        held.close()
    assert not log_busy(folder / LOG_NAME) and not log_busy(tmp_path / "nothing-here.jsonl")
    reopened = MissionLog(folder / LOG_NAME, append=True).open()     # closed: free again
    reopened.close()


def test_the_log_holder_is_read_from_the_kernel_lock_table(tmp_path):
    from mission.log import log_holder
    log = tmp_path / LOG_NAME
    log.write_text("")
    st = os.stat(log)
    dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    table = tmp_path / "locks"
    table.write_text(f"1: POSIX  ADVISORY  WRITE 11 {dev} 0 EOF\n2: FLOCK  ADVISORY  READ 12 {dev} 0 EOF\n"
                     f"3: FLOCK  ADVISORY  WRITE 13 {dev}9 0 EOF\n4: FLOCK  ADVISORY  WRITE 14 {dev} 0 EOF\n")
    assert log_holder(log, locks=str(table)) == 14          # only a whole-file write flock on this very file
    assert log_holder(log, locks=str(tmp_path / "none")) is None and log_holder(tmp_path / "gone") is None
    assert log_holder(log) is None


def test_a_new_log_is_readable_by_others_and_an_existing_one_is_named(tmp_path):
    import stat

    from mission.log import LogExists
    log = tmp_path / LOG_NAME
    with MissionLog(log) as w:
        w.write("header", 0.0, format="fieldste-mission-log/1")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(log).st_mode) == 0o644 & ~umask
    assert read_log(log).header["type"] == "header"
    with pytest.raises(LogExists) as exc:
        MissionLog(log).open()
    assert exc.value.path == log and not log_busy(log)        # the refused open left no lock behind


@pytest.mark.timeout(180)
def test_two_demos_started_at_once_into_one_folder_one_runs_and_the_other_never_suggests_resume(tmp_path):
    out = tmp_path / "shared"
    args = ["demo", "--out", str(out), "--realtime", "100", "--max-steps", "5"]
    procs = [_spawn(args, ROOT) for _ in range(2)]
    results = [p.communicate(timeout=150) + (p.returncode,) for p in procs]
    losers = [r for r in results if r[2] in (exits.LOCKED, exits.USAGE)]
    assert len(losers) == 1 and [r[2] for r in results if r not in losers] == [exits.MISSED], results  # 5 steps
    loser = losers[0]
    assert "--resume" not in loser[1] and "Traceback" not in loser[1]
    assert re.search(r"is being written by process \d+ now", loser[1]) or \
        "already holds a mission log: choose another --out" in loser[1]
    log = read_log(out / LOG_NAME)
    assert log.finished and len(log.of("header")) == 1


# ------------------------------------------------------------------------------------------------ arguments


@pytest.mark.parametrize("argv,option", [
    (["demo", "--seed", "-1"], "--seed"),
    (["scenarios", "--seed", "-1", "--n", "1"], "--seed"),
    (["evaluate", "--seed", "-1", "--episodes", "1", "--no-progress"], "--seed"),
    (["replay", "LOG", "--tol", "-1"], "--tol"),
    (["replay", "LOG", "--plume-range", "10", "1", "--png", "PNG"], "--plume-range"),
    (["replay", "LOG", "--plume-range", "0", "10", "--png", "PNG"], "--plume-range"),
    (["monitor", "--once", "--interval", "0"], "--interval"),
    (["monitor", "--once", "--duration", "-1"], "--duration"),
    (["monitor", "--once", "--robot", "a/b"], "--robot"),
])
def test_every_argument_error_names_its_option(argv, option, demo0, tmp_path, capsys):
    argv = [str(demo0[1] / LOG_NAME) if a == "LOG" else str(tmp_path / "x.png") if a == "PNG" else a for a in argv]
    assert main(argv + (["--out", str(tmp_path / "o")] if argv[0] in ("demo", "scenarios") else [])) == exits.USAGE
    err = capsys.readouterr().err
    assert err.startswith(f"fieldste {argv[0]}: error: {option}") and "Traceback" not in err, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "x.png").exists()


def test_replay_prints_numbers_to_a_sensible_precision(demo0, capsys):
    assert main(["replay", str(demo0[1] / LOG_NAME)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"replayed estimate x, y, q: \(\d+\.\d{4}, \d+\.\d{4}, \d+\.\d{4}\)  std_xy 0\.\d{4} m\n", text)
    assert "max abs difference: 0\n" in text and not re.search(r"\d\.\d{6,}", text)
