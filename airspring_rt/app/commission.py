"""Commissioning in lockstep: the paper's TESTS (:mod:`airspring_rt.programmes`) rehearsed
against a simulated stand that is *not* its config (``sim.true_plant``), then fitted into a
calibrated overlay config and a report (``airspringctl commission rehearse``).

The rehearsal is a commissioning as it would run on the stand: the controller runs the stand
config (wrong, as a new stand's is), the programmes drive it through the cycle's commands, the
"operator" loads the weights the area test asks for (the simulated plant's weight, announced to
nobody, as a crane load is), and everything is recorded. The fits know only what the stand's
sensors and the operator reported; the truth is used only to score them afterwards.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from airspring_rt import physics as ph
from airspring_rt.app.lockstep import (
    _EVENT_SCHEMA,
    _PLANT_SCHEMA,
    CYCLE_TOPIC,
    EVENTS_TOPIC,
    PLANT_TOPIC,
    _report_schema,
    report_to_dict,
)
from airspring_rt.commands import Command, CommandKind, Mode
from airspring_rt.config import IN_M, LB_KG, LB_N, StandConfig
from airspring_rt.cycle import ControlCycle, CycleReport
from airspring_rt.programmes import fits
from airspring_rt.programmes.base import Programme
from airspring_rt.programmes.runner import ProgrammeRunner
from airspring_rt.programmes.stand_tests import (
    AreaSlope,
    BleedNozzle,
    EffectiveArea,
    SealedBounce,
    StepResponse,
    ValveGain,
)
from airspring_rt.supervisor import State
from drivers.recorder import McapRecorder
from sim_plant.stand import DirectIo, SimulatedStand

PROGRAMME_TOPIC = "/commission/programme"
_PROGRAMME_SCHEMA = {
    "title": "airspring.commission.Event",
    "type": "object",
    "properties": {
        "t_s": {"type": "number"},
        "programme": {"type": "string"},
        "kind": {"type": "string"},
        "detail": {"type": "string"},
    },
}

#: Rate at which the rehearsal's operator changes the vehicle's weight (a crane load).
#: (the force balance calls a spring force changing faster than 4 × the design drain rate,
#: 2,680 lb/s, implausible: ``safety.weight_rate_implausible_factor``)
OPERATOR_WEIGHT_RATE_N_S = 1800.0 * LB_N


@dataclass
class Harness:
    """The control cycle of ``cfg`` against the simulated stand (``cfg.sim.true_plant`` when
    set), one cycle then one plant period, programmes fed every report."""

    cfg: StandConfig
    weight_n: float
    recorder: McapRecorder | None = None
    seed: int | None = None
    stand: SimulatedStand = field(init=False)
    cycle: ControlCycle = field(init=False)
    t_ns: int = field(init=False, default=0)
    last: CycleReport | None = field(init=False, default=None)
    log: list[dict[str, Any]] = field(init=False, default_factory=list)
    _queue: list[Command] = field(init=False, default_factory=list)
    _seq: int = field(init=False, default=0)
    _ramp_end_ns: int = field(init=False, default=0)
    observers: list[Callable[[Harness, CycleReport], None]] = field(
        init=False, default_factory=list
    )

    def __post_init__(self) -> None:
        self.stand = SimulatedStand(self.cfg, self.weight_n, "at_height", seed=self.seed)
        self.io = DirectIo(self.stand)
        self.cycle = ControlCycle(self.cfg, self.io, time.perf_counter_ns)
        rec = self.recorder
        if rec is not None:
            rec.register(CYCLE_TOPIC, "airspring.CycleReport", _report_schema())
            rec.register(PLANT_TOPIC, "airspring.sim.PlantTruth", _PLANT_SCHEMA)
            rec.register(EVENTS_TOPIC, "airspring.Event", _EVENT_SCHEMA)
            rec.register(PROGRAMME_TOPIC, "airspring.commission.Event", _PROGRAMME_SCHEMA)

    # -- driving ----------------------------------------------------------------------------

    def send(self, kind: CommandKind, value: float = 0.0, mode: Mode | None = None) -> None:
        self._seq += 1
        self._queue.append(Command(kind, value, mode, source="operator", seq=self._seq))

    def note(self, programme: str, kind: str, detail: str) -> None:
        row = {"t_s": self.t_ns * 1e-9, "programme": programme, "kind": kind, "detail": detail}
        self.log.append(row)
        if self.recorder is not None:
            self.recorder.write(PROGRAMME_TOPIC, self.t_ns, row)

    def cycle_once(self, extra: list[Command] | None = None) -> CycleReport:
        cmds = self._queue + (extra or [])
        self._queue = []
        r = self.cycle.run(self.t_ns, cmds)
        rec = self.recorder
        if rec is not None:
            rec.write(CYCLE_TOPIC, self.t_ns, report_to_dict(r))
            rec.write(PLANT_TOPIC, self.t_ns, self.stand.truth())
            for ev in r.safety_events:
                rec.write(
                    EVENTS_TOPIC,
                    self.t_ns,
                    {"t_ns": self.t_ns, "t_s": self.t_ns * 1e-9, "kind": ev.kind,
                     "name": ev.name, "detail": ev.detail},
                )  # fmt: skip
        for res in r.results:
            if not res.accepted:
                self.note(res.command.source, "refused", f"{res.command.kind.value}: {res.reason}")
        for obs in self.observers:
            obs(self, r)
        self.last = r
        period = self.cfg.control.period_ns
        self.stand.advance(period * 1e-9)
        self.t_ns += period
        return r

    def run_for(self, seconds: float) -> CycleReport:
        n = max(1, round(seconds * 1e9 / self.cfg.control.period_ns))
        r = self.cycle_once()
        for _ in range(n - 1):
            r = self.cycle_once()
        return r

    def arm(self, mode: Mode = Mode.TYPE1, settle_s: float = 4.0) -> CycleReport:
        self.run_for(0.2)
        self.send(CommandKind.MODE, mode=mode)
        self.send(CommandKind.ARM)
        n = len(self.log)
        r = self.run_for(settle_s)
        if r.state is not State.ARMED:
            why = "; ".join(row["detail"] for row in self.log[n:]) or r.state.value
            raise RuntimeError(f"arming failed: {why}")
        return r

    def load_weight(self, target_n: float) -> None:
        """The operator loads (or unloads) the vehicle to ``target_n`` (not announced)."""
        st = self.stand
        w = st.state.weight_n
        rate = OPERATOR_WEIGHT_RATE_N_S if target_n > w else -OPERATOR_WEIGHT_RATE_N_S
        st.set_weight_ramp(rate, target_n)
        self._ramp_end_ns = self.t_ns + round(abs(target_n - w) / abs(rate) * 1e9)

    def run_programme(
        self,
        prog: Programme,
        operator: Callable[[Harness, Programme], float | None] | None = None,
        max_s: float = 600.0,
    ) -> Programme:
        """Start ``prog`` on the last report, feed it every report until it ends."""
        assert self.last is not None
        runner = ProgrammeRunner()
        why = runner.start(prog, self.last)
        if why:
            self.note(prog.name, "refused", why)
            return prog
        self.note(prog.name, "start", prog.title)
        cmds: list[Command] = []
        t_end = self.t_ns + round(max_s * 1e9)
        phase = ""
        while not prog.finished:
            r = self.cycle_once(cmds)
            cmds = runner.on_report(r)
            if prog.phase != phase:
                phase = prog.phase
                self.note(prog.name, "phase", phase)
            if prog.prompt is not None and operator is not None:
                value = operator(self, prog)
                if value is not None:
                    self.note(prog.name, "input", f"{prog.prompt}: {value:.6g}")
                    prog.provide(value)
            if self.t_ns > t_end:
                runner.abort(f"rehearsal limit {max_s:g} s")
        if cmds:
            self.cycle_once(cmds)
        self.note(prog.name, prog.status, prog.reason or "completed")
        return prog


def weight_operator(harness: Harness, prog: Programme) -> float | None:
    """The rehearsal's operator: loads the weight the area test asks for, enters it once the
    crane has finished (the stand's scale reading: the true weight)."""
    weights = getattr(prog, "weights_n", None)
    st = harness.stand
    if weights is None:
        return float(st.state.weight_n)
    asked = sum(1 for t in prog.traces if t.tag == "point")
    target = weights[asked]
    if not st.weight_ramping and abs(st.state.weight_n - target) > 1.0:
        harness.load_weight(target)
        return None
    if st.weight_ramping or harness.t_ns < harness._ramp_end_ns:
        return None
    return float(st.state.weight_n)


def drain_operator(harness: Harness, prog: Programme) -> float | None:
    """The rehearsal's operator for the drain method: starts the drain at the programme's rate
    when asked (entering the weight at its start), stops it when asked."""
    st = harness.stand
    prompt = prog.prompt or ""
    if prompt.startswith("start the drain"):
        st.set_weight_ramp(getattr(prog, "rate_n_s", 0.0), harness.cfg.vehicle.weight_min_n)
        return float(st.state.weight_n)
    if prompt.startswith("stop the drain"):
        st.set_weight_ramp(0.0, None)
        return float(st.state.weight_n)
    return weight_operator(harness, prog)


def true_config(cfg: StandConfig) -> StandConfig:
    return cfg.sim.true_plant if cfg.sim is not None and cfg.sim.true_plant is not None else cfg


def with_sim(cfg: StandConfig, **changes: Any) -> StandConfig:
    assert cfg.sim is not None
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, **changes))


