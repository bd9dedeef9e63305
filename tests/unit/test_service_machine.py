"""The operator-facing state machine: the job sequence, what is refused and why, and invariants
over any sequence of commands (hypothesis)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.service.machine import COMMANDS, MOTION, STATES, Command, Machine, Refused


def run(m: Machine, *cmds: Command) -> Machine:
    for c in cmds:
        m.apply(c)
    return m


def test_a_full_job_goes_through_every_working_state() -> None:
    m = Machine()
    seen = [m.state]
    for c in ("started", "scan", "scan_done", "plan", "plan_done", "spray", "pause", "resume",
              "spray_done"):
        seen.append(m.apply(c))
    assert seen == ["starting", "idle", "scanning", "idle", "planning", "ready", "spraying",
                    "paused", "spraying", "idle"]


def test_planning_needs_a_scan_and_spraying_needs_a_plan() -> None:
    m = run(Machine(), "started")
    with pytest.raises(Refused, match="no scan yet"):
        m.apply("plan")
    with pytest.raises(Refused, match="plan first"):
        m.apply("spray")
    assert m.state == "idle"


def test_a_plan_is_consumed_by_its_spray_job() -> None:
    m = run(Machine(), "started", "scan", "scan_done", "plan", "plan_done", "spray", "spray_done")
    assert m.state == "idle" and not m.has_plan
    with pytest.raises(Refused):
        m.apply("spray")


def test_abort_stops_along_the_path_before_idle() -> None:
    m = run(Machine(), "started", "scan", "scan_done", "plan", "plan_done", "spray", "abort")
    assert m.state == "stopping"
    with pytest.raises(Refused, match="wait for the running job"):
        m.apply("spray")
    assert m.apply("spray_done") == "idle"


def test_abort_of_a_scan_or_plan_returns_at_once() -> None:
    assert run(Machine(), "started", "scan", "abort").state == "idle"
    assert run(Machine(), "started", "scan", "scan_done", "plan", "abort").state == "idle"


def test_a_scan_aborted_while_the_boom_moves_stops_first() -> None:
    """While the scan job moves the boom to a further scan pose, an abort is a controlled stop:
    stopping until the move has ended, then idle (or ready with a plan in hand); a move that ends
    normally leaves the scan running."""
    m = run(Machine(), "started", "scan", "move_done")
    assert m.state == "scanning"
    m = run(m, "halt")
    assert m.state == "stopping"
    with pytest.raises(Refused, match="wait for the running job"):
        m.apply("scan")
    assert run(m, "move_done").state == "idle"
    m = run(Machine(), "started", "scan", "scan_done", "plan", "plan_done", "scan", "halt", "move_done")
    assert m.state == "ready"


def test_estop_refuses_motion_until_acknowledged() -> None:
    m = run(Machine(), "started", "scan", "scan_done", "plan", "plan_done", "estop")
    assert m.state == "estop"
    for cmd in ("spray", "resume", "scan", "plan"):
        with pytest.raises(Refused, match="E-stop is latched; acknowledge"):
            m.apply(cmd)
    assert m.apply("ack") == "ready"  # the unsprayed plan is still loaded


def test_a_fault_during_spraying_acknowledges_to_idle() -> None:
    m = run(Machine(), "started", "scan", "scan_done", "plan", "plan_done", "spray", "fault")
    assert m.state == "fault"
    assert m.apply("spray_done") == "fault"  # the job's end does not clear the latch
    assert m.apply("ack") == "idle"


def test_estop_outranks_a_fault_and_a_fault_does_not_downgrade_it() -> None:
    m = run(Machine(), "started", "fault", "estop")
    assert m.state == "estop"
    assert m.apply("fault") == "estop"


def test_ack_without_a_fault_is_refused() -> None:
    with pytest.raises(Refused, match="no fault is latched"):
        run(Machine(), "started").apply("ack")


def test_check_does_not_change_the_state() -> None:
    m = run(Machine(), "started")
    assert m.check("scan") == "scanning" and m.state == "idle"


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(COMMANDS), max_size=40))
def test_any_command_sequence_keeps_the_invariants(cmds: list[Command]) -> None:
    m = Machine()
    for c in cmds:
        before = m.state
        try:
            after = m.apply(c)
        except Refused as exc:
            assert m.state == before and str(exc).startswith("cannot ")
            continue
        assert after in STATES
        if before in ("fault", "estop") and c != "ack" and c not in ("fault", "estop"):
            assert after == before  # only an ack leaves a latched state
        if before in ("fault", "estop"):
            assert c not in MOTION
        if c == "estop":
            assert after == "estop"
        if c == "spray":
            assert not m.has_plan and after == "spraying"
        if after in ("idle", "ready"):
            assert (after == "ready") == m.has_plan  # at rest, the state says whether a plan is loaded
