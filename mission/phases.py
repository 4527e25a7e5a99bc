"""The mission state machine as data: a :class:`Phase` enum, a table of (event, source, target, guard) rows and a
pure :func:`step`. Time is an argument (as in PX4's failsafe framework); nothing here reads a clock or does I/O.

SETTLE (wait ``settle_s`` while the background is read) -> SENSE (wait ``recovery_s`` after arriving, then take
the reading) -> ESTIMATE (filter update) -> ACT (the policy picks a heading, the base moves) -> SENSE ... until
TERMINATE: converged, the step limit, an operator abort, or a failsafe STOP / E-STOP. A failsafe HOLD pauses
SETTLE, SENSE or ACT in HOLD and resumes the same phase when it clears (SENSE restarts its recovery wait;
SETTLE keeps its start time). ESTIMATE is pure computation and always completes.

The runner calls ``step(state, now, inputs)`` each tick. On a transition it gets the transition's actions (its
per-phase flags reset) and calls again at once; otherwise it gets the phase's activity: the action due now, or
``WAIT`` (sleep one tick). The rows are tried in order; the first whose source and guard match fires.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum
from typing import Callable, Dict, Optional, Tuple

from mission.failsafe import Severity


class Phase(str, Enum):
    SETTLE = "SETTLE"
    SENSE = "SENSE"
    ESTIMATE = "ESTIMATE"
    ACT = "ACT"
    HOLD = "HOLD"
    TERMINATE = "TERMINATE"


class Action(str, Enum):
    WAIT = "wait"                       # nothing due: sleep one tick
    READ_BACKGROUND = "read_background"  # SETTLE: read a sample into the background mean
    TAKE_SAMPLE = "take_sample"         # SENSE, recovery elapsed: read and average the samples
    UPDATE_FILTER = "update_filter"     # ESTIMATE: convert and fold the measurement into the filter
    MOVE = "move"                       # ACT: policy heading (kept inside the area), fixed-length move
    STOP_BASE = "stop_base"             # zero velocity
    DISARM = "disarm"                   # leave command mode
    FINISH = "finish"                   # write the final result


@dataclass(frozen=True)
class Timing:
    settle_s: float
    recovery_s: float
    max_steps: int


@dataclass(frozen=True)
class MissionState:
    """Where the mission is. ``steps`` counts completed (or ended) moves; ``resume`` is the phase a HOLD returns
    to; ``reason`` / ``detail`` say why it terminated."""

    phase: Phase
    since_s: float
    settle_start_s: float
    steps: int
    timing: Timing
    resume: Optional[Phase] = None
    reason: Optional[str] = None
    detail: str = ""

    @classmethod
    def initial(cls, now: float, timing: Timing, phase: Phase = Phase.SETTLE, steps: int = 0) -> MissionState:
        return cls(phase=phase, since_s=now, settle_start_s=now, steps=steps, timing=timing)

    @property
    def done(self) -> bool:
        return self.phase is Phase.TERMINATE


@dataclass(frozen=True)
class Inputs:
    """What the runner observed since the phase was entered, and the failsafe arbiter's verdict."""

    severity: Severity = Severity.NONE
    failsafe: str = ""               # the condition(s) behind ``severity``
    abort: bool = False              # operator abort
    background_ready: bool = False   # SETTLE: enough background readings (or a fixed background)
    sample_ready: bool = False       # SENSE: the measurement was taken
    filter_updated: bool = False     # ESTIMATE: folded into the filter
    converged: bool = False          # ESTIMATE: particle std below the stopping threshold
    move_done: bool = False          # ACT: the move ended (arrived or not)


Guard = Callable[[MissionState, float, Inputs], bool]


def g_estop(s: MissionState, now: float, i: Inputs) -> bool:
    """failsafe severity is ESTOP"""
    return i.severity >= Severity.ESTOP


def g_stop(s: MissionState, now: float, i: Inputs) -> bool:
    """failsafe severity is STOP"""
    return i.severity >= Severity.STOP


def g_abort(s: MissionState, now: float, i: Inputs) -> bool:
    """operator abort received"""
    return i.abort


def g_move_done(s: MissionState, now: float, i: Inputs) -> bool:
    """the move ended (arrived, or stopped early; the reading is taken where the robot is)"""
    return i.move_done


