"""The simulated CAN nodes around the plant: ADC, VALVE and IO, speaking ``config/airspring.dbc``.

:class:`SimulatedEcus` puts the three nodes of ``docs/CAN.md`` on one python-can bus object (the
simulator's side of the bus) around a :class:`~sim_plant.stand.SimulatedStand`. Every frame goes
through :class:`~drivers.can_codec.TxSequencer` (alive counter, CRC) on the way out and through
:class:`~drivers.can_codec.RxChecker` on the way in: nothing here packs bytes by hand.

Two ways to run it (the plant is advanced by whoever owns time, never by the nodes):

* **Lockstep** (scenario runner, CI), each period *k* at virtual time ``t_ns``:
  ``transmit(t_ns)`` (the frames due: the cyclic ones every period, heartbeats every 100 ms),
  then the controller's cycle (reads them, writes its commands), then ``receive(t_ns)`` (drain
  the bus with ``recv(timeout=0)``, apply commands, evaluate the watchdogs at ``t_ns``), then
  the runner advances the plant by one period. Deterministic: python-can's ``virtual`` bus
  queues a frame at once on ``send``.
* **Real time** (the daemon's embedded default, ``airspring-sim``): :meth:`run_realtime`, a loop
  on an absolute deadline grid that advances the stand by the measured dt and then calls
  ``transmit``/``receive`` in the lockstep order. Whole missed periods are skipped and counted,
  never bunched. Commands that arrive between two grid points are applied at the next one
  (up to one period of latency on top of the controller's own).

Behaviour of each node and the ``docs/CAN.md`` rule it implements:

ADC node
    One ``ADC_Measurement`` per period ("one frame per 4 ms control period, all channels sampled
    together, boxcar-averaged over the period"). The averaging is the stand's own:
    :meth:`SimulatedStand.advance` samples the sensors at every plant sub-step and averages
    them over the step, and :meth:`SimulatedStand.sensed` returns that average with the sensor
    faults applied; this node quantises it to its bits. ``PotCounts`` follows the "Scaling
    notes": volts = counts × 100 V / 65536, rounded to the nearest count and clamped to the
    16-bit field (whatever the configured ADC of the plant model). ``PotAtRail`` is set within
    16 counts of either rail, ``PotWireFault`` from the node's wire test
    (:meth:`SimulatedStand.sensor_flags`), ``PotSupplyFault`` when :attr:`pot_supply_v` is
    outside 100 V ± 1 %. Pressures are clamped to the DBC range and the transducer's fault bit
    is set when a clamp was needed ("a sender clamps to it and flags the sensor fault bit").
    ``ADC_Heartbeat`` every 100 ms with ``PotSupplyVoltage`` (clamped to 0..120 V).
VALVE node
    Follows each good ``Valve_Command`` (``ValveEnable`` = 0: drive closed, a normal command).
    Watchdog ("Timeouts and what each node does"): no good ``Valve_Command`` for its
    ``RxTimeoutMs`` (20 ms) or no good ``CTRL_Heartbeat`` for 300 ms → valve closed,
    ``WatchdogTrip`` = 1, ``NodeState`` = ``safe_state``, latched until a good ``Valve_Command``
    with ``ValveEnable`` = 0 arrives and neither timeout is active at the end of that
    ``receive`` (the same for the IO node). ``Valve_Feedback`` every
    period: ``ValvePosition`` = the stem position of the plant; ``FaultStuck`` when the stem is
    more than :attr:`stuck_tolerance` from the command and has not moved by a tenth of that for
    ``stuck_time_ns`` (the DBC's "position error beyond tolerance for too long"; a stem that is
    still travelling is not stuck); ``FaultNoSupply`` when the plant's supply pressure is below
    ``instrument_air_min_gauge_pa`` (the positioner's instrument air is assumed to come from
    the same receiver, upstream of the isolation valve); ``FaultOvertemp`` from
    :attr:`valve_overtemp`. The stuck and no-supply rules live in :mod:`sim_plant.diagnostics`,
    shared with ``DirectIo``. ``Valve_Heartbeat`` every 100 ms with ``NodeState`` and
    ``RxErrorCount`` (frames rejected since power-up, wrapping 0..255; it restarts at 0 when the
    node reboots).
IO node
    Follows each good ``IO_Command`` (``BleedSolenoidEnergise`` 0 = bleed open, the safe state;
    ``SupplyIsolationOpen`` 0 = supply isolation valve closed, the safe state).
    Watchdog: no good ``IO_Command`` for 20 ms or no good ``CTRL_Heartbeat`` for 300 ms →
    de-energise (bleed open, isolation valve closed, exciter off), beacon on, ``WatchdogTrip`` =
    1, ``NodeState`` = ``safe_state``, latched until a good ``IO_Command`` with
    ``BleedSolenoidEnergise``, ``ExciterEnable`` and ``SupplyIsolationOpen`` all 0.
    ``IO_Status`` every period: ``EstopChainOk`` / ``PersonnelZoneClear``
    from the settable attributes :attr:`estop_ok` / :attr:`zone_clear` (scenarios drive them),
    ``ReliefValveOpen`` when the plant's spring pressure is above the relief set-point,
    ``BleedClosedFb`` / ``ExciterEnabledFb`` / ``SupplyIsolationOpenFb`` what the plant is
    actually doing (so they lag a command by one plant step, like a real feedback contact),
    ``WatchdogTrip``, ``SpringPressureSwitchHigh`` from the stand's pressure switch
    (:meth:`SimulatedStand.pressure_switch_high`: up at the personnel pressure, down 0.5 psi
    below). ``IO_Heartbeat`` every 100 ms, ``RxErrorCount`` as the valve node's.

Start-up ("The first frame after start-up is accepted whatever its counter"): a node starts in
``NodeState`` = ``boot`` and treats its first call (``transmit`` or ``receive``) as the instant of
its last good frame, so a controller that never speaks trips the watchdogs after 20 ms. The
first good command is followed whatever it says (nothing was energised before it). The nodes do
not touch the stand before their first command: its initial condition is the state the hardware
was left in. On every timeout the node forgets that message's alive counter (``RxChecker.reset``)
so the first frame after a gap is not an ``ALIVE_SKIP``.

Faults (names in :mod:`sim_plant.faults`): ``adc_node_silent`` / ``valve_node_silent`` /
``io_node_silent`` → that node sends nothing and processes no command; a silent valve or IO
node's outputs are de-energised (the IO node's: bleed open, isolation valve closed, exciter
off; the stand does it physically; the node also sets the stand's commands to the safe state so
that it comes back de-energised); when the fault clears, the node reboots: alive counters and
``RxErrorCount`` from 0, ``boot`` state, fresh watchdog references (a reset, per the table's
"any: power loss, reset, software crash" row). ``frame_corruption`` (value: rate 0..1) → that
fraction of the frames the nodes send get one bit flipped at a random position of the payload
(``random.Random`` seeded from ``sim.seed``, so runs repeat). ``bus_off`` is the controller's
interface; the nodes keep going.

Receiving: the nodes accept only ``Valve_Command``, ``IO_Command`` and ``CTRL_Heartbeat`` (their
acceptance filter, which also drops the frames they sent themselves where the interface echoes
them, e.g. ``udp_multicast``). A second sender of those IDs (:mod:`sim_plant.rogue`) interleaves
its own alive counter with the controller's: the node counts each break of the sequence
(``alive_skip``, ``alive_repeat``) in ``rejected`` and so in its heartbeat's ``RxErrorCount``;
CAN cannot tell it who sent a frame. Other IDs of the map are counted as ``ignored``, IDs
outside the map as ``unknown_id``, remote/error/FD frames as ``dropped``; frames of an accepted
ID that fail a check are counted per node and error kind (``rejected``) and never used, and
nothing raises: ``recv`` and ``send`` errors of the interface are counted too.

Not thread-safe: in real-time mode the loop's thread owns the stand and the nodes; other
threads should act through the ``on_period`` hook of :meth:`run_realtime`.
"""

