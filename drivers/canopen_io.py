"""The CANopen I/O port: catalogue CiA 401/404 modules behind :class:`~airspring_rt.io.IoPort`.

:class:`CanopenIo` is built from the stand config's node table (``can.canopen.nodes``,
``docs/CAN.md`` "CANopen"): every node names its id, its EDS file, which object (and bit)
carries which signal and the scaling of each analogue one. Nothing here knows a node by name:
the three node flags of :class:`~airspring_rt.io.Measurements` are derived from what a node
carries (``adc_node_ok``: every node carrying the height or a pressure; ``valve_node_ok``: the
valve's position, opening or enable; ``io_node_ok``: the discrete I/O).

The object dictionaries come from the EDS files through the ``canopen`` library
(:func:`canopen.import_od`), which also encodes and decodes every SDO value and names EMCY
codes. The bus traffic itself is driven here, in the caller's thread: no
:class:`can.Notifier`, no library thread; :meth:`CanopenIo.read` drains the bus with
``recv(timeout=0)`` (bounded per call) and :meth:`CanopenIo.write` sends.

Roles of the controller
    * NMT master: at start it resets the communication of every node (NMT 0x82), configures
      each node that reports boot-up, checks the configuration by reading it back and only then
      starts it (NMT 0x01) — and only while the commands it would receive are at their error
      values (all off), so a restart never brings an output on by itself.
    * SYNC producer: one SYNC (COB-ID 0x080, no data) per :meth:`write`, after the RPDOs, so
      the devices apply the RPDOs (transmission type 1, synchronous) and sample their inputs
      for the TPDOs (transmission type 1: every SYNC) on the loop's grid.
    * Heartbeat producer (0x700 + ``controller_node_id``, state operational) every
      ``heartbeat_period`` on a grid started by the first write; heartbeat consumer of every
      node (its ``heartbeat_timeout``).

Configuration written and read back at boot (:class:`NodePlan.settings`): 0x1017 producer
heartbeat time, 0x1016:1 consumer heartbeat time of the controller, 0x1029:1 error behaviour,
each PDO's COB-ID (disabled while its mapping is written), transmission type, RPDO deadline
(event timer, sub-index 5) and mapping, and the CiA 401 error mode / error value of every
output object (0x6206/0x6207 for 8-bit digital outputs, 0x6443/0x6444 for analogue ones). A
read-back that differs, an SDO abort or no answer is a named pre-arm failure
(:meth:`CanopenIo.prearm_failures`) naming node, object, written and read values; such a node
is not started, so its node flag stays false.

Measurements
    Values are the newest TPDO of each signal, scaled as configured; ages are in controller
    time (the ``now_ns`` of the read that drained the frame). A node is ok while its heartbeat
    is younger than its ``heartbeat_timeout`` and says operational, every TPDO of it is younger
    than its ``pdo_timeout``, its configuration was verified and no EMCY of it is active that
    means ``outputs_at_error_value`` or ``node`` (an EMCY code the table does not name counts
    as ``node``: fail closed). The other EMCY faults clear the validity of what they name
    (``height_sensor`` -> ``height_valid``, ...) or set a ``valve_faults`` bit. An analogue raw
    value outside its configured raw range (a 4–20 mA loop below 4 mA: open wire) also clears
    its validity. An EMCY with code 0x0000 (error reset) clears the node's active list.
    Before anything is received every value is the fail-safe default of
    :meth:`Measurements.never`.
"""

from __future__ import annotations

import collections
import functools
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import can
import canopen

from airspring_rt.config import (
    CANOPEN_DIGITAL_INPUTS,
    CanopenConfig,
    CanopenNodeConfig,
    CanopenSignalConfig,
    StandConfig,
)
from airspring_rt.io import (
    AGE_NEVER_NS,
    VALVE_FAULT_NO_SUPPLY,
    VALVE_FAULT_OVERTEMP,
    VALVE_FAULT_STUCK,
    VALVE_FAULT_WATCHDOG,
    Measurements,
    Outputs,
)
from drivers.can_io import DEFAULT_MAX_FRAMES_PER_READ, BusHealth, clamp_opening

__all__ = [
    "COMMUNICATION_ERROR_CODES",
    "EMCY_HEARTBEAT",
    "EMCY_PDO_LENGTH",
    "EMCY_RPDO_TIMEOUT",
    "NMT_STATES",
    "CanopenIo",
    "CanopenPlanError",
    "NodePlan",
    "Pdo",
    "build_node_plans",
    "load_od",
]

NMT_BOOT: Final = 0x00
NMT_STOPPED: Final = 0x04
NMT_OPERATIONAL: Final = 0x05
NMT_PRE_OPERATIONAL: Final = 0x7F
NMT_STATES: Final = {
    NMT_BOOT: "boot-up",
    NMT_STOPPED: "stopped",
    NMT_OPERATIONAL: "operational",
    NMT_PRE_OPERATIONAL: "pre-operational",
}
NMT_CMD_START: Final = 0x01
NMT_CMD_STOP: Final = 0x02
NMT_CMD_PRE_OPERATIONAL: Final = 0x80
NMT_CMD_RESET_NODE: Final = 0x81
NMT_CMD_RESET_COMMUNICATION: Final = 0x82
COB_NMT: Final = 0x000
COB_SYNC: Final = 0x080
COB_EMCY: Final = 0x080
COB_SDO_TX: Final = 0x580  # server -> client
COB_SDO_RX: Final = 0x600  # client -> server
COB_HEARTBEAT: Final = 0x700
PDO_DISABLED: Final = 0x8000_0000

EMCY_HEARTBEAT: Final = 0x8130
"""Life guard / heartbeat error: the device lost the controller and applied its error values."""
EMCY_PDO_LENGTH: Final = 0x8210
"""PDO not processed due to length error."""
EMCY_RPDO_TIMEOUT: Final = 0x8250
"""RPDO timeout (its deadline, the event timer of 0x1400+n:5, expired)."""
COMMUNICATION_ERROR_CODES: Final = frozenset({EMCY_HEARTBEAT, EMCY_RPDO_TIMEOUT})
"""EMCY codes that mean "my outputs are at their error values", whatever the table says."""

COMMUNICATION_ERROR: Final = {"pre_operational": 0, "no_change": 1, "stopped": 2}
"""0x1029:1 values (CiA 301)."""

