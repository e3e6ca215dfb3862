"""The estimators the interlock predicates read: one :class:`Estimators` updated once per cycle
into one :class:`Derived` (mutated in place; the per-cycle update allocates nothing).

How each sensor and actuator is caught lying (``docs/SAFETY.md`` gives the bounds):

* **height reading** — bit-identical samples for ``sample_stuck_time`` from a reading whose
  configured noise dithers it across ADC counts (stuck); a change between two samples no
  vehicle can make (jump); the gas law (:mod:`~airspring_rt.safety.observer`) disagreeing
  with it (frozen, stuck but noisy, fast drift, forged); during lift-off, a spring that floats
  (the pressure stops rising as a constant volume would) while the reading stays on the stop.
* **pressure reading** — stuck (as above, above the ADC's floor); the force balance: with the
  vehicle airborne by its height reading the spring force p·A(h) must carry a vehicle inside
  the configured weight range, and cannot change much faster than the weight can.
* **force balance** — the spring force against the weight estimate says when a stop carries
  part of the load: a vehicle pressed upward while the reading says airborne is caught as an
  implausible weight change or an implausible weight.
* **valve** — the stem position against a model of the positioner following its command (lag
  and rate limit of the config, with the configured deadband, hysteresis and stiction as
  tolerance); the node's own fault bits.
* **bleed, isolation valve, exciter** — each feedback against its command.
* **CAN** — the port's cumulative integrity counters, differenced over a window.
* **loop** — late periods and stalls.

The height filters: a state-variable filter (2nd order, critically damped at 1 Hz) on both the
height and the spring force, so that the weight estimate W = F_f − m ÿ_f − λ_W ẏ_f is free of
the bounce (inertia compensated, linear) and attenuates an exciter above 5 Hz 25-fold; a
faster one (8 Hz) for the height rate; and two cascaded moving averages over one bounce period
at the reference weight for the oscillation's centre (the start set-point: entering control at
the top of a bounce must not aim at the top).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from airspring_rt.io import Measurements, Outputs
from airspring_rt.safety.observer import GasObserver
from airspring_rt.safety.params import SafetyParams

#: Lowest weight estimate that is plausible, as a fraction of the configured minimum.
WEIGHT_LOW_FRACTION = 0.8
#: Highest plausible, as a fraction of the configured maximum.
WEIGHT_HIGH_FRACTION = 1.15
#: How long the weight estimate must have been valid before it is "known".
WEIGHT_SETTLE_NS = 1_000_000_000
#: A height jump keeps its flag this many cycles (longer than the row's debounce).
JUMP_HOLD_CYCLES = 5
#: Damping ratio of the bounce band-pass (Q = 1/(2ζ) = 2).
BAND_ZETA = 0.25
#: Time constant of the envelope's growth-rate estimate.
ENVELOPE_RATE_TAU_S = 0.05


@dataclass(slots=True)
class Derived:
    """What the estimators derive each cycle; read by the predicates. Mutated in place."""

    t_ns: int = 0
    dt_ns: int = 0
    armed: bool = False
    controlling: bool = False
    lifting: bool = False
    exciter_requested: bool = False
    # height
    dh_m: float = 0.0
    height_error_m: float = 0.0  # measured − active command
    rate_m_s: float = 0.0
    slow_rate_m_s: float = 0.0  # height rate through the 1 Hz filter (drift of the mean)
    center_m: float = 0.0  # centre of the bounce (moving averages over one period)
    oscillation_m: float = 0.0  # the bounce alone: the height band-passed at ω_n
    amplitude_m: float = 0.0  # bounce envelope (peak-hold of the band-pass's amplitude)
    amplitude_rate_m_s: float = 0.0  # its growth
    envelope_m: float = 0.0  # |height − bounce| + amplitude + growth × horizon
    envelope_p_m: float = 0.0  # the same motion as the spring pressure sees it (sealed gas)
    omega_n_rad_s: float = 0.0  # eq. (9) at the measured pressure (schedules the band-pass)
    on_lower_stop: bool = False  # the reading says the vehicle rests on the lower stop
    on_upper_stop: bool = False
    airborne: bool = False  # armed and inside the exciter window since arming
    height_stuck_cycles: int = 0
    height_jumped: bool = False  # a jump in the last JUMP_HOLD_CYCLES cycles
    height_jump_m: float = 0.0
    height_jump_age: int = 1 << 30  # cycles since the last jump
    float_static_cycles: int = 0  # lift-off: the spring floats but the reading stays put
    # pressure
    pressure_stuck_cycles: int = 0
    switch_disagree_ns: int = -1  # since when the pressure switch and transducer disagree
    # gas law
    gas_ratio: float = 0.0  # short window
    gas_ratio_long: float = 0.0
    gas_residual_m: float = 0.0
    leak_m2_s: float = 0.0
    temperature_k: float = math.nan
    followable_n_s: float = math.inf  # drain rate the nozzle can follow now (appendix A)
    drain_rise_m: float = -math.inf  # where the announced drain takes the height (valve shut)
    # force balance and weight
    spring_force_n: float = 0.0
    weight_est_n: float = math.nan  # filtered force balance while airborne
    weight_rate_est_n_s: float = 0.0
    weight_known_n: float = math.nan  # last settled estimate, advanced by the announced rate
    weight_distrusted: bool = False  # a reading was found wrong: weight_known learns no more
    weight_rate_cmd_n_s: float = 0.0
    weight_valid_since_ns: int = -1
    weight_bad_since_ns: int = -1  # the estimate implausible (value or rate) since
    weight_warn_since_ns: int = -1
    # valve and feedbacks
    valve_model: float = 0.0  # where the positioner should have the stem now
    valve_deviation: float = 0.0
    valve_bad_since_ns: int = -1
    valve_open_since_ns: int = -1  # stem more open than the model by valve_open_tolerance
    bleed_bad_since_ns: int = -1
    isolation_bad_since_ns: int = -1
    exciter_bad_since_ns: int = -1
    flow_command_kg_s: float = 0.0
    # CAN integrity (per window)
    foreign_frames: int = 0
    alive_anomalies: int = 0
    node_rx_errors: int = 0
    # loop timing
    overruns: int = 0
    # context of the reactions
    weight_falling: bool = False
    pressure_excess: bool = False
    moving: bool = False
    pressure_unproven: bool = True  # the personnel rules treat the spring as above 20 psig
    # after the pressure channels were distrusted: a worst-case bound of the spring pressure
    # (gauge), from the relief valve's full-open pressure bled down by the nozzle law
    pressure_bound_pa: float = math.nan  # nan: the readings are not distrusted

    def since(self, t0_ns: int) -> int:
        """How long a condition that started at ``t0_ns`` (−1: not active) has held."""
        return -1 if t0_ns < 0 else self.t_ns - t0_ns


#: The largest ω·h one explicit filter step takes (its stability limit is 1 for the critically
#: damped low-pass, 2 for the band-pass); a longer period is split into sub-steps.
SVF_MAX_W_DT = 0.25
#: Past this many sub-steps (≈ 8 / ω of history lost) a filter restarts at its input instead.
SVF_MAX_SUBSTEPS = 32


def _substeps(w: float, dt: float) -> int:
    """Sub-steps for one explicit filter step of ``dt`` at ``w``: 1 in a normal cycle, more
    after a stall, 0 when the gap is so long (or ``w·dt`` not finite) that the filter must
    restart at its input."""
    wdt = w * dt
    if wdt <= SVF_MAX_W_DT:
        return 1
    if not wdt <= SVF_MAX_W_DT * SVF_MAX_SUBSTEPS:  # also NaN and infinity
        return 0
    return int(wdt / SVF_MAX_W_DT) + 1


class _Svf:
    """Critically damped 2nd-order low-pass as a state-variable filter: y, ẏ, ÿ consistent."""

    __slots__ = ("a", "w", "w2", "y", "yd", "ydd")

    def __init__(self, f_hz: float) -> None:
        self.w = 2.0 * math.pi * f_hz
        self.w2 = self.w * self.w
        self.y = math.nan
        self.yd = 0.0
        self.ydd = 0.0
        self.a = 0.0

    def reset(self, x: float) -> None:
        self.y, self.yd, self.ydd = x, 0.0, 0.0

    def step(self, x: float, dt: float) -> float:
        if math.isnan(self.y):
            self.reset(x)
            return x
        # semi-implicit Euler (stable for w·dt < 1); a longer period (a stalled loop, a
        # skipped cycle) is integrated in sub-steps, and one past any useful history restarts
        # the filter at the input: unstable steps would grow until float overflow
        n = _substeps(self.w, dt)
        if n == 0:
            self.reset(x)
            return x
        h = dt / n if n > 1 else dt
        for _ in range(n):
            self.ydd = self.w2 * (x - self.y) - 2.0 * self.w * self.yd
            self.yd += self.ydd * h
            self.y += self.yd * h
        return self.y


class _Ring:
    """Fixed-size ring of floats with a running sum."""

    __slots__ = ("buf", "full", "i", "n", "sum")

    def __init__(self, n: int) -> None:
        self.buf = [0.0] * n
        self.n = n
        self.i = 0
        self.sum = 0.0
        self.full = False

    def push(self, x: float) -> float:
        """Add ``x``; return the value it replaced (the one ``n`` samples ago)."""
        i = self.i
        old = self.buf[i]
        self.buf[i] = x
        self.sum += x - old
        self.i = (i + 1) % self.n
        if self.i == 0:
            self.full = True
        return old

    def mean(self) -> float:
        return self.sum / (self.n if self.full else max(self.i, 1))


#: The trips that say a pressure reading cannot be trusted: from then on the personnel rules
#: use the worst-case bound (:meth:`Estimators.distrust_pressure`) until it is below 20 psig.
PRESSURE_DISTRUST_TRIPS = frozenset(
    {"pressure_sensor", "pressure_switch", "gas_balance", "force_balance"}
)
#: The trips that say the force balance's inputs (a pressure or a height reading) are wrong: from
#: then on the weight is not learnt from them (:meth:`Estimators.distrust_weight`).
WEIGHT_DISTRUST_TRIPS = PRESSURE_DISTRUST_TRIPS | {"height_sensor"}
#: The nozzle flow the bound assumes, as a fraction of the configured K_N's (a margin for a
#: nozzle that is partly blocked or a K_N measured high).
BOUND_NOZZLE_FRACTION = 0.8


class Estimators:
    """Keeps :class:`Derived` up to date. Not thread-safe; one cycle calls it."""

    def __init__(self, p: SafetyParams) -> None:
        self.p = p
        self.d = Derived()
        self.gas = GasObserver(p)
        self._fast = _Svf(8.0)
        self._slow = _Svf(1.0)
        self._force = _Svf(1.0)
        self._center1 = _Ring(p.bounce_cycles)
        self._center2 = _Ring(p.bounce_cycles)
        self._bp = _Svf(p.omega_ref_rad_s / (2.0 * math.pi))
        self.d.omega_n_rad_s = p.omega_ref_rad_s
        self._weight_hist = _Ring(max(2, round(p.per_s)))
        self._weight_hist_n = 0
        self._int_foreign = [0] * p.integrity_window_cycles
        self._int_alive = [0] * p.integrity_window_cycles
        self._int_node = [0] * p.integrity_window_cycles
        self._int_i = 0
        self._int_seeded = False
        self._over = bytearray(p.overrun_window)
        self._over_i = 0
        self._last_v = math.nan
        self._last_p = math.nan
        self._last_dh = math.nan
        self._amp_prev = 0.0
        self._env = 0.0
        # the motion as the pressure sees it: a view of the bounce a stuck height cannot hide
        self._p_fast = _Svf(8.0)
        self._p_center1 = _Ring(p.bounce_cycles)
        self._p_center2 = _Ring(p.bounce_cycles)
        self._env_p = 0.0
        self._env_p_prev = 0.0
        self._env_p_rate = 0.0
        self._w_filt = math.nan
        self._was_armed = False
        self._valve_fresh = False
        self._io_fresh = False
        # per-cycle constants of update()'s loop timing, integrity and lift-off checks
        self._overrun_ns = p.overrun_factor * p.period_ns
        self._over_n = p.overrun_window
        self._int_n = len(self._int_foreign)
        self._float_floor = (
            4.0 * p.gamma * p.volume_slope_m2 * p.gas_floor_m / p.volume_design_m3
        )  # the lift-off check's floor
        # per-cycle constants of the parts (the same expressions as where they were)
        self._w_pressure_min_pa = 0.05 * p.weight_min_n / p.area_m2  # _pressure
        self._omega_cap = 4.0 * p.omega_ref_rad_s
        self._p_stuck_floor = 2.0 * (p.pressure_max_pa / 65536.0)
        self._weight_lo = WEIGHT_LOW_FRACTION * p.weight_min_n  # _weight
        self._weight_hi = WEIGHT_HIGH_FRACTION * p.weight_max_n
        self._falling_cmd = -0.1 * p.max_drain_rate_n_s  # the context
        self._excess_band_n = p.pressure_switch_band_pa * p.area_m2
        self._drain_p_floor = p.drain_floor_n / p.area_m2 + p.atmospheric_pressure_abs_pa
        self._cool_exp = (p.gamma - 1.0) / p.gamma  # _bleed_capacity
        self._residual_k = p.gamma * p.volume_slope_m2  # GasObserver.residual_height_m
        self._leak_p_min = p.atmospheric_pressure_abs_pa * 1.05  # .leak_coefficient_m2_s
        # per-period constants (recomputed when the period changes): _set_dt
        self._dt = math.nan
        self._decay = 1.0  # exp(−dt / 1 s), the envelopes' peak-hold decay
        self._env_a = 1.0  # min(1, dt / ENVELOPE_RATE_TAU_S)
        self._weight_a = 1.0  # min(1, dt / 0.5 s)
        self._valve_gain = 1.0  # 1 − exp(−dt / τ_valve)
        self._k_follow = (
            p.nozzle_coefficient_m2_s * p.area_m2 * p.gamma * p.gas_constant
            / (p.volume_design_m3 * p.gravity_m_s2)
        )  # fmt: skip

    # -- life cycle ---------------------------------------------------------------------------

    def disarmed(self) -> None:
        """The loop stopped controlling (disarm, trip): what was learnt while armed goes."""
        d = self.d
        d.airborne = False
        d.float_static_cycles = 0

    def center_m(self) -> float:
        """The bounce's centre (for a start set-point that does not ride the bounce)."""
        return self.d.center_m

    # -- the update ---------------------------------------------------------------------------

    def _set_dt(self, dt: float) -> None:
        """The constants of a period of ``dt`` s (the same expressions as where they are used)."""
        self._dt = dt
        self._decay = math.exp(-dt / 1.0)
        a = dt / ENVELOPE_RATE_TAU_S
        self._env_a = a if a < 1.0 else 1.0
        a = dt / 0.5
        self._weight_a = a if a < 1.0 else 1.0
        self._valve_gain = 1.0 - math.exp(-dt / self.p.valve_tau_s)

    def update(
        self,
        m: Measurements,
        dt_ns: int,
        armed: bool,
        controlling: bool,
        lifting: bool,
        exciter_requested: bool,
        last: Outputs,
        height_command_m: float,
        flow_command_kg_s: float,
        weight_rate_cmd_n_s: float,
    ) -> Derived:
        """One cycle (the arguments positional in the cycle's call: cheaper than keywords)."""
        p, d = self.p, self.d
        now = m.t_ns
        d.t_ns = now
        d.dt_ns = dt_ns
        dt = (1 if dt_ns < 1 else dt_ns) * 1e-9  # max(dt_ns, 1)
        if dt != self._dt:
            self._set_dt(dt)
        d.armed = armed
        d.controlling = controlling
        d.lifting = lifting
        d.exciter_requested = exciter_requested
        d.flow_command_kg_s = flow_command_kg_s
        d.weight_rate_cmd_n_s = weight_rate_cmd_n_s
        if armed and not self._was_armed:
            d.airborne = False
        if not armed:
            self.disarmed()
        self._was_armed = armed
        # loop timing: late periods over the window; CAN integrity (_integrity, inlined once
        # seeded)
        over = 1 if dt_ns > self._overrun_ns else 0
        ring = self._over
        i = self._over_i
        d.overruns += over - ring[i]
        ring[i] = over
        self._over_i = (i + 1) % self._over_n
        if not self._int_seeded:
            self._integrity(m)
        else:
            i = self._int_i
            ff, fa, fn = m.foreign_frames, m.alive_anomalies, m.node_rx_errors
            rf, ra, rn = self._int_foreign, self._int_alive, self._int_node
            d.foreign_frames = ff - rf[i]
            d.alive_anomalies = fa - ra[i]
            d.node_rx_errors = fn - rn[i]
            rf[i] = ff
            ra[i] = fa
            rn[i] = fn
            self._int_i = (i + 1) % self._int_n
        h_ok = m.height_valid and p.height_v_min <= m.height_v <= p.height_v_max
        p_ok = m.pressure_valid and p.pressure_min_pa <= m.spring_pressure_gauge_pa <= (
            p.pressure_max_pa
        )
        self._height(m, dt, h_ok, armed, height_command_m)
        pg = m.spring_pressure_gauge_pa
        stale = p.stale_ns
        fresh = (
            m.height_age_ns <= stale  # (max of the three ages ≤ stale_ns)
            and m.valve_age_ns <= stale
            and m.io_age_ns <= stale
            and m.adc_node_ok
            and m.valve_node_ok
            and m.io_node_ok
        )
        self._valve_fresh = m.valve_age_ns <= p.stale_ns and m.valve_node_ok
        self._io_fresh = m.io_age_ns <= p.stale_ns and m.io_node_ok
        if h_ok and p_ok and fresh:
            still = (
                not lifting
                and abs(d.weight_rate_est_n_s - weight_rate_cmd_n_s) <= 0.5 * p.weight_rate_warn_n_s
            )
            self.gas.update(
                pg, d.dh_m, m.valve_position, m.supply_pressure_gauge_pa,
                not m.bleed_closed, m.supply_isolation_open, dt, still,
            )  # fmt: skip
        else:
            self.gas.reset()
        g = self.gas
        # (GasObserver.ratio and ratio_long inlined)
        d.gas_ratio = abs(g.residual) / g.tolerance if g.ready else 0.0
        d.gas_ratio_long = 0.0 if g._count <= g._nl else abs(g.residual_long) / g.tolerance_long
        if g.ready:  # g.residual_height_m(d.dh_m), inlined
            vol = p.volume_design_m3 + p.volume_slope_m2 * d.dh_m
            vol = 1e-9 if vol < 1e-9 else vol  # p.volume_m3_at
            d.gas_residual_m = -g.residual * vol / self._residual_k
        else:
            d.gas_residual_m = 0.0
        # g.leak_coefficient_m2_s(), inlined
        p_abs = g._p_abs
        if not p_abs > self._leak_p_min:
            d.leak_m2_s = 0.0
        else:
            per = p.bleed_flow_kg_s(p_abs) / p.nozzle_coefficient_m2_s
            d.leak_m2_s = g.leak_kg_s / per if per > 0 else 0.0
        d.temperature_k = g.temperature_k
        # the pressure reading: ω_n, stuck, the switch (_pressure, inlined)
        if p_ok and pg > self._w_pressure_min_pa:
            # eq. (9): ω_n² = g (γ A p / H + l p_g) / (A p_g)
            w2 = (
                p.gravity_m_s2
                * (
                    p.gamma * p.area_m2 * (pg + p.atmospheric_pressure_abs_pa) / p.design_height_m
                    + p.area_slope_m * pg
                )
                / (p.area_m2 * pg)
            )
            w_n = math.sqrt(w2)
            cap = self._omega_cap
            d.omega_n_rad_s = cap if cap < w_n else w_n  # min(w_n, cap)
        floor = self._p_stuck_floor
        if p.pressure_dithers and pg == self._last_p and pg > floor and m.pressure_valid:
            d.pressure_stuck_cycles += 1
        else:
            d.pressure_stuck_cycles = 0
        self._last_p = pg
        # the independent switch against the transducer (band around the switch point)
        band = p.pressure_switch_band_pa
        disagree = (
            p_ok
            and self._io_fresh
            and (
                (m.pressure_switch_high and pg < p.personnel_pressure_pa - band)
                or (not m.pressure_switch_high and pg > p.personnel_pressure_pa + band)
            )
        )
        if not disagree:
            d.switch_disagree_ns = -1
        elif d.switch_disagree_ns < 0:
            d.switch_disagree_ns = d.t_ns
        if not math.isnan(d.pressure_bound_pa):
            self._bleed_bound(m, dt)
        # the vehicle's motion about its slow centre as the spring pressure sees it: over a
        # bounce the spring is nearly sealed and adiabatic, Δp = −γ p ΔV/V with V = A H, so
        # Δh ≈ −H Δp / (γ p_abs). In quadrature with its rate and with the envelope's growth
        # term, as the height's envelope: a diverse view for the exciter window, which a stuck
        # or frozen height reading cannot blind (a resonant drive on a light vehicle reaches
        # the stop within a quarter period)
        if p_ok:
            # (_Svf.step, _Ring.push/mean inlined, and max/min/exp as in _height: the same values)
            f = self._p_fast
            fy = f.y
            if math.isnan(fy):
                f.reset(pg)
            else:
                fw = f.w
                if fw * dt <= SVF_MAX_W_DT:  # _substeps(w, dt) == 1, the normal cycle
                    f.ydd = ydd = f.w2 * (pg - fy) - 2.0 * fw * f.yd
                    f.yd = fyd = f.yd + ydd * dt
                    f.y = fy + fyd * dt
                else:
                    f.step(pg, dt)
            r = self._p_center1
            i = r.i
            buf = r.buf
            old = buf[i]
            buf[i] = pg
            r.sum += pg - old
            r.i = i = (i + 1) % r.n
            if i == 0:
                r.full = True
            c1 = r.sum / (r.n if r.full else (i if i > 1 else 1))  # max(i, 1)
            r = self._p_center2
            i = r.i
            buf = r.buf
            old = buf[i]
            buf[i] = c1
            r.sum += c1 - old
            r.i = i = (i + 1) % r.n
            if i == 0:
                r.full = True
            pc = r.sum / (r.n if r.full else (i if i > 1 else 1))
            k = p.design_height_m / (p.gamma * (pc + p.atmospheric_pressure_abs_pa))
            x = -k * (pg - pc)
            rate = -k * f.yd
            w = d.omega_n_rad_s
            raw = math.sqrt(x * x + (rate / w) ** 2)
            held = self._env_p * self._decay  # exp(−dt / 1 s)
            env = held if held > raw else raw  # max(raw, held)
            self._env_p = env
            a = self._env_a  # min(1, dt / ENVELOPE_RATE_TAU_S)
            er = self._env_p_rate
            self._env_p_rate = er = er + a * ((env - self._env_p_prev) / dt - er)
            self._env_p_prev = env
            er = 0.0 if er < 0.0 else er  # max(er, 0.0)
            d.envelope_p_m = env + er * p.envelope_horizon_s
        # lift-off: on the lower stop (by the reading) the volume is constant, so the pressure
        # must rise as the inflow predicts. Rising at less than half that rate, the volume
        # grows: the vehicle floats and the reading must leave the stop
        floating = (
            lifting
            and d.on_lower_stop
            and g.ready
            and g.net_prediction > self._float_floor
            and g.measured_change < 0.5 * g.net_prediction
        )
        d.float_static_cycles = d.float_static_cycles + 1 if floating else 0
        self._weight(m, dt, h_ok, p_ok)
        # each actuator's feedback against what it was commanded (last cycle's outputs)
        now = d.t_ns
        # the positioner: lag and rate limit toward the command (0 when disabled)
        u = last.valve_opening if last.valve_enable else 0.0
        x = d.valve_model
        step = (u - x) * self._valve_gain
        lim = p.valve_rate_per_s * dt
        lo = -lim
        step = lo if lo > step else step  # min(max(step, −lim), lim)
        x += lim if lim < step else step
        d.valve_model = x
        dev = m.valve_position - x
        d.valve_deviation = dev
        # a silent node's last values are not a disagreement (node_lost says what happened)
        if not self._valve_fresh or abs(dev) <= p.valve_tolerance + p.valve_band:
            d.valve_bad_since_ns = -1
        elif d.valve_bad_since_ns < 0:
            d.valve_bad_since_ns = now
        # a stem well *more open* than the model (stuck or driven open) pumps air at full
        # valve capacity: a light vehicle crosses the travel limit in ~0.2 s, so it is named
        # after valve_open_time, not valve_time
        if not self._valve_fresh or dev <= p.valve_open_tolerance + p.valve_band:
            d.valve_open_since_ns = -1
        elif d.valve_open_since_ns < 0:
            d.valve_open_since_ns = now
        io = self._io_fresh
        if not io or m.bleed_closed == last.bleed_energised:
            d.bleed_bad_since_ns = -1
        elif d.bleed_bad_since_ns < 0:
            d.bleed_bad_since_ns = now
        if not io or m.supply_isolation_open == last.supply_isolation_open:
            d.isolation_bad_since_ns = -1
        elif d.isolation_bad_since_ns < 0:
            d.isolation_bad_since_ns = now
        if not io or m.exciter_on == last.exciter_enable:
            d.exciter_bad_since_ns = -1
        elif d.exciter_bad_since_ns < 0:
            d.exciter_bad_since_ns = now
        # the context of the reactions
        w = d.weight_known_n
        d.weight_falling = d.weight_rate_cmd_n_s < self._falling_cmd or (
            not math.isnan(d.weight_est_n) and d.weight_rate_est_n_s < -p.weight_rate_warn_n_s
        )
        d.pressure_excess = (
            p_ok and not math.isnan(w) and d.spring_force_n > 1.05 * w + self._excess_band_n
        )
        # a bounce worth damping before the vehicle lands (hysteresis: on 0.03 in, off 0.015)
        d.moving = d.amplitude_m > (0.015 if d.moving else 0.03) * 0.0254
        stuck = d.pressure_stuck_cycles >= p.stuck_cycles
        d.pressure_unproven = (
            not p_ok
            or stuck
            or d.weight_bad_since_ns >= 0
            or (d.switch_disagree_ns >= 0 and d.since(d.switch_disagree_ns) >= p.feedback_time_ns)
            or d.pressure_bound_pa > p.personnel_pressure_pa  # False while nan
        )
        self._bleed_capacity(pg)
        return d

    # -- distrusted pressure -------------------------------------------------------------------

    def distrust_pressure(self) -> None:
        """A trip said the pressure readings cannot be trusted (:data:`PRESSURE_DISTRUST_TRIPS`).

        From now on the personnel rules do not take the transducer's or the switch's word that
        the spring is below 20 psig: they take a bound, which starts at the relief valve's
        full-open pressure (no more can be in the spring) and falls only by what the nozzle can
        bleed — while the bleed reads open and the supply is shut off — isothermally at the
        configured temperature (slower than the real, cooling expansion), at
        :data:`BOUND_NOZZLE_FRACTION` of K_N, in the largest volume the stops allow. The
        transducer stuck at 0 psig with the switch stuck low (two faults) still cannot open
        the zone while the spring may hold people's danger. :meth:`reset` forgets the bound
        once it is below the personnel pressure."""
        p, d = self.p, self.d
        top = p.relief_setpoint_pa + p.relief_full_open_pa
        d.pressure_bound_pa = (
            top if math.isnan(d.pressure_bound_pa) else max(top, d.pressure_bound_pa)
        )
        d.pressure_unproven = True

    def distrust_weight(self) -> None:
        """A trip said a reading the force balance uses is wrong (:data:`WEIGHT_DISTRUST_TRIPS`):
        the known weight stops learning from the force balance (it still follows the announced
        rate) until the operator's reset. Seed 21320 of the random benchmark: a pressure
        reading drifting up 13,280 Pa/s tripped gas_balance 0.48 s in, but the estimate kept
        following the reading while the vented vehicle sank for 5 s, to 12,400 lb for an
        8,000 lb vehicle; the next lift-off filled for that weight, past the float point."""
        self.d.weight_distrusted = True

    def reset(self) -> None:
        """The operator's reset: the bound is forgotten once it proves the spring below the
        personnel pressure (never while it could still be above); the weight learns again
        (the trips that distrusted its readings are cleared, or the reset is refused)."""
        d = self.d
        d.weight_distrusted = False
        if not math.isnan(d.pressure_bound_pa) and d.pressure_bound_pa <= (
            self.p.personnel_pressure_pa
        ):
            d.pressure_bound_pa = math.nan

    def _bleed_bound(self, m: Measurements, dt: float) -> None:
        p, d = self.p, self.d
        top = p.relief_setpoint_pa + p.relief_full_open_pa
        # air comes in only through the isolation valve and the supply valve in series: one
        # of them reading shut (fresh, from its own node) is enough; NaN reads open
        valve_open = not self._valve_fresh or not (m.valve_position <= 0.02)
        isolation_open = not self._io_fresh or m.supply_isolation_open
        if (valve_open and isolation_open) or m.bleed_closed or not self._io_fresh:
            d.pressure_bound_pa = top  # air may be coming in, or none going out
            return
        p_abs = d.pressure_bound_pa + p.atmospheric_pressure_abs_pa
        v_max = p.volume_design_m3 + abs(p.volume_slope_m2) * p.stop_travel_m
        dp = BOUND_NOZZLE_FRACTION * p.bleed_flow_kg_s(p_abs) * p.rt_cfg_m2_s2 / v_max * dt
        b = d.pressure_bound_pa - dp
        d.pressure_bound_pa = 0.0 if b < 0.0 else b

    # -- parts --------------------------------------------------------------------------------

    def _integrity(self, m: Measurements) -> None:
        d = self.d
        i = self._int_i
        if not self._int_seeded:
            for k in range(len(self._int_foreign)):
                self._int_foreign[k] = m.foreign_frames
                self._int_alive[k] = m.alive_anomalies
                self._int_node[k] = m.node_rx_errors
            self._int_seeded = True
        d.foreign_frames = m.foreign_frames - self._int_foreign[i]
        # unexplained breaks only: the driver forgives a skip after a frame of the same ID lost
        # to a bad CRC or length, and nothing else (a rejected frame on another ID, or the
        # repeated frame itself, must not cancel an anomaly: a forger tracking the real
        # node's counter + 1 would otherwise net zero)
        d.alive_anomalies = m.alive_anomalies - self._int_alive[i]
        d.node_rx_errors = m.node_rx_errors - self._int_node[i]
        self._int_foreign[i] = m.foreign_frames
        self._int_alive[i] = m.alive_anomalies
        self._int_node[i] = m.node_rx_errors
        self._int_i = (i + 1) % len(self._int_foreign)

    def _height(
        self, m: Measurements, dt: float, h_ok: bool, armed: bool, command_m: float
    ) -> None:
        p, d = self.p, self.d
        v = m.height_v
        dh = (v - p.voltage_at_design_height_v) / p.gain_v_per_m  # p.dh_m(v)
        d.dh_m = dh
        d.height_error_m = dh - command_m
        lim = p.stop_travel_m - p.on_stop_margin_m
        d.on_lower_stop = dh < -lim
        d.on_upper_stop = dh > lim
        # stuck: bit-identical samples from a reading that should dither
        if p.height_dithers and v == self._last_v and m.height_valid:
            d.height_stuck_cycles += 1
        else:
            d.height_stuck_cycles = 0
        # jump: a change no vehicle makes in one period
        last = self._last_dh
        d.height_jump_age += 1
        if h_ok and not math.isnan(last):
            step = abs(dh - last)
            if step > p.height_jump_m:
                d.height_jump_age = 0
                d.height_jump_m = dh - last
        d.height_jumped = d.height_jump_age < JUMP_HOLD_CYCLES
        self._last_v = v
        self._last_dh = dh if h_ok else math.nan
        if not h_ok:
            return
        # (_Svf.step, _Ring.push and _Ring.mean inlined: the same operations in the same order)
        f = self._fast
        fy = f.y
        if math.isnan(fy):
            f.reset(dh)
        else:
            fw = f.w
            if fw * dt <= SVF_MAX_W_DT:  # _substeps(w, dt) == 1, the normal cycle
                f.ydd = ydd = f.w2 * (dh - fy) - 2.0 * fw * f.yd
                f.yd = fyd = f.yd + ydd * dt
                f.y = fy + fyd * dt
            else:
                f.step(dh, dt)
        d.rate_m_s = f.yd
        # the bounce's centre (start set-points): two cascaded moving averages over one
        # period at the reference weight (≈ triangular window; −35 dB there ±15 %)
        r = self._center1
        i = r.i
        buf = r.buf
        old = buf[i]
        buf[i] = dh
        r.sum += dh - old
        r.i = i = (i + 1) % r.n
        if i == 0:
            r.full = True
        c1 = r.sum / (r.n if r.full else (i if i > 1 else 1))  # max(i, 1)
        r = self._center2
        i = r.i
        buf = r.buf
        old = buf[i]
        buf[i] = c1
        r.sum += c1 - old
        r.i = i = (i + 1) % r.n
        if i == 0:
            r.full = True
        center = r.sum / (r.n if r.full else (i if i > 1 else 1))
        d.center_m = center
        # the bounce itself: a band-pass (Q = 2) at ω_n of eq. (9) for the measured pressure.
        # The loop's own moves (steps, lift-off, drains: ≤ 0.3 Hz) pass at under a tenth, the
        # exciter (≥ 5 Hz) at under a fifth; at ω_n the output is the oscillation in phase.
        w = d.omega_n_rad_s
        bp = self._bp
        w2 = w * w
        bp.w, bp.w2 = w, w2
        if math.isnan(bp.y):
            bp.reset(dh)
        zeta = BAND_ZETA
        if w * dt <= SVF_MAX_W_DT:  # _substeps(w, dt) == 1, the normal cycle
            bp.ydd = ydd = w2 * (dh - bp.y) - 2.0 * zeta * w * bp.yd
            bp.yd = yd = bp.yd + ydd * dt
            bp.y += yd * dt
        else:
            n = _substeps(w, dt)  # a stalled loop: sub-steps, or a restart (see _Svf.step)
            if n == 0:
                bp.reset(dh)
            h = dt / n if n > 1 else dt
            for _ in range(n):
                bp.ydd = bp.w2 * (dh - bp.y) - 2.0 * zeta * w * bp.yd
                bp.yd += bp.ydd * h
                bp.y += bp.yd * h
            ydd = bp.ydd
            yd = bp.yd
        osc = 2.0 * zeta * yd / w
        d.oscillation_m = osc
        amp = math.hypot(osc, 2.0 * zeta * ydd / w2)
        decay = self._decay
        # (max(a, b) as b if b > a else a below: the same value, NaN included)
        held = d.amplitude_m * decay
        d.amplitude_m = held if held > amp else amp
        # the envelope the exciter window watches must not wait for the band-pass to ring up
        # (a resonant drive on 8,000 lb reaches 0.25 in within a quarter period): the motion
        # about the slow centre in quadrature, (h − c)² + (ḣ/ω)², from the fast filters
        x = dh - center
        raw = math.sqrt(x * x + (f.yd / w) ** 2)
        held = self._env * decay
        env = held if held > raw else raw
        self._env = env
        a = self._env_a
        ar = d.amplitude_rate_m_s
        d.amplitude_rate_m_s = growth = ar + a * ((env - self._amp_prev) / dt - ar)
        self._amp_prev = env
        growth = 0.0 if growth < 0.0 else growth
        d.envelope_m = abs(center) + env + growth * p.envelope_horizon_s
        if armed and not d.airborne and abs(dh) < p.exciter_window_m:
            d.airborne = True

    def _weight(self, m: Measurements, dt: float, h_ok: bool, p_ok: bool) -> None:
        p, d = self.p, self.d
        dh = d.dh_m
        a = p.area_m2 - p.area_slope_m * dh  # p.area_m2_at(dh), inlined
        f = m.spring_pressure_gauge_pa * (1e-9 if a < 1e-9 else a)
        d.spring_force_n = f
        now = d.t_ns
        inside = h_ok and p_ok and not (d.on_lower_stop or d.on_upper_stop)
        if not inside:
            self._slow.y = math.nan
            self._force.y = math.nan
            self._w_filt = math.nan
            d.weight_valid_since_ns = -1
            d.weight_est_n = math.nan
            d.weight_rate_est_n_s = 0.0
            d.weight_bad_since_ns = -1
            d.weight_warn_since_ns = -1
            self._weight_hist_n = 0
            if not math.isnan(d.weight_known_n):
                d.weight_known_n += d.weight_rate_cmd_n_s * dt
            return
        # (_Svf.step inlined for the normal cycle: the same operations in the same order)
        s = self._slow
        sy = s.y
        if math.isnan(sy):
            s.reset(dh)
        else:
            sw = s.w
            if sw * dt <= SVF_MAX_W_DT:  # _substeps(w, dt) == 1
                s.ydd = ydd = s.w2 * (dh - sy) - 2.0 * sw * s.yd
                s.yd = syd = s.yd + ydd * dt
                s.y = sy + syd * dt
            else:
                s.step(dh, dt)
        syd = s.yd
        d.slow_rate_m_s = syd
        fl = self._force
        fy = fl.y
        if math.isnan(fy):
            fl.reset(f)
            ff = f
        else:
            fw = fl.w
            if fw * dt <= SVF_MAX_W_DT:
                fl.ydd = ydd = fl.w2 * (f - fy) - 2.0 * fw * fl.yd
                fl.yd = fyd = fl.yd + ydd * dt
                fl.y = ff = fy + fyd * dt
            else:
                ff = fl.step(f, dt)
        mass = (d.weight_known_n if d.weight_known_n > 0 else f) / p.gravity_m_s2
        w_inst = ff - mass * s.ydd - p.sidewall_damping_n_s_per_m * syd
        if math.isnan(self._w_filt):
            self._w_filt = w_inst
            d.weight_valid_since_ns = now
        a = self._weight_a
        self._w_filt += a * (w_inst - self._w_filt)
        d.weight_est_n = self._w_filt
        old = self._weight_hist.push(self._w_filt)
        self._weight_hist_n += 1
        n = self._weight_hist.n
        if self._weight_hist_n > n:
            d.weight_rate_est_n_s = (self._w_filt - old) * p.per_s / n
        settled = now - d.weight_valid_since_ns >= WEIGHT_SETTLE_NS
        if settled and not d.weight_distrusted:
            d.weight_known_n = self._w_filt
        elif not math.isnan(d.weight_known_n):
            d.weight_known_n += d.weight_rate_cmd_n_s * dt
        # plausibility: the vehicle this spring carries, and how fast it may change
        rate_err = abs(d.weight_rate_est_n_s - d.weight_rate_cmd_n_s)
        bad = settled and (
            not self._weight_lo <= self._w_filt <= self._weight_hi
            or (rate_err > p.weight_rate_implausible_n_s and not d.exciter_requested)
        )
        if not bad:
            d.weight_bad_since_ns = -1
        elif d.weight_bad_since_ns < 0:
            d.weight_bad_since_ns = now
        warn = settled and self._weight_hist_n > n and rate_err > p.weight_rate_warn_n_s
        if not warn:
            d.weight_warn_since_ns = -1
        elif d.weight_warn_since_ns < 0:
            d.weight_warn_since_ns = now

    def _bleed_capacity(self, pg: float) -> None:
        """Appendix A, inverse, at the observer's gas temperature: the drain rate the bleed
        follows now, and where the announced drain would take the vehicle with the valve shut
        before it reaches the lightest weight a drain goes to (``drain_weight_min_fraction``).

        With the valve shut the spring loses air only through the nozzle; a weight falling
        faster than the nozzle follows lifts the vehicle by the excess over k_l (the constant-
        flow spring, B9). The nozzle follows K_N A γ R T p / (V g) (A1 solved for the rate),
        which falls with the pressure *and* with the temperature, since the expanding air cools
        (eq. 4, isentropic): at the drain's end it follows ∝ p^(1 + (γ−1)/γ). The excursion
        predicted is dh + (rate − mean followable) × time left / k_l(middle)."""
        p, d = self.p, self.d
        t = d.temperature_k if d.temperature_k > 0 else p.rt_cfg_m2_s2 / p.gas_constant
        p_abs = pg + p.atmospheric_pressure_abs_pa
        k_follow = self._k_follow
        d.followable_n_s = k_follow * t * p_abs
        rate = -d.weight_rate_cmd_n_s
        w = d.weight_known_n
        if rate <= 0.0 or math.isnan(w) or w <= p.drain_floor_n or p_abs <= 0.0:
            d.drain_rise_m = -math.inf  # no drain announced: nothing to predict
            return
        p_floor = self._drain_p_floor
        cool = (p_floor / p_abs) ** self._cool_exp
        f_floor = k_follow * t * cool * p_floor
        excess = rate - 0.5 * (d.followable_n_s + f_floor)
        excess = excess if excess > 0.0 else 0.0  # max(0.0, excess)
        t_left = (w - p.drain_floor_n) / rate
        t_left = 120.0 if t_left > 120.0 else t_left  # min(t_left, 120.0)
        k_l = 0.5 * (w + p.drain_floor_n) / p.area_m2
        k_l = p.area_slope_m * (1.0 if k_l < 1.0 else k_l)  # max(k_l, 1.0)
        d.drain_rise_m = d.dh_m + excess * t_left / k_l
