"""Fault injection: an API of the simulator, by name, never magic values in production code.

Scenarios say ``{do: fault, name: leak, value: "2e-4 in^2/s"}`` and ``{do: clear_fault, name:
leak}``. The same :class:`Faults` object is consulted by the plant side (:class:`SimulatedStand`),
by the in-memory I/O port (``io: direct``) and by the simulated CAN nodes (``io: can``), so a
fault means the same thing whichever path the controller talks through.

=====================  ==========================================================================
name                   effect
=====================  ==========================================================================
valve_stuck            the valve stem and actuator freeze where they are
valve_node_silent      the valve node dies: no frames from it; its positioner loses its signal
                       and the (air-to-open) valve closes
adc_node_silent        the ADC node dies: no measurement frames, no heartbeat
io_node_silent         the I/O node dies: no status, no heartbeat; its outputs de-energise
                       (bleed open, exciter off)
height_sensor_open     potentiometer wiper open: the ADC reads the rail (0 V) and flags it
height_sensor_frozen   the potentiometer reading repeats its last value (no flag)
pressure_sensor_open   spring transducer open: reads 0 (below its live zero) and flags it
leak                   a leak to atmosphere; value: coefficient in K_N's units (in^2/s)
supply_lost            the supply pressure falls to 0 psig
bus_off                the controller's CAN interface goes bus-off (``io: can`` only)
frame_corruption       a fraction of frames on the bus get a flipped bit; value: rate 0..1
                       (``io: can`` only)
=====================  ==========================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

FAULTS: dict[str, str | None] = {
    # name -> SI unit of its value (None: the fault takes no value)
    "valve_stuck": None,
    "valve_node_silent": None,
    "adc_node_silent": None,
    "io_node_silent": None,
    "height_sensor_open": None,
    "height_sensor_frozen": None,
    "pressure_sensor_open": None,
    "leak": "m^2/s",
    "supply_lost": None,
    "bus_off": None,
    "frame_corruption": "",
}
CAN_ONLY = frozenset({"bus_off", "frame_corruption"})


class FaultError(ValueError):
    """An unknown fault name or a bad value."""


@dataclass
class Faults:
    """The active faults and their values. Mutated by the runner between cycles only."""

    active: dict[str, float] = field(default_factory=dict)
    changes: int = 0  # bumped on every set/clear, so consumers can react to edges cheaply

    def set(self, name: str, value: float | None = None) -> None:
        if name not in FAULTS:
            raise FaultError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
        unit = FAULTS[name]
        if unit is None:
            if value is not None:
                raise FaultError(f"fault {name} takes no value")
            self.active[name] = 1.0
        else:
            if value is None:
                raise FaultError(f"fault {name} needs a value")
            if name == "frame_corruption" and not 0.0 <= value <= 1.0:
                raise FaultError("frame_corruption is a rate between 0 and 1")
            if name == "leak" and value < 0.0:
                raise FaultError("a leak coefficient is not negative")
            self.active[name] = float(value)
        self.changes += 1

    def clear(self, name: str) -> None:
        if name not in FAULTS:
            raise FaultError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
        self.active.pop(name, None)
        self.changes += 1

    def on(self, name: str) -> bool:
        return name in self.active

    def value(self, name: str, default: float = 0.0) -> float:
        return self.active.get(name, default)
