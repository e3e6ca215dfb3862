"""Composition of the simulated stand behind CAN: the plant, its three simulated nodes and the
controller's CAN driver on one python-can ``virtual`` channel (``io: can``), so the code that
drives the hardware is the code the closed-loop tests exercise.

Used by the lockstep runner (scenarios with ``io: can``, CI) and by the daemon's embedded
default (real time). A test-only rogue sender (:class:`sim_plant.rogue.RogueSender`) sits on the
same channel with a bus object of its own, idle until a ``rogue_*`` fault is set.
"""

from __future__ import annotations

import dataclasses
import random
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import can

from airspring_rt.config import CanConfig, StandConfig
from drivers.can_codec import FrameCodec
from drivers.can_io import BusFaults, CanIo, FaultableBus, open_bus
from drivers.canopen_io import CanopenIo
from drivers.inprocess_bus import InProcessBus
from sim_plant.canopen_nodes import SimulatedCanopenNodes
from sim_plant.ecus import SimulatedEcus
from sim_plant.rogue import RogueSender
from sim_plant.stand import SimulatedStand


def dbc_path(cfg: StandConfig) -> Path:
    """The frame map named by ``can.dbc`` (the loader made it absolute, relative to the file
    that named it)."""
    return Path(cfg.can.dbc)


def load_codec(cfg: StandConfig) -> FrameCodec:
    return FrameCodec.from_dbc(dbc_path(cfg))


@dataclass
class SimCanRig:
    stand: SimulatedStand
    io: CanIo
    ecus: SimulatedEcus
    bus_faults: BusFaults
    channel: str
    _sim_bus: can.BusABC
    rogue: RogueSender
    _fault_changes: int = field(default=-1)

    def sync_faults(self) -> None:
        """Carry the simulator's controller-side faults onto the controller's bus."""
        f = self.stand.faults
        if f.changes == self._fault_changes:
            return
        self._fault_changes = f.changes
        self.bus_faults.bus_off = f.on("bus_off")
        self.bus_faults.corrupt_rate = f.value("frame_corruption")

    def before_cycle(self, t_ns: int) -> None:
        """The nodes report (after the simulator's controller-side faults are carried over),
        then the rogue sender, if a ``rogue_*`` fault is set."""
        self.sync_faults()
        self.ecus.transmit(t_ns)
        rogue = self.rogue
        if rogue.active or self.stand.faults.active:  # (else its transmit does nothing)
            rogue.transmit(t_ns)

    def after_cycle(self, t_ns: int, state: str, mode: str) -> None:
        """The controller's status goes into its heartbeat; the nodes take the commands."""
        self.io.set_status(state, mode)
        self.ecus.receive(t_ns)

    def close(self) -> None:
        self.io.close()
        self.rogue.close()
        self._sim_bus.shutdown()


def build_sim_can(
    cfg: StandConfig,
    stand: SimulatedStand,
    *,
    channel: str | None = None,
    seed: int = 0,
    transport: Literal["virtual", "inprocess"] = "virtual",
) -> SimCanRig | SimCanopenRig:
    """Both ends on a fresh channel (unique per rig unless ``channel`` is given): python-can's
    ``virtual`` (the daemon's embedded default, the contract tests) or the copy-free
    :class:`drivers.inprocess_bus.InProcessBus` (the lockstep runner: one thread, 2× faster).
    ``can.protocol: canopen`` builds :func:`build_sim_canopen` instead."""
    if cfg.can.protocol == "canopen":
        return build_sim_canopen(cfg, stand, channel=channel, seed=seed, transport=transport)
    codec = load_codec(cfg)
    ch = channel or f"{cfg.can.channel}-{uuid.uuid4().hex[:10]}"
    faults = BusFaults(rng=random.Random(seed))
    virtual = _virtual(cfg)

    def raw_bus() -> can.BusABC:
        if transport == "inprocess":
            return InProcessBus(ch)
        return open_bus(virtual, channel=ch)

    def ctrl_bus() -> can.BusABC:
        return FaultableBus(raw_bus(), faults)

    sim_bus = raw_bus()
    ecus = SimulatedEcus(stand, sim_bus, codec, period_ns=cfg.control.period_ns, seed=seed)
    io = CanIo(ctrl_bus(), codec, cfg, bus_factory=ctrl_bus)
    rogue = RogueSender(stand, codec, bus_factory=raw_bus)
    return SimCanRig(stand, io, ecus, faults, ch, sim_bus, rogue)


