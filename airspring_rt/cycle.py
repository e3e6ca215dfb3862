"""One control cycle: read → interlocks → supervisor → controller → output shaping → write →
report (ros2_control's read/update/write, DESIGN.md).

:meth:`ControlCycle.run` is called by a runner that owns time (the real-time runner on the
stand, the lockstep runner in simulation) with the current time in integer nanoseconds and the
operator commands that arrived since the last cycle. It never reads a clock for control; the
injected ``exec_clock`` only measures how long the cycle itself took. It never raises: an
exception from a port or a stage becomes a fault and safe outputs.

Safety: :mod:`airspring_rt.interlocks` (the declarative interlock table, evaluated on every
cycle before any command) and :mod:`airspring_rt.supervisor` (the state machine as data, the
pre-arm checks, the latched fault and its reaction, the exciter permission). Trips, clears,
refusals and withdrawals are reported on their edges in :attr:`CycleReport.events`; the
active trips in :attr:`CycleReport.trips` on every cycle. ``docs/SAFETY.md`` has the tables.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, cast

from airspring_rt import control as ctl
from airspring_rt import interlocks as il
from airspring_rt.config import StandConfig
from airspring_rt.interlocks import Action, Derived, InterlockBank, InterlockParams, Tracker
from airspring_rt.io import IoPort, Measurements, Outputs
from airspring_rt.supervisor import (
    TRANSITIONS,
    Event,
    State,
    Supervisor,
    design_blockers,
    prearm_failures,
)
from airspring_rt.valve import ValveModel

__all__ = [
    "Command",
    "CommandKind",
    "CommandResult",
    "ControlCycle",
    "CycleReport",
    "Mode",
    "SafetyEvent",
    "State",
]


class Mode(enum.StrEnum):
    STANDBY = "standby"  # safe outputs even when armed
    TYPE0 = "type0"
    TYPE1 = "type1"
    SEALED = "sealed"  # valve closed, bleed closed: the bounce test of figure 9


class CommandKind(enum.StrEnum):
    ARM = "arm"
    DISARM = "disarm"
    MODE = "mode"
    SET_HEIGHT = "set_height"  # value: height relative to H, metres
    STEP = "step"  # value: change of the height command, metres
    WEIGHT_RATE = "weight_rate"  # value: known weight rate, N/s (negative: drain)
    EXCITER_REQUEST = "exciter_request"
    EXCITER_RELEASE = "exciter_release"
    RESET = "reset"


def _ctl_mode(mode: Mode) -> ctl.ControlMode:
    return "type0" if mode is Mode.TYPE0 else "type1"


@dataclass(frozen=True, slots=True)
class Command:
    kind: CommandKind
    value: float = 0.0
    mode: Mode | None = None
    source: str = "operator"
    seq: int = 0


@dataclass(frozen=True, slots=True)
class CommandResult:
    command: Command
    accepted: bool
    reason: str


class SafetyEvent(NamedTuple):
    """An edge the supervisor reports: kind ``trip`` | ``clear`` | ``refused`` | ``withdrawn``
    | ``reset``; ``name`` the interlock (or the command refused); ``action`` the interlock's
    action label; ``detail`` the plain-language reason and the values, rendered on the edge.
    The time is the report's ``t_ns``. All strings, so the report stays plain data."""

    kind: str
    name: str
    action: str
    detail: str


@dataclass(frozen=True, slots=True)
class CycleReport:
    """Everything one cycle measured, decided and commanded. Plain values only."""

    seq: int
    t_ns: int
    dt_ns: int
    state: State
    mode: Mode
    height_m: float
    height_command_m: float  # the active (slewed) command
    height_target_m: float  # where the operator asked for
    height_error_m: float  # measured − active command
    pressure_gauge_pa: float
    supply_pressure_gauge_pa: float
    valve_command: float  # opening 0..1 sent
    valve_position: float  # measured stem position
    flow_command_kg_s: float
    flow_limit_kg_s: float
    bleed_open: bool
    exciter_enabled: bool
    exciter_requested: bool
    error_v: float
    e0_command_v: float
    integral_vs: float
    gain_scale: float
    feedforward_kg_s: float
    weight_rate_n_s: float
    saturated: bool
    io_errors: int
    faults: tuple[str, ...]
    results: tuple[CommandResult, ...]
    exec_ns: int
    trips: tuple[str, ...] = ()  # active interlock trips, table order
    safety_action: str = "none"  # the reaction the outputs follow: none … vent
    # SafetyEvent rows (typed as plain string tuples so recorders see plain data)
    events: tuple[tuple[str, ...], ...] = ()

    @property
    def safety_events(self) -> tuple[SafetyEvent, ...]:
        return cast("tuple[SafetyEvent, ...]", self.events)