# =============================================================================================
# Identification, overlay, report


@dataclass(frozen=True)
class Written:
    """How an identified constant is written into the overlay (the config's own key)."""

    key: str
    per_unit: float  # SI per written unit
    unit: str
    fmt: str


WRITTEN: dict[str, Written] = {
    "spring.effective_area": Written("spring.effective_area", IN_M**2, "in^2", "{:.3f}"),
    "spring.area_slope": Written("spring.area_slope", IN_M, "in", "{:.3f}"),
    "spring.sidewall_damping": Written(
        "spring.sidewall_damping", LB_N / IN_M, "lbf*s/in", "{:.4f}"
    ),
    "bleed.nozzle_coefficient": Written("bleed.nozzle_coefficient", IN_M**2, "in^2/s", "{:.5e}"),
    "supply.valve.flow_capacity": Written("supply.valve.flow_capacity", LB_KG, "lb/s", "{:.6f}"),
    "supply.valve.actuator_time_constant": Written(
        "supply.valve.actuator_time_constant", 1e-3, "ms", "{:.3f}"
    ),
}

#: A value that moved more than this from the config is called out in the report.
MOVED_TOLERANCE = 0.02


def config_value(cfg: StandConfig, key: str) -> float:
    attr = {
        "spring.effective_area": cfg.spring.effective_area_m2,
        "spring.area_slope": cfg.spring.area_slope_m,
        "spring.sidewall_damping": cfg.spring.sidewall_damping_n_s_per_m,
        "bleed.nozzle_coefficient": cfg.bleed.nozzle_coefficient_m2_s,
        "supply.valve.flow_capacity": cfg.supply.valve.flow_capacity_kg_s,
        "supply.valve.actuator_time_constant": cfg.supply.valve.actuator_time_constant_s,
    }
    return attr[key]


class PrerequisiteMissingError(ValueError):
    """A fit skipped because the programme it builds on has no result yet (named in
    ``fit_failures``: e.g. "needs bleed_nozzle first")."""


