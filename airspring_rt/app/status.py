"""The daemon's status as the operator sees it: one plain dict, assembled in two pure steps.

1. :func:`loop_snapshot` runs in the control loop (on request, never every cycle): it reads
   the cycle's supervisor and interlock bank — every failing pre-arm check, why the exciter
   would be refused, and each active trip with its condition, values now and clear rule.
2. :func:`build_status` (the I/O side) joins that snapshot with the latest cycle report, the
   trip events seen (the values at the moment of the trip), loop health, the simulator's
   faults and recent messages. On the CANopen path the loop process adds each node's health
   (``nodes``: NMT state, heartbeat age, configuration phase, active EMCY codes).

Everything in the result is SI (keys carry units) and JSON-ready; ``airspringctl`` renders it
in display units (:mod:`airspring_rt.app.display`). The daemon sends it to whoever asks with
``STAND_STATUS`` as one chunked STATUSTEXT (:mod:`drivers.mavlink_link`), so nothing is cut.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from airspring_rt.safety.actions import Action, ClearRule

STATUS_VERSION = 1

_CLEAR_TEXT = {
    ClearRule.WHEN_CLEAR: "clears by itself once its condition has gone",
    ClearRule.ON_RESET: "needs `airspringctl reset` once its condition has gone",
    ClearRule.NEVER: "only a restart of the daemon clears it",
}


def _num(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def loop_snapshot(cycle: Any, now_ns: int) -> dict[str, Any]:
    """What only the loop knows, read from a :class:`~airspring_rt.cycle.ControlCycle`
    between two cycles (the loop thread calls it). Plain data."""
    bank = cycle.interlocks
    est = cycle.estimators
    d = est.d
    p = cycle.safety
    m = getattr(cycle, "_last_m", None)
    trips: list[dict[str, Any]] = []
    for k, il in enumerate(bank.table):
        if not bank.active[k]:
            continue
        values: list[tuple[str, float | None]] = []
        if m is not None:
            try:
                values = [(n, _num(v)) for n, v in il.values(m, d, p)]
            except Exception:  # a row's values must never take status down
                values = []
        holds = bool(bank.cond[k])
        if il.clear is ClearRule.NEVER:
            reset = "no: only a restart clears it"
        elif il.clear is ClearRule.WHEN_CLEAR:
            reset = "not needed: it clears by itself" if not holds else "no: condition holds"
        else:
            reset = "yes" if not holds else "no: condition still holds"
        trips.append(
            {
                "name": il.name,
                "action": il.action.label,
                "latches": bool(il.action.latches),
                "reason": il.reason,
                "condition_holds": holds,
                "clear_rule": il.clear.value,
                "clear_text": _CLEAR_TEXT[il.clear],
                "reset_possible": reset,
                "values_now": values,
            }
        )
    sup = getattr(cycle, "_sup", None)
    exciter_why = ""
    if sup is not None:
        try:
            exciter_why = sup.exciter_refusal(d, p, bank)
        except Exception as exc:  # pragma: no cover - defensive
            exciter_why = f"unknown ({type(exc).__name__})"
    prearm = list(cycle.prearm_failures())
    return {
        "t_ns": now_ns,
        "state": cycle.state.value,
        "mode": cycle.mode.value,
        "prearm_failures": prearm,
        "exciter_refusal": exciter_why,
        "exciter_requested": bool(getattr(sup, "exciter_requested", False)),
        "latched_action": getattr(getattr(sup, "latched", Action.NONE), "label", "none"),
        "trips": trips,
        "height_target_m": float(cycle.target_m),
        "weight_rate_n_s": float(cycle.weight_rate_n_s),
        "personnel": {
            "pressure_unproven": bool(d.pressure_unproven),
            "pressure_bound_pa": _num(d.pressure_bound_pa),
            "personnel_pressure_pa": float(p.personnel_pressure_pa),
        },
        "us_units": bool(p.us_units),
    }


def safe_loop_snapshot(cycle: Any, now_ns: int) -> dict[str, Any]:
    """:func:`loop_snapshot` that never raises into the control loop: a failure becomes a
    snapshot that says so (status then shows the checks as unknown)."""
    try:
        return loop_snapshot(cycle, now_ns)
    except Exception as exc:
        why = f"status snapshot failed: {type(exc).__name__}: {exc}"
        return {"t_ns": now_ns, "prearm_failures": [why], "exciter_refusal": why, "trips": []}


def check_name(text: str) -> str:
    """'supply_pressure: ...; p=...' -> 'supply_pressure'."""
    head = text.split(":", 1)[0].strip()
    return head if head and " " not in head else "check"


def build_status(
    report: Mapping[str, Any] | None,
    snapshot: Mapping[str, Any] | None,
    *,
    stand_id: str,
    config_source: str,
    trip_events: Mapping[str, Mapping[str, Any]] | None = None,
    messages: Sequence[Mapping[str, Any]] = (),
    loop: Mapping[str, Any] | None = None,
    sim_faults: Mapping[str, float] | None = None,
    sim_inputs: Mapping[str, bool] | None = None,
    recording: bool | None = None,
    display_units: str = "us",
    design_window_m: float | None = None,
    design_height_m: float | None = None,
) -> dict[str, Any]:
    """The status dict (see the module doc). ``report`` is a ``report_view`` mapping of the
    latest :class:`~airspring_rt.cycle.CycleReport`; ``trip_events`` the last trip event per
    active trip name (``detail``, ``t_ns``); ``loop`` the runner's health figures."""
    r = report or {}
    snap = snapshot or {}

    def val(k: str) -> Any:
        v = r.get(k)
        return getattr(v, "value", v)

    state = val("state") or snap.get("state") or "unknown"
    trips_out: list[dict[str, Any]] = []
    events = trip_events or {}
    for t in snap.get("trips", []):
        entry = dict(t)
        ev = events.get(t["name"])
        if ev is not None:
            entry["tripped_detail"] = ev.get("detail", "")
            entry["tripped_t_ns"] = ev.get("t_ns")
            if ev.get("advice"):
                entry["advice"] = ev["advice"]
        trips_out.append(entry)
    known = {t["name"] for t in trips_out}
    for name in val("trips") or ():  # the report is newer than the snapshot
        if name not in known:
            ev = events.get(name, {})
            trips_out.append({"name": name, "tripped_detail": ev.get("detail", ""),
                              "reason": "", "clear_text": "", "values_now": []})  # fmt: skip
    active = [t for t in trips_out if t.get("condition_holds", True)]
    latched = [t for t in trips_out if not t.get("condition_holds", True)]
    armed = state == "armed"
    prearm = list(snap.get("prearm_failures", []))
    if state == "armed":
        ready = {"ready": True, "why_not": []}
    else:
        ready = {"ready": not prearm and state == "disarmed", "why_not": prearm}
        if state == "fault":
            ready["why_not"] = [
                "state fault: `airspringctl reset` first (it never arms)",
                *prearm,
            ]
    exc_why = str(snap.get("exciter_refusal", ""))
    exciter = {
        "enabled": bool(val("exciter_enabled")),
        "requested": bool(val("exciter_requested")),
        "permitted_now": exc_why == "",
        "why_not": exc_why,
    }
    h0 = design_height_m if design_height_m is not None else 0.0
    tgt, act = _num(val("height_target_m")), _num(val("height_command_m"))
    setpoint = {  # relative to the design height H, as the operator commands it
        "target_m": None if tgt is None else tgt - h0,
        "active_m": None if act is None else act - h0,
        "error_m": _num(val("height_error_m")),
        "exciter_window_m": design_window_m,
    }
    weight = {
        "announced_rate_n_s": _num(val("weight_rate_n_s")),
        "estimated_rate_n_s": _num(val("weight_rate_estimate_n_s")),
        "estimate_n": _num(val("weight_estimate_n")),
    }
    measurements = {
        "height_m": _num(val("height_m")),
        "pressure_gauge_pa": _num(val("pressure_gauge_pa")),
        "supply_pressure_gauge_pa": _num(val("supply_pressure_gauge_pa")),
        "valve_command": _num(val("valve_command")),
        "valve_position": _num(val("valve_position")),
        "bleed_open": val("bleed_open"),
        "isolation_open": val("isolation_open"),
        "leak_m2_s": _num(val("leak_m2_s")),
        "gas_temperature_k": _num(val("gas_temperature_k")),
        "bounce_amplitude_m": _num(val("bounce_amplitude_m")),
    }
    fault_cause: list[str] = []
    if state == "fault":
        fault_cause = [
            f"{t['name']}: {t.get('tripped_detail') or t.get('reason', '')}" for t in trips_out
        ]
        if not fault_cause:
            last_trip = next((m for m in reversed(messages) if m.get("kind") == "trip"), None)
            if last_trip is not None:
                fault_cause = [f"{last_trip.get('name')}: {last_trip.get('detail')} (cleared)"]
    return {
        "version": STATUS_VERSION,
        "stand_id": stand_id,
        "config": config_source,
        "display_units": display_units,
        "state": state,
        "armed": armed,
        "mode": val("mode") or snap.get("mode"),
        "safety_action": val("safety_action"),
        "reaction": val("reaction"),
        "latched_action": snap.get("latched_action", "none"),
        "fault_cause": fault_cause,
        "trips_active": active,
        "trips_latched": latched,
        "ready_to_arm": ready,
        "exciter": exciter,
        "setpoint": setpoint,
        "weight": weight,
        "measurements": measurements,
        "personnel": snap.get("personnel"),
        "nodes": snap.get("nodes"),
        "lift_phase": val("lift_phase"),
        "saturated": val("saturated"),
        "sim": None
        if sim_faults is None
        else {"faults": dict(sim_faults), "inputs": dict(sim_inputs or {})},
        "loop": dict(loop or {}),
        "recording": recording,
        "messages": [dict(m) for m in messages],
        "snapshot_age_ms": None
        if not snap or r.get("t_ns") is None
        else max(0.0, (int(r["t_ns"]) - int(snap["t_ns"])) * 1e-6),
    }


