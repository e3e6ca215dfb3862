"""Random-sequence safety tests: seeded random timelines (``tests/random_timelines.py``) in
lockstep through both I/O paths, the invariants of ``tests/invariants.py`` on every cycle
against the plant's truth (docs/SAFETY.md, "Random-sequence safety tests").

CI runs :data:`DIRECT_SEEDS` through ``io: direct`` and :data:`CAN_SEEDS` through ``io: can``
with the short ``ci`` profile (a few hundred runs, spread over ``RANDOM_SAFETY_JOBS`` worker
processes, default 2), plus :data:`REGRESSION_SEEDS` — seeds that failed once, each with what
failed and what was fixed — and the reduced scenarios of
``tests/scenarios/safety/regressions/`` (with their ``expect:``). The benchmark
``benchmarks/bench_random_safety.py`` runs ≥ 10,000 with the longer ``full`` profile. A failure
names the seed and the path; reproduce it with
``.venv/bin/python benchmarks/bench_random_safety.py --seed S --io IO --profile P``.
"""

from __future__ import annotations

import multiprocessing
import os
from pathlib import Path
from typing import Any

import pytest

from airspring_rt.app.scenario import Action, Scenario, load_scenario
from sim_plant.faults import CAN_ONLY, FAULTS
from tests.conftest import ROOT
from tests.random_timelines import (
    LB_N,
    MENU,
    Outcome,
    base_config,
    describe,
    random_scenario,
    reduce,
    run_scenario_checked,
    run_seed,
    run_seed_args,
    to_yaml,
)
from tests.test_safety_scenarios import test_safety_scenario as check_safety_scenario

DIRECT_SEEDS = range(150)
CAN_SEEDS = range(150, 250)

#: (seed, io, profile) that failed once, and why; run always.
REGRESSION_SEEDS: list[tuple[int, str, str]] = []
REGRESSIONS = ROOT / "tests" / "scenarios" / "safety" / "regressions"
#: Reduced scenarios that no output of the controller can pass (the physics decides), each with
#: the measurement that shows it; strict, so that one that starts to pass fails until its entry
#: is removed. The scenario's description has the figures.
XFAIL_REGRESSIONS: dict[str, str] = {
    "exciter_stuck_on_resonant_standby_27668lb": (
        "seed 20899: a 772 lbf exciter 0.9 % above f_n, its contactor welded, shakes the "
        "vented vehicle on its lower stop at 51.9 mm/s while armed in standby; every output "
        "forced from the fault does no better (vent 51.4, land 50.1, hold 55.3, control with "
        "the damper 55.6 mm/s): the valve only adds air, the nozzle alone builds the preload "
        "(~0.9 psi/s); the E-stop chain (the amplifier's power) is the remedy"
    ),
    "landing_blow_near_stop_leak_55358lb": (
        "seed 22172: a blow at the generator's bound (18 mm/s) on a vehicle landing 3 mm above "
        "its stop, sinking on nozzle and a 1.3 K_N leak, strikes it at 24.1 mm/s; no output "
        "adds force within 3 mm (without the leak 19.0, at a 75 % blow 20.5 mm/s)"
    ),
    "standby_blow_near_stop_40738lb": (
        "seed 23303: a blow at the generator's bound (18 mm/s) downward 0.2 mm above the stop "
        "on a vehicle sinking onto it in standby: it rebounds while the blow still pushes and "
        "falls back at 21.4 mm/s; nothing acts within 0.2 mm (20.3 mm/s at a 75 % blow)"
    ),
    "landing_blow_near_stop_59319lb": (
        "seed 24049: a blow at the generator's bound (18 mm/s) downward on a 59,319 lb vehicle "
        "sinking onto its stop in a landing: 20.2 mm/s (the blow plus the landing's motion)"
    ),
    "exciter_stuck_on_landing_12338lb": (
        "seed 23806: a welded exciter at 1,768 lbf, 8 Hz shakes a 12,338 lb vehicle at 28 mm/s "
        "velocity amplitude; the landing after the disarm lowers it onto its stop at ~30 mm/s "
        "(only holding it at height under control would keep it off; the E-stop chain cuts the "
        "amplifier)"
    ),
    "armed_bouncing_on_stop_45685lb": (
        "seed 26022: armed 74 ms before a contact the vehicle, bouncing on its lower stop after "
        "a blow while disarmed, was already making: 22.0 mm/s armed, 22.8 mm/s in the same run "
        "without the arm; the valve's lag lets no output add force within 74 ms"
    ),
    "standby_blow_fill_beyond_rating_46705lb": (
        "seed 35648: armed in standby (vented) with the vehicle resting on its stop under a "
        "fill beyond the rating (1,253 lb/s), a blow up at the generator's bound throws it off "
        "and it falls back at 23.0 mm/s; standby adds no air; 19.9 mm/s at the rating, 18.1 at "
        "a 75 % blow, 3.4 without the blow (the class of seed 23303)"
    ),
}

