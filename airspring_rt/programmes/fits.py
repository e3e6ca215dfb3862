"""Fits of the commissioning records, each with its 95 % uncertainty (pure numpy).

Every uncertainty is a Student-t interval from the fit's own residuals (so a model that does
not fit the data widens its interval instead of hiding it), combined in quadrature with the
uncertainty of the constants the fit takes from an earlier test.

What the tests can and cannot identify (the physics, not the method):

* A_H (figure 7) and l (figure 8) come from static force balance p_g A(h) = W with known W:
  absolute.
* The sealed bounce gives ω_d and the decay rate σ; ω_n = √(ω_d² + σ²) and λ_W = 2 σ W/g are
  absolute. V_H is **not** identifiable from it: the sealed stiffness is
  k = γ p A_H A_W / V + l p_g with A_W = V_H/H (eq. (2)), so at h = H it is γ p A_H/H + l p_g
  (eq. (9)) and V_H cancels.
* Every flow enters the gas law divided by the volume (eq. (4)), so the nozzle's K_N and the
  valve's capacity C are identifiable only *relative to V_H*. The fits return them referred
  to the configured V_H (``K_N·V_H,cfg/V_H``), which is exactly what the controller and the
  observer use: τ_N = V_H g/(K_N γ R T), the valve's opening per unit of height error, the
  observer's mass balance all depend on K_N/V_H and C/V_H only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airspring_rt import physics as ph
from airspring_rt.config import StandConfig
from airspring_rt.programmes.base import Trace
from airspring_rt.valve import ValveModel

__all__ = [
    "Identified",
    "StepResult",
    "fit_area_slope",
    "fit_bounce",
    "fit_effective_area",
    "fit_effective_area_drain",
    "fit_lag",
    "fit_nozzle",
    "fit_step",
    "fit_valve_capacity",
    "sealed_stiffness_n_m",
    "t95",
]

_T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
        9: 2.262, 10: 2.228, 12: 2.179, 15: 2.131, 20: 2.086, 30: 2.042, 60: 2.000}  # fmt: skip


def t95(dof: int) -> float:
    """Two-sided 95 % Student-t quantile (the normal 1.96 above 60 degrees of freedom)."""
    if dof < 1:
        return math.inf
    if dof in _T95:
        return _T95[dof]
    if dof > 60:
        return 1.96 + 2.4 / dof  # within 0.1 % of the exact quantile
    keys = sorted(_T95)
    hi = next(k for k in keys if k > dof)
    lo = max(k for k in keys if k < dof)
    return _T95[lo] + (_T95[hi] - _T95[lo]) * (dof - lo) / (hi - lo)


@dataclass(frozen=True)
class Identified:
    """One identified constant (SI) with its 95 % uncertainty."""

    key: str  # the config's dotted key, or a derived quantity's name
    value: float
    u95: float
    unit: str  # SI unit of value and u95
    test: str
    t_s: float  # when (the test's end, on the cycle's clock)
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def rel_u95(self) -> float:
        return self.u95 / abs(self.value) if self.value else math.inf


@dataclass(frozen=True)
class LinFit:
    slope: float
    intercept: float
    se_slope: float
    se_intercept: float
    dof: int
    residuals: np.ndarray


def linfit(x: np.ndarray, y: np.ndarray) -> LinFit:
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n = len(x)
    a = np.column_stack([x, np.ones(n)])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = y - a @ coef
    dof = n - 2
    s2 = float(res @ res) / dof if dof > 0 else math.inf
    cov = s2 * np.linalg.inv(a.T @ a)
    return LinFit(
        float(coef[0]), float(coef[1]), math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1]), dof, res
    )


def _lag1(r: np.ndarray) -> float:
    """Lag-1 autocorrelation of fit residuals, clipped to 0 .. 0.99: with it, a fit's
    standard errors are widened by √((1+ρ)/(1−ρ)) (an AR(1) residual has that many fewer
    independent samples)."""
    if len(r) < 4 or float(np.std(r)) == 0.0:
        return 0.0
    rho = float(np.corrcoef(r[:-1], r[1:])[0, 1])
    return min(max(rho, 0.0), 0.99) if math.isfinite(rho) else 0.0


def _points(traces: Sequence[Trace], tag: str = "point") -> list[Trace]:
    return [t for t in traces if t.tag == tag and len(t) > 0]


# -- figure 7: A_H ------------------------------------------------------------------------------


def fit_effective_area(traces: Sequence[Trace], t_s: float) -> tuple[Identified, Identified]:
    """p_g = W/A_H + offset at h = H: (A_H, the pressure offset)."""
    pts = _points(traces)
    if len(pts) < 3:
        raise ValueError("the effective-area fit needs at least 3 weights")
    w = np.array([p.meta["weight_n"] for p in pts])
    pg = np.array([p.mean("pressure_gauge_pa") for p in pts])
    f = linfit(w, pg)
    t = t95(f.dof)
    area = 1.0 / f.slope
    u_area = t * f.se_slope / f.slope**2
    extra = {"weights_n": w.tolist(), "pressures_pa": pg.tolist(),
             "residuals_pa": f.residuals.tolist(),
             "heights_m": [p.mean("height_m") for p in pts]}  # fmt: skip
    return (
        Identified("spring.effective_area", area, u_area, "m^2", "effective_area", t_s,
                   "1/slope of p_g against W at h = H (figure 7)", extra),
        Identified("pressure_offset", f.intercept, t * f.se_intercept, "Pa", "effective_area",
                   t_s, "intercept of p_g against W (sensor offset)"),
    )  # fmt: skip


def fit_effective_area_drain(trace: Trace, cfg: StandConfig, t_s: float) -> Identified:
    """A_H from a drain: p_g (corrected to h = H by A(h)/A_H = 1 − l Δh/A_H, with the
    configured l and A_H: a first-order correction of ≈1e-4) against W(t) = W_0 + Ẇ (t − t_0);
    the rate is checked against the weights entered at both ends."""
    s = cfg.spring
    t = np.asarray(trace.cols["t_s"], float)
    p = np.asarray(trace.cols["pressure_gauge_pa"], float)
    dh = np.asarray(trace.cols["height_m"], float) - s.design_height_m
    if len(t) < 50:
        raise ValueError("the drain record is too short")
    m = trace.meta
    w = m["weight_n"] + m["rate_n_s"] * (t - m["t0_s"])
    p_h = p * (1.0 - s.area_slope_m * dh / s.effective_area_m2)
    f = linfit(w, p_h)
    rho = _lag1(f.residuals)
    area = 1.0 / f.slope
    u = t95(f.dof) * f.se_slope * math.sqrt((1.0 + rho) / (1.0 - rho)) / f.slope**2
    note = "1/slope of p_g against the drained weight (figure 7)"
    if "weight_end_n" in m and "t_end_s" in m and m["t_end_s"] > m["t0_s"]:
        entered = (m["weight_end_n"] - m["weight_n"]) / (m["t_end_s"] - m["t0_s"])
        if abs(entered / m["rate_n_s"] - 1.0) > 0.02:
            raise ValueError(
                f"the weights entered give a drain rate {entered:.1f} N/s, not the stated "
                f"{m['rate_n_s']:.1f} N/s"
            )
    extra = {"weights_n": w[:: max(1, len(w) // 200)].tolist(),
             "pressures_pa": p_h[:: max(1, len(w) // 200)].tolist(), "residual_rho": rho,
             "offset_pa": f.intercept}  # fmt: skip
    return Identified("spring.effective_area", area, u, "m^2", "effective_area_drain", t_s,
                      note, extra)  # fmt: skip


# -- figure 8: l --------------------------------------------------------------------------------


def fit_area_slope(
    traces: Sequence[Trace], cfg: StandConfig, offset_pa: float, u_offset_pa: float, t_s: float
) -> Identified:
    """W/(p_g − offset) = A_H − l Δh at one weight: l = −slope."""
    pts = _points(traces)
    if len(pts) < 3:
        raise ValueError("the area-slope fit needs at least 3 heights")
    h_design = cfg.spring.design_height_m
    w = np.array([p.meta["weight_n"] for p in pts])
    dh = np.array([p.mean("height_m") - h_design for p in pts])
    pg = np.array([p.mean("pressure_gauge_pa") for p in pts]) - offset_pa
    area = w / pg
    f = linfit(dh, area)
    t = t95(f.dof)
    # the offset's uncertainty moves every area alike (no slope change) to first order
    u = t * f.se_slope
    extra = {"dh_m": dh.tolist(), "area_m2": area.tolist(), "residuals_m2": f.residuals.tolist(),
             "intercept_m2": f.intercept}  # fmt: skip
    del u_offset_pa
    return Identified("spring.area_slope", -f.slope, u, "m", "area_slope", t_s,
                      "−slope of W/p_g against Δh (figure 8)", extra)  # fmt: skip


# -- figure 9: sealed bounce ----------------------------------------------------------------------


def _gauss_newton(
    fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, iters: int = 60
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Levenberg-Marquardt on residuals ``fun(x)``: (x, covariance, s², dof)."""
    x = np.asarray(x0, float).copy()
    lam = 1e-3
    r = fun(x)
    cost = float(r @ r)
    for _ in range(iters):
        jac = np.empty((len(r), len(x)))
        for j in range(len(x)):
            h = 1e-6 * max(abs(x[j]), 1e-9)
            xp = x.copy()
            xp[j] += h
            jac[:, j] = (fun(xp) - r) / h
        jtj = jac.T @ jac
        g = jac.T @ r
        improved = False
        for _ in range(20):
            step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj)), -g)
            xn = x + step
            rn = fun(xn)
            cn = float(rn @ rn)
            if math.isfinite(cn) and cn < cost:
                x, r, cost = xn, rn, cn
                lam = max(lam / 10.0, 1e-12)
                improved = True
                break
            lam *= 10.0
        if not improved or float(np.max(np.abs(step) / (np.abs(x) + 1e-12))) < 1e-10:
            break
    jac = np.empty((len(r), len(x)))
    for j in range(len(x)):
        h = 1e-6 * max(abs(x[j]), 1e-9)
        xp = x.copy()
        xp[j] += h
        jac[:, j] = (fun(xp) - r) / h
    dof = len(r) - len(x)
    s2 = cost / dof
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    return x, cov, s2, dof


