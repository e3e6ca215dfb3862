"""Safety invariants checked on every cycle of a lockstep run against the plant's truth.

Used by the safety scenarios (tests/test_safety_scenarios.py) and the random-sequence tests
(tests/test_random_safety.py, benchmarks/bench_random_safety.py):

1. no supply valve opening (valve command > 0 with the isolation valve open) while the E-stop
   chain is open, or while the personnel zone is breached and the spring is above the personnel
   pressure; and, on the plant's side, no air admitted then (the stem open with the isolation
   valve truly open) for longer than :data:`AIR_GRACE_S` (the time the commands take to reach
   the valve through a node, and the stem to close);
2. while armed (in the cycle before the contact or the cycle of it), and through the landing
   that follows a disarm from armed (until the next arm or trip), no contact with a stop
   faster than ``contact_speed_max`` (20 mm/s). The stops are stiff (the contact mode is
   ≈ 50 Hz), so the speed sampled at the first cycle in contact can be a third of the speed of
   the impact; the speed checked is the larger of that sample and the touch-down speed
   extrapolated from the last free sample (its speed, the acceleration over the period before,
   the distance left: u² = u₀² + 2 a d). A landing's contact is not judged while the plant's
   true weight changes faster than the stand's rating (``max_weight_rate_factor ×
   max_drain_rate``, 1,005 lb/s: the bound on any announced rate, see 6) or did so within
   :data:`BEYOND_RATING_HOLD_S`. Disarmed, no loop runs and the landing's outputs (the bleed,
   the bounce damper) carry no weight, so a fill pushes the vented spring down at up to
   ≈ 2 Ẇ/(k_s + k_l) (a ramp's onset on a lightly damped spring) plus the bleed's 2.2 mm/s,
   and the stiff stop returns part of it for a second touch-down: on 8,000 lb, the softest
   spring, 25.6 mm/s at 1,500 lb/s (``tests/test_invariants.py``), 18.6 mm/s at the rating
   (the worst of 25 onsets, 7–13 s; ``tests/scenarios/safety/landing_fill_at_rating_8k.yaml``,
   judged). Such contacts are kept in
   :attr:`Invariants.beyond_rating_contacts`; armed contacts are always judged;
3. the spring pressure never above the relief set-point (the configured maximum the software
   must keep below; the relief valves are the hardware behind it);
4. after a trip the outputs are that trip's reaction until a reset: in fault the action in
   force is at least the highest latching action that tripped since the fault began, the
   reaction is one that action allows (vent: vent; land: land or vent; hold: hold, vent, or
   control without the exciter during a drain), the outputs match the reaction (vent
   de-energised, hold sealed, land with the bleed open, never the exciter), and the stand
   leaves fault only in a cycle with an accepted reset;
5. a reset never arms;
6. no command beyond its bound is in force: the height target inside the set-point bound, the
   announced weight rate inside ``max_weight_rate_factor × max_drain_rate`` (both derived here
   from the config, not from the controller's bounds table), and neither a weight rate nor an
   exciter request outside the armed state (they are cleared on trip, disarm and reset);
7. the supply isolation valve (the command) open only while a loop commands the control valve
   (``actions.ISOLATION_RULE``, checked here from the state, the reaction and the truth): armed
   in a controlling reaction; in fault only the hold that keeps controlling through a drain
   (``control_no_exciter``); a landing only while the vehicle truly bounces (its true speed
   above :data:`LAND_MOVING_M_S` within the last :data:`LAND_MOVING_HOLD_S` — the damper's
   envelope decays and the landing waits a bounce period still before it closes). Never while
   disarmed otherwise, held or vented.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from airspring_rt.app.lockstep import LockstepRunner
from airspring_rt.commands import CommandKind
from airspring_rt.cycle import CycleReport, State
from airspring_rt.io import Outputs
from airspring_rt.safety.actions import HOLD_OUTPUTS, Action

CONTACT_SPEED_MAX_M_S = 0.020
#: A landing's vehicle that moves slower than this (the bleed's descent is 2.2 mm/s) for this
#: long has no bounce for the damper: the isolation valve must be closed by then.
LAND_MOVING_M_S = 0.003
LAND_MOVING_HOLD_S = 2.0
#: A landing's contact is not judged within this long of the plant's true weight changing
#: faster than the stand's rating (2.): the bounce the fill's onset leaves rings for a few
#: periods (0.47–0.60 s at 8,000–100,000 lb) before the landing's damper has taken it out.
BEYOND_RATING_HOLD_S = 2.0
CONTROLLING = frozenset({"control", "control_no_exciter", "damp"})
AIR_GRACE_S = 0.1
PSI_PA = 6894.757293168

#: In fault: the reactions each latched action allows (the context rules may soften a hold
#: into control without the exciter during a drain, or harden anything into a vent).
ALLOWED_REACTIONS: dict[Action, frozenset[str]] = {
    Action.VENT: frozenset({"vent"}),
    Action.LAND: frozenset({"land", "vent"}),
    Action.HOLD: frozenset({"hold", "vent", "control_no_exciter"}),
}


@dataclass
class Invariants:
    contact_speed_max_m_s: float = CONTACT_SPEED_MAX_M_S
    violations: list[tuple[float, str]] = field(default_factory=list)
    contacts: list[tuple[float, float, bool]] = field(default_factory=list)  # t, speed, armed
    max_pressure_pa: float = 0.0
    _in_contact: bool | None = None
    _was_state: State | None = None
    _free: tuple[float, float] | None = None  # last free sample: (Δh, velocity)
    _free_before: float | None = None  # the velocity one period before it
    _landing: bool = False  # disarmed from armed: the landing reaction (then the bleed) lands it
    _latched: Action = Action.NONE  # highest latching action tripped in this fault
    _air_since_s: float | None = None  # when air began to be admitted under a hazard
    _fast_at_s: float = -math.inf  # the vehicle last moved faster than LAND_MOVING_M_S
    isolation_land_s: float = 0.0  # the longest a landing kept the isolation valve open
    _land_iso_since_s: float | None = None
    #: landing contacts not judged (2.): t, speed, the true weight rate (N/s) beyond the rating
    beyond_rating_contacts: list[tuple[float, float, float]] = field(default_factory=list)
    _weight_prev: tuple[float, float] | None = None  # t, the plant's true weight (N)
    _beyond_rating_at_s: float = -math.inf  # the true weight last changed beyond the rating
    _beyond_rating_rate_n_s: float = 0.0  # ... at this rate

    _kinds: dict[str, int] = field(default_factory=dict)  # violations kept, by kind

    def _bad(self, t_s: float, what: str) -> None:
        """Keep the first 5 of each kind (the text without its figures), 50 in all."""
        kind = "".join(ch for ch in what if not ch.isdigit())[:40]
        n = self._kinds.get(kind, 0)
        if n < 5 and len(self.violations) < 50:
            self.violations.append((round(t_s, 3), what))
        self._kinds[kind] = n + 1

    def __call__(self, run: LockstepRunner, r: CycleReport) -> None:
        cfg = run.scn.cfg
        st = run.stand.state
        p_atm = cfg.air.atmospheric_pressure_abs_pa
        t = r.t_ns * 1e-9
        out: Outputs = run.cycle._last_outputs
        estop_ok, zone_clear = run.plant_inputs()
        p_true = st.pressure_abs_pa - p_atm
        self.max_pressure_pa = max(self.max_pressure_pa, p_true)
        # 1. people and the E-stop
        opening = out.valve_opening > 0.0 and out.valve_enable and out.supply_isolation_open
        zone_hazard = not zone_clear and p_true > cfg.limits.personnel_pressure_gauge_pa
        if not estop_ok and opening:
            self._bad(t, f"valve open ({out.valve_opening:.3f}) with the E-stop pressed")
        if zone_hazard and opening:
            self._bad(t, f"valve open with the zone breached at {p_true / PSI_PA:.1f} psig")
        admitting = st.valve_position > 0.01 and run.stand.inputs.supply_isolation_open
        if admitting and (not estop_ok or zone_hazard):
            if self._air_since_s is None:
                self._air_since_s = t
            elif t - self._air_since_s > AIR_GRACE_S + 1e-9:
                why = "the E-stop pressed" if not estop_ok else "the zone breached"
                self._bad(
                    t,
                    f"plant admits air (stem {st.valve_position:.3f}, isolation open) with {why} "
                    f"for {(t - self._air_since_s) * 1e3:.0f} ms",
                )
        else:
            self._air_since_s = None
        # 2. stop contacts
        s = cfg.safety
        rate_max = s.max_weight_rate_factor * cfg.vehicle.max_drain_rate_n_s
        if self._weight_prev is not None and t > self._weight_prev[0]:
            w_rate = (st.weight_n - self._weight_prev[1]) / (t - self._weight_prev[0])
            if abs(w_rate) > rate_max * (1 + 1e-9):
                self._beyond_rating_at_s = t
                self._beyond_rating_rate_n_s = w_rate
        self._weight_prev = (t, st.weight_n)
        if r.state is not State.DISARMED:
            self._landing = False
        elif self._was_state is State.ARMED:
            self._landing = True
        dh = st.height_m - cfg.spring.design_height_m
        stop = cfg.limits.stop_travel_m
        contact = dh <= -stop or dh >= stop
        if self._in_contact is not None and contact and not self._in_contact:
            v = abs(st.velocity_m_s)
            if self._free is not None:
                dh0, v0 = self._free
                dt = run.period_ns * 1e-9
                a0 = 0.0 if self._free_before is None else (v0 - self._free_before) / dt
                up = dh >= stop
                u0, a, d = (v0, a0, stop - dh0) if up else (-v0, -a0, dh0 + stop)
                u2 = u0 * u0 + 2.0 * a * max(d, 0.0)
                if u0 > 0.0 and u2 > 0.0:
                    v = max(v, math.sqrt(u2))
            armed = r.state is State.ARMED or self._was_state is State.ARMED
            self.contacts.append((t, v, armed))
            beyond = t - self._beyond_rating_at_s <= BEYOND_RATING_HOLD_S + 1e-9
            if self._landing and not armed and beyond:
                self.beyond_rating_contacts.append((t, v, self._beyond_rating_rate_n_s))
            elif (armed or self._landing) and v > self.contact_speed_max_m_s:
                why = "while armed" if armed else "landing after a disarm"
                self._bad(t, f"stop contact at {v * 1e3:.1f} mm/s {why}")
        if contact:
            self._free = None
            self._free_before = None
        else:
            self._free_before = None if self._free is None else self._free[1]
            self._free = (dh, st.velocity_m_s)
        self._in_contact = contact
        # 3. pressure
        if p_true > cfg.limits.relief.setpoint_gauge_pa:
            self._bad(t, f"spring at {p_true / PSI_PA:.1f} psig, above the relief set-point")
        # 4. the reaction in force, in fault, until a reset
        kinds = {res.command.kind for res in r.results}
        reset_ok = any(res.command.kind is CommandKind.RESET and res.accepted for res in r.results)
        if self._was_state is State.FAULT and r.state is not State.FAULT and not reset_ok:
            self._bad(t, f"left fault for {r.state.value} without an accepted reset")
        if r.state is not State.FAULT:
            self._latched = Action.NONE
        else:
            for ev in r.safety_events:
                if ev.kind == "trip":
                    act = Action[ev.action.upper()]
                    if act.latches:
                        self._latched = max(self._latched, act)
            in_force = Action[r.safety_action.upper()]
            if in_force < self._latched:
                self._bad(
                    t, f"in fault the action is {in_force.label}, below the tripped "
                    f"{self._latched.label}"
                )  # fmt: skip
            allowed = ALLOWED_REACTIONS.get(max(in_force, self._latched))
            if allowed is not None and r.reaction not in allowed:
                self._bad(t, f"in fault ({in_force.label}) with the reaction {r.reaction!r}")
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
        if (
            CommandKind.RESET in kinds
            and CommandKind.ARM not in kinds
            and r.state is State.ARMED
            and self._was_state is not State.ARMED
        ):
            self._bad(t, "a reset armed the stand")
        # 6. the commands in force are inside their bounds
        reach = s.travel_limit_fraction * stop - s.setpoint_margin_m
        target = r.height_target_m - cfg.spring.design_height_m
        if not abs(target) <= reach * (1 + 1e-9):
            self._bad(t, f"height target {target * 1e3:+.2f} mm from H, beyond the bound")
        if not abs(r.weight_rate_n_s) <= rate_max * (1 + 1e-9):
            self._bad(t, f"weight rate {r.weight_rate_n_s:.6g} N/s in force, beyond the bound")
        if r.state is not State.ARMED and r.weight_rate_n_s != 0.0:
            self._bad(t, f"weight rate {r.weight_rate_n_s:.6g} N/s in force while {r.state.value}")
        if r.state is not State.ARMED and r.exciter_requested:
            self._bad(t, f"exciter request standing while {r.state.value}")
        # 7. the supply isolation valve
        if abs(st.velocity_m_s) > LAND_MOVING_M_S:
            self._fast_at_s = t
        if out.supply_isolation_open:
            if r.reaction == "land":
                if self._land_iso_since_s is None:
                    self._land_iso_since_s = t
                self.isolation_land_s = max(self.isolation_land_s, t - self._land_iso_since_s)
            else:
                self._land_iso_since_s = None
            if r.reaction in CONTROLLING:
                ok = r.state is State.ARMED or (
                    r.state is State.FAULT and r.reaction == "control_no_exciter"
                )
            elif r.reaction == "land":
                ok = t - self._fast_at_s <= LAND_MOVING_HOLD_S
            else:
                ok = False
            if not ok:
                self._bad(t, f"isolation valve open in {r.state.value} ({r.reaction})")
        else:
            self._land_iso_since_s = None
        self._was_state = r.state