#: Reduced scenarios that a controller could pass but ours does not yet: a weakness of the loop,
#: found by the random benchmark and kept (strict, like the above) until it is fixed; each with
#: what was tried. Not physics: do not move one into XFAIL_REGRESSIONS without a measurement.
WEAKNESS_REGRESSIONS: dict[str, str] = {
    "landing_sensor_step_below_jump_64421lb": (
        "seed 34362: a height reading that steps back 0.0999 in in one sample (a drift fault set "
        "again; just below the 0.1 in jump check) and then drifts at 1.9 mm/s: a still landing "
        "takes it for a bounce and its damper opens the supply isolation valve for over 1 s "
        "(valve 0.7 %) while the vehicle does not move. A per-sample change far beyond any "
        "physical speed should hold the damper off"
    ),
    "drift_exciter_8000lb": (
        "seed 36224: a height reading drifting at -0.055 in/s on 8,000 lb is named by no row "
        "(gas_balance trips on it in 1.6 s at 41,500 lb, not at 8,000 lb; a leak warning comes "
        "at 7.3 s); the loop raises the vehicle onto its upper stop and a requested exciter "
        "(2,492 lbf, 26 Hz) shakes it there at 23.5-44 mm/s while armed until exciter_window"
    ),
}
# (liftoff_blow_up_fall_back_8704lb and liftoff_false_drain_leak_8000lb were kept here until
# the lift hand-over kept the float flow as the set-point ramp's feed-forward and withheld an
# announced drain's feed-forward near the lower stop: control.step's docstring)

_CASES = sorted(
    {(s, "direct", "ci") for s in DIRECT_SEEDS}
    | {(s, "can", "ci") for s in CAN_SEEDS}
    | set(REGRESSION_SEEDS),
    key=lambda c: (c[2], c[1], c[0]),
)


@pytest.fixture(scope="module")
def outcomes(request: pytest.FixtureRequest) -> dict[tuple[int, str, str], Outcome]:
    """Every selected case of this module, run once, in parallel."""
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
    return {(o.seed, o.io, o.profile): o for o in done}


def _message(o: Outcome) -> str:
    lines = [f"{o.key}: {len(o.violations)} violation(s), trips {list(o.trips)}"]
    lines += [f"  t={t:.3f} s  {what}" for t, what in o.violations]
    lines.append(
        "reproduce: .venv/bin/python benchmarks/bench_random_safety.py "
        f"--seed {o.seed} --io {o.io} --profile {o.profile}"
    )
    return "\n".join(lines)


@pytest.mark.slow
@pytest.mark.parametrize("case", [pytest.param(c, id=f"{c[1]}-{c[0]}-{c[2]}") for c in _CASES])
def test_random_timeline_keeps_the_invariants(
    case: tuple[int, str, str], outcomes: dict[tuple[int, str, str], Outcome]
) -> None:
    o = outcomes[case]
    assert o.violations == (), _message(o)


def _regressions() -> list[Any]:
    return [
        pytest.param(
            p,
            id=p.stem,
            marks=[pytest.mark.xfail(strict=True, raises=AssertionError,
                                     reason=XFAIL_REGRESSIONS[p.stem])]
            if p.stem in XFAIL_REGRESSIONS
            else [pytest.mark.xfail(strict=True, raises=AssertionError,
                                    reason="weakness: " + WEAKNESS_REGRESSIONS[p.stem])]
            if p.stem in WEAKNESS_REGRESSIONS
            else [],
        )
        for p in sorted(REGRESSIONS.glob("*.yaml"))
    ]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("path", _regressions())
def test_regression_scenario(path: Path) -> None:
    """The reduced scenario of a seed that failed once: the invariants on every cycle and its
    ``expect:``, checked as every safety scenario is (tests/test_safety_scenarios.py);
    :data:`XFAIL_REGRESSIONS` are expected to fail (no output can pass them)."""
    scn = load_scenario(path)
    check_safety_scenario(f"{REGRESSIONS.name}/{path.name}", scn.io)


