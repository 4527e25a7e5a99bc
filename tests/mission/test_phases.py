"""The mission state machine, tick by tick on simulated time (pure step(); no drivers)."""

from __future__ import annotations

from dataclasses import replace
from typing import List, Tuple

import pytest

from mission.failsafe import Severity
from mission.phases import (
    RESUME,
    TABLE,
    Action,
    Inputs,
    MissionState,
    Phase,
    Timing,
    find_transition,
    render_markdown,
    step,
)

TIMING = Timing(settle_s=240.0, recovery_s=5.0, max_steps=3)
TICK = 0.1
FIRED: List[str] = []


def run_ticks(state: MissionState, t0: float, t1: float, inputs: Inputs) -> Tuple[MissionState, float, list]:
    """Step every TICK from t0 while t < t1 or until the phase changes; returns (state, t, actions seen)."""
    t = t0
    seen = []
    while t < t1 - 1e-9:
        row = find_transition(state, t, inputs)
        new, acts = step(state, t, inputs)
        seen.append((round(t, 3), acts))
        if row is not None:
            FIRED.append(row.event)
            return new, t, seen
        state = new
        t += TICK
    return state, t, seen


def fire(state: MissionState, t: float, inputs: Inputs) -> Tuple[MissionState, Tuple[Action, ...]]:
    row = find_transition(state, t, inputs)
    assert row is not None, f"no transition from {state.phase} at {t} with {inputs}"
    FIRED.append(row.event)
    return step(state, t, inputs)


def test_settle_lasts_settle_s_and_reads_the_background_meanwhile():
    s = MissionState.initial(0.0, TIMING)
    s2, t, seen = run_ticks(s, 0.0, 300.0, Inputs(background_ready=True))
    assert s2.phase is Phase.SENSE
    assert t == pytest.approx(240.0)
    assert all(acts == (Action.READ_BACKGROUND,) for _, acts in seen[:-1])


def test_settle_waits_for_the_background_even_after_settle_s():
    s = MissionState.initial(0.0, TIMING)
    s2, t, _ = run_ticks(s, 0.0, 250.0, Inputs(background_ready=False))
    assert s2.phase is Phase.SETTLE
    s3, _ = fire(s2, 250.0, Inputs(background_ready=True))
    assert s3.phase is Phase.SENSE


def test_sense_waits_the_recovery_time_before_taking_the_sample():
    s = replace(MissionState.initial(0.0, TIMING, phase=Phase.SENSE), since_s=100.0)
    _, _, seen = run_ticks(s, 100.0, 110.0, Inputs())
    first_take = next(t for t, acts in seen if acts == (Action.TAKE_SAMPLE,))
    assert first_take == pytest.approx(105.0)
    assert all(acts == (Action.WAIT,) for t, acts in seen if t < 105.0 - 1e-9)


def test_a_sample_taken_early_does_not_leave_sense_before_the_recovery_time():
    s = replace(MissionState.initial(0.0, TIMING, phase=Phase.SENSE), since_s=100.0)
    assert find_transition(s, 104.9, Inputs(sample_ready=True)) is None
    s2, _ = fire(s, 105.0, Inputs(sample_ready=True))
    assert s2.phase is Phase.ESTIMATE


def test_one_step_cycle_sense_estimate_act_sense_counts_a_step():
    s = MissionState.initial(0.0, replace(TIMING, settle_s=0.0), phase=Phase.SENSE)
    s, _ = fire(s, 5.0, Inputs(sample_ready=True))
    assert s.phase is Phase.ESTIMATE
    assert step(s, 5.0, Inputs()) == (s, (Action.UPDATE_FILTER,))
    s, _ = fire(s, 5.0, Inputs(filter_updated=True))
    assert s.phase is Phase.ACT
    assert step(s, 5.0, Inputs()) == (s, (Action.MOVE,))
    s, acts = fire(s, 9.0, Inputs(move_done=True))
    assert (s.phase, s.steps, s.since_s, acts) == (Phase.SENSE, 1, 9.0, ())


def test_converged_terminates_and_finishes():
    s = MissionState.initial(0.0, TIMING, phase=Phase.ESTIMATE)
    s, acts = fire(s, 1.0, Inputs(filter_updated=True, converged=True))
    assert (s.phase, s.reason) == (Phase.TERMINATE, "converged")
    assert acts == (Action.STOP_BASE, Action.DISARM, Action.FINISH)


def test_step_limit_terminates_after_the_last_reading():
    s = MissionState.initial(0.0, TIMING, phase=Phase.ESTIMATE, steps=3)
    s, _ = fire(s, 1.0, Inputs(filter_updated=True))
    assert (s.phase, s.reason) == (Phase.TERMINATE, "step_limit")
    s2 = MissionState.initial(0.0, TIMING, phase=Phase.ESTIMATE, steps=2)
    assert fire(s2, 1.0, Inputs(filter_updated=True))[0].phase is Phase.ACT


@pytest.mark.parametrize("phase", [Phase.SETTLE, Phase.SENSE, Phase.ESTIMATE, Phase.ACT, Phase.HOLD])
def test_failsafe_stop_terminates_from_every_active_phase(phase):
    s = MissionState.initial(0.0, TIMING, phase=phase)
    s, acts = fire(s, 1.0, Inputs(severity=Severity.STOP, failsafe="sensor_errors"))
    assert (s.phase, s.reason, s.detail) == (Phase.TERMINATE, "failsafe", "sensor_errors")
    assert Action.STOP_BASE in acts and Action.FINISH in acts


