"""Fault injection: an API of the simulator, by name, never magic values in production code.

Scenarios say ``{do: fault, name: leak, value: "2e-4 in^2/s"}`` and ``{do: clear_fault, name:
leak}``. The same :class:`Faults` object is consulted by the plant side (:class:`SimulatedStand`),
by the in-memory I/O port (``io: direct``) and by the simulated CAN nodes (``io: can``), so a
fault means the same thing whichever path the controller talks through.

=========================  ======================================================================
name                       effect
=========================  ======================================================================
valve_stuck                the valve stem and actuator freeze where they are
valve_node_silent          the valve node dies: no frames from it; its positioner loses its signal
                           and the (air-to-open) valve closes
adc_node_silent            the ADC node dies: no measurement frames, no heartbeat
io_node_silent             the I/O node dies: no status, no heartbeat; its outputs de-energise
                           (bleed open, supply isolation valve closed, exciter off)
height_sensor_open         potentiometer wiper open: the ADC reads the rail (0 V) and flags it
height_sensor_frozen       the potentiometer reading repeats its last value exactly (no flag)
height_sensor_stuck        the potentiometer reading stays at its value at the fault's onset, plus
                           the configured pot noise (stuck but noisy; no flag)
height_sensor_drift        the potentiometer reading gets an offset growing from the onset at the
                           value's rate; value: m/s of height (no flag)
height_sensor_jump         a constant offset on the potentiometer reading from the onset; value: m
                           of height (no flag)
pressure_sensor_open       spring transducer open: reads 0 (below its live zero) and flags it
pressure_sensor_stuck      the spring transducer reads the value plus its configured noise, no flag
                           (e.g. 0 psig: its isolation valve left shut); value: gauge Pa
pressure_sensor_drift      the spring transducer reading gets an offset growing from the onset at
                           the value's rate; value: Pa/s of gauge pressure (no flag)
leak                       a leak to atmosphere; value: coefficient in K_N's units (in^2/s)
supply_lost                the supply pressure falls to 0 psig
supply_valve_stuck_open    the control-valve stem goes to the value's opening (at the actuator's
                           rate) and stays there whatever is commanded; the valve node reports
                           ``FaultStuck`` by its own rule; value: opening 0..1
bleed_stuck_closed         the bleed stays sealed whatever the solenoid command; its feedback tells
                           the truth (reads closed)
isolation_stuck_open       the supply isolation valve stays open whatever is commanded (its
                           feedback reads open)
pressure_switch_stuck_low  the spring pressure switch always reads below its set-point
bus_off                    the controller's CAN interface goes bus-off (``io: can`` only)
frame_corruption           a fraction of frames on the bus get a flipped bit; value: rate 0..1
                           (``io: can`` only)
rogue_adc                  a rogue sender forges ``ADC_Measurement`` frames every period (good
                           CRC, its own alive counter, no fault bits) claiming this height and the
                           true spring and supply pressures; value: m relative to the design
                           height H (``io: can`` only; :mod:`sim_plant.rogue`)
rogue_adc_replay           a rogue sender records the real ``ADC_Measurement`` frames and re-sends
                           every period, verbatim, the one it saw the value ago; value: s
                           (``io: can`` only)
rogue_adc_tracking         as ``rogue_adc``, but each forged frame carries the real node's alive
                           counter + 1, so the forgery is in sequence and the real frame repeats;
                           value: m relative to H (``io: can`` only)
exciter_stuck_on           the exciter amplifier stays enabled whatever commanded (a welded
                           contactor); its feedback tells the truth (reads on)
rogue_valve_command        a rogue sender forges ``Valve_Command`` frames every period (good CRC,
                           ValveEnable = 1, its own alive counter); value: opening 0..1
                           (``io: can`` only)
=========================  ======================================================================

The sensor faults are applied by :meth:`SimulatedStand.sensed` (so the ADC node and
``DirectIo`` see the same readings); their onset is the stand's time when the stand first
notices the fault (the next reading or plant step after ``Faults.set``). The rogue-sender faults
act on the bus only; ``airspring_rt.app.simrig`` drives :class:`sim_plant.rogue.RogueSender`
from them.
"""

from __future__ import annotations

import math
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
    # appended (not inserted): drivers.mavlink_link.SIM_FAULT_NAMES indexes this order
    "height_sensor_stuck": None,
    "height_sensor_drift": "m/s",
    "height_sensor_jump": "m",
    "pressure_sensor_stuck": "Pa",
    "supply_valve_stuck_open": "",
    "bleed_stuck_closed": None,
    "isolation_stuck_open": None,
    "pressure_switch_stuck_low": None,
    "rogue_adc": "m",
    "rogue_adc_replay": "s",
    "rogue_valve_command": "",
    "pressure_sensor_drift": "Pa/s",
    "rogue_adc_tracking": "m",
    "exciter_stuck_on": None,
}
ROGUE_FAULTS = frozenset(
    {"rogue_adc", "rogue_adc_replay", "rogue_valve_command", "rogue_adc_tracking"}
)
CAN_ONLY = frozenset({"bus_off", "frame_corruption"}) | ROGUE_FAULTS
"""The faults :class:`sim_plant.rogue.RogueSender` acts on."""
_FRACTIONS = frozenset({"frame_corruption", "supply_valve_stuck_open", "rogue_valve_command"})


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
            value = float(value)
            if not math.isfinite(value):
                raise FaultError(f"fault {name} needs a finite value, not {value!r}")
            if name in _FRACTIONS and not 0.0 <= value <= 1.0:
                what = "a rate" if name == "frame_corruption" else "an opening"
                raise FaultError(f"{name} is {what} between 0 and 1")
            if name == "leak" and value < 0.0:
                raise FaultError("a leak coefficient is not negative")
            if name == "pressure_sensor_stuck" and value < 0.0:
                raise FaultError("pressure_sensor_stuck is a gauge reading, not below 0")
            if name == "rogue_adc_replay" and value <= 0.0:
                raise FaultError("rogue_adc_replay needs a positive delay")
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