def g_hold(s: MissionState, now: float, i: Inputs) -> bool:
    """failsafe severity is HOLD"""
    return i.severity == Severity.HOLD


def g_hold_cleared(s: MissionState, now: float, i: Inputs) -> bool:
    """failsafe severity below HOLD (conditions cleared, with hysteresis)"""
    return i.severity < Severity.HOLD


def g_settled(s: MissionState, now: float, i: Inputs) -> bool:
    """now - settle start >= settle_s and the background is known"""
    return now - s.settle_start_s >= s.timing.settle_s - 1e-9 and i.background_ready


def g_sampled(s: MissionState, now: float, i: Inputs) -> bool:
    """the reading was taken, recovery_s or more after arriving"""
    return i.sample_ready and now - s.since_s >= s.timing.recovery_s - 1e-9


def g_converged(s: MissionState, now: float, i: Inputs) -> bool:
    """filter updated and particle std < stop_std_m"""
    return i.filter_updated and i.converged


def g_step_limit(s: MissionState, now: float, i: Inputs) -> bool:
    """filter updated and steps >= max_steps"""
    return i.filter_updated and s.steps >= s.timing.max_steps


def g_estimated(s: MissionState, now: float, i: Inputs) -> bool:
    """filter updated, not converged, steps left"""
    return i.filter_updated


RESUME = "(resume)"   # target of the row that leaves HOLD: the phase that was held
_ACTIVE = (Phase.SETTLE, Phase.SENSE, Phase.ESTIMATE, Phase.ACT, Phase.HOLD)
_END = (Action.STOP_BASE, Action.DISARM, Action.FINISH)


@dataclass(frozen=True)
class Transition:
    event: str
    source: Tuple[Phase, ...]
    target: object                   # a Phase, or RESUME
    guard: Guard
    actions: Tuple[Action, ...] = ()
    reason: Optional[str] = None     # TERMINATE: the mission's end reason


TABLE: Tuple[Transition, ...] = (
    Transition("estop", _ACTIVE, Phase.TERMINATE, g_estop, _END, "estop"),
    Transition("failsafe_stop", _ACTIVE, Phase.TERMINATE, g_stop, _END, "failsafe"),
    Transition("abort", _ACTIVE, Phase.TERMINATE, g_abort, _END, "abort"),
    Transition("arrived", (Phase.ACT,), Phase.SENSE, g_move_done),
    Transition("hold", (Phase.SETTLE, Phase.SENSE, Phase.ACT), Phase.HOLD, g_hold, (Action.STOP_BASE,)),
    Transition("hold_cleared", (Phase.HOLD,), RESUME, g_hold_cleared),
    Transition("settled", (Phase.SETTLE,), Phase.SENSE, g_settled),
    Transition("sampled", (Phase.SENSE,), Phase.ESTIMATE, g_sampled),
    Transition("converged", (Phase.ESTIMATE,), Phase.TERMINATE, g_converged, _END, "converged"),
    Transition("step_limit", (Phase.ESTIMATE,), Phase.TERMINATE, g_step_limit, _END, "step_limit"),
    Transition("estimated", (Phase.ESTIMATE,), Phase.ACT, g_estimated),
)


def _activity(s: MissionState, now: float, i: Inputs) -> Tuple[Action, ...]:
    """The action due in the current phase when no transition fires."""
    if s.phase is Phase.SETTLE:
        return (Action.READ_BACKGROUND,)
    if s.phase is Phase.SENSE:
        if now - s.since_s < s.timing.recovery_s - 1e-9 or i.sample_ready:
            return (Action.WAIT,)
        return (Action.TAKE_SAMPLE,)
    if s.phase is Phase.ESTIMATE:
        return (Action.UPDATE_FILTER,)
    if s.phase is Phase.ACT:
        return (Action.MOVE,)
    if s.phase is Phase.HOLD:
        return (Action.WAIT,)
    return ()


def find_transition(s: MissionState, now: float, i: Inputs) -> Optional[Transition]:
    if s.phase is Phase.TERMINATE:
        return None
    for row in TABLE:
        if s.phase in row.source and row.guard(s, now, i):
            return row
    return None