def test_the_generator_is_deterministic_and_covers_the_menu(tmp_path: Path) -> None:
    """Same seed, same timeline; direct draws no CAN-only fault; over the CI seeds every
    action and every fault is drawn, and absurd weight rates and set-points among them; a
    generated scenario survives to_yaml/load_scenario."""
    seen: set[str] = set()
    faults: set[str] = set()
    absurd = {"weight_rate": 0, "set_height": 0, "step": 0}
    for seed, io, profile in _CASES:
        scn = random_scenario(seed, io, profile)
        assert scn == random_scenario(seed, io, profile)
        cfg = scn.cfg
        w_lo, w_hi = cfg.vehicle.weight_min_n, cfg.vehicle.weight_max_n
        assert w_lo <= scn.weight_n <= w_hi
        assert 0 < scn.duration_s <= 40.0
        assert [a.t_ns for a in scn.timeline] == sorted(a.t_ns for a in scn.timeline)
        for a in scn.timeline:
            seen.add(a.do)
            if a.do == "fault":
                faults.add(a.args["name"])
                assert io == "can" or a.args["name"] not in CAN_ONLY, (seed, a)
            if a.do == "weight_ramp":
                assert w_lo <= a.args["to"] <= w_hi
            if a.do == "weight_rate" and abs(a.args["value"]) >= 1e5:
                absurd["weight_rate"] += 1
            if a.do in ("set_height", "step") and abs(a.args["value"]) >= 0.1:
                absurd[a.do] += 1
    assert seen >= set(MENU) | {"clear_fault"}, set(MENU) - seen
    assert faults == set(FAULTS), set(FAULTS) - faults
    assert min(absurd.values()) >= 3, absurd
    scn = random_scenario(3, "can", "full")
    path = tmp_path / "s.yaml"
    path.write_text(to_yaml(scn, "seed 3", config=str(ROOT / "config" / "sim.yaml")))
    back = load_scenario(path)
    assert [(a.t_ns, a.do) for a in back.timeline] == [(a.t_ns, a.do) for a in scn.timeline]
    assert back.weight_n == pytest.approx(scn.weight_n) and back.start == scn.start
    assert back.duration_s == scn.duration_s and back.io == "can"
    for a, b in zip(scn.timeline, back.timeline, strict=True):
        for key, value in a.args.items():
            if isinstance(value, float):
                assert b.args[key] == pytest.approx(value), (a, b)
            else:
                assert b.args[key] == value, (a, b)


def test_the_ci_profile_is_the_full_profile_shortened() -> None:
    """Same weight, start and menu as the benchmark's profile for a seed; only the duration
    and the number of actions shrink."""
    for seed in range(20):
        full, ci = random_scenario(seed, "direct", "full"), random_scenario(seed, "direct", "ci")
        assert ci.weight_n == full.weight_n and ci.start == full.start
        assert 6.0 <= ci.duration_s <= 14.0
        assert 15.0 <= full.duration_s <= 40.0


def test_a_short_random_run_is_checked_through_can() -> None:
    """One run through ``io: can`` in the quick tier, so the path's plumbing (rogue senders,
    the warm-up) is exercised without the slow marker."""
    _, inv = run_scenario_checked(random_scenario(10_001, "can", "ci"))
    assert inv.violations == []


@pytest.mark.slow
def test_a_violation_is_reduced_to_the_actions_it_needs() -> None:
    """The benchmark's reduction: a blow no output can answer (5,000 lbf for 0.1 s on
    8,000 lb, what the generator never draws) among unrelated actions is cut after the
    violation and stripped to the arm and the blow."""
    ms = 1_000_000
    tl = (
        Action(0, "mode", {"value": "type1"}, None), Action(0, "arm", {}, None),
        Action(300 * ms, "step", {"value": 0.001}, None),
        Action(500 * ms, "exciter_request", {}, None),
        Action(700 * ms, "force_pulse", {"force": -5000 * LB_N, "duration": 0.1}, None),
        Action(1200 * ms, "step", {"value": -0.001}, None),
        Action(2000 * ms, "weight_rate", {"value": -100.0}, None),
    )  # fmt: skip
    scn = Scenario("reduce", base_config(), "direct", 8000 * LB_N, "at_height", 2.5, tl)
    got = reduce(scn)
    assert got is not None
    small, (t, what) = got
    assert "while armed" in what and 0.7 < t < 0.9
    assert [a.do for a in small.timeline if a.do != "mode"] == ["arm", "force_pulse"]
    assert small.duration_s < scn.duration_s
    line = describe(small)
    assert "force_pulse -5000 lbf" in line and "8000 lb at_height" in line
