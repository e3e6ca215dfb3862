"""MAVLink 2 transport: the daemon as a MAVLink component, and a small client for ``airspringctl``.

Server side, :class:`MavlinkComponent`
=======================================
A non-blocking MAVLink 2 component on one UDP socket (``127.0.0.1`` by default). It is driven
by ONE consumer thread of the daemon (never by the control loop) and is not thread-safe:

- :meth:`MavlinkComponent.poll` reads the pending datagrams (at most ``max_datagrams_per_poll``
  per call), answers what the link answers by itself (parameters, message requests, unknown
  commands, unsigned commands), and returns the operator commands as :class:`Inbound` items.
  Malformed datagrams are counted and ignored; ``poll`` never raises for anything a peer sends.
- :meth:`MavlinkComponent.ack` answers one :class:`Inbound` with a ``COMMAND_ACK`` to its sender;
  a refusal is preceded by a ``STATUSTEXT`` with the reason.
- :meth:`MavlinkComponent.publish` takes the latest per-cycle report (any mapping with the keys
  below, e.g. ``dataclasses.asdict(report)`` or a dict built from it) at any rate and sends
  ``HEARTBEAT`` + ``SYS_STATUS`` at 1 Hz and ``NAMED_VALUE_FLOAT`` at ``telemetry_hz``.
- :meth:`MavlinkComponent.statustext` sends an event text, rate-limited by a token bucket; the
  texts the bucket holds back are counted and reported later as "N messages suppressed".

Every peer that sends us a datagram is remembered (up to ``max_peers``, forgotten after
``peer_timeout_s`` of silence) and receives the telemetry; answers go to the asking peer only.
When the table is full, a new peer takes the place of the longest-silent one only if that one
has been silent for ``idle_evict_s`` (5 s: a one-shot ``airspringctl`` or a closed ground
station; a live one sends HEARTBEAT at 1 Hz). Otherwise nobody is evicted: the new peer gets one
STATUSTEXT saying it is refused (at most one per ``refusal_interval_s`` per address) and nothing
else; counted in ``peers_refused``.

Inbound protection, before any parsing: with ``allow_networks`` (the daemon's
``daemon.mavlink.allow``), a datagram from a source outside them (loopback always passes) is
dropped unanswered (``refused_network``); a datagram longer than ``max_datagram_bytes`` (a few
MAVLink frames; 2 KiB) is dropped (``oversized``); each source address has a token bucket of
``peer_rate_hz`` datagrams per second (burst ``peer_burst``), beyond which its datagrams are
dropped unread (``rate_limited``); the per-address buckets are a bounded table (addresses past
it share one bucket). Each :meth:`poll` reads at most ``max_datagrams_per_poll`` datagrams, so
the parse work per call is bounded whatever arrives.

Identity. ``MAV_TYPE_GENERIC`` with ``MAV_AUTOPILOT_GENERIC``, component id 1, system id 1 by
default. QGroundControl shows a vehicle only for component 1, a non-zero system id and a type
other than GCS / ONBOARD_CONTROLLER / GIMBAL / ADSB (pymavlink's ``probably_vehicle_heartbeat``
applies the same rule and also rejects ``MAV_AUTOPILOT_INVALID``). GENERIC is the honest choice:
every specific type (GROUND_ROVER, SUBMARINE, …) makes QGC and MAVProxy load that vehicle's
firmware plugin, mode names and setup pages, which would all be wrong for a test stand.

Commands (``COMMAND_LONG``, and ``COMMAND_INT`` with the same params 1–4)
--------------------------------------------------------------------------
====== ============================== ============================================ ==========
id     name                           params                                       Inbound
====== ============================== ============================================ ==========
400    MAV_CMD_COMPONENT_ARM_DISARM   p1: 1 arm / 0 disarm (p2 "force" ignored)     ARM/DISARM
176    MAV_CMD_DO_SET_MODE            p2: custom mode (see :data:`CUSTOM_MODES`)    MODE
31000  STAND_SET_HEIGHT               p1: height command relative to H, m           SET_HEIGHT
31001  STAND_STEP                     p1: change of the height command, m          STEP
31002  STAND_SEAL                     none (= DO_SET_MODE sealed)                   MODE
31003  STAND_EXCITER                  p1: 1 request / 0 release                     EXCITER_*
31004  STAND_RESET                    none                                          RESET
31005  STAND_RECORD                   p1: 1 start / 0 stop                          RECORD_*
31006  STAND_WEIGHT_RATE              p1: known weight rate, N/s (negative: drain)  WEIGHT_RATE
31007  STAND_SIM_FAULT                p1: index in SIM_FAULT_NAMES, p2: value,      SIM_FAULT
                                      p3: 1 set / 0 clear (embedded simulator only)
31008  STAND_SIM_INPUT                p1: 0 estop / 1 personnel_zone, p2: 1 good    SIM_INPUT
                                      (released/clear) / 0 bad (simulator only)
31009  STAND_STATUS                   none; read-only: the status as JSON in one   STATUS
                                      chunked STATUSTEXT ("STATUS {...}", DEBUG) to
                                      the asker, then ACCEPTED (signed or not)
31010  STAND_PROGRAMME                p1: 1 start / 0 abort / 2 input (answer to    PROGRAMME
                                      its prompt, SI, in p3); p2: index in
                                      PROGRAMME_NAMES; p3..p7 the programme's
                                      arguments (airspring_rt.app.programme_host)
512    MAV_CMD_REQUEST_MESSAGE        p1: 0 HEARTBEAT, 1 SYS_STATUS, 148 AUTOPILOT_VERSION (link)
520    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES                                       (link)
other  anything else                  → COMMAND_ACK UNSUPPORTED at once (e.g. MAVProxy's 410)
====== ============================== ============================================ ==========

The stand's ids are the first ten of common.xml's user band (31000–31014, "user defined"
WAYPOINT_USER/SPATIAL_USER/USER commands), which neither ArduPilot nor PX4 use. Custom modes:
0 standby, 1 type0, 2 type1, 3 sealed (:data:`CUSTOM_MODES`), also in the HEARTBEAT's
``custom_mode``. Parameters that are not finite or not one of the allowed values are refused
by the link itself (DENIED + reason) and never reach the daemon; so is any command whose seven
parameters are not all finite, including those of commands that take none (STAND_SEAL,
STAND_RESET): a NaN is never "ignored". The values themselves are bounded by the cycle against
one table (:class:`airspring_rt.commands.CommandBounds`), the same for every entry point.

Retransmissions: a ``COMMAND_LONG`` with ``confirmation`` > 0 that repeats the last command
from the same (system, component) within :data:`RETRANSMIT_WINDOW_NS` is not executed again:
the first answer is re-sent (or, if not yet answered, the repeat is dropped). So a lost ACK
never turns one "step" into two.

Parameters
----------
``PARAM_REQUEST_LIST``, ``PARAM_REQUEST_READ`` and ``PARAM_SET`` are answered with
``PARAM_VALUE`` from a :class:`ParamTable`: typed (REAL32 or INT32, values sent C-cast, as
ArduPilot does, and declared so in AUTOPILOT_VERSION's capabilities), bounded, with a
``writable_now`` predicate (e.g. only while disarmed). Every PARAM_SET gets a PARAM_VALUE, a
refused one with the unchanged value, after a STATUSTEXT ``"NAME: reason"`` to the sender. A
PARAM_SET or READ naming an unknown parameter gets only the STATUSTEXT (``"unknown parameter
NAME"``): a PARAM_VALUE for a parameter that does not exist would enter the GCS's cache. An
empty table answers PARAM_REQUEST_LIST with one PARAM_VALUE carrying ``param_count=0``,
``param_index=65535`` and an empty id, so a GCS sees "zero parameters" instead of waiting.
Accepted changes are queued (:meth:`ParamTable.drain_changes`) and optionally passed to an
``on_change`` callback (called in the consumer thread; if it raises, the change is refused).

SYS_STATUS bits (:data:`SYS_STATUS_BITS`)
-----------------------------------------
MAVLink has no bits for an air-spring stand; each subsystem borrows the closest
``MAV_SYS_STATUS_SENSOR`` bit:

=============== ===================================== ==============================================
name            bit                                   healthy when (default, from the report)
=============== ===================================== ==============================================
height_sensor   LASER_POSITION (0x100)                ``height_m`` finite (potentiometer via ADC)
spring_pressure ABSOLUTE_PRESSURE (0x8)               ``pressure_gauge_pa`` finite
supply_pressure DIFFERENTIAL_PRESSURE (0x10)          ``supply_pressure_gauge_pa`` finite
valve_node      MOTOR_OUTPUTS (0x8000)                ``valve_position`` finite (valve ECU answers)
io_node         PROXIMITY (0x4000000)                 ``io_errors`` == 0 (E-stop, zone, bleed node)
height_control  Z_ALTITUDE_CONTROL (0x2000)           reports fresh, state ≠ fault, no I/O fault;
                                                      enabled when armed in type0/type1
travel_fence    GEOFENCE (0x100000)                   no travel trip (see below)
estimators      AHRS (0x200000)                       no gas-law / force-balance / leak trip
recorder        LOGGING (0x1000000)                   present if the report has ``recording``;
                                                      enabled = ``recording``; ``recorder_ok``
prearm          MAV_SYS_STATUS_PREARM_CHECK           ``ready_to_arm`` true, or armed
=============== ===================================== ==============================================

Besides, each active trip (the report's ``trips``; ``faults`` when it has none) marks
the subsystem it concerns unhealthy (:data:`TRIP_SUBSYSTEMS`): ``travel_limit``,
``exciter_window`` and ``bleed_capacity`` the travel fence (GEOFENCE, the only "fence
breach"); ``overpressure``, ``pressure_sensor``, ``pressure_switch`` the spring pressure;
``supply_pressure_low`` the supply; ``height_sensor`` the height sensor; ``estop``, the valve
rows and the bleed, isolation and exciter feedback rows the outputs (MOTOR_OUTPUTS);
``personnel_zone`` the I/O node (PROXIMITY: the zone's door / light curtain); ``gas_balance``,
``force_balance``, ``leak`` the estimators (AHRS); ``node_lost``, ``bus_integrity``,
``loop_overrun`` height control; ``weight_change`` none (no part is at fault).

A report may override any of these with ``sensors_present`` / ``sensors_enabled`` /
``sensors_healthy`` mappings from the names above to bools.

Report keys read by :meth:`MavlinkComponent.publish` (all optional): ``state`` ("disarmed",
"armed", "fault"; a :class:`~airspring_rt.cycle.State` works), ``mode`` (a Mode or its
value), ``height_m``, ``height_error_m``, ``pressure_gauge_pa``, ``supply_pressure_gauge_pa``,
``valve_command``, ``valve_position``, ``io_errors``, ``faults``, ``exec_ns``, ``dt_ns``,
``lateness_ns`` (wake-up lateness from the runner), ``ready_to_arm``, ``recording``,
``recorder_ok`` and the override mappings above. HEARTBEAT ``system_status``: BOOT before the
first report, CRITICAL when the last report is older than ``stale_after_s`` or the state is
fault, ACTIVE when armed, STANDBY otherwise.

NAMED_VALUE_FLOAT names (:data:`NAMED_VALUES`, SI units in the name): ``h_m``, ``h_err_m``,
``p_gauge_pa``, ``valve_cmd`` (0..1), ``mode`` (custom mode number), ``late_us`` (the worst
wake-up lateness since the last telemetry, uncapped), ``exec_us``; and, when the report
carries them (the daemon's loop health over the last minute), ``miss_min`` (missed periods),
``gap_us`` (worst gap between two cycles), ``late99_us`` and ``exec99_us`` (p99 lateness and
execution).

Signing
-------
With ``signing_key`` (32 bytes, see :func:`load_signing_key`) every outgoing message is signed
and every STATE-CHANGING message — the commands of the table above and PARAM_SET — must carry
a valid MAVLink 2 signature with that key and a timestamp newer than the last one accepted
from the same (link id, system, component) stream; a stream seen for the first time may be at
most one minute behind our clock (the rule of pymavlink's ``check_signature``); no timestamp
may be more than ``max_future_skew_s`` (10 s) *ahead* of our wall clock. Anything else is
refused (COMMAND_ACK DENIED, or PARAM_VALUE with the old value, after a STATUSTEXT "unsigned
command refused" / "bad signature: command refused" / "replayed command refused" / "signing
timestamp … ahead …") and counted in ``refused_unsigned`` / ``refused_bad_signature`` /
``refused_replay`` / ``refused_future``.

Two ways signing could be turned against the operator are closed. A received timestamp never
moves our own signing clock (ours follows the wall clock only), and a far-future one is
refused: one validly signed frame stamped years ahead can neither lock out every later command
nor make us sign ahead. The stream table is kept in ``signing_state`` (a JSON file, written
atomically after every accepted signed message), so a frame captured before a restart is
refused as a replay after it. Read-only traffic
(heartbeats, parameter reads and lists, message requests) and unknown commands are answered
whether signed or not, so an unsigned ground station can still watch.

The signature is checked here rather than by pymavlink: pymavlink's ``decode`` raises on a bad
signature (losing the message, so we could not answer or count it per kind), and its
``check_signature`` records a stream's timestamp *before* comparing the signature, so one
forged frame with a far-future timestamp would lock the real operator out until that time.
We verify the HMAC first and only then advance the stream's timestamp.

Client side, :class:`MavlinkClient`
===================================
A blocking client on a connected UDP socket, used by ``airspringctl``: ``wait_heartbeat``,
``command`` (retries with ``confirmation`` 0, 1, 2 within the timeout and returns the ACK and
the refusal reason), ``arm``/``disarm``/``set_mode``/…, ``status``, ``params_list``,
``param_get``, ``param_set``. Every failure to get an answer is a :class:`MavlinkError` with
a one-line message. The client signs what it sends when given a key; it does not authenticate
the telemetry it reads.
"""

