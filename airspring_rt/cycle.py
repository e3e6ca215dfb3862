"""One control cycle: read → estimators → interlocks → supervisor → controller → shaping (from
the reaction table) → write → report (ros2_control's read/update/write, DESIGN.md).

:meth:`ControlCycle.run` is called by a runner that owns time (the real-time runner on the
stand, the lockstep runner in simulation) with the current time in integer nanoseconds and the
operator commands that arrived since the last cycle. It never reads a clock for control; the
injected ``exec_clock`` only measures how long the cycle itself took. It never raises: an
exception from a port or a stage becomes a fault and safe outputs.

Safety lives in :mod:`airspring_rt.safety` (estimators and the gas observer, the interlock
table, its evaluation, the reactions) and :mod:`airspring_rt.supervisor` (the state machine
as data, the latched fault, the exciter permission). Every command is checked against the one
bounds table (:mod:`airspring_rt.commands`). Trips, clears, refusals and withdrawals are
reported on their edges in :attr:`CycleReport.events`; the active trips in
:attr:`CycleReport.trips` and the reaction the outputs follow in :attr:`CycleReport.reaction`
on every cycle. ``docs/SAFETY.md`` has the tables.

State a command leaves behind — the height target, the announced weight rate, the exciter
request — is cleared on every latching trip, on disarm and on reset, and shown in every report.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple, cast

from airspring_rt import control as ctl
from airspring_rt.commands import Command, CommandBounds, CommandKind, CommandResult, Mode
from airspring_rt.config import IN_M, LB_N, SafetyConfig, StandConfig
from airspring_rt.fastinit import fast_frozen_init
from airspring_rt.io import IoPort, Measurements, Outputs
from airspring_rt.safety.actions import (
    BASE_REACTION,
    CONTEXT_RULES,
    HOLD_OUTPUTS,
    LAND_OUTPUTS,
    Action,
    Context,
    Reaction,
    choose_reaction,
    isolation_open,
)
from airspring_rt.safety.bank import InterlockBank
from airspring_rt.safety.design import design_blockers
from airspring_rt.safety.estimators import (
    PRESSURE_DISTRUST_TRIPS,
    WEIGHT_DISTRUST_TRIPS,
    Estimators,
)
from airspring_rt.safety.params import SafetyParams
from airspring_rt.supervisor import TRANSITIONS, Event, State, Supervisor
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

# The four thresholds below are the stand's config (``safety.feedforward_margin``,
# ``feedforward_lead``, ``damper_settle``, ``land_still_rate``), read through SafetyParams;
# these names are their defaults, kept for the tests and benchmarks that cite them.
_SAFETY_DEFAULTS = SafetyConfig()
#: How far the feed-forward may move the vehicle before the measurements decide it is wrong.
FEEDFORWARD_MARGIN_M = _SAFETY_DEFAULTS.feedforward_margin_m  # 0.05 in
#: ... measured FEEDFORWARD_LEAD_S ahead at the height rate: a false +1,005 lb/s fill on 8,000 lb
#: crossed the margin at 0.1 in/s and overshot to +0.100 in after a drop on the error alone;
#: with the lead it is dropped at +0.015 in and peaks at +0.072 in (docs/SAFETY.md).
FEEDFORWARD_LEAD_S = _SAFETY_DEFAULTS.feedforward_lead_s  # 0.2 s
#: The set-point must have stood still this long before the bounce damper may act.
DAMPER_SETTLE_NS = round(_SAFETY_DEFAULTS.damper_settle_s * 1e9)  # 2 s
#: A landing ends (in the vent) only once the vehicle has been still for one bounce period:
#: no bounce envelope (``moving``) and a height rate below this. The envelope rings up within
#: a fraction of a period, so a disarm in the cycle right after a kick once saw "still", vented
#: and let the undamped bounce strike the lower stop at 42 mm/s (100,000 lb); the bleed's own
#: descent is 2.2 mm/s.
LAND_STILL_RATE_M_S = _SAFETY_DEFAULTS.land_still_rate_m_s  # 5 mm/s
#: A landing opens the supply for its damper only for a bounce seen this long (10 periods; a
#: twelfth of the fastest bounce period, 0.47 s at 8,000 lb), and one that went still while
#: airborne brings the damper back only then. A jump of the reading starts an envelope at
#: once too; the height check trips on it within 8–12 ms first (seeds 25338, 30381).
LAND_REENGAGE_NS = 40_000_000


def _ctl_mode(mode: Mode) -> ctl.ControlMode:
    return "type0" if mode is Mode.TYPE0 else "type1"


class SafetyEvent(NamedTuple):
    """An edge the supervisor reports: kind ``trip`` | ``clear`` | ``refused`` | ``withdrawn``
    | ``reset`` | ``dropped`` | ``reaction``; ``name`` the interlock (or the command);
    ``action`` the interlock's action label; ``detail`` the plain-language reason and the
    values, rendered on the edge. The time is the report's ``t_ns``. All strings."""

    kind: str
    name: str
    action: str
    detail: str