def sealed_stiffness_n_m(
    area_m2: float, slope_m: float, cfg: StandConfig, weight_n: float, dh_m: float = 0.0
) -> float:
    """k = γ p A A_W / V + l p_g of the sealed spring in equilibrium at H + dh (eq. (2), (4));
    eq. (9)'s γ p A_H/H + l p_g at dh = 0. The volume enters only as A_W/V = 1/(H + dh):
    V_H cancels (A_W = V_H/H)."""
    s = cfg.spring
    a = area_m2 - slope_m * dh_m
    p_g = weight_n / a
    p = p_g + cfg.air.atmospheric_pressure_abs_pa
    return s.gamma * p * a / (s.design_height_m + dh_m) + slope_m * p_g


def fit_bounce(
    trace: Trace, cfg: StandConfig, t_s: float, skip_s: float = 0.3
) -> tuple[Identified, Identified, Identified, dict[str, Any]]:
    """Free decay h(t) = c + e^{−σt}(a cos ω_d t + b sin ω_d t): (f_n, ζ, λ_W, detail)."""
    t = np.asarray(trace.cols["t_s"], float)
    y = np.asarray(trace.cols["height_m"], float)
    keep = t >= t[0] + skip_s  # the seal closes during the first cycles
    t, y = t[keep], y[keep]
    t0 = float(t[0])
    tt = t - t0
    c0 = float(np.mean(y))
    z = y - c0
    sgn = np.signbit(z)
    idx = np.nonzero(sgn[1:] != sgn[:-1])[0]
    if len(idx) < 6:
        raise ValueError("the decay shows fewer than 3 cycles")
    w0 = math.pi / float(np.mean(np.diff(tt[idx])))
    amp0 = float(np.max(np.abs(z[: max(10, idx[2])])))

    def model(x: np.ndarray) -> np.ndarray:
        c, sig, w, a, b = x
        e = np.exp(-sig * tt)
        out: np.ndarray = c + e * (a * np.cos(w * tt) + b * np.sin(w * tt))
        return out

    # linear start for (c, a, b) at (σ ≈ 0, ω0)
    basis = np.column_stack([np.ones_like(tt), np.cos(w0 * tt), np.sin(w0 * tt)])
    lin, *_ = np.linalg.lstsq(basis, y, rcond=None)
    x0 = np.array([lin[0], 0.01, w0, lin[1], lin[2]])
    x, cov, s2, dof = _gauss_newton(lambda x: model(x) - y, x0)
    c, sig, w_d, a, b = (float(v) for v in x)
    res = y - model(x)
    rho = _lag1(res)
    tq = t95(dof) * math.sqrt((1.0 + rho) / (1.0 - rho))  # fewer independent samples
    w_n = math.hypot(w_d, sig)
    # d w_n = (w_d dw_d + σ dσ)/w_n
    g = np.array([0.0, sig / w_n, w_d / w_n, 0.0, 0.0])
    u_wn = tq * math.sqrt(float(g @ cov @ g))
    weight = trace.meta["weight_n"]
    gravity = cfg.air.gravity_m_s2
    lam = 2.0 * sig * weight / gravity
    u_lam = tq * 2.0 * math.sqrt(cov[1, 1]) * weight / gravity
    zeta = sig / w_n
    u_zeta = tq * math.sqrt(cov[1, 1]) / w_n
    two_pi = 2.0 * math.pi
    detail = {
        "weight_n": weight, "center_m": c, "amplitude_m": math.hypot(a, b),
        "damped_frequency_hz": w_d / two_pi, "decay_rate_1_s": sig, "rms_residual_m": math.sqrt(s2),
        "t_s": t.tolist(), "height_m": y.tolist(), "fit_m": model(x).tolist(), "amp0_m": amp0,
        "mean_pressure_gauge_pa": trace.mean("pressure_gauge_pa"), "residual_rho": rho,
    }  # fmt: skip
    return (
        Identified("natural_frequency", w_n / two_pi, u_wn / two_pi, "Hz", "sealed_bounce", t_s,
                   "√(ω_d² + σ²) of the sealed free decay (figure 9)"),
        Identified("damping_ratio_sealed", zeta, u_zeta, "", "sealed_bounce", t_s,
                   "σ/ω_n of the sealed free decay"),
        Identified("spring.sidewall_damping", lam, u_lam, "N*s/m", "sealed_bounce", t_s,
                   "λ_W = 2 σ W/g (the sealed spring has no other damping)"),
        detail,
    )  # fmt: skip


