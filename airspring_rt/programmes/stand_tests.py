"""The paper's TESTS section as programmes (Dixon & Pearson 1966, figures 7-10).

Each records what its fit needs (:mod:`airspring_rt.programmes.fits`); none fits anything
itself, so a programme is cheap enough to run inside the loop's process.

* :class:`EffectiveArea` (figure 7): spring pressure at h = H under type 1 height control at
  each vehicle weight the operator loads and enters; p_g = W/A_H + offset.
* :class:`AreaSlope` (figure 8): spring pressure over a height sweep about H at one weight,
  inside the exciter window; W/p_g = A_H − l Δh.
* :class:`SealedBounce` (figure 9): a small set-point move, and the spring sealed (valve and
  bleed closed: mode ``sealed``) as the vehicle passes H at speed; the free decay about H gives
  the damped frequency, the decay rate and so λ_W, against eq. (9).
* :class:`BleedNozzle`: from a stated height above H, the supply shut (mode ``standby``: valve
  closed, isolation closed, bleed open) while the vehicle sinks through H to a stated height
  below; the air mass from p and h (isentropic) against ∫p dt gives K_N.
* :class:`ValveGain`: the steady balancing opening at H (the paper's w_c = K_N p̄/g, appendix B)
  gives the valve's capacity relative to K_N; small set-point steps give the positioner's lag
  from the commanded and measured stem positions.
* :class:`StepResponse` (figure 10): a 0.1 in step of the set-point in type 0 or type 1.
* :class:`SquareStep` (figure 10, ``airspringctl step --square``): a square wave of the
  set-point about where it was, its edges timed on the reports' clock ``t_ns``.

Open-loop valve openings are not used: every test runs under the stand's own controller
or with the spring sealed or venting, so no programme can command more air than the loop
could, and each ends back in the mode it started from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from airspring_rt.commands import Command, CommandKind, Mode
from airspring_rt.config import IN_M, LB_N, StandConfig
from airspring_rt.programmes.base import Programme, Script, Step
from airspring_rt.supervisor import State

__all__ = [
    "AreaSlope",
    "BleedNozzle",
    "EffectiveArea",
    "EffectiveAreaDrain",
    "SealedBounce",
    "SquareStep",
    "StepResponse",
    "ValveGain",
]


#: The area test's heights about H (figure 8), inside the ±0.25 in exciter window.
SWEEP_M = (-0.2 * IN_M, -0.1 * IN_M, 0.0, 0.1 * IN_M, 0.2 * IN_M)


class EffectiveArea(Programme):
    """Figure 7: p_g at h = H against the weights ``weights_n`` (each asked of the operator)."""

    name = "effective_area"
    title = "Effective area A_H (figure 7)"

    def __init__(
        self,
        cfg: StandConfig,
        weights_n: Sequence[float],
        settle_s: float = 8.0,
        average_s: float = 4.0,
    ) -> None:
        super().__init__(cfg)
        self.weights_n = tuple(float(w) for w in weights_n)
        self.settle_s = settle_s
        self.average_s = average_s

    def check_inputs(self) -> list[str]:
        v = self.cfg.vehicle
        why = []
        if len(self.weights_n) < 3:
            why.append("at least 3 weights are needed for a fit with an uncertainty")
        for w in self.weights_n:
            if not v.weight_min_n <= w <= v.weight_max_n:
                why.append(
                    f"weight {w / LB_N:.0f} lb outside {v.weight_min_n / LB_N:.0f}.."
                    f"{v.weight_max_n / LB_N:.0f} lb"
                )
        return why

    def script(self) -> Script:
        yield self.set_mode(Mode.TYPE1) + self.set_height(0.0)
        n = len(self.weights_n)
        for i, w_plan in enumerate(self.weights_n):
            self.phase = f"weight {i + 1}/{n}: load {w_plan / LB_N:.0f} lb"
            w = yield from self.ask(
                f"load the vehicle to {w_plan / LB_N:.0f} lb and enter the weight"
            )
            self.phase = f"weight {i + 1}/{n}: settling at {w / LB_N:.0f} lb"
            yield from self.wait(self.settle_s)
            self.phase = f"weight {i + 1}/{n}: recording"
            yield from self.record("point", self.average_s, weight_n=w)
            self.progress = (i + 1) / n


class EffectiveAreaDrain(Programme):
    """Figure 7 from a drain whose rate is known: the operator starts a drain of ``rate_n_s``
    (negative) and enters the weight at its start; the programme announces the rate (the
    feed-forward holds h at H) and records ``duration_s`` of p_g against
    W(t) = W_0 + rate·(t − t_0); then asks the operator to stop it and enter the weight."""

    name = "effective_area_drain"
    title = "Effective area A_H from a drain (figure 7)"

    def __init__(
        self, cfg: StandConfig, rate_n_s: float, duration_s: float, settle_s: float = 3.0
    ) -> None:
        super().__init__(cfg)
        self.rate_n_s = rate_n_s
        self.duration_s = duration_s
        self.settle_s = settle_s

    def check_inputs(self) -> list[str]:
        cap = self.cfg.safety.max_weight_rate_factor * self.cfg.vehicle.max_drain_rate_n_s
        why = []
        if not (self.rate_n_s < 0.0 and abs(self.rate_n_s) <= cap):
            why.append(f"the drain rate must be negative and within {cap / LB_N:.0f} lb/s")
        if not 2.0 <= self.duration_s <= 600.0:
            why.append("the drain must last 2 .. 600 s")
        return why

    def script(self) -> Script:
        yield self.set_mode(Mode.TYPE1) + self.set_height(0.0)
        yield from self.wait(self.settle_s)
        rate_lb = -self.rate_n_s / LB_N
        self.phase = "waiting for the drain"
        w0 = yield from self.ask(
            f"start the drain at {rate_lb:.0f} lb/s and enter the weight at its start"
        )
        t0 = self.t_s
        v = self.cfg.vehicle
        if w0 + self.rate_n_s * self.duration_s < v.weight_min_n:
            self._pending_abort = "the drain would take the vehicle below vehicle.weight_min"
        yield [self.command(CommandKind.WEIGHT_RATE, self.rate_n_s)]
        self.phase = "drain: recording"
        yield from self.record(
            "drain", self.duration_s, weight_n=w0, rate_n_s=self.rate_n_s, t0_s=t0
        )
        yield [self.command(CommandKind.WEIGHT_RATE, 0.0)]
        self.phase = "stop the drain"
        w1 = yield from self.ask("stop the drain and enter the weight")
        self.traces[-1].meta["weight_end_n"] = w1
        self.traces[-1].meta["t_end_s"] = self.t_s
        self.progress = 1.0


class AreaSlope(Programme):
    """Figure 8: p_g at heights H + ``heights_m`` at one weight (asked once)."""

    name = "area_slope"
    title = "Area constant l (figure 8)"

    def __init__(
        self,
        cfg: StandConfig,
        heights_m: Sequence[float] = SWEEP_M,
        weight_n: float | None = None,
        settle_s: float = 6.0,
        average_s: float = 3.0,
    ) -> None:
        super().__init__(cfg)
        self.heights_m = tuple(float(h) for h in heights_m)
        self.weight_n = weight_n
        self.settle_s = settle_s
        self.average_s = average_s

    def check_inputs(self) -> list[str]:
        window = self.cfg.limits.exciter_travel_m
        why = []
        if len(self.heights_m) < 3:
            why.append("at least 3 heights are needed for a fit with an uncertainty")
        for h in self.heights_m:
            if abs(h) > window:
                why.append(f"height {h / IN_M:+.3f} in outside the exciter window")
        return why

    def script(self) -> Script:
        yield self.set_mode(Mode.TYPE1)
        w = self.weight_n
        if w is None:
            w = yield from self.ask("enter the vehicle weight")
        n = len(self.heights_m)
        for i, dh in enumerate(self.heights_m):
            self.phase = f"height {i + 1}/{n}: {dh / IN_M:+.3f} in"
            yield self.set_height(dh)
            yield from self.wait(self.settle_s)
            yield from self.record("point", self.average_s, weight_n=w, set_dh_m=dh)
            self.progress = (i + 1) / n


class SealedBounce(Programme):
    """Figure 9: free decay on the sealed spring, released at H with the speed of a small
    set-point move of ``amplitude_m`` each side of H."""

    name = "sealed_bounce"
    title = "Sealed-spring bounce (figure 9)"

    def __init__(
        self,
        cfg: StandConfig,
        weight_n: float | None = None,
        amplitude_m: float = 0.06 * IN_M,
        settle_s: float = 6.0,
        decay_s: float = 20.0,
    ) -> None:
        super().__init__(cfg)
        self.weight_n = weight_n
        self.amplitude_m = amplitude_m
        self.settle_s = settle_s
        self.decay_s = decay_s

    def check_inputs(self) -> list[str]:
        if not 0.0 < self.amplitude_m <= 0.5 * self.cfg.limits.exciter_travel_m:
            return ["the bounce amplitude must lie inside half the exciter window"]
        return []

    def script(self) -> Script:
        yield self.set_mode(Mode.TYPE1)
        w = self.weight_n
        if w is None:
            w = yield from self.ask("enter the vehicle weight")
        h_design = self.cfg.spring.design_height_m
        self.phase = "moving below H"
        yield self.set_height(-self.amplitude_m)
        yield from self.wait(self.settle_s)
        self.progress = 0.2
        self.phase = "rising through H"
        yield self.set_height(self.amplitude_m)
        yield from self.until(lambda r: r.height_m >= h_design, 5.0, "the vehicle to reach H")
        self.phase = "sealed: free decay"
        yield self.set_mode(Mode.SEALED)
        yield from self.record("decay", self.decay_s, weight_n=w)
        self.progress = 0.9
        self.phase = "back under control"
        yield self.set_mode(self._orig_mode if self._orig_mode is not Mode.SEALED else Mode.TYPE1)
        yield from self.wait(1.0)
        yield self.set_height(0.0)
        yield from self.wait(3.0)


class BleedNozzle(Programme):
    """K_N: supply shut, bleed open, from H + ``from_m`` (after a steady hold of ``settle_s``)
    until the vehicle has sunk to H − ``to_m`` (never further: the travel interlock sits
    beyond).

    The decay measures K_N·T_0/V (eq. (4)): the fit takes T_0 as the configured air
    temperature, so the decay must start from thermal equilibrium with the supply, i.e. after
    a steady hold. A move just before it is not: rising 0.2 in warms the gas by ≈0.4 % (the
    simulated stand: 299.8 → 301.0 K), which relaxes only on the τ_N (≈60 s) scale and
    would bias K_N by as much. Hence the default start at H (``from_m`` = 0) and, on a real
    stand, a hold of a few τ_N at H before this programme."""

    name = "bleed_nozzle"
    title = "Bleed nozzle K_N (supply closed, bleed open)"

    def __init__(
        self,
        cfg: StandConfig,
        from_m: float = 0.0,
        to_m: float = 0.22 * IN_M,
        settle_s: float = 8.0,
        timeout_s: float = 30.0,
    ) -> None:
        super().__init__(cfg)
        self.from_m = from_m
        self.to_m = to_m
        self.settle_s = settle_s
        self.timeout_s = timeout_s

    def check_inputs(self) -> list[str]:
        window = self.cfg.limits.exciter_travel_m
        if not (0.0 <= self.from_m <= window and 0.0 < self.to_m <= window):
            return ["the start and end heights must lie inside the exciter window"]
        return []

    def script(self) -> Script:
        yield self.set_mode(Mode.TYPE1)
        self.phase = f"rising to {self.from_m / IN_M:+.3f} in"
        yield self.set_height(self.from_m)
        yield from self.wait(self.settle_s)
        self.progress = 0.3
        self.phase = "supply closed, bleed open: sinking"
        h_end = self.cfg.spring.design_height_m - self.to_m
        yield self.set_mode(Mode.STANDBY)
        self.start_recording("decay", from_m=self.from_m, to_m=self.to_m)
        yield from self.until(lambda r: r.height_m <= h_end, self.timeout_s, "the vehicle to sink")
        self.stop_recording()
        self.progress = 0.8
        self.phase = "back under control"
        yield self.set_mode(self._orig_mode)
        yield from self.wait(0.5)
        yield self.set_height(0.0)
        yield from self.wait(5.0)


class ValveGain(Programme):
    """The balancing opening at H (``average_s``), then ± ``step_m`` set-point steps whose
    stem traces give the positioner's lag."""

    name = "valve_gain"
    title = "Valve gain and positioner lag"

    def __init__(
        self,
        cfg: StandConfig,
        step_m: float = 0.05 * IN_M,
        settle_s: float = 6.0,
        average_s: float = 5.0,
        step_s: float = 3.0,
    ) -> None:
        super().__init__(cfg)
        self.step_m = step_m
        self.settle_s = settle_s
        self.average_s = average_s
        self.step_s = step_s

    def script(self) -> Script:
        yield self.set_mode(Mode.TYPE1) + self.set_height(0.0)
        self.phase = "settling at H"
        yield from self.wait(self.settle_s)
        self.phase = "balancing opening"
        yield from self.record("balance", self.average_s)
        self.progress = 0.5
        self.phase = "steps"
        yield self.set_height(self.step_m)
        yield from self.record("step", self.step_s, size_m=self.step_m)
        yield self.set_height(0.0)
        yield from self.record("step", self.step_s, size_m=-self.step_m)


