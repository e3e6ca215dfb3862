"""Closed-loop safety scenarios (tests/scenarios/safety/*.yaml): every interlock tripped through
the plant, a fault injection or a rogue sender on the bus, each through both I/O paths (in
memory and over CAN), with the safety invariants of :mod:`tests.invariants` checked on every
cycle against the plant's truth, and the scenario's own ``expect:``:

``trip`` (a name, or a list of which the first to trip counts), ``action`` (its row's action),
``stimulus`` + ``within`` (the detection time the scenario holds it to), ``final_state``,
``latched_until`` (the trip's outputs hold until then), ``no_trips``, ``trips_only`` (no trip
outside the list), ``trips_include``, ``refused`` (commands that must have been refused),
``pressure_max`` / ``final_pressure_max`` (truth), ``true_height_max`` / ``true_height_min``
(relative to H, truth).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import numpy as np
import pytest

from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import load_scenario
from airspring_rt.app.units import parse_quantity
from airspring_rt.safety.params import SafetyParams
from airspring_rt.safety.table import build_table
from tests.conftest import IN_M, ROOT
from tests.invariants import Invariants

SAFETY = ROOT / "tests" / "scenarios" / "safety"
IO_PATHS = ["direct", "can"]
CAN_ONLY = {
    "rogue_adc_forged.yaml", "rogue_adc_replay.yaml", "rogue_valve_in_fault.yaml",
    "rogue_adc_tracking.yaml",
}  # fmt: skip
SCENARIOS = sorted(p.name for p in SAFETY.glob("*.yaml"))

_CACHE: dict[tuple[str, str], tuple[RunResult, Invariants]] = {}


def _run(name: str, io: str = "direct") -> tuple[RunResult, Invariants]:
    key = (name, io)
    if key not in _CACHE:
        scn = load_scenario(SAFETY / name)
        inv = Invariants()
        _CACHE[key] = (run_scenario(dataclasses.replace(scn, io=io), observers=(inv,)), inv)
    return _CACHE[key]


def _events(r: RunResult, kind: str, name: str | None = None) -> list[dict[str, Any]]:
    return [e for e in r.events if e["kind"] == kind and (name is None or e["name"] == name)]


def _first(r: RunResult, kind: str, name: str) -> float:
    ev = _events(r, kind, name)
    assert ev, f"no {kind} event for {name}: {[e for e in r.events if e['kind'] != 'plant']}"
    return float(ev[0]["t_s"])


def _at(r: RunResult, col: str, t_s: float) -> float:
    t = r.columns["t_s"]
    return float(r.columns[col][int(np.searchsorted(t, t_s - 1e-9))])


def _cmd(r: RunResult, do: str, t_s: float) -> dict[str, Any]:
    for c in r.commands:
        if c["do"] == do and abs(float(c["t_s"]) - t_s) < 1e-6:
            return c
    raise AssertionError(f"no {do} command at {t_s} s")


def _assert_outputs(r: RunResult, action: str, t0: float, t1: float) -> None:
    """Outputs from t0 to t1 are the action's safe outputs."""
    sel = r.window(t0, t1)
    assert sel.any()
    if action == "vent":
        assert r.columns["valve_command"][sel].max() == 0.0
        assert r.columns["bleed_open"][sel].min() == 1.0
        assert r.columns["exciter_enabled"][sel].max() == 0.0
        assert r.columns["isolation_open"][sel].max() == 0.0
    elif action == "hold":
        assert r.columns["exciter_enabled"][sel].max() == 0.0
    elif action == "land":
        assert r.columns["bleed_open"][sel].min() == 1.0
        assert r.columns["exciter_enabled"][sel].max() == 0.0
    elif action in ("withdraw_exciter", "damp"):
        assert r.columns["exciter_enabled"][sel].max() == 0.0


def _cases() -> list[Any]:
    out = []
    for name in SCENARIOS:
        for io in IO_PATHS:
            if name in CAN_ONLY and io == "direct":
                continue
            out.append(pytest.param(name, io, id=f"{name}-{io}"))
    return out


