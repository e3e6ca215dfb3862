"""The paper, reproduced: the real control cycle against the nonlinear plant, lockstep virtual
time (tests/scenarios/*.yaml are the scenarios; users can copy them).

Where a figure here differs from the paper's text, the reason is in the test's docstring.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize, signal

from airspring_rt import physics as ph
from airspring_rt.app.config_loader import load_config
from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import Scenario, load_scenario
from tests.conftest import IN_M, LB_N, ROOT

SCENARIOS = ROOT / "tests" / "scenarios"


def _run(name: str, **overrides: object) -> RunResult:
    scn = load_scenario(SCENARIOS / name)
    if overrides:
        scn = _with(scn, **overrides)
    return run_scenario(scn)


def _with(scn: Scenario, mode: str | None = None, **set_: object) -> Scenario:
    if set_:
        doc_overrides = {k.replace("__", "."): v for k, v in set_.items()}
        base = _scenario_overrides(scn)
        base.update(doc_overrides)
        cfg = load_config(ROOT / "config" / "sim.yaml", base)
        scn = dataclasses.replace(scn, cfg=cfg)
    if mode is not None:
        tl = tuple(
            dataclasses.replace(a, args={"value": mode}) if a.do == "mode" else a
            for a in scn.timeline
        )
        scn = dataclasses.replace(scn, timeline=tl)
    return scn


def _scenario_overrides(scn: Scenario) -> dict[str, object]:
    import yaml

    data = yaml.safe_load(Path(scn.file).read_text())
    return dict(data.get("set") or {})


def _dh(r: RunResult, truth: bool = True) -> np.ndarray:
    col = "true_height_m" if truth else "height_m"
    return r.columns[col] - r.scenario.cfg.spring.design_height_m


def _fit_third_order(t: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Fit y(t) (a unit step response) with K/((τ s + 1)(s²/ω² + 2ζ s/ω + 1)): (τ, ω, ζ)."""

    def model(x: np.ndarray) -> np.ndarray:
        tau, w, z, k = x
        sys = signal.lti([k], np.polymul([tau, 1.0], [1.0 / w**2, 2.0 * z / w, 1.0]))
        _, out, _ = signal.lsim(sys, np.ones_like(t), t)
        return np.asarray(out)

    res = optimize.least_squares(
        lambda x: model(x) - y,
        x0=[0.5, 2.0, 0.7, 1.0],
        bounds=([1e-3, 0.1, 0.05, 0.5], [10, 20, 2, 1.5]),
    )
    tau, w, z, _ = res.x
    return float(tau), float(w), float(z)


# -- command steps at 41,500 lb, the paper's rules, a linear valve -----------------------------


def test_type0_step_matches_B3() -> None:
    """Type 0, 0.1 in step: the dominant pair's damping lies in the paper's 0.6-0.8 band, the
    overshoot in 3-12 % (the exact linear model of (B2) gives 6.7 %; the plant adds the spring
    mode's ripple, the ADC noise and the valve actuator's lag), and the steady error is no more
    than (B11)'s 0.1/(1 + G_0) ≈ 0.0002 in (plus one ADC count)."""
    r = _run("step_type0.yaml")
    t, dh = r.columns["t_s"], _dh(r)
    sel = t >= 2.0
    y = dh[sel] / (0.1 * IN_M)
    tau, w, zeta = _fit_third_order(t[sel] - 2.0, y)
    assert 0.6 <= zeta <= 0.8, (tau, w, zeta)
    overshoot = y.max() - 1.0
    assert 0.03 <= overshoot <= 0.12
    g0 = ph.tuning(r.scenario.cfg).G_0
    steady = abs(np.mean(dh[t > 12.0]) - 0.1 * IN_M)
    assert steady <= 0.1 * IN_M / (1 + g0) + 0.2e-3 * IN_M


def test_type1_step_overshoot_and_settling() -> None:
    """Type 1 (B4): overshoot below 2 %, inside ±5 % of the step within 3.5 s."""
    from airspring_rt.app.analysis import step_metrics

    r = _run("step_type1.yaml")
    sm = step_metrics(r.columns["t_s"], r.columns["true_height_m"], 2.0, 0.1 * IN_M)
    assert sm.overshoot_fraction < 0.02
    assert sm.settling_5pct_s <= 3.5
    assert abs(sm.steady_error_m) < 0.001 * IN_M