from __future__ import annotations

import enum
import math
import random
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Final

import can

from drivers.can_codec import (
    RESULT_UNKNOWN_ID,
    RESULT_WRONG_DLC,
    FrameCodec,
    FrameError,
    RxChecker,
    TxSequencer,
)
from drivers.can_frame import data_frame
from sim_plant.diagnostics import (
    INSTRUMENT_AIR_MIN_GAUGE_PA,
    POT_COUNTS_FULL_SCALE_V,
    STUCK_TIME_NS,
    STUCK_TOLERANCE,
    StuckMonitor,
    no_instrument_air,
    pot_at_rail,
    pot_counts,
)
from sim_plant.stand import SimulatedStand

__all__ = [
    "POT_COUNTS_FULL_SCALE_V",
    "NodeCounters",
    "NodeState",
    "RealtimeStats",
    "SimulatedEcus",
]

_POT_SUPPLY_NOMINAL_V: Final = 100.0
_POT_SUPPLY_TOLERANCE: Final = 0.01
_HEARTBEAT_DEFAULT_NS: Final = 100_000_000
_MAX_RECV_ERRORS_PER_RECEIVE: Final = 16

_ADC_MEAS = "ADC_Measurement"
_ADC_HB = "ADC_Heartbeat"
_VALVE_CMD = "Valve_Command"
_VALVE_FB = "Valve_Feedback"
_VALVE_HB = "Valve_Heartbeat"
_IO_CMD = "IO_Command"
_IO_STATUS = "IO_Status"
_IO_HB = "IO_Heartbeat"
_CTRL_HB = "CTRL_Heartbeat"


