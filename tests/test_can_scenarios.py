"""``io: can``: the paper's scenarios give the same results through the CAN frames, the codec,
the driver and the simulated nodes as through the in-memory path, and the CAN-only faults
(bus-off, corrupted frames) are detected and counted.

Tolerances: the CAN path adds no latency in lockstep (the nodes report before the cycle and
take its commands after it, as the in-memory path does), quantises the potentiometer to the
same 16-bit counts and the pressures to 32 Pa (spring) and 1 kPa (supply) — below the ADC
noise of the sensors — and clips the valve command to 2^-15. So trajectories agree to a few
micro-inches; the tests allow 1e-4 in (≈ one potentiometer count).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import Action, load_scenario
from tests.conftest import IN_M, ROOT

SCENARIOS = ROOT / "tests" / "scenarios"


def _both(name: str) -> tuple[RunResult, RunResult]:
    scn = load_scenario(SCENARIOS / name)
    return (
        run_scenario(dataclasses.replace(scn, io="direct")),
        run_scenario(dataclasses.replace(scn, io="can")),
    )


@pytest.mark.parametrize("name", ["step_type0.yaml", "step_type1.yaml", "drain.yaml"])
def test_can_matches_direct(name: str) -> None:
    d, c = _both(name)
    assert c.final == d.final
    assert all(x["accepted"] for x in c.commands)
    diff = np.max(np.abs(c.columns["true_height_m"] - d.columns["true_height_m"]))
    assert diff < 1e-4 * IN_M
    assert np.max(np.abs(c.columns["valve_command"] - d.columns["valve_command"])) < 1e-3


def _run_can(timeline: tuple[Action, ...], duration_s: float) -> RunResult:
    scn = load_scenario(SCENARIOS / "step_type1.yaml")
    return run_scenario(
        dataclasses.replace(scn, io="can", timeline=timeline, duration_s=duration_s)
    )


def _at(t_s: float, do: str, **args: object) -> Action:
    return Action(round(t_s * 1e9), do, dict(args), None)


def test_bus_off_vents_within_the_node_timeout() -> None:
    """The controller's interface goes bus-off while armed: no frames either way, the nodes'
    20 ms command watchdogs vent the stand by themselves and the controller trips node_lost
    (data older than 100 ms); the driver reconnects once the bus is back."""
    tl = (
        _at(0.0, "mode", value="type1"),
        _at(0.0, "arm"),
        _at(2.0, "fault", name="bus_off"),
        _at(3.0, "clear_fault", name="bus_off"),
    )
    r = _run_can(tl, 5.0)
    trips = [e for e in r.events if e["kind"] == "trip" and e["name"] == "node_lost"]
    assert trips and 2.0 <= trips[0]["t_s"] <= 2.0 + 0.1 + 0.008
    t = r.columns["t_s"]
    # the simulated valve node closed the valve on its own within its 20 ms timeout
    k = int(np.searchsorted(t, 2.0 + 0.024))
    assert (
        r.columns["valve_position"][k:].max()
        < r.columns["valve_position"][: int(np.searchsorted(t, 2.0))].max()
    )
    assert r.final["state"] == "fault"


def test_frame_corruption_is_counted_and_survived() -> None:
    """2 % of all frames (both directions) get a flipped bit: every one is rejected by its CRC
    and counted, the loop keeps holding height (corrupted frames are dropped, fresh ones
    follow). At 10 % the valve node's 20 ms watchdog sees five lost commands in a row within
    seconds (p ≈ 0.19^5 per period) and vents, as it should on a bus that broken."""
    tl = (
        _at(0.0, "mode", value="type1"),
        _at(0.0, "arm"),
        _at(1.0, "fault", name="frame_corruption", value=0.02),
    )
    r = _run_can(tl, 4.0)
    assert r.final["state"] == "armed"
    dh = r.columns["true_height_m"] - r.scenario.cfg.spring.design_height_m
    assert np.max(np.abs(dh)) < 0.002 * IN_M
    assert r.columns["io_errors"][-1] > 20
