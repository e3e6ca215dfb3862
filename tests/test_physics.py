"""The paper's design numbers, recomputed from its inputs (config/langley.yaml)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from airspring_rt import physics as ph
from airspring_rt.app.cli import main as cli_main
from airspring_rt.config import StandConfig
from tests.conftest import IN_M, LB_N, PSI_PA, ROOT

LBF_PER_IN = LB_N / IN_M


@pytest.mark.parametrize(("weight_lb", "f_hz"), [(8_000, 2.125), (100_000, 1.660)])
def test_natural_frequency_eq9(langley: StandConfig, weight_lb: float, f_hz: float) -> None:
    """f_n 2.12 Hz at 8,000 lb and 1.66 Hz at 100,000 lb (the paper rounds to 2.1 and 1.6)."""
    op = ph.operating_point(langley, weight_lb * LB_N)
    assert op.f_n_hz == pytest.approx(f_hz, abs=0.002)


def test_operating_point_by_hand(langley: StandConfig) -> None:
    """41,500 lb: p_g = 75.18 psig, k_s = γ A_H p̄/H (absolute), k_l = l p̄_g (gauge)."""
    op = ph.operating_point(langley, 41_500 * LB_N)
    assert op.pressure_gauge_pa / PSI_PA == pytest.approx(41_500 / 552, rel=1e-9)
    p_abs = 41_500 / 552 + 14.7
    assert op.k_s_n_m / LBF_PER_IN == pytest.approx(1.4 * 552 * p_abs / 7.25, rel=1e-6)
    assert op.k_l_n_m / LBF_PER_IN == pytest.approx(40.3 * 41_500 / 552, rel=1e-6)
    assert op.tau_ratio > 100


def test_tau_N_is_60_s(langley: StandConfig) -> None:
    """TESTS: K_N = 15e-5 in^2/s and a computed tau_N of 60 s (V_H = 2 x 2175 in^3)."""
    assert ph.tau_N_s(langley) == pytest.approx(60.0, rel=0.01)


def test_G0_at_figure10_weight(langley: StandConfig) -> None:
    """G_0 = 0.224 tau_s/tau_a - 1 ≈ 427 at 41,500 lb with tau_a = √2 tau_n."""
    t = ph.tuning(langley, 41_500 * LB_N)
    assert pytest.approx(427, abs=2) == t.G_0
    assert t.G_i == pytest.approx((t.G_0 + 1) / (10 * math.sqrt(2) * t.G_0))
    op = ph.operating_point(langley, 41_500 * LB_N)
    assert t.tau_a_s == pytest.approx(math.sqrt(2) * op.tau_n_s) and t.tau_i_s == op.tau_n_s


def test_reference_weight_defaults_to_half_of_max(langley: StandConfig) -> None:
    assert ph.tuning(langley).reference_weight_n == pytest.approx(50_000 * LB_N)


def test_tested_nozzle_fails_A1_for_full_drain(langley: StandConfig) -> None:
    """PAPER_NOTES 13: K_N = 15e-5 in^2/s is below (A1) for 670 lb/s at 20 % of max weight."""
    kn_min = ph.minimum_nozzle_coefficient_m2_s(langley, 670 * LB_N, 20_000 * LB_N)
    assert kn_min / IN_M**2 == pytest.approx(2.14e-4, rel=0.01)
    assert langley.bleed.nozzle_coefficient_m2_s < kn_min
    # and it is the weakest point: at 80 % of max weight the same nozzle would suffice
    assert ph.max_followable_drain_rate_n_s(langley, 80_000 * LB_N) > 670 * LB_N


def test_paper_maxima_lambda_N_and_lambda_0(langley: StandConfig) -> None:
    """PAPER_NOTES 11: λ_N ≈ 2.6 and λ_0 ≈ 38 lb·s/in at 80,000 lb with nominal G_0."""
    w = 80_000 * LB_N
    op = ph.operating_point(langley, w)
    t = ph.tuning(langley, w)
    cf = ph.control_force(langley, w, t, op.omega_n_rad_s, g0=t.G_0)
    assert op.lambda_N_n_s_per_m / (LB_N / IN_M) == pytest.approx(2.6, abs=0.1)
    assert cf.lambda0_n_s_per_m / (LB_N / IN_M) == pytest.approx(38, rel=0.05)


def test_control_force_at_omega_n(langley: StandConfig) -> None:
    """k_1 ≈ 5 % of the spring stiffness and λ_1 ≈ 1 % of critical at ω_n (figures 5, 6);
    the printed formulas agree with the exact linear model there (PAPER_NOTES 9)."""
    w = 41_500 * LB_N
    op = ph.operating_point(langley, w)
    t = ph.tuning(langley, w)
    cf = ph.control_force(langley, w, t, op.omega_n_rad_s)
    assert cf.k1_n_m / op.stiffness_n_m == pytest.approx(0.05, abs=0.01)
    assert cf.lambda1_n_s_per_m / op.critical_damping_n_s_per_m == pytest.approx(0.01, abs=0.003)
    for printed, exact in [
        (cf.k0_n_m, cf.k0_exact_n_m),
        (cf.lambda0_n_s_per_m, cf.lambda0_exact_n_s_per_m),
        (cf.k1_n_m, cf.k1_exact_n_m),
        (cf.lambda1_n_s_per_m, cf.lambda1_exact_n_s_per_m),
    ]:
        assert printed == pytest.approx(exact, rel=0.01)


def test_control_force_falls_with_frequency(langley: StandConfig) -> None:
    w = 41_500 * LB_N
    op = ph.operating_point(langley, w)
    t = ph.tuning(langley, w)
    ks = [ph.control_force(langley, w, t, r * op.omega_n_rad_s) for r in (1.0, 1.5, 2.0, 3.0)]
    k1 = [abs(c.k1_exact_n_m) for c in ks]
    lam1 = [abs(c.lambda1_exact_n_s_per_m) for c in ks]
    assert k1 == sorted(k1, reverse=True) and lam1 == sorted(lam1, reverse=True)
    assert k1[-1] < 0.1 * k1[0]


def _poly(*factors: list[float]) -> np.ndarray:
    out = np.array([1.0])
    for f in factors:
        out = np.polymul(out, f)
    return out


def test_B4_is_exact_with_tau_i_equal_tau_n(langley: StandConfig) -> None:
    """PAPER_NOTES 7: with the PI zero at 1/τ_n cancelling the real pole of (B3), the type 1
    closed loop is exactly (B4): (5√2 u + 1)(25 u² + √2·5 u + 1), u = τ_n s."""
    tn = 1.0
    q = _poly([(2.5 * math.sqrt(2) * tn) ** 2, 1.5 * 2.5 * math.sqrt(2) * tn, 1.0])
    # open loop G_f T0 C = 1 / (10√2 τ_n s Q(s)) -> characteristic 10√2 τ_n s Q + 1
    char = np.polyadd(np.polymul([10 * math.sqrt(2) * tn, 0.0], q), [1.0])
    b4 = _poly([5 * math.sqrt(2) * tn, 1.0], [25 * tn**2, math.sqrt(2) * 5 * tn, 1.0])
    assert np.allclose(char, b4)


def test_full_linear_loops_are_stable_and_damped(langley: StandConfig) -> None:
    """The full linear model (B2 with the spring mode, not set to unity) at 41,500 lb: type 0
    and type 1 are stable, the slow pair sits in the paper's 0.6-0.8 band and the controllers
    add damping to the spring mode (which (B3), (B4) leave out)."""
    w = 41_500 * LB_N
    op = ph.operating_point(langley, w)
    t = ph.tuning(langley, w)
    d = _poly(
        [t.tau_a_s, 1],
        [t.tau_b_s, 1],
        [op.tau_s_s, 1],
        [op.tau_n_s**2, 2 * op.zeta_N * op.tau_n_s, 1],
    )
    r0 = np.roots(np.polyadd(d, [t.G_0]))
    ch1 = np.polyadd(
        np.polymul([t.tau_i_s, 0], d), t.G_0 * np.array([t.tau_i_s * (1 + t.G_i), t.G_i])
    )
    r1 = np.roots(ch1)
    for roots in (r0, r1):
        assert np.all(roots.real < 0)
        spring = roots[np.argmax(np.abs(roots.imag))]
        assert -spring.real / abs(spring) > op.zeta_N  # control adds damping at ω_n
    slow0 = r0[(np.abs(r0.imag) > 0) & (np.abs(r0) < 0.5 * op.omega_n_rad_s)][0]
    zeta0 = -slow0.real / abs(slow0)
    assert 0.6 <= zeta0 <= 0.8


def test_steady_state_deflections(langley: StandConfig) -> None:
    op = ph.operating_point(langley, 41_500 * LB_N)
    assert ph.deflection_sealed_m_per_n(op) == pytest.approx(-1 / op.stiffness_n_m)
    assert ph.deflection_constant_flow_m_per_n(op) == pytest.approx(-1 / op.k_l_n_m)
    assert ph.deflection_type0_m_per_n(op, 427) == pytest.approx(-1 / (op.k_l_n_m * 428))
    assert ph.deflection_type1_m_per_n(op) == 0.0


def test_potentiometer_scaling_round_trip(langley: StandConfig) -> None:
    h = langley.spring.design_height_m + 0.1 * IN_M
    v = ph.voltage_from_height_v(langley, h)
    assert v == pytest.approx(51.0)
    assert ph.height_from_voltage_m(langley, v) == pytest.approx(h)


def test_design_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    code = cli_main(["design", str(ROOT / "config" / "langley.yaml"), "--json"])
    out = json.loads(capsys.readouterr().out)
    checks = {c["name"]: c for c in out["checks"]}
    assert code == 1  # the tested nozzle fails (A1): exit status 1
    assert not checks["bleed_nozzle_capacity"]["ok"]
    assert checks["natural_frequency_min_weight"]["ok"] and checks["tau_ratio"]["ok"]
    ops = out["operating_points"]
    assert {"weight_n", "f_n_hz", "tau_n_s", "tau_s_s", "G_0", "G_i"} <= set(ops[0])
    assert ops[0]["f_n_hz"] == pytest.approx(2.125, abs=0.002)


def test_design_cli_passes_with_adiabatic_A1_nozzle(
    tmp_path: object, capsys: pytest.CaptureFixture[str]
) -> None:
    from pathlib import Path

    d = Path(str(tmp_path))
    (d / "big.yaml").write_text(
        f'base: {ROOT / "config" / "langley.yaml"}\nbleed:\n  nozzle_coefficient: "3.2e-4 in^2/s"\n'
    )
    assert cli_main(["design", str(d / "big.yaml")]) == 0
    text = capsys.readouterr().out
    assert "PASS" in text and "FAIL" not in text and "f_n" in text


def test_design_cli_bad_config_exit_2(tmp_path: object, capsys: pytest.CaptureFixture[str]) -> None:
    from pathlib import Path

    p = Path(str(tmp_path)) / "bad.yaml"
    p.write_text("stand_id: x\n")
    assert cli_main(["design", str(p)]) == 2
    assert "missing key" in capsys.readouterr().err


def test_adiabatic_drain_needs_a_larger_nozzle(langley: StandConfig) -> None:
    """Eq. (4) is adiabatic: from 80,000 to 20,000 lb the air cools to (p/p_0)^(0.4/1.4) ≈ 0.72
    of T_0, and (A1) (constant T) undersizes the nozzle by 1/0.72 (tests/test_closed_loop)."""
    iso = ph.minimum_nozzle_coefficient_m2_s(langley, 670 * LB_N, 20_000 * LB_N)
    adi = ph.minimum_nozzle_coefficient_adiabatic_m2_s(
        langley, 670 * LB_N, 20_000 * LB_N, 80_000 * LB_N
    )
    assert adi / iso == pytest.approx(1 / 0.72, rel=0.01)
    assert 2.68e-4 * IN_M**2 < adi < 3.2e-4 * IN_M**2
