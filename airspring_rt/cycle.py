"""One control cycle: read → interlocks → supervisor → controller → output shaping → write →
report (ros2_control's read/update/write, DESIGN.md).

:meth:`ControlCycle.run` is called by a runner that owns time (the real-time runner on the
stand, the lockstep runner in simulation) with the current time in integer nanoseconds and the
operator commands that arrived since the last cycle. It never reads a clock for control; the
injected ``exec_clock`` only measures how long the cycle itself took. It never raises: an
exception from a port or a stage becomes a fault and safe outputs.

The supervisor here is deliberately small (disarmed / armed, modes); the interlock issue
replaces it with the declarative interlock table and latched faults.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from airspring_rt import control as ctl
from airspring_rt.config import StandConfig
from airspring_rt.io import IoPort, Measurements, Outputs
from airspring_rt.valve import ValveModel


class State(enum.StrEnum):
    DISARMED = "disarmed"
    ARMED = "armed"
    FAULT = "fault"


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


@dataclass
class _Supervisor:
    state: State = State.DISARMED
    mode: Mode = Mode.TYPE1
    exciter_requested: bool = False
    faults: tuple[str, ...] = ()


@dataclass
class ControlCycle:
    """The cycle and its state. One instance per run; not thread-safe (one runner calls it)."""

    cfg: StandConfig
    io: IoPort
    exec_clock: Callable[[], int]
    params: ctl.ControllerParams = field(init=False)
    valve: ValveModel = field(init=False)
    _sup: _Supervisor = field(init=False, default_factory=_Supervisor)
    _ctl: ctl.ControllerState | None = field(init=False, default=None)
    _target_m: float = field(init=False, default=0.0)  # relative to H
    _weight_rate_n_s: float = field(init=False, default=0.0)
    _last_t_ns: int | None = field(init=False, default=None)
    _seq: int = field(init=False, default=0)
    _last_outputs: Outputs = field(init=False, default_factory=Outputs.safe)
    write_failures: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.params = ctl.ControllerParams.from_config(self.cfg)
        self.valve = ValveModel.from_config(self.cfg)
        self._h_design_m = self.cfg.spring.design_height_m
        self._p_atm = self.cfg.air.atmospheric_pressure_abs_pa

    # -- helpers ------------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self._sup.state

    @property
    def mode(self) -> Mode:
        return self._sup.mode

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

    # -- supervisor (stub) ----------------------------------------------------------------

    def _apply(self, cmd: Command, m: Measurements) -> CommandResult:
        sup = self._sup
        k = cmd.kind
        if k is CommandKind.ARM:
            if sup.state is State.ARMED:
                return CommandResult(cmd, False, "already armed")
            if sup.state is State.FAULT:
                return CommandResult(cmd, False, "in fault: reset first")
            sup.state = State.ARMED
            self._ctl = None  # the controller enters bumplessly on this cycle
            return CommandResult(cmd, True, f"armed in {sup.mode.value}")
        if k is CommandKind.DISARM:
            sup.state = State.DISARMED if sup.state is not State.FAULT else State.FAULT
            sup.exciter_requested = False
            self._ctl = None
            return CommandResult(cmd, True, "disarmed")
        if k is CommandKind.MODE:
            if cmd.mode is None:
                return CommandResult(cmd, False, "no mode given")
            old = sup.mode
            sup.mode = cmd.mode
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
            stop = self.cfg.limits.stop_travel_m
            if not math.isfinite(new) or abs(new) >= stop:
                return CommandResult(
                    cmd,
                    False,
                    f"height command {new * 1e3:.2f} mm outside the stops ±{stop * 1e3:.1f} mm",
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
            if sup.state is not State.ARMED:
                return CommandResult(cmd, False, "exciter needs the stand armed")
            sup.exciter_requested = True
            return CommandResult(cmd, True, "exciter permitted")
        if k is CommandKind.EXCITER_RELEASE:
            sup.exciter_requested = False
            return CommandResult(cmd, True, "exciter released")
        if k is CommandKind.RESET:
            if sup.state is State.FAULT:
                sup.state = State.DISARMED
                sup.faults = ()
                return CommandResult(cmd, True, "fault reset; disarmed")
            return CommandResult(cmd, True, "nothing to reset")
        return CommandResult(cmd, False, f"unknown command {k}")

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
        results = tuple(self._apply(c, m) for c in commands)
        sup = self._sup
        cin = self._control_input(m)
        out = ctl.ControlOutput(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, False)
        outputs = Outputs.safe()
        if sup.state is State.ARMED:
            if self._controlling(sup.mode):
                if self._ctl is None:
                    self._ctl = ctl.enter(self.params, _ctl_mode(sup.mode), cin, self._target_v())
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
                    exciter_enable=sup.exciter_requested,
                    beacon=True,
                )
            elif sup.mode is Mode.SEALED:
                outputs = Outputs(
                    valve_opening=0.0,
                    valve_enable=False,
                    bleed_energised=True,
                    exciter_enable=sup.exciter_requested,
                    beacon=True,
                )
        try:
            self.io.write(outputs, now_ns)
        except Exception as exc:
            self.write_failures += 1
            faults = (f"io.write: {type(exc).__name__}: {exc}",)
        self._last_outputs = outputs
        return self._report(now_ns, dt_ns, m, cin, out, outputs, faults, results, t0)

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
    ) -> CycleReport:
        self._seq += 1
        cs = self._ctl
        h = self._height_m(m.height_v)
        if cs is not None:
            cmd_m = self._height_m(cs.setpoint_v)
        else:
            cmd_m = self._h_design_m + self._target_m
        return CycleReport(
            seq=self._seq,
            t_ns=now_ns,
            dt_ns=dt_ns,
            state=self._sup.state,
            mode=self._sup.mode,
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
            exciter_requested=self._sup.exciter_requested,
            error_v=out.error_v,
            e0_command_v=out.e0_command_v,
            integral_vs=cs.integral_vs if cs is not None else 0.0,
            gain_scale=out.gain_scale,
            feedforward_kg_s=out.feedforward_kg_s,
            weight_rate_n_s=self._weight_rate_n_s,
            saturated=out.saturated,
            io_errors=m.io_errors,
            faults=faults or self._sup.faults,
            results=results,
            exec_ns=self.exec_clock() - t0,
        )

    def _failed(
        self, now_ns: int, dt_ns: int, t0: int, why: str, commands: Sequence[Command]
    ) -> CycleReport:
        self._sup.state = State.FAULT
        self._sup.faults = (why,)
        self._sup.exciter_requested = False
        self._ctl = None
        try:
            self.io.write(Outputs.safe(), now_ns)
        except Exception:  # the nodes' own watchdogs bring the outputs safe when writes fail
            self.write_failures += 1
        results = tuple(CommandResult(c, False, "cycle faulted") for c in commands)
        self._seq += 1
        nan = math.nan
        return CycleReport(
            seq=self._seq, t_ns=now_ns, dt_ns=dt_ns, state=State.FAULT, mode=self._sup.mode,
            height_m=nan, height_command_m=nan, height_target_m=self._h_design_m + self._target_m,
            height_error_m=nan, pressure_gauge_pa=nan, supply_pressure_gauge_pa=nan,
            valve_command=0.0, valve_position=nan, flow_command_kg_s=0.0, flow_limit_kg_s=0.0,
            bleed_open=True, exciter_enabled=False, exciter_requested=False, error_v=0.0,
            e0_command_v=0.0, integral_vs=0.0, gain_scale=1.0, feedforward_kg_s=0.0,
            weight_rate_n_s=self._weight_rate_n_s, saturated=False, io_errors=0,
            faults=(why,), results=results, exec_ns=self.exec_clock() - t0,
        )  # fmt: skip
