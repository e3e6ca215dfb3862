"""Lockstep virtual-time runner: the real control cycle against the simulated plant, one cycle
then one plant period, as fast as the CPU allows. Deterministic: nothing depends on the wall
clock except the measured execution times in the reports.

Used by ``airspringctl scenario run``, by the closed-loop tests and by the benchmarks.
"""

from __future__ import annotations

import dataclasses
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from airspring_rt.app.scenario import Action, Scenario
from airspring_rt.app.simrig import SimCanopenRig, SimCanRig, build_sim_can
from airspring_rt.cycle import Command, CommandKind, ControlCycle, CycleReport, Mode, State
from airspring_rt.io import IoPort
from drivers.recorder import McapRecorder, schema_for_fields
from sim_plant.stand import DirectIo, SimulatedStand

CYCLE_TOPIC = "/airspring/cycle"
PLANT_TOPIC = "/sim/plant"
EVENTS_TOPIC = "/airspring/events"

# Per-cycle columns kept in memory for metrics, plots and tests (SI).
COLUMNS = (
    "t_s", "height_m", "height_command_m", "height_target_m", "height_error_m",
    "pressure_gauge_pa", "valve_command", "valve_position", "flow_command_kg_s",
    "weight_n", "true_height_m", "true_pressure_gauge_pa", "exciter_enabled", "bleed_open",
    "armed", "mode_sealed", "exec_ns", "integral_vs", "feedforward_kg_s", "saturated",
    "io_errors", "true_velocity_m_s", "isolation_open", "fault", "weight_rate_n_s",
)  # fmt: skip

#: Called after every cycle with the runner and the cycle's report (tests check invariants).
Observer = Callable[["LockstepRunner", CycleReport], None]

_REPORT_FIELDS = {
    f.name: f.type for f in dataclasses.fields(CycleReport) if f.name not in ("results",)
}


def _report_schema() -> dict[str, Any]:
    hints = typing.get_type_hints(CycleReport)
    fields: dict[str, Any] = {}
    for name in _REPORT_FIELDS:
        tp = hints[name]
        if name == "faults":
            fields[name] = list[str]
        else:
            fields[name] = tp
    return schema_for_fields(fields, title="airspring.CycleReport")


_PLANT_SCHEMA = schema_for_fields(
    {
        "t_ns": int, "height_m": float, "velocity_m_s": float, "pressure_gauge_pa": float,
        "weight_n": float, "air_mass_kg": float, "valve_position": float, "valve_command": float,
        "bleed_open": bool, "exciter_force_n": float, "supply_pressure_gauge_pa": float,
        "supply_isolation_open": bool,
    },
    title="airspring.sim.PlantTruth",
)  # fmt: skip
_EVENT_SCHEMA = schema_for_fields(
    {"t_ns": int, "t_s": float, "kind": str, "name": str, "detail": str},
    title="airspring.Event",
)


def report_to_dict(r: CycleReport) -> dict[str, Any]:
    d = {name: getattr(r, name) for name in _REPORT_FIELDS}
    d["state"] = r.state.value
    d["mode"] = r.mode.value
    d["faults"] = list(r.faults)
    return d


@dataclass
class RunResult:
    scenario: Scenario
    columns: dict[str, np.ndarray]
    events: list[dict[str, Any]]
    commands: list[dict[str, Any]]
    final: dict[str, Any]
    wall_s: float
    cycles: int
    extra: dict[str, Any] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return self.columns[name]

    def window(self, t0_s: float, t1_s: float) -> np.ndarray:
        t = self.columns["t_s"]
        return (t >= t0_s) & (t <= t1_s)


@dataclass
class _Pending:
    t_ns: int
    command: Command
    label: str


