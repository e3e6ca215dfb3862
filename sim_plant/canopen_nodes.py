"""Simulated CANopen devices around the plant: generic CiA 401 modules built from EDS files.

:class:`CanopenDevice` is a device of CiA 301/401 as far as the stand uses one, built from its
EDS (``config/airspring-*.eds``, read with :func:`canopen.import_od`); it knows nothing of the
stand. It

* answers expedited SDO (upload and download) on 0x600/0x580 + node id, with the aborts a
  device gives (no object, no sub-index, read-only, write-only, wrong length, mapping too long);
* honours NMT (start, stop, pre-operational, reset node, reset communication: a reset restores
  the EDS defaults of the objects it covers and sends boot-up);
* in operational: takes RPDOs (transmission type 0..240: applied at the next SYNC; 254/255 at
  once; a wrong length is refused with EMCY 0x8210) and sends its TPDOs on SYNC (transmission
  type 1..240: every n-th SYNC; 0: on SYNC when changed), sampled at its next sampling instant
  (:meth:`transmit`; in lockstep the next period: the module's conversion time);
* produces its heartbeat every 0x1017 ms and consumes the controller's (0x1016:1) from the first
  one it receives; RPDO deadline monitoring (0x1400+n:5, from the first RPDO in operational);
* on a communication error (heartbeat or RPDO deadline missed) sends EMCY 0x8130 / 0x8250,
  sets every output whose error mode says so to its error value (0x6206/0x6207 per bit of the
  8-bit digital outputs, 0x6443/0x6444 for analogue outputs) and enters the NMT state 0x1029:1
  says; NMT start clears the error (EMCY 0x0000) and the outputs follow the next RPDO.

:class:`SimulatedCanopenNodes` puts one device per entry of the stand config's node table
(``can.canopen.nodes``) on the simulator's side of the bus and drives them from the same
:class:`~sim_plant.stand.SimulatedStand` as :class:`sim_plant.ecus.SimulatedEcus`, with the same
lockstep and real-time calling conventions (``transmit(t)``, the controller's cycle,
``receive(t)``; :meth:`run_realtime`). Which device plays which physical role follows from
what it carries (the driver's rule): a device carrying the height or a pressure is the ``adc``
node for the ``adc_node_silent`` fault, the valve's signals make it ``valve``, the discrete I/O
``io``. A silent device is powered off (its outputs de-energised: every output 0) and reboots
when the fault clears (EDS defaults: the controller must configure it again). Sensor faults
become the EMCY codes the node table gives their fault names (``height_sensor`` ...); the
positioner's alarms go to the digital inputs the table names, or to EMCY codes.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import can
import canopen

from airspring_rt.config import CanopenSignalConfig, StandConfig
from drivers.canopen_io import (
    COB_EMCY,
    COB_HEARTBEAT,
    COB_NMT,
    COB_SDO_RX,
    COB_SDO_TX,
    COB_SYNC,
    EMCY_HEARTBEAT,
    EMCY_PDO_LENGTH,
    EMCY_RPDO_TIMEOUT,
    NMT_BOOT,
    NMT_CMD_PRE_OPERATIONAL,
    NMT_CMD_RESET_COMMUNICATION,
    NMT_CMD_RESET_NODE,
    NMT_CMD_START,
    NMT_CMD_STOP,
    NMT_OPERATIONAL,
    NMT_PRE_OPERATIONAL,
    NMT_STOPPED,
    PDO_DISABLED,
    build_node_plans,
    load_od,
    value_of,
)
from sim_plant.diagnostics import (
    INSTRUMENT_AIR_MIN_GAUGE_PA,
    StuckMonitor,
    no_instrument_air,
    pot_at_rail,
    pot_counts,
)
from sim_plant.ecus import RealtimeStats
from sim_plant.stand import SimulatedStand

__all__ = ["CanopenDevice", "SimulatedCanopenNodes"]

_POT_SUPPLY_NOMINAL_V: Final = 100.0
_POT_SUPPLY_TOLERANCE: Final = 0.01
_FMT: Final = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h",
               (32, False): "I", (32, True): "i"}  # fmt: skip
_ERROR_OBJECTS: Final = {0x6200: (0x6206, 0x6207), 0x6300: (0x6306, 0x6307),
                         0x6411: (0x6443, 0x6444), 0x6412: (0x6443, 0x6444)}  # fmt: skip


@dataclass
class DeviceCounters:
    sdo_requests: int = 0
    sdo_aborts: int = 0
    rpdos: int = 0
    rpdo_rejected: int = 0
    tpdos: int = 0
    syncs: int = 0
    emcy_sent: int = 0
    communication_errors: int = 0
    boots: int = 0
    send_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(slots=True)
class _Map:
    cob_id: int
    trans_type: int
    entries: tuple[tuple[int, int, int], ...]  # (index, sub, bits)
    fmt: str
    length: int


@dataclass
class CanopenDevice:
    """One CiA 301/401 device from its EDS. ``send`` puts a frame on the bus."""

    eds: str
    node_id: int
    send: Callable[[int, bytes], None]
    od: Any = field(init=False)
    values: dict[tuple[int, int], int] = field(init=False, default_factory=dict)
    nmt: int | None = field(init=False, default=None)  # None: powered off
    counters: DeviceCounters = field(init=False, default_factory=DeviceCounters)

    def __post_init__(self) -> None:
        self.od = load_od(self.eds, self.node_id)
        self._vars: dict[tuple[int, int], Any] = {}
        for obj in self.od.values():
            if isinstance(obj, canopen.objectdictionary.ODVariable):
                self._vars[(obj.index, 0)] = obj
            else:
                for sub, var in obj.subindices.items():
                    self._vars[(obj.index, sub)] = var
        self._pending_rpdo: dict[int, bytes] = {}
        self._tpdo_due: set[int] = set()
        self._sync_count = 0
        self._last_tpdo: dict[int, bytes] = {}
        self._hb_next_ns: int | None = None
        self._hb_ctrl_ns: int | None = None
        self._rpdo_ns: int | None = None
        self._comm_error = False
        self._boot_pending = False
        self._maps: tuple[list[_Map], list[_Map]] | None = None
        self.outputs_changed = False
        self.last_rpdo_ns: int | None = None
        """When the last RPDO arrived (device time)."""
        self.comm_error_ns: int | None = None
        """When the last communication error took the outputs to their error values."""
        self.comm_error_code = 0

    # ---- life

    def power_on(self) -> None:
        self._reset(0x0000, 0xFFFF)
        self.counters.boots += 1

    def power_off(self) -> None:
        self.nmt = None
        self._pending_rpdo.clear()
        self._tpdo_due.clear()

    def _reset(self, lo: int, hi: int) -> None:
        for key, var in self._vars.items():
            if lo <= key[0] <= hi or key not in self.values:
                self.values[key] = int(var.default or 0) if var.data_type != 9 else 0
        self._maps = None
        self._hb_next_ns = None
        self._hb_ctrl_ns = None
        self._rpdo_ns = None
        self._comm_error = False
        self._pending_rpdo.clear()
        self._tpdo_due.clear()
        self._last_tpdo.clear()
        self.nmt = NMT_PRE_OPERATIONAL
        self._boot_pending = True
        self.outputs_changed = True

    @property
    def comm_error(self) -> bool:
        return self._comm_error

    # ---- frames in

    def handle(self, cob: int, data: bytes, t_ns: int) -> None:
        if self.nmt is None:
            return
        nid = self.node_id
        if cob == COB_NMT:
            if len(data) == 2 and data[1] in (0, nid):
                self._nmt_command(data[0])
        elif cob == COB_SYNC:
            self._sync()
        elif cob == COB_SDO_RX + nid:
            self._sdo(data, t_ns)
        elif cob == COB_HEARTBEAT + (self.values.get((0x1016, 1), 0) >> 16 & 0x7F):
            if self.values.get((0x1016, 1), 0) & 0xFFFF:
                self._hb_ctrl_ns = t_ns
        elif self.nmt == NMT_OPERATIONAL:
            for k, m in enumerate(self.maps[1]):
                if cob == m.cob_id:
                    self._rpdo(k, m, data, t_ns)

    def _nmt_command(self, cmd: int) -> None:
        if cmd == NMT_CMD_START:
            self.nmt = NMT_OPERATIONAL
            if self._comm_error:
                self._comm_error = False
                self._emcy(0x0000, 0)
            self._rpdo_ns = None
        elif cmd == NMT_CMD_STOP:
            self.nmt = NMT_STOPPED
        elif cmd == NMT_CMD_PRE_OPERATIONAL:
            self.nmt = NMT_PRE_OPERATIONAL
        elif cmd == NMT_CMD_RESET_NODE:
            self._reset(0x0000, 0xFFFF)
        elif cmd == NMT_CMD_RESET_COMMUNICATION:
            self._reset(0x1000, 0x1FFF)

    def _sync(self) -> None:
        self.counters.syncs += 1
        if self.nmt != NMT_OPERATIONAL:
            return
        for k, data in sorted(self._pending_rpdo.items()):
            self._apply_rpdo(self.maps[1][k], data)
        self._pending_rpdo.clear()
        self._sync_count += 1
        for k, m in enumerate(self.maps[0]):
            if 1 <= m.trans_type <= 240 and self._sync_count % m.trans_type == 0:
                self._tpdo_due.add(k)
            elif m.trans_type == 0:
                self._tpdo_due.add(-1 - k)  # on SYNC, when changed

    def _rpdo(self, k: int, m: _Map, data: bytes, t_ns: int) -> None:
        self.last_rpdo_ns = t_ns
        if len(data) < m.length:
            self.counters.rpdo_rejected += 1
            self._emcy(EMCY_PDO_LENGTH, 0x11)
            return
        self.counters.rpdos += 1
        self._rpdo_ns = t_ns
        if m.trans_type <= 240:
            self._pending_rpdo[k] = bytes(data[: m.length])
        else:
            self._apply_rpdo(m, bytes(data[: m.length]))

    def _apply_rpdo(self, m: _Map, data: bytes) -> None:
        if self._comm_error:
            return
        for (index, sub, _bits), raw in zip(m.entries, struct.unpack(m.fmt, data), strict=True):
            if self.values.get((index, sub)) != raw:
                self.values[(index, sub)] = raw
                self.outputs_changed = True

    # ---- SDO server (expedited)

    def _sdo(self, data: bytes, t_ns: int) -> None:
        self.counters.sdo_requests += 1
        if len(data) != 8:
            return
        cs = data[0]
        index = data[1] | data[2] << 8
        sub = data[3]
        head = bytes([index & 0xFF, index >> 8, sub])
        var = self._vars.get((index, sub))
        ccs = cs >> 5

        def abort(code: int) -> None:
            self.counters.sdo_aborts += 1
            self.send(COB_SDO_TX + self.node_id, bytes([0x80]) + head + code.to_bytes(4, "little"))

        if ccs not in (1, 2):
            abort(0x05040001)
            return
        if var is None:
            abort(0x06020000 if not any(k[0] == index for k in self._vars) else 0x06090011)
            return
        size = len(var) // 8
        if ccs == 2:  # upload
            if var.access_type == "wo":
                abort(0x06010001)
                return
            value = self.values.get((index, sub), 0)
            raw = var.encode_raw(value)
            self.send(
                COB_SDO_TX + self.node_id,
                bytes([0x43 | ((4 - len(raw)) << 2)]) + head + raw + bytes(4 - len(raw)),
            )
            return
        if not cs & 0x02:  # segmented download: not supported by this device
            abort(0x05040001)
            return
        n = 4 - ((cs >> 2) & 3) if cs & 0x01 else 4
        if cs & 0x01 and n != size:
            abort(0x06070010)
            return
        if var.access_type in ("ro", "const"):
            abort(0x06010002)
            return
        value = int(var.decode_raw(data[4 : 4 + size]))
        if 0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF:
            why = self._check_mapping(index, sub, value)
            if why:
                abort(why)
                return
        self.values[(index, sub)] = value
        if 0x1400 <= index <= 0x1BFF:
            self._maps = None
        if index == 0x1017:
            self._hb_next_ns = t_ns
        if index == 0x1016:
            self._hb_ctrl_ns = None  # monitoring starts with the next heartbeat
        self.send(COB_SDO_TX + self.node_id, bytes([0x60]) + head + bytes(4))

    def _check_mapping(self, index: int, sub: int, value: int) -> int:
        if sub == 0:
            total = 0
            for i in range(1, value + 1):
                entry = self.values.get((index, i), 0)
                var = self._vars.get((entry >> 16, (entry >> 8) & 0xFF))
                if var is None or not var.pdo_mappable:
                    return 0x06040041
                total += entry & 0xFF
            return 0x06040042 if total > 64 else 0
        var = self._vars.get((value >> 16, (value >> 8) & 0xFF))
        if value and (var is None or not var.pdo_mappable or len(var) != value & 0xFF):
            return 0x06040041
        return 0

    # ---- PDO maps (from the device's own objects)

    @property
    def maps(self) -> tuple[list[_Map], list[_Map]]:
        if self._maps is None:
            self._maps = (self._build_maps(0x1800, 0x1A00), self._build_maps(0x1400, 0x1600))
        return self._maps

    def _build_maps(self, comm: int, mapping: int) -> list[_Map]:
        out: list[_Map] = []
        for k in range(512):
            if (comm + k, 1) not in self._vars:
                break
            cob = self.values.get((comm + k, 1), 0)
            if cob & PDO_DISABLED:
                out.append(_Map(-1, 255, (), "<", 0))
                continue
            entries = []
            for i in range(1, self.values.get((mapping + k, 0), 0) + 1):
                e = self.values.get((mapping + k, i), 0)
                entries.append((e >> 16, (e >> 8) & 0xFF, e & 0xFF))
            fmt = "<" + "".join(
                _FMT[(b, self._vars[(ix, s)].data_type in canopen.objectdictionary.SIGNED_TYPES)]
                for ix, s, b in entries
            )
            out.append(
                _Map(cob & 0x7FF, self.values.get((comm + k, 2), 255), tuple(entries), fmt,
                     sum(b for _, _, b in entries) // 8)
            )  # fmt: skip
        return out

    # ---- time

    def tick(self, t_ns: int) -> None:
        """Communication monitoring at ``t_ns``: the controller's heartbeat and the RPDO
        deadlines."""
        if self.nmt is None or self._comm_error:
            return
        consumer = self.values.get((0x1016, 1), 0) & 0xFFFF
        if (
            consumer
            and self._hb_ctrl_ns is not None
            and t_ns - self._hb_ctrl_ns >= consumer * 1_000_000
        ):
            self._communication_error(EMCY_HEARTBEAT, t_ns)
            return
        if self.nmt == NMT_OPERATIONAL and self._rpdo_ns is not None:
            for k, _m in enumerate(self.maps[1]):
                deadline = self.values.get((0x1400 + k, 5), 0)
                if deadline and t_ns - self._rpdo_ns >= deadline * 1_000_000:
                    self._communication_error(EMCY_RPDO_TIMEOUT, t_ns)
                    return

    def _communication_error(self, code: int, t_ns: int) -> None:
        self._comm_error = True
        self.comm_error_ns = t_ns
        self.comm_error_code = code
        self.counters.communication_errors += 1
        self._hb_ctrl_ns = None
        self._rpdo_ns = None
        self._pending_rpdo.clear()
        self._emcy(code, 0x11)
        for index, sub in self._vars:
            objs = _ERROR_OBJECTS.get(index)
            if objs is None or sub == 0:
                continue
            mode = self.values.get((objs[0], sub), 0)
            err = self.values.get((objs[1], sub), 0)
            old = self.values.get((index, sub), 0)
            analog = index in (0x6411, 0x6412)
            new = (err if mode else old) if analog else (old & ~mode) | (err & mode)
            if new != old:
                self.values[(index, sub)] = new
                self.outputs_changed = True
        behaviour = self.values.get((0x1029, 1), 0)
        if behaviour == 0 and self.nmt == NMT_OPERATIONAL:
            self.nmt = NMT_PRE_OPERATIONAL
        elif behaviour == 2:
            self.nmt = NMT_STOPPED

    def _emcy(self, code: int, register: int, data: bytes = b"") -> None:
        self.values[(0x1001, 0)] = register
        cob = self.values.get((0x1014, 0), COB_EMCY + self.node_id)
        if cob & 0x8000_0000:
            return
        self.counters.emcy_sent += 1
        payload = bytes([code & 0xFF, code >> 8, register]) + (data + bytes(5))[:5]
        self.send(cob & 0x7FF, payload)

    def emcy(self, code: int, register: int = 0x01) -> None:
        """Send an application EMCY (the glue reports sensor faults with it)."""
        if self.nmt is not None:
            self._emcy(code, register)

    def transmit(self, t_ns: int) -> None:
        """Boot-up, the TPDOs due, the heartbeat when due."""
        if self.nmt is None:
            return
        nid = self.node_id
        if self._boot_pending:
            self._boot_pending = False
            self.send(COB_HEARTBEAT + nid, bytes([NMT_BOOT]))
        if self._tpdo_due and self.nmt == NMT_OPERATIONAL:
            maps = self.maps[0]
            for key in sorted(self._tpdo_due):
                k = key if key >= 0 else -1 - key
                m = maps[k]
                if m.cob_id < 0:
                    continue
                raws = [self.values.get((ix, s), 0) for ix, s, _b in m.entries]
                data = struct.pack(m.fmt, *raws)
                if key < 0 and self._last_tpdo.get(k) == data:
                    continue
                self._last_tpdo[k] = data
                self.counters.tpdos += 1
                self.send(m.cob_id, data)
        self._tpdo_due.clear()
        period = self.values.get((0x1017, 0), 0) * 1_000_000
        if period:
            nxt = self._hb_next_ns
            if nxt is None or t_ns >= nxt:
                self.send(COB_HEARTBEAT + nid, bytes([self.nmt]))
                if nxt is None or t_ns - nxt >= period:
                    nxt = t_ns
                self._hb_next_ns = nxt + period


class SimulatedCanopenNodes:
    """One :class:`CanopenDevice` per node of ``cfg.can.canopen`` around ``stand``, on
    ``bus``. Attributes the scenarios drive: :attr:`estop_ok`, :attr:`zone_clear`,
    :attr:`pot_supply_v`, :attr:`adc_fault`, :attr:`valve_overtemp` (as
    :class:`~sim_plant.ecus.SimulatedEcus`)."""

    def __init__(
        self,
        stand: SimulatedStand,
        bus: can.BusABC,
        cfg: StandConfig | None = None,
        *,
        period_ns: int,
        max_frames_per_receive: int = 10_000,
    ) -> None:
        self.stand = stand
        self.bus = bus
        self.cfg = cfg or stand.cfg
        self.period_ns = period_ns
        self.max_frames_per_receive = max_frames_per_receive
        self.plans = build_node_plans(self.cfg)
        self.estop_ok = True
        self.zone_clear = True
        self.pot_supply_v = stand.params.pot_supply_v
        self.adc_fault = False
        self.valve_overtemp = False
        self.beacon_on = False
        self.recv_errors = 0
        self.send_errors = 0
        self.realtime = RealtimeStats()
        self._stuck = StuckMonitor()
        self.valve_stuck_flag = False
        self.devices: list[CanopenDevice] = []
        self._silent: list[bool] = []
        self._active_emcy: list[set[int]] = []
        for p in self.plans:
            dev = CanopenDevice(_eds_of(self.cfg, p.name), p.node_id, self._sender())
            self.devices.append(dev)
            self._silent.append(False)
            self._active_emcy.append(set())
        self._fault_codes = [{fault: code for code, fault in p.emcy.items()} for p in self.plans]
        for dev in self.devices:
            dev.power_on()
        self.valve_opening_cmd = 0.0
        self.valve_enable_cmd = False
        self._fault_changes = -1

    def _sender(self) -> Callable[[int, bytes], None]:
        def send(cob: int, data: bytes) -> None:
            try:
                self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False), 0.0)
            except can.CanError:
                self.send_errors += 1

        return send

    # ---- life

    def _update_life(self) -> None:
        faults = self.stand.faults
        if faults.changes == self._fault_changes:
            return
        self._fault_changes = faults.changes
        for i, (p, dev) in enumerate(zip(self.plans, self.devices, strict=True)):
            silent = any(faults.on(f"{g}_node_silent") for g in p.groups)
            if silent and not self._silent[i]:
                self._silent[i] = True
                dev.power_off()
                self._de_energise(p)
            elif not silent and self._silent[i]:
                self._silent[i] = False
                self._active_emcy[i] = set()
                dev.power_on()

    def _de_energise(self, plan: Any) -> None:
        names = {s.name for s in plan.outputs}
        st = self.stand
        if names & {"valve_opening", "valve_enable"}:
            self.valve_opening_cmd, self.valve_enable_cmd = 0.0, False
            st.set_valve(0.0, False)
        if names & {"bleed_energised", "exciter_enable", "supply_isolation_open"}:
            st.set_io(False, False, supply_isolation_open=False)
        if "beacon" in names:
            self.beacon_on = False

    # ---- lockstep

    def transmit(self, t_ns: int) -> None:
        """Sample the plant into every live device's inputs; each sends what is due."""
        self._update_life()
        self._sample()
        for i, dev in enumerate(self.devices):
            if not self._silent[i]:
                self._report_faults(i)
                dev.transmit(t_ns)

    def receive(self, t_ns: int) -> None:
        """Drain the bus into the devices, run their monitoring at ``t_ns``, apply outputs."""
        self._update_life()
        for _ in range(self.max_frames_per_receive):
            try:
                msg = self.bus.recv(0.0)
            except can.CanError:
                self.recv_errors += 1
                continue
            if msg is None:
                break
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
                continue
            data = bytes(msg.data)
            for dev in self.devices:
                dev.handle(msg.arbitration_id, data, t_ns)
        for i, dev in enumerate(self.devices):
            if not self._silent[i]:
                dev.tick(t_ns)
                if dev.outputs_changed:
                    dev.outputs_changed = False
                    self._apply_outputs(i)

    def _signal_values(self, i: int, sigs: tuple[CanopenSignalConfig, ...]) -> dict[str, float]:
        dev = self.devices[i]
        out = {}
        for s in sigs:
            raw = dev.values.get((s.index, s.subindex), 0)
            if s.analog:
                out[s.name] = value_of(s, raw)
            else:
                out[s.name] = float(bool(raw >> s.bit & 1) != s.invert)
        return out

    def _apply_outputs(self, i: int) -> None:
        v = self._signal_values(i, self.plans[i].outputs)
        st = self.stand
        if "valve_opening" in v or "valve_enable" in v:
            enable = bool(v.get("valve_enable", self.valve_enable_cmd))
            opening = v.get("valve_opening", self.valve_opening_cmd)
            self.valve_enable_cmd = enable
            self.valve_opening_cmd = opening if enable else 0.0
            st.set_valve(opening, enable)
        if {"bleed_energised", "exciter_enable", "supply_isolation_open"} & v.keys():
            st.set_io(
                bool(v.get("bleed_energised", not st.inputs.bleed_open)),
                bool(v.get("exciter_enable", False)),
                supply_isolation_open=bool(v.get("supply_isolation_open", False)),
            )
        if "beacon" in v:
            self.beacon_on = bool(v["beacon"])

    def _sample(self) -> None:
        st = self.stand
        volts, p_spring, p_supply = st.sensed()
        p_gauge = st.state.pressure_abs_pa - st.params.atmospheric_pressure_abs_pa
        self.valve_stuck_flag = self._stuck.update(
            self.valve_opening_cmd, st.state.valve_position, round(st.t_s * 1e9)
        )
        signals: dict[str, float] = {
            "height_v": volts,
            "pot_supply_v": self.pot_supply_v,
            "spring_pressure_gauge_pa": p_spring,
            "supply_pressure_gauge_pa": p_supply,
            "valve_position": min(max(st.state.valve_position, 0.0), 1.0),
            "bleed_closed": float(not st.inputs.bleed_open),
            "supply_isolation_open": float(st.inputs.supply_isolation_open),
            "estop_ok": float(self.estop_ok),
            "zone_clear": float(self.zone_clear),
            "relief_open": float(p_gauge > st.params.relief_setpoint_gauge_pa),
            "pressure_switch_high": float(st.pressure_switch_high()),
            "exciter_on": float(st.exciter_enabled),
            "valve_stuck": float(self.valve_stuck_flag),
            "valve_no_supply": float(
                no_instrument_air(st.state.supply_pressure_gauge_pa, INSTRUMENT_AIR_MIN_GAUGE_PA)
            ),
            "valve_overtemp": float(self.valve_overtemp),
        }
        self._signals = signals
        for i, p in enumerate(self.plans):
            if self._silent[i]:
                continue
            dev = self.devices[i]
            for s in p.inputs:
                value = signals[s.name]
                key = (s.index, s.subindex)
                if s.analog:
                    dev.values[key] = _raw_clamped(dev, s, value)
                else:
                    bit = 1 << s.bit
                    on = (value > 0.5) != s.invert
                    dev.values[key] = (dev.values.get(key, 0) | bit) if on else (
                        dev.values.get(key, 0) & ~bit)  # fmt: skip

    def _faults_now(self) -> set[str]:
        st = self.stand
        pot_ok, spring_ok, supply_ok = st.sensor_flags()
        out = set()
        sig = self._signals
        if not pot_ok or pot_at_rail(pot_counts(sig["height_v"])):  # the module's rail test
            out.add("height_sensor")
        if not spring_ok:
            out.add("spring_pressure_sensor")
        if not supply_ok:
            out.add("supply_pressure_sensor")
        if (
            abs(self.pot_supply_v - _POT_SUPPLY_NOMINAL_V)
            > _POT_SUPPLY_TOLERANCE * _POT_SUPPLY_NOMINAL_V
        ):
            out.add("pot_supply")
        if self.adc_fault:
            out.add("adc")
        for name in ("valve_stuck", "valve_no_supply", "valve_overtemp"):
            if sig[name] > 0.5:
                out.add(name)
        return out

    def _report_faults(self, i: int) -> None:
        codes = self._fault_codes[i]
        if not codes:
            return
        want = {codes[f] for f in self._faults_now() if f in codes}
        have = self._active_emcy[i]
        dev = self.devices[i]
        if want - have and not have - want:
            for code in sorted(want - have):
                dev.emcy(code)
        elif have - want:  # something cleared: error reset, then what is still active
            dev.emcy(0x0000, 0x00 if not want else 0x01)
            for code in sorted(want):
                dev.emcy(code)
        self._active_emcy[i] = want

    # ---- real time

    def run_realtime(
        self,
        stop_event: threading.Event,
        clock: Callable[[], int] = time.monotonic_ns,
        *,
        sleep: Callable[[float], None] = time.sleep,
        on_period: Callable[[int], None] | None = None,
    ) -> RealtimeStats:
        """As :meth:`sim_plant.ecus.SimulatedEcus.run_realtime`."""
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
            if after >= deadline + period:
                missed = (after - deadline) // period
                deadline += missed * period
                stats.skipped_periods += missed
                stats.overruns += 1
            stats.elapsed_ns = after - start
            remaining = deadline - after
            if remaining > 0 and not stop_event.is_set():
                sleep(remaining / 1e9)
        stats.elapsed_ns = clock() - start
        return stats

    def counters(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            p.name: dict(self.devices[i].counters.as_dict(), nmt=self.devices[i].nmt,
                         comm_error=self.devices[i].comm_error,
                         comm_error_code=self.devices[i].comm_error_code,
                         last_rpdo_ns=self.devices[i].last_rpdo_ns,
                         comm_error_ns=self.devices[i].comm_error_ns)
            for i, p in enumerate(self.plans)
        }  # fmt: skip
        out["recv_errors"] = self.recv_errors
        out["realtime"] = self.realtime.as_dict()
        return out

    def output_values(self) -> dict[str, float]:
        """Every output signal as the devices hold it now (error values included)."""
        out: dict[str, float] = {}
        for i, p in enumerate(self.plans):
            out.update(self._signal_values(i, p.outputs))
        return out


def _raw_clamped(dev: CanopenDevice, s: CanopenSignalConfig, value: float) -> int:
    """The raw value a module reports for ``value``: nearest count, clamped to its data type
    (not to the configured range: a reading beyond the scaling stays visible as such)."""
    span = s.value_max - s.value_min
    if math.isnan(value):
        raw = s.raw_min
    else:
        raw = round(s.raw_min + (value - s.value_min) * (s.raw_max - s.raw_min) / span)
    var = dev._vars[(s.index, s.subindex)]
    bits = len(var)
    if var.data_type in canopen.objectdictionary.SIGNED_TYPES:
        lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    else:
        lo, hi = 0, (1 << bits) - 1
    return int(min(max(raw, lo), hi))


def _eds_of(cfg: StandConfig, name: str) -> str:
    co = cfg.can.canopen
    assert co is not None
    for n in co.nodes:
        if n.name == name:
            return n.eds
    raise KeyError(name)