# The values each node's frame builder passes, in this order (TxSequencer.sender maps them onto
# the DBC's signal order, whatever it is).
_ADC_SIGNALS: Final = (
    "PotCounts",
    "SpringPressureGauge",
    "SupplyPressureGauge",
    "AdcFault",
    "PotWireFault",
    "PotAtRail",
    "PotSupplyFault",
    "SpringPressureFault",
    "SupplyPressureFault",
)
_ADC_HB_SIGNALS: Final = ("NodeState", "PotSupplyVoltage")
_VALVE_FB_SIGNALS: Final = (
    "ValvePosition",
    "FaultStuck",
    "FaultNoSupply",
    "FaultOvertemp",
    "WatchdogTrip",
)
_IO_STATUS_SIGNALS: Final = (
    "EstopChainOk",
    "PersonnelZoneClear",
    "ReliefValveOpen",
    "BleedClosedFb",
    "ExciterEnabledFb",
    "WatchdogTrip",
    "SupplyIsolationOpenFb",
    "SpringPressureSwitchHigh",
)
_NODE_HB_SIGNALS: Final = ("NodeState", "RxErrorCount")


def _clamp(rng: tuple[float | None, float | None], value: float) -> tuple[float, bool]:
    """Clamp to a DBC range ``(minimum, maximum)`` (a sender clamps, docs/CAN.md "Bus and
    conventions"); the flag says whether a clamp was needed."""
    lo = rng[0] if rng[0] is not None else value
    hi = rng[1] if rng[1] is not None else value
    if math.isnan(value):  # report the bottom of the range, flagged
        return lo, True
    if value < lo:
        return lo, True
    if value > hi:
        return hi, True
    return value, False


class NodeState(enum.IntEnum):
    """``NodeState`` of the heartbeats (DBC value table)."""

    BOOT = 0
    OPERATIONAL = 1
    SAFE_STATE = 2
    FAULT = 3


@dataclass
class NodeCounters:
    """What one node did since start (JSON-able through :meth:`as_dict`)."""

    sent: int = 0
    received: int = 0
    """Good frames used (``ALIVE_SKIP`` included: their data is good)."""
    rejected: dict[str, int] = field(default_factory=dict)
    """Per :class:`FrameError` value; ``alive_skip`` counts frames used after a gap."""
    watchdog_trips: int = 0
    corrupted: int = 0
    """Frames sent with a bit flipped on purpose (``frame_corruption``)."""
    send_errors: int = 0
    reboots: int = 0

    @property
    def rx_errors(self) -> int:
        """Frames this node counts in its heartbeat's ``RxErrorCount`` (unwrapped)."""
        return sum(self.rejected.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "sent": self.sent,
            "received": self.received,
            "rejected": dict(self.rejected),
            "rx_errors": self.rx_errors,
            "watchdog_trips": self.watchdog_trips,
            "corrupted": self.corrupted,
            "send_errors": self.send_errors,
            "reboots": self.reboots,
        }


@dataclass
class RealtimeStats:
    """What :meth:`SimulatedEcus.run_realtime` measured."""

    periods: int = 0
    skipped_periods: int = 0
    """Whole periods missed (overruns): the grid moved on, nothing was bunched."""
    overruns: int = 0
    """Iterations that woke later than one whole period after their deadline."""
    max_late_ns: int = 0
    max_dt_ns: int = 0
    elapsed_ns: int = 0

    def as_dict(self) -> dict[str, int]:
        return {
            "periods": self.periods,
            "skipped_periods": self.skipped_periods,
            "overruns": self.overruns,
            "max_late_ns": self.max_late_ns,
            "max_dt_ns": self.max_dt_ns,
            "elapsed_ns": self.elapsed_ns,
        }


class _Node:
    """What every node has: a sender, a receiver, counters, heartbeat schedule, life state."""

    def __init__(self, name: str, codec: FrameCodec, fault_name: str) -> None:
        self.name = name
        self.fault_name = fault_name
        self.tx = TxSequencer(codec)
        self.rx = RxChecker(codec)
        self.rx_parts = self.rx.inline_parts()
        self.counters = NodeCounters()
        self.state = NodeState.BOOT
        self.silent = False
        self.next_heartbeat_ns: int | None = None
        self.started = False
        self.rx_error_base = 0
        """``counters.rx_errors`` at the last reboot: ``RxErrorCount`` restarts at 0."""

    @property
    def rx_error_count(self) -> int:
        """What the heartbeat's ``RxErrorCount`` carries: rejected frames since power-up,
        wrapping 0..255."""
        return (self.counters.rx_errors - self.rx_error_base) & 0xFF

    def count_error(self, error: FrameError) -> None:
        key = error.value
        self.counters.rejected[key] = self.counters.rejected.get(key, 0) + 1

    def reboot(self) -> None:
        """Power-up after a silence: counters restart at 0, state boot, watchdogs re-armed."""
        self.tx.reset()
        self.rx.reset()
        self.state = NodeState.BOOT
        self.next_heartbeat_ns = None
        self.started = False
        self.rx_error_base = self.counters.rx_errors
        self.counters.reboots += 1


