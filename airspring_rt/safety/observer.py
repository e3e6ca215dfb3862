"""The gas observer: eq. (4) of the paper, driven by the modelled flows, checked against the
measured pressure and height.

Why eq. (4) and not the linearised figure-4 process: the checks must hold on the stops, during
lift-off from atmospheric pressure and through drains from 80,000 to 20,000 lb, where the
linearisation about h = H and one weight does not; and eq. (4) has an exact log form that needs
no weight, no force and no exciter model. For adiabatic air (the paper's assumption)

    d ln p = γ d ln M − γ d ln V,      Ṁ = w_c − w_N − w_relief − w_leak      (eqs. 4, 7, 8)

with p absolute, M the air mass and V = V_H + A_W Δh (eq. 2). Over one period the observer
predicts the measured pressure from the previous measured pressure, the modelled mass flows
(the valve law of :mod:`airspring_rt.valve` at the *measured* stem position, the supply
pressure and the isolation valve's feedback; the bleed law of eq. (8) with the solenoid's
feedback; the relief valve's law) and the measured change of volume; the one-step innovation
``e = ln p_meas − ln p_pred`` is zero for a healthy stand whatever the weight, the exciter or
the stops do, because none of them appears in eq. (4).

What the innovations say, summed over a window (``residual``):

* a height reading that does not follow the vehicle (frozen, stuck, drifting fast, forged)
  leaves a volume change unexplained: ``residual ≈ −γ A_W δh / V``;
* a pressure reading that does not follow the spring leaves the mass change unexplained;
* air that escapes where the model does not know (a leak, a valve that passes less than its
  law says) leaves a steady negative residual: the slow estimate :attr:`leak_kg_s` absorbs
  it and names it (``leak``) instead of letting it look like a sensor fault.

Tolerance: ``floor + k_net · Σ γ |w_c − w_out| dt / M + k_gross · Σ γ (w_c + w_out) dt / M``
over the window — a floor for noise and quantisation, written as the height change it stands
for (``safety.gas_floor``); a part for the flow model's uncertainty while air really goes in
or out (a fill, a step: the valve characteristic may be off by tens of percent until
commissioning measures it); and a small part for the steady flow through the spring (valve in,
nozzle out), whose constant error the leak estimate learns within seconds.

The observer also carries the air mass M̂ (flows integrated, pulled slowly toward the mass the
measured state implies) and so the gas temperature T̂ = p V/(M̂ R) that eq. (5) implies: the
bleed-capacity check of appendix A uses it (the air cools as a drain expands it).
"""

from __future__ import annotations

import math

from airspring_rt.safety.params import SafetyParams

#: Time constant with which M̂ is pulled toward the mass the measurements imply.
MASS_TAU_S = 20.0
#: Time constant of the unexplained-outflow (leak) estimate.
LEAK_TAU_S = 8.0
#: The long window, in short windows: slow faults (a stuck pressure reading during a drain)
#: accumulate there while the noise floor does not.
LONG_WINDOWS = 4