def step(state: MissionState, now: float, inputs: Inputs) -> Tuple[MissionState, Tuple[Action, ...]]:
    """One tick of the state machine: ``(new state, actions)``. Pure."""
    row = find_transition(state, now, inputs)
    if row is None:
        return state, _activity(state, now, inputs)
    steps = state.steps + (1 if state.phase is Phase.ACT and inputs.move_done else 0)
    if row.target == RESUME:
        target = state.resume if state.resume is not None else Phase.SENSE
        return replace(state, phase=target, since_s=now, steps=steps, resume=None), row.actions
    target = row.target
    assert isinstance(target, Phase)
    new = replace(state, phase=target, since_s=now, steps=steps)
    if target is Phase.HOLD:
        new = replace(new, resume=state.phase, detail=inputs.failsafe)
    if target is Phase.TERMINATE:
        detail = inputs.failsafe if row.event in ("estop", "failsafe_stop") else ""
        new = replace(new, resume=None, reason=row.reason, detail=detail)
    return new, row.actions


def render_markdown() -> str:
    """The transition table as a markdown table (docs/mission.md)."""
    lines = ["| # | event | from | to | guard | actions |", "|---|---|---|---|---|---|"]
    for n, row in enumerate(TABLE, 1):
        src = "any but TERMINATE" if row.source == _ACTIVE else ", ".join(p.value for p in row.source)
        tgt = row.target if row.target == RESUME else row.target.value  # type: ignore[union-attr]
        if row.reason:
            tgt = f"{tgt} (`{row.reason}`)"
        acts = ", ".join(a.value for a in row.actions) or "-"
        lines.append(f"| {n} | `{row.event}` | {src} | {tgt} | {row.guard.__doc__} | {acts} |")
    lines += ["", "Activity while no row fires: SETTLE `read_background`; SENSE `wait` until recovery_s has passed "
              "since arriving, then `take_sample`; ESTIMATE `update_filter`; ACT `move`; HOLD `wait`.",
              "Leaving ACT counts one step (whatever row fires). HOLD returns to the held phase: SENSE restarts "
              "its recovery wait, SETTLE keeps its start time."]
    return "\n".join(lines) + "\n"


BEGIN_MARK = "<!-- transition-table:begin (generated by `python -m mission.phases docs/mission.md`) -->"
END_MARK = "<!-- transition-table:end -->"
FAULTS_BEGIN = "<!-- fault-table:begin (generated) -->"
FAULTS_END = "<!-- fault-table:end -->"
CONDITIONS_BEGIN = "<!-- failsafe-table:begin (generated) -->"
CONDITIONS_END = "<!-- failsafe-table:end -->"
EXITS_BEGIN = "<!-- exit-codes:begin (generated) -->"
EXITS_END = "<!-- exit-codes:end -->"


def _replace_block(text: str, begin: str, end: str, body: str) -> str:
    i, j = text.index(begin), text.index(end)
    return text[:i] + begin + "\n" + body + text[j:]


def generated_blocks() -> Dict[Tuple[str, str], str]:
    """Each generated block of docs/mission.md: (begin marker, end marker) -> its body."""
    from mission.exits import render_exit_codes
    from mission.failsafe import render_condition_table, render_fault_table
    return {(BEGIN_MARK, END_MARK): render_markdown(),
            (CONDITIONS_BEGIN, CONDITIONS_END): render_condition_table(),
            (FAULTS_BEGIN, FAULTS_END): render_fault_table(),
            (EXITS_BEGIN, EXITS_END): render_exit_codes()}


def update_doc(text: str) -> str:
    """``text`` (docs/mission.md) with the generated blocks rewritten: the transition table
    (:func:`render_markdown`), the failsafe conditions and base fault severities (:mod:`mission.failsafe`) and
    the exit codes (:mod:`mission.exits`)."""
    for (begin, end), body in generated_blocks().items():
        text = _replace_block(text, begin, end, body)
    return text


if __name__ == "__main__":  # pragma: no cover - a maintenance command
    import sys
    from pathlib import Path
    if len(sys.argv) > 1:
        p = Path(sys.argv[1])
        p.write_text(update_doc(p.read_text()))
    else:
        print(render_markdown(), end="")