def identify(
    cfg: StandConfig,
    programmes: dict[str, Programme],
    failures: dict[str, str] | None = None,
) -> dict[str, fits.Identified]:
    """Every fit the completed programmes allow, over all of them together (the valve's
    capacity needs K_N, the area constant uses the effective-area test's pressure offset).
    A missing or aborted programme's own fit is left out; a fit whose programme completed but
    whose prerequisite did not is left out and named in ``failures`` ("needs bleed_nozzle
    first"), as is a fit that fails (too little data, no oscillation, a non-finite result).
    A fit that had to assume something says so in ``extra["caveat"]`` (:func:`caveats`)."""
    out: dict[str, fits.Identified] = {}
    fails = failures if failures is not None else {}
    for name, fit in _FITS:
        try:
            for it in fit(cfg, programmes, out):
                if not (math.isfinite(it.value) and math.isfinite(it.u95) and it.u95 >= 0):
                    raise ValueError(f"{it.key}: non-finite result {it.value} ± {it.u95}")
                out[it.key] = it
        except PrerequisiteMissingError as exc:
            fails[name] = str(exc)
        except (
            ValueError,
            KeyError,
            ZeroDivisionError,
            StopIteration,
            np.linalg.LinAlgError,
        ) as exc:
            fails[name] = f"{type(exc).__name__}: {exc}"
    return out


def caveats(ident: dict[str, fits.Identified]) -> dict[str, str]:
    """What the fits assumed (key -> text), e.g. the area constant without a pressure offset."""
    return {k: str(it.extra["caveat"]) for k, it in ident.items() if it.extra.get("caveat")}


#: The programme whose result each fit of :data:`_FITS` reads.
FIT_PROGRAMME = {
    "effective_area": "effective_area",
    "effective_area_drain": "effective_area_drain",
    "area_slope": "area_slope",
    "sealed_bounce": "sealed_bounce",
    "bleed_nozzle": "bleed_nozzle",
    "valve_gain": "valve_gain",
    "valve_lag": "valve_gain",
    "step_type0": "step_type0",
    "step_type1": "step_type1",
}


def _done(programmes: dict[str, Programme], name: str) -> Programme | None:
    p = programmes.get(name)
    return p if p is not None and p.status == "done" else None


def _fit_area(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
              ) -> list[fits.Identified]:  # fmt: skip
    p = _done(progs, "effective_area")
    return list(fits.fit_effective_area(p.traces, p.end_t_s)) if p is not None else []


def _fit_drain(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
               ) -> list[fits.Identified]:  # fmt: skip
    """A_H from a drain of known rate; with both methods done, the smaller U95 is kept and
    the other named in its caveat."""
    p = _done(progs, "effective_area_drain")
    if p is None:
        return []
    it = fits.fit_effective_area_drain(next(t for t in p.traces if t.tag == "drain"), cfg,
                                       p.end_t_s)  # fmt: skip
    other = got.get("spring.effective_area")
    if other is None:
        return [it]
    keep, drop = (it, other) if it.u95 < other.u95 else (other, it)
    per = IN_M**2
    why = (f"{drop.test} gave {drop.value / per:.3f} ± {drop.u95 / per:.3f} in^2 "
           f"(not used: the larger U95)")  # fmt: skip
    return [dataclasses.replace(keep, extra={**keep.extra, "caveat": why})]


def _fit_slope(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
               ) -> list[fits.Identified]:  # fmt: skip
    p = _done(progs, "area_slope")
    if p is None:
        return []
    off = got.get("pressure_offset")
    if off is not None:
        return [fits.fit_area_slope(p.traces, cfg, off.value, off.u95, p.end_t_s)]
    it = fits.fit_area_slope(p.traces, cfg, 0.0, 0.0, p.end_t_s)
    why = ("pressure offset assumed 0 (no effective_area result to take it from; run "
           "effective_area and fit again)")  # fmt: skip
    return [dataclasses.replace(it, note=f"{it.note}; {why}", extra={**it.extra, "caveat": why})]


def _fit_bounce(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
                ) -> list[fits.Identified]:  # fmt: skip
    p = _done(progs, "sealed_bounce")
    if p is None:
        return []
    decay = next(t for t in p.traces if t.tag == "decay")
    fn, zeta, lam, detail = fits.fit_bounce(decay, cfg, p.end_t_s)
    return [dataclasses.replace(fn, extra=detail), zeta, lam]


def _fit_nozzle(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
                ) -> list[fits.Identified]:  # fmt: skip
    p = _done(progs, "bleed_nozzle")
    if p is None:
        return []
    return [fits.fit_nozzle(next(t for t in p.traces if t.tag == "decay"), cfg, p.end_t_s)]


def _fit_valve(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
               ) -> list[fits.Identified]:  # fmt: skip
    p = _done(progs, "valve_gain")
    if p is None:
        return []
    if "bleed.nozzle_coefficient" not in got:
        if _done(progs, "bleed_nozzle") is None:
            raise PrerequisiteMissingError(
                "needs bleed_nozzle first (the capacity is measured against K_N)"
            )
        raise PrerequisiteMissingError("needs K_N, and the bleed_nozzle fit failed")
    bal = next(t for t in p.traces if t.tag == "balance")
    return [fits.fit_valve_capacity(bal, cfg, got["bleed.nozzle_coefficient"], p.end_t_s)]


def _fit_lag(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
             ) -> list[fits.Identified]:  # fmt: skip
    p = _done(progs, "valve_gain")
    return [fits.fit_lag(p.traces, cfg, p.end_t_s)] if p is not None else []


#: The paper's design targets for the figure-10 step (:meth:`StepCheck.meets`), per mode.
STEP_TARGET = {"type0": "type0_damping_0.6_0.8", "type1": "type1_overshoot_below_2pct"}