# CiA 401 error mode / error value objects of each output object kind.
_ERROR_OBJECTS: Final = {
    0x6200: (0x6206, 0x6207),  # digital outputs, 8 bit
    0x6300: (0x6306, 0x6307),  # digital outputs, 16 bit
    0x6411: (0x6443, 0x6444),  # analogue outputs, 16 bit
    0x6412: (0x6443, 0x6444),  # analogue outputs, 32 bit
}
_MAX_PDOS: Final = 4
_SDO_RETRIES: Final = 3
_ABORT_TEXT: Final = {
    0x05040001: "command specifier not valid",
    0x06010001: "write-only object",
    0x06010002: "read-only object",
    0x06020000: "object does not exist",
    0x06040041: "object cannot be mapped",
    0x06040042: "mapping exceeds the PDO length",
    0x06070010: "data type length mismatch",
    0x06090011: "sub-index does not exist",
    0x06090030: "value out of range",
    0x08000000: "general error",
    0x08000022: "not in this NMT state",
}

# Which node flag a signal feeds (derived from what a node carries, never from its name).
_ADC_SIGNALS: Final = frozenset({"height_v", "pot_supply_v", "spring_pressure_gauge_pa",
                                 "supply_pressure_gauge_pa"})  # fmt: skip
_VALVE_SIGNALS: Final = frozenset({"valve_position", "valve_opening", "valve_enable",
                                   "valve_stuck", "valve_no_supply", "valve_overtemp"})  # fmt: skip
_IO_SIGNALS: Final = frozenset(CANOPEN_DIGITAL_INPUTS) - _VALVE_SIGNALS | {
    "bleed_energised", "exciter_enable", "beacon", "supply_isolation_open"}  # fmt: skip
_NO_FAULTS: Final[frozenset[str]] = frozenset()
_SAFE: Final = Outputs.safe()
_SAFE_VALUES: Final = {
    "valve_opening": _SAFE.valve_opening,
    "valve_enable": float(_SAFE.valve_enable),
    "bleed_energised": float(_SAFE.bleed_energised),
    "exciter_enable": float(_SAFE.exciter_enable),
    "beacon": float(_SAFE.beacon),
    "supply_isolation_open": float(_SAFE.supply_isolation_open),
}
"""What "energises nothing" means per command: a node is (re)started only while all of its
commands are at these values."""
_ACCESS_INPUT: Final = frozenset({"ro", "rwr", "const"})
_ACCESS_OUTPUT: Final = frozenset({"rw", "rww", "wo"})


class CanopenPlanError(ValueError):
    """A node table that cannot work: ``key`` is the dotted config key at fault."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key}: {problem}")
        self.key = key
        self.problem = problem


# --------------------------------------------------------------------------- the node plans


@dataclass(frozen=True, slots=True)
class MappedObject:
    index: int
    subindex: int
    bits: int
    signed: bool

    @property
    def mapping(self) -> int:
        """The 32-bit PDO mapping entry (index, sub-index, length in bits)."""
        return (self.index << 16) | (self.subindex << 8) | self.bits


@dataclass(frozen=True, slots=True)
class Pdo:
    number: int  # 1-based
    cob_id: int
    objects: tuple[MappedObject, ...]
    fmt: str  # struct format of the payload ('<' plus one code per object)

    @property
    def length(self) -> int:
        return sum(o.bits for o in self.objects) // 8


@dataclass(frozen=True, slots=True)
class Setting:
    """One value written by SDO at boot and read back."""

    index: int
    subindex: int
    value: int
    what: str

    @property
    def where(self) -> str:
        return f"0x{self.index:04X}:{self.subindex}"


@dataclass(frozen=True, slots=True)
class NodePlan:
    """Everything the port does with one node, built from its table entry and its EDS."""

    name: str
    node_id: int
    key: str  # can.canopen.nodes.<name>
    od: Any  # canopen.ObjectDictionary
    tpdos: tuple[Pdo, ...]
    rpdos: tuple[Pdo, ...]
    inputs: tuple[CanopenSignalConfig, ...]
    outputs: tuple[CanopenSignalConfig, ...]
    emcy: dict[int, str]
    settings: tuple[Setting, ...]
    heartbeat_timeout_ns: int
    pdo_timeout_ns: int
    groups: frozenset[str]  # "adc", "valve", "io"
    error_outputs: tuple[tuple[str, float], ...]  # (signal, error value) per output


@functools.lru_cache(maxsize=64)
def _load_od(path: str, mtime_ns: int, node_id: int) -> Any:
    del mtime_ns  # part of the key: an edited EDS is read again
    return canopen.import_od(path, node_id)


def load_od(path: str, node_id: int) -> Any:
    """The object dictionary of an EDS file for ``node_id`` (``canopen.import_od``), read once
    per file version. Nobody may modify it: devices keep their values elsewhere."""
    return _load_od(path, Path(path).stat().st_mtime_ns, node_id)


def _var(od: Any, index: int, sub: int) -> Any:
    """The OD variable at index:sub, or None. Looks the sub-index up by number only (the
    library's array lookup would invent sub-indices the EDS does not list)."""
    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, canopen.objectdictionary.ODVariable):
        return obj if sub == 0 else None
    subs = getattr(obj, "subindices", {})
    return subs.get(sub)


def _bits(var: Any) -> int:
    return len(var)


def _signed(var: Any) -> bool:
    return var.data_type in canopen.objectdictionary.SIGNED_TYPES


_FMT: Final = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h",
               (32, False): "I", (32, True): "i"}  # fmt: skip


def _allocate(
    objs: list[MappedObject], key: str, kind: str, base: int, node_id: int, available: int
) -> tuple[Pdo, ...]:
    pdos: list[Pdo] = []
    cur: list[MappedObject] = []
    for o in objs:
        if sum(x.bits for x in cur) + o.bits > 64:
            pdos.append(_pdo(len(pdos) + 1, base, node_id, cur))
            cur = []
        cur.append(o)
    if cur:
        pdos.append(_pdo(len(pdos) + 1, base, node_id, cur))
    if len(pdos) > min(available, _MAX_PDOS):
        raise CanopenPlanError(
            key, f"needs {len(pdos)} {kind}s of 8 bytes but the EDS offers {available}"
        )
    return tuple(pdos)


