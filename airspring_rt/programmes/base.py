"""A commissioning programme: a script that watches the cycle's reports and sends commands.

A programme is a pure object. It is fed every :class:`~airspring_rt.cycle.CycleReport` (one per
control cycle, on the cycle's own clock ``t_ns``) and returns the
:class:`~airspring_rt.commands.Command` s to hand to the *next* cycle. It never touches outputs:
every command goes through the cycle's one bounds table (:mod:`airspring_rt.commands`), exactly
as an operator's would, and a refusal aborts the programme. So the same object runs in the
lockstep rehearsal, on the daemon, or anywhere else that has reports and can pass commands on.

Life cycle::

    prog.start(report)    -> "" or the refusal (preconditions, below)
    prog.feed(report)     -> commands for the next cycle (every cycle until prog.finished)
    prog.prompt           -> what it asks the operator (e.g. a weight), None otherwise
    prog.provide(value)   -> the operator's answer (SI)
    prog.abort(reason)    -> end now (the next feed() returns the mode restore)

Preconditions (refused otherwise): armed, in type 0 or type 1, the height inside the exciter
window (|h − H| ≤ limits.exciter_travel), the exciter off and not requested, no interlock trip.
While it runs, a disarm, a fault or any trip whose action is above *warn* aborts it: the data
taken so far are kept and marked aborted, and the mode it found is restored (the cycle itself
has already made the outputs safe; a programme only ever asks). A warn-level trip (e.g.
``weight_change`` while the operator loads weights) is noted, not fatal.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Iterator
from dataclasses import dataclass, field
from typing import Any

from airspring_rt.commands import Command, CommandKind, Mode
from airspring_rt.config import IN_M, LB_N, StandConfig
from airspring_rt.cycle import CycleReport
from airspring_rt.supervisor import State

__all__ = ["Programme", "Step", "Trace"]

#: Safety actions under which a programme goes on (anything above aborts it).
_BENIGN_ACTIONS = frozenset({"none", "warn"})

#: What a script yields each cycle: the commands to send (usually none).
Step = list[Command]
Script = Generator[Step, None, None]

TRACE_FIELDS = (
    "t_s", "height_m", "pressure_gauge_pa", "supply_pressure_gauge_pa", "valve_command",
    "valve_position", "height_command_m",
)  # fmt: skip


@dataclass
class Trace:
    """Columns of one recorded stretch (SI), plus what was set while it ran."""

    tag: str
    meta: dict[str, float] = field(default_factory=dict)
    cols: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in TRACE_FIELDS})

    def add(self, r: CycleReport) -> None:
        c = self.cols
        c["t_s"].append(r.t_ns * 1e-9)
        c["height_m"].append(r.height_m)
        c["pressure_gauge_pa"].append(r.pressure_gauge_pa)
        c["supply_pressure_gauge_pa"].append(r.supply_pressure_gauge_pa)
        c["valve_command"].append(r.valve_command)
        c["valve_position"].append(r.valve_position)
        c["height_command_m"].append(r.height_command_m)

    def __len__(self) -> int:
        return len(self.cols["t_s"])

    def mean(self, key: str) -> float:
        v = self.cols[key]
        return math.fsum(v) / len(v) if v else math.nan

    def sem(self, key: str) -> float:
        """Standard error of the mean, from the scatter (samples taken as independent)."""
        v = self.cols[key]
        n = len(v)
        if n < 2:
            return math.nan
        m = math.fsum(v) / n
        return math.sqrt(math.fsum((x - m) ** 2 for x in v) / (n - 1) / n)


class Programme:
    """Base of the commissioning programmes (:mod:`airspring_rt.programmes.stand_tests`).

    Subclasses write :meth:`script`, a generator that yields each cycle's commands and reads
    ``self.report`` (the latest report) and ``self.t_s``. Helpers: :meth:`wait`,
    :meth:`record`, :meth:`until`, :meth:`ask`, :meth:`command`."""

    name = "programme"
    title = "programme"
    #: Modes the programme may start from.
    start_modes: tuple[Mode, ...] = (Mode.TYPE0, Mode.TYPE1)

    def __init__(self, cfg: StandConfig) -> None:
        self.cfg = cfg
        self.status = "idle"  # idle | refused | running | done | aborted
        self.reason = ""
        self.phase = ""
        self.progress = 0.0
        self.prompt: str | None = None
        self.traces: list[Trace] = []
        self.notes: list[str] = []
        self.report: CycleReport | None = None
        self.t_s = 0.0
        self.start_t_s = math.nan
        self.end_t_s = math.nan
        self._input: float | None = None
        self._gen: Script | None = None
        self._recording: Trace | None = None
        self._seq = 0
        self._sent: set[int] = set()
        self._orig_mode = Mode.TYPE1
        self._orig_target_m = 0.0
        self._mode = Mode.TYPE1
        self._pending_abort = ""

    # -- the interface ------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        return self.status in ("done", "aborted", "refused")

    @property
    def source(self) -> str:
        return f"programme:{self.name}"

    def preconditions(self, r: CycleReport) -> list[str]:
        """Every failing precondition, named (empty: may start)."""
        why: list[str] = []
        h_design = self.cfg.spring.design_height_m
        window = self.cfg.limits.exciter_travel_m
        if r.state is not State.ARMED:
            why.append(f"the stand is not armed (state {r.state.value})")
        if r.mode not in self.start_modes:
            allowed = " or ".join(m.value for m in self.start_modes)
            why.append(f"mode {r.mode.value}: a programme starts from {allowed}")
        dh = r.height_m - h_design
        if not (math.isfinite(dh) and abs(dh) <= window):
            why.append(
                f"height {dh / IN_M:+.3f} in is outside the exciter window ±{window / IN_M:.3f} in"
            )
        if r.exciter_enabled or r.exciter_requested:
            why.append("the exciter is on or requested: release it first")
        if r.trips or r.state is State.FAULT:
            why.append("interlock trips active: " + (", ".join(r.trips) or "fault"))
        return why

    def start(self, r: CycleReport) -> str:
        """Check the preconditions on ``r``; '' and running, or the refusal."""
        if self.status != "idle":
            return f"{self.name}: already {self.status}"
        why = self.preconditions(r)
        why += self.check_inputs()
        if why:
            self.status = "refused"
            self.reason = "; ".join(why)
            return f"{self.name} refused: {self.reason}"
        self.report = r
        self.t_s = self.start_t_s = r.t_ns * 1e-9
        self._orig_mode = self._mode = r.mode
        self._orig_target_m = r.height_target_m - self.cfg.spring.design_height_m
        self._gen = self.script()
        self.status = "running"
        return ""

    def check_inputs(self) -> list[str]:
        """Programme-specific refusals of its own arguments (override)."""
        return []

    def provide(self, value: float) -> str:
        """The operator's answer to :attr:`prompt` ('' or why it is refused)."""
        if self.prompt is None:
            return "nothing was asked"
        if not math.isfinite(value):
            return "the value must be finite"
        why = self.check_answer(value)
        if why:
            return why
        self._input = value
        return ""

    def check_answer(self, value: float) -> str:
        """'' if ``value`` answers :attr:`prompt`; the programmes ask for weights (override)."""
        v = self.cfg.vehicle
        if not v.weight_min_n <= value <= v.weight_max_n:
            return (
                f"weight {value / LB_N:.0f} lb outside the stand's "
                f"{v.weight_min_n / LB_N:.0f}..{v.weight_max_n / LB_N:.0f} lb"
            )
        return ""

    def abort(self, reason: str) -> None:
        if self.status == "running":
            self._pending_abort = reason

    def feed(self, r: CycleReport) -> Step:
        """One cycle: watch ``r``; return the commands for the next cycle."""
        if self.status != "running":
            return []
        self.report = r
        self.t_s = r.t_ns * 1e-9
        for res in r.results:
            c = res.command
            if c.seq in self._sent and c.source == self.source:
                self._sent.discard(c.seq)
                if not res.accepted:
                    return self._abort_now(f"command {c.kind.value} refused: {res.reason}")
        if self._pending_abort:
            return self._abort_now(self._pending_abort)
        if r.state is not State.ARMED:
            why = f"the stand left armed (state {r.state.value})"
            if r.trips:  # a trip that faulted the stand: name it, as below
                why += f": interlock trip ({r.safety_action}): " + ", ".join(r.trips)
            return self._abort_now(why)
        if r.safety_action not in _BENIGN_ACTIONS:
            return self._abort_now(
                f"interlock trip ({r.safety_action}): " + (", ".join(r.trips) or "?")
            )
        if r.trips:
            note = "warn-level trips during the programme: " + ", ".join(r.trips)
            if not self.notes or self.notes[-1] != note:
                self.notes.append(note)
        if self._recording is not None:
            self._recording.add(r)
        assert self._gen is not None
        try:
            out = next(self._gen)
        except StopIteration:
            self.status = "done"
            self.end_t_s = self.t_s
            self.progress = 1.0
            self.phase = "done"
            self._recording = None
            return self._restore(restore_target=True)
        return out

    # -- helpers for scripts --------------------------------------------------------------

    def command(self, kind: CommandKind, value: float = 0.0, mode: Mode | None = None) -> Command:
        self._seq += 1
        c = Command(kind, value, mode, source=self.source, seq=self._seq)
        self._sent.add(c.seq)
        if kind is CommandKind.MODE and mode is not None:
            self._mode = mode
        return c

    def set_mode(self, mode: Mode) -> Step:
        return [self.command(CommandKind.MODE, mode=mode)] if mode is not self._mode else []

    def set_height(self, dh_m: float) -> Step:
        return [self.command(CommandKind.SET_HEIGHT, dh_m)]

    def wait(self, seconds: float) -> Iterator[Step]:
        t_end = self.t_s + seconds
        while self.t_s < t_end - 1e-9:
            yield []

    def record(self, tag: str, seconds: float, **meta: float) -> Iterator[Step]:
        """Record ``seconds`` of reports into a new :class:`Trace` (from the next report)."""
        tr = Trace(tag, dict(meta))
        self.traces.append(tr)
        self._recording = tr
        yield from self.wait(seconds)
        self._recording = None

    def start_recording(self, tag: str, **meta: float) -> Trace:
        tr = Trace(tag, dict(meta))
        self.traces.append(tr)
        self._recording = tr
        return tr

    def stop_recording(self) -> None:
        self._recording = None

    def until(self, condition: Any, timeout_s: float, what: str) -> Iterator[Step]:
        """Wait until ``condition(report)``; abort (with ``what``) after ``timeout_s``."""
        t_end = self.t_s + timeout_s
        while True:
            assert self.report is not None
            if condition(self.report):
                return
            if self.t_s >= t_end:
                self._pending_abort = f"timed out after {timeout_s:g} s waiting for {what}"
            yield []

    def ask(self, prompt: str) -> Generator[Step, None, float]:
        """Ask the operator; returns the value given (SI)."""
        self.prompt = prompt
        self._input = None
        while self._input is None:
            yield []
        self.prompt = None
        value = self._input
        self._input = None
        return value

    def script(self) -> Script:  # pragma: no cover - every programme overrides it
        raise NotImplementedError
        yield []

    # -- ending -----------------------------------------------------------------------------

    def _restore(self, restore_target: bool) -> Step:
        out: Step = []
        if restore_target:
            out.append(self.command(CommandKind.SET_HEIGHT, self._orig_target_m))
        if self._mode is not self._orig_mode:
            out.append(self.command(CommandKind.MODE, mode=self._orig_mode))
        self._sent.clear()  # the programme has ended: nothing more is watched
        return out

    def _abort_now(self, reason: str) -> Step:
        self.status = "aborted"
        self.reason = reason
        self.end_t_s = self.t_s
        self.prompt = None
        self._recording = None
        self._gen = None
        return self._restore(restore_target=False)

    def summary(self) -> dict[str, Any]:
        return {
            "programme": self.name,
            "title": self.title,
            "status": self.status,
            "reason": self.reason,
            "start_t_s": self.start_t_s,
            "end_t_s": self.end_t_s,
            "traces": [{"tag": t.tag, "samples": len(t), **t.meta} for t in self.traces],
            "notes": list(self.notes),
        }