@pytest.mark.parametrize("mode", ["type0", "type1"])
def test_weight_change_B11_B13(mode: str) -> None:
    """A 5,000 lb reduction that the controller is not told of: type 0 settles at (B11),
    Δh = ΔW/(k_l (1 + G_0)) ≈ 0.0039 in, within 20 %; type 1 returns to |Δh| < 0.001 in (B13)."""
    r = _run("weight_change.yaml", mode=mode)
    t, dh = r.columns["t_s"], _dh(r)
    settled = float(np.mean(dh[t > 25.0]))
    cfg = r.scenario.cfg
    if mode == "type1":
        assert abs(settled) < 0.001 * IN_M
    else:
        tune = ph.tuning(cfg)
        op = ph.operating_point(cfg, 39_000 * LB_N)  # mid-way; k_l (1 + G_0) barely moves
        g0 = ph.loop_gain(cfg, op.weight_n, tune, "none")
        b11 = 5000 * LB_N / (op.k_l_n_m * (1 + g0))
        assert settled == pytest.approx(b11, rel=0.2)


# -- the drain ----------------------------------------------------------------------------------


def _drain_figures(r: RunResult) -> tuple[float, float]:
    t, dh = r.columns["t_s"], _dh(r)
    t_end = 5.0 + 60_000 / 670
    during = float(np.max(np.abs(dh[(t > 5.0) & (t < t_end)])))
    after = float(np.max(np.abs(dh[t >= t_end])))
    return during, after


def test_drain_type1_paper_analog() -> None:
    """80,000 → 20,000 lb at 670 lb/s, type 1, nozzle (A1) × 1.25, no feed-forward (the paper's
    analog system): inside the exciter's ±0.25 in throughout. Measured ≈0.027 in during and
    ≈0.044 in after; linear theory says ≈0.02 and 0.06-0.08 in, whose (C3)/(C4) constants are
    conservative by 20-40 % (PAPER_NOTES 12). Near the end of the drain the valve shuts for a
    few seconds: eq. (4) is adiabatic, the air left in the spring has cooled to ≈0.72 T and
    (A1), derived for constant T, undersizes the nozzle by 1/0.72 (see drain_feedforward)."""
    r = _run("drain.yaml")
    during, after = _drain_figures(r)
    assert during < 0.25 * IN_M and after < 0.25 * IN_M
    assert 0.01 * IN_M < during < 0.05 * IN_M
    assert 0.02 * IN_M < after < 0.08 * IN_M


def test_drain_feedforward_holds_within_10_mil() -> None:
    """With the weight-rate feed-forward and a nozzle sized for the adiabatic drain:
    |Δh| ≤ 0.01 in during and after the drain; without it, the same stand shows the paper's
    ≈0.02 in during and ≈0.06 in after."""
    with_ff = _run("drain_feedforward.yaml")
    without = _run("drain_feedforward.yaml", control__feedforward=False)
    d1, a1 = _drain_figures(with_ff)
    d0, a0 = _drain_figures(without)
    assert d1 <= 0.01 * IN_M and a1 <= 0.01 * IN_M
    assert d0 > 0.01 * IN_M and a0 > 0.04 * IN_M


_HEAD = "config: ../../config/sim.yaml\nduration: '4 s'\n"

# -- scenario files ------------------------------------------------------------------------------


