"""The I/O boundary of the control cycle: plain frozen values in, plain frozen values out.

Every implementation of :class:`IoPort` — the in-memory simulated stand, the CAN drivers
against the simulated ECUs, the CAN drivers on the real stand — hands the cycle the same
:class:`Measurements` and takes the same :class:`Outputs`. The contract test suite
(``tests/test_io_contract.py``) runs against each of them.

Outputs are *de-energise to trip*: ``Outputs.safe()`` (all False/0) is the safe state — supply
valve closed and disabled, bleed solenoid de-energised (bleed **open**: the spring vents and
the vehicle settles on its stops), exciter disabled, beacon off — and it is also what a dead
controller, a cut cable or a silent node ends in, because the nodes fall back to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True)
class Measurements:
    """One cycle's readings. Ages are how old the newest sample of each source is."""

    t_ns: int
    height_v: float  # potentiometer voltage (ADC)
    pot_supply_v: float  # the potentiometer's stabilised supply as read back
    spring_pressure_gauge_pa: float
    supply_pressure_gauge_pa: float
    valve_position: float  # measured stem position 0..1 (actuator feedback)
    bleed_closed: bool  # solenoid feedback: True when the bleed is sealed
    estop_ok: bool  # E-stop chain closed (not pressed)
    zone_clear: bool  # personnel zone clear
    relief_open: bool  # relief-valve switch
    exciter_on: bool  # exciter amplifier enabled (feedback)
    height_age_ns: int = 0  # age of the newest ADC sample (height and pressures)
    pressure_age_ns: int = 0
    valve_age_ns: int = 0  # age of the newest valve feedback
    io_age_ns: int = 0  # age of the newest I/O node status
    height_valid: bool = True  # the ADC node flags no pot fault (open wire, rail, supply)
    pressure_valid: bool = True  # the ADC node flags no spring-transducer fault
    supply_pressure_valid: bool = True
    valve_fault: bool = False  # the valve node reports a fault (stuck, no air, …)
    adc_node_ok: bool = True  # heartbeat and alive counter in order, within timeout
    valve_node_ok: bool = True
    io_node_ok: bool = True
    bus_ok: bool = True  # the controller's CAN interface is not bus-off
    nodes_ok: bool = True  # all of the above node flags
    io_errors: int = 0  # frames rejected so far (wrong length, checksum, counter, unknown id)


@dataclass(frozen=True, slots=True)
class Outputs:
    """One cycle's commands. All-zero/False is the safe, de-energised state."""

    valve_opening: float = 0.0  # 0..1 stem position command
    valve_enable: bool = False
    bleed_energised: bool = False  # True: solenoid energised, bleed CLOSED (spring sealed)
    exciter_enable: bool = False
    beacon: bool = False

    @staticmethod
    def safe() -> Outputs:
        return _SAFE

    @property
    def bleed_open(self) -> bool:
        return not self.bleed_energised


_SAFE = Outputs()


class IoPort(Protocol):
    """What the cycle reads from and writes to. Implementations must not raise: a failing
    source reports itself through ``Measurements`` validity, ages and ``nodes_ok``."""

    def read(self, now_ns: int) -> Measurements: ...

    def write(self, outputs: Outputs, now_ns: int) -> None: ...
