"""``can.protocol: canopen``: the paper's steps, the drain and a subset of the safety scenarios
through the CANopen port and the simulated CiA 401 devices give the results of ``io: direct``.

Tolerances as ``tests/test_can_scenarios.py``: the CANopen path adds no latency in lockstep
(SYNC after the commands; the devices apply the synchronous RPDOs at it and sample the TPDOs
it asks for at their next sampling instant, the next period, as the DBC nodes report), and
quantises less than the DBC frame map (the wiper on a 24-bit channel), so trajectories agree
to a few micro-inches (2.2-3.4e-6 in measured, ``benchmarks/bench_canopen.py --drain``): the
steps and the drain are held to 1e-5 in of direct; the safety subset to 1e-4 in of the DBC
path (both are buses), with the named exceptions of ``TRAJECTORY_EXCEPTIONS``.

The safety subset (CI cost, 8 of the 43): scenarios of 16 s or less, one per kind of input
(arming, a switch, the height sensor, the loop, the valve, E-stop, zone, overpressure), whose
trip does not depend on the bus (the rogue senders speak the DBC frame map; the loop stall
trips on the RPDO deadline here, the DBC nodes' command watchdog there: the same 20 ms, see
docs/CAN.md "CANopen"). Each is checked with the safety suite's own assertions
(``tests/test_safety_scenarios.py``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import tests.test_safety_scenarios as safety
from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import Scenario, load_scenario
from tests.conftest import IN_M, ROOT, canopen_cfg
from tests.invariants import Invariants

SCENARIOS = ROOT / "tests" / "scenarios"
SAFETY_SUBSET = [
    "arming_refusals.yaml",
    "pressure_switch_stuck_low.yaml",
    "height_sensor_open.yaml",
    "loop_overrun.yaml",
    "valve_stuck.yaml",
    "estop.yaml",
    "personnel_zone.yaml",
    "overpressure.yaml",
]
BUS_FIRST_TRIP = {"loop_overrun.yaml": "node_lost"}
"""Where a bus path trips first on something else, by construction: during the 150 ms stall
the devices' 20 ms RPDO deadline expires and they take their error values (the DBC nodes'
command watchdog does the same), so the resuming loop sees them not operational at once."""


TRAJECTORY_EXCEPTIONS: dict[str, tuple[float, str]] = {}
"""Scenarios of the subset whose CANopen height trajectory parts from the DBC path's by more
than 1e-4 in: name -> (bound in inches, why). None: measured 0 to 2.2e-5 in, loop_overrun
1.1e-5 in (against direct 1.7e-2 in: both buses vent on the 20 ms deadline). Over the full
sweep (``benchmarks/bench_canopen.py --safety``, docs/PERFORMANCE.md) 40 of 46 stay within
1e-4 in of the DBC path; of the 6 that do not, 3 are lift-offs from the stops (each bus path
parts from direct too) and in 3 (height_sensor_frozen, pressure_sensor_stuck, exciter_window)
the DBC path parts from direct by 0.6-2.1e-3 in while CANopen stays within 1.3e-5 in of it (not
investigated further; the DBC frame map's 16-bit wiper is the likely cause)."""


def through_canopen(scn: Scenario) -> Scenario:
    """The same scenario, its config's bus replaced by the CANopen node table."""
    return dataclasses.replace(
        scn, io="can", cfg=dataclasses.replace(scn.cfg, can=canopen_cfg().can)
    )


def _both(name: str, duration_s: float | None = None) -> tuple[RunResult, RunResult]:
    scn = load_scenario(SCENARIOS / name)
    if duration_s is not None:
        scn = dataclasses.replace(scn, duration_s=duration_s)
    return run_scenario(dataclasses.replace(scn, io="direct")), run_scenario(through_canopen(scn))


@pytest.mark.parametrize(
    ("name", "duration_s"),
    [("step_type0.yaml", None), ("step_type1.yaml", None), ("drain.yaml", 30.0)],
)
def test_canopen_matches_direct(name: str, duration_s: float | None) -> None:
    """Steps of both types whole; the drain for its first 30 s (25 s of the 670 lb/s ramp,
    17,000 lb drained: the full 110 s run is in benchmarks/bench_canopen.py)."""
    d, c = _both(name, duration_s)
    assert c.final == d.final
    assert all(x["accepted"] for x in c.commands)
    diff = np.max(np.abs(c.columns["true_height_m"] - d.columns["true_height_m"]))
    print(f"{name}: max |dh| {diff / IN_M:.1e} in against direct")
    assert diff < 1e-5 * IN_M, diff / IN_M
    assert np.max(np.abs(c.columns["valve_command"] - d.columns["valve_command"])) < 1e-3
    assert c.columns["io_errors"].max() == 0


@pytest.mark.parametrize("name", SAFETY_SUBSET)
def test_safety_scenario_through_canopen(name: str) -> None:
    key = (name, "canopen")
    if key not in safety._CACHE:
        scn = load_scenario(safety.SAFETY / name)
        inv = Invariants()
        safety._CACHE[key] = (run_scenario(through_canopen(scn), observers=(inv,)), inv)
    safety.test_safety_scenario(name, "canopen")
    r, _ = safety._CACHE[key]
    d, _ = safety._run(name, "direct")  # shared with the safety suite's own run
    trips = [e["name"] for e in r.events if e["kind"] == "trip"]
    direct_trips = [e["name"] for e in d.events if e["kind"] == "trip"]
    # the decisive trip is the same; later ones may differ as through the DBC frame map (a
    # silent node's data are stale after 20 ms on a bus, 100 ms in memory)
    first = BUS_FIRST_TRIP.get(name, direct_trips[0] if direct_trips else None)
    assert (trips[0] if trips else None) == first, (trips, direct_trips)
    assert set(direct_trips) <= set(trips) | {"node_lost"}, (trips, direct_trips)
    assert r.final == d.final
    # the trajectory: the CANopen and the DBC path are both a bus (the same staleness and
    # command deadlines), so their height trajectories agree within 1e-4 in
    b, _ = safety._run(name, "can")  # shared with the safety suite's own DBC-path run
    h = r.columns["true_height_m"]
    dh_dbc = float(np.max(np.abs(h - b.columns["true_height_m"])))
    dh_direct = float(np.max(np.abs(h - d.columns["true_height_m"])))
    print(f"{name}: max |dh| {dh_dbc / IN_M:.1e} in against DBC, {dh_direct / IN_M:.1e} in direct")
    bound = TRAJECTORY_EXCEPTIONS.get(name, (1e-4, ""))[0]
    assert dh_dbc < bound * IN_M, (dh_dbc / IN_M, bound)
    if name not in BUS_FIRST_TRIP:  # and, where no bus deadline decides, within 1e-4 in of direct
        assert dh_direct < 1e-4 * IN_M, dh_direct / IN_M
