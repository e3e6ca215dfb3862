"""The stiffness and damping the type 1 controller adds (appendix B's k_1, λ_1; PAPER_NOTES 8, 9),
identified from the simulated response at 41,500 lb and compared with the exact linear model
:func:`airspring_rt.physics.control_force`.

Method, at ω/ω_n = 1, 1.5, 2, 3:

(a) controlled: a lockstep scenario arms in type 1 (rules at the test weight, no gain
    compensation, the config's sensor noise) and drives a small exciter force F sin ωt from
    t = 1 s; the truth height is projected (Hann-windowed least squares on sin, cos, 1 over a
    whole number of periods of the last 10 s, t ≥ 30 s) to get X(ω) and Z_c = F/X;
(b) reference, the "spring with constant flow" (appendix B mode 2): the same plant, no
    controller, valve held at the balancing opening, bleed open. Its transient decays with
    ζ ≈ 0.0035 (τ ≈ 26 s), too slowly to wait out at ω_n, so X(ω) is taken from a train of
    windowed projections X_k = X + C z^k and the constant X extrapolated (the plant is
    noise-free here, so this is exact to the integrator); Z_ref = F/X.

With the controller force F_c = −K(jω) Δh, Z_c = Z_ref + K, so k_1 = −Re(Z_c − Z_ref) and
λ_1 = Im(Z_c − Z_ref)/ω.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from airspring_rt import physics as ph
from airspring_rt.app.config_loader import load_config
from airspring_rt.app.lockstep import run_scenario
from airspring_rt.app.scenario import load_scenario
from airspring_rt.io import Outputs
from sim_plant import model as pm
from sim_plant.stand import SimulatedStand
from tests.conftest import IN_M, LB_N, ROOT

WEIGHT_N = 41500 * LB_N
OVERRIDES = {"vehicle.reference_weight_fraction": 0.415, "control.gain_compensation": "none"}
RATIOS = (1.0, 1.5, 2.0, 3.0)
FORCE_LBF = {1.0: 15.0, 1.5: 40.0, 2.0: 80.0, 3.0: 200.0}
REF_FORCE_LBF = {1.0: 2.0, 1.5: 40.0, 2.0: 80.0, 3.0: 200.0}
CONTROLLED_S = 40.0
REF_S = {1.0: 70.0, 1.5: 24.0, 2.0: 24.0, 3.0: 24.0}


def _lockin(t: np.ndarray, x: np.ndarray, w: float, t1: float, t2: float) -> complex:
    """X with x ≈ Re X sin ωt + Im X cos ωt + c over the whole periods ending at t2."""
    period = 2.0 * math.pi / w
    t0 = t2 - math.floor((t2 - t1) / period) * period
    m = (t >= t0 - 1e-9) & (t <= t2 + 1e-9)
    tt, xx = t[m], x[m]
    win = np.sqrt(np.hanning(len(tt)))
    a = np.column_stack([np.sin(w * tt), np.cos(w * tt), np.ones_like(tt)])
    sol = np.linalg.lstsq(a * win[:, None], xx * win, rcond=None)[0]
    return complex(sol[0], sol[1])


def _controlled(tmp: Path, ratio: float, f_hz: float) -> tuple[np.ndarray, np.ndarray]:
    p = tmp / f"type1_{ratio:g}.yaml"
    p.write_text(
        f"""description: "type 1 at 41,500 lb, exciter at {ratio:g} w_n"
config: {ROOT / "config" / "sim.yaml"}
set:
  vehicle.reference_weight_fraction: 0.415
  control.gain_compensation: none
io: direct
plant: {{weight: "41500 lb", start: at_height}}
duration: "{CONTROLLED_S} s"
timeline:
  - {{at: "0 s", do: mode, value: type1}}
  - {{at: "0 s", do: arm}}
  - {{at: "1 s", do: exciter, force: "{FORCE_LBF[ratio]} lbf", frequency: "{f_hz!r} Hz"}}