def step_identified(sr: fits.StepResult, cfg: StandConfig, test: str, t_s: float
                    ) -> list[fits.Identified]:  # fmt: skip
    """Overshoot, damping and settling of one figure-10 step, checked against the design
    target of its mode (type 0: ζ 0.6–0.8; type 1: overshoot under 2 %)."""
    check = StepCheck(test, sr if sr.mode == "type0" else None, sr if sr.mode == "type1" else None)
    target = STEP_TARGET[sr.mode]
    meets = check.meets()[target]
    y = np.asarray(sr.response, float)
    tail = y[-max(2, len(y) // 10) :]
    # overshoot: a peak less the tail's mean, each with the height noise (normalised)
    u_os = 1.96 * math.sqrt(2.0) * float(np.std(tail, ddof=1))
    period = cfg.control.period_ns * 1e-9
    extra = {"target": target, "meets": meets, "step": sr.as_dict()}
    pre = f"step_{sr.mode}"
    return [
        fits.Identified(f"{pre}.damping_ratio", sr.damping_ratio, sr.damping_u95, "", test, t_s,
                        "ζ of the dominant pair (third-order fit; U95 widened by the residuals' "
                        "correlation, i.e. by the model's misfit); the paper's design target "
                        "0.6–0.8 (type 0)", extra),
        fits.Identified(f"{pre}.overshoot", sr.overshoot_fraction, u_os, "", test, t_s,
                        "peak over the final value, fraction of the step (U95: height noise "
                        "only)", extra),
        fits.Identified(f"{pre}.settling_5pct", sr.settling_5pct_s, period, "s", test, t_s,
                        "last exit from the ±5 % band (U95: one control period)", extra),
    ]  # fmt: skip


def _fit_step(mode: str) -> Callable[..., list[fits.Identified]]:
    def fit(cfg: StandConfig, progs: dict[str, Programme], got: dict[str, fits.Identified]
            ) -> list[fits.Identified]:  # fmt: skip
        p = _done(progs, f"step_{mode}")
        if p is None:
            return []
        sr = fits.fit_step(next(t for t in p.traces if t.tag == "step"), cfg, mode)
        return step_identified(sr, cfg, p.name, p.end_t_s)

    return fit


_FITS = (
    ("effective_area", _fit_area),
    ("effective_area_drain", _fit_drain),
    ("area_slope", _fit_slope),
    ("sealed_bounce", _fit_bounce),
    ("bleed_nozzle", _fit_nozzle),
    ("valve_gain", _fit_valve),
    ("valve_lag", _fit_lag),
    ("step_type0", _fit_step("type0")),
    ("step_type1", _fit_step("type1")),
)


def truth_values(
    cfg: StandConfig, true_cfg: StandConfig, weight_n: float, center_dh_m: float | None = None
) -> dict[str, float]:
    """What a perfect commissioning would find on the true plant: K_N and C referred to the
    configured V_H (the only form the physics allows, :mod:`airspring_rt.programmes.fits`)."""
    v_ratio = cfg.spring.volume_design_m3 / true_cfg.spring.volume_design_m3
    tr = {k: config_value(true_cfg, k) for k in WRITTEN}
    tr["bleed.nozzle_coefficient"] *= v_ratio
    tr["supply.valve.flow_capacity"] *= v_ratio
    if center_dh_m is None:
        tr["natural_frequency"] = ph.operating_point(true_cfg, weight_n).f_n_hz
    else:  # the true sealed spring linearised where the bounce was centred
        s = true_cfg.spring
        k = fits.sealed_stiffness_n_m(
            s.effective_area_m2, s.area_slope_m, true_cfg, weight_n, center_dh_m
        )
        omega = math.sqrt(k * true_cfg.air.gravity_m_s2 / weight_n)
        tr["natural_frequency"] = omega / (2 * math.pi)
    return tr


def overlay_text(
    base: str,
    cfg: StandConfig,
    ident: dict[str, fits.Identified],
    when: str,
    stamp: str,
    test_times: dict[str, str] | None = None,
) -> str:
    """The calibrated overlay: ``base:`` the stand's config, every identified constant in the
    config's own key with its unit; a comment with the uncertainty, the test and its time."""
    lines = [
        f"# Calibrated overlay of {base}: commissioning {stamp} ({when}).",
        "# Generated by `airspringctl commission`; review it, then load it in place of the stand",
        "# config (never applied automatically). Uncertainties are 95 % intervals.",
        "# K_N and the valve capacity are referred to the configured V_H (only K_N/V_H and C/V_H",
        "# are identifiable: V_H cancels from the sealed stiffness, eq. (9)); keep V_H as it is.",
        f"base: {base}",
    ]
    sections: dict[str, list[str]] = {}
    for key, wr in WRITTEN.items():
        if key not in ident:
            continue
        it = ident[key]
        old = config_value(cfg, key)
        moved = it.value / old - 1.0
        val = wr.fmt.format(it.value / wr.per_unit)
        u = wr.fmt.format(it.u95 / wr.per_unit)
        was = wr.fmt.format(old / wr.per_unit)
        sec, _, leaf = key.rpartition(".")
        at = f"t = {it.t_s:.1f} s"
        if test_times and it.test in test_times:  # the wall time the test ended
            at = f"{test_times[it.test]} ({at})"
        sections.setdefault(sec, []).append(
            f'{leaf}: "{val} {wr.unit}"  # ± {u} {wr.unit} (95 %), test {it.test} at '
            f"{at}; was {was} ({moved:+.1%})"
        )
    tree: dict[str, Any] = {}
    for sec, rows in sections.items():
        node = tree
        for part in sec.split("."):
            node = node.setdefault(part, {})
        node["__rows__"] = rows

    def emit(node: dict[str, Any], depth: int) -> None:
        for k, v in node.items():
            if k == "__rows__":
                continue
            lines.append("  " * depth + f"{k}:")
            for row in v.get("__rows__", []):
                lines.append("  " * (depth + 1) + row)
            emit(v, depth + 1)

    emit(tree, 0)
    return "\n".join(lines) + "\n"


def tuning_rows(cfg: StandConfig) -> dict[str, float]:
    t = ph.tuning(cfg)
    return {"G_0": t.G_0, "tau_a_s": t.tau_a_s, "G_i": t.G_i, "tau_i_s": t.tau_i_s,
            "reference_weight_n": t.reference_weight_n}  # fmt: skip


@dataclass
class StepCheck:
    label: str
    type0: fits.StepResult | None
    type1: fits.StepResult | None
    refused: str = ""  # why the steps could not run (arming refused)

    def meets(self) -> dict[str, bool]:
        z = self.type0.damping_ratio if self.type0 else math.nan
        os1 = self.type1.overshoot_fraction if self.type1 else math.nan
        return {"type0_damping_0.6_0.8": 0.6 <= z <= 0.8, "type1_overshoot_below_2pct": os1 < 0.02}


def step_check(cfg: StandConfig, weight_n: float, label: str, recorder: McapRecorder | None = None
               ) -> StepCheck:  # fmt: skip
    """The figure-10 steps (type 0 then type 1) at ``weight_n`` with ``cfg``'s controller on its
    simulated stand."""
    h = Harness(cfg, weight_n, recorder=recorder)
    try:
        h.arm(Mode.TYPE1)
    except RuntimeError as exc:  # e.g. a design check fails on the calibrated constants
        return StepCheck(label, None, None, str(exc))
    res: dict[str, fits.StepResult | None] = {}
    for mode in (Mode.TYPE0, Mode.TYPE1):
        p = StepResponse(cfg, mode=mode)
        h.run_programme(p)
        tr = [t for t in p.traces if t.tag == "step"]
        res[mode.value] = fits.fit_step(tr[0], cfg, mode.value) if p.status == "done" else None
    return StepCheck(label, res["type0"], res["type1"])


@dataclass
class Rehearsal:
    cfg: StandConfig
    true_cfg: StandConfig
    weight_n: float
    programmes: dict[str, Programme]
    ident: dict[str, fits.Identified]
    truth: dict[str, float]
    overlay_path: Path | None
    calibrated: StandConfig | None
    before: StepCheck | None
    after: StepCheck | None
    log: list[dict[str, Any]]
    wall_s: float
    fit_failures: dict[str, str] = field(default_factory=dict)
    #: where the programmes ran ("" the lockstep rehearsal) and where their raw data are
    origin: str = ""
    raw_data: str = ""

    def scores(self) -> dict[str, dict[str, float]]:
        out = {}
        for key, it in self.ident.items():
            if key in self.truth:
                tv = self.truth[key]
                out[key] = {"value": it.value, "u95": it.u95, "truth": tv,
                            "error": it.value - tv, "rel_error": it.value / tv - 1.0,
                            "rel_u95": it.rel_u95}  # fmt: skip
        return out


def rehearsal_programmes(cfg: StandConfig, weights_n: tuple[float, ...]) -> list[Programme]:
    """The commissioning sequence at the commissioning weight, the area test (which loads
    weights) last; the step before calibration comes from the first session."""
    return [
        BleedNozzle(cfg, settle_s=2.0),  # first: it needs the gas in equilibrium (docstring)
        AreaSlope(cfg, settle_s=5.0, average_s=2.0),
        SealedBounce(cfg, settle_s=4.0, decay_s=12.0),
        ValveGain(cfg, settle_s=3.0, average_s=4.0, step_s=2.0),
        StepResponse(cfg, mode=Mode.TYPE0),
        StepResponse(cfg, mode=Mode.TYPE1),
        EffectiveArea(cfg, weights_n, settle_s=5.0, average_s=3.0),
    ]


DEFAULT_WEIGHTS_LB = (41_500.0, 50_000.0, 58_000.0, 66_000.0)
DEFAULT_WEIGHTS_N = tuple(lb * LB_N for lb in DEFAULT_WEIGHTS_LB)


def rehearse(
    cfg: StandConfig,
    out_dir: Path | None,
    *,
    base_name: str = "stand.yaml",
    weight_n: float = 41_500 * LB_N,
    weights_n: tuple[float, ...] = DEFAULT_WEIGHTS_N,
    check_steps: bool = True,
    record: bool = True,
    abort_at_s: float | None = None,
) -> Rehearsal:
    """The whole commissioning in lockstep: programmes, fits, overlay, and the figure-10 steps
    with the overlay on the same simulated stand. ``cfg`` must have a ``sim`` section (its
    ``true_plant`` is the stand). ``abort_at_s``: a disarm at that time (the abort test)."""
    if cfg.sim is None:
        raise ValueError("a rehearsal needs a config with a sim section")
    wall0 = time.perf_counter()
    true_cfg = true_config(cfg)
    rec = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        if record:
            rec = McapRecorder(out_dir / "commissioning.mcap", overwrite=True,
                               flush_interval_s=None, fsync=False)  # fmt: skip
    programmes: dict[str, Programme] = {}
    try:
        h = Harness(cfg, weight_n, recorder=rec)
        if abort_at_s is not None:
            t_abort = round(abort_at_s * 1e9)

            def disarm_at(hh: Harness, r: CycleReport) -> None:
                if r.t_ns == t_abort:
                    hh.send(CommandKind.DISARM)

            h.observers.append(disarm_at)
        h.arm(Mode.TYPE1)
        for prog in rehearsal_programmes(cfg, weights_n):
            if h.last is not None and h.last.state is not State.ARMED:
                break
            h.run_programme(prog, weight_operator)
            programmes[prog.name] = prog
        log = h.log
    finally:
        if rec is not None:
            rec.close()
    fit_failures: dict[str, str] = {}
    ident = identify(cfg, programmes, fit_failures)
    fn = ident.get("natural_frequency")
    center = fn.extra["center_m"] - cfg.spring.design_height_m if fn is not None else None
    truth = truth_values(cfg, true_cfg, weight_n, center)
    overlay_path = None
    calibrated = None
    before = after = None
    b0, b1 = programmes.get("step_type0"), programmes.get("step_type1")
    if b0 is not None and b1 is not None and b0.status == b1.status == "done":
        before = StepCheck(
            "config",
            fits.fit_step(b0.traces[0], cfg, "type0"),
            fits.fit_step(b1.traces[0], cfg, "type1"),
        )
    if out_dir is not None and ident:
        overlay_path = out_dir / "calibrated.yaml"
        stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        overlay_path.write_text(
            overlay_text(base_name, cfg, ident, "lockstep rehearsal", stamp), encoding="utf-8"
        )
        from airspring_rt.app.config_loader import load_config
        from airspring_rt.errors import ConfigError

        try:
            calibrated = load_config(overlay_path)
        except ConfigError as exc:  # an identified value outside the schema's range
            fit_failures["overlay"] = str(exc)
        if calibrated is not None and check_steps:
            after = step_check(calibrated, weight_n, "overlay")
    return Rehearsal(cfg, true_cfg, weight_n, programmes, ident, truth, overlay_path, calibrated,
                     before, after, log, time.perf_counter() - wall0, fit_failures)  # fmt: skip


# -- report -------------------------------------------------------------------------------------

_DISPLAY: dict[str, tuple[float, str, str]] = {
    **{k: (w.per_unit, w.unit, w.fmt) for k, w in WRITTEN.items()},
    "natural_frequency": (1.0, "Hz", "{:.5f}"),
    "damping_ratio_sealed": (1.0, "", "{:.5f}"),
    "pressure_offset": (6894.757293168, "psi", "{:.4f}"),
    **{
        f"step_{m}.{q}": d
        for m in ("type0", "type1")
        for q, d in (
            ("damping_ratio", (1.0, "", "{:.3f}")),
            ("overshoot", (0.01, "%", "{:.2f}")),
            ("settling_5pct", (1.0, "s", "{:.2f}")),
        )
    },
}


def _fmt(key: str, v: float) -> str:
    per, unit, fmt = _DISPLAY.get(key, (1.0, "", "{:.6g}"))
    return f"{fmt.format(v / per)} {unit}".strip()


def write_figures(reh: Rehearsal, out_dir: Path) -> list[str]:
    """figure7.png … figure10.png (analogues of the paper's); [] without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # the optional [plot] extra
        return []
    import numpy as np

    names: list[str] = []
    ident = reh.ident
    psi = 6894.757293168
    if (it := ident.get("spring.effective_area")) is not None:
        w = np.array(it.extra["weights_n"]) / LB_N
        p = np.array(it.extra["pressures_pa"]) / psi
        off = ident["pressure_offset"].value / psi
        fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True,
                               gridspec_kw={"height_ratios": [3, 1]})  # fmt: skip
        ax[0].plot(w, p, "o", label="measured at h = H")
        ww = np.linspace(0, w.max() * 1.05, 50)
        ax[0].plot(
            ww,
            off + ww * LB_N / it.value / psi,
            "-",
            label=f"fit: A_H = {_fmt(it.key, it.value)} ± {_fmt(it.key, it.u95)}",
        )
        ax[0].set_ylabel("spring pressure p_g [psig]")
        ax[0].legend()
        ax[0].grid(alpha=0.3)
        ax[1].plot(w, np.array(it.extra["residuals_pa"]) / psi * 1e3, "s")
        ax[1].set_ylabel("residual [mpsi]")
        ax[1].set_xlabel("vehicle weight [lb]")
        ax[1].grid(alpha=0.3)
        fig.suptitle("Figure 7 analogue: spring pressure against vehicle weight")
        fig.tight_layout()
        fig.savefig(out_dir / "figure7.png", dpi=90)
        plt.close(fig)
        names.append("figure7.png")
    if (it := ident.get("spring.area_slope")) is not None:
        dh = np.array(it.extra["dh_m"]) / IN_M
        area = np.array(it.extra["area_m2"]) / IN_M**2
        fig, ax = plt.subplots(figsize=(7, 4.5))
        ax.plot(dh, area, "o", label="W/p_g measured")
        xx = np.linspace(dh.min() - 0.02, dh.max() + 0.02, 20)
        ax.plot(xx, (it.extra["intercept_m2"] - it.value * xx * IN_M) / IN_M**2, "-",
                label=f"fit: l = {_fmt(it.key, it.value)} ± {_fmt(it.key, it.u95)}")  # fmt: skip
        ax.set_xlabel("h − H [in]")
        ax.set_ylabel("effective area W/p_g [in²]")
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title("Figure 8 analogue: effective area against height")
        fig.tight_layout()
        fig.savefig(out_dir / "figure8.png", dpi=90)
        plt.close(fig)
        names.append("figure8.png")
    if (it := ident.get("natural_frequency")) is not None:
        d = it.extra
        t = np.array(d["t_s"])
        fig, ax = plt.subplots(2, 1, figsize=(8, 6.5))
        ax[0].plot(t - t[0], (np.array(d["height_m"]) - reh.cfg.spring.design_height_m) / IN_M,
                   lw=0.6, label="measured")  # fmt: skip
        ax[0].plot(t - t[0], (np.array(d["fit_m"]) - reh.cfg.spring.design_height_m) / IN_M,
                   lw=0.8, label="fitted damped sinusoid")  # fmt: skip
        ax[0].set_xlabel("time since sealing [s]")
        ax[0].set_ylabel("h − H [in]")
        ax[0].legend(loc="upper right")
        ax[0].grid(alpha=0.3)
        cal = reh.calibrated or reh.cfg
        ws = np.linspace(reh.cfg.vehicle.weight_min_n, reh.cfg.vehicle.weight_max_n, 40)
        ax[1].plot(ws / LB_N, [ph.operating_point(reh.cfg, x).f_n_hz for x in ws], "--",
                   label="eq. (9), config")  # fmt: skip
        ax[1].plot(ws / LB_N, [ph.operating_point(cal, x).f_n_hz for x in ws], "-",
                   label="eq. (9), calibrated")  # fmt: skip
        ax[1].errorbar([d["weight_n"] / LB_N], [it.value], yerr=[it.u95], fmt="o",
                       label="sealed bounce (ω_n)")  # fmt: skip
        ax[1].set_xlabel("vehicle weight [lb]")
        ax[1].set_ylabel("natural frequency [Hz]")
        ax[1].grid(alpha=0.3)
        ax[1].legend()
        fig.suptitle("Figure 9 analogue: sealed-spring bounce and eq. (9)")
        fig.tight_layout()
        fig.savefig(out_dir / "figure9.png", dpi=90)
        plt.close(fig)
        names.append("figure9.png")
    checks = [c for c in (reh.before, reh.after) if c is not None]
    if checks:
        fig, ax = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
        for c in checks:
            for i, sr in enumerate((c.type0, c.type1)):
                if sr is None:
                    continue
                ax[i].plot(sr.t_s, sr.response, lw=0.8,
                           label=f"{c.label}: overshoot {sr.overshoot_fraction:.1%}, "
                           f"ζ {sr.damping_ratio:.3f}")  # fmt: skip
        for i, m in enumerate(("type 0", "type 1")):
            ax[i].axhline(1.0, color="k", lw=0.5)
            ax[i].set_ylabel(f"{m}: h / step")
            ax[i].grid(alpha=0.3)
            ax[i].legend(loc="lower right")
        ax[1].set_xlabel("time since the 0.1 in step [s]")
        fig.suptitle("Figure 10 analogue: step in height command, config vs calibrated overlay")
        fig.tight_layout()
        fig.savefig(out_dir / "figure10.png", dpi=90)
        plt.close(fig)
        names.append("figure10.png")
    return names


def report_markdown(reh: Rehearsal, figures: list[str]) -> str:
    from airspring_rt.app.design import design_checks

    cfg = reh.cfg
    lines = [f"# Commissioning report: {cfg.stand_id}", ""]
    origin = reh.origin or f"lockstep rehearsal ({reh.wall_s:.1f} s wall)"
    lines.append(f"Stand config: `{cfg.source}`; commissioning weight "
                 f"{reh.weight_n / LB_N:,.0f} lb; {origin}.")  # fmt: skip
    if cfg.sim is not None and cfg.sim.true_plant_overrides:
        lines.append("")
        lines.append("Simulated stand (`sim.true_plant`, unknown to the fits): " + ", ".join(
            f"`{k}` = {v}" for k, v in cfg.sim.true_plant_overrides))  # fmt: skip
    lines += ["", "## Programmes", "", "| programme | status | t start–end [s] | note |",
              "|---|---|---|---|"]  # fmt: skip
    for p in reh.programmes.values():
        note = p.reason if p.status != "done" else "; ".join(p.notes)
        lines.append(f"| {p.title} | **{p.status}** | {p.start_t_s:.1f}–{p.end_t_s:.1f} | "
                     f"{note} |")  # fmt: skip
    aborted = [p for p in reh.programmes.values() if p.status == "aborted"]
    if aborted:
        lines += [
            "",
            "**ABORTED:** "
            + "; ".join(f"{p.name}: {p.reason}" for p in aborted)
            + ". The data taken before the abort are in the raw data; no fit uses them.",
        ]
    if reh.fit_failures:
        lines += ["", "**Fits that failed (their constants keep the config's value):** "
                  + "; ".join(f"{k}: {v}" for k, v in reh.fit_failures.items())]  # fmt: skip
    if cav := caveats(reh.ident):
        lines += ["", "**Assumed by the fits:** "
                  + "; ".join(f"`{k}`: {v}" for k, v in cav.items())]  # fmt: skip
    has_truth = bool(reh.truth)
    lines += ["", "## Identified constants", "",
              "| constant | config | measured | U95 | moved | truth (sim) | error | test |"
              if has_truth else "| constant | config | measured | U95 | moved | test |",
              "|---|---|---|---|---|---|---|---|" if has_truth else "|---|---|---|---|---|---|"
              ]  # fmt: skip
    scores = reh.scores()
    for key, it in reh.ident.items():
        if key == "pressure_offset":
            cfgv = "0"
            moved = ""
        elif key in WRITTEN:
            old = config_value(cfg, key)
            cfgv = _fmt(key, old)
            mv = it.value / old - 1.0
            moved = f"**{mv:+.1%}**" if abs(mv) > MOVED_TOLERANCE else f"{mv:+.1%}"
        elif key == "natural_frequency":
            old = ph.operating_point(cfg, reh.weight_n).f_n_hz
            cfgv = _fmt(key, old) + " (eq. 9)"
            moved = f"{it.value / old - 1.0:+.2%}"
        else:
            cfgv, moved = "", ""
        sc = scores.get(key)
        truth = _fmt(key, sc["truth"]) if sc else ""
        err = f"{sc['rel_error']:+.3%} ({abs(sc['error']) / it.u95:.2f} U95)" if sc else ""
        cells = f"{truth} | {err} | " if has_truth else ""
        lines.append(f"| `{key}` | {cfgv} | {_fmt(key, it.value)} | ± {_fmt(key, it.u95)} | "
                     f"{moved} | {cells}{it.test} |")  # fmt: skip
    lines += [
        "",
        f"Values that moved more than {MOVED_TOLERANCE:.0%} from the config are bold. "
        "K_N and the valve capacity are referred to the configured V_H: V_H cancels from "
        "the sealed stiffness (eq. (9)) and every flow enters the gas law divided by V, so "
        "only K_N/V_H and C/V_H are identifiable, and only they matter to the controller.",
    ]
    if (fn := reh.ident.get("natural_frequency")) is not None:
        d = fn.extra
        a = reh.ident.get("spring.effective_area")
        sl = reh.ident.get("spring.area_slope")
        if a is not None and sl is not None:
            k = fits.sealed_stiffness_n_m(a.value, sl.value, cfg, d["weight_n"])
            f9 = math.sqrt(k * cfg.air.gravity_m_s2 / d["weight_n"]) / (2 * math.pi)
            lines += ["", f"Eq. (9) with the identified A_H and l: f_n = {f9:.5f} Hz; the bounce "
                      f"measured {fn.value:.5f} ± {fn.u95:.5f} Hz ({fn.value / f9 - 1:+.3%}); "
                      f"damped {d['damped_frequency_hz']:.5f} Hz, centre "
                      f"{(d['center_m'] - cfg.spring.design_height_m) / IN_M:+.4f} in, amplitude "
                      f"{d['amplitude_m'] / IN_M:.4f} in."]  # fmt: skip
    if (kn := reh.ident.get("bleed.nozzle_coefficient")) is not None:
        lines += ["", f"Nozzle: τ_N = {kn.extra['tau_N_s']:.1f} s (config "
                  f"{ph.tau_N_s(cfg):.1f} s), isentropic decay from "
                  f"{kn.extra['start_dh_m'] / IN_M:+.3f} in to {kn.extra['end_dh_m'] / IN_M:+.3f}"
                  " in with T_0 the configured air temperature (eq. (4)'s adiabatic cooling "
                  "included)."]  # fmt: skip
    if reh.calibrated is not None:
        lines += ["", "## Re-tuned gains (the paper's rules on the calibrated constants)", "",
                  "| | config | calibrated |", "|---|---|---|"]  # fmt: skip
        t_old, t_new = tuning_rows(cfg), tuning_rows(reh.calibrated)
        for gk, label in (("G_0", "G_0"), ("tau_a_s", "τ_a = τ_b [ms]"), ("G_i", "G_i"),
                          ("tau_i_s", "τ_i [ms]")):  # fmt: skip
            scale = 1e3 if gk.endswith("_s") else 1.0
            lines.append(f"| {label} | {t_old[gk] * scale:.4g} | {t_new[gk] * scale:.4g} |")
        if reh.calibrated.control.gains == "auto":
            lines += ["", "The overlay keeps `control.gains: auto`, so loading it applies these."]
        else:
            lines += ["", "**The stand config sets `control.gains: explicit`: loading the overlay "
                      "does not apply these; enter them in `control.explicit_gains` (or set "
                      "`gains: auto`).**"]  # fmt: skip
        lines += ["", "## Design checks on the calibrated config", ""]
        blockers = []
        for chk in design_checks(reh.calibrated):
            verdict = "PASS" if chk.ok else ("FAIL" if chk.blocking else "FAIL (advisory)")
            lines.append(f"- {verdict} `{chk.name}`: {chk.detail}")
            if chk.blocking and not chk.ok:
                blockers.append(chk.name)
        if blockers:
            lines += [
                "",
                "**The calibrated stand fails blocking design checks ("
                + ", ".join(blockers)
                + "): with the overlay the stand refuses to arm until the config is changed "
                "(e.g. `vehicle.weight_max` derated, or the relief raised). The commissioning "
                "does not change limits for you.**",
            ]
    checks = [c for c in (reh.before, reh.after) if c is not None]
    if checks:
        lines += [
            "",
            "## Step identification (figure 10), 0.1 in at the commissioning weight",
            "",
            "| controller | type 0 ζ | type 0 overshoot | type 1 overshoot | type 1 5 % "
            "settling | ζ 0.6–0.8 | type 1 < 2 % |",
            "|---|---|---|---|---|---|---|",
        ]
        for c in checks:
            t0, t1 = c.type0, c.type1
            m = c.meets()
            lines.append(
                f"| {c.label} | {t0.damping_ratio:.3f} | {t0.overshoot_fraction:.2%} | "
                f"{t1.overshoot_fraction:.2%} | {t1.settling_5pct_s:.2f} s | "
                f"{'yes' if m['type0_damping_0.6_0.8'] else 'NO'} | "
                f"{'yes' if m['type1_overshoot_below_2pct'] else 'NO'} |"
                if t0 is not None and t1 is not None
                else f"| {c.label} | not run: {c.refused or 'aborted'} |||||"
            )  # fmt: skip
        if reh.after is None and reh.origin:
            lines += ["", "To check the calibration: load the overlay (the operator's step), "
                      "run `step_type0` and `step_type1` again and build once more with "
                      "`--after` their results."]  # fmt: skip
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    lines += ["", reh.raw_data or "Raw data: `commissioning.mcap` (`/airspring/cycle`, "
              "`/sim/plant`, `/airspring/events`, `/commission/programme`).", ""]  # fmt: skip
    return "\n".join(lines)


def write_outputs(reh: Rehearsal, out_dir: Path) -> Path:
    import json

    figures = write_figures(reh, out_dir)
    path = out_dir / "report.md"
    path.write_text(report_markdown(reh, figures), encoding="utf-8")
    summary = {
        "programmes": [p.summary() for p in reh.programmes.values()],
        "identified": {k: {"value": v.value, "u95": v.u95, "unit": v.unit, "test": v.test,
                           "t_s": v.t_s} for k, v in reh.ident.items()},
        "scores": reh.scores(),
        "before": reh.before.type0.as_dict() if reh.before and reh.before.type0 else None,
        "steps": {c.label: {"type0": c.type0.as_dict() if c.type0 else None,
                            "type1": c.type1.as_dict() if c.type1 else None, "meets": c.meets()}
                  for c in (reh.before, reh.after) if c is not None},
        "fit_failures": reh.fit_failures,
        "fit_caveats": caveats(reh.ident),
        "overlay": str(reh.overlay_path) if reh.overlay_path else None,
        "log": reh.log,
    }  # fmt: skip
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return path
