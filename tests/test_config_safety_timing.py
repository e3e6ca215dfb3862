"""Issue 10, item D: the safety logic's timing thresholds come from the stand config, with
units. Each interlock row's debounce (and, for a row that clears by itself, its clear time) is
``safety.interlocks.<row>``; the hold times and margins the predicates and the cycle use are
named keys of ``safety``. The defaults are the constants they replace (pinned here), a
configured debounce moves the row's debounce, its bound and its trip by the same amount, and
every bad value is refused naming file, line, key and what is allowed."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from airspring_rt import cycle
from airspring_rt.app.config_loader import load_config
from airspring_rt.config import (
    ClearingInterlockConfig,
    InterlocksConfig,
    ProtectingInterlockConfig,
    SafetyConfig,
    StandConfig,
)
from airspring_rt.errors import ConfigError
from airspring_rt.safety.actions import Action, ClearRule
from airspring_rt.safety.bank import InterlockBank
from airspring_rt.safety.estimators import Derived
from airspring_rt.safety.params import SafetyParams
from airspring_rt.safety.table import NAMES, build_table
from tests.conftest import IN_M, PSI_PA, ROOT
from tests.fakes import healthy

LANGLEY = (ROOT / "config" / "langley.yaml").read_text()
MS = 1_000_000
PER = 4 * MS  # langley: 250 Hz

#: (debounce, clear, bound) of every row before the thresholds moved into the config, at
#: 250 Hz (langley, sim, sim-canopen built the same). A default changed silently fails here.
OLD_TIMING_NS: dict[str, tuple[int, int, int]] = {
    "estop": (0, 0, 2 * PER),
    "personnel_zone": (0, 0, 2 * PER),
    "overpressure": (12 * MS, 0, 12 * MS + 2 * PER),
    "travel_limit": (20 * MS, 0, 20 * MS + 2 * PER),
    "exciter_window": (0, 500 * MS, 2 * PER),
    "height_sensor": (8 * MS, 0, 125 * PER + 8 * MS + 2 * PER),
    "pressure_sensor": (8 * MS, 0, 125 * PER + 8 * MS + 2 * PER),
    "gas_balance": (100 * MS, 0, 125 * PER + 100 * MS),
    "force_balance": (0, 0, 1_300 * MS),
    "node_lost": (0, 0, 100 * MS + 2 * PER),
    "bus_integrity": (0, 0, 1_000 * MS),
    "valve_feedback": (0, 0, 300 * MS + 2 * PER),
    "valve_fault": (8 * MS, 0, 8 * MS + 2 * PER),
    "bleed_feedback": (0, 0, 200 * MS + 2 * PER),
    "isolation_feedback": (0, 0, 200 * MS + 2 * PER),
    "exciter_feedback": (0, 500 * MS, 200 * MS + 2 * PER),
    "leak": (2_000 * MS, 5_000 * MS, 30_000 * MS),
    "valve_no_effect": (1_000 * MS, 0, 125 * PER + 1_000 * MS),
    "weight_change": (0, 3_000 * MS, 3_500 * MS),
    "bleed_capacity": (500 * MS, 3_000 * MS, 500 * MS + 2 * PER),
    "supply_pressure_low": (200 * MS, 0, 200 * MS + 2 * PER),
    "loop_overrun": (0, 0, 2 * PER),
    "pressure_switch": (0, 1_000 * MS, 200 * MS + 2 * PER),
}


def _write(tmp_path: Path, safety_yaml: str) -> Path:
    p = tmp_path / "stand.yaml"
    p.write_text(LANGLEY + "\n" + safety_yaml)
    return p


def _line_of(path: Path, text: str) -> int:
    lines = path.read_text().splitlines()
    return next(i for i, ln in enumerate(lines, 1) if text in ln)


def _timing(cfg: StandConfig) -> dict[str, tuple[int, int, int]]:
    table = build_table(SafetyParams.from_config(cfg))
    return {il.name: (il.debounce_ns, il.clear_ns, il.bound_ns) for il in table}


# -- defaults -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["langley.yaml", "sim.yaml", "sim-canopen.yaml"])
def test_the_shipped_configs_build_the_old_timing(name: str) -> None:
    assert _timing(load_config(ROOT / "config" / name)) == OLD_TIMING_NS


def test_the_named_thresholds_default_to_the_old_constants(langley: StandConfig) -> None:
    p = SafetyParams.from_config(langley)
    assert p.force_balance_ns == 300 * MS  # was a literal 300_000_000 in _force_balance
    assert p.weight_change_ns == 2_000 * MS  # was a literal 2_000_000_000 in _weight_change
    assert p.feedforward_margin_m == pytest.approx(0.05 * IN_M, rel=1e-12)
    assert p.feedforward_lead_s == 0.2
    assert p.damper_settle_ns == 2_000 * MS
    assert p.land_still_rate_m_s == 0.005
    # the cycle's names are those defaults (tests and benchmarks cite them)
    assert p.feedforward_margin_m == cycle.FEEDFORWARD_MARGIN_M
    assert p.feedforward_lead_s == cycle.FEEDFORWARD_LEAD_S
    assert p.damper_settle_ns == cycle.DAMPER_SETTLE_NS
    assert p.land_still_rate_m_s == cycle.LAND_STILL_RATE_M_S
    assert langley.safety == SafetyConfig()  # langley writes no safety section


def test_one_config_row_per_interlock_row_of_the_right_kind(langley: StandConfig) -> None:
    """safety.interlocks names exactly the table's rows, in order; a row that clears by itself
    has a clear key, one held until the operator's reset has none; the rows that protect
    people and the stops keep their debounce under 25 ms whatever a stand writes."""
    fields = dataclasses.fields(InterlocksConfig)
    assert tuple(f.name for f in fields) == NAMES
    assert tuple(f.metadata["key"] for f in fields) == NAMES
    by = {il.name: il for il in build_table(SafetyParams.from_config(langley))}
    for f in fields:
        clearing = f.type == ClearingInterlockConfig.__name__
        assert clearing == (by[f.name].clear is ClearRule.WHEN_CLEAR), f.name
        if clearing:  # a row that clears by itself never latches the stand into fault
            assert not by[f.name].action.latches, f.name
        else:  # a latching row clears on reset (valve_no_effect: a warning held until then)
            assert by[f.name].clear is ClearRule.ON_RESET, f.name
    protecting = {f.name for f in fields if f.type == ProtectingInterlockConfig.__name__}
    assert protecting == {"estop", "personnel_zone", "overpressure", "travel_limit", "node_lost"}
    hi = dataclasses.fields(ProtectingInterlockConfig)[0].metadata["hi"]
    assert hi == "24 ms"


# -- a configured value ---------------------------------------------------------------------


def test_a_configured_debounce_moves_the_row_and_its_bound(tmp_path: Path) -> None:
    cfg = load_config(
        _write(
            tmp_path,
            "safety:\n"
            '  weight_change_time: "3 s"\n'
            '  force_balance_time: "500 ms"\n'
            "  interlocks:\n"
            '    supply_pressure_low: {debounce: "500 ms"}\n'
            '    leak: {clear: "10 s"}\n'
            '    valve_feedback: {debounce: "40 ms"}\n',
        )
    )
    got = _timing(cfg)
    want = dict(OLD_TIMING_NS)
    want["supply_pressure_low"] = (500 * MS, 0, 500 * MS + 2 * PER)
    want["leak"] = (2_000 * MS, 10_000 * MS, 30_000 * MS)  # debounce kept: written in part
    want["valve_feedback"] = (40 * MS, 0, 300 * MS + 40 * MS + 2 * PER)
    want["weight_change"] = (0, 3_000 * MS, 4_500 * MS)
    want["force_balance"] = (0, 0, 1_500 * MS)
    assert got == want
    by = {il.name: il for il in build_table(SafetyParams.from_config(cfg))}
    assert "for 3 s (weight_change_time)" in by["weight_change"].condition
    assert "for 0.5 s (force_balance_time)" in by["force_balance"].condition


def test_a_scenario_set_reaches_a_row(tmp_path: Path) -> None:
    cfg = load_config(
        ROOT / "config" / "sim.yaml",
        {"safety.interlocks.leak.debounce": "4 s", "safety.feedforward_lead": "0 s"},
    )
    assert _timing(cfg)["leak"] == (4_000 * MS, 5_000 * MS, 32_000 * MS)
    assert SafetyParams.from_config(cfg).feedforward_lead_s == 0.0


def _first_trip_ns(p: SafetyParams, name: str, **m: object) -> int:
    bank = InterlockBank(p)
    d = Derived()
    d.armed = d.controlling = d.airborne = True
    meas = healthy(**m)
    for k in range(1_000):
        for e in bank.evaluate(k * p.period_ns, meas, d):
            if e.name == name and e.kind == "trip":
                return k * p.period_ns
    raise AssertionError(f"{name} never tripped")


def test_the_trip_comes_later_by_the_configured_debounce(
    tmp_path: Path, langley: StandConfig
) -> None:
    slow = load_config(
        _write(tmp_path, 'safety:\n  interlocks:\n    supply_pressure_low: {debounce: "500 ms"}\n')
    )
    low = {"supply_pressure_gauge_pa": 150 * PSI_PA}
    t_default = _first_trip_ns(SafetyParams.from_config(langley), "supply_pressure_low", **low)
    t_slow = _first_trip_ns(SafetyParams.from_config(slow), "supply_pressure_low", **low)
    assert t_default == 200 * MS
    assert t_slow - t_default == 300 * MS
    bank = InterlockBank(SafetyParams.from_config(slow))
    assert bank.row("supply_pressure_low").action is Action.HOLD


# -- bad values -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("yaml", "key", "problem", "allowed"),
    [
        (  # negative
            "    supply_pressure_low: {debounce: \"-1 ms\"}\n",
            "safety.interlocks.supply_pressure_low.debounce", "out of range", "0 s .. 2 s",
        ),
        (  # out of range for a latching row
            "    valve_no_effect: {debounce: \"3 s\"}\n",
            "safety.interlocks.valve_no_effect.debounce", "out of range", "0 s .. 2 s",
        ),
        (  # a people-protecting row may not be debounced beyond 24 ms
            "    overpressure: {debounce: \"50 ms\"}\n",
            "safety.interlocks.overpressure.debounce", "out of range", "0 s .. 24 ms",
        ),
        (  # a clear time too short to keep a warning from chattering
            "    leak: {clear: \"10 ms\"}\n",
            "safety.interlocks.leak.clear", "out of range", "100 ms .. 60 s",
        ),
        (  # no unit
            "    leak: {debounce: 2}\n",
            "safety.interlocks.leak.debounce", "unit", "0 s .. 10 s",
        ),
        (  # wrong dimension
            "    leak: {debounce: \"2 in\"}\n",
            "safety.interlocks.leak.debounce", "dimension", "0 s .. 10 s",
        ),
        (  # an unknown row names the rows there are
            "    lek: {debounce: \"2 s\"}\n",
            "safety.interlocks.lek", "unknown key", "leak",
        ),
        (  # a latching row has no clear time
            "    overpressure: {clear: \"1 s\"}\n",
            "safety.interlocks.overpressure.clear", "unknown key", "debounce",
        ),
    ],
)  # fmt: skip
def test_a_bad_row_timing_names_file_line_key_and_range(
    tmp_path: Path, yaml: str, key: str, problem: str, allowed: str
) -> None:
    p = _write(tmp_path, "safety:\n  interlocks:\n" + yaml)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    err = e.value
    assert err.key == key and problem in err.problem, str(err)
    assert err.file == str(p) and err.line == _line_of(p, yaml.strip()), str(err)
    assert allowed in str(err), str(err)
    assert str(p) in str(err)


@pytest.mark.parametrize(
    ("yaml", "key", "allowed"),
    [
        ('  weight_change_time: "0.1 s"\n', "safety.weight_change_time", "0.5 s .. 10 s"),
        ('  force_balance_time: "5 s"\n', "safety.force_balance_time", "50 ms .. 2 s"),
        ('  feedforward_margin: "1 in"\n', "safety.feedforward_margin", "0.01 in .. 0.2 in"),
        ('  feedforward_lead: "-0.1 s"\n', "safety.feedforward_lead", "0 s .. 1 s"),
        ('  damper_settle: "2"\n', "safety.damper_settle", "0.5 s .. 10 s"),
        ('  land_still_rate: "1 mm/s"\n', "safety.land_still_rate", "2.5 mm/s .. 20 mm/s"),
        ('  land_still_rate: "5 mm"\n', "safety.land_still_rate", "2.5 mm/s .. 20 mm/s"),
    ],
)
def test_a_bad_named_threshold_names_file_line_key_and_range(
    tmp_path: Path, yaml: str, key: str, allowed: str
) -> None:
    p = _write(tmp_path, "safety:\n" + yaml)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    err = e.value
    assert err.key == key, str(err)
    assert err.file == str(p) and err.line == _line_of(p, yaml.strip()), str(err)
    assert allowed in str(err), str(err)


def test_the_feedforward_margin_must_stay_inside_the_travel_limit(tmp_path: Path) -> None:
    p = _write(tmp_path, 'safety:\n  travel_limit_fraction: 0.3\n  feedforward_margin: "0.2 in"\n')
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.key == "safety.feedforward_margin" and "travel limit" in e.value.problem


def _supply_low_trip_s(tmp_path: Path, set_yaml: str) -> float:
    from airspring_rt.app.lockstep import run_scenario
    from airspring_rt.app.scenario import load_scenario

    p = tmp_path / f"supply_low_{len(set_yaml)}.yaml"
    p.write_text(
        f"config: {ROOT / 'config' / 'sim.yaml'}\n{set_yaml}io: direct\n"
        'plant: {weight: "41500 lb", start: at_height}\nduration: "4 s"\ntimeline:\n'
        '  - {at: "0 s", do: mode, value: type1}\n  - {at: "0 s", do: arm}\n'
        '  - {at: "3 s", do: supply, pressure: "150 psig"}\n'
    )
    r = run_scenario(load_scenario(p))
    trips = [e for e in r.events if e["kind"] == "trip" and e["name"] == "supply_pressure_low"]
    assert len(trips) == 1, [e for e in r.events if e["kind"] != "plant"]
    return float(trips[0]["t_s"])


def test_in_lockstep_the_trip_comes_later_by_the_configured_debounce(tmp_path: Path) -> None:
    """tests/scenarios/safety/supply_pressure_low.yaml's stimulus, 4 s, with and without a
    500 ms debounce written as a scenario ``set:``: the hold comes 300 ms later."""
    t_default = _supply_low_trip_s(tmp_path, "")
    t_slow = _supply_low_trip_s(
        tmp_path, 'set: {safety.interlocks.supply_pressure_low.debounce: "500 ms"}\n'
    )
    assert 3.2 <= t_default <= 3.208 + 1e-9, t_default
    assert t_slow - t_default == pytest.approx(0.3, abs=0.0041), (t_default, t_slow)
