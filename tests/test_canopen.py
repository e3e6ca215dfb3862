"""The CANopen port, its node table and the simulated CiA 401 devices, one behaviour each:
the refusals of the loader (naming file, line and key), a table whose nodes are named
otherwise, the loop thread draining the bus, a device whose configuration differs refused at
arming (object and both values), EMCY codes as named measurement faults, and the devices
taking their error values when the controller dies (RPDO deadline, heartbeat consumer time).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.simrig import SimCanopenRig, build_sim_canopen
from airspring_rt.config import StandConfig
from airspring_rt.cycle import Command, CommandKind, ControlCycle
from airspring_rt.errors import ConfigError
from airspring_rt.io import VALVE_FAULT_STUCK, Outputs
from sim_plant.stand import SimulatedStand
from tests.conftest import ROOT, canopen_cfg

SIM_CANOPEN = ROOT / "config" / "sim-canopen.yaml"
PERIOD_NS = 4_000_000
ENERGISED = Outputs(
    valve_opening=0.3,
    valve_enable=True,
    bleed_energised=True,
    exciter_enable=True,
    beacon=False,
    supply_isolation_open=True,
)


# ----------------------------------------------------------------------------- the node table


def _load_with(tmp_path: Path, text: str) -> StandConfig:
    f = tmp_path / "stand.yaml"
    f.write_text(f"base: {SIM_CANOPEN}\n" + text)
    return load_config(f)


def _refused(tmp_path: Path, text: str, *needles: str) -> str:
    with pytest.raises(ConfigError) as exc:
        _load_with(tmp_path, text)
    msg = str(exc.value)
    for n in needles:
        assert n in msg, msg
    return msg


_NODES = "can:\n  canopen:\n    nodes:\n"


def test_the_shipped_configs_load() -> None:
    for name in ("langley-canopen.yaml", "sim-canopen.yaml"):
        cfg = load_config(ROOT / "config" / name)
        assert cfg.can.protocol == "canopen" and cfg.can.canopen is not None
        assert [n.node_id for n in cfg.can.canopen.nodes] == [2, 3, 4]
    assert load_config(ROOT / "config" / "sim.yaml").can.protocol == "dbc"  # unchanged


def test_two_outputs_on_one_bit_are_refused(tmp_path: Path) -> None:
    # the old failure: error values OR'ed, so a dead controller's "beacon on" lit the exciter
    _refused(
        tmp_path,
        _NODES + "      discrete:\n        outputs:\n          beacon: {bit: 1}\n",
        "stand.yaml",
        "can.canopen.nodes.discrete.outputs",
        "two outputs on one bit",
    )


def test_an_input_read_from_an_output_object_is_refused(tmp_path: Path) -> None:
    _refused(
        tmp_path,
        _NODES + "      discrete:\n        inputs:\n          estop_ok: {object: '0x6200:1'}\n",
        "can.canopen.nodes.discrete.inputs.estop_ok.object",
        "an input read from an output object",
    )


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("      analog_in: {heartbeat_timeout: '100 ms'}\n", "analog_in.heartbeat_timeout"),
        ("      analog_in: {pdo_timeout: '4 ms'}\n", "analog_in.pdo_timeout"),
        ("      positioner: {rpdo_deadline: '2 ms'}\n", "positioner.rpdo_deadline"),
        ("      positioner: {heartbeat_period: '10.5 ms'}\n", "positioner.heartbeat_period"),
    ],
)
def test_contradictory_timings_are_refused(tmp_path: Path, text: str, key: str) -> None:
    _refused(tmp_path, _NODES + text, f"can.canopen.nodes.{key}")


def test_a_consumer_time_shorter_than_our_heartbeat_is_refused(tmp_path: Path) -> None:
    _refused(tmp_path, "can:\n  canopen:\n    consumer_time: '100 ms'\n", "consumer_time")


@pytest.mark.parametrize(
    ("patch", "key"),
    [("{raw_max: 0}", "height_v.raw_max"), ("{max: '0 V'}", "height_v.max")],
)
def test_a_scaling_that_does_not_scale_is_refused(tmp_path: Path, patch: str, key: str) -> None:
    text = _NODES + f"      analog_in:\n        inputs:\n          height_v: {patch}\n"
    _refused(tmp_path, text, f"analog_in.inputs.{key}", "does not scale")


def test_a_scaling_with_the_wrong_unit_is_refused(tmp_path: Path) -> None:
    text = _NODES + "      analog_in:\n        inputs:\n          height_v: {max: '100 psi'}\n"
    _refused(tmp_path, text, "analog_in.inputs.height_v.max")


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        (
            "      analog_in:\n        inputs:\n          height_v: {object: '0x6402:9'}\n",
            ("analog_in.inputs.height_v.object", "airspring-ai.eds has no object 0x6402:9"),
        ),
        (
            "      discrete:\n        inputs:\n          zone_clear: {bit: 8}\n",
            ("discrete.inputs.zone_clear.bit", "beyond 0x6000:1"),
        ),
        ("      discrete: {eds: nowhere.eds}\n", ("discrete.eds", "EDS file not found")),
        (
            "      positioner:\n        outputs:\n          valve_enable: {object: '0x1001:0'}\n",
            ("positioner.outputs.valve_enable.object", "not writable"),
        ),
    ],
)
def test_what_only_the_eds_can_say_is_refused_at_load(
    tmp_path: Path, text: str, needles: tuple[str, ...]
) -> None:
    _refused(tmp_path, _NODES + text, "stand.yaml", *needles)


@pytest.mark.parametrize(
    ("signal", "value"),
    [("exciter_enable", "true"), ("bleed_energised", "true"), ("supply_isolation_open", "on")],
)
def test_an_error_value_that_is_not_fail_safe_is_refused(
    tmp_path: Path, signal: str, value: str
) -> None:
    text = (
        _NODES
        + f"      discrete:\n        outputs:\n          {signal}: {{error_value: {value}}}\n"
    )
    _refused(tmp_path, text, f"discrete.outputs.{signal}.error_value", "not fail-safe")


def test_an_open_valve_on_a_lost_controller_is_refused(tmp_path: Path) -> None:
    text = (
        _NODES
        + "      positioner:\n        outputs:\n          valve_opening: {error_value: 0.5}\n"
    )
    _refused(tmp_path, text, "positioner.outputs.valve_opening.error_value", "not fail-safe")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("      discrete:\n        inputs:\n          estop_pressed: {object: '0x6000:1', bit: 7}"
         "\n",
         "unknown input signal"),
        ("      discrete:\n        outputs:\n          estop_ok: {object: '0x6200:1', bit: 7}\n",
         "(that is an input)"),
        ("      discrete:\n        emcy:\n          '0x0000': {fault: node}\n", "error reset"),
        ("      discrete:\n        emcy:\n          '0x1234': {fault: gremlins}\n",
         "unknown fault"),
        ("      discrete:\n        emcy:\n          'FF01': {fault: node}\n", "0xHHHH"),
        ("      positioner: {node_id: 2}\n", "node id already used"),
    ],
)  # fmt: skip
def test_malformed_entries_are_refused(tmp_path: Path, text: str, needle: str) -> None:
    _refused(tmp_path, _NODES + text, "can.canopen.nodes", needle)


def test_a_signal_nobody_carries_is_refused(tmp_path: Path) -> None:
    # moving the E-stop to another node leaves nothing for it where it was: still carried
    cfg = _load_with(tmp_path, "")
    assert cfg.can.canopen is not None
    f = tmp_path / "short.yaml"
    f.write_text(
        (ROOT / "config" / "langley-canopen.yaml")
        .read_text()
        .replace("base: langley.yaml", f"base: {ROOT / 'config' / 'langley.yaml'}")
        .replace('          zone_clear:            {object: "0x6000:1", bit: 1}\n', "")
        .replace("eds: airspring-", f"eds: {ROOT / 'config'}/airspring-")
    )
    with pytest.raises(ConfigError, match="no node carries the input zone_clear"):
        load_config(f)


# ----------------------------------------------------------------------------- the rig


def _rig(cfg: StandConfig | None = None, **kw: Any) -> SimCanopenRig:
    cfg = cfg or canopen_cfg()
    return build_sim_canopen(cfg, SimulatedStand(cfg), transport="inprocess", **kw)


@pytest.fixture
def rig() -> Iterator[SimCanopenRig]:
    r = _rig()
    yield r
    r.close()


class Clock:
    def __init__(self) -> None:
        self.t_ns = 0


def _period(rig: SimCanopenRig, clock: Clock, out: Outputs | None) -> Any:
    """One lockstep period; ``out`` None: the controller is dead (reads and writes nothing)."""
    t = clock.t_ns
    rig.before_cycle(t)
    m = None
    if out is not None:
        m = rig.io.read(t)
        rig.io.write(out, t)
    rig.ecus.receive(t)
    rig.stand.advance(PERIOD_NS * 1e-9)
    clock.t_ns += PERIOD_NS
    return m


def test_nodes_named_otherwise_work_the_same() -> None:
    """No node name is in the driver, the devices or the core: rename every node and the stand
    behaves the same."""
    base = canopen_cfg()
    co = base.can.canopen
    assert co is not None
    names = ["alpha", "bravo", "charlie"]
    renamed = dataclasses.replace(
        co,
        nodes=tuple(dataclasses.replace(n, name=x) for n, x in zip(co.nodes, names, strict=True)),
    )
    cfg = dataclasses.replace(base, can=dataclasses.replace(base.can, canopen=renamed))
    r = _rig(cfg)
    clock = Clock()
    try:
        for _ in range(40):
            m = _period(r, clock, Outputs(valve_enable=True, bleed_energised=True))
        assert m.nodes_ok and m.height_valid
        assert [p.name for p in r.io.plans] == names
        r.stand.faults.set("valve_node_silent")  # the roles follow what a node carries
        for _ in range(10):
            m = _period(r, clock, Outputs.safe())
        assert not m.valve_node_ok and m.adc_node_ok and m.io_node_ok
    finally:
        r.close()
    # every module of the core, the drivers and the simulator (not only cycle.py and the two
    # CANopen modules): no shipped node name as a string literal ("discrete" is a word)
    paths = sorted(
        p for d in ("airspring_rt", "drivers", "sim_plant") for p in (ROOT / d).rglob("*.py")
    )
    assert len(paths) > 40
    for path in paths:
        text = path.read_text()
        for name in (n.name for n in co.nodes):
            assert f'"{name}"' not in text and f"'{name}'" not in text, (path, name)


def test_frames_are_drained_in_the_loop_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """No python-can Notifier, no library thread: every frame is taken by the thread that calls
    read(), which is the loop's."""

    def no_notifier(*a: object, **k: object) -> None:
        raise AssertionError("a can.Notifier was started")

    monkeypatch.setattr(can, "Notifier", no_notifier)
    threads = set(threading.enumerate())
    r = _rig()
    callers: set[int] = set()
    inner = r.io.bus.recv

    def recv(timeout: float | None = None) -> can.Message | None:
        callers.add(threading.get_ident())
        return inner(timeout)

    monkeypatch.setattr(r.io.bus, "recv", recv)
    clock = Clock()
    try:
        for _ in range(30):
            m = _period(r, clock, Outputs.safe())
        assert m.nodes_ok
    finally:
        r.close()
    assert callers == {threading.get_ident()}
    assert set(threading.enumerate()) == threads