class LockstepRunner:
    """Runs one scenario. ``make_io`` builds the I/O port around the simulated stand (direct
    by default; the CAN issue plugs the simulated ECUs in here)."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        make_io: Callable[[SimulatedStand], IoPort] | None = None,
        recorder: McapRecorder | None = None,
        observers: tuple[Observer, ...] = (),
    ) -> None:
        self.scn = scenario
        cfg = scenario.cfg
        self.stand = SimulatedStand(cfg, scenario.weight_n, scenario.start)  # type: ignore[arg-type]
        self.rig: SimCanRig | SimCanopenRig | None = None
        if make_io is not None:
            self.io: IoPort = make_io(self.stand)
        elif scenario.io == "can":
            seed = cfg.sim.seed if cfg.sim is not None else 0
            self.rig = build_sim_can(cfg, self.stand, seed=seed, transport="inprocess")
            self.io = self.rig.io
        else:
            self.io = DirectIo(self.stand)
        self.cycle = ControlCycle(cfg, self.io, time.perf_counter_ns)
        self.recorder = recorder
        self.observers = observers
        self.period_ns = cfg.control.period_ns
        self.events: list[dict[str, Any]] = []
        self.commands: list[dict[str, Any]] = []
        self._pending: list[_Pending] = []
        self._stall_until_ns = -1  # ``stall``: the cycle does not run before this time
        self._pending_cmds: list[Command] = []  # commands that arrived during a stall
        self._seq = 0
        if recorder is not None:
            recorder.register(CYCLE_TOPIC, "airspring.CycleReport", _report_schema())
            recorder.register(PLANT_TOPIC, "airspring.sim.PlantTruth", _PLANT_SCHEMA)
            recorder.register(EVENTS_TOPIC, "airspring.Event", _EVENT_SCHEMA)

    def plant_inputs(self) -> tuple[bool, bool]:
        """(E-stop chain ok, personnel zone clear) as the stand's input circuits are now."""
        src: Any = self.rig.ecus if self.rig is not None else self.io
        return bool(getattr(src, "estop_ok", True)), bool(getattr(src, "zone_clear", True))

    # -- timeline -------------------------------------------------------------------------

    def _event(self, t_ns: int, kind: str, name: str, detail: str) -> None:
        ev = {"t_ns": t_ns, "t_s": t_ns * 1e-9, "kind": kind, "name": name, "detail": detail}
        self.events.append(ev)
        if self.recorder is not None:
            self.recorder.write(EVENTS_TOPIC, t_ns, ev)

    def _command(self, kind: CommandKind, value: float = 0.0, mode: Mode | None = None) -> Command:
        self._seq += 1
        return Command(kind, value, mode, source="scenario", seq=self._seq)

    def _apply_action(self, a: Action, t_ns: int) -> list[tuple[Command, str]]:
        """Plant-side actions happen here; controller-side ones become commands."""
        st = self.stand
        args = a.args
        do = a.do
        simple = {
            "arm": CommandKind.ARM, "disarm": CommandKind.DISARM, "reset": CommandKind.RESET,
            "exciter_request": CommandKind.EXCITER_REQUEST,
            "exciter_release": CommandKind.EXCITER_RELEASE,
        }  # fmt: skip
        if do in simple:
            return [(self._command(simple[do]), do)]
        if do == "mode":
            return [(self._command(CommandKind.MODE, mode=Mode(args["value"])), do)]
        if do == "step":
            return [(self._command(CommandKind.STEP, args["value"]), do)]
        if do == "set_height":
            return [(self._command(CommandKind.SET_HEIGHT, args["value"]), do)]
        if do == "weight_rate":
            return [(self._command(CommandKind.WEIGHT_RATE, args["value"]), do)]
        out: list[tuple[Command, str]] = []
        detail = "applied to the simulated plant"
        if do == "weight_ramp":
            w = st.state.weight_n
            target = args["to"]
            rate = -args["rate"] if target < w else args["rate"]
            st.set_weight_ramp(rate, target)
            if args.get("inform", True):
                out.append((self._command(CommandKind.WEIGHT_RATE, rate), do))
                end = t_ns + round(abs(target - w) / args["rate"] * 1e9)
                self._pending.append(
                    _Pending(end, self._command(CommandKind.WEIGHT_RATE, 0.0), "weight_ramp_end")
                )
            detail = f"weight {w:.0f} N -> {target:.0f} N at {rate:.1f} N/s"
        elif do == "exciter":
            st.set_exciter(args["force"], args["frequency"])
            if args.get("request", True):
                kind = (
                    CommandKind.EXCITER_REQUEST
                    if args["force"] > 0
                    else CommandKind.EXCITER_RELEASE
                )
                out.append((self._command(kind), do))
            detail = f"exciter {args['force']:.1f} N at {args['frequency']:.2f} Hz"
        elif do == "force_pulse":
            st.add_pulse(args["force"], args["duration"])
            detail = f"pulse {args['force']:.1f} N for {args['duration'] * 1e3:.1f} ms"
        elif do == "supply":
            st.set_supply_pressure(args["pressure"])
            detail = f"supply pressure {args['pressure']:.0f} Pa gauge"
        elif do == "stall":
            self._stall_until_ns = t_ns + round(args["duration"] * 1e9)
            detail = f"control loop stalled for {args['duration'] * 1e3:.0f} ms"
        elif do == "fault":
            st.faults.set(args["name"], args.get("value"))
            detail = f"fault {args['name']} on" + (
                f" ({args['value']:g})" if "value" in args else ""
            )
        elif do == "clear_fault":
            st.faults.clear(args["name"])
            detail = f"fault {args['name']} cleared"
        elif do == "input":
            io = self.io
            name, value = args["name"], args["value"]
            inputs: Any = self.rig.ecus if self.rig is not None else io
            if isinstance(io, DirectIo) or self.rig is not None:
                if name == "estop":
                    inputs.estop_ok = value == "released"
                else:
                    inputs.zone_clear = value == "clear"
            detail = f"{name} {value}"
        self.commands.append(
            {"t_s": t_ns * 1e-9, "do": do, "accepted": True, "reason": detail, "line": a.line}
        )
        self._event(t_ns, "plant", do, detail)
        return out

    # -- the run --------------------------------------------------------------------------

    #: ``io: can``: nodes boot and report "operational" in their next heartbeat after the first
    #: command; this long before t = 0 the runner exchanges frames with the plant held still.
    WARM_UP_NS = 200_000_000

    def _warm_up(self) -> None:
        """The nodes and the driver handshake before the scenario's t = 0 (the daemon does the
        same at start-up): the cycle runs disarmed, the nodes take its (safe) commands, the
        plant is held in its initial state so the scenario starts from the same physical state
        as with ``io: direct``; nothing is recorded."""
        rig = self.rig
        assert rig is not None
        period = self.period_ns
        for k in range(self.WARM_UP_NS // period, 0, -1):
            t = -k * period
            rig.before_cycle(t)
            r = self.cycle.run(t, ())
            rig.after_cycle(t, r.state.value, r.mode.value)

    def run(self) -> RunResult:
        scn = self.scn
        period = self.period_ns
        n_cycles = round(scn.duration_s * 1e9 / period) + 1
        dt_s = period * 1e-9
        actions = list(scn.timeline)
        ai = 0
        # one row per cycle, in COLUMNS order (split into columns at the end)
        rows: list[tuple[float, ...]] = []
        append_row = rows.append
        rec = self.recorder
        last_state: State | None = None
        last_mode: Mode | None = None
        labels: dict[int, tuple[str, int | None]] = {}
        p_atm = self.stand.params.atmospheric_pressure_abs_pa
        if self.rig is not None:
            self._warm_up()
        wall0 = time.perf_counter()
        r: CycleReport | None = None
        for k in range(n_cycles):
            t = k * period
            cmds: list[Command] = []
            while ai < len(actions) and actions[ai].t_ns <= t:
                a = actions[ai]
                for c, label in self._apply_action(a, t):
                    labels[c.seq] = (label, a.line)
                    cmds.append(c)
                ai += 1
            due = [p for p in self._pending if p.t_ns <= t] if self._pending else None
            if due:
                self._pending = [p for p in self._pending if p.t_ns > t]
                for p in due:
                    labels[p.command.seq] = (p.label, None)
                    cmds.append(p.command)
            rig = self.rig
            if t < self._stall_until_ns:
                # the loop is stalled: the plant and the simulated nodes go on, nothing else
                if rig is not None:
                    rig.before_cycle(t)  # the nodes' frames queue up on the bus meanwhile
                    rig.ecus.receive(t)
                self._pending_cmds += cmds
                if k < n_cycles - 1:
                    self.stand.advance(dt_s)
                continue
            if self._pending_cmds:
                cmds = [*self._pending_cmds, *cmds]
                self._pending_cmds = []
            if rig is not None:
                rig.before_cycle(t)
            r = self.cycle.run(t, cmds)
            if rig is not None:
                rig.after_cycle(t, r.state.value, r.mode.value)
            for res in r.results:
                label, line = labels.pop(res.command.seq, (res.command.kind.value, None))
                self.commands.append(
                    {"t_s": t * 1e-9, "do": label, "accepted": res.accepted, "reason": res.reason,
                     "line": line}
                )  # fmt: skip
                self._event(
                    t,
                    "command",
                    label,
                    ("accepted: " if res.accepted else "refused: ") + res.reason,
                )
            if r.events:  # (most cycles have none)
                for ev in r.safety_events:  # trip / clear / refused / withdrawn / reset edges
                    self._event(t, ev.kind, ev.name, ev.detail)
            if r.state is not last_state:
                self._event(t, "state", r.state.value, f"state {r.state.value}")
                last_state = r.state
            if r.mode is not last_mode:
                self._event(t, "mode", r.mode.value, f"mode {r.mode.value}")
                last_mode = r.mode
            st = self.stand.state
            truth = self.stand.truth() if rec is not None else None
            armed = r.state is State.ARMED
            append_row((t * 1e-9, r.height_m, r.height_command_m, r.height_target_m,
                    r.height_error_m, r.pressure_gauge_pa, r.valve_command, st.valve_position,
                    r.flow_command_kg_s, st.weight_n, st.height_m, st.pressure_abs_pa - p_atm,
                    float(r.exciter_enabled), float(r.bleed_open), float(armed),
                    float(r.mode is Mode.SEALED), float(r.exec_ns), r.integral_vs,
                    r.feedforward_kg_s, float(r.saturated), float(r.io_errors),
                    st.velocity_m_s, float(r.isolation_open), float(r.state is State.FAULT),
                    r.weight_rate_n_s))  # fmt: skip
            for obs in self.observers:
                obs(self, r)
            if rec is not None:
                rec.write(CYCLE_TOPIC, t, report_to_dict(r))
                rec.write(PLANT_TOPIC, t, truth)
            if k < n_cycles - 1:
                self.stand.advance(dt_s)
        wall = time.perf_counter() - wall0
        if self.rig is not None:
            self.rig.close()
        assert r is not None
        final = {"state": r.state.value, "mode": r.mode.value, "exciter_enabled": r.exciter_enabled}
        return RunResult(
            scenario=scn,
            columns=_columns(rows),
            events=self.events,
            commands=self.commands,
            final=final,
            wall_s=wall,
            cycles=n_cycles,
        )


def _columns(rows: list[tuple[float, ...]]) -> dict[str, np.ndarray]:
    """The per-cycle rows as one float array per column (COLUMNS order)."""
    table = np.array(rows, dtype=float).reshape(len(rows), len(COLUMNS))
    return {c: np.ascontiguousarray(table[:, j]) for j, c in enumerate(COLUMNS)}


def run_scenario(
    scenario: Scenario, out_dir: Path | None = None, observers: tuple[Observer, ...] = ()
) -> RunResult:
    """Run ``scenario``; with ``out_dir``, record ``run.mcap`` there."""
    if out_dir is None:
        return LockstepRunner(scenario, observers=observers).run()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "run.mcap"
    rec = McapRecorder(path, overwrite=True, flush_interval_s=None, fsync=False)
    try:
        result = LockstepRunner(scenario, recorder=rec, observers=observers).run()
    finally:
        rec.close()
    return result