@pytest.mark.parametrize(("name", "io"), _cases())
def test_safety_scenario(name: str, io: str) -> None:
    r, inv = _run(name, io)
    exp = r.scenario.expect
    cfg = r.scenario.cfg
    table = {il.name: il for il in build_table(SafetyParams.from_config(cfg))}
    # the invariants, every cycle
    assert inv.violations == [], inv.violations
    trips = [e["name"] for e in _events(r, "trip")]
    if "final_state" in exp:
        assert r.final["state"] == exp["final_state"], [e for e in r.events if e["kind"] == "trip"]
    if exp.get("no_trips"):
        assert trips == [], trips
    if "trips_only" in exp:
        assert set(trips) <= set(exp["trips_only"]), trips
    for name_ in exp.get("trips_include", ()):
        assert name_ in trips, (name_, trips)
    for do in exp.get("refused", ()):
        assert any(c["do"] == do and not c["accepted"] for c in r.commands), do
    h = (r.columns["true_height_m"] - cfg.spring.design_height_m) / IN_M
    if "true_height_max" in exp:
        assert h.max() <= parse_quantity(exp["true_height_max"], "m") / IN_M + 1e-9, h.max()
    if "true_height_min" in exp:
        assert h.min() >= parse_quantity(exp["true_height_min"], "m") / IN_M - 1e-9, h.min()
    p = r.columns["true_pressure_gauge_pa"]
    if "pressure_max" in exp:
        assert p.max() <= parse_quantity(exp["pressure_max"], "Pa", pressure_kind="gauge")
    if "final_pressure_max" in exp:
        assert p[-1] <= parse_quantity(exp["final_pressure_max"], "Pa", pressure_kind="gauge")
    want = exp.get("trip")
    if want is None:
        return
    names = [want] if isinstance(want, str) else list(want)
    first = next((n for n in trips if n in names), None)
    assert first is not None, (names, trips)
    t_trip = _first(r, "trip", first)
    if "action" in exp:
        assert table[names[0]].action.label == exp["action"], (names[0], exp["action"])
    if "stimulus" in exp:
        dt = t_trip - parse_quantity(exp["stimulus"], "s")
        within = parse_quantity(exp["within"], "s")
        assert 0.0 <= dt <= within + 1e-9, (name, first, dt)
    action = table[first].action.label
    t_end = (
        parse_quantity(exp["latched_until"], "s")
        if "latched_until" in exp
        else r.scenario.duration_s
    )
    if action == "vent":
        _assert_outputs(r, "vent", t_trip, t_end - 1e-3)
        assert _at(r, "armed", t_trip) == 0.0
    elif action in ("hold", "land"):
        _assert_outputs(r, action, t_trip, t_trip + 0.05)
        assert _at(r, "armed", t_trip) == 0.0
    else:
        _assert_outputs(r, action, t_trip, t_trip + 0.1)


#: Scenarios whose physics no output beats, with the contact speed each may reach (m/s) and
#: why: a bound still, so a change that makes them worse fails.
PHYSICS_LIMITED: dict[str, tuple[float, str]] = {
    "valve_no_effect_growing_leak.yaml": (
        0.040,
        "a leak grown to 15 K_N, beyond the valve's capacity: after travel_limit nothing "
        "carries the vehicle and the leak empties the spring (36.4 mm/s measured)",
    ),
}


def test_every_stop_contact_is_slow_in_every_state() -> None:
    """Beyond the invariant (armed): after a trip too, the vehicle reaches its stops at a
    bounded speed in every scenario, through both paths. The drains the paper's undersized
    nozzle cannot follow still push the vehicle onto the upper stop after travel_limit (no
    output can prevent it; docs/SAFETY.md), but slowly: 1.2–2.7 mm/s measured. A leak beyond
    the valve's capacity is bounded at its own :data:`PHYSICS_LIMITED` speed."""
    fast = {}
    for name, io in ((c.values[0], c.values[1]) for c in _cases()):
        _, inv = _run(str(name), str(io))
        worst = max((v for _, v, _ in inv.contacts), default=0.0)
        limit = PHYSICS_LIMITED.get(str(name), (0.020, ""))[0]
        if worst > limit:
            fast[f"{name}-{io}"] = round(worst * 1e3, 1)
    assert fast == {}, fast


