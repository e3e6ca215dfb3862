"""Closed-loop safety scenarios (tests/scenarios/safety/*.yaml): every interlock tripped through
the plant or a fault injection, with its detection time, action, outputs, latch and reset.

Each scenario's ``expect:`` names the interlock, the stimulus time, the action and the final
state; the generic test checks those, the specific tests below check the rest. The I/O path is
and every scenario runs through both I/O paths (``IO_PATHS``): in memory and over CAN.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import load_scenario
from airspring_rt.app.units import parse_quantity
from airspring_rt.interlocks import TABLE
from tests.conftest import IN_M, PSI_PA, ROOT

SAFETY = ROOT / "tests" / "scenarios" / "safety"
IO_PATHS = ["direct", "can"]
BOUND_NS = {i.name: i.bound_ns for i in TABLE}
ACTION = {i.name: i.action.label for i in TABLE}

# Measured detection time from the stimulus (s) each scenario must beat: the table's bound plus
# what the physics needs before the condition exists at all (noted per scenario).
WITHIN_S = {
    "estop.yaml": 0.008,
    "personnel_zone.yaml": 0.008,
    "height_sensor_open.yaml": 0.016,
    "height_sensor_frozen.yaml": 1.0,  # 0.5 s of identical samples after the valve moved
    "pressure_sensor_open.yaml": 0.016,
    "node_lost_mid_drain.yaml": 0.108,  # 100 ms of stale data
    "valve_no_effect.yaml": 1.5,  # the loop takes ~0.35 s to command excess flow, then 1 s
    "supply_pressure_low.yaml": 0.208,  # 200 ms debounce
    "loop_overrun.yaml": 0.158,  # the first cycle after the 150 ms stall
}

_CACHE: dict[tuple[str, str], RunResult] = {}


def _run(name: str, io: str = "direct") -> RunResult:
    key = (name, io)
    if key not in _CACHE:
        scn = load_scenario(SAFETY / name)
        _CACHE[key] = run_scenario(dataclasses.replace(scn, io=io))
    return _CACHE[key]


def _events(r: RunResult, kind: str, name: str | None = None) -> list[dict[str, object]]:
    return [e for e in r.events if e["kind"] == kind and (name is None or e["name"] == name)]


def _first(r: RunResult, kind: str, name: str) -> float:
    ev = _events(r, kind, name)
    assert ev, f"no {kind} event for {name}: {[e for e in r.events if e['kind'] != 'plant']}"
    return float(ev[0]["t_s"])  # type: ignore[arg-type]


def _at(r: RunResult, col: str, t_s: float) -> float:
    t = r.columns["t_s"]
    return float(r.columns[col][int(np.searchsorted(t, t_s - 1e-9))])


def _cmd(r: RunResult, do: str, t_s: float) -> dict[str, object]:
    for c in r.commands:
        if c["do"] == do and abs(float(c["t_s"]) - t_s) < 1e-6:  # type: ignore[arg-type]
            return c
    raise AssertionError(f"no {do} command at {t_s} s")


def _assert_outputs(r: RunResult, action: str, t0: float, t1: float) -> None:
    """Outputs from t0 to t1 are the action's declared safe outputs."""
    sel = r.window(t0, t1)
    assert sel.any()
    if action == "vent":
        assert r.columns["valve_command"][sel].max() == 0.0
        assert r.columns["bleed_open"][sel].min() == 1.0
        assert r.columns["exciter_enabled"][sel].max() == 0.0
    elif action == "hold":
        assert r.columns["valve_command"][sel].max() == 0.0
        assert r.columns["bleed_open"][sel].max() == 0.0
        assert r.columns["exciter_enabled"][sel].max() == 0.0
    elif action == "withdraw_exciter":
        assert r.columns["exciter_enabled"][sel].max() == 0.0


SCENARIOS = sorted(p.name for p in SAFETY.glob("*.yaml"))


@pytest.mark.parametrize("io", IO_PATHS)
@pytest.mark.parametrize("name", SCENARIOS)
def test_safety_scenario_expectations(name: str, io: str) -> None:
    """The generic part: the named interlock trips with its declared action, the outputs are
    that action's safe outputs from the trip cycle on, within the detection bound, and the run
    ends in the expected state."""
    r = _run(name, io)
    exp = r.scenario.expect
    assert r.final["state"] == exp["final_state"]
    trip = exp.get("trip")
    if trip is None:
        return
    assert ACTION[trip] == exp["action"]
    t_trip = _first(r, "trip", trip)
    if "stimulus" in exp:
        dt = t_trip - parse_quantity(exp["stimulus"], "s")
        assert 0.0 <= dt <= WITHIN_S[name] + 1e-9, (name, dt)
        # the declared bound of the table covers the condition-to-trip part
        assert dt * 1e9 <= BOUND_NS[trip] + 0.5e9 + 1e6
    t_end = (
        parse_quantity(exp["latched_until"], "s")
        if "latched_until" in exp
        else r.scenario.duration_s
    )
    if exp["action"] in ("vent", "hold"):
        # latched: safe outputs from the trip cycle until the reset (or the end)
        _assert_outputs(r, exp["action"], t_trip, t_end - 1e-3)
        assert _at(r, "armed", t_trip) == 0.0
    else:
        _assert_outputs(r, exp["action"], t_trip, t_trip + 0.1)