class StepResponse(Programme):
    """Figure 10: a ``size_m`` step of the set-point in ``mode`` (type 0 or type 1)."""

    name = "step"
    title = "Step response (figure 10)"

    def __init__(
        self,
        cfg: StandConfig,
        mode: Mode = Mode.TYPE0,
        size_m: float = 0.1 * IN_M,
        settle_s: float = 3.0,
        record_s: float = 8.0,
        pre_s: float = 1.0,
    ) -> None:
        super().__init__(cfg)
        self.mode = mode
        self.size_m = size_m
        self.settle_s = settle_s
        self.record_s = record_s
        self.pre_s = pre_s
        self.name = f"step_{mode.value}"

    def check_inputs(self) -> list[str]:
        if self.mode not in (Mode.TYPE0, Mode.TYPE1):
            return ["a step test runs in type0 or type1"]
        if not 0.0 < abs(self.size_m) <= 0.5 * self.cfg.limits.exciter_travel_m:
            return ["the step must lie inside half the exciter window"]
        return []

    def script(self) -> Script:
        yield self.set_mode(self.mode) + self.set_height(0.0)
        self.phase = "settling"
        yield from self.wait(self.settle_s)
        tr = self.start_recording("step", size_m=self.size_m)
        yield from self.wait(self.pre_s)
        tr.meta["t_step_s"] = self.t_s + self.cfg.control.period_ns * 1e-9  # applied next cycle
        self.phase = "step"
        yield self.set_height(self.size_m)
        yield from self.wait(self.record_s)
        self.stop_recording()
        self.progress = 0.9
        yield self.set_height(0.0)
        yield from self.wait(3.0)


