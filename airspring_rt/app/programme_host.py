"""Commissioning programmes run by the daemon (the I/O process) on the live stand.

The I/O process sees every cycle report in order (:meth:`Daemon.subscribe`); a
:class:`ProgrammeHost` feeds them to a :class:`~airspring_rt.programmes.ProgrammeRunner` and
puts the commands it returns on the loop's command ring, the path and the bounds of an
operator's command (source ``programme:NAME``; a refusal by the cycle aborts the programme).
So the programme runs on the loop's own clock (report ``t_ns``), whatever the I/O side's
latency. Requests come over MAVLink as ``STAND_PROGRAMME`` (:mod:`drivers.mavlink_link`):

======== ==================================================================================
p1       1 start, 0 abort, 2 input (p3: the answer to the programme's prompt, SI)
p2       index in :data:`drivers.mavlink_link.PROGRAMME_NAMES` (start)
p3..p7   the programme's arguments, SI, 0 = its default (:data:`ARGUMENTS`)
======== ==================================================================================

A start is refused (the reason in the ACK) when the programme's own preconditions fail
(armed, type 0/1, inside the exciter window, exciter off, no trip) or its arguments are out
of range. A disarm or any trip above warn aborts it (partial data kept, "aborted" with the
reason, the mode it found restored). When a programme ends, its fits
(:func:`airspring_rt.app.commission.identify`) run in a worker thread (never in the report
path) and ``summary.json`` + ``traces.json`` are written into ``RESULT_DIR/<time>-<name>/``;
``status`` shows the progress and the last result, ``airspringctl commission result`` copies
it and draws the figure.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from airspring_rt.commands import Command, Mode
from airspring_rt.config import StandConfig
from airspring_rt.cycle import CycleReport
from airspring_rt.programmes import (
    AreaSlope,
    BleedNozzle,
    EffectiveArea,
    EffectiveAreaDrain,
    Programme,
    ProgrammeRunner,
    SealedBounce,
    StepResponse,
    ValveGain,
)
from airspring_rt.programmes.stand_tests import SquareStep

__all__ = ["ARGUMENTS", "BUILDERS", "ProgrammeHost", "build_programme"]

Args = Sequence[float]


def _opt(x: float) -> float | None:
    return None if x == 0.0 else x


def _dur(x: float, default: float, what: str, hi: float = 600.0) -> float:
    if x == 0.0:
        return default
    if not 0.5 <= x <= hi:
        raise ValueError(f"{what} {x:g} s outside 0.5 .. {hi:g} s")
    return x


def _bounce(cfg: StandConfig, a: Args) -> Programme:
    return SealedBounce(
        cfg,
        weight_n=_opt(a[0]),
        amplitude_m=a[1] or 0.06 * 0.0254,
        decay_s=_dur(a[2], 20.0, "decay"),
    )


def _nozzle(cfg: StandConfig, a: Args) -> Programme:
    return BleedNozzle(cfg, from_m=a[1], to_m=a[2] or 0.22 * 0.0254)


def _valve(cfg: StandConfig, a: Args) -> Programme:
    return ValveGain(cfg, step_m=a[1] or 0.05 * 0.0254)


def _slope(cfg: StandConfig, a: Args) -> Programme:
    return AreaSlope(cfg, weight_n=_opt(a[0]))


def _area(cfg: StandConfig, a: Args) -> Programme:
    return EffectiveArea(cfg, weights_n=[w for w in a if w != 0.0])


def _drain(cfg: StandConfig, a: Args) -> Programme:
    if a[0] == 0.0:
        raise ValueError("give the drain rate (weight per second)")
    return EffectiveAreaDrain(cfg, rate_n_s=-abs(a[0]), duration_s=_dur(a[1], 15.0, "drain"))


def _step(mode: Mode) -> Callable[[StandConfig, Args], Programme]:
    def build(cfg: StandConfig, a: Args) -> Programme:
        return StepResponse(cfg, mode=mode, size_m=a[1] or 0.1 * 0.0254)

    return build


def _square(cfg: StandConfig, a: Args) -> Programme:
    cycles = a[1] if a[1] != 0.0 else 3.0
    if cycles != int(cycles):
        raise ValueError(f"cycles {cycles:g} is not a whole number")
    return SquareStep(cfg, period_s=a[0], cycles=int(cycles), size_m=a[2])


#: name -> builder(cfg, p3..p7); the order of drivers.mavlink_link.PROGRAMME_NAMES
BUILDERS: dict[str, Callable[[StandConfig, Args], Programme]] = {
    "sealed_bounce": _bounce,
    "bleed_nozzle": _nozzle,
    "valve_gain": _valve,
    "area_slope": _slope,
    "effective_area": _area,
    "step_type0": _step(Mode.TYPE0),
    "step_type1": _step(Mode.TYPE1),
    "square_step": _square,
    "effective_area_drain": _drain,
}

#: What p3..p7 mean for each programme (SI; 0 = the default), for the docs and the CLI.
ARGUMENTS: dict[str, tuple[str, ...]] = {
    "sealed_bounce": ("weight_n (0: asked)", "amplitude_m", "decay_s"),
    "bleed_nozzle": ("-", "from_m (above H)", "to_m (below H)"),
    "valve_gain": ("-", "step_m"),
    "area_slope": ("weight_n (0: asked)",),
    "effective_area": ("weight_n", "weight_n", "weight_n", "weight_n", "weight_n"),
    "step_type0": ("-", "size_m"),
    "step_type1": ("-", "size_m"),
    "square_step": ("period_s", "cycles", "size_m"),
    "effective_area_drain": ("rate_n_s (drain, N/s)", "duration_s"),
}


def build_programme(cfg: StandConfig, name: str, args: Args) -> Programme | str:
    """The programme, or why its arguments are refused."""
    build = BUILDERS.get(name)
    if build is None:
        return f"unknown programme {name!r} (known: {', '.join(BUILDERS)})"
    a = [float(x) for x in args][:5]
    a += [0.0] * (5 - len(a))
    if not all(math.isfinite(x) for x in a):
        return f"{name}: every argument must be finite"
    try:
        return build(cfg, a)
    except ValueError as exc:
        return f"{name} refused: {exc}"


def _jsonable(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "tolist"):
        return _jsonable(x.tolist())
    return x


class ProgrammeHost:
    """The daemon's programme runner: fed every report, sends the programmes' commands."""

    def __init__(
        self,
        cfg: Callable[[], StandConfig],
        send: Callable[[Command], bool],
        result_root: Callable[[], Path],
        log: Any,
    ) -> None:
        self._cfg = cfg  # the daemon's config in force (a reload swaps it while disarmed)
        self._send = send
        self._result_root = result_root
        self.log = log
        self.runner = ProgrammeRunner()
        self.last: CycleReport | None = None
        self._lock = threading.Lock()
        self.result: dict[str, Any] | None = None  # the last ended programme's result
        self._workers: list[threading.Thread] = []
        # the last completed result of each programme this session (under the config in
        # force when it ran): identification uses all of them together
        self.session: dict[str, Programme] = {}
        self._session_cfg: StandConfig | None = None

    @property
    def cfg(self) -> StandConfig:
        return self._cfg()

    # -- the report path (I/O process, every cycle; must not block) -----------------------

    def on_report(self, r: CycleReport, late_ns: int = 0) -> None:
        self.last = r
        prog = self.runner.active
        if prog is None:
            return
        for c in self.runner.on_report(r):
            if not self._send(c):
                self.runner.abort("controller busy: command queue full")
                self.log.warning("programme", name=prog.name, refused=c.kind.value)
        if prog.finished:
            self._ended(prog)

    # -- requests (STAND_PROGRAMME) --------------------------------------------------------

    def request(self, action: str, name: str, args: Args) -> tuple[bool, str]:
        """Start / abort / input: (accepted, reason)."""
        if action == "abort":
            why = self.runner.abort("aborted by the operator")
            return (not why, why or "aborting")
        if action == "input":
            why = self.runner.provide(float(args[0]) if args else math.nan)
            return (not why, why or "value taken")
        built = build_programme(self.cfg, name, args)
        if isinstance(built, str):
            return False, built
        if self.last is None:
            return False, f"{name} refused: no cycle report yet"
        why = self.runner.start(built, self.last)
        if why:
            if built.finished:  # refused by its preconditions: the result says why
                self._ended(built)
            return False, why
        self.log.info("programme", name=built.name, started=True)
        return True, f"{built.name} started"

    def status(self) -> dict[str, Any]:
        st = self.runner.status()
        with self._lock:
            st["result"] = self.result
        return _jsonable(st)  # type: ignore[no-any-return]

    def wait_idle(self, timeout_s: float = 10.0) -> None:
        """Until the result workers are done (at stop)."""
        for w in self._workers:
            w.join(timeout_s)

    # -- the end: fits and files in a worker ----------------------------------------------

    def _ended(self, prog: Programme) -> None:
        self.log.info("programme", name=prog.name, status=prog.status, reason=prog.reason)
        with self._lock:
            self.result = {
                "programme": prog.name,
                "status": prog.status,
                "reason": prog.reason,
                "fits": {},
                "dir": None,
                "state": "fitting",
            }
        if prog.status == "refused":
            with self._lock:
                self.result["state"] = "refused"
            return
        cfg = self.cfg
        with self._lock:
            if self._session_cfg is not cfg:  # a reload: results under another config
                self.session = {}
                self._session_cfg = cfg
            if prog.status == "done":
                self.session[prog.name] = prog
            session = dict(self.session)
        w = threading.Thread(target=self._finish, args=(prog, session), name="programme-result")
        w.daemon = True
        self._workers = [x for x in self._workers if x.is_alive()] + [w]
        w.start()

    def _finish(self, prog: Programme, session: dict[str, Programme]) -> None:
        try:
            res = self._result(prog, session)
        except Exception as exc:  # a result that cannot be written must not end the daemon
            self.log.warning("programme result", name=prog.name, error=f"{exc}")
            res = {"state": f"failed: {type(exc).__name__}: {exc}"}
        with self._lock:
            if self.result is not None and self.result.get("programme") == prog.name:
                self.result.update(res)

    def _result(self, prog: Programme, session: dict[str, Programme]) -> dict[str, Any]:
        from airspring_rt import physics as ph
        from airspring_rt.app.commission import (
            FIT_PROGRAMME,
            WRITTEN,
            caveats,
            config_value,
            identify,
        )

        failures: dict[str, str] = {}
        ident = identify(self.cfg, session, failures) if prog.status == "done" else {}
        fits_out: dict[str, Any] = {}
        for key, it in ident.items():
            entry: dict[str, Any] = {"value": it.value, "u95": it.u95, "unit": it.unit,
                                     "test": it.test, "note": it.note}  # fmt: skip
            if key in WRITTEN:
                entry["config"] = config_value(self.cfg, key)
            if key == "natural_frequency":
                w = it.extra.get("weight_n")
                if w:
                    entry["config"] = ph.operating_point(self.cfg, w).f_n_hz
            if "meets" in it.extra:
                entry["target"] = it.extra["target"]
                entry["meets"] = it.extra["meets"]
            fits_out[key] = entry
        # this programme's fits (and those it completed, e.g. the valve capacity once K_N is
        # known); the others of the session under session_fits
        mine = {k: v for k, v in fits_out.items() if v["test"] == prog.name}
        failures = {k: v for k, v in failures.items() if FIT_PROGRAMME.get(k) == prog.name}
        summary = prog.summary()
        summary["fits"] = mine
        summary["fit_failures"] = failures
        summary["fit_caveats"] = {k: v for k, v in caveats(ident).items() if k in mine}
        summary["session_fits"] = {k: v for k, v in fits_out.items() if k not in mine}
        summary["session_programmes"] = sorted(session)
        summary["ended_utc"] = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        summary["stand_id"] = self.cfg.stand_id
        src = Path(self.cfg.source)
        summary["config"] = str(src.resolve()) if src.is_file() else str(src)
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        out = self._result_root() / f"{stamp}-{prog.name}"
        n = 1
        while out.exists():  # the same programme twice in one second (lockstep)
            n += 1
            out = self._result_root() / f"{stamp}-{prog.name}-{n}"
        out.mkdir(parents=True)
        (out / "summary.json").write_text(
            json.dumps(_jsonable(summary), indent=2) + "\n", encoding="utf-8"
        )
        traces = [{"tag": t.tag, "meta": t.meta, "cols": t.cols} for t in prog.traces]
        (out / "traces.json").write_text(json.dumps(_jsonable(traces)), encoding="utf-8")
        extra: dict[str, Any] = {}
        halves = summary.get("half_periods_s")
        if halves:  # the lists are in summary.json; status stays short (one STATUSTEXT)
            extra["half_period_s"] = {"n": len(halves), "min": min(halves), "max": max(halves),
                                      "mean": math.fsum(halves) / len(halves)}  # fmt: skip
        return {"fits": mine, "fit_failures": failures, "fit_caveats": summary["fit_caveats"],
                "dir": str(out), "state": "written", "notes": summary["notes"],
                **extra}  # fmt: skip