def test_boot_writes_and_reads_back_every_setting(rig: SimCanopenRig) -> None:
    assert rig.io.prearm_failures() == () or all("starting" in f for f in rig.io.prearm_failures())
    for plan, dev in zip(rig.io.plans, rig.ecus.devices, strict=True):
        for s in plan.settings:
            final = [x for x in plan.settings if (x.index, x.subindex) == (s.index, s.subindex)]
            assert dev.values[(s.index, s.subindex)] == final[-1].value, (plan.name, s.where)
        assert dev.values[(0x1016, 1)] == (1 << 16) | 300  # the controller, 300 ms
        assert dev.values[(0x1017, 0)] == 100
    io_dev = rig.ecus.devices[2]
    assert io_dev.values[(0x6206, 1)] == 0x0F  # every output bit takes its error value
    assert io_dev.values[(0x6207, 1)] == 0x04  # only the beacon is on


def test_a_device_configured_otherwise_is_refused_at_arming() -> None:
    """A module whose firmware keeps its own error value for the digital outputs (it accepts
    the write and ignores it): the read-back differs, the node is not started, arming is
    refused naming node, object and both values."""
    r = _rig(boot=False)
    dev = r.ecus.devices[2]
    original = dev._sdo

    def stubborn(data: bytes, t_ns: int) -> None:
        original(data, t_ns)
        dev.values[(0x6207, 1)] = 0x0F  # everything on, whatever was written

    dev._sdo = stubborn  # type: ignore[method-assign]
    r.boot()
    clock = Clock()
    cycle = ControlCycle(r.stand.cfg, r.io, time.perf_counter_ns)
    try:
        for _ in range(30):
            t = clock.t_ns
            r.before_cycle(t)
            rep = cycle.run(t, ())
            r.after_cycle(t, rep.state.value, rep.mode.value)
            r.stand.advance(PERIOD_NS * 1e-9)
            clock.t_ns += PERIOD_NS
        t = clock.t_ns
        r.before_cycle(t)
        rep = cycle.run(t, (Command(CommandKind.ARM, source="test", seq=1),))
        r.after_cycle(t, rep.state.value, rep.mode.value)
    finally:
        r.close()
    res = rep.results[0]
    assert not res.accepted
    assert "canopen node discrete (id 4)" in res.reason
    assert "0x6207:1 (error value of 0x6200:1) written 0x4, read back 0xF" in res.reason
    assert rep.state.value == "disarmed"


