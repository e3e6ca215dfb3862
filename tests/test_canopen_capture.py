"""A bus capture of a CANopen run, written by python-can's logger, decodes with the EDS files
and the capture alone: the TPDO mappings are read from the capture's own SDO writes, the object
types from the EDS through the ``canopen`` library's object dictionary. Nothing of the
driver's decoding is used; the decoded values must equal what the controller reported."""

from __future__ import annotations

from pathlib import Path

import can
import canopen

from airspring_rt.app.simrig import build_sim_canopen
from airspring_rt.io import Measurements, Outputs
from drivers.inprocess_bus import InProcessBus
from sim_plant.stand import SimulatedStand
from tests.conftest import canopen_cfg

PERIOD_NS = 4_000_000


def _record(path: Path) -> list[Measurements]:
    cfg = canopen_cfg()
    st = SimulatedStand(cfg)
    rig = build_sim_canopen(cfg, st, transport="inprocess", boot=False)
    tap = InProcessBus(rig.channel)  # a third end on the channel: hears every frame
    logger = can.Logger(str(path))
    seen: list[Measurements] = []

    def drain() -> None:
        while (msg := tap.recv(0.0)) is not None:
            logger.on_message_received(msg)

    try:
        for _ in range(400):  # the boot, frozen in time as the rig does it
            rig.io.service(-1_000_000_000)
            rig.ecus.receive(-1_000_000_000)
            rig.ecus.transmit(-1_000_000_000)
            drain()
            if rig.io.configured:
                break
        t = 0
        out = Outputs(valve_opening=0.2, valve_enable=True, bleed_energised=True)
        for _ in range(50):
            rig.before_cycle(t)
            seen.append(rig.io.read(t))
            rig.io.write(out, t)
            rig.after_cycle(t, "disarmed", "standby")
            drain()
            st.advance(PERIOD_NS * 1e-9)
            t += PERIOD_NS
    finally:
        logger.stop()
        tap.shutdown()
        rig.close()
    return seen


def test_a_capture_decodes_with_the_eds_files(tmp_path: Path) -> None:
    path = tmp_path / "run.asc"
    measured = _record(path)
    co = canopen_cfg().can.canopen
    assert co is not None
    ods = {n.node_id: canopen.import_od(n.eds, n.node_id) for n in co.nodes}
    mapping: dict[tuple[int, int], dict[int, int]] = {}  # (node, 0x1A0k) -> {sub: entry}
    cob_of: dict[tuple[int, int], int] = {}  # (node, k) -> TPDO COB-ID
    tpdos: dict[int, bytes] = {}  # COB-ID -> last payload
    states: dict[int, int] = {}
    for msg in can.LogReader(str(path)):
        cob, data = msg.arbitration_id, bytes(msg.data)
        node = cob & 0x7F
        if cob - node == 0x600 and data[0] & 0xE3 == 0x23:  # expedited download request
            index, sub = data[1] | data[2] << 8, data[3]
            value = int.from_bytes(data[4:8], "little")
            if 0x1A00 <= index < 0x1A04:
                mapping.setdefault((node, index), {})[sub] = value
            elif 0x1800 <= index < 0x1804 and sub == 1:
                cob_of[(node, index - 0x1800)] = value
        elif cob - node == 0x700 and len(data) == 1:
            states[node] = data[0]
        elif cob >= 0x180 and cob < 0x580 and (cob - node) % 0x100 == 0x80:
            tpdos[cob] = data
    assert states == {1: 0x05, 2: 0x05, 3: 0x05, 4: 0x05}  # the controller and every node
    decoded: dict[tuple[int, int, int], int] = {}
    for (node, k), cob in cob_of.items():
        if cob & 0x8000_0000:
            continue  # switched off
        entries = mapping[(node, 0x1A00 + k)]
        data = tpdos[cob]
        pos = 0
        for i in range(1, entries[0] + 1):
            index, sub, bits = entries[i] >> 16, (entries[i] >> 8) & 0xFF, entries[i] & 0xFF
            var = ods[node][index][sub]
            decoded[(node, index, sub)] = int(var.decode_raw(data[pos : pos + bits // 8]))
            pos += bits // 8
        assert pos == len(data)
    last = measured[-1]
    # the stand config says which object is which signal and how it scales
    raw_height = decoded[(2, 0x6402, 1)]
    assert abs(raw_height * 100.0 / 16777215 - last.height_v) < 1e-9
    raw_p = decoded[(2, 0x6401, 2)]
    psi = 6894.757293168
    assert abs(raw_p * 300 * psi / 32767 - last.spring_pressure_gauge_pa) < 1e-6
    assert decoded[(4, 0x6000, 1)] & 0x03 == 0x03  # E-stop chain ok, zone clear
    assert last.estop_ok and last.zone_clear and last.nodes_ok