def _pdo(number: int, base: int, node_id: int, objs: list[MappedObject]) -> Pdo:
    fmt = "<" + "".join(_FMT[(o.bits, o.signed)] for o in objs)
    return Pdo(number, base + 0x100 * (number - 1) + node_id, tuple(objs), fmt)


def _node_plan(node: CanopenNodeConfig, co: CanopenConfig, key: str) -> NodePlan:
    eds = Path(node.eds)
    if not eds.is_file():
        raise CanopenPlanError(f"{key}.eds", f"EDS file not found: {eds}")
    try:
        od = load_od(str(eds), node.node_id)
    except Exception as exc:
        raise CanopenPlanError(f"{key}.eds", f"EDS file {eds} does not load: {exc}") from exc

    def obj_of(sig: CanopenSignalConfig, sub_key: str, output: bool) -> MappedObject:
        var = _var(od, sig.index, sig.subindex)
        where = f"0x{sig.index:04X}:{sig.subindex}"
        if var is None:
            raise CanopenPlanError(f"{sub_key}.object", f"{eds.name} has no object {where}")
        bits = _bits(var)
        if bits not in (8, 16, 32):
            raise CanopenPlanError(
                f"{sub_key}.object", f"{where} is {bits} bits; only 8, 16 and 32 can be mapped"
            )
        if sig.bit >= bits:
            raise CanopenPlanError(
                f"{sub_key}.bit", f"bit {sig.bit} is beyond {where}, which has {bits} bits"
            )
        access = var.access_type
        if output and access not in _ACCESS_OUTPUT:
            raise CanopenPlanError(
                f"{sub_key}.object", f"{where} is not writable ({access}): not an output object"
            )
        if not output and access not in _ACCESS_INPUT:
            raise CanopenPlanError(
                f"{sub_key}.object",
                f"{where} is an output object ({access}); an input must be read from an input",
            )
        if not var.pdo_mappable:
            raise CanopenPlanError(f"{sub_key}.object", f"{where} cannot be mapped to a PDO")
        if sig.analog:
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if _signed(var) else (
                0, (1 << bits) - 1)  # fmt: skip
            for raw, k in ((sig.raw_min, "raw_min"), (sig.raw_max, "raw_max")):
                if not lo <= raw <= hi:
                    raise CanopenPlanError(
                        f"{sub_key}.{k}", f"{raw} does not fit {where} ({lo} .. {hi})"
                    )
        return MappedObject(sig.index, sig.subindex, bits, _signed(var))

    def objects(
        sigs: tuple[CanopenSignalConfig, ...], sub: str, output: bool
    ) -> list[MappedObject]:
        seen: dict[tuple[int, int], MappedObject] = {}
        for sig in sigs:
            mo = obj_of(sig, f"{key}.{sub}.{sig.name}", output)
            seen.setdefault((mo.index, mo.subindex), mo)
        return list(seen.values())

    def count(base: int) -> int:
        return sum(1 for k in range(_MAX_PDOS) if base + k in od)

    tpdos = _allocate(objects(node.inputs, "inputs", False), f"{key}.inputs", "TPDO",
                      0x180, node.node_id, count(0x1800))  # fmt: skip
    rpdos = _allocate(objects(node.outputs, "outputs", True), f"{key}.outputs", "RPDO",
                      0x200, node.node_id, count(0x1400))  # fmt: skip

    settings: list[Setting] = []

    def need(index: int, sub: int, what: str, sub_key: str) -> None:
        if _var(od, index, sub) is None:
            raise CanopenPlanError(
                sub_key, f"{eds.name} has no object 0x{index:04X}:{sub} ({what})"
            )

    def put(index: int, sub: int, value: int, what: str, sub_key: str) -> None:
        need(index, sub, what, sub_key)
        settings.append(Setting(index, sub, value, what))

    hb_ms = round(node.heartbeat_period_s * 1000)
    consumer_ms = round(co.consumer_time_s * 1000)
    deadline_ms = round(node.rpdo_deadline_s * 1000)
    put(0x1017, 0, hb_ms, "producer heartbeat time", f"{key}.heartbeat_period")
    put(0x1016, 1, (co.controller_node_id << 16) | consumer_ms, "consumer heartbeat time",
        "can.canopen.consumer_time")  # fmt: skip
    put(0x1029, 1, COMMUNICATION_ERROR[co.communication_error], "error behaviour",
        "can.canopen.communication_error")  # fmt: skip
    for comm, mapping, pdos, kind in ((0x1800, 0x1A00, tpdos, "TPDO"),
                                      (0x1400, 0x1600, rpdos, "RPDO")):  # fmt: skip
        for k in range(count(comm)):
            sub_key = f"{key}.{'inputs' if kind == 'TPDO' else 'outputs'}"
            if k >= len(pdos):  # unused: switched off
                cob = _default_cob(od, comm + k)
                put(comm + k, 1, cob | PDO_DISABLED, f"{kind}{k + 1} COB-ID (unused)", sub_key)
                continue
            pdo = pdos[k]
            put(comm + k, 1, pdo.cob_id | PDO_DISABLED, f"{kind}{k + 1} COB-ID (disabled)",
                sub_key)  # fmt: skip
            put(comm + k, 2, 1, f"{kind}{k + 1} transmission type", sub_key)
            if kind == "RPDO" and deadline_ms > 0:
                put(comm + k, 5, deadline_ms, f"{kind}{k + 1} deadline", f"{key}.rpdo_deadline")
            put(mapping + k, 0, 0, f"{kind}{k + 1} mapping (cleared)", sub_key)
            for i, mo in enumerate(pdo.objects, 1):
                put(mapping + k, i, mo.mapping, f"{kind}{k + 1} mapping entry {i}", sub_key)
            put(mapping + k, 0, len(pdo.objects), f"{kind}{k + 1} mapping count", sub_key)
            put(comm + k, 1, pdo.cob_id, f"{kind}{k + 1} COB-ID", sub_key)

    # Error mode and value of every output object (CiA 401): what a device does on its own.
    error_outputs: list[tuple[str, float]] = []
    by_object: dict[tuple[int, int], list[CanopenSignalConfig]] = collections.defaultdict(list)
    for sig in node.outputs:
        by_object[(sig.index, sig.subindex)].append(sig)
        error_outputs.append((sig.name, sig.error_value_si))
    for (index, sub), sigs in by_object.items():
        sub_key = f"{key}.outputs.{sigs[0].name}.error_value"
        objs = _ERROR_OBJECTS.get(index)
        if objs is None:
            raise CanopenPlanError(
                f"{key}.outputs.{sigs[0].name}.object",
                f"0x{index:04X} has no CiA 401 error mode/value object; use 0x6200, 0x6300, "
                "0x6411 or 0x6412",
            )
        mode_idx, value_idx = objs
        if sigs[0].analog:
            sig = sigs[0]
            put(mode_idx, sub, 1, f"error mode of 0x{index:04X}:{sub}", sub_key)
            put(value_idx, sub, _raw_of(sig, sig.error_value_si),
                f"error value of 0x{index:04X}:{sub}", sub_key)  # fmt: skip
        else:
            mask = 0
            value = 0
            for sig in sigs:
                mask |= 1 << sig.bit
                if (sig.error_value_si != 0.0) != sig.invert:
                    value |= 1 << sig.bit
            put(mode_idx, sub, mask, f"error mode of 0x{index:04X}:{sub}", sub_key)
            put(value_idx, sub, value, f"error value of 0x{index:04X}:{sub}", sub_key)
    for s in settings:
        var = _var(od, s.index, s.subindex)
        try:
            var.encode_raw(s.value)
        except Exception as exc:
            raise CanopenPlanError(
                key, f"{s.where} ({s.what}) cannot hold {s.value}: {exc}"
            ) from exc

    groups = set()
    carried = {s.name for s in node.inputs} | {s.name for s in node.outputs}
    if carried & _ADC_SIGNALS:
        groups.add("adc")
    if carried & _VALVE_SIGNALS:
        groups.add("valve")
    if carried & _IO_SIGNALS:
        groups.add("io")
    return NodePlan(
        name=node.name,
        node_id=node.node_id,
        key=key,
        od=od,
        tpdos=tpdos,
        rpdos=rpdos,
        inputs=node.inputs,
        outputs=node.outputs,
        emcy={e.code: e.fault for e in node.emcy},
        settings=tuple(settings),
        heartbeat_timeout_ns=round(node.heartbeat_timeout_s * 1e9),
        pdo_timeout_ns=round(node.pdo_timeout_s * 1e9),
        groups=frozenset(groups),
        error_outputs=tuple(error_outputs),
    )