def fit_status(status: dict[str, Any], prefix: str, max_bytes: int) -> str:
    """``prefix`` + the status as JSON, never longer than ``max_bytes`` (what one chunked
    STATUSTEXT carries whole): when it would be, the bulkiest parts go first — the messages,
    then each trip's live values and clear text — and ``"shortened"`` says what went, so the
    client always gets valid JSON (a cut text would read as an unreachable daemon)."""

    def dump(st: dict[str, Any]) -> str:
        return prefix + json.dumps(st, separators=(",", ":"), default=str)

    text = dump(status)
    if len(text.encode("ascii", "replace")) <= max_bytes:
        return text
    st = dict(status)
    dropped: list[str] = []
    steps: list[tuple[str, Callable[[dict[str, Any]], None]]] = [
        ("messages", lambda s: s.update(messages=s.get("messages", [])[-3:])),
        ("trip values", lambda s: _strip_trips(s, ("values_now",))),
        ("trip clear texts", lambda s: _strip_trips(s, ("clear_text", "values_now", "advice"))),
        ("loop details", lambda s: s.update(loop={k: v for k, v in (s.get("loop") or {}).items()
                                                  if not isinstance(v, dict)})),
        ("pre-arm details", lambda s: s.update(ready_to_arm={
            "ready": (s.get("ready_to_arm") or {}).get("ready"),
            "why_not": [check_name(str(w)) for w in
                        (s.get("ready_to_arm") or {}).get("why_not", [])]})),
        ("trip reasons", lambda s: _strip_trips(s, ("reason", "tripped_detail", "clear_text",
                                                    "values_now", "advice"))),
    ]  # fmt: skip
    for what, step in steps:
        step(st)
        dropped.append(what)
        st["shortened"] = list(dropped)
        text = dump(st)
        if len(text.encode("ascii", "replace")) <= max_bytes:
            return text
    minimal = {k: st.get(k) for k in ("stand_id", "config", "state", "mode", "fault_cause")}
    minimal["trips_active"] = [t.get("name") for t in st.get("trips_active", [])]
    minimal["trips_latched"] = [t.get("name") for t in st.get("trips_latched", [])]
    minimal["shortened"] = [*dropped, "everything but state and trip names"]
    return dump(minimal)


