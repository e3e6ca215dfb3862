"""The supervisor: arming, the latched fault, the exciter permission (LinuxCNC ``estop_latch``,
PX4 commander's arming checks).

The state machine is data: :data:`TRANSITIONS` maps (state, event) to a :class:`Transition`
(the next state, the guard that must pass, what a refusal says). It is total over
``State × Event`` (the tests check every pair) and ``docs/SAFETY.md`` prints it.

* Start is always ``disarmed``.
* ``arm`` runs the pre-arm checks (the interlock rows whose arming rule blocks, plus the
  blocking design checks: :meth:`airspring_rt.safety.bank.InterlockBank.prearm_failures`); a
  refusal names every failing one.
* Any trip whose action latches (hold, land, vent) moves every state to ``fault``; the outputs
  then follow the latched action (the highest seen since the fault began), shaped by the
  situation (:func:`airspring_rt.safety.actions.choose_reaction`).
* ``reset`` leaves ``fault`` for ``disarmed`` only when no trip is active and the outputs are
  already the vent state, so a reset never changes an output: it never arms, never moves a
  set-point and never opens a valve (from a *hold*, the operator disarms first, which vents).
* The exciter is a separate permission: granted on request only while armed, inside the
  exciter window and with no active trip of withdraw_exciter or above; any such trip withdraws
  it and the operator must ask again.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from airspring_rt.config import IN_M
from airspring_rt.safety.actions import Action
from airspring_rt.safety.bank import InterlockBank
from airspring_rt.safety.estimators import Derived
from airspring_rt.safety.params import SafetyParams


class State(enum.StrEnum):
    DISARMED = "disarmed"
    ARMED = "armed"
    FAULT = "fault"


class Event(enum.StrEnum):
    ARM = "arm"
    DISARM = "disarm"
    TRIP = "trip"  # an interlock with action hold or vent became active
    RESET = "reset"


class Guard(enum.StrEnum):
    NONE = "none"
    PREARM = "prearm"  # every pre-arm check passes
    RESET_ALLOWED = "reset_allowed"  # no trip active, outputs already vented


@dataclass(frozen=True, slots=True)
class Transition:
    target: State
    guard: Guard = Guard.NONE
    refusal: str = ""  # non-empty: the event is refused in this state, with this reason

    @property
    def refused(self) -> bool:
        return bool(self.refusal)


_D, _A, _F = State.DISARMED, State.ARMED, State.FAULT

TRANSITIONS: dict[tuple[State, Event], Transition] = {
    (_D, Event.ARM): Transition(_A, Guard.PREARM),
    (_D, Event.DISARM): Transition(_D),
    (_D, Event.TRIP): Transition(_F),
    (_D, Event.RESET): Transition(_D),  # nothing to reset
    (_A, Event.ARM): Transition(_A, refusal="already armed"),
    (_A, Event.DISARM): Transition(_D),
    (_A, Event.TRIP): Transition(_F),
    (_A, Event.RESET): Transition(_A),  # nothing to reset; never disarms or re-arms
    (_F, Event.ARM): Transition(_F, refusal="in fault: reset first"),
    (_F, Event.DISARM): Transition(_F),  # stays latched; a hold becomes a vent
    (_F, Event.TRIP): Transition(_F),
    (_F, Event.RESET): Transition(_D, Guard.RESET_ALLOWED),
}


def next_state(state: State, event: Event, guard_ok: bool) -> State:
    """The table, applied: a refused event or a failed guard leaves the state unchanged."""
    tr = TRANSITIONS[(state, event)]
    if tr.refused or (tr.guard is not Guard.NONE and not guard_ok):
        return state
    return tr.target


# -- the supervisor's run-time state --------------------------------------------------------


@dataclass
class Supervisor:
    """State, latched reaction and exciter permission. One cycle mutates it."""

    state: State = State.DISARMED
    latched: Action = Action.NONE  # reaction latched while in fault (hold or vent)
    exciter_requested: bool = False

    def fire(self, event: Event, guard_ok: bool = True) -> State:
        old = self.state
        self.state = next_state(old, event, guard_ok)
        if self.state is State.FAULT and event is Event.TRIP:
            self.exciter_requested = False
        if self.state is not State.ARMED:
            self.exciter_requested = False
        if old is State.FAULT and self.state is not State.FAULT:
            self.latched = Action.NONE
        return self.state

    def trip(self, action: Action) -> None:
        if action.latches:
            self.fire(Event.TRIP)
            self.latched = max(self.latched, action)

    def action(self, bank_highest: Action) -> Action:
        """The action the outputs follow now (before the situation shapes it)."""
        if self.state is State.FAULT:
            return max(self.latched, bank_highest)
        return bank_highest

    def exciter_refusal(self, d: Derived, p: SafetyParams, bank: InterlockBank) -> str:
        """Why an exciter request cannot be granted now ('' if it can)."""
        if self.state is not State.ARMED:
            return f"exciter needs the stand armed (state {self.state.value})"
        if math.isnan(d.dh_m) or abs(d.dh_m) > p.exciter_window_m:
            return (
                f"exciter_window: height {d.dh_m / IN_M:+.3f} in outside "
                f"±{p.exciter_window_m / IN_M:.3f} in"
            )
        if bank.highest >= Action.WITHDRAW_EXCITER:
            return "active trips: " + ", ".join(bank.active_names)
        return ""