from __future__ import annotations

import contextlib
import enum
import hashlib
import hmac
import ipaddress
import json
import math
import os
import socket
import stat
import struct
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from pymavlink.dialects.v20 import common as mavlink

from airspring_rt.cycle import Command, CommandKind, Mode
from airspring_rt.errors import AirspringError

__all__ = [
    "CUSTOM_MODES",
    "MAV_CMD_STAND_EXCITER",
    "MAV_CMD_STAND_PROGRAMME",
    "MAV_CMD_STAND_RECORD",
    "MAV_CMD_STAND_RESET",
    "MAV_CMD_STAND_SEAL",
    "MAV_CMD_STAND_SET_HEIGHT",
    "MAV_CMD_STAND_SIM_FAULT",
    "MAV_CMD_STAND_SIM_INPUT",
    "MAV_CMD_STAND_STATUS",
    "MAV_CMD_STAND_STEP",
    "MAV_CMD_STAND_WEIGHT_RATE",
    "MAX_TEXT_BYTES",
    "MODE_NUMBERS",
    "NAMED_VALUES",
    "PROGRAMME_NAMES",
    "SIM_FAULT_NAMES",
    "SIM_INPUT_NAMES",
    "SYS_STATUS_BITS",
    "TRIP_SUBSYSTEMS",
    "Inbound",
    "InboundKind",
    "MavlinkClient",
    "MavlinkComponent",
    "MavlinkError",
    "ParamSpec",
    "ParamTable",
    "ParamType",
    "SigningKeyError",
    "load_signing_key",
    "report_view",
    "result_name",
    "to_ascii",
]

Address = tuple[Any, ...]  # (host, port) for IPv4, (host, port, flowinfo, scope_id) for IPv6


class MavlinkError(AirspringError):
    """A MAVLink peer did not answer, answered nonsense, or the link cannot be set up."""


class SigningKeyError(MavlinkError):
    """The signing key file is missing, malformed or readable by others."""


# -- the command table ----------------------------------------------------------------------

MAV_CMD_STAND_SET_HEIGHT: Final = 31000
MAV_CMD_STAND_STEP: Final = 31001
MAV_CMD_STAND_SEAL: Final = 31002
MAV_CMD_STAND_EXCITER: Final = 31003
MAV_CMD_STAND_RESET: Final = 31004
MAV_CMD_STAND_RECORD: Final = 31005
MAV_CMD_STAND_WEIGHT_RATE: Final = 31006
MAV_CMD_STAND_SIM_FAULT: Final = 31007
MAV_CMD_STAND_SIM_INPUT: Final = 31008
#: Read-only: the daemon answers with its status as JSON in one chunked STATUSTEXT (severity
#: DEBUG, text ``STATUS {...}``, to the asking peer only) and then COMMAND_ACK ACCEPTED.
MAV_CMD_STAND_STATUS: Final = 31009
STATUS_PREFIX: Final = "STATUS "
#: A commissioning programme run by the daemon's I/O process (p1 action, p2 name index, p3..p7
#: its arguments; the daemon's programme host checks and bounds them).
MAV_CMD_STAND_PROGRAMME: Final = 31010
#: Programme names, in the order of STAND_PROGRAMME's p2 (airspring_rt.app.programme_host.BUILDERS;
#: tests/test_programme_host.py checks that the two agree).
PROGRAMME_NAMES: Final = (
    "sealed_bounce", "bleed_nozzle", "valve_gain", "area_slope", "effective_area",
    "step_type0", "step_type1", "square_step", "effective_area_drain",
)  # fmt: skip
PROGRAMME_ACTIONS: Final = {0.0: "abort", 1.0: "start", 2.0: "input"}
#: Fault names of the simulator, in the order of STAND_SIM_FAULT's p1 (sim_plant.faults.FAULTS;
#: tests/test_mavlink_link.py checks that the two agree).
SIM_FAULT_NAMES: Final = (
    "valve_stuck", "valve_node_silent", "adc_node_silent", "io_node_silent",
    "height_sensor_open", "height_sensor_frozen", "pressure_sensor_open", "leak",
    "supply_lost", "bus_off", "frame_corruption",
    # appended: the indices above are the wire protocol
    "height_sensor_stuck", "height_sensor_drift", "height_sensor_jump", "pressure_sensor_stuck",
    "supply_valve_stuck_open", "bleed_stuck_closed", "isolation_stuck_open",
    "pressure_switch_stuck_low", "rogue_adc", "rogue_adc_replay", "rogue_valve_command",
    "pressure_sensor_drift", "rogue_adc_tracking", "exciter_stuck_on",
)  # fmt: skip
SIM_INPUT_NAMES: Final = ("estop", "personnel_zone")

#: HEARTBEAT custom_mode and DO_SET_MODE param2 ↔ the stand's modes. The one mode table.
CUSTOM_MODES: Final[Mapping[int, Mode]] = {
    0: Mode.STANDBY,
    1: Mode.TYPE0,
    2: Mode.TYPE1,
    3: Mode.SEALED,
}
MODE_NUMBERS: Final[Mapping[Mode, int]] = {m: n for n, m in CUSTOM_MODES.items()}


class InboundKind(enum.StrEnum):
    """What an operator command asks for. Values equal :class:`CommandKind` values where the
    cycle executes the command; RECORD_* are for the recorder, not the cycle."""

    ARM = "arm"
    DISARM = "disarm"
    MODE = "mode"
    SET_HEIGHT = "set_height"
    STEP = "step"
    WEIGHT_RATE = "weight_rate"
    EXCITER_REQUEST = "exciter_request"
    EXCITER_RELEASE = "exciter_release"
    RESET = "reset"
    RECORD_START = "record_start"
    RECORD_STOP = "record_stop"
    SIM_FAULT = "sim_fault"
    SIM_INPUT = "sim_input"
    STATUS = "status"
    PROGRAMME = "programme"


_CYCLE_KINDS: Final = frozenset(
    k
    for k in InboundKind
    if k
    not in (
        InboundKind.RECORD_START,
        InboundKind.RECORD_STOP,
        InboundKind.SIM_FAULT,
        InboundKind.SIM_INPUT,
        InboundKind.STATUS,
        InboundKind.PROGRAMME,
    )
)


@dataclass(frozen=True, slots=True)
class Inbound:
    """One operator command received over MAVLink, waiting for :meth:`MavlinkComponent.ack`."""

    kind: InboundKind
    value: float  # metres, N/s … as the command table says; 0.0 when the command has none
    mode: Mode | None  # for MODE
    command_id: int  # the MAV_CMD, echoed in the COMMAND_ACK
    peer: Address  # the UDP address it came from; the ACK goes there
    source_system: int
    source_component: int
    signed: bool  # carried a valid signature with our key (False when signing is off)
    received_ns: int
    token: int = 0  # identifies the command for retransmission handling
    params: tuple[float, ...] = ()  # p1..p7 as received (SIM_FAULT / SIM_INPUT use them)

    def to_command(self, seq: int = 0) -> Command | None:
        """The cycle's :class:`Command` for this request, or None for RECORD_START/STOP."""
        if self.kind not in _CYCLE_KINDS:
            return None
        return Command(
            kind=CommandKind(self.kind.value),
            value=self.value,
            mode=self.mode,
            source=f"mavlink:{self.source_system}/{self.source_component}",
            seq=seq,
        )


_Mapped = tuple[InboundKind, float, Mode | None]


def _flag(p: float, on: InboundKind, off: InboundKind, what: str) -> _Mapped | str:
    if p == 1.0:
        return (on, 0.0, None)
    if p == 0.0:
        return (off, 0.0, None)
    return f"{what}: param1 must be 1 or 0, got {p:g}"


def _finite(kind: InboundKind, p: float, what: str) -> _Mapped | str:
    if not math.isfinite(p):
        return f"{what}: param1 must be finite"
    return (kind, p, None)


def _set_mode(p2: float) -> _Mapped | str:
    n = int(p2) if math.isfinite(p2) and p2 == int(p2) else -1
    mode = CUSTOM_MODES.get(n)
    if mode is None:
        allowed = ", ".join(f"{k} {m.value}" for k, m in CUSTOM_MODES.items())
        return f"unknown custom mode {p2:g} (allowed {allowed})"
    return (InboundKind.MODE, 0.0, mode)


def _sim_fault(p: Sequence[float]) -> _Mapped | str:
    i = p[0]
    if not (math.isfinite(i) and i == int(i) and 0 <= int(i) < len(SIM_FAULT_NAMES)):
        return f"sim fault: p1 must index SIM_FAULT_NAMES (0..{len(SIM_FAULT_NAMES) - 1})"
    if p[2] not in (0.0, 1.0) or not math.isfinite(p[1]):
        return "sim fault: p3 must be 1 (set) or 0 (clear), p2 finite"
    return (InboundKind.SIM_FAULT, p[1], None)