#: ``step --square`` bounds: period (figure 10 used 10 s) and number of cycles.
SQUARE_PERIOD_S = (0.5, 600.0)
SQUARE_CYCLES = (1, 100)
#: The response is recorded for at most this long (≈ 2.5 M samples at 4 ms); the edges always.
SQUARE_RECORD_MAX_S = 10_000.0


class SquareStep(Programme):
    """A square wave of the set-point: ``cycles`` periods of ``period_s``, up by ``size_m``
    from where the set-point stood, back down, … ending where it started. Edges fall on the
    first report at or after t_0 + k·period/2 (the loop's own clock, so no drift whatever the
    I/O side's latency); :attr:`edges_t_s` holds the report time of the cycle that applied
    each one. The size is bounded by the cycle's command bounds like an operator's step (a
    refusal aborts the programme, back to the start)."""

    name = "square_step"
    title = "Square-wave step identification (figure 10)"

    def __init__(self, cfg: StandConfig, period_s: float, cycles: int, size_m: float) -> None:
        super().__init__(cfg)
        self.period_s = float(period_s)
        self.cycles = cycles
        self.size_m = float(size_m)
        self.edges_t_s: list[float] = []
        self.edge_deadlines_t_s: list[float] = []

    def check_inputs(self) -> list[str]:
        why = []
        lo, hi = SQUARE_PERIOD_S
        if not (math.isfinite(self.period_s) and lo <= self.period_s <= hi):
            why.append(f"period {self.period_s:g} s outside {lo:g} .. {hi:g} s")
        if self.period_s < 4 * self.cfg.control.period_ns * 1e-9:
            why.append("the period must span at least 4 control cycles")
        clo, chi = SQUARE_CYCLES
        if not clo <= self.cycles <= chi:
            why.append(f"cycles {self.cycles} outside {clo} .. {chi}")
        if not (math.isfinite(self.size_m) and self.size_m != 0.0):
            why.append("the step size must be finite and not zero")
        return why

    def script(self) -> Script:
        half = self.period_s / 2.0
        base = self._orig_target_m
        n = 2 * self.cycles
        tr = self.start_recording("square", period_s=self.period_s, size_m=self.size_m)
        yield []  # one report at the base level before the first edge
        t0 = self.t_s
        for k in range(n):
            t_edge = t0 + k * half
            self.edge_deadlines_t_s.append(t_edge)
            while self.t_s < t_edge - 1e-9:
                yield []
            self.phase = f"edge {k + 1}/{n} {'up' if k % 2 == 0 else 'down'}"
            step = self.set_height(base + self.size_m if k % 2 == 0 else base)
            yield step
            yield from self.until(
                lambda r, seq=step[0].seq: any(
                    x.command.seq == seq and x.command.source == self.source for x in r.results
                ),
                1.0,
                "the loop to apply the edge",
            )
            self.edges_t_s.append(self.t_s)  # the report of the cycle that applied it
            self.progress = (k + 1) / (n + 1)
            if self.t_s - t0 > SQUARE_RECORD_MAX_S and self._recording is tr:
                self.stop_recording()
                self.notes.append(f"response recorded for the first {SQUARE_RECORD_MAX_S:g} s")
        yield from self.wait(max(0.0, t0 + n * half - self.t_s))
        self.stop_recording()

    def _abort_now(self, reason: str) -> Step:
        """An abort while armed and untripped (the operator's, a refused step) also puts the
        set-point back where the wave started, as the client-timed wave did on Ctrl-C."""
        out = super()._abort_now(reason)
        r = self.report
        if r is not None and r.state is State.ARMED and r.safety_action in ("none", "warn"):
            out.insert(0, Command(CommandKind.SET_HEIGHT, self._orig_target_m, None,
                                  source=self.source, seq=self._seq + 1))  # fmt: skip
            self._seq += 1
        return out

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        out["edges_t_s"] = list(self.edges_t_s)
        out["half_periods_s"] = [
            b - a for a, b in zip(self.edges_t_s[:-1], self.edges_t_s[1:], strict=True)
        ]
        # deadlines are t_0 + k·period/2 (no drift); each edge lands after its deadline by the
        # wait for the next report plus the command's trip through the I/O side and back
        out["edge_deadlines_t_s"] = list(self.edge_deadlines_t_s)
        out["edge_late_s"] = [
            a - d for a, d in zip(self.edges_t_s, self.edge_deadlines_t_s, strict=False)
        ]
        return out
