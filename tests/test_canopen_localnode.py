"""An independent check of the CANopen protocol (G14-6): ``CanopenIo`` boots against the
``canopen`` library's own device side — one ``canopen.LocalNode`` per module, built from the
same EDS file, whose SDO server and NMT slave are the library's, not ours
(``sim_plant/canopen_nodes.py``) — on a python-can ``virtual`` bus in real time.

The port's NMT/SDO client and our simulated devices are written against one reading of
CiA 301; here the other end is someone else's: the expedited SDO frames (size bits, command
specifiers), the NMT commands and the heartbeats must be understood by it, and what the port
wrote must read back through the library's object dictionary as the node table says — the
heartbeat consumer entry 0x1016, 0x1017, 0x1029, the outputs' error modes and values, and the
PDO mappings and transmission types as the library's own PDO reader decodes them.
"""

from __future__ import annotations

import dataclasses
import time
import uuid
from collections.abc import Iterator
from typing import Any

import can
import canopen
import pytest
from canopen.objectdictionary import ODVariable

from drivers.canopen_io import CanopenIo
from tests.conftest import canopen_cfg

NMT_RESET_NODE, NMT_RESET_COMMUNICATION, NMT_PRE_OPERATIONAL = 0x81, 0x82, 0x80


@pytest.fixture
def stand() -> Iterator[tuple[CanopenIo, dict[str, Any]]]:
    cfg = canopen_cfg()
    co = cfg.can.canopen
    assert co is not None
    # The library's devices answer from python-can's virtual-bus thread in this process: a
    # loaded host can delay an answer past the stand's 100 ms SDO timeout, which is the host,
    # not the protocol under test (the timeout itself is tested against our simulated nodes).
    co = dataclasses.replace(co, sdo_timeout_s=2.0)
    cfg = dataclasses.replace(cfg, can=dataclasses.replace(cfg.can, canopen=co))
    channel = f"localnode-{uuid.uuid4().hex[:8]}"
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel)
    nodes: dict[str, Any] = {}
    for n in co.nodes:
        ln = canopen.LocalNode(n.node_id, n.eds)
        net.add_node(ln)
        nodes[n.name] = ln

    def firmware(can_id: int, data: bytearray, timestamp: float) -> None:
        """What a module's firmware does around the library's NMT slave: after a reset, the
        boot-up message, then pre-operational (the library changes state only)."""
        del can_id, timestamp
        for ln in nodes.values():
            if data[1] in (0, ln.id) and data[0] in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
                ln.nmt.send_command(data[0])  # state 0: the library sends the boot-up message
                ln.nmt.send_command(NMT_PRE_OPERATIONAL)  # heartbeat from 0x1017

    net.subscribe(0, firmware)
    for ln in nodes.values():  # power-up
        ln.nmt.send_command(NMT_RESET_COMMUNICATION)
        ln.nmt.send_command(NMT_PRE_OPERATIONAL)
    io = CanopenIo(can.Bus(interface="virtual", channel=channel), cfg)
    try:
        yield io, nodes
    finally:
        io.close()
        net.disconnect()


def _boot(io: CanopenIo, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        io.service(time.monotonic_ns())
        if all(h["phase"] in ("operational", "failed") for h in io.node_health(0).values()):
            return
        time.sleep(0.002)
    raise AssertionError(f"boot not finished after {timeout_s} s: {io.node_health(0)}")


def _od_value(ln: Any, index: int, subindex: int) -> int:
    obj = ln.sdo[index]  # the library's SDO server side, decoded by its object dictionary
    if isinstance(ln.object_dictionary[index], ODVariable):
        return int(obj.raw)
    return int(obj[subindex].raw)


def test_the_port_boots_the_librarys_own_devices_and_reads_back_every_setting(
    stand: tuple[CanopenIo, dict[str, Any]],
) -> None:
    io, nodes = stand
    _boot(io)
    health = io.node_health(time.monotonic_ns())
    for name, h in health.items():
        assert h["phase"] == "operational" and h["nmt"] == "operational", (name, h)
        assert nodes[name].nmt.state == "OPERATIONAL"
    st = io.stats()
    assert st["sdo_aborts"] == 0 and st["sdo_timeouts"] == 0 and st["io_errors"] == 0, st
    assert st["configurations"] == len(nodes)  # each configured once
    for plan in io.plans:
        ln = nodes[plan.name]
        final = {(s.index, s.subindex): s for s in plan.settings}  # the last write wins
        for (index, sub), s in final.items():
            assert _od_value(ln, index, sub) == s.value, (plan.name, s.where, s.what)
        assert _od_value(ln, 0x1016, 1) == (1 << 16) | 300  # consume node 1 for 300 ms
        assert _od_value(ln, 0x1017, 0) == 100
        # the PDO mappings as the library's own PDO reader finds them on the device
        ln.tpdo.read(from_od=False)
        ln.rpdo.read(from_od=False)
        for ours, theirs in ((plan.tpdos, ln.tpdo), (plan.rpdos, ln.rpdo)):
            enabled = [m for m in theirs.map.values() if m.enabled]
            assert [m.cob_id for m in enabled] == [p.cob_id for p in ours], plan.name
            for m, p in zip(enabled, ours, strict=True):
                assert m.trans_type == 1, (plan.name, hex(p.cob_id))  # synchronous, every SYNC
                got = [(v.index, v.subindex, v.length) for v in m.map]
                assert got == [(o.index, o.subindex, o.bits) for o in p.objects], plan.name
    discrete = nodes["discrete"]
    assert _od_value(discrete, 0x6206, 1) == 0x0F  # every output bit takes its error value
    assert _od_value(discrete, 0x6207, 1) == 0x04  # only the beacon is on


def test_an_sdo_abort_from_the_librarys_server_names_the_object_and_the_code(
    stand: tuple[CanopenIo, dict[str, Any]],
) -> None:
    """A module whose firmware refuses to take an error value (the library's SDO server sends
    the abort): the node is not started and the pre-arm failure names object and abort code."""
    io, nodes = stand

    def refuse(index: int, subindex: int, od: Any, data: bytes) -> None:
        del od, data
        if (index, subindex) == (0x6207, 1):
            raise canopen.SdoAbortedError(0x06010002)  # attempt to write a read-only object

    nodes["discrete"].add_write_callback(refuse)
    _boot(io)
    health = io.node_health(time.monotonic_ns())
    assert health["discrete"]["phase"] == "failed", health["discrete"]
    assert nodes["discrete"].nmt.state == "PRE-OPERATIONAL"  # never started
    assert {h["phase"] for n, h in health.items() if n != "discrete"} == {"operational"}
    (why,) = [f for f in io.prearm_failures() if "discrete" in f]
    assert why.startswith("canopen node discrete (id 4): 0x6207:1"), why
    assert "SDO abort 0x06010002" in why, why