# -- bleed nozzle ---------------------------------------------------------------------------------


#: 95 % uncertainty of the spring air's temperature at the start of the nozzle decay (the
#: stand's thermometer, or the configured value's own): K_N·T_0 is what the decay measures.
TEMPERATURE_U95_K = 0.5


def fit_nozzle(
    trace: Trace,
    cfg: StandConfig,
    t_s: float,
    skip_s: float = 0.2,
    temperature_u95_k: float = TEMPERATURE_U95_K,
) -> Identified:
    """K_N from the decay with the supply shut and the bleed open.

    Isentropic gas (eq. (4) with no inflow): the air mass is M = p V/(R T) with
    T = T_0 (p/p_0)^((γ−1)/γ), so M(t) = p^(1/γ) p_0^((γ−1)/γ) V(h)/(R T_0), and the nozzle
    takes dM/dt = −K_N p ψ(p_atm/p)/g (eq. (8); ψ = 1 while choked). A straight line of M
    against ∫ p ψ dt / g has slope −K_N. T_0 is the configured air temperature (the stand's
    thermometer) at the start of the decay, with ``temperature_u95_k`` its 95 % uncertainty
    (the decay measures K_N·T_0: it cannot tell the two apart); the adiabatic cooling while the
    spring vents is the p^((γ−1)/γ) correction, not neglected. V(h) = V_H + A_W (h − H) with
    the *configured* V_H: the result is K_N referred to the configured V_H (module docstring)."""
    s, a = cfg.spring, cfg.air
    t = np.asarray(trace.cols["t_s"], float)
    keep = t >= t[0] + skip_s
    t = t[keep]
    h = np.asarray(trace.cols["height_m"], float)[keep]
    p = np.asarray(trace.cols["pressure_gauge_pa"], float)[keep] + a.atmospheric_pressure_abs_pa
    if len(t) < 50:
        raise ValueError("the nozzle decay is too short")
    g_ = s.gamma
    p0 = float(np.mean(p[:25]))
    vol = s.volume_design_m3 + s.volume_slope_m2 * (h - s.design_height_m)
    mass = p ** (1.0 / g_) * p0 ** ((g_ - 1.0) / g_) * vol / (a.rt_m2_s2)
    psi = np.array([ph.orifice_psi(a.atmospheric_pressure_abs_pa / pi) for pi in p])
    q = p * psi / a.gravity_m_s2
    x = np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t))])
    f = linfit(x, mass)
    # residual autocorrelation (the boxcar ADC, the bounce the switch-over starts): the
    # effective number of independent samples is reduced by the lag-1 correlation
    rho = _lag1(f.residuals)
    inflate = math.sqrt((1.0 + rho) / (1.0 - rho))
    u_fit = t95(f.dof) * f.se_slope * inflate
    # the decay measures K_N T_0 (eq. (4)): T_0's uncertainty is K_N's, relatively
    u = math.hypot(u_fit, -f.slope * temperature_u95_k / a.temperature_k)
    tau_n = ph.tau_N_s(cfg) * cfg.bleed.nozzle_coefficient_m2_s / -f.slope
    extra = {"t_s": t.tolist(), "mass_kg": mass.tolist(), "flow_integral": x.tolist(),
             "fit_kg": (f.intercept + f.slope * x).tolist(), "tau_N_s": tau_n,
             "residual_rho": rho, "u95_fit": u_fit, "start_dh_m": float(h[0] - s.design_height_m),
             "end_dh_m": float(h[-1] - s.design_height_m)}  # fmt: skip
    return Identified("bleed.nozzle_coefficient", -f.slope, u, "m^2/s", "bleed_nozzle", t_s,
                      "−slope of the air mass against ∫pψ dt/g (isentropic, T_0 configured); "
                      "referred to the configured V_H", extra)  # fmt: skip