@dataclass
class ControlCycle:
    """The cycle and its state. One instance per run; not thread-safe (one runner calls it).

    ``design_blocking``: the failing blocking design checks, as the composition root computed
    them (``airspringctl design``); ``None`` (default): the core's own safety-relevant subset
    (:func:`airspring_rt.supervisor.design_blockers`)."""

    cfg: StandConfig
    io: IoPort
    exec_clock: Callable[[], int]
    design_blocking: tuple[str, ...] | None = None
    params: ctl.ControllerParams = field(init=False)
    valve: ValveModel = field(init=False)
    safety: InterlockParams = field(init=False)
    _sup: Supervisor = field(init=False, default_factory=Supervisor)
    _mode: Mode = field(init=False, default=Mode.TYPE1)
    _ctl: ctl.ControllerState | None = field(init=False, default=None)
    _target_m: float = field(init=False, default=0.0)  # relative to H
    _weight_rate_n_s: float = field(init=False, default=0.0)
    _last_t_ns: int | None = field(init=False, default=None)
    _seq: int = field(init=False, default=0)
    _last_outputs: Outputs = field(init=False, default_factory=Outputs.safe)
    _last_out: ctl.ControlOutput = field(init=False)
    _cmd_dh_m: float = field(init=False, default=0.0)
    _io_up: bool = field(init=False, default=False)
    write_failures: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.params = ctl.ControllerParams.from_config(self.cfg)
        self.valve = ValveModel.from_config(self.cfg)
        self._h_design_m = self.cfg.spring.design_height_m
        self._p_atm = self.cfg.air.atmospheric_pressure_abs_pa
        self.safety = InterlockParams.from_config(self.cfg, self.params.on_stop_below_v)
        self._tracker = Tracker(self.safety)
        self._bank = InterlockBank(self.safety)
        self._design = (
            design_blockers(self.cfg) if self.design_blocking is None else self.design_blocking
        )
        self._last_out = _IDLE

    # -- helpers ------------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self._sup.state

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def interlocks(self) -> InterlockBank:
        return self._bank

    def _height_m(self, v: float) -> float:
        p = self.params
        return self._h_design_m + (v - p.voltage_at_design_height_v) / p.gain_v_per_m

    def _target_v(self) -> float:
        return ctl.volts_for_height(
            self.params, self._h_design_m + self._target_m, self._h_design_m
        )

    def _control_input(self, m: Measurements) -> ctl.ControlInput:
        limit = self.valve.max_flow_kg_s(
            m.spring_pressure_gauge_pa + self._p_atm, m.supply_pressure_gauge_pa + self._p_atm
        )
        return ctl.ControlInput(
            height_v=m.height_v,
            spring_pressure_gauge_pa=m.spring_pressure_gauge_pa,
            flow_limit_kg_s=limit,
            weight_rate_n_s=self._weight_rate_n_s,
        )

    @staticmethod
    def _controlling(mode: Mode) -> bool:
        return mode in (Mode.TYPE0, Mode.TYPE1)

    # -- supervisor: commands -------------------------------------------------------------

    def _refuse(self, cmd: Command, reason: str, events: list[SafetyEvent]) -> CommandResult:
        events.append(SafetyEvent("refused", cmd.kind.value, "none", reason))
        return CommandResult(cmd, False, reason)

    def _apply(
        self, cmd: Command, m: Measurements, d: Derived, now_ns: int, events: list[SafetyEvent]
    ) -> CommandResult:
        sup = self._sup
        k = cmd.kind
        if k is CommandKind.ARM:
            tr = TRANSITIONS[(sup.state, Event.ARM)]
            failing = prearm_failures(m, d, self.safety, self._bank, self._design)
            if tr.refused or failing:  # a refusal always names every failing check
                why = "; ".join(((tr.refusal,) if tr.refused else ()) + failing)
                return self._refuse(cmd, "arming refused: " + why, events)
            sup.fire(Event.ARM, guard_ok=True)
            self._ctl = None  # the controller enters bumplessly on this cycle
            return CommandResult(cmd, True, f"armed in {self._mode.value}")
        if k is CommandKind.DISARM:
            if sup.state is State.FAULT:
                vented = sup.latched is Action.HOLD
                sup.latched = Action.VENT
                sup.fire(Event.DISARM)
                return CommandResult(
                    cmd, True, "fault stays latched; venting" if vented else "fault stays latched"
                )
            sup.fire(Event.DISARM)
            self._ctl = None
            return CommandResult(cmd, True, "disarmed")
        if k is CommandKind.MODE:
            if cmd.mode is None:
                return CommandResult(cmd, False, "no mode given")
            old = self._mode
            self._mode = cmd.mode
            if sup.state is State.ARMED and self._controlling(old) and self._controlling(cmd.mode):
                if self._ctl is not None:
                    self._ctl = ctl.switch_mode(
                        self.params,
                        self._ctl,
                        _ctl_mode(cmd.mode),
                        self._control_input(m),
                    )
            elif not self._controlling(cmd.mode):
                self._ctl = None
            return CommandResult(cmd, True, f"mode {cmd.mode.value}")
        if k in (CommandKind.SET_HEIGHT, CommandKind.STEP):
            new = cmd.value if k is CommandKind.SET_HEIGHT else self._target_m + cmd.value
            lim = self.safety.travel_limit_m  # a set-point the travel_limit interlock allows
            if not math.isfinite(new) or abs(new) >= lim:
                return CommandResult(
                    cmd,
                    False,
                    f"height command {new * 1e3:.2f} mm outside the travel limit "
                    f"±{lim * 1e3:.1f} mm",
                )
            self._target_m = new
            if self._ctl is not None:
                self._ctl = ctl.set_target(self.params, self._ctl, self._target_v())
            return CommandResult(cmd, True, f"height command {new * 1e3:+.3f} mm")
        if k is CommandKind.WEIGHT_RATE:
            if not math.isfinite(cmd.value):
                return CommandResult(cmd, False, "weight rate must be finite")
            self._weight_rate_n_s = cmd.value
            return CommandResult(cmd, True, f"weight rate {cmd.value:.1f} N/s")
        if k is CommandKind.EXCITER_REQUEST:
            why = sup.exciter_refusal(d, self.safety, self._bank)
            if why:
                return self._refuse(cmd, why, events)
            sup.exciter_requested = True
            return CommandResult(cmd, True, "exciter permitted")
        if k is CommandKind.EXCITER_RELEASE:
            sup.exciter_requested = False
            return CommandResult(cmd, True, "exciter released")
        if k is CommandKind.RESET:
            return self._reset(cmd, m, d, now_ns, events)
        return CommandResult(cmd, False, f"unknown command {k}")

    def _reset(
        self, cmd: Command, m: Measurements, d: Derived, now_ns: int, events: list[SafetyEvent]
    ) -> CommandResult:
        sup = self._sup
        bank = self._bank
        if sup.state is not State.FAULT:
            for e in bank.reset(now_ns, m, d):  # latched trips below hold, if any
                events.append(SafetyEvent(e.kind, e.name, e.action.label, e.detail))
            return CommandResult(cmd, True, "nothing to reset")
        if sup.latched is Action.HOLD:
            return self._refuse(
                cmd,
                "the spring is sealed (hold): disarm to vent first; a reset opens no valve",
                events,
            )
        still = bank.blocking_reset()
        if still:
            return self._refuse(cmd, "trips still active: " + ", ".join(still), events)
        for e in bank.reset(now_ns, m, d):
            events.append(SafetyEvent(e.kind, e.name, e.action.label, e.detail))
        sup.fire(Event.RESET, guard_ok=True)
        events.append(SafetyEvent("reset", "fault", "none", "fault reset; disarmed"))
        return CommandResult(cmd, True, "fault reset; disarmed")

    # -- the cycle ------------------------------------------------------------------------

    def run(self, now_ns: int, commands: Sequence[Command] = ()) -> CycleReport:
        t0 = self.exec_clock()
        dt_ns = self.cfg.control.period_ns if self._last_t_ns is None else now_ns - self._last_t_ns
        self._last_t_ns = now_ns
        dt_s = max(dt_ns, 1) * 1e-9
        faults: tuple[str, ...] = ()
        try:
            m = self.io.read(now_ns)
        except Exception as exc:  # a port must not raise; if it does, fail safe
            return self._failed(
                now_ns, dt_ns, t0, f"io.read: {type(exc).__name__}: {exc}", commands
            )
        sup = self._sup
        bank = self._bank
        cin = self._control_input(m)
        # interlocks, on what was measured and what was commanded last cycle
        armed = sup.state is State.ARMED
        d = self._tracker.update(
            now_ns, dt_ns, m, armed, armed and self._controlling(self._mode), self._cmd_dh_m,
            self._last_out.flow_command_kg_s, self._last_out.feedforward_kg_s,
            cin.flow_limit_kg_s, self._weight_rate_n_s,
        )  # fmt: skip
        if not self._io_up:
            # boot: until the I/O has delivered one complete, fresh set of measurements nothing
            # is known, so nothing can trip (or latch) yet; outputs stay vented and the pre-arm
            # checks refuse arming (node_lost) until then
            ages = max(m.height_age_ns, m.pressure_age_ns, m.valve_age_ns, m.io_age_ns)
            self._io_up = m.nodes_ok and m.bus_ok and ages <= self.safety.stale_ns
        edges = bank.evaluate(now_ns, m, d) if self._io_up else ()
        events: list[SafetyEvent] = []
        if edges:
            for e in edges:
                events.append(SafetyEvent(e.kind, e.name, e.action.label, e.detail))
                if e.kind == "trip":
                    sup.trip(e.action)
            if sup.exciter_requested and bank.highest >= Action.WITHDRAW_EXCITER:
                sup.exciter_requested = False
                events.append(
                    SafetyEvent("withdrawn", "exciter", bank.highest.label,
                                "exciter permission withdrawn by " + ", ".join(bank.active_names))
                )  # fmt: skip
        # supervisor: operator commands, after the interlocks had their say
        results = tuple(self._apply(c, m, d, now_ns, events) for c in commands) if commands else ()
        if sup.state is not State.ARMED:
            self._ctl = None
        out = _IDLE
        outputs = Outputs.safe()
        if sup.state is State.ARMED:
            exciter = sup.exciter_requested and bank.highest < Action.WITHDRAW_EXCITER
            if self._controlling(self._mode):
                if self._ctl is None:
                    self._ctl = ctl.enter(self.params, _ctl_mode(self._mode), cin, self._target_v())
                self._ctl, out = ctl.step(self.params, self._ctl, cin, dt_s)
                opening = self.valve.opening_for_flow(
                    out.flow_command_kg_s,
                    m.spring_pressure_gauge_pa + self._p_atm,
                    m.supply_pressure_gauge_pa + self._p_atm,
                )
                outputs = Outputs(
                    valve_opening=opening,
                    valve_enable=True,
                    bleed_energised=False,
                    exciter_enable=exciter,
                    beacon=True,
                )
            elif self._mode is Mode.SEALED:
                outputs = Outputs(
                    valve_opening=0.0,
                    valve_enable=False,
                    bleed_energised=True,
                    exciter_enable=exciter,
                    beacon=True,
                )
        elif sup.state is State.FAULT and sup.reaction(bank.highest) is Action.HOLD:
            outputs = il.HOLD_OUTPUTS
        try:
            self.io.write(outputs, now_ns)
        except Exception as exc:
            self.write_failures += 1
            faults = (f"io.write: {type(exc).__name__}: {exc}",)
        self._last_outputs = outputs
        self._last_out = out
        return self._report(now_ns, dt_ns, m, cin, out, outputs, faults, results, t0, events)

    def _report(
        self,
        now_ns: int,
        dt_ns: int,
        m: Measurements,
        cin: ctl.ControlInput,
        out: ctl.ControlOutput,
        outputs: Outputs,
        faults: tuple[str, ...],
        results: tuple[CommandResult, ...],
        t0: int,
        events: list[SafetyEvent],
    ) -> CycleReport:
        self._seq += 1
        cs = self._ctl
        h = self._height_m(m.height_v)
        if cs is not None:
            cmd_m = self._height_m(cs.setpoint_v)
        else:
            cmd_m = self._h_design_m + self._target_m
        self._cmd_dh_m = cmd_m - self._h_design_m
        sup = self._sup
        trips = self._bank.active_names
        return CycleReport(
            seq=self._seq,
            t_ns=now_ns,
            dt_ns=dt_ns,
            state=sup.state,
            mode=self._mode,
            height_m=h,
            height_command_m=cmd_m,
            height_target_m=self._h_design_m + self._target_m,
            height_error_m=h - cmd_m,
            pressure_gauge_pa=m.spring_pressure_gauge_pa,
            supply_pressure_gauge_pa=m.supply_pressure_gauge_pa,
            valve_command=outputs.valve_opening,
            valve_position=m.valve_position,
            flow_command_kg_s=out.flow_command_kg_s,
            flow_limit_kg_s=cin.flow_limit_kg_s,
            bleed_open=outputs.bleed_open,
            exciter_enabled=outputs.exciter_enable,
            exciter_requested=sup.exciter_requested,
            error_v=out.error_v,
            e0_command_v=out.e0_command_v,
            integral_vs=cs.integral_vs if cs is not None else 0.0,
            gain_scale=out.gain_scale,
            feedforward_kg_s=out.feedforward_kg_s,
            weight_rate_n_s=self._weight_rate_n_s,
            saturated=out.saturated,
            io_errors=m.io_errors,
            faults=faults + trips if faults else trips,
            results=results,
            exec_ns=self.exec_clock() - t0,
            trips=trips,
            safety_action=sup.reaction(self._bank.highest).label,
            events=tuple(events) if events else (),
        )

    def _failed(
        self, now_ns: int, dt_ns: int, t0: int, why: str, commands: Sequence[Command]
    ) -> CycleReport:
        """A port raised: the measurement source is lost (``node_lost``, vent, on reset)."""
        sup = self._sup
        ev = self._bank.force("node_lost", now_ns, why)
        sup.trip(ev.action)
        sup.latched = Action.VENT
        self._ctl = None
        self._last_out = _IDLE
        try:
            self.io.write(Outputs.safe(), now_ns)
        except Exception:  # the nodes' own watchdogs bring the outputs safe when writes fail
            self.write_failures += 1
        events = (SafetyEvent(ev.kind, ev.name, ev.action.label, ev.detail),)
        results = tuple(CommandResult(c, False, "cycle faulted") for c in commands)
        self._seq += 1
        nan = math.nan
        return CycleReport(
            seq=self._seq, t_ns=now_ns, dt_ns=dt_ns, state=sup.state, mode=self._mode,
            height_m=nan, height_command_m=nan, height_target_m=self._h_design_m + self._target_m,
            height_error_m=nan, pressure_gauge_pa=nan, supply_pressure_gauge_pa=nan,
            valve_command=0.0, valve_position=nan, flow_command_kg_s=0.0, flow_limit_kg_s=0.0,
            bleed_open=True, exciter_enabled=False, exciter_requested=False, error_v=0.0,
            e0_command_v=0.0, integral_vs=0.0, gain_scale=1.0, feedforward_kg_s=0.0,
            weight_rate_n_s=self._weight_rate_n_s, saturated=False, io_errors=0,
            faults=(why,), results=results, exec_ns=self.exec_clock() - t0,
            trips=self._bank.active_names, safety_action=Action.VENT.label, events=events,
        )  # fmt: skip


_IDLE = ctl.ControlOutput(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, False)
