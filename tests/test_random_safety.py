"""Random-sequence safety tests: seeded random timelines (``tests/random_timelines.py``) in
lockstep through both I/O paths, the invariants of ``tests/invariants.py`` on every cycle
against the plant's truth (docs/SAFETY.md, "Random-sequence safety tests").

CI runs :data:`DIRECT_SEEDS` through ``io: direct`` and :data:`CAN_SEEDS` through ``io: can``
(a few hundred runs, spread over ``RANDOM_SAFETY_JOBS`` worker processes, default 2), plus
:data:`REGRESSION_SEEDS` — seeds that failed once, each with what failed and what was fixed —
and the reduced scenarios of ``tests/scenarios/safety/regressions/``. The benchmark
``benchmarks/bench_random_safety.py`` runs ≥ 10,000. A failure names the seed and the path;
reproduce it with ``.venv/bin/python benchmarks/bench_random_safety.py --seed S --io IO``.
"""

from __future__ import annotations

import multiprocessing
import os
from typing import Any

import pytest

from airspring_rt.app.lockstep import run_scenario
from airspring_rt.app.scenario import load_scenario
from sim_plant.faults import CAN_ONLY, FAULTS
from tests.conftest import ROOT
from tests.invariants import Invariants
from tests.random_timelines import Outcome, random_scenario, run_seed, run_seed_args, to_yaml

DIRECT_SEEDS = range(130)
CAN_SEEDS = range(70)

#: (seed, io) that failed once, and why; run always.
REGRESSION_SEEDS: list[tuple[int, str]] = [
    # generator: a 4,500 lbf, 80 ms blow lifted 71,000 lb resting on its lower stop (armed in
    # sealed): back on the stop at 38 mm/s whatever the outputs. Pulses now give the vehicle
    # at most 90 % of the contact speed (random_timelines._pulse).
    (13, "can"),
]
REGRESSIONS = ROOT / "tests" / "scenarios" / "safety" / "regressions"

_CASES = sorted(
    {(s, "direct") for s in DIRECT_SEEDS}
    | {(s, "can") for s in CAN_SEEDS}
    | set(REGRESSION_SEEDS),
    key=lambda c: (c[1], c[0]),
)


@pytest.fixture(scope="module")
def outcomes(request: pytest.FixtureRequest) -> dict[tuple[int, str], Outcome]:
    """Every selected (seed, io) of this module, run once, in parallel."""
    wanted = [
        item.callspec.params["case"]
        for item in request.session.items
        if item.module is request.module
        and hasattr(item, "callspec")
        and "case" in item.callspec.params
    ]
    jobs = int(os.environ.get("RANDOM_SAFETY_JOBS", "2"))
    if jobs <= 1 or len(wanted) <= 1:
        return {case: run_seed(*case) for case in wanted}
    with multiprocessing.get_context("spawn").Pool(jobs) as pool:
        done = pool.map(run_seed_args, wanted, chunksize=2)
    return {(o.seed, o.io): o for o in done}


def _message(o: Outcome) -> str:
    lines = [f"{o.key}: {len(o.violations)} violation(s), trips {list(o.trips)}"]
    lines += [f"  t={t:.3f} s  {what}" for t, what in o.violations]
    lines.append(
        "reproduce: .venv/bin/python benchmarks/bench_random_safety.py "
        f"--seed {o.seed} --io {o.io}"
    )
    return "\n".join(lines)


@pytest.mark.slow
@pytest.mark.parametrize("case", [pytest.param(c, id=f"{c[1]}-{c[0]}") for c in _CASES])
def test_random_timeline_keeps_the_invariants(
    case: tuple[int, str], outcomes: dict[tuple[int, str], Outcome]
) -> None:
    o = outcomes[case]
    assert o.violations == (), _message(o)


@pytest.mark.parametrize("path", sorted(REGRESSIONS.glob("*.yaml")), ids=lambda p: p.stem)
def test_regression_scenario_keeps_the_invariants(path: Any) -> None:
    scn = load_scenario(path)
    inv = Invariants()
    run_scenario(scn, observers=(inv,))
    assert inv.violations == [], (path.name, scn.description, inv.violations)


def test_the_generator_is_deterministic_and_covers_the_menu(tmp_path: Any) -> None:
    """Same seed, same timeline; direct draws no CAN-only fault; over the CI seeds every
    action and every fault is drawn; a generated scenario survives to_yaml/load_scenario."""
    seen: set[str] = set()
    faults: set[str] = set()
    cfg_range = None
    for seed, io in _CASES:
        scn = random_scenario(seed, io)
        assert scn == random_scenario(seed, io)
        cfg = scn.cfg
        cfg_range = (cfg.vehicle.weight_min_n, cfg.vehicle.weight_max_n)
        assert cfg_range[0] <= scn.weight_n <= cfg_range[1]
        assert 15.0 <= scn.duration_s <= 40.0
        assert [a.t_ns for a in scn.timeline] == sorted(a.t_ns for a in scn.timeline)
        for a in scn.timeline:
            seen.add(a.do)
            if a.do == "fault":
                faults.add(a.args["name"])
                assert io == "can" or a.args["name"] not in CAN_ONLY, (seed, a)
            if a.do == "weight_ramp":
                assert cfg_range[0] <= a.args["to"] <= cfg_range[1]
    assert seen >= {
        "arm", "disarm", "mode", "step", "set_height", "weight_rate", "weight_ramp", "exciter",
        "exciter_request", "exciter_release", "force_pulse", "input", "supply", "fault",
        "clear_fault", "reset", "stall",
    }  # fmt: skip
    assert faults == set(FAULTS)
    scn = random_scenario(3, "can")
    path = tmp_path / "s.yaml"
    path.write_text(to_yaml(scn, "seed 3", config=str(ROOT / "config" / "sim.yaml")))
    back = load_scenario(path)
    assert [(a.t_ns, a.do) for a in back.timeline] == [(a.t_ns, a.do) for a in scn.timeline]
    assert back.weight_n == pytest.approx(scn.weight_n) and back.start == scn.start