# -- valve --------------------------------------------------------------------------------------


def fit_valve_capacity(
    trace: Trace, cfg: StandConfig, nozzle: Identified, t_s: float
) -> Identified:
    """The valve's full-open capacity from the steady balance at H: the valve passes what the
    bleed takes, C f(x̄) (p_sup/p_sup,rated) φ(p̄, p_sup) = K_N p̄ ψ/g (appendix B's w_c).
    Relative to K_N, hence (as K_N) referred to the configured V_H."""
    a = cfg.air
    valve = ValveModel.from_config(cfg)
    x = np.asarray(trace.cols["valve_position"], float)
    p = np.asarray(trace.cols["pressure_gauge_pa"], float) + a.atmospheric_pressure_abs_pa
    ps = np.asarray(trace.cols["supply_pressure_gauge_pa"], float) + a.atmospheric_pressure_abs_pa
    p_m, ps_m = float(np.mean(p)), float(np.mean(ps))
    frac = float(np.mean([valve.characteristic_fraction(v) for v in x]))
    unit_flow = frac * (ps_m / valve.supply_rated_abs_pa) * valve.flow_function(p_m, ps_m)
    bleed = (
        nozzle.value * p_m * ph.orifice_psi(a.atmospheric_pressure_abs_pa / p_m) / a.gravity_m_s2
    )
    cap = bleed / unit_flow
    n = len(x)
    sem_x = float(np.std(x, ddof=1)) / math.sqrt(n)
    # the opening's scatter is the loop's jitter, strongly correlated from cycle to cycle:
    # take one independent sample per 0.25 s
    n_eff = max(2, int((trace.cols["t_s"][-1] - trace.cols["t_s"][0]) / 0.25))
    sem_x *= math.sqrt(n / n_eff)
    rel = math.hypot(nozzle.rel_u95, t95(n_eff - 1) * sem_x / float(np.mean(x)))
    extra = {"opening": float(np.mean(x)), "pressure_abs_pa": p_m, "supply_abs_pa": ps_m}
    return Identified("supply.valve.flow_capacity", cap, rel * cap, "kg/s", "valve_gain", t_s,
                      "balance C f(x̄) φ = K_N p̄ ψ/g at H; referred to the configured V_H (via "
                      "K_N)", extra)  # fmt: skip