def _default_cob(od: Any, comm_index: int) -> int:
    var = _var(od, comm_index, 1)
    return int(var.default or 0) & 0x7FF if var is not None else 0


def _raw_of(sig: CanopenSignalConfig, value: float) -> int:
    """The raw value of an analogue signal's ``value`` (SI), rounded, clamped to the range."""
    span = sig.value_max - sig.value_min
    raw = sig.raw_min + (value - sig.value_min) * (sig.raw_max - sig.raw_min) / span
    lo, hi = sorted((sig.raw_min, sig.raw_max))
    if math.isnan(raw):
        return lo
    return int(min(max(round(raw), lo), hi))


def value_of(sig: CanopenSignalConfig, raw: int) -> float:
    """The SI value of an analogue signal's raw value (linear, not clamped)."""
    return sig.value_min + (raw - sig.raw_min) * (sig.value_max - sig.value_min) / (
        sig.raw_max - sig.raw_min
    )


def raw_of(sig: CanopenSignalConfig, value: float) -> int:
    return _raw_of(sig, value)


def build_node_plans(cfg: StandConfig) -> tuple[NodePlan, ...]:
    """The plans of every node of ``cfg.can.canopen``. Raises :class:`CanopenPlanError`
    naming the config key for what only the EDS files can say."""
    co = cfg.can.canopen
    if co is None:
        raise CanopenPlanError("can.canopen", "protocol canopen needs a node table")
    return tuple(_node_plan(n, co, f"can.canopen.nodes.{n.name}") for n in co.nodes)


# --------------------------------------------------------------------------- SDO client


@dataclass(slots=True)
class _SdoStep:
    setting: Setting
    write: bool  # False: read back and compare


@dataclass(slots=True)
class _Node:
    plan: NodePlan
    hb_t_ns: int | None = None
    nmt: int | None = None
    phase: str = "waiting"  # waiting | configuring | failed | starting | operational
    verified: bool = False
    failure: str = ""
    steps: collections.deque[_SdoStep] = field(default_factory=collections.deque)
    pending: _SdoStep | None = None
    pending_sent_ns: int = 0
    retries: int = 0
    tpdo_t: list[int | None] = field(default_factory=list)
    tpdo_raw: list[tuple[int, ...] | None] = field(default_factory=list)
    emcy_active: set[int] = field(default_factory=set)
    emcy_count: int = 0
    rx_errors: int = 0
    configurations: int = 0
    start_sent_ns: int | None = None
    safe_commands: bool = True


