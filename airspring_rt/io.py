"""The I/O boundary of the control cycle: plain frozen values in, plain frozen values out.

Every implementation of :class:`IoPort` — the in-memory simulated stand, the CAN drivers
against the simulated ECUs, the CAN drivers on the real stand — hands the cycle the same
:class:`Measurements` and takes the same :class:`Outputs`. The contract test suite
(``tests/test_io_contract.py``) runs against each of them.

Measurements fail closed: every field is required (no defaults), so a port that forgets a
health flag or an age does not compile into a perfect sensor; :meth:`Measurements.never`
is the "nothing received yet" value (every flag failed, every age :data:`AGE_NEVER_NS`).

Outputs are *de-energise to trip*: ``Outputs.safe()`` (all False/0) is the safe state — supply
isolation valve closed, supply control valve closed and disabled, bleed solenoid de-energised
(bleed **open**: the spring vents and the vehicle settles on its stops), exciter disabled,
beacon off — and it is also what a dead controller, a cut cable or a silent node ends in,
because the nodes fall back to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Protocol

from airspring_rt.fastinit import fast_frozen_init

AGE_NEVER_NS: Final = 1 << 62
"""The age of a source never received (≈146 years: older than any timeout)."""

# Bits of :attr:`Measurements.valve_faults` (the valve node's own diagnostics, ``Valve_Feedback``).
VALVE_FAULT_STUCK: Final = 1  # stem does not follow the command (node's own tolerance/time)
VALVE_FAULT_NO_SUPPLY: Final = 2  # no instrument air at the positioner
VALVE_FAULT_OVERTEMP: Final = 4  # positioner electronics over temperature
VALVE_FAULT_WATCHDOG: Final = 8  # the node's command watchdog drove the valve closed
VALVE_FAULT_NAMES: Final = {
    VALVE_FAULT_STUCK: "stuck",
    VALVE_FAULT_NO_SUPPLY: "no_instrument_air",
    VALVE_FAULT_OVERTEMP: "overtemp",
    VALVE_FAULT_WATCHDOG: "watchdog",
}


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class Measurements:
    """One cycle's readings. Ages are how old the newest sample of each source is. Counters
    (``io_errors`` … ``node_rx_errors``) are cumulative since the port was built."""

    t_ns: int
    height_v: float  # potentiometer voltage (ADC)
    pot_supply_v: float  # the potentiometer's stabilised supply as read back
    spring_pressure_gauge_pa: float
    supply_pressure_gauge_pa: float
    valve_position: float  # measured stem position 0..1 (actuator feedback)
    bleed_closed: bool  # solenoid feedback: True when the bleed is sealed
    supply_isolation_open: bool  # isolation valve feedback: True when open (air can flow)
    estop_ok: bool  # E-stop chain closed (not pressed)
    zone_clear: bool  # personnel zone clear
    relief_open: bool  # relief-valve switch
    pressure_switch_high: bool  # independent 20 psig switch: True = above (or its wire open)
    exciter_on: bool  # exciter amplifier enabled (feedback)
    height_age_ns: int  # age of the newest ADC sample (height and pressures)
    pressure_age_ns: int
    valve_age_ns: int  # age of the newest valve feedback
    io_age_ns: int  # age of the newest I/O node status
    height_valid: bool  # the ADC node flags no pot fault (open wire, rail, supply)
    pressure_valid: bool  # the ADC node flags no spring-transducer fault
    supply_pressure_valid: bool
    valve_faults: int  # VALVE_FAULT_* bits reported by the valve node (0: none)
    adc_node_ok: bool  # heartbeat and alive counter in order, within timeout
    valve_node_ok: bool
    io_node_ok: bool
    bus_ok: bool  # the controller's CAN interface is not bus-off
    nodes_ok: bool  # all of the above node flags
    io_errors: int  # frames rejected so far (wrong length, checksum, counter, unknown id)
    foreign_frames: int  # frames under an ID only this controller sends, not sent by it
    alive_anomalies: int  # alive-counter repeats, and skips no corrupted frame of that ID explains
    node_rx_errors: int  # frames the nodes themselves rejected (their heartbeat counters)

    @staticmethod
    def never(t_ns: int = 0) -> Measurements:
        """Nothing received: every source failed and infinitely old (fail closed)."""
        n = AGE_NEVER_NS
        return Measurements(
            t_ns=t_ns, height_v=0.0, pot_supply_v=0.0, spring_pressure_gauge_pa=0.0,
            supply_pressure_gauge_pa=0.0, valve_position=0.0, bleed_closed=False,
            supply_isolation_open=False, estop_ok=False, zone_clear=False, relief_open=True,
            pressure_switch_high=True, exciter_on=False, height_age_ns=n, pressure_age_ns=n,
            valve_age_ns=n, io_age_ns=n, height_valid=False, pressure_valid=False,
            supply_pressure_valid=False, valve_faults=0, adc_node_ok=False,
            valve_node_ok=False, io_node_ok=False, bus_ok=False, nodes_ok=False, io_errors=0,
            foreign_frames=0, alive_anomalies=0, node_rx_errors=0,
        )  # fmt: skip


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class Outputs:
    """One cycle's commands. All-zero/False is the safe, de-energised state."""

    valve_opening: float = 0.0  # 0..1 stem position command
    valve_enable: bool = False
    bleed_energised: bool = False  # True: solenoid energised, bleed CLOSED (spring sealed)
    exciter_enable: bool = False
    beacon: bool = False
    supply_isolation_open: bool = False  # True: upstream shut-off energised open

    @staticmethod
    def safe() -> Outputs:
        return _SAFE

    @property
    def bleed_open(self) -> bool:
        return not self.bleed_energised


_SAFE = Outputs()


class IoPort(Protocol):
    """What the cycle reads from and writes to. Implementations must not raise: a failing
    source reports itself through ``Measurements`` validity, ages and ``nodes_ok``.

    A port may also offer ``prearm_failures() -> tuple[str, ...]``: what refuses arming that
    ``Measurements`` cannot say, each named (the CANopen port: a device whose configuration
    differs from the stand config, with object and both values). The cycle adds them to its
    pre-arm checks."""

    def read(self, now_ns: int) -> Measurements: ...

    def write(self, outputs: Outputs, now_ns: int) -> None: ...