@pytest.mark.parametrize("phase", [Phase.SETTLE, Phase.SENSE, Phase.ACT, Phase.HOLD])
def test_estop_wins_over_everything(phase):
    s = MissionState.initial(0.0, TIMING, phase=phase)
    s, _ = fire(s, 1.0, Inputs(severity=Severity.ESTOP, failsafe="estop", abort=True, move_done=True))
    assert (s.phase, s.reason) == (Phase.TERMINATE, "estop")


def test_operator_abort_terminates():
    s = MissionState.initial(0.0, TIMING, phase=Phase.SENSE)
    s, _ = fire(s, 1.0, Inputs(abort=True))
    assert (s.phase, s.reason) == (Phase.TERMINATE, "abort")


def test_terminate_is_final():
    s = MissionState.initial(0.0, TIMING, phase=Phase.ESTIMATE)
    s, _ = fire(s, 1.0, Inputs(filter_updated=True, converged=True))
    for inp in (Inputs(severity=Severity.HOLD), Inputs(severity=Severity.NONE), Inputs(sample_ready=True)):
        assert step(s, 2.0, inp) == (s, ())


def test_hold_in_sense_stops_the_base_and_resumes_with_a_fresh_recovery_wait():
    s = replace(MissionState.initial(0.0, TIMING, phase=Phase.SENSE), since_s=10.0)
    s, acts = fire(s, 12.0, Inputs(severity=Severity.HOLD, failsafe="pose_stale"))
    assert (s.phase, s.resume, s.detail, acts) == (Phase.HOLD, Phase.SENSE, "pose_stale", (Action.STOP_BASE,))
    held, t, seen = run_ticks(s, 12.0, 30.0, Inputs(severity=Severity.HOLD))
    assert held.phase is Phase.HOLD and all(a == (Action.WAIT,) for _, a in seen)
    s, _ = fire(held, 30.0, Inputs(severity=Severity.WARN))
    assert (s.phase, s.since_s) == (Phase.SENSE, 30.0)
    assert step(s, 34.9, Inputs())[1] == (Action.WAIT,)
    assert step(s, 35.0, Inputs())[1] == (Action.TAKE_SAMPLE,)


def test_hold_in_settle_keeps_the_settle_start():
    s = MissionState.initial(0.0, TIMING)
    s, _ = fire(s, 100.0, Inputs(severity=Severity.HOLD))
    s, _ = fire(s, 150.0, Inputs())
    assert (s.phase, s.settle_start_s) == (Phase.SETTLE, 0.0)
    assert find_transition(s, 239.9, Inputs(background_ready=True)) is None
    assert fire(s, 240.0, Inputs(background_ready=True))[0].phase is Phase.SENSE


def test_hold_in_act_before_the_move_resumes_act():
    s = MissionState.initial(0.0, TIMING, phase=Phase.ACT)
    s, _ = fire(s, 1.0, Inputs(severity=Severity.HOLD))
    s, _ = fire(s, 5.0, Inputs())
    assert (s.phase, s.steps) == (Phase.ACT, 0)


def test_a_finished_move_counts_even_when_a_hold_comes_with_it():
    s = MissionState.initial(0.0, TIMING, phase=Phase.ACT)
    s, _ = fire(s, 1.0, Inputs(severity=Severity.HOLD, move_done=True))
    assert (s.phase, s.steps) == (Phase.SENSE, 1)          # arrived wins; the hold comes next tick in SENSE
    s, _ = fire(s, 1.0, Inputs(severity=Severity.HOLD))
    assert (s.phase, s.resume) == (Phase.HOLD, Phase.SENSE)


def test_estimate_is_not_held_it_always_completes():
    s = MissionState.initial(0.0, TIMING, phase=Phase.ESTIMATE)
    assert find_transition(s, 1.0, Inputs(severity=Severity.HOLD)) is None
    assert step(s, 1.0, Inputs(severity=Severity.HOLD))[1] == (Action.UPDATE_FILTER,)
    s, _ = fire(s, 1.0, Inputs(severity=Severity.HOLD, filter_updated=True))
    assert s.phase is Phase.ACT


def test_warn_changes_nothing():
    s = replace(MissionState.initial(0.0, TIMING, phase=Phase.SENSE), since_s=0.0)
    assert step(s, 6.0, Inputs(severity=Severity.WARN)) == (s, (Action.TAKE_SAMPLE,))


def test_every_row_of_the_table_is_exercised():
    # runs last in this module (pytest keeps file order): every event must have fired above
    assert {row.event for row in TABLE} <= set(FIRED)


def test_table_renders_every_row_as_markdown():
    md = render_markdown()
    for row in TABLE:
        assert f"`{row.event}`" in md
        assert row.guard.__doc__ in md
    assert RESUME in md
    assert sum(1 for line in md.splitlines() if line[:2] == "| " and line[2].isdigit()) == len(TABLE)


@pytest.mark.parametrize("t0", [1000.0, 123456.7])
def test_settle_lasts_settle_s_on_a_clock_that_does_not_start_at_zero(t0):
    # the robot's monotonic clock, or a resumed mission, starts anywhere: SETTLE is counted from its own start
    s = MissionState.initial(t0, TIMING)
    s2, t, _ = run_ticks(s, t0, t0 + 300.0, Inputs(background_ready=True))
    assert s2.phase is Phase.SENSE and t == pytest.approx(t0 + 240.0)
    early, _ = step(s, t0 + 239.9, Inputs(background_ready=True))
    assert early.phase is Phase.SETTLE
