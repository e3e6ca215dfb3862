"""Lift-off over the whole weight range, and entering control while the vehicle bounces
(issue 15, cases 1 and 2), closed loop in lockstep through both I/O paths.

Lift: armed with the vehicle on its lower stop (weight unknown to the controller), it must reach
the design height with no stop contact after lift-off and at most 0.05 in overshoot, in type 0
and type 1, from 8,000 to 100,000 lb. The lift-off programme (``control.lift_flow_kg_s``)
bounds the rise speed whatever the weight; the old fixed 40 % fill threw 8,000 lb from −0.50 to
−0.04 in in a quarter second and let it fall back onto the stop.

Entry: switching sealed → type 1 at the top of a bounce, the set-point starts at the bounce's
centre, so entering never increases the excursion against staying sealed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import Action, Scenario, load_scenario
from tests.conftest import IN_M, LB_N, ROOT
from tests.invariants import Invariants

BASE = ROOT / "tests" / "scenarios" / "lift_from_stops.yaml"
LIFT_DURATION_S = {8000: 25.0, 12000: 30.0, 20000: 35.0, 41500: 50.0, 100000: 70.0}


def _lift(weight_lb: int, mode: str, io: str) -> tuple[RunResult, Invariants]:
    scn = load_scenario(BASE)
    tl = (Action(0, "mode", {"value": mode}, None), Action(1_000_000_000, "arm", {}, None))
    scn = dataclasses.replace(
        scn, weight_n=weight_lb * LB_N, duration_s=LIFT_DURATION_S[weight_lb], timeline=tl, io=io
    )
    inv = Invariants()
    return run_scenario(scn, observers=(inv,)), inv


@pytest.mark.parametrize("io", ["direct", "can"])
@pytest.mark.parametrize("mode", ["type0", "type1"])
@pytest.mark.parametrize("weight_lb", sorted(LIFT_DURATION_S))
def test_lift_from_the_stops_reaches_height_without_touching_a_stop(
    weight_lb: int, mode: str, io: str
) -> None:
    r, inv = _lift(weight_lb, mode, io)
    cfg = r.scenario.cfg
    stop = cfg.limits.stop_travel_m
    dh = r.columns["true_height_m"] - cfg.spring.design_height_m
    t = r.columns["t_s"]
    assert inv.violations == []
    assert [e["name"] for e in r.events if e["kind"] == "trip"] == []
    off = np.flatnonzero(dh > -stop)
    assert off.size, "never lifted off"
    # no stop contact after lift-off, either stop
    after = dh[off[0] :]
    assert after.min() > -stop and after.max() < stop
    assert dh.max() <= 0.05 * IN_M  # overshoot
    # height reached and held
    assert abs(float(np.mean(dh[t > t[-1] - 3.0]))) < 0.002 * IN_M
    assert r.final["state"] == "armed"
    # the figures (pytest -s; benchmarks/bench_liftoff.py prints the same table)
    outside = np.flatnonzero(np.abs(dh) > 0.01 * IN_M)
    t_height = float(t[outside[-1] + 1]) - 1.0 if outside[-1] + 1 < t.size else float("nan")
    print(
        f"\nlift {weight_lb} lb {mode} {io}: lift-off {float(t[off[0]]) - 1.0:.2f} s after arming, "
        f"within 0.01 in {t_height:.2f} s, overshoot {dh.max() / IN_M:+.4f} in, "
        f"peak up {r.columns['true_velocity_m_s'].max() * 1e3:.1f} mm/s"
    )


def _entry(pulse_lbf: float, switch: bool) -> RunResult:
    scn: Scenario = load_scenario(
        ROOT / "tests" / "scenarios" / "safety" / "entry_top_of_bounce.yaml"
    )
    tl = [a for a in scn.timeline if a.do != "mode" or a.t_ns == 0]
    tl = [
        dataclasses.replace(a, args={**a.args, "force": pulse_lbf * LB_N})
        if a.do == "force_pulse"
        else a
        for a in tl
    ]
    if switch:
        tl.append(Action(2_160_000_000, "mode", {"value": "type1"}, None))
    return run_scenario(dataclasses.replace(scn, timeline=tuple(sorted(tl, key=lambda a: a.t_ns))))


@pytest.mark.parametrize("pulse_lbf", [4000.0, 5000.0, 5500.0])
def test_entering_control_at_the_top_of_a_bounce_never_increases_the_excursion(
    pulse_lbf: float,
) -> None:
    sealed = _entry(pulse_lbf, switch=False)
    entered = _entry(pulse_lbf, switch=True)
    h0 = sealed.scenario.cfg.spring.design_height_m
    sel = sealed.window(2.16, 12.0)
    stay = np.abs(sealed.columns["true_height_m"][sel] - h0).max()
    went = np.abs(entered.columns["true_height_m"][sel] - h0).max()
    assert went <= stay + 0.002 * IN_M, (went / IN_M, stay / IN_M)
    assert [e["name"] for e in entered.events if e["kind"] == "trip"] == []
    # and the loop then brings it home
    assert abs(entered.columns["true_height_m"][-1] - h0) < 0.01 * IN_M


def _entry_at(weight_lb: int, mode: str | None, t_switch_s: float) -> RunResult:
    """The entry scenario at ``weight_lb``, pulsed by 12 % of the weight for 50 ms (5,000 lbf
    at 41,500 lb), sealed throughout (``mode`` None) or switched to ``mode`` at t_switch_s."""
    scn: Scenario = load_scenario(
        ROOT / "tests" / "scenarios" / "safety" / "entry_top_of_bounce.yaml"
    )
    tl = [a for a in scn.timeline if a.do != "mode" or a.t_ns == 0]
    tl = [
        dataclasses.replace(a, args={**a.args, "force": 0.12 * weight_lb * LB_N})
        if a.do == "force_pulse"
        else a
        for a in tl
    ]
    if mode is not None:
        tl.append(Action(round(t_switch_s * 1e9), "mode", {"value": mode}, None))
    scn = dataclasses.replace(
        scn, weight_n=weight_lb * LB_N, timeline=tuple(sorted(tl, key=lambda a: a.t_ns))
    )
    return run_scenario(scn)


@pytest.mark.parametrize("mode", ["type0", "type1"])
@pytest.mark.parametrize("weight_lb", [8000, 41500, 100000])
def test_entering_control_at_the_top_of_a_bounce_over_mode_and_weight(
    weight_lb: int, mode: str
) -> None:
    """Review item 9: entry at the top of the first bounce (found on the sealed run), type 0
    and type 1, the lightest, the reference and the heaviest vehicle: never more excursion than
    staying sealed, no trip, home within 0.01 in. ``pytest -s`` prints the excursions."""
    sealed = _entry_at(weight_lb, None, 0.0)
    h0 = sealed.scenario.cfg.spring.design_height_m
    t = sealed.columns["t_s"]
    dh0 = sealed.columns["true_height_m"] - h0
    after = t >= 2.05
    t_top = float(t[after][int(np.argmax(dh0[after]))])  # the first bounce's top (decays)
    entered = _entry_at(weight_lb, mode, t_top)
    sel = sealed.window(t_top, 12.0)
    dh1 = entered.columns["true_height_m"] - h0
    stay = float(np.abs(dh0[sel]).max())
    went = float(np.abs(dh1[sel]).max())
    # the swings after the first top (from its first crossing of H on): what entry changes
    down = t_top + float(np.argmax(dh0[t >= t_top] < 0.0)) * (t[1] - t[0])
    later = sealed.window(down, 12.0)
    stay2, went2 = float(np.abs(dh0[later]).max()), float(np.abs(dh1[later]).max())
    print(
        f"\nentry {weight_lb} lb sealed -> {mode} at {t_top:.3f} s: excursion {went / IN_M:.4f} in"
        f" (sealed {stay / IN_M:.4f} in); after {down:.3f} s {went2 / IN_M:.4f} in (sealed "
        f"{stay2 / IN_M:.4f} in)"
    )
    assert went <= stay + 0.002 * IN_M, (went / IN_M, stay / IN_M)
    assert went2 <= stay2 + 0.002 * IN_M, (went2 / IN_M, stay2 / IN_M)
    assert [e["name"] for e in entered.events if e["kind"] == "trip"] == []
    assert abs(entered.columns["true_height_m"][-1] - h0) < 0.01 * IN_M


def _lift_state(weight_lb: float):  # type: ignore[no-untyped-def]
    from airspring_rt import control as ctl
    from airspring_rt.app.config_loader import load_config

    cfg = load_config(ROOT / "config" / "sim.yaml")
    p = ctl.ControllerParams.from_config(cfg)
    v_stop = ctl.volts_for_height(p, cfg.spring.design_height_m - cfg.limits.stop_travel_m,
                                   cfg.spring.design_height_m)  # fmt: skip
    meas = ctl.ControlInput(v_stop, 70_000.0, 0.1, 0.0)
    s = ctl.enter(p, "type1", meas, p.voltage_at_design_height_v, weight_lb * LB_N)
    return ctl, p, s, meas


def test_the_lift_fill_ends_when_the_vehicle_floats_early() -> None:
    """The fast fill aims at 90 % of the pressure the known weight needs; if the vehicle is
    lighter than that (a weight learnt wrong, seed 21320), it floats during the fill. The
    reading rising lift_motion above its rest ends the fill; the stop's pads unloading (a slow
    rise, under half lift_rise_speed) does not."""
    ctl, p, s, meas = _lift_state(60_000)
    dt = p.period_s
    # pads unloading: 0.03 in over 3 s (0.01 in/s), the fill goes on
    for k in range(int(3.0 / dt)):
        m = dataclasses.replace(
            meas, height_v=meas.height_v + p.gain_v_per_m * 0.03 * IN_M * k * dt / 3.0
        )
        s, _ = ctl.step(p, s, m, dt)
        assert s.lift_phase == ctl.LIFT_FILL, k
    # floating: the reading rises at 15 mm/s, the fill gives way to the float flow once it
    # has outrun the rest reading (rising at half lift_rise_speed) by 0.01 in
    v0 = m.height_v
    phases = []
    for k in range(10):
        m = dataclasses.replace(meas, height_v=v0 + p.gain_v_per_m * 15e-3 * (k + 1) * dt)
        s, _ = ctl.step(p, s, m, dt)
        phases.append(s.lift_phase)
    assert ctl.LIFT_FLOAT in phases, phases  # (then the hand-over, off the stop band)
    assert phases[:4] == [ctl.LIFT_FILL] * 4, phases  # not before 0.01 in


def test_the_hand_over_keeps_the_lift_float_flow_as_the_ramp_feed_forward() -> None:
    """Seed 25216 (liftoff_blow_up_fall_back_8704lb): at the hand-over off the stop band the
    flow command stays the lift's float flow (bleed + what raises the floating vehicle at
    lift_rise_speed): the bias carries the bleed and the set-point ramp, leaving at
    lift_rise_speed, carries the rise as its feed-forward ṡ p A_W / (R T) (eqs. 4, 5)."""
    ctl, p, s, meas = _lift_state(8000)
    pg = 8000 * LB_N / p.area_at_lower_stop_m2  # floating: the pressure that carries it
    v_in = p.on_stop_below_v - 0.002 * p.gain_v_per_m * IN_M
    m = dataclasses.replace(meas, height_v=v_in, spring_pressure_gauge_pa=pg)
    s = dataclasses.replace(s, lift_phase=ctl.LIFT_FLOAT)
    s, lift = ctl.step(p, s, m, p.period_s)
    assert s.lifting
    m = dataclasses.replace(m, height_v=p.on_stop_below_v + 1e-4)
    s, out = ctl.step(p, s, m, p.period_s)
    assert not s.lifting
    assert out.flow_command_kg_s == pytest.approx(lift.flow_command_kg_s, rel=0.01)
    assert out.feedforward_kg_s > 0.5 * lift.flow_command_kg_s  # the rise term, not the loop
    assert s.setpoint_rate_v_s == pytest.approx(p.lift_rise_v_s)


def test_a_set_point_ramp_accelerates_and_brakes_over_a_bounce_period() -> None:
    """The ramp's speed changes at no more than slew/T_n and it stops at the target without
    passing it, so its feed-forward does not ring the spring mode at either end."""
    ctl, p, s, meas = _lift_state(41_500)
    v0 = p.voltage_at_design_height_v - 0.3 * p.gain_v_per_m * IN_M
    m = dataclasses.replace(meas, height_v=v0)
    s = ctl.enter(p, "type1", m, p.voltage_at_design_height_v)
    assert not s.lifting and s.setpoint_rate_v_s == 0.0
    dt = p.period_s
    acc = p.start_slew_v_s * p.ramp_accel_per_s
    sps, ffs = [s.setpoint_v], []
    for _ in range(int(10.0 / dt)):
        s, out = ctl.step(p, s, dataclasses.replace(m, height_v=s.setpoint_v), dt)
        sps.append(s.setpoint_v)
        ffs.append(out.feedforward_kg_s)
    rate = np.diff(sps) / dt
    assert sps[-1] == p.voltage_at_design_height_v and max(sps) <= sps[-1]
    assert rate.max() == pytest.approx(p.start_slew_v_s)
    # (the discrete braking arrives with a residual speed: under 10 % of the slew)
    moving = np.flatnonzero(rate)
    assert np.abs(np.diff(rate[: moving[-1]])).max() <= acc * dt * 1.01 + 1e-9
    assert rate[moving[-1] - 1] <= 0.1 * p.start_slew_v_s
    assert ffs[-1] == 0.0 and max(ffs) > 0.0


def test_an_announced_drain_is_not_fed_forward_near_the_lower_stop() -> None:
    """Seed 24757 (liftoff_false_drain_leak_8000lb): with the set-point within 0.1 in of the
    on-stop band a drain's feed-forward is withheld (a real drain then lifts the vehicle, away
    from the stop); clear of it, it is applied."""
    ctl, p, _, meas = _lift_state(8000)
    for v, withheld in ((p.on_stop_below_v + 0.05 * p.gain_v_per_m * IN_M, True),
                        (p.stop_clear_v + 0.05 * p.gain_v_per_m * IN_M, False)):  # fmt: skip
        m = dataclasses.replace(meas, height_v=v)
        s0 = ctl.enter(p, "type1", m, v)
        _, still = ctl.step(p, s0, m, p.period_s)
        _, drain = ctl.step(p, s0, dataclasses.replace(m, weight_rate_n_s=-285 * LB_N), p.period_s)
        assert (drain.feedforward_kg_s == still.feedforward_kg_s) is withheld, v