def test_a_node_that_went_silent_is_named_with_its_ages(rig: SimCanopenRig) -> None:
    clock = Clock()
    for _ in range(30):
        _period(rig, clock, Outputs.safe())
    assert rig.io.prearm_failures() == ()
    rig.stand.faults.set("adc_node_silent")
    for _ in range(100):
        _period(rig, clock, Outputs.safe())
    (why,) = rig.io.prearm_failures()
    assert why.startswith("canopen node analog_in (id 2): heartbeat ")
    assert "(limit 300 ms)" in why and "TPDO1 (0x182)" in why and "(limit 20 ms)" in why


@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ("missing", "canopen node analog_in (id 2): waiting"),
        ("not_started", "canopen node discrete (id 4): starting"),
    ],
)
def test_a_missing_or_unstarted_node_is_refused_at_arming(case: str, needle: str) -> None:
    """Through an ARM command, as the mismatch: a module absent from the bus from power-up
    (never a heartbeat: 'waiting') and one that ignores the NMT start (configured, stays
    pre-operational: 'starting') are each refused, the node named with its phase."""
    r = _rig(boot=False)
    if case == "missing":
        r.stand.faults.set("adc_node_silent")
    else:
        from sim_plant.canopen_nodes import NMT_CMD_START

        dev = r.ecus.devices[2]
        original = dev._nmt_command
        dev._nmt_command = lambda cmd: None if cmd == NMT_CMD_START else original(cmd)  # type: ignore[method-assign]
    r.boot()
    clock = Clock()
    cycle = ControlCycle(r.stand.cfg, r.io, time.perf_counter_ns)
    try:
        for _ in range(100):
            t = clock.t_ns
            r.before_cycle(t)
            rep = cycle.run(t, ())
            r.after_cycle(t, rep.state.value, rep.mode.value)
            r.stand.advance(PERIOD_NS * 1e-9)
            clock.t_ns += PERIOD_NS
        t = clock.t_ns
        r.before_cycle(t)
        rep = cycle.run(t, (Command(CommandKind.ARM, source="test", seq=1),))
        r.after_cycle(t, rep.state.value, rep.mode.value)
    finally:
        r.close()
    res = rep.results[0]
    assert not res.accepted and needle in res.reason, res.reason
    assert rep.state.value == "disarmed"