class _CommandNode(_Node):
    """A node with a command watchdog (VALVE, IO): docs/CAN.md "Timeouts" table."""

    def __init__(
        self,
        name: str,
        codec: FrameCodec,
        fault_name: str,
        command: str,
        command_timeout_ns: int,
        heartbeat_timeout_ns: int,
    ) -> None:
        super().__init__(name, codec, fault_name)
        self.command = command
        self.command_id = codec.frame_id(command)
        self.heartbeat_id = codec.frame_id(_CTRL_HB)
        self.command_timeout_ns = command_timeout_ns
        self.heartbeat_timeout_ns = heartbeat_timeout_ns
        self.last_command_ns = 0
        self.last_heartbeat_ns = 0
        self.command_stale = False
        self.heartbeat_stale = False
        self.tripped = False
        self.clear_requested = False
        """A good all-off command arrived while tripped, in the current ``receive``."""

    def start(self, t_ns: int) -> None:
        """Start-up counts as the last good frame of both watched messages."""
        if not self.started:
            self.started = True
            self.last_command_ns = t_ns
            self.last_heartbeat_ns = t_ns
            self.command_stale = self.heartbeat_stale = False

    def reboot(self) -> None:
        super().reboot()
        self.tripped = False

    def timed_out(self, t_ns: int) -> bool:
        """Evaluate both timeouts at ``t_ns`` (elapsed ≥ RxTimeoutMs: the receiver acts);
        forget a timed-out message's alive counter, once per gap."""
        cmd_late = t_ns - self.last_command_ns >= self.command_timeout_ns
        hb_late = t_ns - self.last_heartbeat_ns >= self.heartbeat_timeout_ns
        if cmd_late and not self.command_stale:
            self.rx.reset(self.command_id)
        if hb_late and not self.heartbeat_stale:
            self.rx.reset(self.heartbeat_id)
        self.command_stale, self.heartbeat_stale = cmd_late, hb_late
        return cmd_late or hb_late


