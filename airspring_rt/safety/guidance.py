"""What each trip means to the operator at the stand and what to check before ``airspringctl
reset`` (or, for the rows that do not latch, before going on), one entry per interlock row of
:mod:`airspring_rt.safety.table` and per pre-arm check that is not a row.

Data only, kept beside the table rather than in it: ``docs/SAFETY.md`` renders it
(:mod:`airspring_rt.safety.docs`), and ``tests/test_safety_docs.py`` fails when a row has no
entry or an entry names no row. A reset never changes an output (docs/SAFETY.md, states and
transitions): it only lets the stand be armed again, so every check below is done with the
stand vented and the E-stop chain in the state the entry says.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final


@dataclass(frozen=True, slots=True)
class Guidance:
    meaning: str  # what the trip says about the stand, in the stand's terms
    before_reset: str  # what to look at, in order, before the reset (or the next arming)


_G = Guidance

#: interlock row name -> guidance. Every row of ``table.NAMES``, nothing else.
INTERLOCK_GUIDANCE: Final[Mapping[str, Guidance]] = {
    "estop": _G(
        "someone pressed an E-stop, or the E-stop chain is open (a contact, a relay or its "
        "wiring): the chain has already removed power from the valve positioner, the isolation "
        "valve, the bleed solenoid and the exciter amplifier; the vehicle settles on its stops",
        "find who pressed it and why, and deal with that first; release the button; check that "
        "the chain's relay has closed again (the status shows E-stop released) before resetting "
        "— a chain that stays open with every button released is a wiring or relay fault",
    ),
    "personnel_zone": _G(
        "the zone input says the enclosure is not clear (door or light-curtain circuit open, or "
        "its wiring broken) while the spring is, or may be, above 20 psig: a bellows rupture "
        "could hurt whoever is inside",
        "the zone is a procedure first: stop, account for every person, clear and sweep the "
        "enclosure; then close the door and check the door switch and the light curtain (its "
        "beams aligned, its indicator green) until the status shows the zone clear; the spring "
        "must read below 20 psig on both the transducer and the 20 psig switch before anyone "
        "goes back in",
    ),
    "overpressure": _G(
        "the spring pressure came within the margin of the relief set-point or the bellows "
        "rating, or a relief valve's switch reported it open: a valve passing air it should "
        "not, weight added to the vehicle, or a set-point beyond what the spring can carry",
        "do not go near the bellows until it reads below 20 psig; check whether weight was "
        "added and the control valve closes (stem position against command); inspect the relief "
        "valves (did one lift? does it reseat and seal?) and their switches; compare the spring "
        "transducer with a reference gauge; check the bellows for damage before re-pressurising",
    ),
    "travel_limit": _G(
        "the height came within the travel limit of a mechanical stop (upward in any state, "
        "downward once airborne): a drain faster than the bleed follows, a valve stuck open, "
        "a set-point or step too large, or a bounce the loop could not hold; the stand landed "
        "the vehicle",
        "look at the recording for what moved the vehicle (weight rate, valve command against "
        "stem position, the bounce before the trip); inspect the stops, the jig and the "
        "vehicle's attachment for a strike; check the height potentiometer's linkage has not "
        "slipped (a reading that disagrees with a scale at the jig); announce drains with "
        "`weight-rate` and keep them within the bleed's capacity",
    ),
    "exciter_window": _G(
        "the height, or the bounce envelope, left the exciter's ±0.25 in travel: the exciter was "
        "withdrawn and the bounce damped; control goes on. Usually an exciter force or frequency "
        "near the spring's resonance, or a weight change the loop was still following",
        "no reset needed (it clears inside the window); before requesting the exciter again, "
        "lower its amplitude or move its frequency off the natural frequency, let the bounce "
        "die out, and check the height error in `status` is near zero",
    ),
    "height_sensor": _G(
        "the height potentiometer's reading is not believable: open wire, at a rail, outside "
        "the stops, stuck at one value, jumping, or on the lower stop while the spring pressure "
        "says the vehicle floats; the loop and the travel limit were blind, so the stand vented",
        "check the potentiometer's supply and its signal wiring and connector at the ADC node, "
        "the wiper (a worn track jumps or sticks), and its linkage to the vehicle (slipped or "
        "bent); move the vehicle by hand or on the stops and watch the reading follow in "
        "`status`",
    ),
    "pressure_sensor": _G(
        "the spring pressure transducer's reading is invalid, out of its range or stuck: the "
        "personnel limit cannot be proven, so the stand vented and treats the spring as above "
        "20 psig",
        "check the transducer's supply, signal wiring and connector at the ADC node and its "
        "tapping (blocked, or a closed isolating cock); compare with a reference gauge and with "
        "the 20 psig switch; do not enter the zone on this reading until it is proven",
    ),
    "gas_balance": _G(
        "the gas law (the air that went in and out against the spring's pressure and volume) "
        "disagrees with the height and pressure readings while the spring force moves as no "
        "announced weight change explains: one reading is lying, or air goes where no model "
        "knows (a large leak, a valve passing far more or less than its law)",
        "compare height and pressure with independent references (scale at the jig, reference "
        "gauge); listen and spray-test the bellows, hoses and fittings for a leak; check the "
        "valve's stem position against its command and the bleed nozzle for blockage; look at "
        "the recording's observer residual for which moved first",
    ),
    "force_balance": _G(
        "while the height reads airborne, the weight the spring carries (pressure × area less "
        "the inertia and damping) is outside the stand's vehicle range or changes faster than "
        "any weight can: the pressure reading is wrong, or a stop or the jig carries part of "
        "the load while the height reading says airborne",
        "check the vehicle is free (nothing touching a stop, the jig, a crane hook or a cable); "
        "check the height reading against the jig's scale and the pressure against a reference "
        "gauge; check the configured vehicle weight range covers this vehicle",
    ),
    "node_lost": _G(
        "a CAN node (ADC, valve, I/O) is silent, reports itself not OK, or its data are older "
        "than the stale age: its own watchdog has de-energised its outputs (vented), and so "
        "did the stand",
        "`status` names the node and the age of its data; check that node's power, its CAN "
        "connector, the bus termination (60 Ω across CAN-H/CAN-L with the power off) and the "
        "cable; the daemon's log shows bus-off or error-passive; wait until status shows every "
        "node reporting",
    ),
    "bus_integrity": _G(
        "frames on the controller's own CAN IDs came from another sender, the nodes' alive "
        "counters skipped or repeated beyond what lost frames explain, or the nodes rejected "
        "frames: a second sender (a tool left on the bus, a second daemon, a forger) or a "
        "failing bus",
        "find what else is on the bus: a laptop with a CAN tool, a second daemon or test "
        "script on the same interface, a node with a wrong ID; the trip's values say which "
        "counter rose; check the bus wiring and termination for errors; do not reset while the "
        "cause is unknown",
    ),
    "valve_feedback": _G(
        "the supply valve's stem is not where the positioner should have put it (further than "
        "the tolerance from the model for valve_time, or far more open for valve_open_time): "
        "stuck, slow, without instrument air, or commanded by someone else; the isolation "
        "valve closed",
        "check the positioner's instrument air supply and pressure, the stem for sticking "
        "(stroke it with the stand vented), the stem-position sensor's wiring and linkage, and "
        "that nothing else commands the valve (see bus_integrity)",
    ),
    "valve_fault": _G(
        "the valve node itself reports a fault (stuck, no instrument air, over-temperature, or "
        "its watchdog): the isolation valve closed, the stand vented",
        "the trip's values name the node's flags; check instrument air, the positioner's "
        "temperature and ventilation, and the node's log; the flag must clear on the node "
        "before a reset is accepted",
    ),
    "bleed_feedback": _G(
        "the bleed solenoid's feedback has not followed its command for feedback_time: stuck "
        "shut takes away the only outflow, stuck open the seal; every inflow closed",
        "check the solenoid's coil (resistance, its supply through the E-stop chain) and its "
        "feedback switch and wiring; check the bleed nozzle and its line for blockage; if it "
        "stuck shut, the relief valves were the only outflow: inspect them too",
    ),
    "isolation_feedback": _G(
        "the supply isolation valve's feedback has not followed its command: the second barrier "
        "behind the control valve is not proven, so the stand vented with the control valve "
        "closed",
        "check the isolation valve's actuator (its solenoid or pilot air through the E-stop "
        "chain), its limit-switch feedback and wiring, and that it strokes fully both ways with "
        "the stand vented",
    ),
    "exciter_feedback": _G(
        "the exciter amplifier's enable feedback does not follow its command (a welded "
        "contactor, or its wiring): venting cannot stop the exciter, so the stand only warns "
        "and refuses to arm",
        "switch the exciter amplifier's power off at the amplifier now; then check the enable "
        "contactor (welded contacts), its coil and the feedback wiring; it clears by itself "
        "once the feedback agrees",
    ),
    "leak": _G(
        "air leaves the spring where no nozzle is, more than leak_warn_fraction of the bleed "
        "nozzle's flow, and the valve is making it up: a leak in the bellows, a hose or a "
        "fitting, or a valve passing less than its law; a warning, the test goes on",
        "the test director decides whether to go on; at the next stop, spray-test the bellows, "
        "hoses and fittings, check the bleed nozzle is the configured size, and compare the "
        "valve's characteristic with its commissioning figures",
    ),
    "valve_no_effect": _G(
        "the supply valve is asked for far more than the bleed takes and most of it does not "
        "arrive: a closed hand valve or blocked supply line, a valve that does not open, or a "
        "leak as large as the valve; the vehicle sinks below its set-point. A warning: the "
        "loop keeps the valve open (all that slows the fall) and travel_limit lands the "
        "vehicle if it falls that far",
        "land the vehicle (disarm) unless the cause is found at once; then check the supply's "
        "hand valves are open and the supply pressure at the valve inlet, "
        "the valve's stem actually moves (positioner, instrument air), the line between valve "
        "and spring, and the bellows for a large leak",
    ),
    "weight_change": _G(
        "the vehicle's weight changes at a rate nobody announced (a drain or fill the loop is "
        "holding without its feed-forward); a warning, nothing is wrong with the stand",
        "find out what is draining or filling (propellant, ballast, water) and announce it "
        "with `weight-rate`; clears by itself",
    ),
    "bleed_capacity": _G(
        "the valve is shut and the vehicle still rises, or the drain is faster than the bleed "
        "nozzle can let air out (appendix A): the vehicle will leave the exciter window soon, "
        "so the exciter was withdrawn; travel_limit will land it if it goes on",
        "slow the drain (or stop it) until the height settles; check the bleed nozzle for "
        "blockage and that it is the configured size; the design check "
        "`bleed_nozzle_capacity` says which drain rate this nozzle follows",
    ),
    "supply_pressure_low": _G(
        "the air supply is below its low limit (or its reading invalid): the valve cannot "
        "sustain the inflow, so the spring is sealed to keep the vehicle where it is (during a "
        "drain, control goes on until the weight stops falling)",
        "check the compressor or receiver, the supply's hand valves, regulator and filter, and "
        "the supply transducer and its wiring; a sealed spring stays pressurised: disarm (which "
        "vents deliberately) once it is safe to land, then reset when the supply reads above "
        "its low limit",
    ),
    "loop_overrun": _G(
        "the control loop missed its deadlines (too many overruns, or one stall beyond "
        "safety.stall_s): no software reaction could be trusted, so it vented; the nodes' "
        "watchdogs would have done the same",
        "read the trip's `advice` event and the `loop`/`last min` lines of `status`: missed "
        "periods, worst gap, p99 lateness and execution; a worst gap of ~100 ms with normal "
        "execution is the host (other processes, a VM pause): check host load, that the loop "
        "runs SCHED_FIFO on a CPU of its own (`daemon.realtime`), and no real-time requirement "
        "failed; a slow execution is the loop itself: lower the loop rate",
    ),
    "pressure_switch": _G(
        "the 20 psig pressure switch and the spring transducer disagree beyond the hysteresis: "
        "one of the two personnel channels is wrong, so the stand treats the spring as above "
        "20 psig and will not arm on one channel",
        "compare both with a reference gauge at 20 psig; check the switch's set-point, its "
        "wiring to the I/O node and the transducer's tapping; nobody enters the zone until "
        "both read below 20 psig",
    ),
}

#: pre-arm refusals that are not interlock rows -> guidance (prefix of the refusal text).
PREARM_GUIDANCE: Final[Mapping[str, Guidance]] = {
    "in fault": _G(
        "arming was refused because the stand is in fault: a latched trip has not been reset",
        "deal with each trip named in `status` (entries above), then `airspringctl reset`; a "
        "reset is refused while a trip is still active or the outputs are not yet vented",
    ),
    "design": _G(
        "a blocking design check (table below) fails for this configuration: the stand as "
        "configured cannot be controlled or protected as the paper's analysis assumes",
        "`airspringctl design` prints each check with its figures; correct the configuration "
        "(or the hardware it describes) — no reset clears a design check",
    ),
    "real-time": _G(
        "a real-time feature `daemon.realtime.require` asks for (SCHED_FIFO, CPU affinity, "
        "locked memory) did not take effect when the loop process started",
        "run the daemon with the privileges it needs (CAP_SYS_NICE, CAP_IPC_LOCK, or its "
        "systemd unit's settings) and the CPU it names online, then restart it; the daemon's "
        "log names the feature and the error",
    ),
    "canopen": _G(
        "a CANopen node is not configured, verified, operational and fresh: its configuration "
        "differs from the stand config (the refusal names the object and both values), it is "
        "not in NMT operational, or its heartbeat or process data are late",
        "for a configuration difference, reconfigure the device (or correct the stand config "
        "if the device is right); otherwise check the node's power, CAN wiring and "
        "termination as for node_lost; the refusal clears once the node is operational and "
        "fresh",
    ),
}
