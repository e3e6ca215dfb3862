"""A rogue sender on the stand's bus, for tests: what classic CAN lets any node do.

Classic CAN has no sender authentication: any node may send any ID, and the end-to-end CRC and
alive counter of ``docs/CAN.md`` are computed by whoever sends. :class:`RogueSender` is such a
node, driven by the simulator's faults (:mod:`sim_plant.faults`, all ``io: can`` only):

``rogue_adc`` (value: height relative to the design height H, m)
    Every period, a forged ``ADC_Measurement``: correct CRC, the rogue's own alive counter
    (:class:`~drivers.can_codec.TxSequencer`), no fault bits, ``PotCounts`` for the claimed
    height (E = E_H + G_f · value with the config's potentiometer gain, voltage at design height
    and ADC scaling, clamped to the field), and the *true* current spring and supply pressures
    (clamped to the DBC ranges): a consistent-looking lie about the height alone.
``rogue_adc_replay`` (value: delay, s)
    The rogue records the real ``ADC_Measurement`` frames it sees and re-sends, every period,
    verbatim (so CRC and alive counter are the old ones), the newest it saw at least ``delay``
    before now; until it has seen one that old it sends nothing. It starts listening when its
    first fault is set (after the node's frame of that period).
``rogue_adc_tracking`` (value: height relative to H, m)
    The same forged ``ADC_Measurement`` as ``rogue_adc``, but sent with the *real* node's alive
    counter + 1 (read from the real frame the rogue just saw): each forgery is in sequence and
    is used, and it is the real node's next frame that breaks the sequence (a repeat). A
    receiver that forgives a repeat because it also rejected the frame sees nothing at all.
    Until the rogue has seen a real frame it sends nothing.
``rogue_valve_command`` (value: opening 0..1)
    Every period, a forged ``Valve_Command``: correct CRC, ``ValveEnable`` = 1, the opening, its
    own alive counter.

It sends on a bus object of its own on the stand's channel (made by ``bus_factory`` when a
rogue fault is first set, shut down when none is left), so on python-can's ``virtual`` and on
:class:`drivers.inprocess_bus.InProcessBus` it is simply another sender: the controller and the
nodes receive its frames and cannot tell where they came from. While its bus is open it drains
it every period (keeping the last ``history_frames`` real ``ADC_Measurement`` frames, ≈33 s at
250 Hz by default, so a replay delay is bounded by that). Call :meth:`transmit` once per period,
after the real nodes have sent (``airspring_rt.app.simrig.SimCanRig.before_cycle``). Never
raises for bus errors: they are counted.
"""

from __future__ import annotations

import collections
import contextlib
import math
from collections.abc import Callable
from typing import Any, Final

import can

from drivers.can_codec import FrameCodec, TxSequencer
from sim_plant.faults import ROGUE_FAULTS
from sim_plant.stand import SimulatedStand

__all__ = ["DEFAULT_HISTORY_FRAMES", "RogueSender"]

DEFAULT_HISTORY_FRAMES: Final = 8192
"""Real ``ADC_Measurement`` frames remembered for ``rogue_adc_replay``."""

_ADC_MEAS: Final = "ADC_Measurement"
_VALVE_CMD: Final = "Valve_Command"
_MAX_DRAIN: Final = 10_000