@fast_frozen_init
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
    isolation_open: bool
    exciter_enabled: bool
    exciter_requested: bool
    error_v: float
    e0_command_v: float
    integral_vs: float
    gain_scale: float
    feedforward_kg_s: float
    weight_rate_n_s: float  # the announced weight rate in force
    saturated: bool
    io_errors: int
    faults: tuple[str, ...]
    results: tuple[CommandResult, ...]
    exec_ns: int
    trips: tuple[str, ...] = ()  # active interlock trips, table order
    safety_action: str = "none"  # the highest action in force: none … vent
    reaction: str = "vent"  # what the outputs do (the action shaped by the situation)
    lift_phase: int = 0  # 0 none, 1 fill, 2 float
    weight_estimate_n: float = math.nan
    weight_rate_estimate_n_s: float = 0.0
    gas_residual_m: float = 0.0
    leak_m2_s: float = 0.0
    gas_temperature_k: float = math.nan
    bounce_amplitude_m: float = 0.0
    # SafetyEvent rows (typed as plain string tuples so recorders see plain data)
    events: tuple[tuple[str, ...], ...] = ()

    @property
    def safety_events(self) -> tuple[SafetyEvent, ...]:
        return cast("tuple[SafetyEvent, ...]", self.events)


@dataclass
class ControlCycle:
    """The cycle and its state. One instance per run; not thread-safe (one runner calls it).

    ``extra_blockers``: pre-arm failures only the composition root knows (real-time
    requirements that did not take effect); the design checks are the core's own
    (:func:`airspring_rt.safety.design.design_blockers`)."""

    cfg: StandConfig
    io: IoPort
    exec_clock: Callable[[], int]
    extra_blockers: tuple[str, ...] = ()
    params: ctl.ControllerParams = field(init=False)
    valve: ValveModel = field(init=False)
    safety: SafetyParams = field(init=False)
    bounds: CommandBounds = field(init=False)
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
    _landing: bool = field(init=False, default=False)  # disarmed while airborne: land it
    # a landing in fault found the vehicle still on its stop and vented: it stays vented until
    # the reset (a reading that jumps after it, seed 23723's forged height, must not re-open
    # the supply)
    _fault_landed: bool = field(init=False, default=False)
    # a landing that went still while airborne brings its damper back only for a bounce seen
    # for LAND_REENGAGE_NS (a jump of the reading, seed 25338's cleared drift, is not one: the
    # height check trips on it first)
    _land_went_still: bool = field(init=False, default=False)
    _moving_since_ns: int = field(init=False, default=-1)
    _still_since_ns: int = field(init=False, default=-1)  # a landing's vehicle still since
    _reaction: Reaction = field(init=False, default=Reaction.VENT)
    _last_m: Measurements | None = field(init=False, default=None)
    _steady_since_ns: int = field(init=False, default=0)  # the set-point last moved
    _entry_damping: bool = field(init=False, default=False)  # entered control while bouncing
    write_failures: int = field(init=False, default=0)
    _limit_kg_s: float = field(init=False, default=0.0)  # the valve's full-open flow now
    _io_blockers: Callable[[], tuple[str, ...]] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.params = ctl.ControllerParams.from_config(self.cfg)
        self.valve = ValveModel.from_config(self.cfg)
        self._h_design_m = self.cfg.spring.design_height_m
        self._p_atm = self.cfg.air.atmospheric_pressure_abs_pa
        self.safety = SafetyParams.from_config(self.cfg)
        self.bounds = CommandBounds.from_config(self.cfg)
        self._est = Estimators(self.safety)
        self._bank = InterlockBank(self.safety)
        self._design = design_blockers(self.cfg) + tuple(self.extra_blockers)
        # An I/O port that knows more than Measurements can carry (a CANopen device whose
        # configuration differs from the stand config) names it here: IoPort.prearm_failures.
        self._io_blockers = getattr(self.io, "prearm_failures", None)
        self._last_out = _IDLE

    def continue_after(self, prev: ControlCycle) -> None:
        """Take over from ``prev`` (a parameter or config swap, between two cycles): the report
        ``seq`` and the cycle clock carry on, so a recording stays one numbered sequence and a
        gap in it always means a lost report."""
        self._seq = prev._seq
        self._last_t_ns = prev._last_t_ns

    # -- views --------------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self._sup.state

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def interlocks(self) -> InterlockBank:
        return self._bank

    @property
    def estimators(self) -> Estimators:
        return self._est

    @property
    def target_m(self) -> float:
        return self._target_m

    @property
    def weight_rate_n_s(self) -> float:
        return self._weight_rate_n_s

    def prearm_failures(self) -> tuple[str, ...]:
        """What refuses arming now (the last cycle's measurements), each named."""
        return self._prearm(self._last_m) if self._last_m is not None else ("no measurement yet",)

    # -- helpers ------------------------------------------------------------------------

    def _height_m(self, v: float) -> float:
        p = self.params
        return self._h_design_m + (v - p.voltage_at_design_height_v) / p.gain_v_per_m

    def _target_v(self) -> float:
        return ctl.volts_for_height(
            self.params, self._h_design_m + self._target_m, self._h_design_m
        )

    def _flow_limit(self, m: Measurements) -> float:
        """The valve's full-open flow at this cycle's pressures (computed once a cycle):
        ValveModel.max_flow_kg_s unfolded, the same operations, one call fewer."""
        vm = self.valve
        spring = m.spring_pressure_gauge_pa + self._p_atm
        supply = m.supply_pressure_gauge_pa + self._p_atm
        return (
            vm.flow_capacity_kg_s
            * (supply / vm.supply_rated_abs_pa)
            * vm.flow_function(spring, supply)
        )

    def _control_input(self, m: Measurements, damping: bool = False) -> ctl.ControlInput:
        limit = self._limit_kg_s
        d = self._est.d
        gf = self.params.gain_v_per_m
        v0 = self.params.voltage_at_design_height_v
        # positional, in the field order (cheaper than keywords)
        return ctl.ControlInput(
            m.height_v,  # height_v
            m.spring_pressure_gauge_pa,  # spring_pressure_gauge_pa
            limit,  # flow_limit_kg_s
            self._weight_rate_n_s,  # weight_rate_n_s
            v0 + gf * d.center_m,  # center_v
            d.temperature_k,  # gas_temperature_k
            damping,  # damping
            gf * d.oscillation_m,  # oscillation_v
        )

    @staticmethod
    def _controlling_mode(mode: Mode) -> bool:
        return mode in _CONTROLLING_MODES

    def _prearm(self, m: Measurements) -> tuple[str, ...]:
        io = self._io_blockers() if self._io_blockers is not None else ()
        return self._bank.prearm_failures(m, self._est.d) + self._design + io

    def _clear_commands(self) -> None:
        """Trip, disarm, reset: what commands left behind goes."""
        self._target_m = 0.0
        self._weight_rate_n_s = 0.0
        self._sup.exciter_requested = False

    # -- supervisor: commands -------------------------------------------------------------

    def _refuse(self, cmd: Command, reason: str, events: list[SafetyEvent]) -> CommandResult:
        events.append(SafetyEvent("refused", cmd.kind.value, "none", reason))
        return CommandResult(cmd, False, reason)

    def _apply(
        self, cmd: Command, m: Measurements, now_ns: int, events: list[SafetyEvent]
    ) -> CommandResult:
        sup = self._sup
        k = cmd.kind
        why = self.bounds.check_shape(cmd)
        if why:
            return self._refuse(cmd, why, events)
        if k is CommandKind.ARM:
            tr = TRANSITIONS[(sup.state, Event.ARM)]
            failing = self._prearm(m)
            if tr.refused or failing:  # a refusal always names every failing check
                why = "; ".join(((tr.refusal,) if tr.refused else ()) + failing)
                return self._refuse(cmd, "arming refused: " + why, events)
            sup.fire(Event.ARM, guard_ok=True)
            self._ctl = None  # the controller enters bumplessly on this cycle
            self._landing = False
            self._land_went_still = False
            return CommandResult(cmd, True, f"armed in {self._mode.value}")
        if k is CommandKind.DISARM:
            self._clear_commands()
            if sup.state is State.FAULT:
                vented = sup.latched is Action.HOLD
                sup.latched = max(sup.latched, Action.VENT)
                sup.fire(Event.DISARM)
                return CommandResult(
                    cmd, True, "fault stays latched; venting" if vented else "fault stays latched"
                )
            was_armed = sup.state is State.ARMED
            sup.fire(Event.DISARM)
            self._ctl = None
            self._landing = was_armed
            self._land_went_still = False
            return CommandResult(cmd, True, "disarmed" + ("; landing" if was_armed else ""))
        if k is CommandKind.MODE:
            assert cmd.mode is not None  # check_shape
            old = self._mode
            self._mode = cmd.mode
            if (
                sup.state is State.ARMED
                and self._controlling_mode(old)
                and self._controlling_mode(cmd.mode)
            ):
                if self._ctl is not None:
                    self._ctl = ctl.switch_mode(
                        self.params, self._ctl, _ctl_mode(cmd.mode), self._control_input(m)
                    )
            elif not self._controlling_mode(cmd.mode):
                self._ctl = None
            return CommandResult(cmd, True, f"mode {cmd.mode.value}")
        if k in (CommandKind.SET_HEIGHT, CommandKind.STEP):
            new = cmd.value if k is CommandKind.SET_HEIGHT else self._target_m + cmd.value
            why = self.bounds.check_setpoint(new, self._target_m)
            if why:
                return self._refuse(cmd, why, events)
            if sup.state is not State.ARMED:
                return self._refuse(
                    cmd, f"height commands need the stand armed (state {sup.state.value})", events
                )
            self._target_m = new
            self._steady_since_ns = now_ns
            if self._ctl is not None:
                self._ctl = ctl.set_target(self.params, self._ctl, self._target_v())
            return CommandResult(cmd, True, f"height command {self.bounds._h(new)}")
        if k is CommandKind.WEIGHT_RATE:
            why = self.bounds.check_weight_rate(cmd.value)
            if why:
                return self._refuse(cmd, why, events)
            if cmd.value != 0.0 and sup.state is not State.ARMED:
                return self._refuse(
                    cmd, f"a weight rate needs the stand armed (state {sup.state.value})", events
                )
            self._weight_rate_n_s = cmd.value
            return CommandResult(cmd, True, f"weight rate {self.bounds._w(cmd.value)}")
        if k is CommandKind.EXCITER_REQUEST:
            why = sup.exciter_refusal(self._est.d, self.safety, self._bank)
            if not why and self._ctl is not None and self._ctl.lifting:
                why = "exciter_window: still lifting off the stops"
            if why:
                return self._refuse(cmd, why, events)
            sup.exciter_requested = True
            return CommandResult(cmd, True, "exciter permitted")
        if k is CommandKind.EXCITER_RELEASE:
            sup.exciter_requested = False
            return CommandResult(cmd, True, "exciter released")
        if k is CommandKind.RESET:
            return self._reset(cmd, m, now_ns, events)
        return CommandResult(cmd, False, f"unknown command {k}")

    def _reset(
        self, cmd: Command, m: Measurements, now_ns: int, events: list[SafetyEvent]
    ) -> CommandResult:
        sup = self._sup
        bank = self._bank
        d = self._est.d
        if sup.state is not State.FAULT:
            for e in bank.reset(now_ns, m, d):  # latched non-fault trips, if any
                events.append(SafetyEvent(e.kind, e.name, e.action.label, e.detail))
            self._est.reset()
            return CommandResult(cmd, True, "nothing to reset")
        if self._reaction is not Reaction.VENT:
            return self._refuse(
                cmd,
                f"the outputs are not vented ({self._reaction.value}): disarm to vent first; "
                "a reset opens no valve",
                events,
            )
        still = bank.blocking_reset()
        if still:
            return self._refuse(cmd, "trips still active: " + ", ".join(still), events)
        for e in bank.reset(now_ns, m, d):
            events.append(SafetyEvent(e.kind, e.name, e.action.label, e.detail))
        self._est.reset()  # a distrusted pressure's bound goes only once below 20 psig
        sup.fire(Event.RESET, guard_ok=True)
        self._clear_commands()
        self._landing = False
        self._fault_landed = False
        self._land_went_still = False
        events.append(SafetyEvent("reset", "fault", "none", "fault reset; disarmed"))
        return CommandResult(cmd, True, "fault reset; disarmed")

    # -- the cycle ------------------------------------------------------------------------

    def run(self, now_ns: int, commands: Sequence[Command] = ()) -> CycleReport:
        t0 = self.exec_clock()
        dt_ns = self.cfg.control.period_ns if self._last_t_ns is None else now_ns - self._last_t_ns
        self._last_t_ns = now_ns
        dt_s = (1 if dt_ns < 1 else dt_ns) * 1e-9  # max(dt_ns, 1)
        faults: tuple[str, ...] = ()
        try:
            m = self.io.read(now_ns)
        except Exception as exc:  # a port must not raise; if it does, fail safe
            return self._failed(
                now_ns, dt_ns, t0, f"io.read: {type(exc).__name__}: {exc}", commands
            )
        try:
            return self._stages(now_ns, dt_ns, dt_s, t0, m, commands, faults)
        except Exception as exc:  # a stage must not raise either; if it does, fail safe
            return self._failed(
                now_ns, dt_ns, t0, f"cycle stage: {type(exc).__name__}: {exc}", commands
            )

    def _stages(
        self,
        now_ns: int,
        dt_ns: int,
        dt_s: float,
        t0: int,
        m: Measurements,
        commands: Sequence[Command],
        faults: tuple[str, ...],
    ) -> CycleReport:
        """Estimators → interlocks → supervisor → controller → shaping → write → report."""
        self._last_m = m
        self._limit_kg_s = self._flow_limit(m)
        sup = self._sup
        bank = self._bank
        armed = sup.state is State.ARMED
        reacting = self._reaction in _CONTROLLING and sup.state is not State.DISARMED
        cs = self._ctl
        # positional (cheaper than keywords): armed, controlling, lifting, exciter_requested,
        # last, height_command_m, flow_command_kg_s, weight_rate_cmd_n_s
        d = self._est.update(
            m, dt_ns, armed, reacting and self._controlling_mode(self._mode),
            cs is not None and cs.lifting, sup.exciter_requested,
            self._last_outputs, self._cmd_dh_m,
            self._last_out.flow_command_kg_s,
            self._weight_rate_n_s,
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
                if e.kind == "trip" and e.name in PRESSURE_DISTRUST_TRIPS:
                    self._est.distrust_pressure()
                if e.kind == "trip" and e.name in WEIGHT_DISTRUST_TRIPS:
                    self._est.distrust_weight()
                if e.kind == "trip" and e.action.latches:
                    if sup.state is not State.FAULT:
                        self._clear_commands()
                    sup.trip(e.action)
            if sup.exciter_requested and bank.highest >= Action.WITHDRAW_EXCITER:
                sup.exciter_requested = False
                events.append(
                    SafetyEvent("withdrawn", "exciter", bank.highest.label,
                                "exciter permission withdrawn by " + ", ".join(bank.active_names))
                )  # fmt: skip
        # supervisor: operator commands, after the interlocks had their say
        results = tuple(self._apply(c, m, now_ns, events) for c in commands) if commands else ()
        self._check_feedforward(d, events)
        # the reaction: the action in force, shaped by the situation
        action = sup.action(bank.highest)
        if action in _RULED_ACTIONS:
            ctx = Context(
                weight_falling=d.weight_falling,
                pressure_excess=d.pressure_excess,
                moving=d.moving,
                control_trusted=bank.control_trusted,
            )
            reaction, why = choose_reaction(action, ctx)
        else:  # no context rule names this action: choose_reaction's base reaction
            reaction, why = BASE_REACTION[action], ""
        state = sup.state
        if state is State.DISARMED:
            if self._landing and not (action >= Action.HOLD) and bank.control_trusted:
                reaction = Reaction.LAND
            else:
                reaction = Reaction.VENT
        if reaction is not Reaction.LAND:
            self._still_since_ns = -1
        if self._est.d.moving:
            if self._moving_since_ns < 0:
                self._moving_since_ns = now_ns
        else:
            self._moving_since_ns = -1
        if reaction is Reaction.LAND and state is State.FAULT and self._fault_landed:
            reaction = Reaction.VENT  # landed once: stays so until the reset
        elif reaction is Reaction.LAND and self._landed(now_ns):
            reaction = Reaction.VENT  # nothing (left) to damp: the bleed lands it
            self._land_went_still = True
            if self._est.d.on_lower_stop:  # landed: done (until the next arm or reset)
                self._landing = False
                self._fault_landed = state is State.FAULT
        elif (
            reaction is Reaction.LAND
            and self._land_went_still
            and not (0 <= self._moving_since_ns <= now_ns - LAND_REENGAGE_NS)
        ):
            reaction = Reaction.VENT  # not (yet) a bounce worth the supply
            # still airborne: the bleed goes on landing it, and a bounce that starts on the
            # way down (a blow; seed 23748: two at 5 s set an 11,956 lb vehicle bouncing
            # 2 mm after its landing had gone still, and it struck the stop at 20.1 mm/s)
            # brings the damper back
        elif state is State.ARMED and not self._controlling_mode(self._mode):
            reaction = Reaction.HOLD if self._mode is Mode.SEALED else Reaction.VENT
        elif reaction in _CONTROLLING and not (self._ctl is not None or state is State.ARMED):
            reaction = Reaction.HOLD  # in fault without a running loop: nothing to continue
        if reaction is not self._reaction:
            events.append(SafetyEvent("reaction", reaction.value, action.label, why or
                                      f"{action.label} ({state.value})"))  # fmt: skip
            self._reaction = reaction
        cs = self._ctl
        if cs is None or cs.lifting or cs.setpoint_v != cs.target_v:
            self._steady_since_ns = now_ns
        outputs, out = self._shape(reaction, m, dt_s, state, now_ns)
        try:
            self.io.write(outputs, now_ns)
        except Exception as exc:
            self.write_failures += 1
            faults = (f"io.write: {type(exc).__name__}: {exc}",)
        self._last_outputs = outputs
        self._last_out = out
        return self._report(now_ns, dt_ns, m, out, outputs, faults, results, t0, events, action)

    def _landed(self, now_ns: int) -> bool:
        """A landing has nothing left to damp: the vehicle still (no bounce envelope, height
        rate under safety.land_still_rate) for one bounce period at the measured ω_n."""
        e = self._est.d
        if e.moving or not abs(e.rate_m_s) <= self.safety.land_still_rate_m_s:
            self._still_since_ns = -1
            return False
        if self._still_since_ns < 0:
            self._still_since_ns = now_ns
        w = e.omega_n_rad_s
        period_ns = int(2.0 * math.pi / w * 1e9) if w > 0.0 else 1_000_000_000
        return now_ns - self._still_since_ns >= period_ns

    def _check_feedforward(self, d: object, events: list[SafetyEvent]) -> None:
        """The announced weight rate drives the feed-forward; if the vehicle moves more than a
        margin the way the feed-forward pushes it while the measured weight rate disagrees
        with the announcement, the announcement is wrong: drop it."""
        rate = self._weight_rate_n_s
        if rate == 0.0 or self._ctl is None or self._ctl.lifting:
            return
        e = self._est.d
        err = e.height_error_m
        # where the vehicle is heading: the error safety.feedforward_lead ahead at the rate
        sp = self.safety
        lead = err + e.rate_m_s * sp.feedforward_lead_s
        margin = sp.feedforward_margin_m
        pushed = (rate < 0.0 and lead < -margin) or (rate > 0.0 and lead > margin)
        measured = e.weight_rate_est_n_s
        if pushed and abs(measured - rate) > 0.5 * abs(rate):
            self._weight_rate_n_s = 0.0
            # the pressure offset the feed-forward integrated from the announcement (its bleed
            # term stays in the flow command) belongs to a weight change that did not happen
            self._ctl = replace(self._ctl, ff_pressure_offset_pa=0.0)
            us = self.safety.us_units
            txt = (
                f"announced {rate / LB_N:.0f} lb/s, measured {measured / LB_N:.0f} lb/s, height "
                f"error {err / IN_M:+.3f} in"
                if us
                else f"announced {rate:.0f} N/s, measured {measured:.0f} N/s, height error "
                f"{err * 1e3:+.1f} mm"
            )
            events.append(SafetyEvent("dropped", "weight_rate", "warn",
                                      "feed-forward dropped: " + txt))  # fmt: skip
        del d

    def _shape(
        self, reaction: Reaction, m: Measurements, dt_s: float, state: State, now_ns: int
    ) -> tuple[Outputs, ctl.ControlOutput]:
        """The outputs of the reaction (the reaction table, applied)."""
        sup = self._sup
        if reaction in _CONTROLLING and self._mode in _CONTROLLING_MODES:
            # the damper acts on a bounce, never on a move the loop was asked for: only once
            # the set-point has stood still for safety.damper_settle
            moving = self._est.d.moving
            if self._ctl is None:
                # entering control while the vehicle bounces: the set-point starts at the
                # bounce's centre and the damper takes the bounce out, so entering never adds
                # to the excursion (the plain loop's first reaction to a bounce is a little
                # anti-damping at ω_n)
                self._entry_damping = moving
            elif not moving:
                self._entry_damping = False
            damping = moving and (
                self._entry_damping
                or (
                    reaction is Reaction.DAMP
                    and now_ns - self._steady_since_ns >= self.safety.damper_settle_ns
                )
            )
            cin = self._control_input(m, damping)
            if self._ctl is None:
                lift_w = self._est.d.weight_known_n
                self._ctl = ctl.enter(
                    self.params, _ctl_mode(self._mode), cin, self._target_v(), lift_w
                )
            self._ctl, out = ctl.step(self.params, self._ctl, cin, dt_s)
            exciter = (
                reaction is Reaction.CONTROL
                and state is State.ARMED
                and sup.exciter_requested
                and not self._ctl.lifting
            )
            iso = isolation_open(reaction, armed=state is State.ARMED,
                                 trusted=self._bank.control_trusted, damping=False)  # fmt: skip
            return self._valve_outputs(out.flow_command_kg_s, m, exciter, iso), out
        self._ctl = None
        if reaction is Reaction.HOLD:
            return HOLD_OUTPUTS, _IDLE
        if reaction is Reaction.LAND:
            d = self._est.d
            # the bounce reaching toward the upper stop: no air at all, the bleed lands it; and
            # air only for a bounce seen for LAND_REENGAGE_NS (a jump of the reading starts an
            # envelope at once: random seed 30381, a 0.39 in jump 62 ms after a disarm opened
            # the supply for 8 ms until the jump check tripped; a disarm during a bounce has
            # seen it for longer)
            damping = (
                d.moving
                and 0 <= self._moving_since_ns <= now_ns - LAND_REENGAGE_NS
                and d.dh_m - d.oscillation_m + d.amplitude_m <= self.safety.travel_limit_m
            )
            if not isolation_open(reaction, armed=False, trusted=self._bank.control_trusted,
                                  damping=damping):  # fmt: skip
                return LAND_OUTPUTS, _IDLE
            cin = self._control_input(m, damping=True)
            w = min(max(ctl.damper_flow_kg_s(self.params, cin), 0.0), cin.flow_limit_kg_s)
            out = replace(_IDLE, flow_command_kg_s=w)
            return self._valve_outputs(w, m, False, True), out
        return Outputs.safe(), _IDLE

    def _valve_outputs(
        self, flow_kg_s: float, m: Measurements, exciter: bool, isolation: bool
    ) -> Outputs:
        # ValveModel.opening_for_flow at this cycle's pressures, with the full-open flow it
        # would compute (the same arguments) taken from the cycle
        if flow_kg_s <= 0.0:
            opening = 0.0
        else:
            w_max = self._limit_kg_s
            opening = 1.0 if w_max <= 0.0 else self.valve.opening_for_fraction(flow_kg_s / w_max)
        # positional: valve_opening, valve_enable, bleed_energised, exciter_enable, beacon,
        # supply_isolation_open
        return Outputs(opening, True, False, exciter, True, isolation)

    def _report(
        self,
        now_ns: int,
        dt_ns: int,
        m: Measurements,
        out: ctl.ControlOutput,
        outputs: Outputs,
        faults: tuple[str, ...],
        results: tuple[CommandResult, ...],
        t0: int,
        events: list[SafetyEvent],
        action: Action,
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
        d = self._est.d
        trips = self._bank.active_names
        # positional, in the field order (cheaper than 41 keywords): seq … events
        return CycleReport(
            self._seq,  # seq
            now_ns,  # t_ns
            dt_ns,  # dt_ns
            sup.state,  # state
            self._mode,  # mode
            h,  # height_m
            cmd_m,  # height_command_m
            self._h_design_m + self._target_m,  # height_target_m
            h - cmd_m,  # height_error_m
            m.spring_pressure_gauge_pa,  # pressure_gauge_pa
            m.supply_pressure_gauge_pa,  # supply_pressure_gauge_pa
            outputs.valve_opening,  # valve_command
            m.valve_position,  # valve_position
            out.flow_command_kg_s,  # flow_command_kg_s
            self._limit_kg_s,  # flow_limit_kg_s
            outputs.bleed_open,  # bleed_open
            outputs.supply_isolation_open,  # isolation_open
            outputs.exciter_enable,  # exciter_enabled
            sup.exciter_requested,  # exciter_requested
            out.error_v,  # error_v
            out.e0_command_v,  # e0_command_v
            cs.integral_vs if cs is not None else 0.0,  # integral_vs
            out.gain_scale,  # gain_scale
            out.feedforward_kg_s,  # feedforward_kg_s
            self._weight_rate_n_s,  # weight_rate_n_s
            out.saturated,  # saturated
            m.io_errors,  # io_errors
            faults + trips if faults else trips,  # faults
            results,  # results
            self.exec_clock() - t0,  # exec_ns
            trips,  # trips
            _ACTION_LABEL[action],  # safety_action
            _REACTION_VALUE[self._reaction],  # reaction
            cs.lift_phase if cs is not None else 0,  # lift_phase
            d.weight_est_n,  # weight_estimate_n
            d.weight_rate_est_n_s,  # weight_rate_estimate_n_s
            d.gas_residual_m,  # gas_residual_m
            d.leak_m2_s,  # leak_m2_s
            d.temperature_k,  # gas_temperature_k
            d.amplitude_m,  # bounce_amplitude_m
            tuple(events) if events else (),  # events
        )

    def _failed(
        self, now_ns: int, dt_ns: int, t0: int, why: str, commands: Sequence[Command]
    ) -> CycleReport:
        """A port or a stage raised: what the cycle knows is lost (tripped as ``node_lost``,
        vent, on reset, with ``why`` naming the stage and the exception)."""
        sup = self._sup
        ev = self._bank.force("node_lost", now_ns, why)
        if sup.state is not State.FAULT:
            self._clear_commands()
        sup.trip(ev.action)
        sup.latched = Action.VENT
        self._ctl = None
        self._last_out = _IDLE
        self._reaction = Reaction.VENT
        self._last_outputs = Outputs.safe()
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
            bleed_open=True, isolation_open=False, exciter_enabled=False,
            exciter_requested=False, error_v=0.0, e0_command_v=0.0, integral_vs=0.0,
            gain_scale=1.0, feedforward_kg_s=0.0, weight_rate_n_s=self._weight_rate_n_s,
            saturated=False, io_errors=0, faults=(why,), results=results,
            exec_ns=self.exec_clock() - t0, trips=self._bank.active_names,
            safety_action=Action.VENT.label, reaction=Reaction.VENT.value, events=events,
        )  # fmt: skip


_IDLE = ctl.ControlOutput(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, False)
# Hot-path lookups, computed once: Reaction.controlling, Action.label, Reaction.value, the
# actions some context rule names (choose_reaction returns the base reaction for the others)
_CONTROLLING = frozenset(r for r in Reaction if r.controlling)
_CONTROLLING_MODES = frozenset((Mode.TYPE0, Mode.TYPE1))
_ACTION_LABEL = {a: a.label for a in Action}
_REACTION_VALUE = {r: r.value for r in Reaction}
_RULED_ACTIONS = frozenset(rule.action for rule in CONTEXT_RULES)