class CanopenIo:
    """:class:`~airspring_rt.io.IoPort` over CANopen. One thread calls :meth:`read` and
    :meth:`write` (and :meth:`service` while booting); no other thread touches the bus."""

    def __init__(
        self,
        bus: can.BusABC,
        cfg: StandConfig,
        *,
        plans: tuple[NodePlan, ...] | None = None,
        bus_factory: Callable[[], can.BusABC] | None = None,
        max_frames_per_read: int = DEFAULT_MAX_FRAMES_PER_READ,
        reconnect_backoff_ns: int = 500_000_000,
        own_echo: bool | None = None,
    ) -> None:
        if max_frames_per_read < 1:
            raise ValueError("max_frames_per_read must be at least 1")
        co = cfg.can.canopen
        if co is None:
            raise ValueError(f"{cfg.source}: can.canopen is missing (protocol canopen)")
        self._co = co
        self._health = BusHealth(
            bus, bus_factory=bus_factory, backoff_ns=reconnect_backoff_ns, own_echo=own_echo
        )
        self._max_frames = max_frames_per_read
        self._plans = plans if plans is not None else build_node_plans(cfg)
        self._nodes = [_Node(p) for p in self._plans]
        for n in self._nodes:
            n.tpdo_t = [None] * len(n.plan.tpdos)
            n.tpdo_raw = [None] * len(n.plan.tpdos)
        self._hb_period_ns = round(co.heartbeat_period_s * 1e9)
        self._sdo_timeout_ns = round(co.sdo_timeout_s * 1e9)
        self._ctrl_id = co.controller_node_id
        self._next_hb_ns: int | None = None
        self._reset_sent = False
        # receive dispatch: cob id -> (kind, node, tpdo number)
        self._rx: dict[int, tuple[str, _Node, int]] = {}
        for n in self._nodes:
            nid = n.plan.node_id
            self._rx[COB_HEARTBEAT + nid] = ("hb", n, 0)
            self._rx[COB_EMCY + nid] = ("emcy", n, 0)
            self._rx[COB_SDO_TX + nid] = ("sdo", n, 0)
            for k, pdo in enumerate(n.plan.tpdos):
                self._rx[pdo.cob_id] = ("tpdo", n, k)
        self._own_ids = frozenset(
            [COB_NMT, COB_SYNC, COB_HEARTBEAT + self._ctrl_id]
            + [COB_SDO_RX + n.plan.node_id for n in self._nodes]
            + [p.cob_id for n in self._nodes for p in n.plan.rpdos]
        )
        self._sent: collections.deque[tuple[int, bytes]] = collections.deque(maxlen=64)
        # where each measurement comes from: signal -> (node, tpdo k, position in payload, sig)
        self._src: dict[str, tuple[_Node, int, int, CanopenSignalConfig]] = {}
        for n in self._nodes:
            for sig in n.plan.inputs:
                for k, pdo in enumerate(n.plan.tpdos):
                    for pos, mo in enumerate(pdo.objects):
                        if (mo.index, mo.subindex) == (sig.index, sig.subindex):
                            self._src[sig.name] = (n, k, pos, sig)
        # the decoding of each measurement, precomputed: value = v0 + (raw - lo) * gain
        self._decode: list[
            tuple[str, _Node, int, int, bool, float, float, int, int, int, bool]
        ] = []
        for name, (n, k, pos, sig) in self._src.items():
            if sig.analog:
                lo, hi = sorted((sig.raw_min, sig.raw_max))
                gain = (sig.value_max - sig.value_min) / (sig.raw_max - sig.raw_min)
                v0 = value_of(sig, lo)
                self._decode.append((name, n, k, pos, True, v0, gain, lo, hi, -1, False))
            else:
                self._decode.append((name, n, k, pos, False, 0.0, 0.0, 0, 0, sig.bit, sig.invert))
        # where each command goes: node -> [(pdo, [(position, sig)])]
        self._dst: list[tuple[_Node, Pdo, list[list[CanopenSignalConfig]]]] = []
        for n in self._nodes:
            for pdo in n.plan.rpdos:
                slots: list[list[CanopenSignalConfig]] = [[] for _ in pdo.objects]
                for sig in n.plan.outputs:
                    for pos, mo in enumerate(pdo.objects):
                        if (mo.index, mo.subindex) == (sig.index, sig.subindex):
                            slots[pos].append(sig)
                self._dst.append((n, pdo, slots))
        self._groups = {
            g: tuple(n for n in self._nodes if g in n.plan.groups) for g in ("adc", "valve", "io")
        }
        self._emcy_faults = {
            "height_sensor", "spring_pressure_sensor", "supply_pressure_sensor", "pot_supply",
            "adc", "valve_stuck", "valve_no_supply", "valve_overtemp",
        }  # fmt: skip
        # counters
        self._frames_rx = 0
        self._frames_tx = 0
        self._rejected = 0
        self._foreign = 0
        self._own_id_frames = 0
        self._send_failures = 0
        self._drain_limit_hits = 0
        self._unknown = 0
        self._wrong_length = 0
        self._sdo_aborts = 0
        self._sdo_timeouts = 0
        self._last_outputs = Outputs.safe()
        self._status = ("disarmed", "standby")
        self._now_ns = 0

    # ---- the IoPort

    def read(self, now_ns: int) -> Measurements:
        """Drain the bus (bounded), service NMT and SDO, and report. Never raises."""
        self._now_ns = now_ns
        self._drain(now_ns)
        self._manage(now_ns)
        return self._measurements(now_ns)

    def write(self, outputs: Outputs, now_ns: int) -> None:
        """The RPDOs, then SYNC, then the heartbeat when due, then NMT/SDO. Never raises."""
        h = self._health
        if not h.ok and h.maybe_reconnect(now_ns):
            self._reset_sent = False
        self._last_outputs = outputs
        ok = True
        values = {
            "valve_opening": clamp_opening(outputs.valve_opening),
            "valve_enable": outputs.valve_enable,
            "bleed_energised": outputs.bleed_energised,
            "exciter_enable": outputs.exciter_enable,
            "beacon": outputs.beacon,
            "supply_isolation_open": outputs.supply_isolation_open,
        }
        for n, pdo, slots in self._dst:
            raws = []
            safe = True
            for pos, sigs in enumerate(slots):
                mo = pdo.objects[pos]
                if not sigs:
                    raws.append(0)
                    continue
                if sigs[0].analog:
                    v = float(values[sigs[0].name])
                    raws.append(_raw_of(sigs[0], v))
                    safe &= v == _SAFE_VALUES[sigs[0].name]
                    continue
                word = 0
                for sig in sigs:
                    on = bool(values[sig.name])
                    safe &= on == bool(_SAFE_VALUES[sig.name])
                    if on != sig.invert:
                        word |= 1 << sig.bit
                raws.append(word & ((1 << mo.bits) - 1))
            n.safe_commands = safe
            ok &= self._send(pdo.cob_id, struct.pack(pdo.fmt, *raws))
        ok &= self._send(COB_SYNC, b"")
        nxt = self._next_hb_ns
        if nxt is None or now_ns >= nxt:
            ok &= self._send(COB_HEARTBEAT + self._ctrl_id, bytes([NMT_OPERATIONAL]))
            p = self._hb_period_ns
            self._next_hb_ns = now_ns + p if nxt is None else nxt + ((now_ns - nxt) // p + 1) * p
        ok &= self._manage(now_ns)
        h.after_write(ok, now_ns)

    # ---- start-up and diagnostics

    def set_status(self, state: str, mode: str) -> None:
        """The supervisor state and mode (for :meth:`diagnostics`: a CANopen heartbeat carries
        only the NMT state, so the devices are not told)."""
        self._status = (state, mode)

    def service(self, now_ns: int) -> None:
        """Drain and run the NMT/SDO machine without the process data (start-up)."""
        self._now_ns = now_ns
        self._drain(now_ns)
        self._manage(now_ns)

    @property
    def configured(self) -> bool:
        """Every node configured and verified, its NMT start sent (or refused)."""
        return all(n.phase in ("starting", "operational", "failed") for n in self._nodes)

    def prearm_failures(self) -> tuple[str, ...]:
        """Each node that is not configured, verified, operational and fresh, named with why
        (object and both values for a configuration that differs; ages and limits for a late
        heartbeat or a stale TPDO). As of the last :meth:`read`."""
        now = self._now_ns
        out = []
        for n in self._nodes:
            p = n.plan
            who = f"canopen node {p.name} (id {p.node_id})"
            if n.phase == "failed":
                out.append(f"{who}: {n.failure}")
                continue
            if n.phase != "operational":
                out.append(f"{who}: {n.phase}" + (f" ({n.failure})" if n.failure else ""))
                continue
            why = []
            if n.nmt != NMT_OPERATIONAL:
                why.append(f"reports {NMT_STATES.get(n.nmt or 0, str(n.nmt))}")
            lim = p.heartbeat_timeout_ns
            age = AGE_NEVER_NS if n.hb_t_ns is None else now - n.hb_t_ns
            if age >= lim:
                why.append(f"heartbeat {_ms(age)} old (limit {_ms(lim)})")
            for k, t in enumerate(n.tpdo_t):
                age = AGE_NEVER_NS if t is None else now - t
                if age >= p.pdo_timeout_ns:
                    why.append(
                        f"TPDO{k + 1} (0x{p.tpdos[k].cob_id:03X}) {_ms(age)} old "
                        f"(limit {_ms(p.pdo_timeout_ns)})"
                    )
            for code in sorted(n.emcy_active):
                why.append(f"EMCY 0x{code:04X} {p.emcy.get(code, _emcy_text(code))} active")
            if why:
                out.append(f"{who}: " + "; ".join(why))
        return tuple(out)

    @property
    def bus(self) -> can.BusABC:
        return self._health.bus

    @property
    def plans(self) -> tuple[NodePlan, ...]:
        return self._plans

    def stats(self) -> dict[str, int]:
        h = self._health
        return {
            "frames_rx": self._frames_rx,
            "frames_tx": self._frames_tx,
            "io_errors": self._rejected,
            "unknown_id": self._unknown,
            "wrong_length": self._wrong_length,
            "own_id_frames": self._own_id_frames,
            "foreign_frames": self._foreign,
            "error_frames": h.error_frames,
            "send_failures": self._send_failures,
            "recv_failures": h.recv_failures,
            "bus_failures": h.bus_failures,
            "reconnects": h.reconnects,
            "reconnect_failures": h.reconnect_failures,
            "drain_limit_hits": self._drain_limit_hits,
            "sdo_aborts": self._sdo_aborts,
            "sdo_timeouts": self._sdo_timeouts,
            "emcy": sum(n.emcy_count for n in self._nodes),
            "configurations": sum(n.configurations for n in self._nodes),
        }

    def diagnostics(self, now_ns: int) -> dict[str, Any]:
        out: dict[str, Any] = {"bus_ok": self._health.ok}
        for n in self._nodes:
            name = n.plan.name
            out[f"{name}_phase"] = n.phase
            out[f"{name}_nmt"] = NMT_STATES.get(n.nmt, str(n.nmt)) if n.nmt is not None else None
            out[f"{name}_heartbeat_age_ns"] = (
                AGE_NEVER_NS if n.hb_t_ns is None else now_ns - n.hb_t_ns
            )
            out[f"{name}_emcy_active"] = sorted(
                f"0x{c:04X} {n.plan.emcy.get(c, _emcy_text(c))}" for c in n.emcy_active
            )
        return out

    def node_health(self, now_ns: int) -> dict[str, dict[str, Any]]:
        """Each node's health for ``airspringctl status`` (plain data, not for the loop): NMT
        state from its heartbeat, the heartbeat's age against the consumer time, the
        configuration phase (and why it failed), active EMCY codes and received EMCYs."""
        out: dict[str, dict[str, Any]] = {}
        for n in self._nodes:
            p = n.plan
            age = None if n.hb_t_ns is None else (now_ns - n.hb_t_ns) * 1e-6
            out[p.name] = {
                "node_id": p.node_id,
                "phase": n.phase,
                "nmt": NMT_STATES.get(n.nmt, str(n.nmt)) if n.nmt is not None else None,
                "heartbeat_age_ms": age,
                "heartbeat_timeout_ms": p.heartbeat_timeout_ns * 1e-6,
                "failure": n.failure,
                "emcy_active": sorted(
                    f"0x{c:04X} {p.emcy.get(c, _emcy_text(c))}" for c in n.emcy_active
                ),
                "emcy_count": n.emcy_count,
            }
        return out

    def close(self) -> None:
        self._health.bus.shutdown()

    # ---- internals

    def _send(self, cob_id: int, data: bytes) -> bool:
        msg = can.Message(arbitration_id=cob_id, is_extended_id=False, data=data)
        try:
            self._health.bus.send(msg, 0.0)
        except Exception:
            self._send_failures += 1
            return False
        self._frames_tx += 1
        if self._health.own_echo:
            self._sent.append((cob_id, bytes(data)))
        return True

    def _drain(self, now_ns: int) -> None:
        h = self._health
        if not h.ok and h.maybe_reconnect(now_ns):
            self._reset_sent = False
        bus = h.bus
        rx = self._rx
        own = self._own_ids
        n = 0
        raised = False
        limit = self._max_frames
        while n < limit:
            try:
                msg = bus.recv(0.0)
            except Exception:
                raised = True
                break
            if msg is None:
                break
            n += 1
            if msg.is_error_frame:
                h.error_frame(msg)
                self._rejected += 1
                continue
            if msg.is_remote_frame or msg.is_fd or msg.is_extended_id:
                self._rejected += 1
                continue
            cob = msg.arbitration_id
            entry = rx.get(cob)
            if entry is None:
                if cob in own:
                    key = (cob, bytes(msg.data))
                    if h.own_echo and key in self._sent:
                        self._sent.remove(key)
                        self._own_id_frames += 1
                    else:
                        self._foreign += 1
                else:
                    self._unknown += 1
                    self._rejected += 1
                continue
            kind, node, k = entry
            data = msg.data
            if kind == "tpdo":
                pdo = node.plan.tpdos[k]
                if len(data) != pdo.length:
                    self._wrong_length += 1
                    self._rejected += 1
                    continue
                node.tpdo_raw[k] = struct.unpack(pdo.fmt, data)
                node.tpdo_t[k] = now_ns
            elif kind == "hb":
                if len(data) != 1:
                    self._wrong_length += 1
                    self._rejected += 1
                    continue
                self._heartbeat(node, data[0] & 0x7F, now_ns)
            elif kind == "emcy":
                if len(data) != 8:
                    self._wrong_length += 1
                    self._rejected += 1
                    continue
                code = data[0] | (data[1] << 8)
                node.emcy_count += 1
                if code == 0:
                    node.emcy_active.clear()
                else:
                    node.emcy_active.add(code)
                    if code in (EMCY_PDO_LENGTH, 0x8110):
                        node.rx_errors += 1
            else:
                self._sdo_response(node, bytes(data), now_ns)
        else:
            self._drain_limit_hits += 1
        self._frames_rx += n
        h.after_read(raised, now_ns)

    def _heartbeat(self, node: _Node, state: int, now_ns: int) -> None:
        node.hb_t_ns = now_ns
        node.nmt = state
        if state == NMT_BOOT:  # (re)booted: its configuration is gone
            node.verified = False
            node.emcy_active.clear()
            node.tpdo_t = [None] * len(node.tpdo_t)
            node.tpdo_raw = [None] * len(node.tpdo_raw)
            self._begin_configuration(node, now_ns)

    def _begin_configuration(self, node: _Node, now_ns: int) -> None:
        node.phase = "configuring"
        node.failure = ""
        node.pending = None
        node.retries = 0
        node.configurations += 1
        s = node.plan.settings
        final = {(x.index, x.subindex): x for x in s}  # what each object must hold at the end
        node.steps = collections.deque(
            [_SdoStep(x, True) for x in s] + [_SdoStep(x, False) for x in final.values()]
        )
        del now_ns

    def _manage(self, now_ns: int) -> bool:
        """NMT and SDO, both non-blocking. Returns False if a send failed."""
        ok = True
        if not self._reset_sent:
            ok &= self._send(COB_NMT, bytes([NMT_CMD_RESET_COMMUNICATION, 0]))
            self._reset_sent = ok
        for node in self._nodes:
            hb_fresh = (
                node.hb_t_ns is not None and now_ns - node.hb_t_ns < node.plan.heartbeat_timeout_ns
            )
            if node.phase == "configuring":
                ok &= self._sdo_step(node, now_ns)
                if node.phase == "configuring" and not node.steps and node.pending is None:
                    node.verified = True
                    node.phase = "starting"
            if node.phase == "waiting" and hb_fresh and node.nmt is not None:
                # heard but not from its boot: it may hold anyone's configuration
                if node.nmt != NMT_PRE_OPERATIONAL:
                    ok &= self._send(COB_NMT, bytes([NMT_CMD_PRE_OPERATIONAL, node.plan.node_id]))
                self._begin_configuration(node, now_ns)
            if node.phase == "starting" or (
                node.phase == "operational" and node.nmt != NMT_OPERATIONAL
            ):
                if node.nmt == NMT_OPERATIONAL and hb_fresh:
                    node.phase = "operational"
                elif (
                    hb_fresh
                    and node.safe_commands
                    and (
                        node.start_sent_ns is None
                        or now_ns - node.start_sent_ns >= self._hb_period_ns
                    )
                ):
                    ok &= self._send(COB_NMT, bytes([NMT_CMD_START, node.plan.node_id]))
                    node.start_sent_ns = now_ns
                    node.phase = "starting"
        return ok

    def _sdo_step(self, node: _Node, now_ns: int) -> bool:
        if node.pending is not None:
            if now_ns - node.pending_sent_ns < self._sdo_timeout_ns:
                return True
            self._sdo_timeouts += 1
            node.retries += 1
            if node.retries > _SDO_RETRIES:
                s = node.pending.setting
                node.phase = "waiting"
                node.failure = f"no SDO answer for {s.where} ({s.what})"
                node.pending = None
                return True
            step = node.pending
        elif node.steps:
            step = node.steps.popleft()
            node.retries = 0
        else:
            return True
        s = step.setting
        head = bytes([0, s.index & 0xFF, s.index >> 8, s.subindex])
        if step.write:
            var = _var(node.plan.od, s.index, s.subindex)
            data = var.encode_raw(s.value)
            ccs = 0x23 | ((4 - len(data)) << 2)
            frame = bytes([ccs]) + head[1:] + data + bytes(4 - len(data))
        else:
            frame = bytes([0x40]) + head[1:] + bytes(4)
        node.pending = step
        node.pending_sent_ns = now_ns
        return self._send(COB_SDO_RX + node.plan.node_id, frame)

    def _sdo_response(self, node: _Node, data: bytes, now_ns: int) -> None:
        step = node.pending
        if step is None or len(data) != 8 or node.phase != "configuring":
            self._rejected += 1
            return
        s = step.setting
        index = data[1] | (data[2] << 8)
        if (index, data[3]) != (s.index, s.subindex):
            self._rejected += 1
            return
        node.pending = None
        cs = data[0]
        who = f"{s.where} ({s.what})"
        if cs == 0x80:
            code = int.from_bytes(data[4:8], "little")
            self._sdo_aborts += 1
            self._fail(node, f"{who}: SDO abort 0x{code:08X} {_ABORT_TEXT.get(code, '')}".rstrip())
            return
        if step.write:
            if cs != 0x60:
                self._fail(node, f"{who}: unexpected SDO answer 0x{cs:02X}")
            return
        if cs & 0xE0 != 0x40 or not cs & 0x02:
            self._fail(node, f"{who}: unexpected SDO answer 0x{cs:02X}")
            return
        size = 4 - ((cs >> 2) & 3) if cs & 0x01 else 4
        var = _var(node.plan.od, s.index, s.subindex)
        try:
            got = int(var.decode_raw(data[4 : 4 + size]))
        except Exception:
            self._fail(node, f"{who}: read back {data[4:8].hex()} does not decode")
            return
        if got != s.value:
            self._fail(node, f"{who} written 0x{s.value:X}, read back 0x{got:X}")
        del now_ns

    def _fail(self, node: _Node, why: str) -> None:
        node.phase = "failed"
        node.failure = why
        node.steps.clear()
        node.verified = False

    def _node_ok(self, n: _Node, now_ns: int) -> bool:
        if n.phase != "operational" or n.nmt != NMT_OPERATIONAL:
            return False
        t = n.hb_t_ns
        if t is None or now_ns - t >= n.plan.heartbeat_timeout_ns:
            return False
        lim = n.plan.pdo_timeout_ns
        for tp in n.tpdo_t:
            if tp is None or now_ns - tp >= lim:
                return False
        for code in n.emcy_active:
            fault = n.plan.emcy.get(code, "node")
            if code in COMMUNICATION_ERROR_CODES or fault in ("node", "outputs_at_error_value"):
                return False
        return True

    def _faults(self) -> set[str]:
        out: set[str] = set()
        for n in self._nodes:
            for code in n.emcy_active:
                out.add(
                    "outputs_at_error_value"
                    if code in COMMUNICATION_ERROR_CODES
                    else n.plan.emcy.get(code, "node")
                )
        return out

    def _measurements(self, now_ns: int) -> Measurements:
        # The hot path: each signal decoded once through its precomputed slot, each node's
        # health evaluated once, the EMCY faults only when some are active.
        never = AGE_NEVER_NS
        vals: dict[str, float] = {}
        ages: dict[str, int] = {}
        usable: dict[str, bool] = {}  # fresh and inside its raw range (analogue signals)
        for name, n, k, pos, analog, v0, gain, lo, hi, bit, invert in self._decode:
            t = n.tpdo_t[k]
            raw_t = n.tpdo_raw[k]
            if t is None or raw_t is None:
                ages[name] = never
                continue
            age = now_ns - t
            ages[name] = age
            raw = raw_t[pos]
            if analog:
                vals[name] = v0 + (raw - lo) * gain
                usable[name] = lo <= raw <= hi and age < n.plan.pdo_timeout_ns
            else:
                vals[name] = 1.0 if bool(raw >> bit & 1) != invert else 0.0
        node_ok = {id(n): self._node_ok(n, now_ns) for n in self._nodes}
        groups = self._groups
        adc_ok = bool(groups["adc"]) and all(node_ok[id(n)] for n in groups["adc"])
        valve_ok = bool(groups["valve"]) and all(node_ok[id(n)] for n in groups["valve"])
        io_ok = bool(groups["io"]) and all(node_ok[id(n)] for n in groups["io"])
        faults: frozenset[str] | set[str]
        if any(n.emcy_active for n in self._nodes):
            faults = self._faults()
            watchdog = any(
                "outputs_at_error_value" in self._node_faults(n) for n in groups["valve"]
            )
        else:
            faults = _NO_FAULTS
            watchdog = False
        get = vals.get
        adc_fault = "adc" in faults
        valve_faults = (
            (VALVE_FAULT_STUCK if get("valve_stuck") or "valve_stuck" in faults else 0)
            | (VALVE_FAULT_NO_SUPPLY if get("valve_no_supply") or "valve_no_supply" in faults
               else 0)
            | (VALVE_FAULT_OVERTEMP if get("valve_overtemp") or "valve_overtemp" in faults
               else 0)
            | (VALVE_FAULT_WATCHDOG if watchdog else 0)
        )  # fmt: skip
        return Measurements(
            t_ns=now_ns,
            height_v=get("height_v", 0.0),
            pot_supply_v=get("pot_supply_v", 0.0),
            spring_pressure_gauge_pa=get("spring_pressure_gauge_pa", 0.0),
            supply_pressure_gauge_pa=get("supply_pressure_gauge_pa", 0.0),
            valve_position=get("valve_position", 0.0),
            bleed_closed=bool(get("bleed_closed", 0.0)),
            supply_isolation_open=bool(get("supply_isolation_open", 0.0)),
            estop_ok=bool(get("estop_ok", 0.0)),
            zone_clear=bool(get("zone_clear", 0.0)),
            relief_open=bool(get("relief_open", 1.0)),
            pressure_switch_high=bool(get("pressure_switch_high", 1.0)),
            exciter_on=bool(get("exciter_on", 0.0)),
            height_age_ns=ages.get("height_v", never),
            pressure_age_ns=ages.get("spring_pressure_gauge_pa", never),
            valve_age_ns=ages.get("valve_position", never),
            io_age_ns=ages.get("estop_ok", never),
            height_valid=usable.get("height_v", False)
            and not (adc_fault or "height_sensor" in faults or "pot_supply" in faults),
            pressure_valid=usable.get("spring_pressure_gauge_pa", False)
            and not (adc_fault or "spring_pressure_sensor" in faults),
            supply_pressure_valid=usable.get("supply_pressure_gauge_pa", False)
            and not (adc_fault or "supply_pressure_sensor" in faults),
            valve_faults=valve_faults,
            adc_node_ok=adc_ok,
            valve_node_ok=valve_ok,
            io_node_ok=io_ok,
            bus_ok=self._health.ok,
            nodes_ok=adc_ok and valve_ok and io_ok,
            io_errors=self._rejected,
            foreign_frames=self._foreign,
            alive_anomalies=0,
            node_rx_errors=sum(n.rx_errors for n in self._nodes),
        )

    def _node_faults(self, n: _Node) -> set[str]:
        return {
            "outputs_at_error_value"
            if c in COMMUNICATION_ERROR_CODES
            else n.plan.emcy.get(c, "node")
            for c in n.emcy_active
        }


def _ms(ns: int) -> str:
    return "never received" if ns >= AGE_NEVER_NS else f"{ns / 1e6:.0f} ms"


def _emcy_text(code: int) -> str:
    """The CiA 301 description of an EMCY code (the ``canopen`` library's table)."""
    try:
        return str(canopen.emcy.EmcyError(code, 0, b"", 0).get_desc()) or "unknown"
    except Exception:
        return "unknown"