def _virtual(cfg: StandConfig) -> CanConfig:
    return dataclasses.replace(cfg.can, interface="virtual")


# --------------------------------------------------------------------------- CANopen

#: Controller time of the boot configuration (before any scenario or warm-up time).
CANOPEN_BOOT_T_NS = -1_000_000_000
_BOOT_ROUNDS = 400


@dataclass
class SimCanopenRig:
    """The CANopen twin of :class:`SimCanRig`: the plant, simulated CiA 401 devices built from
    the node table's EDS files and the controller's :class:`~drivers.canopen_io.CanopenIo` on
    one channel. ``ecus`` is the devices (the name the runner and the tests use for "the
    nodes")."""

    stand: SimulatedStand
    io: CanopenIo
    ecus: SimulatedCanopenNodes
    bus_faults: BusFaults
    channel: str
    _sim_bus: can.BusABC
    _fault_changes: int = field(default=-1)

    def sync_faults(self) -> None:
        f = self.stand.faults
        if f.changes == self._fault_changes:
            return
        self._fault_changes = f.changes
        self.bus_faults.bus_off = f.on("bus_off")
        self.bus_faults.corrupt_rate = f.value("frame_corruption")

    def boot(self, t_ns: int = CANOPEN_BOOT_T_NS) -> int:
        """Run the controller's NMT/SDO start-up against the devices at a frozen ``t_ns`` (the
        plant held still) until every node is configured and started or refused. Returns the
        rounds it took."""
        for k in range(_BOOT_ROUNDS):
            self.io.service(t_ns)
            self.ecus.receive(t_ns)
            self.ecus.transmit(t_ns)
            if self.io.configured:
                self.io.service(t_ns)
                return k + 1
        return _BOOT_ROUNDS

    def before_cycle(self, t_ns: int) -> None:
        self.sync_faults()
        self.ecus.transmit(t_ns)

    def after_cycle(self, t_ns: int, state: str, mode: str) -> None:
        self.io.set_status(state, mode)
        self.ecus.receive(t_ns)

    def close(self) -> None:
        self.io.close()
        self._sim_bus.shutdown()


def build_sim_canopen(
    cfg: StandConfig,
    stand: SimulatedStand,
    *,
    channel: str | None = None,
    seed: int = 0,
    transport: Literal["virtual", "inprocess"] = "virtual",
    boot: bool = True,
) -> SimCanopenRig:
    """The CANopen rig on a fresh channel; ``boot``: configure and start the devices now."""
    ch = channel or f"{cfg.can.channel}-{uuid.uuid4().hex[:10]}"
    faults = BusFaults(rng=random.Random(seed))
    virtual = _virtual(cfg)

    def raw_bus() -> can.BusABC:
        if transport == "inprocess":
            return InProcessBus(ch)
        return open_bus(virtual, channel=ch)

    def ctrl_bus() -> can.BusABC:
        return FaultableBus(raw_bus(), faults)

    sim_bus = raw_bus()
    nodes = SimulatedCanopenNodes(stand, sim_bus, cfg, period_ns=cfg.control.period_ns)
    io = CanopenIo(ctrl_bus(), cfg, plans=nodes.plans, bus_factory=ctrl_bus)
    rig = SimCanopenRig(stand, io, nodes, faults, ch, sim_bus)
    if boot:
        rig.boot()
    return rig