def fit_lag(traces: Sequence[Trace], cfg: StandConfig, t_s: float) -> Identified:
    """Positioner lag: x_k − x_{k−1} = (1 − e^{−T/τ}) (u_{k−1} − x_{k−1}) over the step
    records (u the commanded, x the measured stem position, T the cycle period)."""
    du: list[float] = []
    dx: list[float] = []
    for tr in _points(traces, "step"):
        u = np.asarray(tr.cols["valve_command"], float)
        x = np.asarray(tr.cols["valve_position"], float)
        du.extend((u[:-1] - x[:-1]).tolist())
        dx.extend((x[1:] - x[:-1]).tolist())
    du_a, dx_a = np.asarray(du), np.asarray(dx)
    sel = np.abs(du_a) > 1e-4
    if sel.sum() < 10:
        raise ValueError("the steps moved the stem too little to see its lag")
    xs, ys = du_a[sel], dx_a[sel]
    beta = float(xs @ ys / (xs @ xs))
    res = ys - beta * xs
    dof = len(xs) - 1
    se = math.sqrt(float(res @ res) / dof / float(xs @ xs))
    period = cfg.control.period_ns * 1e-9
    if not 0.0 < beta < 1.0:
        raise ValueError(f"the stem's response per cycle {beta:.3g} is not a first-order lag")
    tau = -period / math.log(1.0 - beta)
    dtau = period / ((1.0 - beta) * math.log(1.0 - beta) ** 2) * se
    return Identified("supply.valve.actuator_time_constant", tau, t95(dof) * dtau, "s",
                      "valve_gain", t_s, "first-order fit of stem position to command",
                      {"beta": beta, "samples": int(sel.sum())})  # fmt: skip