class GasObserver:
    """Eq. (4) one period ahead; windowed residual; air mass, temperature and leak estimates.
    Fixed-size buffers; the per-cycle update allocates nothing."""

    def __init__(self, p: SafetyParams) -> None:
        self.p = p
        n = p.gas_window_cycles
        self._n = n
        self._nl = LONG_WINDOWS * n
        # cumulative sums, and rings of their past values (the windows are differences)
        self._ce = self._ca = self._cb = self._cf = 0.0
        size = self._nl + 1
        self._re = [0.0] * size  # one-step innovations, ln p
        self._ra = [0.0] * size  # gross flow activity, ln p units
        self._rb = [0.0] * size  # net flow activity, ln p units
        self._rf = [0.0] * size  # net modelled change, ln p units (γ ṁ dt / M)
        self._i = 0
        self._count = 0
        self._ln_p = math.nan
        self._ln_v = math.nan
        self._p_abs = math.nan
        self._k_gas = math.nan  # p (V/M)^γ at the start: the isentrope
        self.mass_kg = math.nan
        self.leak_kg_s = 0.0  # unexplained outflow (positive: out)
        self.temperature_k = math.nan
        self.inflow_kg_s = 0.0
        self.outflow_kg_s = 0.0
        self.residual = 0.0  # Σ e over the window (ln p)
        self.tolerance = math.inf
        self.residual_long = 0.0  # the same over LONG_WINDOWS windows (slow faults)
        self.tolerance_long = math.inf
        self.net_prediction = 0.0  # Σ γ ṁ dt / M over the window (ln p)
        self.measured_change = 0.0  # Δ ln p over the window at constant measured volume
        self.ready = False  # the window is full of consistent samples

    # -- derived ------------------------------------------------------------------------------

    @property
    def ratio(self) -> float:
        """|residual| / tolerance over the window: above 1 the measurements disagree with
        eq. (4)."""
        return abs(self.residual) / self.tolerance if self.ready else 0.0

    @property
    def ratio_long(self) -> float:
        """The same over the long window (0 until it has filled)."""
        if self._count <= self._nl:
            return 0.0
        return abs(self.residual_long) / self.tolerance_long

    def residual_height_m(self, dh_m: float) -> float:
        """The residual as the height change it stands for (V = V_H + A_W Δh)."""
        p = self.p
        return -self.residual * p.volume_m3_at(dh_m) / (p.gamma * p.volume_slope_m2)

    def leak_coefficient_m2_s(self) -> float:
        """The leak estimate in K_N's units (weight flow per psi absolute, in²/s in the paper)."""
        p_abs = self._p_abs
        if not p_abs > self.p.atmospheric_pressure_abs_pa * 1.05:
            return 0.0
        per = self.p.bleed_flow_kg_s(p_abs) / self.p.nozzle_coefficient_m2_s
        return self.leak_kg_s / per if per > 0 else 0.0

    # -- update -------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the window (a reading went invalid); the leak estimate is kept."""
        self._count = 0
        self._i = 0
        self._ce = self._ca = self._cb = self._cf = 0.0
        self._ln_p = math.nan
        self.ready = False
        self.residual = 0.0
        self.tolerance = math.inf

    def update(
        self,
        p_gauge_pa: float,
        dh_m: float,
        valve_position: float,
        supply_gauge_pa: float,
        bleed_open: bool,
        isolation_open: bool,
        dt_s: float,
        learn_leak: bool = True,
    ) -> None:
        """One period, from the measurements of this cycle (the flows act over the period that
        ended now; they are evaluated at the previous period's pressure). ``learn_leak``:
        whether a residual may be learnt as unexplained outflow now (not while the force
        balance says the vehicle or its load moves, which a leak does not do)."""
        p = self.p
        atm = p.atmospheric_pressure_abs_pa
        p_abs = p_gauge_pa + atm
        if not p_abs > 0.0 or not math.isfinite(p_abs) or not math.isfinite(dh_m):
            self.reset()
            return
        v = p.volume_design_m3 + p.volume_slope_m2 * dh_m  # p.volume_m3_at(dh_m), inlined
        v = 1e-9 if v < 1e-9 else v
        ln_p = math.log(p_abs)
        ln_v = math.log(v)
        if math.isnan(self._ln_p) or math.isnan(self.mass_kg):
            if math.isnan(self.mass_kg):
                self.mass_kg = p_abs * v / p.rt_cfg_m2_s2
                self._k_gas = p_abs * (v / self.mass_kg) ** p.gamma
            self._ln_p, self._ln_v, self._p_abs = ln_p, ln_v, p_abs
            self.temperature_k = p_abs * v / (self.mass_kg * p.gas_constant)
            return
        g = p.gamma
        p_prev = self._p_abs
        w_in = 0.0
        if isolation_open:
            # p.valve.flow_kg_s(valve_position, p_prev, p_sup) with its max_flow_kg_s
            # unfolded (the same operations in the same order, one call fewer)
            p_sup = supply_gauge_pa + atm
            vm = p.valve
            w_in = vm.characteristic_fraction(valve_position) * (
                vm.flow_capacity_kg_s
                * (p_sup / vm.supply_rated_abs_pa)
                * vm.flow_function(p_prev, p_sup)
            )
        w_out = p.relief_flow_kg_s(p_prev - atm) + self.leak_kg_s
        if bleed_open:
            w_out += p.bleed_flow_kg_s(p_prev)
        m = self.mass_kg
        dm = (w_in - w_out) * dt_s
        if m + dm <= 1e-9:
            dm = 1e-9 - m
        f = g * math.log1p(dm / m)
        e = ln_p - self._ln_p - f + g * (ln_v - self._ln_v)
        a = g * (abs(w_in) + abs(w_out)) * dt_s / m
        b = g * abs(w_in - w_out) * dt_s / m
        # window sums: differences of the cumulative sums (rings of their past values)
        self._ce += e
        self._ca += a
        self._cb += b
        self._cf += f
        size = self._nl + 1
        i = self._i
        self._re[i], self._ra[i], self._rb[i], self._rf[i] = self._ce, self._ca, self._cb, self._cf
        self._i = (i + 1) % size
        if self._count <= self._nl:
            self._count += 1
        self.ready = self._count > self._n
        floor = g * p.volume_slope_m2 * p.gas_floor_m / v
        if self.ready:
            j = (i - self._n) % size
            self.residual = self._ce - self._re[j]
            self.net_prediction = self._cf - self._rf[j]
            self.tolerance = (
                floor + p.gas_k_rel * (self._cb - self._rb[j])
                + p.gas_k_gross * (self._ca - self._ra[j])
            )  # fmt: skip
            if self._count > self._nl:
                k = (i - self._nl) % size
                self.residual_long = self._ce - self._re[k]
                self.tolerance_long = (
                    floor + p.gas_k_rel * (self._cb - self._rb[k])
                    + p.gas_k_gross * (self._ca - self._ra[k])
                )  # fmt: skip
        # Δ ln p over the window if the measured volume did not change (on a stop): the
        # lift-off check compares it with the constant-volume prediction
        self.measured_change = self.residual + self.net_prediction
        # mass: the flows, pulled slowly to the isentrope through the measured state
        m_new = m + dm
        m_meas = v * (p_abs / self._k_gas) ** (1.0 / g)
        pull = dt_s / MASS_TAU_S
        m_new += (m_meas - m_new) * (pull if pull < 1.0 else 1.0)  # min(1, ·)
        # leak: integrate the mass innovation (e in ln p is γ δM/M) — not while something
        # else explains it (the caller knows: the force balance moving, a lift-off fill)
        if learn_leak:
            self.leak_kg_s -= (e / g) * m / LEAK_TAU_S
        if self.leak_kg_s < 0.0 and not bleed_open and w_in == 0.0:
            self.leak_kg_s = 0.0  # a sealed spring cannot gain air: no negative leak
        self.mass_kg = 1e-9 if m_new < 1e-9 else m_new  # max(m_new, 1e-9)
        self.inflow_kg_s = w_in
        self.outflow_kg_s = w_out
        self._ln_p, self._ln_v, self._p_abs = ln_p, ln_v, p_abs
        self.temperature_k = p_abs * v / (self.mass_kg * p.gas_constant)