def test_estop_latch_and_reset_semantics() -> None:
    r = _run("estop.yaml")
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


def test_personnel_zone_vents_below_20_psig_and_refuses_arming() -> None:
    r = _run("personnel_zone.yaml")
    assert _cmd(r, "reset", 4.0)["accepted"] is False
    assert _cmd(r, "reset", 6.0)["accepted"] is True
    arm = _cmd(r, "arm", 8.0)
    assert arm["accepted"] is False and "personnel_zone" in str(arm["reason"])
    # never a supply-valve command while the zone is breached
    t = r.columns["t_s"]
    breached = ((t >= 2.0) & (t < 5.0)) | (t >= 7.0)
    assert r.columns["valve_command"][breached].max() == 0.0


def test_overpressure_trips_before_the_relief_setpoint() -> None:
    r = _run("overpressure.yaml")
    cfg = r.scenario.cfg
    t_trip = _first(r, "trip", "overpressure")
    p_true = r.columns["true_pressure_gauge_pa"]
    assert float(p_true[r.window(0.0, t_trip)].max()) < cfg.limits.relief.setpoint_gauge_pa
    thr = cfg.limits.relief.setpoint_gauge_pa * (1 - cfg.limits.pressure_margin_fraction)
    crossed = float(r.columns["t_s"][np.argmax(r.columns["pressure_gauge_pa"] > thr)])
    assert t_trip - crossed <= BOUND_NS["overpressure"] * 1e-9
    # after the trip the weight keeps rising while the vented spring sinks slowly (tau_N ~60 s):
    # the relief valves, not software, bound the pressure then (docs/SAFETY.md, hardware)
    assert float(p_true.max()) < cfg.limits.relief.setpoint_gauge_pa + (
        cfg.limits.relief.full_open_overpressure_pa
    )
    assert _cmd(r, "reset", 11.0)["accepted"] is True  # pressure came down below the threshold


def test_travel_limit_vents_before_the_upper_stop() -> None:
    r = _run("travel_limit.yaml")
    t_trip = _first(r, "trip", "travel_limit")
    dh = r.columns["height_m"] - r.scenario.cfg.spring.design_height_m
    crossed = float(r.columns["t_s"][np.argmax(dh > 0.4 * IN_M)])
    assert 0.0 <= t_trip - crossed <= BOUND_NS["travel_limit"] * 1e-9
    # bleed_capacity warned first, then the exciter window
    assert _first(r, "trip", "bleed_capacity") < _first(r, "trip", "exciter_window") < t_trip


def test_exciter_window_withdraws_and_needs_a_new_request() -> None:
    r = _run("exciter_window.yaml")
    t_trip = _first(r, "trip", "exciter_window")
    dh = r.columns["height_m"] - r.scenario.cfg.spring.design_height_m
    crossed = float(r.columns["t_s"][np.argmax(dh > 0.25 * IN_M)])
    assert 0.0 <= t_trip - crossed <= BOUND_NS["exciter_window"] * 1e-9
    assert _at(r, "exciter_enabled", t_trip - 0.01) == 1.0
    assert _events(r, "withdrawn", "exciter")
    assert _cmd(r, "exciter_request", 8.0)["accepted"] is False
    t_clear = _first(r, "clear", "exciter_window")
    _assert_outputs(r, "withdraw_exciter", t_trip, 13.99)  # still off after the clear
    assert t_clear < 13.0
    assert _cmd(r, "exciter_request", 14.0)["accepted"] is True
    assert _at(r, "exciter_enabled", 15.0) == 1.0
    assert _at(r, "armed", 15.0) == 1.0  # control never stopped


def test_height_sensor_frozen_no_false_trip_before_the_fault() -> None:
    r = _run("height_sensor_frozen.yaml")
    assert _first(r, "trip", "height_sensor") > 3.0
    assert len(_events(r, "trip")) == 1


def test_pressure_sensor_implausible_after_uninformed_weight_loss() -> None:
    r = _run("pressure_sensor_implausible.yaml")
    t_trip = _first(r, "trip", "pressure_sensor")
    cfg = r.scenario.cfg
    tol = max(10 * PSI_PA, 0.2 * cfg.vehicle.weight_max_n / cfg.spring.effective_area_m2)
    p = r.columns["pressure_gauge_pa"]
    p0 = float(np.mean(p[r.window(0.5, 1.5)]))
    crossed = float(r.columns["t_s"][np.argmax(p0 - p > tol)])
    assert 0.0 <= t_trip - crossed <= BOUND_NS["pressure_sensor"] * 1e-9
    assert "implausible" in str(_events(r, "trip", "pressure_sensor")[0]["detail"])


