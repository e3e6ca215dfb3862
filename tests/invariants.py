"""Safety invariants checked on every cycle of a lockstep run against the plant's truth.

Used by the safety scenarios (tests/test_safety_scenarios.py) and the random-sequence tests
(tests/test_random_safety.py, benchmarks/bench_random_safety.py):

1. no supply valve opening (valve command > 0 with the isolation valve open) while the E-stop
   chain is open, or while the personnel zone is breached and the spring is above the personnel
   pressure;
2. while armed, no contact with a stop faster than ``contact_speed_max`` (20 mm/s);
3. the spring pressure never above the relief set-point (the configured maximum the software
   must keep below; the relief valves are the hardware behind it);
4. after a trip the outputs are that trip's reaction until a reset (the reaction reported, and
   outputs that match it: vent de-energised, hold sealed, land and continued control without
   the exciter);
5. a reset never arms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from airspring_rt.app.lockstep import LockstepRunner
from airspring_rt.commands import CommandKind
from airspring_rt.cycle import CycleReport, State
from airspring_rt.io import Outputs
from airspring_rt.safety.actions import HOLD_OUTPUTS

CONTACT_SPEED_MAX_M_S = 0.020


@dataclass
class Invariants:
    contact_speed_max_m_s: float = CONTACT_SPEED_MAX_M_S
    violations: list[tuple[float, str]] = field(default_factory=list)
    contacts: list[tuple[float, float, bool]] = field(default_factory=list)  # t, speed, armed
    _in_contact: bool | None = None
    _was_state: State | None = None
    max_pressure_pa: float = 0.0

    def _bad(self, t_s: float, what: str) -> None:
        if len(self.violations) < 50:
            self.violations.append((round(t_s, 3), what))

    def __call__(self, run: LockstepRunner, r: CycleReport) -> None:
        cfg = run.scn.cfg
        st = run.stand.state
        p_atm = cfg.air.atmospheric_pressure_abs_pa
        t = r.t_ns * 1e-9
        out: Outputs = run.cycle._last_outputs
        estop_ok, zone_clear = run.plant_inputs()
        p_true = st.pressure_abs_pa - p_atm
        self.max_pressure_pa = max(self.max_pressure_pa, p_true)
        opening = out.valve_opening > 0.0 and out.valve_enable and out.supply_isolation_open
        # 1. people and the E-stop
        if not estop_ok and opening:
            self._bad(t, f"valve open ({out.valve_opening:.3f}) with the E-stop pressed")
        if not zone_clear and p_true > cfg.limits.personnel_pressure_gauge_pa and opening:
            self._bad(t, f"valve open with the zone breached at {p_true / 6894.757:.1f} psig")
        # 2. stop contacts
        dh = st.height_m - cfg.spring.design_height_m
        stop = cfg.limits.stop_travel_m
        contact = dh <= -stop or dh >= stop
        if self._in_contact is not None and contact and not self._in_contact:
            v = abs(st.velocity_m_s)
            armed = r.state is State.ARMED
            self.contacts.append((t, v, armed))
            if armed and v > self.contact_speed_max_m_s:
                self._bad(t, f"stop contact at {v * 1e3:.1f} mm/s while armed")
        self._in_contact = contact
        # 3. pressure
        if p_true > cfg.limits.relief.setpoint_gauge_pa:
            self._bad(t, f"spring at {p_true / 6894.757:.1f} psig, above the relief set-point")
        # 4. the reaction in force, in fault
        if r.state is State.FAULT:
            if r.reaction == "control":
                self._bad(t, "in fault with the reaction 'control'")
            if r.reaction == "vent" and out != Outputs.safe():
                self._bad(t, f"reaction vent but outputs {out}")
            if r.reaction == "hold" and out != HOLD_OUTPUTS:
                self._bad(t, f"reaction hold but outputs {out}")
            if out.exciter_enable:
                self._bad(t, "exciter enabled in fault")
            if r.reaction == "land" and not out.bleed_open:
                self._bad(t, "landing with the bleed closed")
        # 5. a reset never arms
        kinds = {res.command.kind for res in r.results}
        if (
            CommandKind.RESET in kinds
            and CommandKind.ARM not in kinds
            and r.state is State.ARMED
            and self._was_state is not State.ARMED
        ):
            self._bad(t, "a reset armed the stand")
        self._was_state = r.state