def test_example_scenario_runs_and_records(tmp_path: Path) -> None:
    """The issue's example runs end to end through the CLI and writes the three files."""
    import json

    from airspring_rt.app.cli import main
    from drivers.recorder import read_messages

    out = tmp_path / "run"
    assert (
        main(["scenario", "run", str(SCENARIOS / "example.yaml"), "--out", str(out), "--quiet"])
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    for key in ("duration_s", "loop_rate_hz", "io", "metrics", "events", "commands", "final"):
        assert key in summary
    for key in ("max_abs_height_error_m", "final_height_error_m", "max_pressure_gauge_pa"):
        assert isinstance(summary["metrics"][key], float)
    assert summary["final"] == {"state": "disarmed", "mode": "type1", "exciter_enabled": False}
    assert all(c["accepted"] for c in summary["commands"])
    assert (out / "plot.png").stat().st_size > 10_000
    topics: dict[str, int] = {}
    for m in read_messages(out / "run.mcap"):
        topics[m.topic] = topics.get(m.topic, 0) + 1
    n = summary["cycles"]
    assert topics["/airspring/cycle"] == n and topics["/sim/plant"] == n
    assert topics["/airspring/events"] >= len(summary["events"]) - 1
    assert main(["report", str(out), "--json"]) == 0


@pytest.mark.parametrize(
    ("text", "key", "problem"),
    [
        ("duration: '4 s'\ntimeline: []\n", "config", "missing key"),
        (
            "config: ../../config/sim.yaml\nduration: '4 kg'\ntimeline: []\n",
            "duration",
            "wrong dimension",
        ),
        (
            _HEAD + "timeline:\n  - {at: '1 s', do: jump}\n",
            "timeline[0].do",
            "unknown action",
        ),
        (
            _HEAD + "timeline:\n  - {at: '9 s', do: arm}\n",
            "timeline[0].at",
            "outside the scenario's duration",
        ),
        (
            _HEAD + "timeline:\n  - {at: '1 s', do: step}\n",
            "timeline[0].value",
            "missing argument",
        ),
        (
            "config: ../../config/sim.yaml\nset: {bleed.nozle: 1}\nduration: '4 s'\ntimeline: []\n",
            "bleed.nozle",
            "unknown key",
        ),
        (
            "config: ../../config/sim.yaml\nduration: '4 s'\ntimeline:\n"
            "  - {at: '1 s', do: mode, value: type2}\n",
            "timeline[0].value",
            "not an allowed choice",
        ),
    ],
)
def test_malformed_scenario_refused_with_line(
    tmp_path: Path, text: str, key: str, problem: str
) -> None:
    from airspring_rt.errors import ConfigError

    d = tmp_path / "a" / "b"
    d.mkdir(parents=True)
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "sim.yaml").write_text((ROOT / "config" / "sim.yaml").read_text())
    (tmp_path / "config" / "langley.yaml").write_text(
        (ROOT / "config" / "langley.yaml").read_text()
    )
    p = d / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert e.value.key == key and problem in e.value.problem
    assert e.value.file == str(p) and e.value.line is not None


def test_lockstep_is_deterministic() -> None:
    a = _run("step_type1.yaml")
    b = _run("step_type1.yaml")
    assert np.array_equal(a.columns["height_m"], b.columns["height_m"])
    assert math.isfinite(float(a.columns["height_m"][-1]))


# -- figure 9, bumpless starts and mode changes ------------------------------------------------


def test_sealed_bounce_frequency_matches_eq9() -> None:
    """Figure 9's method on the simulated stand: armed, mode sealed, a force pulse; the damped
    frequency read from the trace is within 1 % of eq. (9) and the damping is ζ_W's 0.3 %."""
    from airspring_rt.app.analysis import free_decay

    r = _run("bounce_sealed.yaml")
    t = r.columns["t_s"]
    sel = t > 1.8
    dm = free_decay(t[sel], r.columns["height_m"][sel])
    op = ph.operating_point(r.scenario.cfg, 41_500 * LB_N)
    assert dm.damped_frequency_hz == pytest.approx(
        op.f_n_hz * math.sqrt(1 - op.zeta_w**2), rel=0.01
    )
    assert dm.damping_ratio == pytest.approx(op.zeta_w, rel=0.3)
    assert r.columns["bleed_open"][sel].max() == 0.0  # sealed: bleed closed


def test_lift_from_stops_at_max_weight() -> None:
    """Armed with 100,000 lb resting on the lower stop, its weight unknown: the lift-off
    programme fills fast to what the lightest vehicle needs, then no faster than would raise a
    floating vehicle at lift_rise_speed, until it lifts off; control starts bumplessly and
    ramps to H; the vehicle never comes near the upper stop, touches no stop again, and the
    spring stays below the relief set-point."""
    r = _run("lift_from_stops.yaml")
    cfg = r.scenario.cfg
    dh = _dh(r)
    t = r.columns["t_s"]
    assert dh[t < 1.0].max() < -cfg.limits.stop_travel_m  # it really started on the stop
    assert dh.max() < 0.05 * IN_M  # no overshoot toward the upper stop (+0.5 in)
    assert abs(float(np.mean(dh[t > 60.0]))) < 0.001 * IN_M
    assert float(r.columns["true_pressure_gauge_pa"].max()) < cfg.limits.relief.setpoint_gauge_pa


@pytest.mark.parametrize("mode", ["type0", "type1"])
def test_arming_at_height_does_not_kick(mode: str) -> None:
    """Arming with the vehicle at height: |Δh| stays inside one ADC count's worth of noise."""
    r = _run("weight_change.yaml", mode=mode)
    t, dh = r.columns["t_s"], _dh(r)
    assert float(np.max(np.abs(dh[t < 2.0]))) < 0.001 * IN_M


