"""Normal runs are silent (issues 10 and 15, "Done when"): the scenarios a test stand runs every
day — steps in type 0 and type 1, drains with both tested nozzles, the sealed bounce, the
exciter at 5–30 Hz, figure 10 and the lift-off from the stops — raise no trip, no warning, no
dropped feed-forward and no refused command, through both I/O paths, with the safety
invariants (tests/invariants.py) holding on every cycle against the plant's truth.

One noise seed per scenario and path here (CI); ``benchmarks/bench_detection.py`` runs the
same list over several seeds to measure the false-alarm rates in docs/SAFETY.md.
"""

from __future__ import annotations

import dataclasses

import pytest

from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import Scenario, load_scenario
from tests.conftest import ROOT
from tests.invariants import Invariants

SCENARIOS = ROOT / "tests" / "scenarios"

#: The normal scenarios (file names under tests/scenarios/) and what each stands for.
NORMAL: tuple[tuple[str, str], ...] = (
    ("step_type0.yaml", "0.1 in step, type 0, 41,500 lb"),
    ("step_type1.yaml", "0.1 in step, type 1, 41,500 lb"),
    ("drain.yaml", "drain 80,000 → 20,000 lb at 670 lb/s, nozzle 2.68e-4 in²/s, type 1"),
    ("drain_feedforward.yaml", "the same drain, nozzle 3.2e-4 in²/s, with the feed-forward"),
    ("bounce_sealed.yaml", "sealed bounce after a 2,000 lbf pulse (figure 9)"),
    ("exciter_sweep.yaml", "exciter 500 lbf at 5, 10, 20 and 30 Hz, type 1"),
    ("figure10.yaml", "figure 10: type 0 at G_0/3 with a stick-slip stem"),
    ("lift_from_stops.yaml", "lift-off of 100,000 lb from the lower stop, type 1"),
)
IO_PATHS = ("direct", "can")

#: Event kinds that are not silent: a trip (of any action, warnings included), a withdrawn
#: exciter, a dropped weight-rate announcement, a refused command.
LOUD_KINDS = frozenset({"trip", "withdrawn", "dropped", "refused"})


def normal_scenario(name: str, io: str, seed: int) -> Scenario:
    """The normal scenario ``name`` through ``io`` with the simulator's noise seed ``seed``."""
    scn = load_scenario(SCENARIOS / name)
    cfg = scn.cfg
    assert cfg.sim is not None
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, seed=seed))
    return dataclasses.replace(scn, cfg=cfg, io=io)


def loud_events(r: RunResult) -> list[tuple[float, str, str]]:
    return [
        (round(float(e["t_s"]), 3), str(e["kind"]), str(e["name"]))
        for e in r.events
        if e["kind"] in LOUD_KINDS
    ]


@pytest.mark.parametrize("io", IO_PATHS)
@pytest.mark.parametrize("name", [n for n, _ in NORMAL])
def test_a_normal_run_raises_nothing(name: str, io: str) -> None:
    inv = Invariants()
    r = run_scenario(normal_scenario(name, io, seed=1), observers=(inv,))
    assert loud_events(r) == [], loud_events(r)
    assert inv.violations == [], inv.violations
    assert all(c["accepted"] for c in r.commands), [c for c in r.commands if not c["accepted"]]
    assert r.final["state"] == "armed"
    assert sum(r.columns["fault"]) == 0.0