"""
    )
    res = run_scenario(load_scenario(p))
    c = res.columns
    assert c["armed"][-1] == 1.0
    assert c["exciter_enabled"][-1] == 1.0
    return c["t_s"], c["true_height_m"]


def _reference(cfg, f_hz: float, force_n: float, dur_s: float) -> tuple[np.ndarray, np.ndarray]:
    st = SimulatedStand(cfg, WEIGHT_N, "at_height")
    x_bal = pm.balancing_valve_opening(st.params, st.state.pressure_abs_pa)
    st.apply_outputs(
        Outputs(
            valve_opening=x_bal,
            valve_enable=True,
            bleed_energised=False,
            exciter_enable=True,
            supply_isolation_open=True,  # the supply reaches the control valve
        )
    )
    dt = 0.004
    n = round(dur_s / dt)
    t, h = np.empty(n), np.empty(n)
    for k in range(n):
        if k * dt >= 1.0 and st.exciter.force_n == 0.0:
            st.set_exciter(force_n, f_hz)
        st.advance(dt)
        t[k], h[k] = st.t_s, st.state.height_m
    return t, h


def _extrapolated(t: np.ndarray, x: np.ndarray, w: float, t1: float) -> complex:
    """X from windowed projections X_k = X + C z^k (one decaying transient)."""
    length, step = 8.0, 2.0
    ends = np.arange(t1 + length, t[-1] + 1e-9, step)
    y = np.array([_lockin(t, x, w, e - length, e) for e in ends])
    d = np.diff(y)
    z = np.vdot(d[:-1], d[1:]) / np.vdot(d[:-1], d[:-1])
    a = np.column_stack([np.ones(len(y)), z ** np.arange(len(y))])
    return complex(np.linalg.lstsq(a, y, rcond=None)[0][0])


@pytest.fixture(scope="module")
def identified(tmp_path_factory) -> dict[float, dict[str, float]]:
    tmp = tmp_path_factory.mktemp("stiffness")
    cfg = load_config(ROOT / "config" / "sim.yaml", OVERRIDES)
    op = ph.operating_point(cfg, WEIGHT_N)
    tune = ph.tuning(cfg, cfg.vehicle.reference_weight_n)
    lag_s = cfg.supply.valve.actuator_time_constant_s
    dead_s = 1.5 * cfg.control.period_ns * 1e-9
    out: dict[float, dict[str, float]] = {}
    for r in RATIOS:
        w = r * op.omega_n_rad_s
        f_hz = w / (2.0 * math.pi)
        t, h = _controlled(tmp, r, f_hz)
        xc = _lockin(t, h, w, CONTROLLED_S - 10.0, CONTROLLED_S)
        tr, hr = _reference(cfg, f_hz, REF_FORCE_LBF[r] * LB_N, REF_S[r])
        xr = _extrapolated(tr, hr, w, 10.0)
        dz = FORCE_LBF[r] * LB_N / xc - REF_FORCE_LBF[r] * LB_N / xr
        cf = ph.control_force(cfg, WEIGHT_N, tune, w)
        s = complex(0.0, w)
        k_exact = complex(-cf.k1_exact_n_m, cf.lambda1_exact_n_s_per_m * w)
        k_lag = k_exact * np.exp(-s * dead_s) / (lag_s * s + 1.0)
        out[r] = {
            "k1": -dz.real / op.stiffness_n_m,
            "lam1": dz.imag / w / op.critical_damping_n_s_per_m,
            "k1_exact": cf.k1_exact_n_m / op.stiffness_n_m,
            "lam1_exact": cf.lambda1_exact_n_s_per_m / op.critical_damping_n_s_per_m,
            "amp_in": abs(xc) / IN_M,
            "k1_lag": -k_lag.real / op.stiffness_n_m,
            "lam1_lag": k_lag.imag / w / op.critical_damping_n_s_per_m,
            "mag_ratio": abs(dz) / abs(k_exact),
            "ref_zeta": (REF_FORCE_LBF[r] * LB_N / xr).imag / w / op.critical_damping_n_s_per_m,
        }
        print(r, out[r])
    return out


def test_type1_added_stiffness_and_damping(identified) -> None:
    """Measured (k_1/(k_s+k_l), λ_1/critical; exact model in brackets), 41,500 lb:

    ω/ω_n = 1:   0.0430 (0.0520; with lag 0.0429), 0.0173 (0.0111; 0.0174)
    ω/ω_n = 1.5: 0.0082 (0.0153; 0.0081), 0.0059 (0.0046; 0.0059)
    ω/ω_n = 2:   0.0010 (0.0057; 0.0009), 0.0021 (0.0019; 0.0021)
    ω/ω_n = 3:   −0.0008 (0.0013; −0.0008), 0.0004 (0.0004; 0.0004); tiny against
                 |Z| ≈ 8 (k_s+k_l), so only asserted smaller than at ω_n.

    At ω_n the paper's figures hold (k_1 ≈ 5 %, λ_1 ≈ 1 % of critical) and k_1 is within 25 %
    of the exact model, but λ_1 is ≈55 % above it: the controller force has the model's
    magnitude (within 10 %) and lags it by a near-constant ≈25 ms at every ratio (−16°, −23°,
    −30° at 1, 1.5, 2): the positioner's 20 ms lag (config supply.valve.actuator_time_constant,
    absent from the paper's model) plus ≈1.5 control periods of sampling and boxcar ADC. The
    tolerance against the exact model is therefore applied to the exact model with that lag
    added: K_exact e^{−1.5 T s}/(τ_v s + 1), within 25 % at 1 and 1.5 (k_1 at 2 ω_n is the
    small difference of a rotated vector and is checked against |K| only).
    """
    r1 = identified[1.0]
    assert 0.03 <= r1["k1"] <= 0.07
    assert 0.005 <= r1["lam1"] <= 0.02
    assert r1["k1"] == pytest.approx(r1["k1_exact"], rel=0.25)
    for r in (1.0, 1.5):
        d = identified[r]
        assert d["k1"] == pytest.approx(d["k1_lag"], rel=0.25), r
        assert d["lam1"] == pytest.approx(d["lam1_lag"], rel=0.25), r
    for r in (1.0, 1.5, 2.0):
        assert identified[r]["mag_ratio"] == pytest.approx(1.0, abs=0.15), r
        assert identified[r]["amp_in"] < 0.1
    assert identified[2.0]["lam1"] == pytest.approx(identified[2.0]["lam1_lag"], rel=0.25)
    k = [abs(identified[r]["k1"]) for r in RATIOS]
    lam = [abs(identified[r]["lam1"]) for r in RATIOS]
    assert k[0] > k[1] > k[2] and lam[0] > lam[1] > lam[2]
    assert k[3] < k[0] and lam[3] < lam[0]