def test_bumpless_mode_changes() -> None:
    """type 0 → type 1 → type 0 while holding height: the flow command is continuous (no jump
    beyond the cycle-to-cycle noise) and the height does not move."""
    scn = load_scenario(SCENARIOS / "step_type0.yaml")
    from airspring_rt.app.scenario import Action

    tl = (
        Action(0, "mode", {"value": "type0"}, None),
        Action(0, "arm", {}, None),
        Action(3_000_000_000, "mode", {"value": "type1"}, None),
        Action(6_000_000_000, "mode", {"value": "type0"}, None),
    )
    r = run_scenario(dataclasses.replace(scn, timeline=tl, duration_s=9.0))
    t, w = r.columns["t_s"], r.columns["flow_command_kg_s"]
    noise = float(np.std(np.diff(w[(t > 1.0) & (t < 2.9)])))
    for ts in (3.0, 6.0):
        k = int(np.searchsorted(t, ts))
        assert abs(w[k] - w[k - 1]) < 5 * noise + 1e-6
    assert float(np.max(np.abs(_dh(r)))) < 0.001 * IN_M


# -- figure 10: the limit cycle from the valve actuator ------------------------------------------


def _slips(r: RunResult, t0_s: float) -> np.ndarray:
    t, x = r.columns["t_s"], r.columns["valve_position"]
    sel = t >= t0_s
    moved = np.nonzero(np.abs(np.diff(x[sel])) > 1e-6)[0]
    return np.asarray(t[sel][moved])


def test_figure10_limit_cycle_from_stick_slip() -> None:
    """TESTS, figure 10: at G_0 ≈ ⅓ of the rule a small residual vibration at ω_n shows on the
    trace and the error signal limit-cycles "because of nonlinearities in the control valve
    actuator". With stick-slip in the stem (S = J = 0.4 % of travel) the simulated loop hunts:
    the stem keeps slipping up and down long after the step (measured: pairs of slips every
    ≈11.8 s, ≈5.8 mil peak-to-peak in height) and each slip rings the spring mode at ω_n.
    With an ideal stem the same loop settles to a fraction of a mil (ADC noise only)."""
    r = _run("figure10.yaml")
    ideal = _run("figure10.yaml", supply__valve__stiction=0.0, supply__valve__slip_jump=0.0)
    t = r.columns["t_s"]
    late = t > 40.0
    slips = _slips(r, 40.0)
    assert len(slips) >= 4  # still hunting 40-80 s after the step
    pairs = slips[::2]
    periods = np.diff(pairs)
    assert np.ptp(periods) < 0.1 * float(np.mean(periods))  # a periodic limit cycle
    dh = _dh(r)[late]
    dh_ideal = _dh(ideal)[late]
    assert np.ptp(dh) > 3 * np.ptp(dh_ideal)
    assert np.ptp(dh) < 0.02 * IN_M  # small: inside the exciter window by far
    # residual vibration at ω_n: the height's spectrum above 1 Hz peaks at the spring mode
    e = dh - dh.mean()
    f = np.fft.rfftfreq(len(e), 1.0 / r.scenario.cfg.control.loop_rate_hz)
    spec = np.abs(np.fft.rfft(e * np.hanning(len(e))))
    band = (f > 1.0) & (f < 10.0)
    f_peak = float(f[band][np.argmax(spec[band])])
    f_n = ph.operating_point(r.scenario.cfg, 41_500 * LB_N).f_n_hz
    assert f_peak == pytest.approx(f_n, rel=0.05)


def test_figure10_needs_stick_slip() -> None:
    """A positioner deadband and pure stem backlash of the same size do not make this loop
    hunt: the open bleed makes the plant self-regulating (τ_s ≈ 250 s), the stem approaches
    its final position smoothly and stays there."""
    r = _run(
        "figure10.yaml",
        supply__valve__stiction=0.0,
        supply__valve__slip_jump=0.0,
        supply__valve__deadband=0.004,
        supply__valve__hysteresis=0.004,
    )
    assert len(_slips(r, 40.0)) == 0


def test_summary_reports_the_free_decay_of_a_sealed_bounce() -> None:
    """summary.json carries the figure-9 estimate for lockstep runs too (it needs the mode
    column to find the sealed segment after the pulse)."""
    from airspring_rt.app.scenario_cli import summary_of

    r = _run("bounce_sealed.yaml")
    (decay,) = summary_of(r)["free_decay"]
    f_n = ph.operating_point(r.scenario.cfg, 41_500 * LB_N).f_n_hz
    assert decay["damped_frequency_hz"] == pytest.approx(f_n, rel=0.01)
