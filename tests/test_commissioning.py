"""The rehearsed commissioning (lockstep) on simulated stands that are not their config.

Two seeded stands (``--perturb 4`` and ``--perturb 10``: every constant the commissioning
identifies off the config by up to ±15 %, ADC noise as configured) are commissioned once each
(module-scoped) and scored against their truth. How the seeds were chosen: of seeds 1-10, the
uncalibrated config misses a design target on 3, 4 and 10 (type 1 overshoot 2.8 %, 4.4 %,
4.6 %; on the others the ±15 % errors happen to leave both targets met, which a test of
"calibration fixes it" cannot use), and seed 3's true stand fails the pressure-margin design
check (A_H 483 in²: 100,000 lb on the upper stop needs 215 psig, above the 205 psig relief), so
its overlay rightly refuses to arm (the report says so) and it has no "after" step.

K_N and the valve capacity are scored referred to the configured V_H (K_N·V_H,cfg/V_H): the
only form in which they are identifiable (``airspring_rt.programmes.fits``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from airspring_rt.app.cli import main
from airspring_rt.app.commission import Rehearsal, rehearse, write_outputs
from airspring_rt.app.commission_cli import _stand_file
from airspring_rt.app.config_loader import load_config
from airspring_rt.config import StandConfig
from sim_plant.true_plant import perturbed_overrides

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "config" / "sim.yaml"
SEEDS = (4, 10)

#: The issue's tolerances against truth (and each within its own U95).
TOLERANCE = {
    "spring.effective_area": 0.03,
    "spring.area_slope": 0.03,
    "bleed.nozzle_coefficient": 0.03,
    "natural_frequency": 0.03,
    "spring.sidewall_damping": 0.10,
    "supply.valve.flow_capacity": 0.10,
    "supply.valve.actuator_time_constant": 0.10,
}


def _stand(seed: int, out: Path) -> StandConfig:
    ov = perturbed_overrides(load_config(SIM), seed)
    return load_config(_stand_file(SIM, out, ov))


@pytest.fixture(scope="module")
def rehearsals(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[Rehearsal, Path]]:
    out: dict[int, tuple[Rehearsal, Path]] = {}
    for i, seed in enumerate(SEEDS):
        d = tmp_path_factory.mktemp(f"stand{seed}")
        reh = rehearse(_stand(seed, d), d, record=i == 0)  # one MCAP is enough to check
        write_outputs(reh, d)
        out[seed] = (reh, d)
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_every_programme_completes(
    rehearsals: dict[int, tuple[Rehearsal, Path]], seed: int
) -> None:
    reh, _ = rehearsals[seed]
    status = {name: p.status for name, p in reh.programmes.items()}
    assert set(status.values()) == {"done"}, status
    assert len(status) == 7


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("key", sorted(TOLERANCE))
def test_identified_within_u95_and_tolerance(
    rehearsals: dict[int, tuple[Rehearsal, Path]], seed: int, key: str
) -> None:
    reh, _ = rehearsals[seed]
    sc = reh.scores()[key]
    assert abs(sc["error"]) <= sc["u95"], sc
    assert abs(sc["rel_error"]) <= TOLERANCE[key], sc
    assert sc["rel_u95"] <= TOLERANCE[key], sc  # an uncertainty that says something


@pytest.mark.parametrize("seed", SEEDS)
def test_the_config_was_wrong(rehearsals: dict[int, tuple[Rehearsal, Path]], seed: int) -> None:
    """The stands really differ from their config: the identified values moved (by more than
    ten times their uncertainty) where the truth moved."""
    reh, _ = rehearsals[seed]
    from airspring_rt.app.commission import config_value

    for key in ("spring.effective_area", "spring.area_slope", "bleed.nozzle_coefficient"):
        it = reh.ident[key]
        old = config_value(reh.cfg, key)
        if abs(reh.truth[key] / old - 1.0) > 0.01:
            assert abs(it.value - old) > 10 * it.u95, key


@pytest.mark.parametrize("seed", SEEDS)
def test_nozzle_is_identified_relative_to_vh(
    rehearsals: dict[int, tuple[Rehearsal, Path]], seed: int
) -> None:
    """Physics limit: the nozzle decay measures K_N/V_H. On a stand whose V_H is off the
    config the identified K_N is the true one scaled by V_H,cfg/V_H, not the true one."""
    reh, _ = rehearsals[seed]
    v_ratio = reh.cfg.spring.volume_design_m3 / reh.true_cfg.spring.volume_design_m3
    absolute = reh.true_cfg.bleed.nozzle_coefficient_m2_s
    kn = reh.ident["bleed.nozzle_coefficient"]
    assert kn.value / absolute == pytest.approx(v_ratio, rel=0.005)
    if abs(v_ratio - 1.0) > 0.02:
        assert abs(kn.value - absolute) > kn.u95


@pytest.mark.parametrize("seed", SEEDS)
def test_overlay_meets_the_design_targets_where_the_config_misses(
    rehearsals: dict[int, tuple[Rehearsal, Path]], seed: int
) -> None:
    """Figure 10 at 41,500 lb: with the overlay type 0 damping lies in 0.6-0.8 and type 1
    overshoots less than 2 %; with the stand's config at least one of them fails."""
    reh, _ = rehearsals[seed]
    assert reh.before is not None and reh.after is not None
    assert all(reh.after.meets().values()), reh.after
    assert not all(reh.before.meets().values()), reh.before
    assert reh.before.type1 is not None and reh.after.type1 is not None
    # measurably: the overshoot the calibration removed is many times the one left
    assert reh.before.type1.overshoot_fraction > 2 * reh.after.type1.overshoot_fraction


