"""The hook a loop owner calls to run commissioning programmes: one at a time, fed every cycle
report, its commands handed to the next cycle.

This is all a runner needs (the lockstep rehearsal's :class:`~airspring_rt.app.commission.Harness`
uses it; a daemon would call :meth:`ProgrammeRunner.on_report` from whichever process sees the
cycle's reports and can pass commands on)::

    runner = ProgrammeRunner()
    runner.start(SealedBounce(cfg, weight_n=w), last_report)   # '' or the refusal
    ...
    commands_for_next_cycle += runner.on_report(report)        # every cycle
    runner.status()                                            # progress, prompt, result

A refusal or an abort never raises; :meth:`status` says what happened.
"""

from __future__ import annotations

from typing import Any

from airspring_rt.commands import Command
from airspring_rt.cycle import CycleReport
from airspring_rt.programmes.base import Programme

__all__ = ["ProgrammeRunner"]


class ProgrammeRunner:
    """At most one programme active; the ended ones kept in :attr:`history`."""

    def __init__(self) -> None:
        self.active: Programme | None = None
        self.history: list[Programme] = []

    def start(self, prog: Programme, report: CycleReport) -> str:
        """Start ``prog`` on ``report`` (the latest): '' or why not."""
        if self.active is not None:
            return f"{prog.name} refused: {self.active.name} is running"
        why = prog.start(report)
        if why:
            self.history.append(prog)
            return why
        self.active = prog
        return ""

    def on_report(self, report: CycleReport) -> list[Command]:
        """Feed the active programme; its commands go to the next cycle."""
        prog = self.active
        if prog is None:
            return []
        out = prog.feed(report)
        if prog.finished:
            self.history.append(prog)
            self.active = None
        return out

    def abort(self, reason: str = "aborted by the operator") -> str:
        if self.active is None:
            return "no programme is running"
        self.active.abort(reason)
        return ""

    def provide(self, value: float) -> str:
        if self.active is None:
            return "no programme is running"
        return self.active.provide(value)

    def status(self) -> dict[str, Any]:
        p = self.active or (self.history[-1] if self.history else None)
        if p is None:
            return {"programme": None, "status": "idle"}
        return {
            "programme": p.name,
            "status": p.status,
            "phase": p.phase,
            "progress": p.progress,
            "prompt": p.prompt,
            "reason": p.reason,
        }