# -- figure 10: step ---------------------------------------------------------------------------


@dataclass(frozen=True)
class StepResult:
    mode: str
    size_m: float
    overshoot_fraction: float
    settling_5pct_s: float
    damping_ratio: float  # the dominant pair's, from a third-order fit
    natural_frequency_rad_s: float
    lag_s: float
    t_s: list[float]
    response: list[float]  # normalised: 1 = the step
    damping_u95: float = math.nan  # of damping_ratio (the fit's, residual correlation allowed)

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d.pop("t_s")
        d.pop("response")
        return d


def third_order_step(t: np.ndarray, tau: float, w: float, z: float, k: float) -> np.ndarray:
    """Step response of k/((τ s + 1)(s²/ω² + 2ζ s/ω + 1)) (partial fractions, complex poles
    allowed)."""
    disc = complex(z * z - 1.0) ** 0.5
    poles = np.array([-1.0 / tau, w * (-z + disc), w * (-z - disc)], dtype=complex)
    if abs(poles[1] - poles[2]) < 1e-9 * w:  # critically damped: nudge apart
        poles[1] *= 1.0 + 1e-6
        poles[2] *= 1.0 - 1e-6
    gain = k * w * w / tau
    y = np.full(t.shape, complex(k))
    for i in range(3):
        others = np.prod([poles[i] - poles[j] for j in range(3) if j != i])
        y = y + gain / (poles[i] * others) * np.exp(poles[i] * t)
    return np.asarray(y.real, float)


def fit_step(trace: Trace, cfg: StandConfig, mode: str) -> StepResult:
    t = np.asarray(trace.cols["t_s"], float)
    h = np.asarray(trace.cols["height_m"], float)
    t_step = float(trace.meta["t_step_s"])
    size = float(trace.meta["size_m"])
    pre = t < t_step
    y0 = float(np.mean(h[pre])) if pre.any() else float(h[0])
    sel = t >= t_step
    tt = t[sel] - t_step
    y = (h[sel] - y0) / size
    n_tail = max(1, len(y) // 10)
    final = float(np.mean(y[-n_tail:]))
    overshoot = max(0.0, float(np.max(y)) - final) / final if final > 0 else math.nan
    outside = np.nonzero(np.abs(y - final) > 0.05 * final)[0]
    settle = float(tt[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(tt) else 0.0

    def resid(x: np.ndarray) -> np.ndarray:
        r: np.ndarray = third_order_step(tt, abs(x[0]) + 1e-4, abs(x[1]), abs(x[2]), x[3]) - y
        return r

    x, cov, _, dof = _gauss_newton(resid, np.array([0.3, 3.0, 0.7, 1.0]))
    rho = _lag1(resid(x))
    u_zeta = t95(dof) * math.sqrt(max(float(cov[2, 2]), 0.0)) * math.sqrt((1 + rho) / (1 - rho))
    return StepResult(mode, size, overshoot, settle, abs(float(x[2])), abs(float(x[1])),
                      abs(float(x[0])), tt.tolist(), y.tolist(), u_zeta)  # fmt: skip