#: What a scenario's spring may reach beyond the static pressure its heaviest weight needs on
#: the upper stop (issue 15: "no pressure above what the weight needs plus a stated margin"):
#: the larger of 10 psi and 10 % of it — a vehicle pressed onto a stop by a stuck-open valve
#: until the isolation valve closes, or a bounce's dynamic part.
PRESSURE_MARGIN_PA = 10.0 * 6894.757
PRESSURE_MARGIN_FRACTION = 0.10


def test_no_scenario_pumps_the_spring_beyond_what_its_weight_needs() -> None:
    """Every scenario, both paths: the true spring pressure stays within what the heaviest
    weight of the run needs on the upper stop plus the stated margin — except where the weight
    itself goes beyond the stand's range (the relief valves bound it: its own test)."""
    physics = {"overpressure.yaml"}
    over = {}
    for name, io in ((str(c.values[0]), str(c.values[1])) for c in _cases()):
        if name in physics:
            continue
        r, _ = _run(name, io)
        cfg = r.scenario.cfg
        prm = SafetyParams.from_config(cfg)
        w = float(r.columns["weight_n"].max())
        stop = cfg.limits.stop_travel_m
        need = max(prm.pressure_for_weight_pa(w, stop), prm.pressure_for_weight_pa(w, -stop))
        allowed = need + max(PRESSURE_MARGIN_PA, PRESSURE_MARGIN_FRACTION * need)
        peak = float(r.columns["true_pressure_gauge_pa"].max())
        if peak > allowed:
            over[f"{name}-{io}"] = (round(peak / 6894.757, 1), round(need / 6894.757, 1))
    assert over == {}, over


def test_estop_latch_and_reset_semantics() -> None:
    r, _ = _run("estop.yaml")
    assert _at(r, "exciter_enabled", 2.9) == 1.0  # the exciter ran before
    assert _cmd(r, "arm", 5.0)["accepted"] is False
    assert "estop" in str(_cmd(r, "arm", 5.0)["reason"])
    reset6 = _cmd(r, "reset", 6.0)
    assert reset6["accepted"] is False and "estop" in str(reset6["reason"])
    assert _cmd(r, "reset", 8.0)["accepted"] is True
    # the reset changed no output and did not arm
    _assert_outputs(r, "vent", 8.0, 9.99)
    assert _at(r, "armed", 9.0) == 0.0
    assert _cmd(r, "arm", 10.0)["accepted"] is True
    trip = _events(r, "trip", "estop")[0]
    assert "E-stop pressed" in str(trip["detail"]) and "psig" in str(trip["detail"])


def test_personnel_zone_vents_and_refuses_arming() -> None:
    r, _ = _run("personnel_zone.yaml")
    assert _cmd(r, "reset", 4.0)["accepted"] is False
    assert _cmd(r, "reset", 6.0)["accepted"] is True
    arm = _cmd(r, "arm", 8.0)
    assert arm["accepted"] is False and "personnel_zone" in str(arm["reason"])
    t = r.columns["t_s"]
    breached = ((t >= 2.0) & (t < 5.0)) | (t >= 7.0)
    assert r.columns["valve_command"][breached].max() == 0.0


def test_personnel_zone_fails_closed_with_the_transducer_stuck_at_zero() -> None:
    """Issue 15 case 5: the transducer reads 0 psig at 75 psig; the zone is breached: the
    switch and the unproven pressure trip personnel_zone; arming is refused."""
    r, _ = _run("pressure_stuck_zero_zone.yaml")
    assert _first(r, "trip", "personnel_zone") <= 1.02
    arm = _cmd(r, "arm", 1.5)
    assert arm["accepted"] is False and "personnel_zone" in str(arm["reason"])
    r2, _ = _run("pressure_stuck_zero_breach_later.yaml")
    assert 4.0 <= _first(r2, "trip", "personnel_zone") <= 4.02
    detail = str(_events(r2, "trip", "personnel_zone")[0]["detail"])
    assert "spring_pressure_gauge=0.00 psig" in detail and "pressure_switch_high=1" in detail