def _sim_input(p: Sequence[float]) -> _Mapped | str:
    if p[0] not in (0.0, 1.0) or p[1] not in (0.0, 1.0):
        return "sim input: p1 0 estop / 1 personnel_zone, p2 1 good / 0 bad"
    return (InboundKind.SIM_INPUT, p[1], None)


def _programme(p: Sequence[float]) -> _Mapped | str:
    if p[0] not in PROGRAMME_ACTIONS:
        return "programme: p1 must be 1 (start), 0 (abort) or 2 (input)"
    i = p[1]
    if p[0] == 1.0 and not (i == int(i) and 0 <= int(i) < len(PROGRAMME_NAMES)):
        return f"programme: p2 must index PROGRAMME_NAMES (0..{len(PROGRAMME_NAMES) - 1})"
    return (InboundKind.PROGRAMME, p[0], None)


# command id -> params (p1..p7) -> mapped request, or a reason to refuse it at once
_COMMANDS: Final[Mapping[int, Callable[[Sequence[float]], _Mapped | str]]] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: lambda p: _flag(
        p[0], InboundKind.ARM, InboundKind.DISARM, "arm/disarm"
    ),
    mavlink.MAV_CMD_DO_SET_MODE: lambda p: _set_mode(p[1]),
    MAV_CMD_STAND_SET_HEIGHT: lambda p: _finite(InboundKind.SET_HEIGHT, p[0], "set height"),
    MAV_CMD_STAND_STEP: lambda p: _finite(InboundKind.STEP, p[0], "step"),
    MAV_CMD_STAND_SEAL: lambda p: (InboundKind.MODE, 0.0, Mode.SEALED),
    MAV_CMD_STAND_EXCITER: lambda p: _flag(
        p[0], InboundKind.EXCITER_REQUEST, InboundKind.EXCITER_RELEASE, "exciter"
    ),
    MAV_CMD_STAND_RESET: lambda p: (InboundKind.RESET, 0.0, None),
    MAV_CMD_STAND_RECORD: lambda p: _flag(
        p[0], InboundKind.RECORD_START, InboundKind.RECORD_STOP, "record"
    ),
    MAV_CMD_STAND_WEIGHT_RATE: lambda p: _finite(InboundKind.WEIGHT_RATE, p[0], "weight rate"),
    MAV_CMD_STAND_SIM_FAULT: _sim_fault,
    MAV_CMD_STAND_SIM_INPUT: _sim_input,
    MAV_CMD_STAND_PROGRAMME: _programme,
}


#: A repeat (confirmation > 0) of the same command within this window is a retransmission.
RETRANSMIT_WINDOW_NS: Final = 3_000_000_000

# -- SYS_STATUS and NAMED_VALUE_FLOAT tables --------------------------------------------------

#: subsystem name -> MAV_SYS_STATUS_SENSOR bit (see the module docstring for the meaning).
SYS_STATUS_BITS: Final[Mapping[str, int]] = {
    "height_sensor": mavlink.MAV_SYS_STATUS_SENSOR_LASER_POSITION,
    "spring_pressure": mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
    "supply_pressure": mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE,
    "valve_node": mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS,
    "io_node": mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY,
    "height_control": mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL,
    "travel_fence": mavlink.MAV_SYS_STATUS_GEOFENCE,
    "estimators": mavlink.MAV_SYS_STATUS_AHRS,
    "recorder": mavlink.MAV_SYS_STATUS_LOGGING,
    "prearm": mavlink.MAV_SYS_STATUS_PREARM_CHECK,
}

#: active trip -> the SYS_STATUS subsystem it marks unhealthy (None: a warning about no part:
#: the stand is healthy). A ground station shows the part the trip concerns, and only the
#: travel rows show as a fence breach. Every interlock row is listed (a test checks it); a
#: fault that is not a row (an I/O write failure) marks ``height_control``.
TRIP_SUBSYSTEMS: Final[Mapping[str, str | None]] = {
    "estop": "valve_node",  # the chain has removed the outputs' power
    "personnel_zone": "io_node",  # the zone's door / light-curtain input
    "overpressure": "spring_pressure",
    "travel_limit": "travel_fence",
    "exciter_window": "travel_fence",
    "height_sensor": "height_sensor",
    "pressure_sensor": "spring_pressure",
    "gas_balance": "estimators",
    "force_balance": "estimators",
    "node_lost": "height_control",  # a node's watchdog vents: no control
    "bus_integrity": "height_control",  # no frame can be trusted: no control
    "valve_feedback": "valve_node",
    "valve_fault": "valve_node",
    "bleed_feedback": "valve_node",
    "isolation_feedback": "valve_node",
    "exciter_feedback": "valve_node",
    "leak": "estimators",  # the gas observer's unexplained outflow
    "valve_no_effect": "valve_node",
    "weight_change": None,  # a weight the loop holds: no part at fault
    "bleed_capacity": "travel_fence",  # the vehicle is about to leave the exciter window
    "supply_pressure_low": "supply_pressure",
    "loop_overrun": "height_control",
    "pressure_switch": "spring_pressure",
}

#: NAMED_VALUE_FLOAT name (≤ 10 chars) -> (report key, scale). "mode" is computed.
NAMED_VALUES: Final[Mapping[str, tuple[str, float]]] = {
    "h_m": ("height_m", 1.0),
    "h_err_m": ("height_error_m", 1.0),
    "p_gauge_pa": ("pressure_gauge_pa", 1.0),
    "valve_cmd": ("valve_command", 1.0),
    "mode": ("mode", 1.0),
    "late_us": ("lateness_ns", 1e-3),
    "exec_us": ("exec_ns", 1e-3),
    # the loop's timing over the last minute (sent only when the report carries them)
    "miss_min": ("missed_per_min", 1.0),
    "gap_us": ("worst_gap_ns", 1e-3),
    "late99_us": ("late_p99_ns", 1e-3),
    "exec99_us": ("exec_p99_ns", 1e-3),
}
_OPTIONAL_VALUES: Final = frozenset({"miss_min", "gap_us", "late99_us", "exec99_us"})
assert all(len(n) <= 10 for n in NAMED_VALUES)

_STATUSTEXT_LEN: Final = 50
#: chunk_seq is a uint8: 256 chunks, the last shorter than 50 bytes. Only a text longer than
#: that (12.8 kB) is cut; refusals and status are far shorter and arrive whole.
_MAX_TEXT_BYTES: Final = 255 * _STATUSTEXT_LEN + _STATUSTEXT_LEN - 1
MAX_TEXT_BYTES: Final = _MAX_TEXT_BYTES
"""The longest text a chunked STATUSTEXT carries whole (ASCII bytes); longer ones are cut."""
_UINT16_MAX: Final = 65535
_SIGNATURE_LEN: Final = 13  # link id (1) + timestamp (6) + signature (6)
_NEW_STREAM_SLACK: Final = 6000 * 1000  # 60 s in 10 µs units, as pymavlink
_BUCKETS_MAX: Final = 1024  # per-address rate buckets kept (the rest share one)
_TS_PER_S: Final = 100_000  # signing timestamp units (10 µs) per second
_SIGNING_EPOCH_S: Final = 1420070400  # 2015-01-01, the MAVLink signing epoch
_FLOAT32 = struct.Struct("<f")


def _names(value: object) -> tuple[str, ...]:
    """A report's ``faults`` / ``trips`` as names; a lone string is one name, anything not
    iterable none (a malformed report must not stop the telemetry)."""
    if isinstance(value, str):
        return (value,)
    if isinstance(value, Iterable):
        return tuple(str(v) for v in value)
    return ()


def _f32(x: float) -> float:
    """x rounded to float32, as PARAM_VALUE carries it."""
    try:
        return float(_FLOAT32.unpack(_FLOAT32.pack(x))[0])
    except OverflowError:
        return math.copysign(math.inf, x)


def _signing_timestamp(wall_ns: int) -> int:
    """MAVLink signing time: 10 µs units since 2015-01-01."""
    return max(0, (wall_ns - _SIGNING_EPOCH_S * 1_000_000_000) // 10_000)


_ASCII: Final = str.maketrans(
    {"±": "+/-", "−": "-", "–": "-", "—": "-", "µ": "u", "μ": "u", "°": "deg", "×": "x",
     "²": "^2", "³": "^3", "…": "...", "’": "'", "‘": "'", "“": '"', "”": '"', "≤": "<=",
     "≥": ">=", "≠": "!=", "→": "->", "Δ": "d"}
)  # fmt: skip


def to_ascii(text: str) -> str:
    """STATUSTEXT is ASCII in practice (pymavlink decodes it as ASCII, QGC as Latin-1):
    common symbols are spelled out, anything else becomes '?'."""
    return text.translate(_ASCII).encode("ascii", "replace").decode("ascii")


def _chunks(text: str) -> list[bytes]:
    """ASCII pieces of ≤ 50 bytes, ≤ 256 chunks in all; a chunked text ends with a chunk
    shorter than 50 bytes (an empty one if need be), as the MAVLink spec asks."""
    data = to_ascii(text).encode("ascii")
    if len(data) > _MAX_TEXT_BYTES:
        data = data[: _MAX_TEXT_BYTES - 3] + b"..."
    out = [data[i : i + _STATUSTEXT_LEN] for i in range(0, max(len(data), 1), _STATUSTEXT_LEN)]
    if len(out) > 1 and len(out[-1]) == _STATUSTEXT_LEN:
        out.append(b"")
    return out


# -- signing key ----------------------------------------------------------------------------


def load_signing_key(path: str | os.PathLike[str]) -> bytes:
    """Read a 32-byte MAVLink 2 signing key.

    Format: either exactly 32 raw bytes, or 64 hexadecimal digits (surrounding whitespace and a
    trailing newline allowed), e.g. ``openssl rand -hex 32 > key; chmod 600 key``. MAVProxy's
    ``signing setup PASSPHRASE`` uses SHA-256 of the passphrase as the key, so
    ``printf %s PASSPHRASE | sha256sum | cut -c1-64`` gives a file that matches it.

    Refused (:class:`SigningKeyError`): a file that group or others may read or write
    (``st_mode & 0o077``), a non-regular file, any other length, an all-zero key (which MAVLink
    uses to mean "signing off").
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc.strerror}") from exc
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"{p}: signing key is not a regular file")
    if st.st_mode & 0o077:
        raise SigningKeyError(
            f"{p}: signing key is accessible by group/others (mode {stat.S_IMODE(st.st_mode):o});"
            f" run: chmod 600 {p}"
        )
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc.strerror}") from exc
    key: bytes | None = None
    text = data.strip()
    if len(text) == 64:
        with contextlib.suppress(ValueError):
            key = bytes.fromhex(text.decode("ascii", "strict"))
    if key is None and len(data) == 32:
        key = data
    if key is None:
        raise SigningKeyError(
            f"{p}: signing key must be 64 hex digits or 32 raw bytes; found {len(data)} bytes"
        )
    if not any(key):
        raise SigningKeyError(f"{p}: an all-zero signing key means 'no signing'; refused")
    return key


def _check_key(key: bytes | None) -> bytes | None:
    if key is None:
        return None
    if len(key) != 32:
        raise SigningKeyError(f"signing key must be 32 bytes, got {len(key)}")
    if not any(key):
        raise SigningKeyError("an all-zero signing key means 'no signing'; refused")
    return bytes(key)


# -- parameters -----------------------------------------------------------------------------


class ParamType(enum.IntEnum):
    FLOAT = mavlink.MAV_PARAM_TYPE_REAL32
    INT = mavlink.MAV_PARAM_TYPE_INT32


def _always() -> bool:
    return True


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One tunable. ``writable_now`` is asked at every PARAM_SET (in the consumer thread);
    when it says no, the set is refused with ``locked_reason``."""

    name: str  # ≤ 16 ASCII characters, e.g. "CTL_KP"
    default: float
    min: float
    max: float
    type: ParamType = ParamType.FLOAT
    writable_now: Callable[[], bool] = _always
    locked_reason: str = "only while disarmed"
    description: str = ""

    def __post_init__(self) -> None:
        n = self.name
        if not n or len(n) > 16 or not n.isascii() or not n.isprintable() or " " in n:
            raise ValueError(f"parameter name {n!r}: 1..16 printable ASCII chars, no spaces")
        if not (math.isfinite(self.min) and math.isfinite(self.max) and self.min <= self.max):
            raise ValueError(f"parameter {n}: bounds [{self.min}, {self.max}] are not a range")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"parameter {n}: default {self.default} outside bounds")
        if self.type is ParamType.INT and any(
            v != int(v) for v in (self.default, self.min, self.max)
        ):
            raise ValueError(f"parameter {n}: integer parameter with non-integer bounds")