class RogueSender:
    """The test-only rogue node of :mod:`sim_plant.rogue`, acting on ``stand.faults``."""

    def __init__(
        self,
        stand: SimulatedStand,
        codec: FrameCodec,
        *,
        bus_factory: Callable[[], can.BusABC],
        history_frames: int = DEFAULT_HISTORY_FRAMES,
    ) -> None:
        if history_frames < 1:
            raise ValueError("history_frames must be at least 1")
        self.stand = stand
        self.codec = codec
        self._bus_factory = bus_factory
        self._bus: can.BusABC | None = None
        self.tx = TxSequencer(codec)
        self._adc_id = codec.frame_id(_ADC_MEAS)
        self._valve_id = codec.frame_id(_VALVE_CMD)
        adc = codec.message(_ADC_MEAS)
        self._alive_mask = (1 << codec.message(_ADC_MEAS).signal("AliveCounter").length) - 1
        self._ranges = {
            name: (adc.signal(name).minimum, adc.signal(name).maximum)
            for name in ("PotCounts", "SpringPressureGauge", "SupplyPressureGauge")
        }
        pot = stand.cfg.sensors.potentiometer
        self._volts_per_count = pot.adc_full_scale_v / (1 << pot.adc_bits)
        self._pot_v_at_h = pot.voltage_at_design_height_v
        self._pot_gain = pot.gain_v_per_m
        self._history: collections.deque[tuple[int, bytes]] = collections.deque(
            maxlen=history_frames
        )
        # counters
        self.sent: dict[str, int] = dict.fromkeys(sorted(ROGUE_FAULTS), 0)
        """Frames sent per rogue fault."""
        self.recorded = 0
        self._real_alive: int | None = None  # the last real ADC frame's counter
        self.send_errors = 0
        self.recv_errors = 0
        self.open_failures = 0

    @property
    def active(self) -> bool:
        """Whether the rogue has a bus open (some rogue fault is set)."""
        return self._bus is not None

    def transmit(self, t_ns: int) -> None:
        """This period's rogue frames, as the active faults ask."""
        faults = self.stand.faults.active
        height = faults.get("rogue_adc")
        delay = faults.get("rogue_adc_replay")
        opening = faults.get("rogue_valve_command")
        tracking = faults.get("rogue_adc_tracking")
        if height is None and delay is None and opening is None and tracking is None:
            if self._bus is not None:
                self.close()
            return
        bus = self._bus
        if bus is None:
            try:
                bus = self._bus = self._bus_factory()
            except Exception:  # the simulator goes on without its rogue
                self.open_failures += 1
                return
        self._drain(bus, t_ns)
        if height is not None:
            self._send(bus, "rogue_adc", self._adc_id, self._forged_adc(height))
        if delay is not None:
            data = self._recorded_before(t_ns - round(delay * 1e9))
            if data is not None:
                self._send(bus, "rogue_adc_replay", self._adc_id, data)
        if tracking is not None and self._real_alive is not None:
            values = self._forged_values(tracking)
            values["AliveCounter"] = (self._real_alive + 1) & self._alive_mask
            self._send(
                bus, "rogue_adc_tracking", self._adc_id, self.codec.encode(_ADC_MEAS, values)
            )
        if opening is not None:
            x = min(max(opening, 0.0), 1.0) if math.isfinite(opening) else 0.0
            data = self.tx.encode(_VALVE_CMD, {"ValveOpeningCmd": x, "ValveEnable": 1})
            self._send(bus, "rogue_valve_command", self._valve_id, data)

    def close(self) -> None:
        """Shut the rogue's bus down and forget what it recorded (its counters stay)."""
        bus, self._bus = self._bus, None
        self._history.clear()
        self._real_alive = None
        if bus is not None:
            bus.shutdown()

    def counters(self) -> dict[str, Any]:
        return {
            "sent": dict(self.sent),
            "recorded": self.recorded,
            "send_errors": self.send_errors,
            "recv_errors": self.recv_errors,
            "open_failures": self.open_failures,
        }

    # ---- internals

    def _drain(self, bus: can.BusABC, t_ns: int) -> None:
        """Everything on the rogue's bus; the real ADC frames are remembered with ``t_ns``."""
        adc_id = self._adc_id
        for _ in range(_MAX_DRAIN):
            try:
                msg = bus.recv(0.0)
            except can.CanError:
                self.recv_errors += 1
                return
            if msg is None:
                return
            if (
                msg.arbitration_id == adc_id
                and not msg.is_extended_id
                and not msg.is_error_frame
                and not msg.is_remote_frame
            ):
                data = bytes(msg.data)
                self._history.append((t_ns, data))
                self.recorded += 1
                # a corrupted frame (wrong length) keeps the last counter
                with contextlib.suppress(Exception):
                    self._real_alive = int(self.codec.decode(adc_id, data)["AliveCounter"])

    def _recorded_before(self, t_ns: int) -> bytes | None:
        """The newest recorded frame seen at or before ``t_ns`` (older ones are dropped)."""
        h = self._history
        found = None
        while h and h[0][0] <= t_ns:
            found = h.popleft()
        if found is None:
            return None
        h.appendleft(found)  # it stays the answer until a newer one is old enough
        return found[1]

    def _clamp(self, name: str, value: float) -> float:
        lo, hi = self._ranges[name]
        if not math.isfinite(value):
            value = 0.0
        if lo is not None and value < lo:
            value = lo
        if hi is not None and value > hi:
            value = hi
        return value

    def _forged_adc(self, height_m: float) -> bytes:
        return self.tx.encode(_ADC_MEAS, self._forged_values(height_m))

    def _forged_values(self, height_m: float) -> dict[str, float]:
        st = self.stand
        volts = self._pot_v_at_h + self._pot_gain * height_m
        counts = int(self._clamp("PotCounts", round(volts / self._volts_per_count)))
        spring = st.state.pressure_abs_pa - st.params.atmospheric_pressure_abs_pa
        values: dict[str, float] = {
            "PotCounts": counts,
            "SpringPressureGauge": self._clamp("SpringPressureGauge", spring),
            "SupplyPressureGauge": self._clamp(
                "SupplyPressureGauge", st.state.supply_pressure_gauge_pa
            ),
            "AdcFault": 0,
            "PotWireFault": 0,
            "PotAtRail": 0,
            "PotSupplyFault": 0,
            "SpringPressureFault": 0,
            "SupplyPressureFault": 0,
        }
        return values

    def _send(self, bus: can.BusABC, fault: str, frame_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        try:
            bus.send(msg, timeout=0.0)
        except can.CanError:
            self.send_errors += 1
            return
        self.sent[fault] += 1