def test_emcy_codes_become_named_measurement_faults(rig: SimCanopenRig) -> None:
    clock = Clock()
    out = Outputs(valve_enable=True, bleed_energised=True)
    for _ in range(30):
        m = _period(rig, clock, out)
    assert m.height_valid and m.nodes_ok
    rig.stand.faults.set("height_sensor_open")
    m = [_period(rig, clock, out) for _ in range(3)][-1]
    assert not m.height_valid and m.pressure_valid and m.adc_node_ok
    assert rig.io.diagnostics(clock.t_ns)["analog_in_emcy_active"] == ["0xFF01 height_sensor"]
    rig.stand.faults.clear("height_sensor_open")
    m = [_period(rig, clock, out) for _ in range(3)][-1]
    assert m.height_valid and rig.io.diagnostics(clock.t_ns)["analog_in_emcy_active"] == []
    # an EMCY code the table does not name fails closed: the node is not ok, and named
    rig.ecus.devices[0].emcy(0x4210)  # temperature
    m = [_period(rig, clock, out) for _ in range(2)][-1]
    assert not m.adc_node_ok and not m.nodes_ok
    assert any("EMCY 0x4210" in f for f in rig.io.prearm_failures())


def test_the_positioner_alarm_contact_is_a_valve_fault(rig: SimCanopenRig) -> None:
    clock = Clock()
    out = Outputs(valve_opening=0.0, valve_enable=True)
    for _ in range(10):
        _period(rig, clock, out)
    rig.stand.faults.set("supply_valve_stuck_open", 0.5)
    m = [_period(rig, clock, out) for _ in range(120)][-1]
    assert m.valve_faults == VALVE_FAULT_STUCK and m.valve_node_ok