class ParamTable:
    """The component's parameters: specs, current values, and the queue of accepted changes.

    Values are changed by the link (:meth:`try_set`, from PARAM_SET) or by the daemon
    (:meth:`set_local`, e.g. after a SIGHUP reload). :meth:`drain_changes` may be called from
    another thread than the one that sets (``deque`` appends and pops are atomic).
    """

    def __init__(
        self,
        specs: Iterable[ParamSpec] = (),
        *,
        on_change: Callable[[str, float], None] | None = None,
    ) -> None:
        self._specs: list[ParamSpec] = list(specs)
        self._index: dict[str, int] = {}
        for i, s in enumerate(self._specs):
            if s.name in self._index:
                raise ValueError(f"duplicate parameter {s.name}")
            self._index[s.name] = i
        if len(self._specs) >= _UINT16_MAX:
            raise ValueError("too many parameters for the MAVLink parameter protocol")
        self._values: list[float] = [self._typed(s, s.default) for s in self._specs]
        self._on_change = on_change
        self._changes: deque[tuple[str, float]] = deque()

    @staticmethod
    def _typed(spec: ParamSpec, v: float) -> float:
        return float(round(v)) if spec.type is ParamType.INT else float(v)

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def names(self) -> list[str]:
        return [s.name for s in self._specs]

    def spec(self, name: str) -> ParamSpec:
        return self._specs[self._index[name]]

    def index(self, name: str) -> int:
        return self._index[name]

    def name_at(self, index: int) -> str | None:
        return self._specs[index].name if 0 <= index < len(self._specs) else None

    def get(self, name: str) -> float:
        return self._values[self._index[name]]

    def values(self) -> dict[str, float]:
        return {s.name: v for s, v in zip(self._specs, self._values, strict=True)}

    def try_set(self, name: str, value: float) -> tuple[bool, float, str]:
        """Validate and apply a change; returns (accepted, value now in force, reason)."""
        i = self._index.get(name)
        if i is None:
            return False, math.nan, f"unknown parameter {name}"
        spec, old = self._specs[i], self._values[i]
        if not math.isfinite(value):
            return False, old, f"{name}: value must be finite"
        # PARAM_SET carries float32: compare with float32-rounded bounds, then clamp.
        if not (_f32(spec.min) <= value <= _f32(spec.max)):
            return False, old, f"{name}: {value:g} outside [{spec.min:g}, {spec.max:g}]"
        if spec.type is ParamType.INT and value != round(value):
            return False, old, f"{name}: must be an integer, got {value:g}"
        new = self._typed(spec, min(max(value, spec.min), spec.max))
        try:
            writable = bool(spec.writable_now())
        except Exception as exc:
            return False, old, f"{name}: cannot check if writable ({type(exc).__name__})"
        if not writable:
            return False, old, f"{name}: {spec.locked_reason}"
        self._values[i] = new
        if self._on_change is not None:
            try:
                self._on_change(name, new)
            except Exception as exc:
                self._values[i] = old
                return False, old, f"{name}: rejected ({type(exc).__name__}: {exc})"
        self._changes.append((name, new))
        return True, new, ""

    def set_local(self, name: str, value: float) -> None:
        """The daemon changed a value itself (no checks but the bounds; not queued)."""
        spec = self.spec(name)
        if not (math.isfinite(value) and spec.min <= value <= spec.max):
            raise ValueError(f"{name}: {value!r} outside [{spec.min}, {spec.max}]")
        self._values[self._index[name]] = self._typed(spec, value)

    def drain_changes(self) -> list[tuple[str, float]]:
        """Accepted PARAM_SET changes since the last call, oldest first."""
        out: list[tuple[str, float]] = []
        while True:
            try:
                out.append(self._changes.popleft())
            except IndexError:
                return out


# -- the component --------------------------------------------------------------------------


def report_view(report: object, **extra: object) -> dict[str, object]:
    """A shallow ``{field: value}`` of a dataclass report (e.g. a ``CycleReport``) plus
    ``extra`` keys the cycle does not know (``lateness_ns``, ``ready_to_arm``,
    ``recording`` …), for :meth:`MavlinkComponent.publish`. Unlike ``dataclasses.asdict`` it
    does not copy nested values."""
    names = getattr(report, "__dataclass_fields__", None)
    if names is None:
        raise TypeError(f"report_view needs a dataclass instance, got {type(report).__name__}")
    out = {n: getattr(report, n) for n in names}
    out.update(extra)
    return out


