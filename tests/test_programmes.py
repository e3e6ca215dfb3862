"""Commissioning programmes as objects (preconditions, abort, operator input, bounds) and the
fits on synthetic records with known answers; ``sim.true_plant`` in the loader."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from airspring_rt.app.commission import Harness
from airspring_rt.app.config_loader import load_config
from airspring_rt.commands import CommandKind, Mode
from airspring_rt.config import IN_M, LB_N, StandConfig
from airspring_rt.errors import ConfigError
from airspring_rt.programmes import BleedNozzle, Programme, SealedBounce, StepResponse, fits
from airspring_rt.programmes.base import Script, Trace
from airspring_rt.supervisor import State
from sim_plant.stand import SimulatedStand
from sim_plant.true_plant import PERTURBED_KEYS, perturbed_overrides

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "config" / "sim.yaml"
W = 41_500 * LB_N


@pytest.fixture(scope="module")
def cfg() -> StandConfig:
    return load_config(SIM)


@pytest.fixture()
def armed(cfg: StandConfig) -> Harness:
    h = Harness(cfg, W)
    h.arm(Mode.TYPE1, settle_s=1.0)
    return h


# -- preconditions ---------------------------------------------------------------------------


def test_refuses_unless_armed_in_type0_or_type1_inside_the_window(
    cfg: StandConfig, armed: Harness
) -> None:
    r = armed.last
    assert r is not None and r.state is State.ARMED
    cases = {
        "not armed": dataclasses.replace(r, state=State.DISARMED),
        "mode sealed": dataclasses.replace(r, mode=Mode.SEALED),
        "outside the exciter window": dataclasses.replace(
            r, height_m=cfg.spring.design_height_m + 0.3 * IN_M
        ),
        "exciter": dataclasses.replace(r, exciter_requested=True),
        "trips": dataclasses.replace(r, trips=("leak",)),
        "nan height": dataclasses.replace(r, height_m=math.nan),
    }
    for label, rep in cases.items():
        p = SealedBounce(cfg, weight_n=W)
        why = p.start(rep)
        assert why and p.status == "refused", label
        assert p.feed(rep) == []  # a refused programme sends nothing
    ok = SealedBounce(cfg, weight_n=W)
    assert ok.start(r) == "" and ok.status == "running"
    assert ok.start(r).endswith("already running")


def test_refuses_bad_arguments(cfg: StandConfig, armed: Harness) -> None:
    r = armed.last
    assert r is not None
    assert "window" in BleedNozzle(cfg, to_m=0.3 * IN_M).start(r)
    assert "half the exciter window" in StepResponse(cfg, size_m=0.2 * IN_M).start(r)
    assert "type0 or type1" in StepResponse(cfg, mode=Mode.SEALED).start(r)
    from airspring_rt.programmes import EffectiveArea

    assert "at least 3" in EffectiveArea(cfg, [W, W * 1.1]).start(r)
    assert "outside" in EffectiveArea(cfg, [W, W, 200_000 * LB_N]).start(r)


# -- running, aborting -----------------------------------------------------------------------


def test_disarm_mid_programme_aborts_keeps_data_and_restores_mode(armed: Harness) -> None:
    cfg = armed.cfg
    p = SealedBounce(cfg, weight_n=W, settle_s=1.0, decay_s=10.0)
    t_disarm = armed.t_ns + round(4.0e9)  # inside the sealed decay

    def disarm(h: Harness, r: object) -> None:
        if h.t_ns == t_disarm:
            h.send(CommandKind.DISARM)

    armed.observers.append(disarm)
    armed.run_programme(p)
    assert p.status == "aborted"
    assert "left armed" in p.reason
    decay = [t for t in p.traces if t.tag == "decay"]
    assert decay and len(decay[0]) > 100  # the partial decay is kept
    r = armed.run_for(0.1)
    assert r.mode is Mode.TYPE1  # restored from sealed
    assert r.state is State.DISARMED
    assert p.summary()["status"] == "aborted"


def test_trip_mid_programme_aborts(armed: Harness) -> None:
    p = StepResponse(armed.cfg, mode=Mode.TYPE0, settle_s=1.0, record_s=6.0)
    t_fault = armed.t_ns + round(2.5e9)

    def fault(h: Harness, r: object) -> None:
        if h.t_ns == t_fault:
            h.stand.faults.set("height_sensor_open")

    armed.observers.append(fault)
    armed.run_programme(p)
    assert p.status == "aborted"
    assert "interlock trip" in p.reason and "height_sensor" in p.reason, p.reason  # named
    r = armed.run_for(0.1)
    assert r.mode is Mode.TYPE1  # the step programme had switched to type 0: restored
    assert p.traces and len(p.traces[0]) > 0


class _Greedy(Programme):
    """Asks for a height beyond the set-point bound: the cycle must refuse it."""

    name = "greedy"

    def script(self) -> Script:
        yield self.set_height(0.34 * IN_M)
        yield from self.wait(1.0)


def test_a_refused_command_aborts_the_programme(armed: Harness) -> None:
    p = _Greedy(armed.cfg)
    armed.run_programme(p)
    assert p.status == "aborted"
    assert "refused" in p.reason and "set-point bound" in p.reason
    r = armed.run_for(0.1)
    assert abs(r.height_target_m - armed.cfg.spring.design_height_m) < 1e-9


def test_operator_input_and_abort(armed: Harness) -> None:
    p = SealedBounce(armed.cfg)  # asks for the weight
    assert p.provide(1.0) == "nothing was asked"
    assert armed.last is not None
    assert p.start(armed.last) == ""
    for _ in range(3):  # its first cycle sets the mode, the next one asks
        p.feed(armed.run_for(0.004))
    assert p.prompt is not None and "weight" in p.prompt
    assert p.provide(math.nan) == "the value must be finite"
    assert "outside the stand's" in p.provide(-1.0)  # the worst single values
    assert "outside the stand's" in p.provide(0.0)
    assert "outside the stand's" in p.provide(1e9)
    assert p.prompt is not None  # still asking
    assert p.provide(W) == ""
    p.abort("operator abort")
    out = p.feed(armed.last)
    assert p.status == "aborted" and p.reason == "operator abort"
    assert all(c.source == "programme:sealed_bounce" for c in out)


# -- fits on synthetic records ---------------------------------------------------------------


def _trace(tag: str, t: np.ndarray, **cols: np.ndarray) -> Trace:
    tr = Trace(tag)
    tr.cols["t_s"] = t.tolist()
    for k, v in cols.items():
        tr.cols[k] = np.asarray(v, float).tolist()
    return tr


def test_t95() -> None:
    assert fits.t95(2) == pytest.approx(4.303)
    assert fits.t95(11) == pytest.approx(2.2035, abs=2e-3)
    assert fits.t95(1000) == pytest.approx(1.962, abs=1e-3)
    assert fits.t95(0) == math.inf


def test_bounce_fit_recovers_a_known_decay_within_its_u95(cfg: StandConfig) -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 12.0, 0.004)
    wd, sig = 2 * math.pi * 1.7, 0.035
    h = cfg.spring.design_height_m + 0.01 * IN_M * np.exp(-sig * t) * np.sin(wd * t)
    h += rng.normal(0.0, 0.0002 * IN_M, t.size)
    tr = _trace("decay", t, height_m=h, pressure_gauge_pa=np.full(t.size, 5e5))
    tr.meta["weight_n"] = W
    fn, zeta, lam, _ = fits.fit_bounce(tr, cfg, 12.0)
    wn = math.hypot(wd, sig)
    assert abs(fn.value - wn / (2 * math.pi)) < fn.u95
    lam_true = 2 * sig * W / cfg.air.gravity_m_s2
    assert abs(lam.value - lam_true) < lam.u95
    assert zeta.value == pytest.approx(sig / wn, rel=0.05)


def test_bounce_fit_refuses_a_trace_without_oscillation(cfg: StandConfig) -> None:
    t = np.arange(0.0, 2.0, 0.004)
    tr = _trace("decay", t, height_m=np.linspace(0.18, 0.19, t.size))
    tr.meta["weight_n"] = W
    with pytest.raises(ValueError, match="fewer than 3 cycles"):
        fits.fit_bounce(tr, cfg, 2.0)


def test_lag_fit_recovers_a_first_order_stem(cfg: StandConfig) -> None:
    period = cfg.control.period_ns * 1e-9
    tau = 0.03
    a = math.exp(-period / tau)
    u = np.r_[np.full(50, 0.1), np.full(300, 0.2)]
    x = np.empty_like(u)
    x[0] = 0.1
    for k in range(1, u.size):
        x[k] = a * x[k - 1] + (1 - a) * u[k - 1]
    x += np.random.default_rng(1).normal(0, 2e-5, x.size)
    t = np.arange(u.size) * period
    tr = _trace("step", t, valve_command=u, valve_position=x)
    lag = fits.fit_lag([tr], cfg, 1.0)
    assert abs(lag.value - tau) < lag.u95
    assert lag.rel_u95 < 0.05


def test_third_order_step_response() -> None:
    t = np.linspace(0.0, 20.0, 2001)
    y = fits.third_order_step(t, 0.2, 3.0, 0.6, 1.0)
    assert y[0] == pytest.approx(0.0, abs=1e-9)
    assert y[-1] == pytest.approx(1.0, abs=1e-6)
    # against the ODE: x1' = (u − x1)/τ, x2'' = ω²(x1 − x2) − 2ζω x2', integrated by RK4
    tau, w, z = 0.2, 3.0, 0.6

    def f(s: np.ndarray) -> np.ndarray:
        return np.array([(1.0 - s[0]) / tau, s[2], w * w * (s[0] - s[1]) - 2 * z * w * s[2]])

    s_ = np.zeros(3)
    dt = t[1] - t[0]
    ref = [0.0]
    for _ in range(t.size - 1):
        k1 = f(s_)
        k2 = f(s_ + dt / 2 * k1)
        k3 = f(s_ + dt / 2 * k2)
        k4 = f(s_ + dt * k3)
        s_ = s_ + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ref.append(float(s_[1]))
    assert np.max(np.abs(y - np.asarray(ref))) < 1e-6


def test_linear_fits_recover_area_and_slope(cfg: StandConfig) -> None:
    area, slope, off = 600 * IN_M**2, 44.0 * IN_M, 300.0
    rng = np.random.default_rng(5)
    pts = []
    for w in (40e3, 50e3, 60e3, 70e3):
        t = np.arange(0.0, 3.0, 0.004)
        p = off + w * LB_N / area + rng.normal(0, 100.0, t.size)
        tr = _trace("point", t, pressure_gauge_pa=p, height_m=np.full(t.size, 0.18415))
        tr.meta["weight_n"] = w * LB_N
        pts.append(tr)
    a_id, off_id = fits.fit_effective_area(pts, 1.0)
    assert abs(a_id.value - area) < a_id.u95 and a_id.rel_u95 < 1e-3
    assert abs(off_id.value - off) < off_id.u95
    sweep = []
    for dh in (-0.2, -0.1, 0.0, 0.1, 0.2):
        t = np.arange(0.0, 2.0, 0.004)
        p = off + W / (area - slope * dh * IN_M) + rng.normal(0, 100.0, t.size)
        h = np.full(t.size, cfg.spring.design_height_m + dh * IN_M)
        tr = _trace("point", t, pressure_gauge_pa=p, height_m=h)
        tr.meta["weight_n"] = W
        sweep.append(tr)
    sl = fits.fit_area_slope(sweep, cfg, off_id.value, off_id.u95, 1.0)
    assert abs(sl.value - slope) < sl.u95 and sl.rel_u95 < 0.02


def test_sealed_stiffness_is_eq9_at_h_equals_H(cfg: StandConfig) -> None:
    from airspring_rt import physics as ph

    op = ph.operating_point(cfg, W)
    k = fits.sealed_stiffness_n_m(cfg.spring.effective_area_m2, cfg.spring.area_slope_m, cfg, W)
    assert k == pytest.approx(op.stiffness_n_m, rel=1e-12)


# -- sim.true_plant ----------------------------------------------------------------------------


def test_true_plant_overrides_build_a_second_config(cfg: StandConfig) -> None:
    ov = perturbed_overrides(cfg, seed=11)
    assert set(ov) == set(PERTURBED_KEYS)
    assert perturbed_overrides(cfg, seed=11) == ov  # seeded
    c = load_config(SIM, {"sim.true_plant": ov})
    assert c.sim is not None and c.sim.true_plant is not None
    tp = c.sim.true_plant
    assert c.spring.effective_area_m2 == cfg.spring.effective_area_m2  # the controller's
    ratio = tp.spring.effective_area_m2 / cfg.spring.effective_area_m2
    assert 0.85 <= ratio <= 1.15 and ratio != 1.0
    assert dict(c.sim.true_plant_overrides) == ov
    st = SimulatedStand(c, W)
    assert st.params.effective_area_m2 == tp.spring.effective_area_m2
    assert st.params.bleed_coefficient_m2_s == tp.bleed.nozzle_coefficient_m2_s
    assert SimulatedStand(cfg, W).params.effective_area_m2 == cfg.spring.effective_area_m2


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"control.g0_scale": 2.0}, "sim.true_plant.control.g0_scale: not a plant key"),
        ({"vehicle.weight_max": "1 lb"}, "not a plant key"),
        ({"spring.effective_area": "1 in"}, "sim.true_plant.spring.effective_area: wrong dim"),
        ({"spring.effective_area": "1 in^2"}, "out of range"),
        ({"spring.no_such_key": "1 in"}, "sim.true_plant.spring.no_such_key: unknown key"),
    ],
)
def test_true_plant_refusals_name_the_key(override: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("^", r"\^")):
        load_config(SIM, {"sim.true_plant": override})


def test_true_plant_must_be_a_mapping() -> None:
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(SIM, {"sim.true_plant": "wrong"})


def test_perturbation_spread_is_checked(cfg: StandConfig) -> None:
    with pytest.raises(ValueError, match="spread"):
        perturbed_overrides(cfg, seed=1, spread=1.5)
    assert perturbed_overrides(cfg, 1, spread=0.0)["spring.area_slope"] == "40.3 in"


def test_a_failing_fit_is_named_not_fatal(cfg: StandConfig) -> None:
    """A bounce record without oscillation and a nozzle record too short: the rehearsal's
    identification leaves them out and names why, the other fits stand."""
    from airspring_rt.app.commission import identify

    class _Done:
        status = "done"
        end_t_s = 1.0

        def __init__(self, traces: list[Trace]) -> None:
            self.traces = traces

    t = np.arange(0.0, 2.0, 0.004)
    flat = _trace("decay", t, height_m=np.full(t.size, 0.18415),
                  pressure_gauge_pa=np.full(t.size, 5e5))  # fmt: skip
    flat.meta["weight_n"] = W
    short = _trace("decay", t[:10], height_m=np.full(10, 0.18415),
                   pressure_gauge_pa=np.full(10, 5e5))  # fmt: skip
    fails: dict[str, str] = {}
    out = identify(cfg, {"sealed_bounce": _Done([flat]), "bleed_nozzle": _Done([short])},
                   fails)  # type: ignore[dict-item]  # fmt: skip
    assert out == {}
    assert "fewer than 3 cycles" in fails["sealed_bounce"]
    assert "too short" in fails["bleed_nozzle"]


def test_runner_runs_one_programme_at_a_time(armed: Harness) -> None:
    from airspring_rt.programmes import ProgrammeRunner

    runner = ProgrammeRunner()
    assert runner.status() == {"programme": None, "status": "idle"}
    assert runner.abort() == "no programme is running"
    assert armed.last is not None
    a = StepResponse(armed.cfg, mode=Mode.TYPE1, settle_s=0.5, record_s=1.0)
    assert runner.start(a, armed.last) == ""
    b = StepResponse(armed.cfg, mode=Mode.TYPE0)
    assert "is running" in runner.start(b, armed.last)
    cmds = []
    while runner.active is not None:
        r = armed.cycle_once(cmds)
        cmds = runner.on_report(r)
    assert a.status == "done" and runner.status()["status"] == "done"
    assert runner.history == [a]
    refused = StepResponse(armed.cfg, size_m=1.0)
    assert "refused" in runner.start(refused, armed.last)
    assert runner.status()["status"] == "refused"


def test_effective_area_from_a_drain_on_a_stand_that_is_not_its_config() -> None:
    """Figure 7 by the drain method: 300 lb/s for 15 s from 41,500 lb on seed 4's true plant
    (A_H 625.4 in² where the config says 552): A_H within its U95 and 3 % of the truth."""
    from airspring_rt.app.commission import drain_operator
    from airspring_rt.programmes import EffectiveAreaDrain

    base = load_config(SIM)
    c = load_config(SIM, {"sim.true_plant": perturbed_overrides(base, 4)})
    assert c.sim is not None and c.sim.true_plant is not None
    h = Harness(c, W)
    h.arm(Mode.TYPE1, settle_s=2.0)
    p = EffectiveAreaDrain(c, rate_n_s=-300 * LB_N, duration_s=15.0)
    h.run_programme(p, drain_operator)
    assert p.status == "done", p.reason
    a = fits.fit_effective_area_drain(p.traces[0], c, p.end_t_s)
    truth = c.sim.true_plant.spring.effective_area_m2
    assert abs(a.value - truth) <= a.u95, (a.value, truth, a.u95)
    assert abs(a.value / truth - 1.0) <= 0.03
    assert a.rel_u95 <= 0.03
    # a weight entered wrongly at the end is caught by the rate check
    bad = dataclasses.replace(p.traces[0], meta={**p.traces[0].meta, "weight_end_n": W})
    with pytest.raises(ValueError, match="drain rate"):
        fits.fit_effective_area_drain(bad, c, p.end_t_s)
    assert "negative" in EffectiveAreaDrain(c, rate_n_s=600 * LB_N, duration_s=5.0).start(
        h.run_for(0.004)
    )
