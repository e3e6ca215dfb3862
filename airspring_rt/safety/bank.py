"""The table's run-time state and its evaluation, once per cycle.

Hot path: :meth:`InterlockBank.evaluate` does no string formatting and allocates nothing
unless an interlock changes state (an *edge*); only then are the values that tripped it
rendered. The pre-arm checks are the rows (:meth:`InterlockBank.prearm_failures`), so the
daemon, the CLI and the scenarios refuse arming for exactly the same reasons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from airspring_rt.config import IN_M, LB_KG, LB_N, PSI_PA
from airspring_rt.io import Measurements
from airspring_rt.safety.actions import Action, Arming, ClearRule, Scope
from airspring_rt.safety.estimators import Derived
from airspring_rt.safety.params import SafetyParams
from airspring_rt.safety.table import CLEAR_PREDICATES, NAMES, Interlock, Predicate, build_table


@dataclass(frozen=True, slots=True)
class InterlockEvent:
    kind: str  # "trip" | "clear"
    name: str
    t_ns: int
    action: Action
    values: tuple[tuple[str, float], ...]
    reason: str
    detail: str


def _fmt(name: str, value: float, us: bool) -> str:
    if math.isnan(value):
        for suffix in ("_n_s", "_kg_s", "_m2_s", "_pa", "_n", "_m_s", "_m"):
            if name.endswith(suffix):
                return f"{name[: -len(suffix)]}=unknown"
        return f"{name}=unknown"
    if name.endswith("_m2_s"):
        return f"{name[:-5]}={value / IN_M**2:.3g} in^2/s" if us else f"{name}={value:.3g}"
    if us:
        if name.endswith("_pa"):
            return f"{name[:-3]}={value / PSI_PA:.2f} psig"
        if name.endswith("_m_s"):
            return f"{name[:-4]}={value / IN_M:+.3f} in/s"
        if name.endswith("_m"):
            return f"{name[:-2]}={value / IN_M:+.4f} in"
        if name.endswith("_n_s"):
            return f"{name[:-4]}={value / LB_N:.0f} lb/s"
        if name.endswith("_n"):
            return f"{name[:-2]}={value / LB_N:.0f} lb"
        if name.endswith("_kg_s"):
            return f"{name[:-5]}={value / LB_KG:.4f} lb/s"
        if name.endswith("_k"):
            return f"{name[:-2]}={value:.0f} K"
    return f"{name}={value:.6g}"


def render_values(values: tuple[tuple[str, float], ...], us: bool) -> str:
    return ", ".join(_fmt(k, v, us) for k, v in values)


class InterlockBank:
    """Per row: whether its condition holds, since when, whether it is tripped (active).
    Not thread-safe; one cycle calls it."""

    def __init__(self, p: SafetyParams, table: tuple[Interlock, ...] | None = None) -> None:
        self.p = p
        self.table = table if table is not None else build_table(p)
        n = len(self.table)
        self.cond = [False] * n
        self.since_ns = [-1] * n
        self.active = [False] * n
        self.clear_since_ns = [-1] * n
        self._forced = [False] * n
        self._clear_pred: list[Predicate | None] = [
            CLEAR_PREDICATES.get(il.name) for il in self.table
        ]
        self._index = {il.name: k for k, il in enumerate(self.table)}
        # evaluate()'s per-row constants, unpacked once: (index, predicate, scope as an index
        # into (always, armed, controlling), debounce)
        scope_index = {Scope.ALWAYS: 0, Scope.ARMED: 1, Scope.CONTROLLING: 2}
        self._hot: tuple[tuple[int, Predicate, int, int], ...] = tuple(
            (k, il.predicate, scope_index[il.scope], il.debounce_ns)
            for k, il in enumerate(self.table)
        )
        self._names: tuple[str, ...] = ()
        self._highest = Action.NONE
        self._trusted = True

    # -- views ----------------------------------------------------------------------------

    @property
    def active_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def highest(self) -> Action:
        return self._highest

    @property
    def control_trusted(self) -> bool:
        """No active trip that blinds the loop or takes away its actuator."""
        return self._trusted

    def is_active(self, name: str) -> bool:
        k = self._index.get(name)
        return k is not None and self.active[k]

    def row(self, name: str) -> Interlock:
        return self.table[self._index[name]]

    def _refresh(self) -> None:
        act = [il for il, a in zip(self.table, self.active, strict=True) if a]
        self._names = tuple(il.name for il in act)
        self._highest = max((il.action for il in act), default=Action.NONE)
        self._trusted = all(il.trusts_control for il in act)

    def _event(
        self, kind: str, k: int, now_ns: int, m: Measurements, d: Derived, extra: str = ""
    ) -> InterlockEvent:
        il = self.table[k]
        vals = il.values(m, d, self.p)
        us = self.p.us_units
        if kind == "clear":
            detail = f"{il.name} cleared ({il.clear.value}); {render_values(vals, us)}"
        else:
            detail = f"{il.action.label}: {il.reason}; {render_values(vals, us)}{extra}"
        return InterlockEvent(kind, il.name, now_ns, il.action, vals, il.reason, detail)

    # -- evaluation -------------------------------------------------------------------------

    def evaluate(self, now_ns: int, m: Measurements, d: Derived) -> tuple[InterlockEvent, ...]:
        """One cycle: update conditions, debounce, trip and clear. Returns the edges.

        A row out of scope is not evaluated (its condition is false); a row whose condition is
        false and that is not active has nothing more to do (the common case, kept short)."""
        events: list[InterlockEvent] | None = None
        p = self.p
        in_scope = (True, d.armed, d.controlling)
        cond = self.cond
        since = self.since_ns
        active = self.active
        clear_since = self.clear_since_ns
        for k, predicate, scope, debounce_ns in self._hot:
            if in_scope[scope] and predicate(m, d, p):
                cond[k] = True
                if since[k] < 0:
                    since[k] = now_ns
                clear_since[k] = -1
                if not active[k] and now_ns - since[k] >= debounce_ns:
                    active[k] = True
                    events = events or []
                    events.append(self._event("trip", k, now_ns, m, d))
                continue
            if cond[k]:  # (a false condition's since is already −1: nothing to store)
                cond[k] = False
                since[k] = -1
            if not active[k]:
                continue
            il = self.table[k]
            if il.clear is not ClearRule.WHEN_CLEAR or self._forced[k]:
                continue
            cp = self._clear_pred[k]
            clear_now = cp(m, d, p) if cp is not None else True
            if not clear_now:
                clear_since[k] = -1
                continue
            if clear_since[k] < 0:
                clear_since[k] = now_ns
            if now_ns - clear_since[k] >= il.clear_ns:
                active[k] = False
                clear_since[k] = -1
                events = events or []
                events.append(self._event("clear", k, now_ns, m, d))
        if events is None:
            return ()
        self._refresh()
        return tuple(events)

    def force(self, name: str, now_ns: int, why: str) -> InterlockEvent:
        """Trip ``name`` from outside the table (a port raised): it clears only on reset."""
        k = self._index[name]
        il = self.table[k]
        self.active[k] = True
        self._forced[k] = True
        self._refresh()
        return InterlockEvent(
            "trip", name, now_ns, il.action, (), il.reason, f"{il.action.label}: {il.reason}; {why}"
        )

    def blocking_reset(self) -> tuple[str, ...]:
        """Active trips a reset cannot clear now: condition still true, or clear rule never."""
        return tuple(
            il.name
            for k, il in enumerate(self.table)
            if self.active[k]
            and (self.cond[k] or il.clear is ClearRule.NEVER)
            and il.action.latches
        )

    def reset(self, now_ns: int, m: Measurements, d: Derived) -> tuple[InterlockEvent, ...]:
        """Operator reset: clear every active on-reset trip whose condition has gone (and
        every forced one: the port is being read again)."""
        out: list[InterlockEvent] = []
        for k, il in enumerate(self.table):
            if self.active[k] and not self.cond[k] and il.clear is ClearRule.ON_RESET:
                self.active[k] = False
                self._forced[k] = False
                out.append(self._event("clear", k, now_ns, m, d))
        if out:
            self._refresh()
        return tuple(out)

    # -- pre-arm ------------------------------------------------------------------------------

    def prearm_failures(self, m: Measurements, d: Derived) -> tuple[str, ...]:
        """Every row that refuses arming now, each with its reason and values: the rows whose
        arming is ``blocks`` and whose (pre-arm) condition holds, and the active trips of
        rows whose arming is ``if_active``. Fails closed: a condition that cannot be evaluated
        (an invalid reading) is a failing one, by the rows' own predicates."""
        out: list[str] = []
        p = self.p
        us = p.us_units
        for k, il in enumerate(self.table):
            failing = False
            if il.arming is Arming.BLOCKS:
                failing = il.prearm_predicate(m, d, p) or (self.active[k] and il.action.latches)
            elif il.arming is Arming.IF_ACTIVE:
                failing = self.active[k]
            if failing:
                out.append(f"{il.name}: {il.reason}; {render_values(il.values(m, d, p), us)}")
        return tuple(out)


def row_names() -> tuple[str, ...]:
    return NAMES