def _strip_trips(st: dict[str, Any], keys: tuple[str, ...]) -> None:
    for group in ("trips_active", "trips_latched"):
        st[group] = [{k: v for k, v in t.items() if k not in keys} for t in st.get(group, [])]


class StatusDesk:
    """The I/O side's bookkeeping for status (not thread-safe; the consumer thread owns it):
    the last trip event of each active trip, the recent messages, the pending requests.

    Status is read-only and answered unsigned, and a request of a few dozen bytes gets up to
    12.8 kB back: an amplifier for anyone who can send a datagram with a forged source. So
    :meth:`admit` rations answers with token buckets, :data:`PER_PEER_PER_S` per address
    (``airspringctl watch`` polls at most 10 a second) and :data:`TOTAL_PER_S` in all; a
    request beyond them gets a short refusal, and is counted (``refused``)."""

    MAX_MESSAGES = 12
    SNAPSHOT_WAIT_NS = 300_000_000  # answer with the older snapshot after this long
    PER_PEER_PER_S = 12.0
    TOTAL_PER_S = 60.0
    MAX_PEERS = 256  # buckets kept (the oldest forgotten first)

    def __init__(self) -> None:
        self.trip_events: dict[str, dict[str, Any]] = {}
        self.messages: list[dict[str, Any]] = []
        self.waiting: list[tuple[Any, int]] = []  # (request, asked at, monotonic ns)
        self.refused = 0  # status requests refused by the rate limits
        self._buckets: dict[Any, tuple[float, int]] = {}  # peer -> (tokens, at ns)
        self._total: tuple[float, int] = (self.TOTAL_PER_S, -1)

    @staticmethod
    def _take(
        bucket: tuple[float, int], rate: float, now_ns: int
    ) -> tuple[bool, tuple[float, int]]:
        tokens, at = bucket
        if at >= 0:
            tokens = min(rate, tokens + (now_ns - at) * 1e-9 * rate)
        if tokens >= 1.0:
            return True, (tokens - 1.0, now_ns)
        return False, (tokens, now_ns)

    def admit(self, peer: Any, now_ns: int) -> bool:
        """Whether a status request from ``peer`` may be answered now (False: refuse it)."""
        ok, bucket = self._take(
            self._buckets.get(peer, (self.PER_PEER_PER_S, -1)), self.PER_PEER_PER_S, now_ns
        )
        self._buckets.pop(peer, None)
        self._buckets[peer] = bucket  # most recent last
        if len(self._buckets) > self.MAX_PEERS:
            del self._buckets[next(iter(self._buckets))]
        if ok:
            ok, self._total = self._take(self._total, self.TOTAL_PER_S, now_ns)
        if not ok:
            self.refused += 1
        return ok

    def note_event(self, t_ns: int, wall_ns: int, kind: str, name: str, detail: str) -> None:
        if kind == "trip":
            self.trip_events[name] = {"t_ns": t_ns, "detail": detail}
        elif kind == "clear":
            self.trip_events.pop(name, None)
        elif kind == "advice" and name in self.trip_events:  # what the trip suggests
            self.trip_events[name]["advice"] = detail
        if kind in ("trip", "clear", "refused", "withdrawn", "warning", "advice", "sim", "state"):
            self.messages.append(
                {"wall_time_ns": wall_ns, "kind": kind, "name": name, "detail": detail}
            )
            del self.messages[: -self.MAX_MESSAGES]

    def ask(self, request: Any, now_ns: int) -> None:
        self.waiting.append((request, now_ns))

    def due(self, snapshot_t_ns: int, now_ns: int) -> list[Any]:
        """The requests to answer now: the loop has taken a snapshot since they were asked
        (same monotonic clock), or they have waited too long; the others keep waiting."""
        if not self.waiting:
            return []
        out = []
        keep = []
        for r, t in self.waiting:
            if t <= snapshot_t_ns or now_ns - t >= self.SNAPSHOT_WAIT_NS:
                out.append(r)
            else:
                keep.append((r, t))
        self.waiting = keep
        return out

    def needs_snapshot(self, snapshot_t_ns: int, asked_ns: int, now_ns: int) -> bool:
        """Whether to ask the loop for a snapshot now: a request waits for one newer than the
        last, and none is on its way (asked at ``asked_ns``, not yet answered, and not given
        up after :data:`SNAPSHOT_WAIT_NS`). One snapshot answers every request asked before
        it, so a burst of requests costs the loop one snapshot, not one each."""
        if not any(t > snapshot_t_ns for _, t in self.waiting):
            return False
        on_its_way = snapshot_t_ns < asked_ns and now_ns - asked_ns < self.SNAPSHOT_WAIT_NS
        return not on_its_way