class SimulatedEcus:
    """The ADC, VALVE and IO nodes of ``docs/CAN.md`` around ``stand``, on ``bus``.

    ``period_ns``: the cyclic frames' period (the loop period, 4 ms at 250 Hz; one frame of each
    per :meth:`transmit` call) and the grid of :meth:`run_realtime`. Timeouts and heartbeat
    rates come from the DBC through ``codec``. ``seed`` (default: the stand config's
    ``sim.seed``) seeds the ``frame_corruption`` generator.
    """

    def __init__(
        self,
        stand: SimulatedStand,
        bus: can.BusABC,
        codec: FrameCodec,
        *,
        period_ns: int,
        seed: int | None = None,
        stuck_tolerance: float = STUCK_TOLERANCE,
        stuck_time_ns: int = STUCK_TIME_NS,
        instrument_air_min_gauge_pa: float = INSTRUMENT_AIR_MIN_GAUGE_PA,
        max_frames_per_receive: int = 10_000,
    ) -> None:
        if period_ns <= 0:
            raise ValueError("period_ns must be positive")
        self.stand = stand
        self.bus = bus
        self.codec = codec
        self.period_ns = period_ns
        if seed is None:
            sim = stand.cfg.sim
            seed = sim.seed if sim is not None else 0
        self._corrupt_rng = random.Random(seed)
        self.stuck_tolerance = stuck_tolerance
        self.stuck_time_ns = stuck_time_ns
        self.instrument_air_min_gauge_pa = instrument_air_min_gauge_pa
        self.max_frames_per_receive = max_frames_per_receive

        # Inputs the scenarios drive (the IO node's input circuits, the ADC's supply reading).
        self.estop_ok = True
        """IO node input: E-stop chain closed (False: pressed or broken)."""
        self.zone_clear = True
        """IO node input: personnel zone clear."""
        self.pot_supply_v = stand.params.pot_supply_v
        """What the ADC node measures on the potentiometer's stabilised supply."""
        self.adc_fault = False
        """ADC self-test failure (``AdcFault``); no fault name drives it, scenarios may."""
        self.valve_overtemp = False
        """Positioner over temperature (``FaultOvertemp``)."""

        def timeout(name: str) -> int:
            t = codec.message(name).timeout_ns
            if t is None:
                raise ValueError(f"{name} has no RxTimeoutMs in the DBC")
            return t

        cmd_to = timeout(_VALVE_CMD), timeout(_IO_CMD)
        hb_to = timeout(_CTRL_HB)
        self.heartbeat_period_ns = {
            name: codec.message(name).cycle_time_ns or _HEARTBEAT_DEFAULT_NS
            for name in (_ADC_HB, _VALVE_HB, _IO_HB)
        }
        self.adc = _Node("adc", codec, "adc_node_silent")
        self.valve = _CommandNode("valve", codec, "valve_node_silent", _VALVE_CMD, cmd_to[0], hb_to)
        self.io = _CommandNode("io", codec, "io_node_silent", _IO_CMD, cmd_to[1], hb_to)
        self._nodes: tuple[_Node, ...] = (self.adc, self.valve, self.io)
        # every node started and none silent, after the last _update_life: with no fault
        # active, another pass would change nothing
        self._life_steady = False

        # The acceptance filter: frame ID -> the nodes that take it.
        self._accept: dict[int, tuple[_CommandNode, ...]] = {
            codec.frame_id(_VALVE_CMD): (self.valve,),
            codec.frame_id(_IO_CMD): (self.io,),
            codec.frame_id(_CTRL_HB): (self.valve, self.io),
        }
        self._known_ids = frozenset(m.frame_id for m in codec.messages)
        self._adc_id = codec.frame_id(_ADC_MEAS)
        self._adc_hb_id = codec.frame_id(_ADC_HB)
        self._valve_fb_id = codec.frame_id(_VALVE_FB)
        self._valve_hb_id = codec.frame_id(_VALVE_HB)
        self._io_status_id = codec.frame_id(_IO_STATUS)
        self._io_hb_id = codec.frame_id(_IO_HB)
        # Each node's senders (its own TxSequencer: a reboot's reset restarts their counters).
        self._send_adc = self.adc.tx.sender(_ADC_MEAS, _ADC_SIGNALS)
        self._send_adc_hb = self.adc.tx.sender(_ADC_HB, _ADC_HB_SIGNALS)
        self._send_valve_fb = self.valve.tx.sender(_VALVE_FB, _VALVE_FB_SIGNALS)
        self._send_valve_hb = self.valve.tx.sender(_VALVE_HB, _NODE_HB_SIGNALS)
        self._send_io_status = self.io.tx.sender(_IO_STATUS, _IO_STATUS_SIGNALS)
        self._send_io_hb = self.io.tx.sender(_IO_HB, _NODE_HB_SIGNALS)
        # The DBC ranges the nodes clamp to, looked up once.
        self._spring_range = self._dbc_range(_ADC_MEAS, "SpringPressureGauge")
        self._supply_range = self._dbc_range(_ADC_MEAS, "SupplyPressureGauge")
        self._pot_supply_range = self._dbc_range(_ADC_HB, "PotSupplyVoltage")

        # Valve node state.
        self.valve_opening_cmd = 0.0
        """The opening the positioner is driving to (0 when disabled or tripped)."""
        self.valve_enable_cmd = False
        self._stuck = StuckMonitor(stuck_tolerance, stuck_time_ns)
        self.valve_stuck_flag = False
        # IO node state.
        self.bleed_energised_cmd = False
        self.exciter_enable_cmd = False
        self.isolation_open_cmd = False
        """The supply isolation valve's solenoid (True: energised open)."""
        self.beacon_on = False
        # Last controller heartbeat seen (informational).
        self.ctrl_state: int | None = None
        self.ctrl_mode: int | None = None

        # Bus-level counters (frames no node accepts, interface errors).
        self.unknown_id = 0
        self.ignored = 0
        self.dropped = 0
        self.recv_errors = 0
        self.realtime = RealtimeStats()

    def _dbc_range(self, message: str, signal: str) -> tuple[float | None, float | None]:
        info = self.codec.message(message).signal(signal)
        return info.minimum, info.maximum

    # ------------------------------------------------------------------ life cycle / faults

    def _update_life(self, t_ns: int) -> None:
        """Follow the ``*_node_silent`` faults: edges switch a node off and back on (reboot)."""
        faults = self.stand.faults
        if self._life_steady and not faults.active:
            return
        for node in self._nodes:
            silent = faults.on(node.fault_name)
            if silent and not node.silent:
                node.silent = True
                # Its outputs die with it (de-energise to safe, docs/CAN.md "any" row).
                if node is self.valve:
                    self._drive_valve(0.0, False)
                elif node is self.io:
                    self._drive_io(False, False, beacon=False)  # isolation closed too
            elif not silent and node.silent:
                node.silent = False
                node.reboot()
            if not node.silent:
                if isinstance(node, _CommandNode):
                    node.start(t_ns)
                else:
                    node.started = True
        self._life_steady = all(n.started and not n.silent for n in self._nodes)

    # ------------------------------------------------------------------ transmit

    def transmit(self, t_ns: int) -> None:
        """Send the frames due at ``t_ns``: every cyclic frame of each live node (one per
        period, docs/CAN.md "Messages" table), and each node's heartbeat every 100 ms.

        Each frame is encoded from positional values (:meth:`TxSequencer.sender`, the
        signals of the ``_*_SIGNALS`` tuples below): the same bytes as ``encode`` of the
        mapping of those names, without building one per frame."""
        if not self._life_steady or self.stand.faults.active:  # (_update_life's own test)
            self._update_life(t_ns)
        adc, valve, io = self.adc, self.valve, self.io
        if not adc.silent:
            self._send(adc, self._adc_id, self._adc_frame())
            nxt = adc.next_heartbeat_ns  # (not due: _heartbeat_due's first test)
            if (nxt is None or t_ns >= nxt) and self._heartbeat_due(adc, _ADC_HB, t_ns):
                self._send(adc, self._adc_hb_id, self._adc_heartbeat_frame())
        if not valve.silent:
            self._update_stuck(t_ns)
            self._send(valve, self._valve_fb_id, self._valve_feedback_frame())
            nxt = valve.next_heartbeat_ns  # (not due: _heartbeat_due's first test)
            if (nxt is None or t_ns >= nxt) and self._heartbeat_due(valve, _VALVE_HB, t_ns):
                self._send(valve, self._valve_hb_id, self._heartbeat_frame(valve))
        if not io.silent:
            self._send(io, self._io_status_id, self._io_status_frame())
            nxt = io.next_heartbeat_ns  # (not due: _heartbeat_due's first test)
            if (nxt is None or t_ns >= nxt) and self._heartbeat_due(io, _IO_HB, t_ns):
                self._send(io, self._io_hb_id, self._heartbeat_frame(io))

    def _heartbeat_due(self, node: _Node, name: str, t_ns: int) -> bool:
        period = self.heartbeat_period_ns[name]
        nxt = node.next_heartbeat_ns
        if nxt is None:  # the first heartbeat goes out with the node's first frames
            node.next_heartbeat_ns = t_ns + period
            return True
        if t_ns < nxt:
            return False
        nxt += period
        if nxt <= t_ns:  # a stall longer than a heartbeat period: back onto the grid
            nxt += ((t_ns - nxt) // period + 1) * period
        node.next_heartbeat_ns = nxt
        return True

    def _send(self, node: _Node, frame_id: int, data: bytes) -> None:
        rate = self.stand.faults.active.get("frame_corruption", 0.0)  # Faults.value
        if rate > 0.0 and self._corrupt_rng.random() < rate:
            bit = self._corrupt_rng.randrange(8 * len(data))
            flipped = bytearray(data)
            flipped[bit >> 3] ^= 1 << (bit & 7)
            data = bytes(flipped)
            node.counters.corrupted += 1
        try:
            self.bus.send(data_frame(frame_id, data), timeout=0.0)
        except can.CanError:
            node.counters.send_errors += 1
            return
        node.counters.sent += 1

    def _adc_frame(self) -> bytes:
        """The next ``ADC_Measurement`` (values in :data:`_ADC_SIGNALS` order)."""
        st = self.stand
        v, p_spring, p_supply = st.sensed()
        if st.faults.active:
            pot_ok, spring_ok, supply_ok = st.sensor_flags()
        else:  # sensor_flags with no fault
            pot_ok = spring_ok = supply_ok = True
        counts = pot_counts(v)
        at_rail = pot_at_rail(counts)
        supply_fault = (
            abs(self.pot_supply_v - _POT_SUPPLY_NOMINAL_V)
            > _POT_SUPPLY_TOLERANCE * _POT_SUPPLY_NOMINAL_V
        )
        # _clamp's answer for a value inside a full range, without the call (NaN, a value
        # outside and a range without both bounds take the call)
        rng = self._spring_range
        lo, hi = rng
        if lo is not None and hi is not None and lo <= p_spring <= hi:
            spring, spring_clamped = p_spring, False
        else:
            spring, spring_clamped = _clamp(rng, p_spring)
        rng = self._supply_range
        lo, hi = rng
        if lo is not None and hi is not None and lo <= p_supply <= hi:
            supply, supply_clamped = p_supply, False
        else:
            supply, supply_clamped = _clamp(rng, p_supply)
        # Flags this node computes are bools, passed as they are (the encoder lays True and
        # False down as 1 and 0, the bits int() of them gives); a settable attribute goes
        # through int(), as it always did (a scenario may set any number).
        return self._send_adc(
            counts,
            spring,
            supply,
            int(self.adc_fault),
            not pot_ok,
            at_rail,
            supply_fault,
            not spring_ok or spring_clamped,
            not supply_ok or supply_clamped,
        )

    def _adc_heartbeat_frame(self) -> bytes:
        """The next ``ADC_Heartbeat`` (values in :data:`_ADC_HB_SIGNALS` order)."""
        volts, _ = _clamp(self._pot_supply_range, self.pot_supply_v)
        state = NodeState.FAULT if self.adc_fault else NodeState.OPERATIONAL
        return self._send_adc_hb(int(state), volts)

    def _heartbeat_frame(self, node: _CommandNode) -> bytes:
        """The next heartbeat of a command node (values in :data:`_NODE_HB_SIGNALS` order)."""
        send = self._send_valve_hb if node is self.valve else self._send_io_hb
        return send(int(node.state), node.rx_error_count)

    def _update_stuck(self, t_ns: int) -> None:
        """``FaultStuck``: error beyond tolerance and the stem not moving, for too long (the
        rule of :class:`~sim_plant.diagnostics.StuckMonitor`, shared with ``DirectIo``).

        Timed in the plant's time (:attr:`SimulatedStand.t_s`), the time the stem moves in: it
        equals the bus time except while a runner holds the plant still (the lockstep warm-up
        before t = 0), when a stem that cannot move is not a stuck stem."""
        del t_ns
        m = self._stuck
        m.tolerance, m.time_ns = self.stuck_tolerance, self.stuck_time_ns
        st = self.stand
        self.valve_stuck_flag = m.update(
            self.valve_opening_cmd, st.state.valve_position, round(st.t_s * 1e9)
        )

    def _valve_feedback_frame(self) -> bytes:
        """The next ``Valve_Feedback`` (values in :data:`_VALVE_FB_SIGNALS` order)."""
        st = self.stand
        state = st.state
        pos = min(max(state.valve_position, 0.0), 1.0)
        no_supply = no_instrument_air(
            state.supply_pressure_gauge_pa, self.instrument_air_min_gauge_pa
        )
        return self._send_valve_fb(  # (bools as they are, see _adc_frame)
            pos,
            int(self.valve_stuck_flag),
            no_supply,
            int(self.valve_overtemp),
            int(self.valve.tripped),
        )

    def _io_status_frame(self) -> bytes:
        """The next ``IO_Status`` (values in :data:`_IO_STATUS_SIGNALS` order)."""
        st = self.stand
        params = st.params
        inputs = st.inputs
        p_gauge = st.state.pressure_abs_pa - params.atmospheric_pressure_abs_pa
        return self._send_io_status(
            int(self.estop_ok),
            int(self.zone_clear),
            p_gauge > params.relief_setpoint_gauge_pa,  # (bools as they are, see _adc_frame)
            not inputs.bleed_open,
            int(st.exciter_enabled),
            int(self.io.tripped),
            int(inputs.supply_isolation_open),
            int(st.pressure_switch_high()),
        )

    # ------------------------------------------------------------------ receive

    def receive(self, t_ns: int) -> None:
        """Drain the bus (``recv(timeout=0)``), apply the good commands in arrival order, then
        evaluate the watchdogs at ``t_ns`` (docs/CAN.md "What a receiver checks" and
        "Timeouts"). Never raises for anything on the bus."""
        if not self._life_steady or self.stand.faults.active:  # (_update_life's own test)
            self._update_life(t_ns)
        errors = 0
        recv = self.bus.recv
        dispatch = self._dispatch
        for _ in range(self.max_frames_per_receive):
            try:
                msg = recv(0.0)  # (timeout=0.0)
            except can.CanError:
                # e.g. a foreign datagram on the udp_multicast port: consumed, counted
                self.recv_errors += 1
                errors += 1
                if errors > _MAX_RECV_ERRORS_PER_RECEIVE:
                    break
                continue
            if msg is None:
                break
            dispatch(msg, t_ns)
        for node in (self.valve, self.io):
            if node.silent:
                continue
            late = node.timed_out(t_ns)
            if node.tripped:
                if node.clear_requested and not late:
                    node.tripped = False  # outputs stay off until the next command
                    node.state = NodeState.OPERATIONAL
            elif late:
                self._trip(node)
            node.clear_requested = False

    def _dispatch(self, msg: can.Message, t_ns: int) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            self.dropped += 1
            return
        fid = msg.arbitration_id
        ext = msg.is_extended_id
        nodes = self._accept.get(fid) if not ext else None
        if nodes is None:
            if fid in self._known_ids and not ext:
                self.ignored += 1  # someone else's frame of the map (or our own echo)
            else:
                self.unknown_id += 1
            return
        data = msg.data
        for node in nodes:
            if node.silent:
                continue
            # node.rx.decode_checked(fid, data, ext), inlined (RxChecker.inline_parts)
            codecs, last = node.rx_parts
            c = codecs.get(fid)
            if c is None or c.is_extended_id != ext:
                error, values = RESULT_UNKNOWN_ID
            elif len(data) != c.length:
                error, values = RESULT_WRONG_DLC
            else:
                error, values = c.rx(data, last)
            if error is not None:
                node.count_error(error)
            if values is None:
                continue
            node.counters.received += 1
            if fid == node.heartbeat_id:
                node.last_heartbeat_ns = t_ns
                self.ctrl_state = int(values["CtrlState"])
                self.ctrl_mode = int(values["CtrlMode"])
            elif node is self.valve:
                node.last_command_ns = t_ns
                self._valve_command(values)
            else:
                node.last_command_ns = t_ns
                self._io_command(values)

    def _valve_command(self, values: Mapping[str, float]) -> None:
        node = self.valve
        enable = bool(values["ValveEnable"])
        opening = float(values["ValveOpeningCmd"])
        if node.tripped:
            # Leaving a trip is deliberate: a good command with ValveEnable = 0 (docs/CAN.md),
            # taking effect at the end of this receive if no timeout is then active.
            node.clear_requested = not enable
            return
        node.state = NodeState.OPERATIONAL
        self._drive_valve(opening, enable)

    def _io_command(self, values: Mapping[str, float]) -> None:
        node = self.io
        bleed = bool(values["BleedSolenoidEnergise"])
        exciter = bool(values["ExciterEnable"])
        beacon = bool(values["WarningBeacon"])
        isolation = bool(values["SupplyIsolationOpen"])
        if node.tripped:
            # Leaving a trip: a good IO_Command with every output off (docs/CAN.md), taking
            # effect at the end of this receive if no timeout is then active. The beacon is
            # left on until the first command after the trip.
            node.clear_requested = not (bleed or exciter or isolation)
            return
        node.state = NodeState.OPERATIONAL
        self._drive_io(bleed, exciter, beacon=beacon, isolation=isolation)

    def _trip(self, node: _CommandNode) -> None:
        node.tripped = True
        node.state = NodeState.SAFE_STATE
        node.counters.watchdog_trips += 1
        if node is self.valve:
            self._drive_valve(0.0, False)
        else:
            self._drive_io(False, False, beacon=True)

    def _drive_valve(self, opening: float, enable: bool) -> None:
        self.valve_enable_cmd = enable
        self.valve_opening_cmd = opening if enable else 0.0
        self.stand.set_valve(opening, enable)

    def _drive_io(
        self, bleed_energised: bool, exciter_enable: bool, *, beacon: bool, isolation: bool = False
    ) -> None:
        self.bleed_energised_cmd = bleed_energised
        self.exciter_enable_cmd = exciter_enable
        self.isolation_open_cmd = isolation
        self.beacon_on = beacon
        self.stand.set_io(bleed_energised, exciter_enable, supply_isolation_open=isolation)

    # ------------------------------------------------------------------ real time

    def run_realtime(
        self,
        stop_event: threading.Event,
        clock: Callable[[], int] = time.monotonic_ns,
        *,
        sleep: Callable[[float], None] = time.sleep,
        on_period: Callable[[int], None] | None = None,
    ) -> RealtimeStats:
        """Run the nodes and the plant against ``clock`` until ``stop_event`` is set.

        Each iteration on the absolute grid ``start + k·period_ns``: advance the stand by the
        measured dt since the previous iteration, call ``on_period(now_ns)`` (the place for a
        scenario to set faults or inputs, in this thread), ``transmit(now)``, ``receive(now)``.
        A late wake-up skips the whole periods it missed (counted in :attr:`realtime`).
        """
        stats = self.realtime
        period = self.period_ns
        start = clock()
        deadline = start
        last = start
        first = True
        while not stop_event.is_set():
            now = clock()
            dt = now - last
            if not first and dt > 0:
                self.stand.advance(dt / 1e9)
                stats.max_dt_ns = max(stats.max_dt_ns, dt)
            first = False
            last = now
            if on_period is not None:
                on_period(now)
            self.transmit(now)
            self.receive(now)
            stats.periods += 1
            stats.max_late_ns = max(stats.max_late_ns, now - deadline)
            deadline += period
            after = clock()
            if after >= deadline + period:  # whole periods missed: skip them, never bunch
                missed = (after - deadline) // period
                deadline += missed * period
                stats.skipped_periods += missed
                stats.overruns += 1
            stats.elapsed_ns = after - start
            if stop_event.is_set():
                break
            remaining = deadline - after
            if remaining > 0:
                sleep(remaining / 1e9)
        stats.elapsed_ns = clock() - start
        return stats

    # ------------------------------------------------------------------ reporting

    def counters(self) -> dict[str, Any]:
        """A JSON-able snapshot: per node, bus-level and real-time figures."""
        return {
            "adc": self.adc.counters.as_dict(),
            "valve": self.valve.counters.as_dict(),
            "io": self.io.counters.as_dict(),
            "unknown_id": self.unknown_id,
            "ignored": self.ignored,
            "dropped": self.dropped,
            "recv_errors": self.recv_errors,
            "valve_tripped": self.valve.tripped,
            "io_tripped": self.io.tripped,
            "realtime": self.realtime.as_dict(),
        }