def test_overpressure_trips_before_the_relief_setpoint() -> None:
    r, _ = _run("overpressure.yaml")
    cfg = r.scenario.cfg
    t_trip = _first(r, "trip", "overpressure")
    p_true = r.columns["true_pressure_gauge_pa"]
    assert float(p_true[r.window(0.0, t_trip)].max()) < cfg.limits.relief.setpoint_gauge_pa
    # the weight keeps rising after the trip and the vented spring sinks slowly (tau_N ~60 s):
    # the relief valves, not software, bound the pressure then (docs/SAFETY.md, hardware)
    assert float(p_true.max()) < cfg.limits.relief.setpoint_gauge_pa + (
        cfg.limits.relief.full_open_overpressure_pa
    )
    assert _cmd(r, "reset", 14.0)["accepted"] is True


def test_exciter_window_withdraws_and_needs_a_new_request() -> None:
    r, _ = _run("exciter_window.yaml")
    t_trip = _first(r, "trip", "exciter_window")
    dh = r.columns["height_m"] - r.scenario.cfg.spring.design_height_m
    crossed = float(r.columns["t_s"][np.argmax(dh > 0.25 * IN_M)])
    assert t_trip <= crossed + 0.008
    assert _at(r, "exciter_enabled", t_trip - 0.01) == 1.0
    assert _events(r, "withdrawn", "exciter")
    assert _cmd(r, "exciter_request", 8.0)["accepted"] is False
    t_clear = _first(r, "clear", "exciter_window")
    _assert_outputs(r, "withdraw_exciter", t_trip, 13.99)
    assert t_clear < 14.0
    assert _cmd(r, "exciter_request", 14.0)["accepted"] is True
    assert _at(r, "exciter_enabled", 15.0) == 1.0
    assert _at(r, "armed", 15.0) == 1.0  # control never stopped
    # issue 10 case 8: no chatter at the threshold (one trip edge, one clear edge)
    assert len(_events(r, "trip", "exciter_window")) == 1
    assert len(_events(r, "clear", "exciter_window")) == 1


@pytest.mark.parametrize("name", ["resonant_exciter_8k.yaml", "resonant_exciter_41k.yaml",
                                  "resonant_exciter_100k.yaml"])  # fmt: skip
def test_resonant_exciter_is_withdrawn_on_its_envelope(name: str) -> None:
    """Issue 15 case 6: withdrawn from the bounce envelope's growth before ±0.25 in, and no
    vent: the vehicle never strikes a stop."""
    r, inv = _run(name)
    dh = (r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m) / IN_M
    assert np.abs(dh).max() < 0.25
    assert r.final["state"] == "armed" and inv.contacts == []
    t = _first(r, "trip", "exciter_window")
    assert t - 2.0 < 0.1  # within a fraction of the first bounce


