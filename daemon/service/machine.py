"""The machine's operator-facing state machine: which command is allowed when, and what follows.

States: ``starting`` → ``idle`` (valves hold) → ``scanning`` → ``idle`` (a scan in hand) →
``planning`` → ``ready`` (plan loaded) → ``spraying`` ⇄ ``paused``; ``abort`` → ``stopping``
(the controlled stop along the path, the boom still moving) → ``idle``; a finished job → ``idle``.
A scan job that moves the boom to further scan poses is aborted the same way while it moves
(``halt`` → ``stopping`` → ``move_done``).
``fault`` (latched, valves safe) and ``estop`` (the software E-stop, latched like a fault) can
come from any state and leave only by ``ack`` (to ``ready`` if an unsprayed plan is loaded, else
``idle``). A plan is consumed by the spray job that runs it, so it is never sprayed twice by
accident.

Pure: :meth:`Machine.apply` returns the new state or raises :class:`Refused` saying why (the API
turns it into 409).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

State = Literal["starting", "idle", "scanning", "planning", "ready", "spraying", "paused",
                "stopping", "fault", "estop"]
Command = Literal["started", "scan", "scan_done", "scan_failed", "plan", "plan_done",
                  "plan_failed", "spray", "pause", "resume", "abort", "halt", "spray_done",
                  "move_done", "fault", "estop", "ack"]
STATES: tuple[State, ...] = get_args(State)
COMMANDS: tuple[Command, ...] = get_args(Command)

# Commands that make the boom move: refused in fault and estop until acknowledged.
MOTION: frozenset[Command] = frozenset({"spray", "resume"})

_VERB: dict[Command, str] = {"scan": "scan", "plan": "plan", "spray": "spray", "pause": "pause",
                             "resume": "resume", "abort": "abort", "ack": "acknowledge"}


class Refused(Exception):
    """A command not allowed in the current state; the message says why and what to do."""


@dataclass
class Machine:
    """The state, and whether a scan and an unsprayed plan are in hand."""

    state: State = "starting"
    has_scan: bool = False
    has_plan: bool = False

    def _rest(self) -> State:
        return "ready" if self.has_plan else "idle"

    def _target(self, cmd: Command) -> State:
        s = self.state
        if cmd == "estop":
            return "estop"
        if cmd == "fault":
            return "estop" if s == "estop" else "fault"
        if s in ("fault", "estop"):
            if cmd == "ack":
                return self._rest()
            if cmd in ("scan_done", "scan_failed", "plan_done", "plan_failed", "spray_done", "move_done"):
                return s  # a job ending after the trip: the latch still holds
            what = "the software E-stop is latched" if s == "estop" else "a fault is latched"
            raise Refused(f"cannot {_VERB.get(cmd, cmd)}: {what}; acknowledge it first (POST /api/ack)")
        table: dict[tuple[str, Command], State] = {
            ("starting", "started"): "idle",
            ("idle", "scan"): "scanning", ("ready", "scan"): "scanning",
            ("scanning", "scan_done"): self._rest(), ("scanning", "scan_failed"): self._rest(),
            ("scanning", "abort"): self._rest(),
            # aborting a scan while the boom moves to another scan pose: a controlled stop first
            ("scanning", "halt"): "stopping", ("scanning", "move_done"): "scanning",
            ("stopping", "move_done"): self._rest(),
            ("idle", "plan"): "planning", ("ready", "plan"): "planning",
            ("planning", "plan_done"): "ready", ("planning", "plan_failed"): self._rest(),
            ("planning", "abort"): self._rest(),
            ("ready", "spray"): "spraying",
            ("spraying", "pause"): "paused", ("paused", "resume"): "spraying",
            ("spraying", "abort"): "stopping", ("paused", "abort"): "stopping",
            ("spraying", "spray_done"): "idle", ("paused", "spray_done"): "idle",
            ("stopping", "spray_done"): self._rest(),
        }
        nxt = table.get((s, cmd))
        if nxt is None:
            raise Refused(self._why(cmd))
        if cmd == "plan" and not self.has_scan:
            raise Refused("cannot plan: there is no scan yet; scan first (POST /api/jobs/scan)")
        return nxt

    def _why(self, cmd: Command) -> str:
        s = self.state
        verb = _VERB.get(cmd, cmd)
        hints = {
            "spray": "plan first (POST /api/jobs/plan)" if s == "idle" else "",
            "resume": "nothing is paused",
            "pause": "nothing is spraying",
            "abort": "no job is running",
            "ack": "no fault is latched",
        }
        if s in ("scanning", "planning", "spraying", "paused", "stopping") and cmd in ("scan", "plan", "spray"):
            hint = "wait for the running job or abort it"
        else:
            hint = hints.get(cmd, "")
        return f"cannot {verb}: the machine is {s}" + (f"; {hint}" if hint else "")

    def check(self, cmd: Command) -> State:
        """The state ``cmd`` would lead to, without applying it (Refused if not allowed)."""
        return self._target(cmd)

    def apply(self, cmd: Command) -> State:
        """Apply ``cmd``; the new state."""
        nxt = self._target(cmd)
        if cmd == "scan_done":
            self.has_scan = True
        elif cmd == "plan_done":
            self.has_plan = True
        elif cmd == "spray":
            self.has_plan = False
        self.state = nxt
        return nxt