def test_valve_node_lost_mid_drain() -> None:
    """The operational case: the valve node dies mid-drain. Its watchdog closes the valve at
    once (de-energise to trip); node_lost follows when its data are 100 ms stale and vents."""
    r = _run("node_lost_mid_drain.yaml")
    assert not _events(r, "trip", "node_lost")[0]["t_s"] < 30.0  # type: ignore[operator]
    assert _cmd(r, "reset", 35.0)["accepted"] is False
    # the vehicle never left the exciter window before the fault
    dh = r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m
    assert float(np.max(np.abs(dh[r.window(0.0, 30.0)]))) < 0.25 * IN_M


def test_bleed_capacity_undersized_nozzle_drain() -> None:
    """Paper's nozzle, 670 lb/s from 80,000 lb: bleed_capacity trips while the height is well
    inside the exciter window and withdraws the exciter; the window is left only later."""
    r = _run("bleed_capacity_drain.yaml")
    t_bc = _first(r, "trip", "bleed_capacity")
    dh = r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m
    t = r.columns["t_s"]
    t_leave = float(t[np.argmax(np.abs(dh) > 0.25 * IN_M)])
    assert t_bc < t_leave - 5.0
    assert abs(_at(r, "true_height_m", t_bc) - r.scenario.cfg.spring.design_height_m) < (
        0.05 * IN_M
    )
    assert _at(r, "exciter_enabled", t_bc - 0.01) == 1.0
    _assert_outputs(r, "withdraw_exciter", t_bc, r.scenario.duration_s)
    assert _at(r, "armed", t_bc + 1.0) == 1.0  # only the exciter goes; control continues


def test_supply_low_holds_then_disarm_vents_then_reset() -> None:
    r = _run("supply_pressure_low.yaml")
    assert _cmd(r, "reset", 5.0)["accepted"] is False  # sealed: a reset opens no valve
    assert _cmd(r, "disarm", 6.0)["accepted"] is True
    _assert_outputs(r, "vent", 6.0, 12.0)
    assert _cmd(r, "reset", 7.0)["accepted"] is True
    arm = _cmd(r, "arm", 8.0)
    assert arm["accepted"] is False and "supply_pressure_low" in str(arm["reason"])
    # held: the height stayed put while sealed (no drain)
    dh = r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m
    assert float(np.max(np.abs(dh[r.window(3.3, 5.9)]))) < 0.01 * IN_M


def test_arming_refusals_name_every_reason() -> None:
    r = _run("arming_refusals.yaml")
    first = str(_cmd(r, "arm", 0.5)["reason"])
    assert "personnel_zone" in first and "181" in first and "supply_pressure_low" in first
    reason = str(_cmd(r, "arm", 2.0)["reason"])
    for word in ("estop", "personnel_zone", "node_lost", "supply_pressure_low"):
        assert word in reason, (word, reason)
    assert _cmd(r, "reset", 3.0)["accepted"] is True
    assert _cmd(r, "arm", 3.5)["accepted"] is True
    assert len(_events(r, "refused", "arm")) == 2


def test_design_check_blocks_arming(tmp_path: Path) -> None:
    """A relief set-point below what max weight needs on the upper stop blocks arming; the
    undersized nozzle (the default config) does not."""
    text = (SAFETY / "exciter_window.yaml").read_text()
    text = text.replace("config: ../../../config/sim.yaml", f"config: {ROOT}/config/sim.yaml")
    text = text.replace("io: direct", "io: direct\nset: {limits.relief.setpoint: '185 psig'}")
    p = tmp_path / "bad_relief.yaml"
    p.write_text(text)
    r = run_scenario(dataclasses.replace(load_scenario(p), duration_s=1.0))
    arm = _cmd(r, "arm", 0.0)
    assert arm["accepted"] is False and "pressure_margin" in str(arm["reason"])


def test_lift_from_stops_with_zone_clear() -> None:
    """100,000 lb on the stops, zone clear: arms, lifts to H without touching the upper stop,
    no trip beyond the expected exciter_window while below the window; exciter granted after."""
    r = _run("lift_from_stops_zone.yaml")
    dh = r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m
    assert float(dh.max()) < 0.05 * IN_M
    trips = {e["name"] for e in _events(r, "trip")}
    assert trips == {"exciter_window"}
    assert _cmd(r, "exciter_request", 30.0)["accepted"] is True
    assert _at(r, "exciter_enabled", 35.0) == 1.0


def test_summary_records_trip_clear_refused_events(tmp_path: Path) -> None:
    """The CLI's summary.json carries the trip/clear/refused events with their details."""
    import json

    from airspring_rt.app.cli import main

    out = tmp_path / "run"
    rc = main(["scenario", "run", str(SAFETY / "estop.yaml"), "--out", str(out), "--quiet"])
    assert rc in (0, 1)
    summary = json.loads((out / "summary.json").read_text())
    kinds = {e["kind"] for e in summary["events"]}
    assert {"trip", "clear", "refused"} <= kinds