def test_weight_rate_is_bounded_and_cleared() -> None:
    r, _ = _run("weight_rate_absurd.yaml")
    bad = _cmd(r, "weight_rate", 1.0)
    assert (
        bad["accepted"] is False and "bound" in str(bad["reason"]) and "lb/s" in str(bad["reason"])
    )
    assert _cmd(r, "weight_rate", 2.0)["accepted"] is True
    rate = r.columns["weight_rate_n_s"]
    assert _at(r, "weight_rate_n_s", 2.5) < 0.0
    assert rate[r.window(3.01, 12.0)].max() == 0.0 == rate[r.window(3.01, 12.0)].min()
    # "a re-arm opens nothing": after the re-arm at 6 s the valve does what it does in the same
    # run with no weight-rate command at all (issue 10 case 2: it opened fully again). Measured:
    # peak 0.1609 against 0.1609, at most 0.023 apart: the vehicle was 0.02 in lower at 6 s, so
    # its start ramp (and the ramp's feed-forward, control.step) ends 0.2 s later (before the
    # ramp feed-forward: peak 0.1167 against 0.1166, at most 0.011 apart)
    scn = r.scenario
    clean = run_scenario(
        dataclasses.replace(scn, timeline=tuple(a for a in scn.timeline if a.do != "weight_rate"))
    )
    assert _cmd(r, "arm", 6.0)["accepted"] is True
    v, v0 = r.columns["valve_command"][r.window(6.0, 12.0)], clean.columns["valve_command"]
    v0 = v0[clean.window(6.0, 12.0)]
    assert v.size == v0.size
    assert v.max() <= v0.max() + 0.005, (v.max(), v0.max())
    assert np.abs(v - v0).max() <= 0.03, np.abs(v - v0).max()


def test_setpoints_are_refused_in_fault_and_bounded_alike() -> None:
    r, _ = _run("setpoints_in_fault.yaml")
    for do, t in (("step", 2.0), ("set_height", 2.1)):
        c = _cmd(r, do, t)
        assert c["accepted"] is False and "armed" in str(c["reason"])
    s, h = _cmd(r, "step", 5.0), _cmd(r, "set_height", 5.1)
    assert s["accepted"] is False and h["accepted"] is False
    assert "set-point bound" in str(s["reason"]) and "set-point bound" in str(h["reason"])
    assert _at(r, "height_target_m", 6.0) == r.scenario.cfg.spring.design_height_m


def test_forged_valve_commands_in_fault_are_named_and_the_stand_stays_vented() -> None:
    r, _ = _run("rogue_valve_in_fault.yaml", "can")
    trips = {e["name"] for e in _events(r, "trip")}
    assert {"valve_feedback", "bus_integrity"} <= trips
    p = r.columns["true_pressure_gauge_pa"]
    assert (
        float(p[r.window(3.0, 10.0)].max())
        <= float(_at(r, "true_pressure_gauge_pa", 3.0)) + 0.2 * 6894.757
    )


@pytest.mark.parametrize("io", IO_PATHS)
def test_bleed_capacity_warns_on_the_cooling_drain_before_the_valve_shuts(io: str) -> None:
    """Issue 10 case 7: with the observer's (cooling) gas temperature the predictive branch
    withdraws the exciter while the vehicle is inside the window and before the supply valve
    has shut for good (the isothermal prediction called the drain followable)."""
    r, _ = _run("bleed_capacity_adiabatic.yaml", io)
    t_trip = _first(r, "trip", "bleed_capacity")
    dh = (r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m) / IN_M
    assert abs(_at(r, "true_height_m", t_trip) - r.scenario.cfg.spring.design_height_m) < (
        0.25 * IN_M
    )
    t = r.columns["t_s"]
    sel = t >= 5.0
    shut = np.flatnonzero(sel & (r.columns["valve_command"] <= 0.0))
    t_shut = float(t[shut[0]]) if shut.size else float("inf")
    assert t_trip < t_shut, (t_trip, t_shut)
    assert np.abs(dh[t <= t_trip]).max() < 0.25


def test_supply_low_during_a_drain_keeps_controlling_then_seals() -> None:
    """Issue 15 case 3: the hold's situation is a drain: control continues (exciter off)
    until the drain ends, then the spring is sealed."""
    r, _ = _run("supply_low_mid_drain.yaml")
    reactions = [e for e in r.events if e["kind"] == "reaction"]
    names = [e["name"] for e in reactions]
    assert "control_no_exciter" in names and names[-1] == "hold"
    t_hold = float(reactions[-1]["t_s"])
    # the drain ends at 5 + 20000/670 = 34.85 s; sealed once the weight has stopped falling
    # (the estimated rate settles): measured 1.53 s after the end
    t_end = 5.0 + 20000.0 / 670.0
    assert _first(r, "command", "weight_ramp_end") == pytest.approx(t_end, abs=0.01)
    assert t_end <= t_hold <= t_end + 2.0, (t_hold, t_end)
    late = [e["name"] for e in reactions if float(e["t_s"]) > 15.0]
    assert late == ["control_no_exciter", "hold"], late
    dh = (r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m) / IN_M
    assert np.abs(dh).max() < 0.1


