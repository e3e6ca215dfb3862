"""Device-side rules shared by the simulated CAN nodes (:mod:`sim_plant.ecus`) and the in-memory
I/O port (:class:`sim_plant.stand.DirectIo`), so that a fault means the same through
``io: direct`` and ``io: can``: one implementation of each rule, not two that drift apart.

* :class:`StuckMonitor`: the valve node's ``FaultStuck`` rule (docs/CAN.md, ``Valve_Feedback``:
  "position error beyond tolerance for too long").
* :func:`no_instrument_air`: the valve node's ``FaultNoSupply`` rule.
* :class:`PressureSwitch`: the independent spring pressure switch wired to the I/O node
  (``IO_Status.SpringPressureSwitchHigh``), a mechanical switch with a hysteresis band.
* :func:`pot_counts` / :func:`pot_at_rail`: the ADC node's ``PotCounts`` conversion and its
  ``PotAtRail`` rule.

Pure Python, no I/O: plain state machines stepped by their callers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

PSI_PA: Final = 6894.757293168

STUCK_TOLERANCE: Final = 0.05
"""Default stem-position error (fraction of stroke) beyond which the stem may be stuck."""
STUCK_TIME_NS: Final = 200_000_000
"""Default time the error must persist, the stem not moving, before ``FaultStuck``."""
INSTRUMENT_AIR_MIN_GAUGE_PA: Final = 20.0 * PSI_PA
"""Below this supply gauge pressure the positioner has no instrument air (``FaultNoSupply``);
its instrument air is taken from the same receiver as the supply, upstream of the isolation
valve."""
PRESSURE_SWITCH_HYSTERESIS_PA: Final = 0.5 * PSI_PA
"""The spring pressure switch's dead band: up at the set-point, down this far below it."""

POT_COUNTS_FULL_SCALE_V: Final = 100.0
"""``PotCounts`` convention (docs/CAN.md, scaling notes): volts = counts × 100 V / 65536."""
POT_COUNTS: Final = 65536
POT_RAIL_COUNTS: Final = 16
"""``PotAtRail``: within this many counts of either rail."""


class StuckMonitor:
    """``FaultStuck``: the stem is more than ``tolerance`` from the command and has not moved
    by a tenth of that for ``time_ns``. A stem that is still travelling is not stuck."""

    __slots__ = ("_ref", "stuck", "time_ns", "tolerance")

    def __init__(self, tolerance: float = STUCK_TOLERANCE, time_ns: int = STUCK_TIME_NS) -> None:
        self.tolerance = tolerance
        self.time_ns = time_ns
        self._ref: tuple[float, int] | None = None
        self.stuck = False

    def update(self, command: float, position: float, t_ns: int) -> bool:
        """Evaluate at ``t_ns`` with the positioner's command and the measured stem position."""
        tol = self.tolerance
        if abs(command - position) <= tol:
            self._ref = None
            self.stuck = False
            return False
        ref = self._ref
        if ref is None or abs(position - ref[0]) > 0.1 * tol:
            self._ref = (position, t_ns)
            self.stuck = False
            return False
        self.stuck = t_ns - ref[1] >= self.time_ns
        return self.stuck


def no_instrument_air(
    supply_gauge_pa: float, minimum_gauge_pa: float = INSTRUMENT_AIR_MIN_GAUGE_PA
) -> bool:
    """``FaultNoSupply``: the positioner's instrument air is below its minimum."""
    return supply_gauge_pa < minimum_gauge_pa


@dataclass(slots=True)
class PressureSwitch:
    """A pressure switch with a dead band: reads *above* once the pressure exceeds
    ``setpoint_pa`` and *below* again only once it falls under ``setpoint_pa -
    hysteresis_pa``; inside the band it keeps its last state.

    :meth:`update` is idempotent for one pressure, so several readers may sample the switch in
    one period. The initial state is *above* if ``initial_pa`` exceeds the set-point."""

    setpoint_pa: float
    hysteresis_pa: float = PRESSURE_SWITCH_HYSTERESIS_PA
    high: bool = False

    @classmethod
    def at(
        cls,
        setpoint_pa: float,
        initial_pa: float,
        hysteresis_pa: float = PRESSURE_SWITCH_HYSTERESIS_PA,
    ) -> PressureSwitch:
        return cls(setpoint_pa, hysteresis_pa, initial_pa > setpoint_pa)

    def update(self, pressure_pa: float) -> bool:
        if pressure_pa > self.setpoint_pa:
            self.high = True
        elif pressure_pa < self.setpoint_pa - self.hysteresis_pa:
            self.high = False
        return self.high


def pot_counts(volts: float) -> int:
    """The ADC node's ``PotCounts`` for a wiper voltage: nearest count, clamped to 16 bits."""
    counts = round(volts * POT_COUNTS / POT_COUNTS_FULL_SCALE_V)
    return min(max(counts, 0), POT_COUNTS - 1)


def pot_at_rail(counts: int) -> bool:
    """``PotAtRail``: within :data:`POT_RAIL_COUNTS` of either rail."""
    return counts < POT_RAIL_COUNTS or counts > POT_COUNTS - 1 - POT_RAIL_COUNTS
