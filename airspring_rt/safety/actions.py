"""Actions, clear rules, scopes, and the reactions that shape the outputs.

An interlock row declares an :class:`Action` (what its trip asks for); the highest active
action wins (PX4's failsafe). What the outputs then *do* is a :class:`Reaction`, chosen from
the action **and the situation** (:class:`Context`) by :func:`choose_reaction`, whose rules
are the table :data:`CONTEXT_RULES` (``docs/SAFETY.md`` prints it). Two examples of why the
situation matters, both found on the stand's own scenarios:

* *hold* seals the spring. With the weight falling (a drain), a sealed spring carries less
  weight at the same air mass and the vehicle rises onto the upper stop. So a hold during a
  drain keeps controlling (the valve is only asked to shut further as the weight falls) and
  seals once the weight has stopped falling.
* *land* lets the bleed bring the vehicle down (the descent speed is bounded by the nozzle:
  ḣ = −K_N R T/(g A_W), 2.2 mm/s at 80 °F whatever the weight) while the bounce damper takes
  the energy out of any oscillation first, so the vehicle does not strike its stop at the
  oscillation's speed. It needs a trusted control path (height, pressure, valve, nodes, loop);
  without one it is a plain vent.

De-energised outputs are the vent state (:meth:`airspring_rt.io.Outputs.safe`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from airspring_rt.io import Outputs


class Action(enum.IntEnum):
    """Ordered: the highest active action wins."""

    NONE = 0
    WARN = 1  # tell the test director; nothing changes
    WITHDRAW_EXCITER = 2  # exciter permission withdrawn (the request is cancelled)
    DAMP = 3  # exciter withdrawn and the bounce damper engaged; control continues
    HOLD = 4  # spring sealed: supply and isolation closed, bleed closed; latched fault
    LAND = 5  # bleed open, exciter off, damper (isolation open) while it bounces; latched
    VENT = 6  # de-energised: isolation and valve closed, bleed open, exciter off; latched

    @property
    def label(self) -> str:
        return self.name.lower()

    @property
    def latches(self) -> bool:
        """Trips of this action move the stand to ``fault``."""
        return self >= Action.HOLD


class ClearRule(enum.StrEnum):
    WHEN_CLEAR = "when_clear"  # the trip ends when its condition has gone (after clear time)
    ON_RESET = "on_reset"  # the trip ends on an operator reset once its condition has gone
    NEVER = "never"  # only a restart of the daemon ends it


class Scope(enum.StrEnum):
    ALWAYS = "always"  # evaluated in every state (once the I/O is up)
    ARMED = "armed"  # evaluated only while armed
    CONTROLLING = "controlling"  # only while the loop controls (armed, type 0/1, or in a
    # reaction that keeps controlling)


class Arming(enum.StrEnum):
    """What a row means to the pre-arm checks."""

    BLOCKS = "blocks"  # its condition (evaluated now, whatever the scope) refuses arming
    IF_ACTIVE = "if_active"  # only an active trip of it refuses arming
    NO = "no"  # no bearing on arming (the condition needs the loop running)


class Reaction(enum.StrEnum):
    """What the outputs do. ``controlling`` reactions run the controller."""

    CONTROL = "control"
    CONTROL_NO_EXCITER = "control_no_exciter"
    DAMP = "damp"
    HOLD = "hold"
    LAND = "land"
    VENT = "vent"

    @property
    def controlling(self) -> bool:
        return self in (Reaction.CONTROL, Reaction.CONTROL_NO_EXCITER, Reaction.DAMP)


#: The outputs of the reactions that do not run the controller (LAND adds the damper's valve
#: opening and the isolation valve while it damps: :func:`isolation_open`).
HOLD_OUTPUTS = Outputs(
    valve_opening=0.0, valve_enable=False, bleed_energised=True, exciter_enable=False,
    beacon=True, supply_isolation_open=False,
)  # fmt: skip
LAND_OUTPUTS = Outputs(
    valve_opening=0.0, valve_enable=False, bleed_energised=False, exciter_enable=False,
    beacon=True, supply_isolation_open=False,
)  # fmt: skip
VENT_OUTPUTS = Outputs.safe()

#: What each action asks for when no context rule applies.
BASE_REACTION: dict[Action, Reaction] = {
    Action.NONE: Reaction.CONTROL,
    Action.WARN: Reaction.CONTROL,
    Action.WITHDRAW_EXCITER: Reaction.CONTROL_NO_EXCITER,
    Action.DAMP: Reaction.DAMP,
    Action.HOLD: Reaction.HOLD,
    Action.LAND: Reaction.LAND,
    Action.VENT: Reaction.VENT,
}


@dataclass(slots=True)
class Context:
    """The situation a reaction is chosen in (filled by the estimators each cycle)."""

    weight_falling: bool = False  # announced or estimated weight rate below −threshold
    pressure_excess: bool = False  # spring force well above the weight: pressed upward
    moving: bool = False  # bounce amplitude or speed above the landing threshold
    control_trusted: bool = False  # no trip that blinds the loop (sensors, valve, nodes, loop)


@dataclass(frozen=True, slots=True)
class ContextRule:
    action: Action
    when: str  # a Context attribute (leading '!' negates)
    reaction: Reaction
    why: str

    def applies(self, ctx: Context) -> bool:
        neg = self.when.startswith("!")
        v = bool(getattr(ctx, self.when.lstrip("!")))
        return not v if neg else v


#: Evaluated in order; the first rule whose action and condition match decides.
CONTEXT_RULES: tuple[ContextRule, ...] = (
    ContextRule(
        Action.HOLD, "pressure_excess", Reaction.VENT,
        "the spring force already exceeds the weight (the vehicle is pressed upward): sealing "
        "would keep it there; venting lets it down",
    ),
    ContextRule(
        Action.HOLD, "!control_trusted", Reaction.VENT,
        "a hold needs a trusted valve and sensors to be a hold (and a drain a trusted loop to "
        "follow it); without them vent",
    ),
    ContextRule(
        Action.HOLD, "weight_falling", Reaction.CONTROL_NO_EXCITER,
        "a sealed spring rises as the weight drains (same air, less load) and pins the vehicle "
        "on the upper stop; during a drain the valve is only asked to shut, so control goes on "
        "(exciter off) and the spring is sealed once the weight stops falling",
    ),
    ContextRule(
        Action.LAND, "!control_trusted", Reaction.VENT,
        "the damper needs trusted height, pressure and valve; without them the bleed alone lands "
        "the vehicle",
    ),
    ContextRule(
        Action.DAMP, "!control_trusted", Reaction.VENT,
        "damping needs the control path; a blind loop vents",
    ),
)  # fmt: skip


def choose_reaction(action: Action, ctx: Context) -> tuple[Reaction, str]:
    """The reaction for ``action`` in ``ctx`` and the rule that chose it ('' = the base)."""
    for rule in CONTEXT_RULES:
        if rule.action is action and rule.applies(ctx):
            return rule.reaction, rule.why
    return BASE_REACTION[action], ""


#: When the supply isolation valve (the second barrier, upstream of the control valve) may be
#: open: only while a trusted loop commands the control valve — the loop running on an armed
#: stand, the loop a hold keeps running through a drain, or the landing's damper while the
#: vehicle still bounces. Closed in every other case: disarmed, held, vented, a landing once
#: the vehicle is still, a landing near the upper stop. The only statement of the rule:
#: ``cycle._shape`` applies it, ``docs/SAFETY.md`` prints it, ``tests/invariants.py`` checks it.
ISOLATION_RULE: dict[Reaction, str] = {
    Reaction.CONTROL: "open while armed (the loop runs)",
    Reaction.CONTROL_NO_EXCITER: (
        "open while armed; in fault only while the running loop is trusted (a hold during a drain)"
    ),
    Reaction.DAMP: "open while armed (the loop runs)",
    Reaction.HOLD: "closed",
    Reaction.LAND: (
        "open only while the damper acts: a trusted loop, the vehicle bouncing (moving), away "
        "from the upper stop; closed once it is still"
    ),
    Reaction.VENT: "closed",
}


def isolation_open(reaction: Reaction, *, armed: bool, trusted: bool, damping: bool) -> bool:
    """:data:`ISOLATION_RULE`: may the supply isolation valve be open in ``reaction``?
    ``armed``: the stand is armed; ``trusted``: no trip blinds the loop; ``damping``: the
    landing's damper acts (the vehicle bounces, away from the upper stop)."""
    if reaction in (Reaction.CONTROL, Reaction.DAMP):
        return armed
    if reaction is Reaction.CONTROL_NO_EXCITER:
        return armed or trusted
    if reaction is Reaction.LAND:
        return trusted and damping
    return False