def test_leak_and_uninformed_weight_changes_are_named_not_blamed() -> None:
    """Issue 15 case 7."""
    r, _ = _run("leak_compensated.yaml")
    assert {e["name"] for e in _events(r, "trip")} == {"leak"}
    lk = _events(r, "trip", "leak")[0]
    assert "in^2/s" in str(lk["detail"])
    for name in ("uninformed_drain.yaml", "uninformed_fill.yaml"):
        r, _ = _run(name)
        assert {e["name"] for e in _events(r, "trip")} == {"weight_change"}, name
        assert "weight_rate_estimate" in str(_events(r, "trip", "weight_change")[0]["detail"])


def test_frozen_height_on_the_stops_is_refused_or_tripped_before_lift() -> None:
    """Issue 10 case 1: nothing lifts the vehicle with a frozen reading."""
    for name, io in itertools.product(
        ("frozen_height_on_stops_8k.yaml", "frozen_height_on_stops_8k_type0.yaml",
         "frozen_height_on_stops_41k.yaml", "frozen_height_on_stops_41k_type0.yaml"), IO_PATHS
    ):  # fmt: skip
        r, inv = _run(name, io)
        # refused at arming: the reading had been bit-identical for 0.5 s (all 8 cases)
        arm = _cmd(r, "arm", 1.0)
        assert arm["accepted"] is False, name
        assert "height_sensor" in str(arm["reason"]) and "identical_samples" in str(arm["reason"])
        assert _first(r, "trip", "height_sensor") <= 1.0 + 0.1, name
        # so nothing ever armed, and the valve never opened
        assert r.columns["armed"].max() == 0.0, name
        assert r.columns["valve_command"].max() == 0.0, name
        dh = (r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m) / IN_M
        assert dh.max() < -0.45, name  # still on (or at) the lower stop
        assert inv.contacts == [] or max(v for _, v, _ in inv.contacts) < 0.02


def test_stuck_noisy_height_during_lift_off_vents_before_the_vehicle_gets_far() -> None:
    for name in ("stuck_height_on_stops_8k.yaml", "stuck_height_on_stops_41k.yaml"):
        r, _ = _run(name)
        dh = (r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m) / IN_M
        assert dh.max() < -0.3, (name, dh.max())
        assert _first(r, "trip", "height_sensor")


@pytest.mark.parametrize("io", IO_PATHS)
@pytest.mark.parametrize("name", ["disarm_bouncing_8k.yaml", "disarm_bouncing_41k.yaml",
                                  "disarm_bouncing_100k.yaml"])  # fmt: skip
def test_disarming_a_bouncing_vehicle_lands_it_slowly(name: str, io: str) -> None:
    """Issue 15 (controlled landing): a disarm from armed while the vehicle bounces is the
    landing reaction (damper, then the bleed), which ends only once the vehicle has been still
    for a bounce period; every stop contact of the descent at most 20 mm/s (the invariant
    checks it too). Measured: 5.6 / 1.8 / 4.7 mm/s at 8,000 / 41,500 / 100,000 lb."""
    r, inv = _run(name, io)
    reactions = [(float(e["t_s"]), e["name"]) for e in r.events if e["kind"] == "reaction"]
    t_disarm = float(next(c["t_s"] for c in r.commands if c["do"] == "disarm"))
    after = [n for t, n in reactions if t >= t_disarm - 1e-9]
    assert after[:2] == ["land", "vent"], reactions
    assert inv.contacts, "the vehicle never reached the lower stop"
    worst = max(v for _, v, _ in inv.contacts)
    print(f"\n{name} {io}: {len(inv.contacts)} contacts, worst {worst * 1e3:.1f} mm/s")
    assert worst <= 0.020
    dh = (r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m) / IN_M
    assert dh[-1] < -0.45  # landed