def test_overlay_file(rehearsals: dict[int, tuple[Rehearsal, Path]]) -> None:
    reh, d = rehearsals[SEEDS[0]]
    text = (d / "calibrated.yaml").read_text()
    assert "base: stand.yaml" in text
    assert "never applied automatically" in text
    for key in TOLERANCE:
        if key == "natural_frequency":
            continue
        leaf = key.rpartition(".")[2]
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(leaf + ":"))
        assert "±" in line and "95 %" in line and "test " in line and "t = " in line, line
    cal = load_config(d / "calibrated.yaml")  # the loader accepts it
    assert reh.calibrated is not None
    for key in ("spring.effective_area", "bleed.nozzle_coefficient"):
        from airspring_rt.app.commission import config_value

        assert config_value(cal, key) == pytest.approx(reh.ident[key].value, rel=1e-3)
    # what the commissioning does not identify stays the stand's
    assert cal.spring.volume_design_m3 == reh.cfg.spring.volume_design_m3
    assert cal.control == reh.cfg.control
    assert cal.sim is not None and cal.sim.true_plant is not None  # same simulated stand


def test_report_and_raw_data(rehearsals: dict[int, tuple[Rehearsal, Path]]) -> None:
    _, d = rehearsals[SEEDS[0]]
    md = (d / "report.md").read_text()
    for needle in ("## Identified constants", "## Re-tuned gains", "## Design checks",
                   "## Step identification", "Eq. (9) with the identified", "V_H"):  # fmt: skip
        assert needle in md, needle
    assert "**+" in md or "**-" in md  # a moved value is called out
    pytest.importorskip("matplotlib")
    for f in ("figure7.png", "figure8.png", "figure9.png", "figure10.png"):
        assert (d / f).stat().st_size > 5000, f
    summary = json.loads((d / "summary.json").read_text())
    assert {p["status"] for p in summary["programmes"]} == {"done"}
    from drivers.recorder import read_messages

    topics: dict[str, int] = {}
    for msg in read_messages(d / "commissioning.mcap"):
        topics[msg[0]] = topics.get(msg[0], 0) + 1
    assert topics.get("/airspring/cycle", 0) > 10_000
    assert topics.get("/commission/programme", 0) >= 14  # start and end of each


def test_abort_mid_rehearsal_keeps_data_and_says_so(tmp_path: Path) -> None:
    """A disarm during the area sweep: that programme ends aborted with its partial data,
    nothing after it runs, the report says ABORTED, the nozzle's fit (completed before) is
    kept in the overlay."""
    reh = rehearse(_stand(SEEDS[0], tmp_path), tmp_path, check_steps=False, abort_at_s=25.0)
    write_outputs(reh, tmp_path)
    status = {n: p.status for n, p in reh.programmes.items()}
    assert status == {"bleed_nozzle": "done", "area_slope": "aborted"}, status
    sweep = reh.programmes["area_slope"]
    assert "left armed" in sweep.reason
    assert sweep.traces  # the points taken before the disarm
    md = (tmp_path / "report.md").read_text()
    assert "**ABORTED:** area_slope" in md
    assert "bleed.nozzle_coefficient" in reh.ident and "spring.area_slope" not in reh.ident
    assert (tmp_path / "commissioning.mcap").stat().st_size > 0
    assert math.isfinite(sweep.end_t_s)


def test_cli_refuses_bad_arguments(tmp_path: Path) -> None:
    assert main(["commission", "rehearse", "--out", str(tmp_path), "--perturb", "1",
                 "--spread", "1.5"]) == 2  # fmt: skip
    with pytest.raises(SystemExit):
        main(["commission", "rehearse"])  # --out is required
    for w in ("nan", "-1", "1e9", "0"):  # the worst single values
        assert main(["commission", "rehearse", "--out", str(tmp_path), "--weight", w]) == 2
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert main(["commission", "rehearse", "--out", str(blocker / "sub")]) == 2
