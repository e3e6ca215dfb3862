"""The CAN-backed I/O port: the stand's ADC, valve and I/O nodes behind :class:`IoPort`.

:class:`CanIo` speaks the frame map of ``config/airspring.dbc`` (``docs/CAN.md``) through the
project codec (:class:`~drivers.can_codec.FrameCodec`, :class:`~drivers.can_codec.TxSequencer`,
:class:`~drivers.can_codec.RxChecker`) on any python-can bus: SocketCAN on the stand,
``virtual`` in tests and in the embedded simulator, ``udp_multicast`` for two-process rigs
(:func:`open_bus`).

Reading (:meth:`CanIo.read`)
    Drains the frames pending on the bus without blocking (``recv(timeout=0)``), at most
    ``max_frames_per_read`` per call so that a flooding bus cannot stall the loop (the rest stay
    queued for the next call; ``drain_limit_hits`` counts such calls). Remote, error and CAN FD
    frames are dropped before the codec and counted. Frames under an ID only this controller
    sends (``Valve_Command``, ``IO_Command``, ``CTRL_Heartbeat``) are never used: one whose
    payload equals one of the last :data:`ECHO_MEMORY` payloads this driver sent under that ID
    is its own echo (``udp_multicast`` echoes every sender's frames back to it) and is counted as
    ``own_id_frames`` (each sent payload matches one echo); any other is **foreign** — someone
    else on the bus sends under our ID — and is counted as ``foreign_frames``. Only a bus that
    echoes gets the payload comparison (``own_echo``: ``None`` detects it, true for
    ``udp_multicast`` and for a bus opened with ``receive_own_messages``); on SocketCAN,
    ``virtual`` and the in-process bus nothing is echoed, so every own-ID frame is foreign, a
    verbatim replay of one of ours included. (On an echoing bus, a verbatim replay of one of our
    last few frames that arrives before its echo cannot be told from it; the echo then counts as
    foreign.) Every other frame goes through
    :meth:`RxChecker.decode_checked`; each
    :class:`~drivers.can_codec.FrameError` kind is counted, nothing raises. Of each message the
    driver keeps the newest good values and **the time it received them, which is the**
    ``now_ns`` **of the read that drained the frame**: ages and timeouts are in controller time,
    quantised to the loop period (a frame that arrived just after one read is stamped at the
    next), so a reported age is at most one period younger than the frame really is.

    Stale data keep their last values (never NaN, never an exception); validity and the node
    flags say what may be trusted, and the interlocks decide. Before the first good frame of a
    message its values are the fail-safe defaults (0 V, 0 Pa, E-stop chain and personnel zone
    read *not ok*, relief valve reads *open*, the spring pressure switch reads *above*, the
    supply isolation valve reads *closed*, no valve fault bit, node state ``boot``) and its age
    is :data:`AGE_NEVER_NS`.

    * ``height_valid``: ``ADC_Measurement`` younger than its DBC ``RxTimeoutMs`` and none of
      ``AdcFault``, ``PotWireFault``, ``PotAtRail``, ``PotSupplyFault``. ``pressure_valid`` and
      ``supply_pressure_valid`` likewise with ``AdcFault`` and their transducer's fault bit.
    * ``adc_node_ok`` / ``valve_node_ok`` / ``io_node_ok``: the node's heartbeat *and* its
      cyclic frame younger than their ``RxTimeoutMs``, and the heartbeat's ``NodeState`` is
      ``operational`` (``boot``, ``safe_state`` and ``fault`` are not ok: fail closed, see
      ``docs/CAN.md``, "The controller's side"). For the I/O node a set
      ``IO_Status.WatchdogTrip`` also makes it not ok (``Measurements`` has no other field for
      it); the valve node's ``WatchdogTrip`` is reported in ``valve_faults``.
    * ``valve_faults``: the bits of ``Valve_Feedback`` as :data:`~airspring_rt.io.VALVE_FAULT_STUCK`
      (``FaultStuck``), ``_NO_SUPPLY`` (``FaultNoSupply``), ``_OVERTEMP`` (``FaultOvertemp``),
      ``_WATCHDOG`` (``WatchdogTrip``); the last values received, however old (see
      ``valve_age_ns``).
    * ``supply_isolation_open``, ``pressure_switch_high``: ``IO_Status.SupplyIsolationOpenFb``
      and ``IO_Status.SpringPressureSwitchHigh`` as received.
    * "Younger than the timeout" means ``age < RxTimeoutMs``: after that long without a good
      frame the receiver acts (``docs/CAN.md``).
    * ``io_errors``: received frames rejected so far: error, remote and FD frames, unknown ID,
      wrong DLC, bad CRC, out of range, repeated alive counter. ``ALIVE_SKIP`` frames are used
      (the data are good) and counted in :meth:`CanIo.stats` only; own-ID frames (echoes and
      foreign) are not in ``io_errors`` either.
    * Integrity counters, cumulative since construction (across reconnects):
      ``foreign_frames`` (above); ``alive_anomalies``: the counter breaks no corruption
      explains — every ``ALIVE_REPEAT``, and every ``ALIVE_SKIP`` on an ID that lost no frame
      to a bad CRC or length since its last good frame (a second sender of a node's ID
      interleaves two counters; a replayed frame breaks the sequence; a forger that sends the
      real counter + 1 makes the real frame a repeat). The explanation is per ID and is
      decided here, in the driver: rejected frames on other IDs, unknown IDs or error frames
      explain nothing (``alive_explained`` in :meth:`CanIo.stats` counts the skips that were
      explained); ``node_rx_errors``: what the valve and I/O nodes
      themselves rejected — the increments of their heartbeats' 8-bit ``RxErrorCount``, unwrapped
      modulo 256 from each node's first heartbeat, a decrease in or right after a ``boot``
      heartbeat being a reboot (its counter restarted at 0), not a wrap.

    The receiver's alive-counter state is *not* reset on a timeout: a sender stuck on one
    counter value would otherwise be accepted once per timeout and flap its node to "ok". A
    node that comes back after an outage therefore costs one ``ALIVE_SKIP`` (or, one time in
    16, one ``ALIVE_REPEAT``), which is an honest record of the frames lost.

Writing (:meth:`CanIo.write`)
    Every call sends ``Valve_Command`` and ``IO_Command`` (the loop period is the command
    period); ``CTRL_Heartbeat`` goes out on the first call and then every ``GenMsgCycleTime``
    (100 ms) of controller time on a fixed grid started by the first call (a late call sends one
    heartbeat, never a burst, and the grid does not drift). The heartbeat carries the
    supervisor state and control mode set with :meth:`CanIo.set_status` (names from the DBC
    value tables). Sends are non-blocking
    (``timeout=0``); a failed send is counted and never raised. A valve opening outside 0..1
    (NaN included) is clamped into it (NaN to 0) before encoding.

Bus failure and reconnection
    The bus is reported failed (``bus_ok`` False) while any of these holds: the last write had a
    failed send; ``recv`` raised on :data:`RECV_FAILURE_STREAK` consecutive reads (one garbage
    datagram on ``udp_multicast`` makes ``recv`` raise once, which is not a dead interface);
    python-can reports ``BusState.ERROR``; on SocketCAN, a bus-off error frame arrived and no
    "restarted" error frame since. While failed, the driver keeps trying on the bus it has and,
    if a ``bus_factory`` was given, replaces the bus with a fresh one every
    ``reconnect_backoff_ns`` of controller time (first attempt one back-off after the failure).
    The kernel restarts a bus-off SocketCAN controller by itself only if the interface has
    ``restart-ms`` set: configure it on the stand.

Fault injection
    :class:`FaultableBus` wraps a real bus and is *the* injection point for bus faults: with
    ``bus_off`` set it behaves as a bus-off interface (sends raise ``CanOperationError``, nothing
    is received and what arrives meanwhile is lost, ``state`` is ``BusState.ERROR``); with
    ``corrupt_rate`` set it flips one random payload bit of that fraction of the frames in both
    directions. The fault switches live in a shared :class:`BusFaults`, so a ``bus_factory``
    that wraps each new bus with the same :class:`BusFaults` keeps the fault across a reconnect.
    The driver has no test mode: it sees only a bus that fails.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import can
from can import BusState
from can.bus import LOG as _CAN_LOG

from airspring_rt.config import CanConfig, StandConfig
from airspring_rt.errors import AirspringError
from airspring_rt.io import (
    VALVE_FAULT_NO_SUPPLY,
    VALVE_FAULT_OVERTEMP,
    VALVE_FAULT_STUCK,
    VALVE_FAULT_WATCHDOG,
    Measurements,
    Outputs,
)
from drivers.can_codec import (
    RESULT_UNKNOWN_ID,
    RESULT_WRONG_DLC,
    EncodeError,
    FrameCodec,
    FrameError,
    RxChecker,
    TxSequencer,
)
from drivers.can_frame import data_frame

__all__ = [
    "AGE_NEVER_NS",
    "DEFAULT_MAX_FRAMES_PER_READ",
    "DEFAULT_RECONNECT_BACKOFF_NS",
    "ECHO_MEMORY",
    "RECV_FAILURE_STREAK",
    "BusFaults",
    "BusHealth",
    "CanIo",
    "CanIoError",
    "FaultableBus",
    "clamp_opening",
    "open_bus",
]

AGE_NEVER_NS: Final = 1 << 62
"""The age reported for a message never received (≈146 years: larger than any timeout)."""
DEFAULT_MAX_FRAMES_PER_READ: Final = 256
"""Frames one :meth:`CanIo.read` drains at most (a 4 ms period carries ≈5)."""
DEFAULT_RECONNECT_BACKOFF_NS: Final = 500_000_000
"""Controller time between reconnect attempts while the bus is failed."""
RECV_FAILURE_STREAK: Final = 3
"""Consecutive reads whose ``recv`` raised before the bus counts as failed."""
ECHO_MEMORY: Final = 4
"""Payloads remembered per own ID to recognise their echoes (4 loop periods of latency)."""

_CTRL_NODE: Final = "CTRL"
_NODE_OPERATIONAL: Final = "operational"
_NODE_BOOT: Final = "boot"
_RX_ERROR_MODULUS: Final = 256
# SocketCAN error-frame classes (linux/can/error.h), in the error frame's arbitration ID.
_ALIVE_SKIP: Final = FrameError.ALIVE_SKIP
_ALIVE_REPEAT: Final = FrameError.ALIVE_REPEAT
_BAD_CHECKSUM: Final = FrameError.BAD_CHECKSUM
_WRONG_DLC: Final = FrameError.WRONG_DLC
_MESSAGE: Final = can.Message
_CAN_ERR_BUSOFF: Final = 0x40
_CAN_ERR_RESTARTED: Final = 0x100

# Fail-safe values of each received message before its first good frame (raw = physical here:
# every default is 0 except the ones a broken wire reads as set).
_DEFAULTS: Final[dict[str, dict[str, int | float]]] = {
    "IO_Status": {"ReliefValveOpen": 1, "SpringPressureSwitchHigh": 1},
}


class CanIoError(AirspringError):
    """The CAN driver cannot be set up (the DBC and the configuration disagree)."""


def open_bus(
    can_cfg: CanConfig, *, channel: str | None = None, receive_own_messages: bool = False
) -> can.BusABC:
    """Open the bus that ``can_cfg`` names, ignoring every python-can config file and
    environment variable (``ignore_config=True``).

    ``channel`` overrides ``can_cfg.channel`` (tests give each bus a unique virtual channel).
    On SocketCAN the bitrate is passed for the record only: the kernel interface's own setting
    (``ip link set can0 type can bitrate 500000 restart-ms 100``) is what counts. Errors
    propagate (set-up path): ``can.CanInterfaceNotImplementedError``,
    ``can.CanInitializationError``, ``OSError``.
    """
    kwargs: dict[str, Any] = {
        "interface": can_cfg.interface,
        "channel": can_cfg.channel if channel is None else channel,
        "ignore_config": True,
        "receive_own_messages": receive_own_messages,
    }
    if can_cfg.interface == "socketcan":
        kwargs["bitrate"] = can_cfg.bitrate_bps
    return can.Bus(**kwargs)


def clamp_opening(x: float) -> float:
    """A valve opening command clamped into 0..1; NaN is 0 (closed). Both CAN drivers use it."""
    if not 0.0 <= x <= 1.0:
        return 1.0 if x > 1.0 else 0.0  # NaN fails both comparisons: 0
    return x


class BusHealth:
    """The bus error state and the reconnection policy of a CAN driver (see "Bus failure and
    reconnection" in the module doc): the bus is failed while the last write had a failed send,
    ``recv`` raised on :data:`RECV_FAILURE_STREAK` consecutive reads, python-can reports
    ``BusState.ERROR`` or (SocketCAN) a bus-off error frame arrived and no "restarted" one
    since; while failed, a ``bus_factory`` replaces the bus every ``backoff_ns``.

    Used by :class:`drivers.canopen_io.CanopenIo`; :class:`CanIo` keeps the same rules inline
    on its hot path."""

    def __init__(
        self,
        bus: can.BusABC,
        *,
        bus_factory: Callable[[], can.BusABC] | None = None,
        backoff_ns: int = DEFAULT_RECONNECT_BACKOFF_NS,
        socketcan_error_frames: bool | None = None,
        own_echo: bool | None = None,
    ) -> None:
        if backoff_ns < 1:
            raise ValueError("reconnect_backoff_ns must be positive")
        self.bus = bus
        self._factory = bus_factory
        self._backoff_ns = backoff_ns
        self._socketcan_cfg = socketcan_error_frames
        self._echo_cfg = own_echo
        self.socketcan_error_frames = (
            _is_socketcan(bus) if socketcan_error_frames is None else socketcan_error_frames
        )
        self.own_echo = _echoes_own_frames(bus) if own_echo is None else own_echo
        self.ok = True
        self.tx_failed = False
        self._rx_fail_streak = 0
        self._errframe_bus_off = False
        self._next_reconnect_ns = 0
        self.error_frames = 0
        self.recv_failures = 0
        self.bus_failures = 0
        self.reconnects = 0
        self.reconnect_failures = 0

    def error_frame(self, msg: can.Message) -> None:
        self.error_frames += 1
        if self.socketcan_error_frames:
            if msg.arbitration_id & _CAN_ERR_BUSOFF:
                self._errframe_bus_off = True
            elif msg.arbitration_id & _CAN_ERR_RESTARTED:
                self._errframe_bus_off = False

    def after_read(self, rx_raised: bool, now_ns: int) -> None:
        if rx_raised:
            self.recv_failures += 1
        self._rx_fail_streak = self._rx_fail_streak + 1 if rx_raised else 0
        self._update(now_ns)

    def after_write(self, ok: bool, now_ns: int) -> None:
        self.tx_failed = not ok
        self._update(now_ns)

    def _update(self, now_ns: int) -> None:
        try:
            state_error = self.bus.state is BusState.ERROR
        except Exception:
            state_error = False
        ok = not (
            self.tx_failed
            or state_error
            or self._errframe_bus_off
            or self._rx_fail_streak >= RECV_FAILURE_STREAK
        )
        if self.ok and not ok:
            self.bus_failures += 1
            self._next_reconnect_ns = now_ns + self._backoff_ns
        self.ok = ok

    def maybe_reconnect(self, now_ns: int) -> bool:
        """While failed: replace the bus when a back-off has passed. True if it was replaced."""
        factory = self._factory
        if self.ok or factory is None or now_ns < self._next_reconnect_ns:
            return False
        self._next_reconnect_ns = now_ns + self._backoff_ns
        with contextlib.suppress(Exception):  # the old bus is gone either way
            self.bus.shutdown()
        try:
            bus = factory()
        except Exception:
            self.reconnect_failures += 1
            return False
        self.bus = bus
        if self._socketcan_cfg is None:
            self.socketcan_error_frames = _is_socketcan(bus)
        if self._echo_cfg is None:
            self.own_echo = _echoes_own_frames(bus)
        self.reconnects += 1
        self._rx_fail_streak = 0
        self._errframe_bus_off = False
        return True


# --------------------------------------------------------------------------- fault injection


@dataclass
class BusFaults:
    """The switches of :class:`FaultableBus`, shareable between the buses a reconnect makes.

    ``rng`` decides which frames are corrupted and which bit flips: seed it for lockstep runs.
    """

    bus_off: bool = False
    corrupt_rate: float = 0.0
    rng: random.Random = field(default_factory=lambda: random.Random(0))


def _corrupted(msg: can.Message, rng: random.Random) -> can.Message:
    """A copy of ``msg`` with one payload bit flipped (the original is left alone)."""
    data = bytearray(msg.data)
    if data:
        bit = rng.randrange(8 * len(data))
        data[bit // 8] ^= 1 << (bit % 8)
    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        channel=msg.channel,
        dlc=msg.dlc,
        data=data,
        is_fd=msg.is_fd,
        is_rx=msg.is_rx,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
    )


class FaultableBus(can.BusABC):
    """A python-can bus that forwards to ``inner`` unless a fault of ``faults`` is set.

    The injection point for bus-level faults (the simulator's ``bus_off`` and
    ``frame_corruption``): production code never sees a flag, only a bus that behaves like a
    failing one. ``shutdown`` shuts the inner bus down too.
    """

    def __init__(self, inner: can.BusABC, faults: BusFaults | None = None) -> None:
        self.inner = inner
        self.faults = faults if faults is not None else BusFaults()
        self.channel_info = f"faultable {inner.channel_info}"
        self._can_protocol = inner.protocol
        super().__init__(channel=inner.channel_info)

    @property
    def bus_off(self) -> bool:
        return self.faults.bus_off

    @bus_off.setter
    def bus_off(self, on: bool) -> None:
        self.faults.bus_off = on

    @property
    def corrupt_rate(self) -> float:
        return self.faults.corrupt_rate

    @corrupt_rate.setter
    def corrupt_rate(self, rate: float) -> None:
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"corrupt_rate {rate!r} is outside 0..1")
        self.faults.corrupt_rate = rate

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        f = self.faults
        if f.bus_off:
            raise can.CanOperationError("bus-off (FaultableBus)")
        if f.corrupt_rate > 0.0 and f.rng.random() < f.corrupt_rate:
            msg = _corrupted(msg, f.rng)
        self.inner.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """``BusABC.recv``; for ``timeout=0`` (how the cycle polls) what one call of
        :meth:`_recv_internal` does, inlined, without BusABC's clock reads: the same result.
        (A subclass that overrides ``_recv_internal`` must override this too.)"""
        if timeout != 0.0:
            return super().recv(timeout)
        # _recv_internal(0.0), inlined (one call fewer per frame on the hot path)
        msg = self.inner.recv(0.0)
        if msg is None:
            return None
        f = self.faults
        if f.bus_off:
            self._drain_lost()
            return None
        if f.corrupt_rate > 0.0 and f.rng.random() < f.corrupt_rate:
            msg = _corrupted(msg, f.rng)
        # BusABC.recv's test (an empty frame is falsy; a can.Message never is), and
        # _matches_filters's own first test (no filters: everything matches), without calls
        if (msg.__class__ is _MESSAGE or msg) and (
            self._filters is None or self._matches_filters(msg)
        ):
            level = self.RECV_LOGGING_LEVEL
            if _CAN_LOG.isEnabledFor(level):  # (Logger.log's own test, without its call)
                _CAN_LOG.log(level, "Received: %s", msg)
            return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout)
        f = self.faults
        if msg is None:
            return None, False
        if f.bus_off:
            self._drain_lost()
            return None, False
        if f.corrupt_rate > 0.0 and f.rng.random() < f.corrupt_rate:
            msg = _corrupted(msg, f.rng)
        return msg, False

    def _drain_lost(self) -> None:
        """A bus-off controller receives nothing: what arrives meanwhile is lost, not queued."""
        for _ in range(100_000):
            if self.inner.recv(0.0) is None:
                break

    @property
    def state(self) -> BusState:
        return BusState.ERROR if self.faults.bus_off else self.inner.state

    @state.setter
    def state(self, new_state: BusState) -> None:
        self.inner.state = new_state

    def flush_tx_buffer(self) -> None:
        self.inner.flush_tx_buffer()

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


# --------------------------------------------------------------------------- the driver


@dataclass(slots=True)
class _RxErrorCount:
    """A node's heartbeat ``RxErrorCount`` (8 bits, wrapping) unwrapped into increments.

    The first heartbeat is the reference. Afterwards each heartbeat adds its difference to the
    previous one modulo 256, except that a *decrease* in a ``NodeState = boot`` heartbeat, or in
    the first heartbeat after one, is a restart (a rebooted node counts from 0 again): it adds
    the new count itself. A reboot whose boot heartbeats were all lost reads as a wrap (up to
    255 increments): the honest reading of what arrived."""

    boot_code: int
    last: int | None = None
    boot_seen: bool = False

    def update(self, values: dict[str, int | float]) -> int:
        """The increments this heartbeat reports."""
        count = int(values["RxErrorCount"])
        booting = values["NodeState"] == self.boot_code
        last = self.last
        self.last = count
        if booting:
            self.boot_seen = True
        if last is None:
            delta = 0
        elif count < last and self.boot_seen:
            delta = count
        else:
            delta = (count - last) % _RX_ERROR_MODULUS
        if not booting:
            self.boot_seen = False
        return delta


@dataclass(slots=True)
class _Rx:
    """One received message's newest good values and when (controller time) they came."""

    frame_id: int
    timeout_ns: int
    values: dict[str, int | float]
    t_ns: int | None = None
    rx_errors: _RxErrorCount | None = None
    """For the command nodes' heartbeats: their ``RxErrorCount``, unwrapped."""

    def age(self, now_ns: int) -> int:
        return AGE_NEVER_NS if self.t_ns is None else now_ns - self.t_ns


def _choice_code(codec: FrameCodec, message: str, signal: str, name: str) -> int:
    choices = codec.message(message).signal(signal).choices
    for raw, text in choices.items():
        if text == name:
            return raw
    raise CanIoError(
        f"{message}.{signal} has no value {name!r}; values: {sorted(choices.values())}"
    )


class CanIo:
    """:class:`~airspring_rt.io.IoPort` over CAN. One thread calls :meth:`read`/:meth:`write`.

    ``bus`` is used as given (the caller opened it, e.g. with :func:`open_bus`); ``bus_factory``
    opens a replacement after a bus failure (none: keep retrying on ``bus``). :meth:`close`
    shuts down whichever bus the driver holds last (a reconnect shuts the old one down).

    ``max_frames_per_read`` bounds one read's drain; ``reconnect_backoff_ns`` is the controller
    time between reconnect attempts; ``socketcan_error_frames`` says whether error frames carry
    SocketCAN's error classes in their ID (bus-off, restarted): ``None`` detects it from the
    bus's class, which is right for python-can's SocketCAN interface. ``own_echo`` says whether
    the bus hands this driver its own frames back (``None``: detected, see the module doc).
    """

    def __init__(
        self,
        bus: can.BusABC,
        codec: FrameCodec,
        cfg: StandConfig,
        *,
        bus_factory: Callable[[], can.BusABC] | None = None,
        max_frames_per_read: int = DEFAULT_MAX_FRAMES_PER_READ,
        reconnect_backoff_ns: int = DEFAULT_RECONNECT_BACKOFF_NS,
        socketcan_error_frames: bool | None = None,
        own_echo: bool | None = None,
    ) -> None:
        if max_frames_per_read < 1:
            raise ValueError("max_frames_per_read must be at least 1")
        if reconnect_backoff_ns < 1:
            raise ValueError("reconnect_backoff_ns must be positive")
        self._bus = bus
        self._codec = codec
        self._bus_factory = bus_factory
        self._max_frames = max_frames_per_read
        self._backoff_ns = reconnect_backoff_ns
        self._tx = TxSequencer(codec)
        self._rx = RxChecker(codec)
        self._rx_parts = self._rx.inline_parts()
        self._socketcan_error_frames_cfg = socketcan_error_frames
        self._socketcan_error_frames = (
            _is_socketcan(bus) if socketcan_error_frames is None else socketcan_error_frames
        )
        self._own_echo_cfg = own_echo
        self._own_echo = _echoes_own_frames(bus) if own_echo is None else own_echo

        pot = cfg.sensors.potentiometer
        pot_sig = codec.message("ADC_Measurement").signal("PotCounts")
        if pot_sig.length != pot.adc_bits:
            raise CanIoError(
                f"{cfg.source}: sensors.potentiometer.adc_bits is {pot.adc_bits} but the DBC's "
                f"ADC_Measurement.PotCounts has {pot_sig.length} bits"
            )
        self._volts_per_count = pot.adc_full_scale_v / (1 << pot.adc_bits)

        def rx(name: str) -> _Rx:
            info = codec.message(name)
            if info.timeout_ms is None:
                raise CanIoError(f"the DBC gives {name} no RxTimeoutMs")
            values: dict[str, int | float] = {s.name: 0 for s in info.signals}
            values.update(_DEFAULTS.get(name, {}))
            return _Rx(info.frame_id, info.timeout_ms * 1_000_000, values)

        self._io_status = rx("IO_Status")
        self._adc = rx("ADC_Measurement")
        self._valve_fb = rx("Valve_Feedback")
        self._adc_hb = rx("ADC_Heartbeat")
        self._valve_hb = rx("Valve_Heartbeat")
        self._io_hb = rx("IO_Heartbeat")
        self._by_id: dict[int, _Rx] = {
            r.frame_id: r
            for r in (
                self._io_status,
                self._adc,
                self._valve_fb,
                self._adc_hb,
                self._valve_hb,
                self._io_hb,
            )
        }
        self._own_ids = frozenset(
            m.frame_id for m in codec.messages if _CTRL_NODE in m.senders and not m.is_extended_id
        )
        # The payloads last sent under each own ID: a frame under an own ID whose data equal one
        # of them is our echo (udp_multicast), anything else was sent by someone else.
        self._sent: dict[int, collections.deque[bytes | bytearray]] = {
            fid: collections.deque(maxlen=ECHO_MEMORY) for fid in self._own_ids
        }
        for hb, name in ((self._valve_hb, "Valve_Heartbeat"), (self._io_hb, "IO_Heartbeat")):
            hb.rx_errors = _RxErrorCount(_choice_code(codec, name, "NodeState", _NODE_BOOT))
        self._op_adc = _choice_code(codec, "ADC_Heartbeat", "NodeState", _NODE_OPERATIONAL)
        self._op_valve = _choice_code(codec, "Valve_Heartbeat", "NodeState", _NODE_OPERATIONAL)
        self._op_io = _choice_code(codec, "IO_Heartbeat", "NodeState", _NODE_OPERATIONAL)
        self._valve_cmd_id = codec.frame_id("Valve_Command")
        self._io_cmd_id = codec.frame_id("IO_Command")
        self._send_valve_cmd = self._tx.sender("Valve_Command", ("ValveOpeningCmd", "ValveEnable"))
        self._send_io_cmd = self._tx.sender(
            "IO_Command",
            ("BleedSolenoidEnergise", "ExciterEnable", "WarningBeacon", "SupplyIsolationOpen"),
        )
        self._hb_id = codec.frame_id("CTRL_Heartbeat")
        hb_period_ms = codec.message("CTRL_Heartbeat").cycle_time_ms
        if hb_period_ms is None:
            raise CanIoError("the DBC gives CTRL_Heartbeat no GenMsgCycleTime")
        self._hb_period_ns = hb_period_ms * 1_000_000
        self._next_hb_ns: int | None = None
        self._hb_values: dict[str, float] = {
            "CtrlState": _choice_code(codec, "CTRL_Heartbeat", "CtrlState", "disarmed"),
            "CtrlMode": _choice_code(codec, "CTRL_Heartbeat", "CtrlMode", "standby"),
        }
        # set_status's heartbeat values by (state, mode): looked up in the DBC once each
        self._status_values: dict[tuple[str, str], dict[str, float]] = {}

        # bus health
        self._tx_failed = False
        self._rx_fail_streak = 0
        self._hw_error = False  # BusState.ERROR, or a SocketCAN bus-off error frame
        self._errframe_bus_off = False
        self._bus_ok = True
        self._next_reconnect_ns = 0

        # counters
        self._frame_errors: dict[FrameError, int] = dict.fromkeys(FrameError, 0)
        self._frames_rx = 0
        self._frames_good = 0
        self._frames_tx = 0
        self._error_frames = 0
        self._remote_frames = 0
        self._fd_frames = 0
        self._own_id_frames = 0
        self._foreign_frames = 0
        self._alive_anomalies = 0
        self._alive_explained = 0
        # per ID: frames lost to a bad CRC or length since the last good one (they explain the
        # counter skip of the next good frame on that ID, and nothing on any other ID)
        self._lost_since: dict[int, int] = {}
        self._node_rx_errors = 0
        self._send_failures = 0
        self._encode_failures = 0
        self._recv_failures = 0
        self._bus_failures = 0
        self._reconnects = 0
        self._reconnect_failures = 0
        self._drain_limit_hits = 0
        self._rejected = 0  # io_errors: every received frame not used (see the module doc)

    # ---- the IoPort

    def read(self, now_ns: int) -> Measurements:
        """Drain the bus (bounded), decode and check, and report. Never raises."""
        if not self._bus_ok:
            self._maybe_reconnect(now_ns)
        bus = self._bus
        codecs, last = self._rx_parts  # RxChecker.decode_checked, inlined below
        by_id = self._by_id
        own_ids = self._own_ids
        sent = self._sent
        echo = self._own_echo
        errors = self._frame_errors
        lost = self._lost_since
        n = 0
        good = 0
        rejected = 0
        rx_raised = False
        limit = self._max_frames
        while n < limit:
            try:
                msg = bus.recv(0.0)
            except Exception:  # a driver error must not unwind the loop
                self._recv_failures += 1
                rx_raised = True
                break
            if msg is None:
                break
            n += 1
            if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:  # (one test if none)
                rejected += 1
                if msg.is_error_frame:
                    self._error_frames += 1
                    if self._socketcan_error_frames:
                        self._note_error_frame(msg.arbitration_id)
                elif msg.is_remote_frame:
                    self._remote_frames += 1
                else:
                    self._fd_frames += 1
                continue
            fid = msg.arbitration_id
            ext = msg.is_extended_id
            if fid in own_ids and not ext:
                if echo:
                    mine = sent[fid]
                    data = msg.data
                    if data in mine:  # our own frame, echoed: each echo matches once
                        mine.remove(data)
                        self._own_id_frames += 1
                        continue
                self._foreign_frames += 1
                continue
            data = msg.data
            c = codecs.get(fid)  # decode_checked(fid, data, ext), inlined
            if c is None or c.is_extended_id != ext:
                error, values = RESULT_UNKNOWN_ID
            elif len(data) != c.length:
                error, values = RESULT_WRONG_DLC
            else:
                error, values = c.rx(data, last)
            if error is not None:
                errors[error] += 1
                if error is _ALIVE_SKIP:
                    if lost.get(fid, 0) > 0:  # the frames this ID lost to corruption
                        self._alive_explained += 1
                    else:
                        self._alive_anomalies += 1
                elif error is _ALIVE_REPEAT:
                    self._alive_anomalies += 1  # never explained: a frame is never sent twice
                elif error is _BAD_CHECKSUM or error is _WRONG_DLC:
                    lost[fid] = lost.get(fid, 0) + 1
            if values is None:
                rejected += 1
                continue
            good += 1
            if lost and fid in lost:
                del lost[fid]
            slot = by_id.get(fid)
            if slot is not None:
                slot.values = values
                slot.t_ns = now_ns
                if slot.rx_errors is not None:
                    self._node_rx_errors += slot.rx_errors.update(values)
        else:
            self._drain_limit_hits += 1
        self._frames_rx += n
        self._frames_good += good
        self._rejected += rejected
        self._rx_fail_streak = self._rx_fail_streak + 1 if rx_raised else 0
        try:
            state_error = bus.state is BusState.ERROR
        except Exception:
            state_error = False
        self._hw_error = hw_error = state_error or self._errframe_bus_off
        # _update_bus_ok(now_ns), inlined
        ok = not (self._tx_failed or hw_error or self._rx_fail_streak >= RECV_FAILURE_STREAK)
        if self._bus_ok and not ok:
            self._bus_failures += 1
            self._next_reconnect_ns = now_ns + self._backoff_ns
        self._bus_ok = ok
        return self._measurements(now_ns)

    def write(self, outputs: Outputs, now_ns: int) -> None:
        """Send the two command frames and, when due, the heartbeat. Never raises."""
        if not self._bus_ok:
            self._maybe_reconnect(now_ns)
        x = clamp_opening(outputs.valve_opening)
        # the two command frames from positional values (TxSequencer.sender: the bytes
        # encode() makes of the same mapping); an EncodeError cannot happen for clamped
        # outputs, and is counted, never raised
        ok = True
        try:
            data = self._send_valve_cmd(x, 1 if outputs.valve_enable else 0)
        except EncodeError:
            self._encode_failures += 1
            ok = False
        else:
            ok = self._send_data(self._valve_cmd_id, data)
        try:
            data = self._send_io_cmd(
                1 if outputs.bleed_energised else 0,
                1 if outputs.exciter_enable else 0,
                1 if outputs.beacon else 0,
                1 if outputs.supply_isolation_open else 0,
            )
        except EncodeError:
            self._encode_failures += 1
            ok = False
        else:
            ok &= self._send_data(self._io_cmd_id, data)
        next_hb = self._next_hb_ns
        if next_hb is None or now_ns >= next_hb:
            ok &= self._send_frame(self._hb_id, "CTRL_Heartbeat", self._hb_values)
            period = self._hb_period_ns
            if next_hb is None:  # the first heartbeat starts the grid
                next_hb = now_ns + period
            else:  # the next grid point after now: skipped periods send nothing extra
                next_hb += ((now_ns - next_hb) // period + 1) * period
            self._next_hb_ns = next_hb
        self._tx_failed = not ok
        self._update_bus_ok(now_ns)

    # ---- the cycle's other inputs

    def set_status(self, state: str, mode: str) -> None:
        """The supervisor state and control mode the next heartbeats carry: names from the
        DBC value tables (``CtrlState``: disarmed, armed, fault; ``CtrlMode``: standby, type0,
        type1, sealed). Raises :class:`CanIoError` for a name not in the table."""
        key = (state, mode)
        values = self._status_values.get(key)
        if values is None:
            codec = self._codec
            values = {
                "CtrlState": _choice_code(codec, "CTRL_Heartbeat", "CtrlState", state),
                "CtrlMode": _choice_code(codec, "CTRL_Heartbeat", "CtrlMode", mode),
            }
            self._status_values[key] = values
        self._hb_values = values

    # ---- diagnostics

    @property
    def bus(self) -> can.BusABC:
        """The bus in use now (a reconnect replaces it)."""
        return self._bus

    def stats(self) -> dict[str, int]:
        """Every counter, since construction.

        ``frames_rx`` = ``frames_good`` + ``error_frames`` + ``remote_frames`` + ``fd_frames``
        + ``own_id_frames`` + ``foreign_frames`` + ``unknown_id`` + ``wrong_dlc`` +
        ``bad_checksum`` + ``out_of_range`` + ``alive_repeat``; ``alive_skip`` frames are among
        the good ones. ``alive_anomalies`` + ``alive_explained`` = ``alive_skip`` +
        ``alive_repeat``;
        ``node_rx_errors`` is the nodes' own count (their heartbeats), not frames we received.
        """
        out = {
            "frames_rx": self._frames_rx,
            "frames_good": self._frames_good,
            "frames_tx": self._frames_tx,
            "error_frames": self._error_frames,
            "remote_frames": self._remote_frames,
            "fd_frames": self._fd_frames,
            "own_id_frames": self._own_id_frames,
            "foreign_frames": self._foreign_frames,
        }
        for kind, n in self._frame_errors.items():
            out[kind.value] = n
        out.update(
            send_failures=self._send_failures,
            encode_failures=self._encode_failures,
            recv_failures=self._recv_failures,
            bus_failures=self._bus_failures,
            reconnects=self._reconnects,
            reconnect_failures=self._reconnect_failures,
            drain_limit_hits=self._drain_limit_hits,
            io_errors=self._rejected,
            alive_anomalies=self._alive_anomalies,
            alive_explained=self._alive_explained,
            node_rx_errors=self._node_rx_errors,
        )
        return out

    def diagnostics(self, now_ns: int) -> dict[str, Any]:
        """Ages, node states and the nodes' own rejected-frame counters (not for the loop)."""
        names = {r.frame_id: self._codec.name_of(r.frame_id) for r in self._by_id.values()}
        out: dict[str, Any] = {
            f"{names[r.frame_id]}_age_ns": r.age(now_ns) for r in self._by_id.values()
        }
        for hb in (self._adc_hb, self._valve_hb, self._io_hb):
            choices = self._codec.message_by_id(hb.frame_id).signal("NodeState").choices
            raw = int(hb.values["NodeState"])
            out[f"{names[hb.frame_id]}_node_state"] = choices.get(raw, str(raw))
        out["Valve_Heartbeat_rx_error_count"] = int(self._valve_hb.values["RxErrorCount"])
        out["IO_Heartbeat_rx_error_count"] = int(self._io_hb.values["RxErrorCount"])
        out["bus_ok"] = self._bus_ok
        return out

    def close(self) -> None:
        """Shut the bus down (set-up path; errors propagate)."""
        self._bus.shutdown()

    # ---- internals

    def _send_frame(self, frame_id: int, name: str, values: dict[str, float]) -> bool:
        try:
            data = self._tx.encode(name, values)
        except EncodeError:  # cannot happen for clamped outputs; never unwind the loop
            self._encode_failures += 1
            return False
        return self._send_data(frame_id, data)

    def _send_data(self, frame_id: int, data: bytes) -> bool:
        try:
            self._bus.send(data_frame(frame_id, data), 0.0)
        except Exception:
            self._send_failures += 1
            return False
        self._frames_tx += 1
        if self._own_echo:  # only a bus that echoes needs the payloads to recognise them
            self._sent[frame_id].append(data)
        return True

    def _note_error_frame(self, error_class: int) -> None:
        if error_class & _CAN_ERR_BUSOFF:
            self._errframe_bus_off = True
        elif error_class & _CAN_ERR_RESTARTED:
            self._errframe_bus_off = False

    def _update_bus_ok(self, now_ns: int) -> None:
        ok = not (self._tx_failed or self._hw_error or self._rx_fail_streak >= RECV_FAILURE_STREAK)
        if self._bus_ok and not ok:
            self._bus_failures += 1
            self._next_reconnect_ns = now_ns + self._backoff_ns
        self._bus_ok = ok

    def _maybe_reconnect(self, now_ns: int) -> None:
        factory = self._bus_factory
        if factory is None or now_ns < self._next_reconnect_ns:
            return
        self._next_reconnect_ns = now_ns + self._backoff_ns
        with contextlib.suppress(Exception):  # the old bus is gone either way
            self._bus.shutdown()
        try:
            bus = factory()
        except Exception:
            self._reconnect_failures += 1
            return  # keep the shut-down bus: every send and recv on it fails, so bus_ok stays
        self._bus = bus
        if self._socketcan_error_frames_cfg is None:
            self._socketcan_error_frames = _is_socketcan(bus)
        if self._own_echo_cfg is None:
            self._own_echo = _echoes_own_frames(bus)
        self._reconnects += 1
        self._rx_fail_streak = 0
        self._errframe_bus_off = False

    def _measurements(self, now_ns: int) -> Measurements:
        # The hot path: ages computed once, no method calls per message.
        never = AGE_NEVER_NS
        adc, io, vfb = self._adc, self._io_status, self._valve_fb
        adc_hb, valve_hb, io_hb = self._adc_hb, self._valve_hb, self._io_hb
        t = adc.t_ns
        adc_age = never if t is None else now_ns - t
        t = io.t_ns
        io_age = never if t is None else now_ns - t
        t = vfb.t_ns
        valve_age = never if t is None else now_ns - t
        t = adc_hb.t_ns
        adc_hb_fresh = t is not None and now_ns - t < adc_hb.timeout_ns
        t = valve_hb.t_ns
        valve_hb_fresh = t is not None and now_ns - t < valve_hb.timeout_ns
        t = io_hb.t_ns
        io_hb_fresh = t is not None and now_ns - t < io_hb.timeout_ns
        a, s, v = adc.values, io.values, vfb.values
        adc_fresh = adc_age < adc.timeout_ns
        adc_fault = a["AdcFault"]
        adc_ok = adc_fresh and adc_hb_fresh and adc_hb.values["NodeState"] == self._op_adc
        valve_ok = (
            valve_age < vfb.timeout_ns
            and valve_hb_fresh
            and valve_hb.values["NodeState"] == self._op_valve
        )
        io_ok = (
            io_age < io.timeout_ns
            and io_hb_fresh
            and io_hb.values["NodeState"] == self._op_io
            and not s["WatchdogTrip"]
        )
        # positionally, in the field order (checked at import: _MEASUREMENT_FIELDS); a call
        # with 30 keywords costs more than the rest of this function
        return Measurements(
            now_ns,  # t_ns
            a["PotCounts"] * self._volts_per_count,  # height_v
            float(adc_hb.values["PotSupplyVoltage"]),  # pot_supply_v
            float(a["SpringPressureGauge"]),  # spring_pressure_gauge_pa
            float(a["SupplyPressureGauge"]),  # supply_pressure_gauge_pa
            float(v["ValvePosition"]),  # valve_position
            s["BleedClosedFb"] != 0,  # bleed_closed
            s["SupplyIsolationOpenFb"] != 0,  # supply_isolation_open
            s["EstopChainOk"] != 0,  # estop_ok
            s["PersonnelZoneClear"] != 0,  # zone_clear
            s["ReliefValveOpen"] != 0,  # relief_open
            s["SpringPressureSwitchHigh"] != 0,  # pressure_switch_high
            s["ExciterEnabledFb"] != 0,  # exciter_on
            adc_age,  # height_age_ns
            adc_age,  # pressure_age_ns
            valve_age,  # valve_age_ns
            io_age,  # io_age_ns
            # height_valid
            (
                adc_fresh
                and not (adc_fault or a["PotWireFault"] or a["PotAtRail"] or a["PotSupplyFault"])
            ),
            adc_fresh and not (adc_fault or a["SpringPressureFault"]),  # pressure_valid
            adc_fresh and not (adc_fault or a["SupplyPressureFault"]),  # supply_pressure_valid
            # valve_faults
            (
                (VALVE_FAULT_STUCK if v["FaultStuck"] else 0)
                | (VALVE_FAULT_NO_SUPPLY if v["FaultNoSupply"] else 0)
                | (VALVE_FAULT_OVERTEMP if v["FaultOvertemp"] else 0)
                | (VALVE_FAULT_WATCHDOG if v["WatchdogTrip"] else 0)
            ),
            adc_ok,  # adc_node_ok
            valve_ok,  # valve_node_ok
            io_ok,  # io_node_ok
            self._bus_ok,  # bus_ok
            adc_ok and valve_ok and io_ok,  # nodes_ok
            self._rejected,  # io_errors
            self._foreign_frames,  # foreign_frames
            self._alive_anomalies,  # alive_anomalies
            self._node_rx_errors,  # node_rx_errors
        )


_MEASUREMENT_FIELDS: Final = (
    "t_ns",
    "height_v",
    "pot_supply_v",
    "spring_pressure_gauge_pa",
    "supply_pressure_gauge_pa",
    "valve_position",
    "bleed_closed",
    "supply_isolation_open",
    "estop_ok",
    "zone_clear",
    "relief_open",
    "pressure_switch_high",
    "exciter_on",
    "height_age_ns",
    "pressure_age_ns",
    "valve_age_ns",
    "io_age_ns",
    "height_valid",
    "pressure_valid",
    "supply_pressure_valid",
    "valve_faults",
    "adc_node_ok",
    "valve_node_ok",
    "io_node_ok",
    "bus_ok",
    "nodes_ok",
    "io_errors",
    "foreign_frames",
    "alive_anomalies",
    "node_rx_errors",
)
if tuple(f.name for f in dataclasses.fields(Measurements)) != _MEASUREMENT_FIELDS:
    # CanIo._measurements passes the fields positionally: refuse to run on another order
    raise ImportError("airspring_rt.io.Measurements changed its fields: update drivers/can_io.py")


def _echoes_own_frames(bus: can.BusABC) -> bool:
    """Whether ``bus`` hands the sender its own frames back: ``udp_multicast`` always does; other
    interfaces when opened with ``receive_own_messages`` (python-can's ``virtual`` and
    :class:`~drivers.inprocess_bus.InProcessBus` keep that attribute)."""
    if isinstance(bus, FaultableBus):
        return _echoes_own_frames(bus.inner)
    if type(bus).__module__.startswith("can.interfaces.udp_multicast"):
        return True
    return getattr(bus, "receive_own_messages", False) is True


def _is_socketcan(bus: can.BusABC) -> bool:
    """Whether error frames carry SocketCAN's error classes (only then is bus-off read there)."""
    return type(bus).__module__.startswith("can.interfaces.socketcan")