#: A false announcement is dropped before the height error (measured) exceeds the feed-forward
#: margin, and the vehicle (truth) overshoots the margin by at most this before the loop has
#: it back (the air the feed-forward put in before the drop).
FF_OVERSHOOT_IN = 0.03
FALSE_RATES = [
    "weight_rate_false_8k_type0_plus.yaml", "weight_rate_false_8k_type0_minus.yaml",
    "weight_rate_false_8k_type1_plus.yaml", "weight_rate_false_8k_type1_minus.yaml",
]  # fmt: skip


@pytest.mark.parametrize("io", IO_PATHS)
@pytest.mark.parametrize("name", FALSE_RATES)
def test_a_false_weight_rate_is_dropped_inside_its_margin(name: str, io: str) -> None:
    """Issue 10 B, review item 4: ±1,005 lb/s announced at 8,000 lb, nothing drains or fills.
    Measured (both paths): dropped at +0.015 / −0.022 in, peaks +0.072 / −0.031 in."""
    from airspring_rt.cycle import FEEDFORWARD_MARGIN_M

    r, _ = _run(name, io)
    drops = _events(r, "dropped", "weight_rate")
    assert len(drops) == 1, [e for e in r.events if e["kind"] != "plant"]
    t_drop = float(drops[0]["t_s"])
    h0 = r.scenario.cfg.spring.design_height_m
    margin = FEEDFORWARD_MARGIN_M / IN_M
    dh_meas = (r.columns["height_m"] - h0) / IN_M
    dh = (r.columns["true_height_m"] - h0) / IN_M
    t = r.columns["t_s"]
    before = t <= t_drop
    assert np.abs(dh_meas[before]).max() <= margin, np.abs(dh_meas[before]).max()
    assert np.abs(dh).max() <= margin + FF_OVERSHOOT_IN, np.abs(dh).max()
    assert r.columns["weight_rate_n_s"][t > t_drop + 1e-3].max() == 0.0
    assert r.columns["weight_rate_n_s"][t > t_drop + 1e-3].min() == 0.0
    assert abs(float(dh[t > t[-1] - 2.0].mean())) < 0.0005  # back at height, no offset left
    print(
        f"\n{name} {io}: dropped at {t_drop:.3f} s, measured "
        f"{(_at(r, 'height_m', t_drop) - h0) / IN_M:+.4f} in, true peak "
        f"{dh[np.argmax(np.abs(dh))]:+.4f} in"
    )


@pytest.mark.parametrize("name", ["weight_rate_false_8k_type0_minus.yaml",
                                  "weight_rate_false_8k_type1_plus.yaml"])  # fmt: skip
def test_a_dropped_weight_rate_takes_its_pressure_offset_with_it(name: str) -> None:
    """The feed-forward's integrated pressure offset (ff_pressure_offset_pa: its bleed term is
    in the flow command) belonged to a weight change that did not happen: zero from the drop
    on (before the fix it stayed, a steady −0.0023 in in type 0 without the 0.2 s lead)."""
    from airspring_rt.app.lockstep import LockstepRunner
    from airspring_rt.cycle import CycleReport

    seen: list[tuple[float, float, bool]] = []

    def watch(run: LockstepRunner, rep: CycleReport) -> None:
        cs = run.cycle._ctl
        dropped = any(e.kind == "dropped" for e in rep.safety_events)
        if cs is not None:
            seen.append((rep.t_ns * 1e-9, cs.ff_pressure_offset_pa, dropped))

    run_scenario(load_scenario(SAFETY / name), observers=(watch,))
    t_drop = next(t for t, _, d in seen if d)
    assert any(abs(off) > 1.0 for t, off, _ in seen if t < t_drop)  # it had integrated
    assert all(off == 0.0 for t, off, _ in seen if t >= t_drop)
