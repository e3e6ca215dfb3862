"""Operator commands and the one table of bounds every inbound value must satisfy.

Every entry point — MAVLink (``drivers.mavlink_link``), ``airspringctl`` (through MAVLink),
scenario timelines — ends in a :class:`Command` that the cycle executes between two cycles.
The cycle checks each one against :class:`CommandBounds` (derived once from the
configuration), so no entry point can carry a value another one would refuse, and a refusal
names the bound it broke. NaN and infinity are refused for every value.

The bounds (``docs/SAFETY.md`` prints them for the configured stand):

* **height set-point** (``set_height`` absolute, ``step`` relative to the current target): the
  new target plus the overshoot its change may cause stays inside the travel limit with a
  margin: ``|target| + k·|target − current| ≤ travel_limit − margin`` with ``k`` the expected
  overshoot fraction (type 0's linear step overshoot is 6.7 %; ``k`` = 10 % by default). The
  same rule for both commands, so a step cannot reach what a set-height may not.
* **weight rate** (the drain programme's announced rate): ``|rate| ≤ factor × max_drain_rate``
  (1.5× the design drain rate by default). The rate is cleared on every trip, disarm and
  reset, and dropped when the measured weight change disagrees with it (``cycle``).
* **mode**: one of :class:`Mode`; the value of a command that takes none must be 0.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from airspring_rt.config import IN_M, LB_N, StandConfig

__all__ = [
    "Command",
    "CommandBounds",
    "CommandKind",
    "CommandResult",
    "Mode",
]


class Mode(enum.StrEnum):
    STANDBY = "standby"  # safe outputs even when armed
    TYPE0 = "type0"
    TYPE1 = "type1"
    SEALED = "sealed"  # valve closed, bleed closed: the bounce test of figure 9


class CommandKind(enum.StrEnum):
    ARM = "arm"
    DISARM = "disarm"
    MODE = "mode"
    SET_HEIGHT = "set_height"  # value: height relative to H, metres
    STEP = "step"  # value: change of the height command, metres
    WEIGHT_RATE = "weight_rate"  # value: known weight rate, N/s (negative: drain)
    EXCITER_REQUEST = "exciter_request"
    EXCITER_RELEASE = "exciter_release"
    RESET = "reset"


#: Commands that carry a value (all others must carry 0).
VALUED: frozenset[CommandKind] = frozenset(
    {CommandKind.SET_HEIGHT, CommandKind.STEP, CommandKind.WEIGHT_RATE}
)


@dataclass(frozen=True, slots=True)
class Command:
    kind: CommandKind
    value: float = 0.0
    mode: Mode | None = None
    source: str = "operator"
    seq: int = 0


@dataclass(frozen=True, slots=True)
class CommandResult:
    command: Command
    accepted: bool
    reason: str


@dataclass(frozen=True, slots=True)
class Bound:
    """One row of the bounds table, for documentation and status."""

    command: str
    quantity: str
    rule: str


@dataclass(frozen=True, slots=True)
class CommandBounds:
    travel_limit_m: float
    margin_m: float
    overshoot_fraction: float
    weight_rate_max_n_s: float
    us_units: bool

    @classmethod
    def from_config(cls, cfg: StandConfig) -> CommandBounds:
        s = cfg.safety
        return cls(
            travel_limit_m=s.travel_limit_fraction * cfg.limits.stop_travel_m,
            margin_m=s.setpoint_margin_m,
            overshoot_fraction=s.setpoint_overshoot_fraction,
            weight_rate_max_n_s=s.max_weight_rate_factor * cfg.vehicle.max_drain_rate_n_s,
            us_units=cfg.display_units == "us",
        )

    @property
    def setpoint_reach_m(self) -> float:
        """|target| + k·|change| may not exceed this."""
        return self.travel_limit_m - self.margin_m

    def _h(self, m: float) -> str:
        return f"{m / IN_M:+.3f} in" if self.us_units else f"{m * 1e3:+.2f} mm"

    def _w(self, n_s: float) -> str:
        return f"{n_s / LB_N:.0f} lb/s" if self.us_units else f"{n_s:.0f} N/s"

    def check_setpoint(self, new_m: float, current_m: float) -> str:
        """'' if a height target ``new_m`` (relative to H) may replace ``current_m``; else the
        refusal naming the bound."""
        if not math.isfinite(new_m):
            return "height command must be finite"
        reach = abs(new_m) + self.overshoot_fraction * abs(new_m - current_m)
        if reach > self.setpoint_reach_m:
            return (
                f"height command {self._h(new_m)} refused: with the expected overshoot of the "
                f"change it reaches {self._h(reach)[1:]}, beyond the set-point bound "
                f"{self._h(self.setpoint_reach_m)[1:]} (travel limit "
                f"{self._h(self.travel_limit_m)[1:]} minus margin {self._h(self.margin_m)[1:]})"
            )
        return ""

    def check_weight_rate(self, rate_n_s: float) -> str:
        if not math.isfinite(rate_n_s):
            return "weight rate must be finite"
        # the bound itself is accepted: 1,005 lb/s typed in lb/s and 1.5 × 670 lb/s converted to
        # N/s differ in the last bit (one part in 1e9 covers that; the invariant allows the same)
        if abs(rate_n_s) > self.weight_rate_max_n_s * (1.0 + 1e-9):
            return (
                f"weight rate {self._w(rate_n_s)} refused: beyond the bound "
                f"±{self._w(self.weight_rate_max_n_s)} (safety.max_weight_rate_factor × "
                f"vehicle.max_drain_rate)"
            )
        return ""

    def check_shape(self, cmd: Command) -> str:
        """Value and mode present exactly where the kind needs them, and finite."""
        if not math.isfinite(cmd.value):
            return f"{cmd.kind.value}: value must be finite"
        if cmd.kind not in VALUED and cmd.value != 0.0:
            return f"{cmd.kind.value} takes no value (got {cmd.value:g})"
        if cmd.kind is CommandKind.MODE and cmd.mode is None:
            return "mode: no mode given"
        return ""

    def table(self) -> tuple[Bound, ...]:
        return (
            Bound(
                "set_height, step",
                "height target relative to H",
                f"|target| + {self.overshoot_fraction:g}·|change| ≤ "
                f"{self._h(self.setpoint_reach_m)[1:]}",
            ),
            Bound(
                "weight_rate",
                "announced weight rate",
                f"|rate| ≤ {self._w(self.weight_rate_max_n_s)}",
            ),
            Bound("every command", "every value", "finite; 0 for commands without a value"),
        )