def _kill(rig: SimCanopenRig, clock: Clock) -> tuple[int, dict[str, float]]:
    """Run energised, then the controller stops: periods until every device output is at its
    error value, and the outputs then."""
    for _ in range(60):
        m = _period(rig, clock, ENERGISED)
    assert m.nodes_ok
    assert rig.stand.inputs.supply_isolation_open and not rig.stand.inputs.bleed_open
    errors = {s.name: s.error_value_si for p in rig.io.plans for s in p.outputs}
    for k in range(1, 200):
        _period(rig, clock, None)
        if rig.ecus.output_values() == errors:
            return k, rig.ecus.output_values()
    raise AssertionError(rig.ecus.output_values())


def test_a_dead_controller_leaves_the_outputs_at_their_error_values(rig: SimCanopenRig) -> None:
    """With the RPDO deadline (20 ms): the devices give up after 5 periods without a command."""
    k, _ = _kill(rig, Clock())
    assert k * PERIOD_NS <= 20_000_000 + PERIOD_NS
    st = rig.stand
    assert st.inputs.valve_command == 0.0 and st.inputs.bleed_open
    assert not st.inputs.supply_isolation_open and not st.exciter_enabled
    assert rig.ecus.beacon_on
    assert all(d.comm_error for d in rig.ecus.devices[1:])


def test_without_a_deadline_the_heartbeat_consumer_time_does_it() -> None:
    base = canopen_cfg()
    co = base.can.canopen
    assert co is not None
    nodes = tuple(dataclasses.replace(n, rpdo_deadline_s=0.0) for n in co.nodes)
    cfg = dataclasses.replace(
        base, can=dataclasses.replace(base.can, canopen=dataclasses.replace(co, nodes=nodes))
    )
    r = _rig(cfg)
    try:
        k, _ = _kill(r, Clock())
    finally:
        r.close()
    # the last controller heartbeat went out at most one heartbeat period before the kill
    assert 300_000_000 - 100_000_000 <= k * PERIOD_NS <= 300_000_000 + PERIOD_NS


def test_malformed_and_foreign_frames_are_counted_and_ignored(rig: SimCanopenRig) -> None:
    from drivers.inprocess_bus import InProcessBus

    clock = Clock()
    out = Outputs(valve_enable=True, bleed_energised=True)
    for _ in range(30):
        m = _period(rig, clock, out)
    assert m.nodes_ok and m.io_errors == 0 and m.foreign_frames == 0
    good_height = m.height_v
    other = InProcessBus(rig.channel)
    try:
        for cob, data, remote in [
            (0x182, b"\x00\x00\x00", False),  # the analogue TPDO1, wrong length
            (0x702, b"\x05\x00", False),  # a heartbeat of two bytes
            (0x082, b"\x10\x42\x01\x00", False),  # an EMCY of four bytes
            (0x555, b"\x01", False),  # nobody's
            (0x182, b"", True),  # a remote frame
            (0x582, b"\x60\x00\x10\x00\x00\x00\x00\x00", False),  # an SDO answer nobody asked
        ]:
            other.send(can.Message(arbitration_id=cob, data=data, is_remote_frame=remote,
                                   is_extended_id=False))  # fmt: skip
        m = rig.io.read(clock.t_ns)  # before the devices report again: only the bad frames
        assert m.io_errors == 6 and m.foreign_frames == 0
        assert m.height_v == good_height and m.nodes_ok and m.height_valid
        # someone else sending under the controller's RPDO COB-ID (all off: harmless here)
        other.send(can.Message(arbitration_id=0x203, data=b"\x00\x00\x00", is_extended_id=False))
        m = rig.io.read(clock.t_ns)
        assert m.foreign_frames == 1
    finally:
        other.shutdown()
    for _ in range(5):
        m = _period(rig, clock, out)
    assert m.nodes_ok and m.io_errors == 6


@pytest.mark.parametrize(("opening", "want"), [(float("nan"), 0.0), (7.0, 1.0), (-3.0, 0.0)])
def test_an_opening_outside_0_to_1_is_clamped(
    rig: SimCanopenRig, opening: float, want: float
) -> None:
    clock = Clock()
    for _ in range(30):
        _period(rig, clock, Outputs(valve_enable=True))
    for _ in range(3):
        _period(rig, clock, Outputs(valve_opening=opening, valve_enable=True))
    assert rig.ecus.output_values()["valve_opening"] == want
    assert rig.stand.inputs.valve_command == want