class _Outgoing:
    """Where pymavlink's ``send`` writes: frames are collected, then sent to the peers."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


@dataclass(slots=True)
class _CmdRecord:
    command_id: int
    params: tuple[float, ...]
    confirmation: int
    received_ns: int
    token: int
    answer: tuple[int, str] | None = None  # (MAV_RESULT, refusal reason)


@dataclass(slots=True)
class _Stats:
    datagrams: int = 0
    messages: int = 0
    malformed: int = 0
    unknown_messages: int = 0
    not_for_us: int = 0
    heartbeats: int = 0
    commands: dict[int, int] = field(default_factory=dict)
    unsupported: int = 0
    denied_by_link: int = 0
    retransmissions: int = 0
    refused_unsigned: int = 0
    refused_bad_signature: int = 0
    refused_replay: int = 0
    refused_future: int = 0
    signing_state_errors: int = 0
    params_set: int = 0
    params_refused: int = 0
    param_reads: int = 0
    param_lists: int = 0
    acks_sent: int = 0
    statustext_sent: int = 0
    statustext_suppressed: int = 0
    send_errors: int = 0
    recv_errors: int = 0
    peers_forgotten: int = 0
    peers_refused: int = 0
    rate_limited: int = 0
    oversized: int = 0
    refused_network: int = 0


class MavlinkComponent:
    """The daemon's MAVLink 2 component on a non-blocking UDP socket (see the module doc)."""

    def __init__(
        self,
        bind_host: str = "127.0.0.1",
        bind_port: int = 14550,
        *,
        system_id: int = 1,
        component_id: int = 1,
        mav_type: int = mavlink.MAV_TYPE_GENERIC,
        signing_key: bytes | None = None,
        params: ParamTable | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
        wall_clock_ns: Callable[[], int] = time.time_ns,
        telemetry_hz: float = 10.0,
        heartbeat_hz: float = 1.0,
        statustext_burst: int = 10,
        statustext_rate_hz: float = 5.0,
        stale_after_s: float = 2.0,
        peer_timeout_s: float = 30.0,
        max_peers: int = 8,
        max_datagrams_per_poll: int = 64,
        sw_version: int = 0x00010000,
        signing_state: str | os.PathLike[str] | None = None,
        max_future_skew_s: float = 10.0,
        peer_rate_hz: float = 200.0,
        peer_burst: int = 400,
        max_datagram_bytes: int = 2048,
        refusal_interval_s: float = 10.0,
        idle_evict_s: float = 5.0,
        allow_networks: Iterable[ipaddress.IPv4Network | ipaddress.IPv6Network] = (),
    ) -> None:
        if not (1 <= system_id <= 255 and 1 <= component_id <= 255):
            raise ValueError("system_id and component_id must be 1..255")
        if mav_type in (
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink.MAV_TYPE_GIMBAL,
            mavlink.MAV_TYPE_ADSB,
        ):
            raise ValueError("mav_type must be a vehicle type that ground stations show")
        if telemetry_hz <= 0 or heartbeat_hz <= 0 or statustext_rate_hz <= 0:
            raise ValueError("rates must be positive")
        self.system_id = system_id
        self.component_id = component_id
        self.mav_type = mav_type
        self.params = params if params is not None else ParamTable()
        self._clock = clock
        self._wall_ns = wall_clock_ns
        self._key = _check_key(signing_key)
        family = socket.AF_INET6 if ":" in bind_host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            self._sock.bind((bind_host, bind_port))
        except OSError:
            self._sock.close()
            raise
        self._out = _Outgoing()
        self._mav = mavlink.MAVLink(self._out, system_id, component_id)
        if self._key is not None:
            self._mav.signing.secret_key = self._key
            self._mav.signing.sign_outgoing = True
            self._mav.signing.link_id = 0
            self._mav.signing.timestamp = _signing_timestamp(wall_clock_ns())
        self._max_future = int(max_future_skew_s * _TS_PER_S)
        self._future_s = 0.0
        self._state_path = Path(signing_state) if signing_state is not None else None
        self._streams: dict[tuple[int, int, int], int] = self._load_streams()
        self._peers: dict[Address, int] = {}  # address -> last heard (clock ns)
        self._max_peers = max_peers
        self._peer_timeout_ns = int(peer_timeout_s * 1e9)
        self._max_dgrams = max_datagrams_per_poll
        self._max_dgram_bytes = max_datagram_bytes
        self._rate_per_ns = peer_rate_hz / 1e9
        self._burst = float(peer_burst)
        self._buckets: dict[Address, list[float]] = {}  # address -> [tokens, last ns]
        self._shared_bucket = [self._burst, 0.0]
        self._refused_at: dict[Address, int] = {}
        self._refusal_ns = int(refusal_interval_s * 1e9)
        self._idle_evict_ns = int(idle_evict_s * 1e9)
        self._allow = tuple(allow_networks)
        self._allowed: dict[str, bool] = {}  # source host -> verdict (bounded)
        self._hb_period_ns = int(1e9 / heartbeat_hz)
        self._tm_period_ns = int(1e9 / telemetry_hz)
        self._stale_ns = int(stale_after_s * 1e9)
        self._start_ns = clock()
        self._next_hb_ns = self._start_ns
        self._next_tm_ns = self._start_ns
        self._report: Mapping[str, object] | None = None
        self._report_ns = 0
        self._bucket_cap = float(max(1, statustext_burst))
        self._bucket = self._bucket_cap
        self._bucket_rate = statustext_rate_hz
        self._bucket_ns = self._start_ns
        self._suppressed_pending = 0
        self._suppressed_worst = mavlink.MAV_SEVERITY_DEBUG
        self._text_id = 0
        self._cmd_records: dict[tuple[int, int], _CmdRecord] = {}
        self._token = 0
        self._sw_version = sw_version
        self._stats = _Stats()

    # -- plumbing -----------------------------------------------------------------------

    @property
    def address(self) -> Address:
        """The bound (host, port), useful with ``bind_port=0``."""
        return tuple(self._sock.getsockname())

    @property
    def signing(self) -> bool:
        return self._key is not None

    def fileno(self) -> int:
        """For ``select``/``selectors`` in the consumer thread."""
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> MavlinkComponent:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def peers(self) -> list[Address]:
        return list(self._peers)

    def _frames(self, msgs: Iterable[Any]) -> list[bytes]:
        if self._key is not None:
            wall = _signing_timestamp(self._wall_ns())
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, wall)
        for m in msgs:
            self._mav.send(m)
        frames, self._out.frames = self._out.frames, []
        return frames

    def _sendto(self, msgs: Iterable[Any], dests: Iterable[Address]) -> None:
        dests = list(dests)
        if not dests:
            return
        for frame in self._frames(msgs):
            for d in dests:
                try:
                    self._sock.sendto(frame, d)
                except OSError:
                    self._stats.send_errors += 1

    def _touch_peer(self, addr: Address, now_ns: int) -> bool:
        """Remember (or refresh) a peer; False when the table is full (nobody is evicted)."""
        if addr not in self._peers and len(self._peers) >= self._max_peers:
            oldest = min(self._peers, key=self._peers.__getitem__)
            if now_ns - self._peers[oldest] >= self._idle_evict_ns:  # gone quiet: a one-shot
                del self._peers[oldest]  # client (airspringctl) or a closed ground station
                self._stats.peers_forgotten += 1
                self._peers[addr] = now_ns
                return True
            self._stats.peers_refused += 1
            last = self._refused_at.get(addr)
            if last is None or now_ns - last >= self._refusal_ns:
                if len(self._refused_at) >= 4 * _BUCKETS_MAX:
                    self._refused_at.clear()
                self._refused_at[addr] = now_ns
                text = f"refused: peer table full ({self._max_peers} ground stations)"
                self._sendto(self._statustext_msgs(mavlink.MAV_SEVERITY_WARNING, text), [addr])
            return False
        self._peers[addr] = now_ns
        return True

    def _host_allowed(self, host: str) -> bool:
        ok = self._allowed.get(host)
        if ok is None:
            try:
                ip = ipaddress.ip_address(host.split("%", 1)[0])
            except ValueError:
                ok = False
            else:
                ip = getattr(ip, "ipv4_mapped", None) or ip
                ok = ip.is_loopback or any(ip in n for n in self._allow)
            if len(self._allowed) >= _BUCKETS_MAX:
                self._allowed.clear()
            self._allowed[host] = ok
        return ok

    def _admit(self, addr: Address, size: int, now_ns: int) -> bool:
        """Before parsing: the allow-list, size, then the address's token bucket."""
        if self._allow and not self._host_allowed(addr[0]):
            self._stats.refused_network += 1
            return False
        if size > self._max_dgram_bytes:
            self._stats.oversized += 1
            return False
        b = self._buckets.get(addr)
        if b is None:
            if len(self._buckets) < _BUCKETS_MAX:
                b = self._buckets[addr] = [self._burst, float(now_ns)]
            else:
                b = self._shared_bucket
        tokens = min(self._burst, b[0] + (now_ns - b[1]) * self._rate_per_ns)
        b[1] = float(now_ns)
        if tokens < 1.0:
            b[0] = tokens
            self._stats.rate_limited += 1
            return False
        b[0] = tokens - 1.0
        return True

    def _expire_peers(self, now_ns: int) -> None:
        for a, t in list(self._peers.items()):
            if now_ns - t > self._peer_timeout_ns:
                del self._peers[a]
                self._stats.peers_forgotten += 1
        if len(self._buckets) >= _BUCKETS_MAX // 2:  # full buckets of silent addresses go
            full = self._burst - 1.0
            for a, b in list(self._buckets.items()):
                if b[0] + (now_ns - b[1]) * self._rate_per_ns >= full and a not in self._peers:
                    del self._buckets[a]

    # -- receiving ----------------------------------------------------------------------

    def poll(self, now_ns: int | None = None) -> list[Inbound]:
        """Read pending datagrams (bounded), answer what the link answers, return commands."""
        now = self._clock() if now_ns is None else now_ns
        out: list[Inbound] = []
        for _ in range(self._max_dgrams):
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._stats.recv_errors += 1
                break
            self._stats.datagrams += 1
            if not self._admit(tuple(addr), len(data), now):
                continue
            try:
                self._datagram(data, tuple(addr), now, out)
            except Exception:  # a peer must never be able to raise through poll
                self._stats.malformed += 1
        self._tick(now)
        return out

    def _datagram(self, data: bytes, addr: Address, now: int, out: list[Inbound]) -> None:
        parser = mavlink.MAVLink(None, self.system_id, self.component_id)
        parser.robust_parsing = True  # bad prefixes and CRCs become BAD_DATA, not exceptions
        try:
            msgs = parser.parse_buffer(bytearray(data)) or []
        except Exception:
            self._stats.malformed += 1
            return
        bad = parser.buf_len() > 0 or not msgs  # a truncated frame is left in the buffer
        good = []
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA":
                bad = True
            elif t == "UNKNOWN" or m.get_msgId() < 0:
                self._stats.unknown_messages += 1
            else:
                good.append(m)
        if bad:
            self._stats.malformed += 1
        if not good:
            return
        new_peer = addr not in self._peers
        if not self._touch_peer(addr, now):
            return
        if new_peer:  # a new ground station sees us at once, not at the next 1 Hz tick
            self._sendto([self._heartbeat(now), self._sys_status(now)], [addr])
        for m in good:
            self._stats.messages += 1
            self._message(m, addr, now, out)

    def _for_us(self, target_system: int, target_component: int) -> bool:
        ok = target_system in (0, self.system_id) and target_component in (0, self.component_id)
        if not ok:
            self._stats.not_for_us += 1
        return ok

    def _signature(self, m: Any) -> str:
        """'ok', 'unsigned', 'bad', 'future' or 'replay' for a received message (key
        configured)."""
        assert self._key is not None
        buf = bytes(getattr(m, "_msgbuf", b""))
        hdr = m.get_header()
        if len(buf) < 10 + 2 + _SIGNATURE_LEN or buf[0] != mavlink.PROTOCOL_MARKER_V2:
            return "unsigned"
        if not (hdr.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED):
            return "unsigned"
        want = hashlib.sha256(self._key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(want, buf[-6:]):
            return "bad"
        link_id = buf[-13]
        tlow, thigh = struct.unpack("<IH", buf[-12:-6])
        ts = tlow + (thigh << 32)
        now_ts = _signing_timestamp(self._wall_ns())
        if ts > now_ts + self._max_future:
            self._future_s = (ts - now_ts) / _TS_PER_S
            return "future"  # refused, and it moves nothing
        stream = (link_id, hdr.srcSystem, hdr.srcComponent)
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts + _NEW_STREAM_SLACK < now_ts:
            return "replay"
        self._streams[stream] = ts
        self._save_streams()
        return "ok"

    def _load_streams(self) -> dict[tuple[int, int, int], int]:
        """The persisted stream table (empty when there is none or it cannot be read)."""
        path = self._state_path
        if path is None or not path.exists():
            return {}
        try:
            raw = json.loads(path.read_text())
            return {
                (int(k[0]), int(k[1]), int(k[2])): int(v)
                for k, v in ((key.split(","), val) for key, val in raw["streams"].items())
            }
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
            raise SigningKeyError(
                f"{path}: the signing stream table cannot be read ({exc}); without it a frame "
                "captured before this restart could be replayed. Remove the file only if no "
                "signed frame of the last minute can have been captured"
            ) from exc

    def _save_streams(self) -> None:
        path = self._state_path
        if path is None:
            return
        text = json.dumps(
            {"streams": {f"{a},{b},{c}": t for (a, b, c), t in self._streams.items()}}
        )
        tmp = path.with_name(path.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except OSError:
            self._stats.signing_state_errors += 1

    def _check_signed(self, m: Any) -> tuple[bool, str]:
        """(allowed, refusal text) for a state-changing message; counts refusals."""
        if self._key is None:
            return True, ""
        sig = self._signature(m)
        if sig == "ok":
            return True, ""
        if sig == "unsigned":
            self._stats.refused_unsigned += 1
            return False, "unsigned command refused"
        if sig == "bad":
            self._stats.refused_bad_signature += 1
            return False, "bad signature: command refused"
        if sig == "future":
            self._stats.refused_future += 1
            return False, (
                f"signing timestamp {self._future_s:.0f} s ahead of the daemon's clock: command "
                "refused (check the ground station's clock)"
            )
        self._stats.refused_replay += 1
        return False, "replayed command refused"

    def _message(self, m: Any, addr: Address, now: int, out: list[Inbound]) -> None:
        t = m.get_type()
        if t == "HEARTBEAT":
            self._stats.heartbeats += 1
        elif t == "COMMAND_LONG":
            if self._for_us(m.target_system, m.target_component):
                p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
                self._command(m, m.command, p, m.confirmation, addr, now, out)
        elif t == "COMMAND_INT":
            if self._for_us(m.target_system, m.target_component):
                p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
                self._command(m, m.command, p, 0, addr, now, out)
        elif t == "PARAM_REQUEST_LIST":
            if self._for_us(m.target_system, m.target_component):
                self._stats.param_lists += 1
                self._param_list(addr)
        elif t == "PARAM_REQUEST_READ":
            if self._for_us(m.target_system, m.target_component):
                self._stats.param_reads += 1
                self._param_read(m, addr)
        elif t == "PARAM_SET" and self._for_us(m.target_system, m.target_component):
            self._param_set(m, addr)

    def _command(
        self,
        m: Any,
        cmd: int,
        params: tuple[float, ...],
        confirmation: int,
        addr: Address,
        now: int,
        out: list[Inbound],
    ) -> None:
        src = (m.get_srcSystem(), m.get_srcComponent())
        self._stats.commands[cmd] = self._stats.commands.get(cmd, 0) + 1
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            self._request_message(params[0], src, addr)
            return
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._reply_ack(addr, src, cmd, mavlink.MAV_RESULT_ACCEPTED, "")
            self._sendto([self._autopilot_version()], [addr])
            return
        if cmd == MAV_CMD_STAND_STATUS:  # read-only: answered whether signed or not
            out.append(
                Inbound(InboundKind.STATUS, 0.0, None, cmd, addr, src[0], src[1],
                        self._key is not None, now, 0, tuple(params))
            )  # fmt: skip
            return
        mapper = _COMMANDS.get(cmd)
        if mapper is None:
            self._stats.unsupported += 1
            self._reply_ack(addr, src, cmd, mavlink.MAV_RESULT_UNSUPPORTED, "")
            return
        allowed, why = self._check_signed(m)
        if not allowed:
            self._reply_ack(addr, src, cmd, mavlink.MAV_RESULT_DENIED, why)
            return
        rec = self._cmd_records.get(src)
        if (
            confirmation > 0
            and rec is not None
            and rec.command_id == cmd
            and rec.params == params
            and confirmation > rec.confirmation
            and now - rec.received_ns <= RETRANSMIT_WINDOW_NS
        ):
            self._stats.retransmissions += 1
            rec.confirmation = confirmation
            if rec.answer is not None:
                self._reply_ack(addr, src, cmd, rec.answer[0], rec.answer[1])
            return
        bad = next((k for k, x in enumerate(params) if not math.isfinite(x)), None)
        # every parameter of every stand command must be finite, those a command ignores too
        mapped = mapper(params) if bad is None else f"param{bad + 1} is not finite"
        if isinstance(mapped, str):
            self._stats.denied_by_link += 1
            self._reply_ack(addr, src, cmd, mavlink.MAV_RESULT_DENIED, mapped)
            return
        self._token += 1
        self._cmd_records[src] = _CmdRecord(cmd, params, confirmation, now, self._token)
        if len(self._cmd_records) > 4 * self._max_peers:
            oldest = min(self._cmd_records, key=lambda k: self._cmd_records[k].received_ns)
            del self._cmd_records[oldest]
        kind, value, mode = mapped
        out.append(
            Inbound(
                kind=kind,
                value=value,
                mode=mode,
                command_id=cmd,
                peer=addr,
                source_system=src[0],
                source_component=src[1],
                signed=self._key is not None,
                received_ns=now,
                token=self._token,
                params=tuple(params),
            )
        )

    def _reply_ack(
        self, addr: Address, src: tuple[int, int], cmd: int, result: int, reason: str
    ) -> None:
        msgs: list[Any] = []
        if reason and result != mavlink.MAV_RESULT_ACCEPTED:
            msgs += self._statustext_msgs(mavlink.MAV_SEVERITY_WARNING, reason)
        msgs.append(
            self._mav.command_ack_encode(
                cmd, result, 0, 0, target_system=src[0], target_component=src[1]
            )
        )
        self._stats.acks_sent += 1
        self._sendto(msgs, [addr])

    def ack(
        self, inbound: Inbound, accepted: bool, reason: str = "", *, result: int | None = None
    ) -> None:
        """Answer a command: COMMAND_ACK (ACCEPTED, or ``result``/DENIED) to its sender; a
        refusal is preceded by a STATUSTEXT with ``reason`` to the sender, and the same text
        goes (rate-limited) to the other peers."""
        if result is None:
            result = mavlink.MAV_RESULT_ACCEPTED if accepted else mavlink.MAV_RESULT_DENIED
        elif accepted and result != mavlink.MAV_RESULT_ACCEPTED:
            raise ValueError("accepted=True with a non-ACCEPTED result")
        if not accepted and not reason:
            reason = "refused"
        src = (inbound.source_system, inbound.source_component)
        rec = self._cmd_records.get(src)
        if rec is not None and rec.token == inbound.token:
            rec.answer = (result, "" if accepted else reason)
        self._reply_ack(inbound.peer, src, inbound.command_id, result, "" if accepted else reason)
        if not accepted:
            self.statustext(
                mavlink.MAV_SEVERITY_WARNING, f"{inbound.kind.value}: {reason}",
                exclude=inbound.peer,
            )  # fmt: skip

    # -- message requests ---------------------------------------------------------------

    def _request_message(self, p1: float, src: tuple[int, int], addr: Address) -> None:
        cmd = mavlink.MAV_CMD_REQUEST_MESSAGE
        now = self._clock()
        builders: dict[int, Callable[[], list[Any]]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: lambda: [self._heartbeat(now)],
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: lambda: [self._sys_status(now)],
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda: [self._autopilot_version()],
        }
        msg_id = int(p1) if math.isfinite(p1) else -1
        build = builders.get(msg_id)
        if build is None:
            self._reply_ack(addr, src, cmd, mavlink.MAV_RESULT_UNSUPPORTED, "")
            return
        self._reply_ack(addr, src, cmd, mavlink.MAV_RESULT_ACCEPTED, "")
        self._sendto(build(), [addr])

    def _autopilot_version(self) -> Any:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        )
        return self._mav.autopilot_version_encode(
            caps, self._sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
        )

    # -- parameters ---------------------------------------------------------------------

    def _param_value(self, name: str) -> Any:
        t = self.params
        spec = t.spec(name)
        return self._mav.param_value_encode(
            name.encode("ascii"), _f32(t.get(name)), int(spec.type), len(t), t.index(name)
        )

    def _param_list(self, addr: Address) -> None:
        names = self.params.names()
        if not names:
            empty = self._mav.param_value_encode(
                b"", 0.0, mavlink.MAV_PARAM_TYPE_REAL32, 0, _UINT16_MAX
            )
            self._sendto([empty], [addr])
            return
        self._sendto([self._param_value(n) for n in names], [addr])

    def _param_read(self, m: Any, addr: Address) -> None:
        name: str | None
        if m.param_index >= 0:
            name = self.params.name_at(m.param_index)
            label = f"#{m.param_index}"
        else:
            name = str(m.param_id)
            label = name
        if name is None or name not in self.params:
            self._sendto(
                self._statustext_msgs(mavlink.MAV_SEVERITY_WARNING, f"unknown parameter {label}"),
                [addr],
            )
            return
        self._sendto([self._param_value(name)], [addr])

    def _param_set(self, m: Any, addr: Address) -> None:
        name = str(m.param_id)
        if name not in self.params:
            self._stats.params_refused += 1
            self._sendto(
                self._statustext_msgs(mavlink.MAV_SEVERITY_WARNING, f"unknown parameter {name}"),
                [addr],
            )
            return
        allowed, why = self._check_signed(m)
        if not allowed:
            ok, reason = False, f"{name}: {why.replace('command', 'param set')}"
        else:
            ok, _, reason = self.params.try_set(name, float(m.param_value))
        msgs: list[Any] = []
        if ok:
            self._stats.params_set += 1
        else:
            self._stats.params_refused += 1
            msgs += self._statustext_msgs(mavlink.MAV_SEVERITY_WARNING, reason)
        msgs.append(self._param_value(name))
        self._sendto(msgs, [addr])
        if ok:  # the other peers learn the new value too (parameter protocol)
            others = [p for p in self._peers if p != addr]
            self._sendto([self._param_value(name)], others)

    def reply_text(self, inbound: Inbound, text: str, severity: int = 7) -> None:
        """Send ``text`` whole (chunked) to the asker of ``inbound`` only, not rate-limited,
        then COMMAND_ACK ACCEPTED (the answer to a read-only request such as STAND_STATUS)."""
        msgs = self._statustext_msgs(severity, text)
        msgs.append(
            self._mav.command_ack_encode(
                inbound.command_id, mavlink.MAV_RESULT_ACCEPTED, 0, 0,
                target_system=inbound.source_system, target_component=inbound.source_component,
            )
        )  # fmt: skip
        self._stats.acks_sent += 1
        self._sendto(msgs, [inbound.peer])

    def announce_param(self, name: str) -> None:
        """Broadcast a PARAM_VALUE after the daemon changed ``name`` itself."""
        self._sendto([self._param_value(name)], list(self._peers))

    # -- STATUSTEXT ---------------------------------------------------------------------

    def _statustext_msgs(self, severity: int, text: str) -> list[Any]:
        chunks = _chunks(text)
        if len(chunks) == 1:
            return [self._mav.statustext_encode(severity, chunks[0], 0, 0)]
        self._text_id = self._text_id % _UINT16_MAX + 1
        return [
            self._mav.statustext_encode(severity, c, self._text_id, i) for i, c in enumerate(chunks)
        ]

    def _refill(self, now: int) -> None:
        dt = max(0, now - self._bucket_ns) * 1e-9
        self._bucket = min(self._bucket_cap, self._bucket + dt * self._bucket_rate)
        self._bucket_ns = now

    def _flush_suppressed(self) -> None:
        if self._suppressed_pending and self._bucket >= 1.0:
            n, sev = self._suppressed_pending, self._suppressed_worst
            self._suppressed_pending = 0
            self._suppressed_worst = mavlink.MAV_SEVERITY_DEBUG
            self._bucket -= 1.0
            self._stats.statustext_sent += 1
            self._sendto(
                self._statustext_msgs(min(sev, mavlink.MAV_SEVERITY_WARNING),
                                      f"{n} messages suppressed"),
                list(self._peers),
            )  # fmt: skip

    def statustext(
        self,
        severity: int,
        text: str,
        now_ns: int | None = None,
        *,
        exclude: Address | None = None,
    ) -> bool:
        """Send an event text (MAV_SEVERITY_*) to every peer; False if the rate limit held
        it back — it is then counted and reported in a later "N messages suppressed" text."""
        now = self._clock() if now_ns is None else now_ns
        self._refill(now)
        self._flush_suppressed()
        if self._bucket < 1.0:
            self._suppressed_pending += 1
            self._suppressed_worst = min(self._suppressed_worst, severity)
            self._stats.statustext_suppressed += 1
            return False
        self._bucket -= 1.0
        self._stats.statustext_sent += 1
        self._sendto(
            self._statustext_msgs(severity, text), [p for p in self._peers if p != exclude]
        )
        return True

    # -- telemetry ----------------------------------------------------------------------

    def publish(self, report: Mapping[str, object], now_ns: int | None = None) -> None:
        """Take the latest cycle report (any rate); sends what is due."""
        now = self._clock() if now_ns is None else now_ns
        self._report = report
        self._report_ns = now
        self._tick(now)

    def _tick(self, now: int) -> None:
        self._expire_peers(now)
        self._refill(now)
        self._flush_suppressed()
        if now >= self._next_hb_ns:
            self._next_hb_ns += self._hb_period_ns
            if self._next_hb_ns <= now:  # skip missed periods, never bunch
                self._next_hb_ns = now + self._hb_period_ns
            self._sendto([self._heartbeat(now), self._sys_status(now)], list(self._peers))
        if self._report is not None and now >= self._next_tm_ns:
            self._next_tm_ns += self._tm_period_ns
            if self._next_tm_ns <= now:
                self._next_tm_ns = now + self._tm_period_ns
            self._sendto(self._named_values(now), list(self._peers))

    def _r(self, key: str, default: object = None) -> object:
        return default if self._report is None else self._report.get(key, default)

    def _num(self, key: str) -> float:
        v = self._r(key)
        if isinstance(v, bool) or not isinstance(v, int | float):
            return math.nan
        return float(v)

    def _mode_number(self) -> int:
        v = self._r("mode")
        try:
            return MODE_NUMBERS[Mode(str(v))]
        except ValueError:
            return _UINT16_MAX

    def _state(self) -> str:
        return str(self._r("state", "disarmed"))

    def _stale(self, now: int) -> bool:
        return self._report is None or now - self._report_ns > self._stale_ns

    def _heartbeat(self, now: int) -> Any:
        armed = self._report is not None and self._state() == "armed"
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self._report is None:
            status = mavlink.MAV_STATE_BOOT
        elif self._stale(now) or self._state() == "fault":
            status = mavlink.MAV_STATE_CRITICAL
        elif armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        custom = self._mode_number() if self._report is not None else 0
        return self._mav.heartbeat_encode(
            self.mav_type, mavlink.MAV_AUTOPILOT_GENERIC, base, custom, status
        )

    def sensor_flags(self, now_ns: int | None = None) -> dict[str, tuple[bool, bool, bool]]:
        """name -> (present, enabled, healthy), as the next SYS_STATUS will send them."""
        now = self._clock() if now_ns is None else now_ns
        stale = self._stale(now)
        state = self._state()
        armed = not stale and state == "armed"
        mode = str(self._r("mode", ""))
        all_faults = _names(self._r("faults", ()))
        raw_trips = self._r("trips", None)
        trips = all_faults if raw_trips is None else _names(raw_trips)
        faults = tuple(f for f in all_faults if f not in trips)  # not rows: I/O failures
        tripped = {TRIP_SUBSYSTEMS.get(t, "height_control") for t in trips}
        recording = self._r("recording")
        io_errors = self._num("io_errors")
        present = {n: True for n in SYS_STATUS_BITS}
        present["recorder"] = recording is not None
        enabled = dict(present)
        enabled["height_control"] = armed and mode in (Mode.TYPE0.value, Mode.TYPE1.value)
        enabled["recorder"] = bool(recording)
        healthy = {
            "height_sensor": math.isfinite(self._num("height_m")),
            "spring_pressure": math.isfinite(self._num("pressure_gauge_pa")),
            "supply_pressure": math.isfinite(self._num("supply_pressure_gauge_pa")),
            "valve_node": math.isfinite(self._num("valve_position")),
            "io_node": not io_errors > 0,  # unknown (NaN) counts as healthy
            "height_control": not stale and state != "fault" and not faults,
            "travel_fence": True,
            "estimators": True,
            "recorder": bool(self._r("recorder_ok", True)),
            "prearm": armed or bool(self._r("ready_to_arm", False)),
        }
        for n in tripped:
            if n is not None:
                healthy[n] = False
        if stale:
            healthy = {n: False for n in healthy}
        for table, key in (
            (present, "sensors_present"),
            (enabled, "sensors_enabled"),
            (healthy, "sensors_healthy"),
        ):
            override = self._r(key)
            if isinstance(override, Mapping):
                for n, v in override.items():
                    if n in table:
                        table[n] = bool(v)
        return {n: (present[n], enabled[n], healthy[n]) for n in SYS_STATUS_BITS}

    def _sys_status(self, now: int) -> Any:
        present = enabled = health = 0
        for n, (p, e, h) in self.sensor_flags(now).items():
            bit = SYS_STATUS_BITS[n]
            present |= bit if p else 0
            enabled |= bit if e else 0
            health |= bit if h else 0
        exec_ns, dt_ns = self._num("exec_ns"), self._num("dt_ns")
        load = 0
        if math.isfinite(exec_ns) and math.isfinite(dt_ns) and dt_ns > 0:
            load = int(min(1000.0, max(0.0, 1000.0 * exec_ns / dt_ns)))
        io_errors = self._num("io_errors")
        errors1 = int(min(io_errors, _UINT16_MAX)) if math.isfinite(io_errors) else 0
        return self._mav.sys_status_encode(
            present, enabled, health, load, _UINT16_MAX, -1, -1, 0,
            min(self._stats.malformed, _UINT16_MAX), errors1, 0, 0, 0,
        )  # fmt: skip

    def _named_values(self, now: int) -> list[Any]:
        boot_ms = max(0, (now - self._start_ns) // 1_000_000) & 0xFFFFFFFF
        msgs = []
        for name, (key, scale) in NAMED_VALUES.items():
            if name in _OPTIONAL_VALUES and self._r(key) is None:
                continue
            v = float(self._mode_number()) if key == "mode" else self._num(key) * scale
            msgs.append(self._mav.named_value_float_encode(boot_ms, name.encode("ascii"), v))
        return msgs

    def stats(self) -> dict[str, object]:
        """Counters (a copy); ``commands`` maps MAV_CMD id -> count."""
        s = self._stats
        return {
            "datagrams": s.datagrams,
            "messages": s.messages,
            "malformed": s.malformed,
            "unknown_messages": s.unknown_messages,
            "not_for_us": s.not_for_us,
            "heartbeats": s.heartbeats,
            "commands": dict(s.commands),
            "unsupported": s.unsupported,
            "denied_by_link": s.denied_by_link,
            "retransmissions": s.retransmissions,
            "refused_unsigned": s.refused_unsigned,
            "refused_bad_signature": s.refused_bad_signature,
            "refused_replay": s.refused_replay,
            "refused_future": s.refused_future,
            "signing_state_errors": s.signing_state_errors,
            "params_set": s.params_set,
            "params_refused": s.params_refused,
            "param_reads": s.param_reads,
            "param_lists": s.param_lists,
            "acks_sent": s.acks_sent,
            "statustext_sent": s.statustext_sent,
            "statustext_suppressed": s.statustext_suppressed,
            "statustext_pending_report": self._suppressed_pending,
            "send_errors": s.send_errors,
            "recv_errors": s.recv_errors,
            "peers": len(self._peers),
            "peers_forgotten": s.peers_forgotten,
            "peers_refused": s.peers_refused,
            "rate_limited": s.rate_limited,
            "oversized": s.oversized,
            "refused_network": s.refused_network,
        }


# -- the client -----------------------------------------------------------------------------

_MODE_BY_NAME: Final[Mapping[str, int]] = {m.value: n for m, n in MODE_NUMBERS.items()}
_STATE_NAMES: Final[Mapping[int, str]] = {
    mavlink.MAV_STATE_UNINIT: "starting",
    mavlink.MAV_STATE_BOOT: "starting",
    mavlink.MAV_STATE_STANDBY: "disarmed",
    mavlink.MAV_STATE_ACTIVE: "armed",
    mavlink.MAV_STATE_CRITICAL: "fault",
    mavlink.MAV_STATE_EMERGENCY: "fault",
}


def result_name(result: int) -> str:
    """'ACCEPTED', 'DENIED', … for a MAV_RESULT."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)


class MavlinkClient:
    """A blocking MAVLink 2 client for ``airspringctl`` (see the module doc)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        signing_key: bytes | None = None,
        system_id: int = 255,
        component_id: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        timeout_s: float = 2.0,
        retries: int = 2,
        link_id: int | None = None,
    ) -> None:
        self.host, self.port = host, port
        self.timeout_s = timeout_s
        self.retries = max(0, retries)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.connect((host, port))
        except OSError as exc:
            self._sock.close()
            raise MavlinkError(f"cannot reach {host}:{port}: {exc.strerror}") from exc
        self._out = _Outgoing()
        self._mav = mavlink.MAVLink(self._out, system_id, component_id)
        key = _check_key(signing_key)
        if key is not None:
            self._mav.signing.secret_key = key
            self._mav.signing.sign_outgoing = True
            self._mav.signing.link_id = (os.getpid() % 255) + 1 if link_id is None else link_id
            self._mav.signing.timestamp = _signing_timestamp(time.time_ns())
        self.target_system: int | None = None
        self.target_component: int | None = None
        self.heartbeat: Any = None
        self.sys_status: Any = None
        self.values: dict[str, float] = {}
        self.texts: deque[tuple[int, str]] = deque(maxlen=50)
        self._chunks: dict[int, list[bytes]] = {}

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> MavlinkClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- plumbing -----------------------------------------------------------------------

    def _send(self, *msgs: Any) -> None:
        for m in msgs:
            self._mav.send(m)
        frames, self._out.frames = self._out.frames, []
        for f in frames:
            try:
                self._sock.send(f)
            except ConnectionRefusedError as exc:
                raise self._refused() from exc
            except OSError as exc:
                raise MavlinkError(f"cannot send to {self.host}:{self.port}: {exc}") from exc

    def _refused(self) -> MavlinkError:
        return MavlinkError(f"no MAVLink component at {self.host}:{self.port} (connection refused)")

    def _from_target(self, m: Any) -> bool:
        if self.target_system is None:
            return True
        return bool(
            m.get_srcSystem() == self.target_system
            and m.get_srcComponent() == self.target_component
        )

    def _recv(self, deadline: float) -> list[Any] | None:
        """Messages of one datagram (possibly none), or None once the deadline has passed."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return None
        self._sock.settimeout(remaining)
        try:
            data = self._sock.recv(65535)
        except TimeoutError:
            return None
        except ConnectionRefusedError as exc:
            raise self._refused() from exc
        except OSError as exc:
            raise MavlinkError(f"receive from {self.host}:{self.port} failed: {exc}") from exc
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(bytearray(data)) or []
        except Exception:
            return []
        out = [m for m in msgs if m.get_type() not in ("BAD_DATA", "UNKNOWN")]
        for m in out:
            self._note(m)
        return out

    def _drain(self) -> None:
        """Take in whatever is already queued, without waiting."""
        while self._recv(time.monotonic() + 1e-4) is not None:
            pass

    def _note(self, m: Any) -> None:
        if not self._from_target(m):
            return
        t = m.get_type()
        if t == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS:
            self.heartbeat = m
        elif t == "SYS_STATUS":
            self.sys_status = m
        elif t == "NAMED_VALUE_FLOAT":
            self.values[str(m.name)] = float(m.value)
        elif t == "STATUSTEXT":
            text = self._assemble(m)
            if text is not None:
                if not text.startswith(STATUS_PREFIX):
                    self.texts.append((int(m.severity), text))
                m._assembled = text

    def _assemble(self, m: Any) -> str | None:
        raw = m.text if isinstance(m.text, bytes) else str(m.text).encode("utf-8", "replace")
        if m.id == 0:
            return raw.decode("utf-8", "replace")
        parts = self._chunks.setdefault(m.id, [])
        if m.chunk_seq != len(parts):
            parts.clear()
            if m.chunk_seq != 0:
                return None
        parts.append(raw)
        if len(raw) < _STATUSTEXT_LEN:
            del self._chunks[m.id]
            return b"".join(parts).decode("utf-8", "replace")
        return None

    def _heartbeat_msg(self) -> Any:
        return self._mav.heartbeat_encode(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )

    def _targets(self) -> tuple[int, int]:
        if self.target_system is None or self.target_component is None:
            self.wait_heartbeat()
        assert self.target_system is not None and self.target_component is not None
        return self.target_system, self.target_component

    # -- API ----------------------------------------------------------------------------

    def wait_heartbeat(self, timeout_s: float | None = None) -> Any:
        """Announce ourselves, ask for a HEARTBEAT and wait for one from a vehicle component;
        take the target system/component from its source."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        request = self._mav.command_long_encode(
            0, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        next_send = 0.0
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise MavlinkError(
                    f"no heartbeat from {self.host}:{self.port} within {timeout:g} s"
                )
            if now >= next_send:
                self._send(self._heartbeat_msg(), request)
                next_send = now + 0.5
            for m in self._recv(min(deadline, next_send)) or []:
                if m.get_type() == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS:
                    self.target_system = m.get_srcSystem()
                    self.target_component = m.get_srcComponent()
                    self.heartbeat = m
                    return m

    def command(
        self, cmd_id: int, params: Sequence[float] = (), *, timeout_s: float | None = None
    ) -> tuple[bool, int, str]:
        """Send COMMAND_LONG (retrying with confirmation 1, 2 …) and return
        (accepted, MAV_RESULT, reason). The reason is the STATUSTEXT sent with a refusal."""
        p = [float(x) for x in params][:7]
        p += [0.0] * (7 - len(p))
        ts, tc = self._targets()
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        per_try = timeout / (self.retries + 1)
        reason = ""
        for attempt in range(self.retries + 1):
            self._send(self._mav.command_long_encode(ts, tc, cmd_id, attempt, *p))
            try_deadline = min(deadline, time.monotonic() + per_try)
            while True:
                msgs = self._recv(try_deadline)
                if msgs is None:
                    break
                for m in msgs:
                    if not self._from_target(m):
                        continue
                    t = m.get_type()
                    if t == "STATUSTEXT" and getattr(m, "_assembled", None):
                        if m.severity <= mavlink.MAV_SEVERITY_WARNING:
                            reason = m._assembled
                    elif t == "COMMAND_ACK" and m.command == cmd_id:
                        if m.result == mavlink.MAV_RESULT_IN_PROGRESS:
                            try_deadline = deadline
                            continue
                        accepted = m.result == mavlink.MAV_RESULT_ACCEPTED
                        if accepted:
                            reason = ""
                        elif not reason:
                            reason = result_name(m.result).lower()
                        return accepted, int(m.result), reason
        raise MavlinkError(f"no COMMAND_ACK for command {cmd_id} within {timeout:g} s")

    def arm(self) -> tuple[bool, int, str]:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1])

    def disarm(self) -> tuple[bool, int, str]:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0])

    def set_mode(self, name: str) -> tuple[bool, int, str]:
        """``standby``, ``type0``, ``type1`` or ``sealed``."""
        try:
            number = _MODE_BY_NAME[name]
        except KeyError:
            raise MavlinkError(
                f"unknown mode {name!r} (allowed: {', '.join(_MODE_BY_NAME)})"
            ) from None
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE, [mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number]
        )

    def set_height(self, height_m: float) -> tuple[bool, int, str]:
        return self.command(MAV_CMD_STAND_SET_HEIGHT, [height_m])

    def step(self, step_m: float) -> tuple[bool, int, str]:
        return self.command(MAV_CMD_STAND_STEP, [step_m])

    def seal(self) -> tuple[bool, int, str]:
        return self.command(MAV_CMD_STAND_SEAL)

    def exciter(self, request: bool) -> tuple[bool, int, str]:
        return self.command(MAV_CMD_STAND_EXCITER, [1 if request else 0])

    def reset(self) -> tuple[bool, int, str]:
        return self.command(MAV_CMD_STAND_RESET)

    def record(self, start: bool) -> tuple[bool, int, str]:
        return self.command(MAV_CMD_STAND_RECORD, [1 if start else 0])

    def sim_fault(self, name: str, value: float = 0.0, *, on: bool = True) -> tuple[bool, int, str]:
        """Inject (or clear) a fault in the daemon's embedded simulator."""
        return self.command(
            MAV_CMD_STAND_SIM_FAULT, [SIM_FAULT_NAMES.index(name), value, 1 if on else 0]
        )

    def sim_input(self, name: str, good: bool) -> tuple[bool, int, str]:
        """Set the embedded simulator's E-stop chain / personnel-zone input."""
        return self.command(
            MAV_CMD_STAND_SIM_INPUT, [SIM_INPUT_NAMES.index(name), 1 if good else 0]
        )

    def programme(
        self, action: str, name: str = "", args: Sequence[float] = ()
    ) -> tuple[bool, int, str]:
        """Start (``name`` in :data:`PROGRAMME_NAMES`, up to five arguments), abort, or answer
        (``input``, the value in ``args[0]``) the daemon's commissioning programme."""
        code = {v: k for k, v in PROGRAMME_ACTIONS.items()}[action]
        idx = PROGRAMME_NAMES.index(name) if action == "start" else 0
        return self.command(MAV_CMD_STAND_PROGRAMME, [code, idx, *list(args)[:5]])

    def weight_rate(self, rate_n_s: float) -> tuple[bool, int, str]:
        return self.command(MAV_CMD_STAND_WEIGHT_RATE, [rate_n_s])

    def status(self, *, timeout_s: float | None = None) -> dict[str, object]:
        """A fresh HEARTBEAT and SYS_STATUS (requested, not waited for) plus the latest
        NAMED_VALUE_FLOATs, as a plain dict."""
        ts, tc = self._targets()
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        self._drain()  # answers to earlier requests must not pass for fresh ones
        self.heartbeat = self.sys_status = None
        req = [
            self._mav.command_long_encode(
                ts, tc, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0
            )
            for msg_id in (mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SYS_STATUS)
        ]
        self._send(self._heartbeat_msg(), *req)
        values_deadline: float | None = None
        while time.monotonic() < deadline:
            self._recv(deadline if values_deadline is None else values_deadline)
            if self.heartbeat is not None and self.sys_status is not None:
                if all(n in self.values for n in NAMED_VALUES):
                    break
                if values_deadline is None:  # wait a little for one telemetry round
                    values_deadline = min(deadline, time.monotonic() + 0.3)
                elif time.monotonic() >= values_deadline:
                    break
        if self.heartbeat is None or self.sys_status is None:
            raise MavlinkError(f"no status from {self.host}:{self.port} within {timeout:g} s")
        hb, ss = self.heartbeat, self.sys_status
        armed = bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        mode = CUSTOM_MODES.get(hb.custom_mode)
        sensors = {
            n: {
                "present": bool(ss.onboard_control_sensors_present & bit),
                "enabled": bool(ss.onboard_control_sensors_enabled & bit),
                "healthy": bool(ss.onboard_control_sensors_health & bit),
            }
            for n, bit in SYS_STATUS_BITS.items()
        }
        return {
            "system_id": hb.get_srcSystem(),
            "component_id": hb.get_srcComponent(),
            "state": "armed" if armed else _STATE_NAMES.get(hb.system_status, "unknown"),
            "armed": armed,
            "mode": mode.value if mode is not None else None,
            "custom_mode": int(hb.custom_mode),
            "system_status": mavlink.enums["MAV_STATE"][hb.system_status].name
            if hb.system_status in mavlink.enums["MAV_STATE"]
            else str(hb.system_status),
            "ready_to_arm": sensors["prearm"]["healthy"],
            "sensors": sensors,
            "load_permille": int(ss.load),
            "errors_comm": int(ss.errors_comm),
            "values": dict(self.values),
            "messages": [t for _, t in self.texts],
        }

    def status_report(self, *, timeout_s: float | None = None) -> str:
        """Ask for the daemon's full status (STAND_STATUS) and return its JSON text, whole."""
        ts, tc = self._targets()
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        per_try = timeout / (self.retries + 1)
        text: str | None = None
        for attempt in range(self.retries + 1):
            self._send(
                self._mav.command_long_encode(ts, tc, MAV_CMD_STAND_STATUS, attempt, *[0.0] * 7)
            )
            try_deadline = min(deadline, time.monotonic() + per_try)
            while True:
                msgs = self._recv(try_deadline)
                if msgs is None:
                    break
                for m in msgs:
                    if not self._from_target(m):
                        continue
                    t = m.get_type()
                    got = getattr(m, "_assembled", None) if t == "STATUSTEXT" else None
                    if got is not None and got.startswith(STATUS_PREFIX):
                        text = got[len(STATUS_PREFIX) :]
                    elif t == "COMMAND_ACK" and m.command == MAV_CMD_STAND_STATUS:
                        if m.result == mavlink.MAV_RESULT_UNSUPPORTED:
                            raise MavlinkError(
                                f"{self.host}:{self.port} does not answer STAND_STATUS "
                                "(an older airspringd?)"
                            )
                        if text is not None:
                            return text
        raise MavlinkError(f"no status from {self.host}:{self.port} within {timeout:g} s")

    def _param_value_of(self, m: Any) -> float | int:
        v = float(m.param_value)
        if m.param_type != mavlink.MAV_PARAM_TYPE_REAL32 and math.isfinite(v):
            return int(v)
        return v

    def params_list(self, *, timeout_s: float | None = None) -> dict[str, float | int]:
        """All parameters, in index order; re-requests missing ones by index."""
        ts, tc = self._targets()
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        self._send(self._mav.param_request_list_encode(ts, tc))
        got: dict[int, tuple[str, float | int]] = {}
        count: int | None = None
        quiet = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            for m in self._recv(min(deadline, quiet)) or []:
                if m.get_type() == "PARAM_VALUE" and self._from_target(m):
                    count = int(m.param_count)
                    if m.param_index < count:
                        got[int(m.param_index)] = (str(m.param_id), self._param_value_of(m))
                    quiet = time.monotonic() + 0.3
            if count is not None and len(got) >= count:
                return {name: v for _, (name, v) in sorted(got.items())}
            if time.monotonic() >= quiet:
                if count is None:
                    self._send(self._mav.param_request_list_encode(ts, tc))
                else:
                    for i in range(count):
                        if i not in got:
                            self._send(self._mav.param_request_read_encode(ts, tc, b"", i))
                quiet = time.monotonic() + 0.3
        have = "none" if count is None else f"{len(got)} of {count}"
        raise MavlinkError(f"parameter list incomplete after {timeout:g} s ({have})")

    def _param_exchange(
        self, name: str, msg: Any, timeout_s: float | None
    ) -> tuple[Any | None, str]:
        """Send ``msg`` (retrying) until a PARAM_VALUE for ``name`` arrives; also collect a
        refusal text "NAME: …" or "unknown parameter NAME"."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        per_try = timeout / (self.retries + 1)
        reason = ""
        for _ in range(self.retries + 1):
            self._send(msg)
            try_deadline = min(deadline, time.monotonic() + per_try)
            while True:
                msgs = self._recv(try_deadline)
                if msgs is None:
                    break
                for m in msgs:
                    if not self._from_target(m):
                        continue
                    t = m.get_type()
                    if t == "PARAM_VALUE" and str(m.param_id) == name:
                        return m, reason
                    text = getattr(m, "_assembled", None) if t == "STATUSTEXT" else None
                    if text == f"unknown parameter {name}":
                        return None, text
                    if text is not None and text.startswith(f"{name}: "):
                        reason = text
        raise MavlinkError(f"no answer for parameter {name} within {timeout:g} s")

    def param_get(self, name: str, *, timeout_s: float | None = None) -> float | int:
        ts, tc = self._targets()
        msg = self._mav.param_request_read_encode(ts, tc, name.encode("ascii"), -1)
        m, reason = self._param_exchange(name, msg, timeout_s)
        if m is None:
            raise MavlinkError(reason)
        return self._param_value_of(m)

    def param_set(
        self, name: str, value: float, *, timeout_s: float | None = None
    ) -> tuple[bool, float | int, str]:
        """(accepted, value now in force, refusal reason)."""
        ts, tc = self._targets()
        msg = self._mav.param_set_encode(
            ts, tc, name.encode("ascii"), float(value), mavlink.MAV_PARAM_TYPE_REAL32
        )
        m, reason = self._param_exchange(name, msg, timeout_s)
        if m is None:
            return False, math.nan, reason
        return not reason, self._param_value_of(m), reason.removeprefix(f"{name}: ")
