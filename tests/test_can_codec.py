"""Tests of the CAN frame map (config/airspring.dbc), its docs and the codec (drivers/can_codec).

The fast path is checked against cantools itself, byte for byte on encode and value for value
(type included) on decode, over our map and over random layouts; the framing checks are
checked exhaustively where that is cheap (every single and double bit flip) and by fuzzing
where it is not. The last test sends every message through a real python-can virtual bus.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import cast

import can
import cantools
import pytest
import yaml
from cantools.database.can import Database
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from drivers.can_codec import (
    ALIVE_SIGNAL,
    CHECKSUM_SIGNAL,
    DbcError,
    DecodeError,
    EncodeError,
    FrameCodec,
    FrameError,
    MessageInfo,
    RxChecker,
    SignalInfo,
    TxSequencer,
    alive_delta,
    crc8_sae_j1850,
    next_alive,
)

ROOT = Path(__file__).resolve().parents[1]
DBC_PATH = ROOT / "config" / "airspring.dbc"
DOC_PATH = ROOT / "docs" / "CAN.md"
LANGLEY_PATH = ROOT / "config" / "langley.yaml"

NODES = {"CTRL", "ADC", "VALVE", "IO"}
# The map as specified (sender, receivers). The DBC must say the same.
EXPECTED_ROUTES = {
    "IO_Status": ("IO", {"CTRL"}),
    "IO_Command": ("CTRL", {"IO"}),
    "Valve_Command": ("CTRL", {"VALVE"}),
    "ADC_Measurement": ("ADC", {"CTRL"}),
    "Valve_Feedback": ("VALVE", {"CTRL"}),
    "CTRL_Heartbeat": ("CTRL", {"VALVE", "IO"}),
    "ADC_Heartbeat": ("ADC", {"CTRL"}),
    "Valve_Heartbeat": ("VALVE", {"CTRL"}),
    "IO_Heartbeat": ("IO", {"CTRL"}),
}
SAFETY_FRAMES = ("IO_Status", "IO_Command", "Valve_Command")
LOOP_FRAMES = ("IO_Status", "IO_Command", "Valve_Command", "ADC_Measurement", "Valve_Feedback")
HEARTBEATS = ("CTRL_Heartbeat", "ADC_Heartbeat", "Valve_Heartbeat", "IO_Heartbeat")
PSI_PA = 6894.757293168

FAST = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])


@functools.cache
def codec() -> FrameCodec:
    return FrameCodec.from_dbc(DBC_PATH)


def db() -> Database:
    return codec().database


MESSAGES = tuple(m.name for m in codec().messages)


# --------------------------------------------------------------------------- helpers


def raw_to_phys(s: SignalInfo, raw: float) -> float:
    """Physical value of a raw value, by the DBC formula (int where cantools gives an int)."""
    if s.scale == 1 and s.offset == 0:
        return raw
    return raw * s.scale + s.offset


def signal_value(s: SignalInfo) -> st.SearchStrategy[float]:
    """Valid physical values of a signal: exact grid points and arbitrary reals in range."""
    if s.is_float:
        lo = max(s.raw_minimum, -1e30)
        hi = min(s.raw_maximum, 1e30)
        return st.floats(lo, hi, allow_nan=False).map(lambda r: raw_to_phys(s, r))
    lo, hi = int(s.raw_minimum), int(s.raw_maximum)
    grid = st.integers(lo, hi).map(lambda r: raw_to_phys(s, r))
    if s.scale == 1 and s.offset == 0:
        return grid
    lo_p, hi_p = sorted((raw_to_phys(s, lo), raw_to_phys(s, hi)))
    if s.minimum is not None and s.maximum is not None:
        lo_p, hi_p = s.minimum, s.maximum
    if float(lo_p) != lo_p or float(hi_p) != hi_p:  # integers beyond 2**53
        return grid
    return st.one_of(grid, st.floats(lo_p, hi_p, allow_nan=False))


def message_values(info: MessageInfo) -> st.SearchStrategy[dict[str, float]]:
    return st.fixed_dictionaries({s.name: signal_value(s) for s in info.signals})


def same(a: Mapping[str, object], b: Mapping[str, object]) -> bool:
    """Equal keys and values, value types included; NaN equals NaN."""
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if type(x) is not type(y):
            return False
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            continue
        if x != y:
            return False
    return True


def mid_values(info: MessageInfo) -> dict[str, float]:
    out: dict[str, float] = {}
    for s in info.signals:
        if s.name in (ALIVE_SIGNAL, CHECKSUM_SIGNAL):
            continue
        out[s.name] = raw_to_phys(s, int((s.raw_minimum + s.raw_maximum) // 2))
    return out


def with_crc(frame_id: int, payload: bytes) -> bytes:
    """``payload`` with its CRC byte fixed (an independent CRC computation, not the codec's)."""
    info = codec().message_by_id(frame_id)
    crc_byte = info.signal(CHECKSUM_SIGNAL).start // 8
    body = bytes(b for i, b in enumerate(payload) if i != crc_byte)
    crc = crc8_sae_j1850(frame_id.to_bytes(2, "little") + body)
    out = bytearray(payload)
    out[crc_byte] = crc
    return bytes(out)


def raw_frame(name: str, raw: Mapping[str, int]) -> bytes:
    """A frame from raw values (no range check, cantools' own encoder), CRC fixed."""
    m = db().get_message_by_name(name)
    values = {s.name: raw.get(s.name, 0) for s in m.signals}
    data = m.encode(values, scaling=False, strict=False)
    return with_crc(m.frame_id, data)


def load_dbc_text(text: str, strict: bool = True) -> Database:
    database = cantools.database.load_string(text, database_format="dbc", strict=strict)
    assert isinstance(database, Database)
    return database


def ct_decode(
    database: Database, frame_id: int, data: bytes, scaling: bool = True
) -> dict[str, float]:
    """cantools' decode, numbers only (no value-table names)."""
    decoded = database.decode_message(frame_id, data, decode_choices=False, scaling=scaling)
    assert isinstance(decoded, dict)
    return cast(dict[str, float], decoded)


def stuffed_bits(dlc: int) -> int:
    """Worst-case length of a standard data frame, bit stuffing included."""
    return 47 + 8 * dlc + (33 + 8 * dlc) // 4


# --------------------------------------------------------------------------- the map


def test_dbc_loads_with_cantools_strict_and_builds_the_codec() -> None:
    database = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert isinstance(database, Database)
    assert {n.name for n in database.nodes} == NODES
    assert database.version
    assert len(codec().messages) == len(EXPECTED_ROUTES)


def test_routes_are_as_specified() -> None:
    for info in codec().messages:
        sender, receivers = EXPECTED_ROUTES[info.name]
        assert info.senders == (sender,), info.name
        assert set(info.receivers) == receivers, info.name
        assert sender not in info.receivers
        for s in info.signals:
            assert set(s.receivers) == receivers, f"{info.name}.{s.name}"


def test_ids_unique_standard_and_safety_frames_first() -> None:
    ids = [m.frame_id for m in codec().messages]
    assert len(set(ids)) == len(ids)
    assert all(not m.is_extended_id and 0 <= m.frame_id <= 0x7FF for m in codec().messages)
    safety = max(codec().frame_id(n) for n in SAFETY_FRAMES)
    others = [m.frame_id for m in codec().messages if m.name not in SAFETY_FRAMES]
    assert safety < min(others)
    # Among the rest, the loop's measurements/feedback come before the heartbeats.
    assert max(codec().frame_id(n) for n in LOOP_FRAMES) < min(
        codec().frame_id(n) for n in HEARTBEATS
    )
    assert codec().frame_id("CTRL_Heartbeat") == min(codec().frame_id(n) for n in HEARTBEATS)


def test_every_message_has_cycle_time_and_timeout() -> None:
    for info in codec().messages:
        assert info.cycle_time_ms is not None and info.cycle_time_ms > 0, info.name
        assert info.timeout_ms is not None, info.name
        assert info.timeout_ms >= 3 * info.cycle_time_ms, info.name
        assert info.cycle_time_ns == info.cycle_time_ms * 1_000_000
        assert info.timeout_ns == info.timeout_ms * 1_000_000
        assert info.comment, info.name


def _loop_period_ms() -> float:
    config = yaml.safe_load(LANGLEY_PATH.read_text())
    match = re.fullmatch(r"\s*([0-9.]+)\s*Hz\s*", str(config["control"]["loop_rate"]))
    assert match, "control.loop_rate in langley.yaml is not 'N Hz'"
    return 1000.0 / float(match.group(1))


def test_loop_frames_run_at_the_configured_loop_rate() -> None:
    period = _loop_period_ms()
    for name in LOOP_FRAMES:
        assert codec().message(name).cycle_time_ms == pytest.approx(period), name
        assert codec().message(name).timeout_ms == pytest.approx(5 * period), name
    for name in HEARTBEATS:
        assert codec().message(name).cycle_time_ms == 100
        assert codec().message(name).timeout_ms == 300


def test_worst_case_bus_load_below_30_percent() -> None:
    config = yaml.safe_load(LANGLEY_PATH.read_text())
    bitrate = int(config["can"]["bitrate"])
    bits_per_s = sum(
        stuffed_bits(m.length) * 1000.0 / (m.cycle_time_ms or 1) for m in codec().messages
    )
    load = bits_per_s / bitrate
    assert load < 0.30
    assert load == pytest.approx(0.2501, abs=1e-3)  # the figure docs/CAN.md states


def test_signal_ranges_and_documentation_are_sensible() -> None:
    for info in codec().messages:
        for s in info.signals:
            where = f"{info.name}.{s.name}"
            assert s.minimum is not None and s.maximum is not None, where
            assert s.minimum < s.maximum, where
            assert s.comment, where
            assert s.byte_order == "little_endian" and not s.is_signed and not s.is_float, where
            field_max = (1 << s.length) - 1
            assert 0 <= s.raw_minimum < s.raw_maximum <= field_max, where
            if s.scale != 1:
                assert s.unit, where
            assert all(s.raw_minimum <= k <= s.raw_maximum for k in s.choices), where


def test_framing_rule_crc_last_byte_alive_high_nibble_before() -> None:
    for info in codec().messages:
        assert info.alive_signal == ALIVE_SIGNAL and info.checksum_signal == CHECKSUM_SIGNAL
        crc, alive = info.signal(CHECKSUM_SIGNAL), info.signal(ALIVE_SIGNAL)
        assert (crc.start, crc.length) == (8 * (info.length - 1), 8), info.name
        assert (alive.start, alive.length) == (8 * (info.length - 2) + 4, 4), info.name


def test_value_tables_for_enums() -> None:
    hb = codec().message("CTRL_Heartbeat")
    assert dict(hb.signal("CtrlState").choices) == {0: "disarmed", 1: "armed", 2: "fault"}
    assert dict(hb.signal("CtrlMode").choices) == {
        0: "standby",
        1: "type0",
        2: "type1",
        3: "sealed",
    }
    cmd = codec().message("IO_Command")
    assert cmd.signal("BleedSolenoidEnergise").choices[0] == "bleed_open"
    assert "DE-ENERGISED" in cmd.signal("BleedSolenoidEnergise").comment
    for name in ("ADC_Heartbeat", "Valve_Heartbeat", "IO_Heartbeat"):
        assert dict(codec().message(name).signal("NodeState").choices) == {
            0: "boot",
            1: "operational",
            2: "safe_state",
            3: "fault",
        }


def test_isolation_valve_and_pressure_switch_signals_are_fail_safe() -> None:
    cmd = codec().message("IO_Command").signal("SupplyIsolationOpen")
    assert (cmd.start, cmd.length) == (3, 1)
    assert dict(cmd.choices) == {0: "closed", 1: "open"} and "CLOSED" in cmd.comment
    status = codec().message("IO_Status")
    fb, switch = status.signal("SupplyIsolationOpenFb"), status.signal("SpringPressureSwitchHigh")
    assert (fb.start, fb.length, switch.start, switch.length) == (6, 1, 7, 1)
    assert dict(fb.choices) == {0: "closed", 1: "open"}
    # the switch's "bad" reading is 1: a broken wire (normally-closed circuit open) reads above
    assert dict(switch.choices) == {0: "below", 1: "above_or_wire_broken"}
    assert "broken wire reads above" in switch.comment and "20 psig" in switch.comment
    # an all-zero IO_Command is the safe state: bleed open, isolation closed, exciter off
    zero = codec().decode(0x20, TxSequencer(codec()).encode("IO_Command", {
        "BleedSolenoidEnergise": 0, "ExciterEnable": 0, "WarningBeacon": 0,
        "SupplyIsolationOpen": 0}))  # fmt: skip
    assert zero["SupplyIsolationOpen"] == 0 and zero["BleedSolenoidEnergise"] == 0


def test_scaling_covers_the_sensor_spans() -> None:
    c = codec()
    adc = {
        "PotCounts": 65535,
        "SpringPressureGauge": 300 * PSI_PA,
        "SupplyPressureGauge": 500 * PSI_PA,
        "AdcFault": 0,
        "PotWireFault": 0,
        "PotAtRail": 0,
        "PotSupplyFault": 0,
        "SpringPressureFault": 0,
        "SupplyPressureFault": 0,
    }
    values = c.decode(0x40, TxSequencer(c).encode("ADC_Measurement", adc))
    assert values["SpringPressureGauge"] == pytest.approx(300 * PSI_PA, abs=16)
    assert values["SupplyPressureGauge"] == pytest.approx(500 * PSI_PA, abs=500)
    with pytest.raises(EncodeError, match="SpringPressureGauge"):
        TxSequencer(c).encode("ADC_Measurement", {**adc, "SpringPressureGauge": 301 * PSI_PA})
    # The valve fraction is binary-exact: 1.0 and 0.5 survive a round trip exactly.
    for opening in (0.0, 0.5, 1.0, 2**-15):
        data = TxSequencer(c).encode(
            "Valve_Command", {"ValveOpeningCmd": opening, "ValveEnable": 1}
        )
        assert c.decode(0x30, data)["ValveOpeningCmd"] == opening
    hb = TxSequencer(c).encode("ADC_Heartbeat", {"NodeState": 1, "PotSupplyVoltage": 100.0})
    assert c.decode(0x110, hb)["PotSupplyVoltage"] == pytest.approx(100.0, abs=1e-3)


def test_custom_timeout_attribute_round_trips_through_cantools() -> None:
    text = db().as_dbc_string()
    again = FrameCodec.from_database(load_dbc_text(text))
    for a, b in zip(codec().messages, again.messages, strict=True):
        assert (a.name, a.frame_id, a.cycle_time_ms, a.timeout_ms) == (
            b.name,
            b.frame_id,
            b.cycle_time_ms,
            b.timeout_ms,
        )
        assert a.signals == b.signals


def _doc_sections() -> dict[str, str]:
    text = DOC_PATH.read_text()
    parts = re.split(r"^### ", text, flags=re.MULTILINE)
    return {p.split("\n", 1)[0].strip(): p for p in parts[1:]}


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _num(cell: str) -> float:
    return float(cell.replace(" ", ""))


def test_docs_tables_match_the_dbc() -> None:
    text = DOC_PATH.read_text()
    sections = _doc_sections()
    for info in codec().messages:
        # Overview row.
        rows = [
            _cells(line)
            for line in text.splitlines()
            if line.startswith(f"| 0x{info.frame_id:03X} | `{info.name}` |")
        ]
        assert len(rows) == 1, f"overview row of {info.name}"
        _, _, sender, receivers, dlc, cycle, timeout = rows[0]
        assert sender == info.senders[0]
        assert {r.strip() for r in receivers.split(",")} == set(info.receivers)
        assert int(dlc) == info.length
        assert cycle == f"{info.cycle_time_ms} ms" and timeout == f"{info.timeout_ms} ms"
        # Detail table.
        heading = f"0x{info.frame_id:03X} {info.name}"
        assert heading in sections, f"docs/CAN.md has no section '### {heading}'"
        body = sections[heading]
        for s in info.signals:
            lines = [ln for ln in body.splitlines() if ln.startswith(f"| `{s.name}` |")]
            assert len(lines) == 1, f"{heading}: row of {s.name}"
            _, start, length, scale, offset, rng, unit, _meaning = _cells(lines[0])
            assert int(start) == s.start and int(length) == s.length, s.name
            assert _num(scale) == s.scale and _num(offset) == s.offset, s.name
            lo, hi = (_num(x) for x in rng.split(".."))
            assert (lo, hi) == (s.minimum, s.maximum), s.name
            assert unit == (s.unit or "–"), s.name
        documented = re.findall(r"^\| `(\w+)` \|", body, flags=re.MULTILINE)
        assert documented == list(info.signal_names), heading


# --------------------------------------------------------------------------- fast path == cantools


@FAST
@given(data=st.data(), name=st.sampled_from(MESSAGES))
def test_pack_matches_cantools_byte_for_byte(data: st.DataObject, name: str) -> None:
    info = codec().message(name)
    values = data.draw(message_values(info))
    assert codec().pack(name, values) == db().encode_message(name, values)


@FAST
@given(data=st.data(), name=st.sampled_from(MESSAGES))
def test_decode_matches_cantools_value_for_value(data: st.DataObject, name: str) -> None:
    info = codec().message(name)
    payload = data.draw(st.binary(min_size=info.length, max_size=info.length))
    expected = ct_decode(db(), info.frame_id, payload)
    assert same(codec().decode(info.frame_id, payload), expected)


@FAST
@given(data=st.data(), name=st.sampled_from(MESSAGES))
def test_encode_is_pack_with_the_crc_filled_in(data: st.DataObject, name: str) -> None:
    info = codec().message(name)
    values = data.draw(message_values(info))
    frame = codec().encode(name, values)
    crc = codec().checksum(info.frame_id, frame)
    assert frame == codec().pack(name, {**values, CHECKSUM_SIGNAL: crc})
    assert frame == with_crc(info.frame_id, frame)
    # And what we encode is what we decode, to within half a resolution step.
    decoded = codec().decode(info.frame_id, frame)
    for s in info.signals:
        if s.name != CHECKSUM_SIGNAL:
            assert decoded[s.name] == pytest.approx(values[s.name], abs=abs(s.scale) / 2 + 1e-9)
    assert codec().check_static(info.frame_id, frame) is None


# Random layouts: the generator must be generic, not tuned to our map.

_SCALES = (1, 1, 2, 10, 1000, 0.5, 0.1, 0.25, 0.001, 2**-15, -1, -0.5, 3)
_OFFSETS = (0, 0, 1, -40, 1000, 12.5, -0.5)


def _motorola_bits(start: int, length: int, total_bytes: int) -> list[int] | None:
    """Bit numbers (8*byte + bit) of a big-endian signal, walked from its MSB."""
    byte, bit = divmod(start, 8)
    out = []
    for _ in range(length):
        if byte >= total_bytes:
            return None
        out.append(8 * byte + bit)
        if bit == 0:
            byte, bit = byte + 1, 7
        else:
            bit -= 1
    return out


@st.composite
def random_layouts(draw: st.DrawFn) -> str:
    length = draw(st.integers(1, 8))
    total = 8 * length
    used: set[int] = set()
    lines, valtypes = [], []
    for i in range(draw(st.integers(1, 8))):
        kind = draw(st.sampled_from(("int", "int", "int", "float32", "float64")))
        bits = {"float32": 32, "float64": 64}.get(kind) or draw(st.integers(1, min(64, total)))
        if bits > total:
            continue
        big = draw(st.booleans())
        if big:
            starts = [s for s in range(total) if _motorola_bits(s, bits, length) is not None]
            start = draw(st.sampled_from(starts))
            occupied = set(_motorola_bits(start, bits, length) or ())
        else:
            start = draw(st.integers(0, total - bits))
            occupied = set(range(start, start + bits))
        if occupied & used:
            continue
        used |= occupied
        signed = kind == "int" and draw(st.booleans())
        scale = draw(st.sampled_from(_SCALES))
        offset = draw(st.sampled_from(_OFFSETS))
        if kind == "int" and bits > 52:  # fractional scaling of > 52-bit integers is lossy
            scale, offset = int(abs(scale)) or 1, int(offset)
        if kind == "int":
            lo_f, hi_f = (
                (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
            )
        else:
            lo_f, hi_f = -(10**6), 10**6
        rng = "0|0"
        if draw(st.booleans()):
            # Ranges within ±2**50: cantools' own range check is float arithmetic.
            lo_f, hi_f = max(lo_f, -(2**50)), min(hi_f, 2**50)
            a = draw(st.integers(lo_f, hi_f - 1))
            b = draw(st.integers(a + 1, hi_f))
            p, q = sorted((a * scale + offset, b * scale + offset))
            rng = f"{p!r}|{q!r}"
        order = 0 if big else 1
        sign = "-" if signed else "+"
        lines.append(
            f' SG_ S{i} : {start}|{bits}@{order}{sign} ({scale!r},{offset!r}) [{rng}] "" N'
        )
        if kind != "int":
            valtypes.append(f"SIG_VALTYPE_ 100 S{i} : {1 if kind == 'float32' else 2};")
    assume(lines)
    return "\n".join(
        [
            'VERSION ""',
            "NS_ :",
            "BS_:",
            "BU_: N",
            f"BO_ 100 M: {length} N",
            *lines,
            "",
            *valtypes,
            "",
        ]
    )


@FAST
@given(text=random_layouts(), data=st.data())
def test_random_layouts_match_cantools(text: str, data: st.DataObject) -> None:
    database = load_dbc_text(text)
    fast = FrameCodec.from_database(database)
    info = fast.message("M")
    values = data.draw(message_values(info))
    assert fast.pack("M", values) == database.encode_message("M", values), values
    payload = data.draw(st.binary(min_size=info.length, max_size=info.length))
    expected = ct_decode(database, 100, payload)
    assert same(fast.decode(100, payload), expected)
    # The checked path accepts exactly the frames whose raw values are in range.
    in_range = all(
        s.raw_minimum <= r <= s.raw_maximum
        for s, r in (
            (s, ct_decode(database, 100, payload, scaling=False)[s.name]) for s in info.signals
        )
    )
    error, decoded = RxChecker(fast).decode_checked(100, payload)
    assert (error is None) == in_range
    if decoded is not None:
        assert same(decoded, expected)


# --------------------------------------------------------------------------- framing


def test_crc8_check_value_and_the_documented_example() -> None:
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(bytes([0x30, 0x00, 0x00, 0x40, 0x01])) == 0xC8
    frame = codec().encode(
        "Valve_Command", {"ValveOpeningCmd": 0.5, "ValveEnable": 1, ALIVE_SIGNAL: 0}
    )
    assert frame == bytes.fromhex("004001c8")


def test_alive_helpers() -> None:
    assert [next_alive(c) for c in (0, 1, 14, 15)] == [1, 2, 15, 0]
    assert alive_delta(15, 0) == 1 and alive_delta(3, 3) == 0 and alive_delta(3, 5) == 2


@pytest.mark.parametrize("name", MESSAGES)
def test_every_single_and_double_bit_flip_is_caught(name: str) -> None:
    info = codec().message(name)
    frame = TxSequencer(codec()).encode(name, mid_values(info))
    n = 8 * info.length
    flips = [(i,) for i in range(n)] + [(i, j) for i in range(n) for j in range(i + 1, n)]
    for bits in flips:
        corrupted = bytearray(frame)
        for b in bits:
            corrupted[b // 8] ^= 1 << (b % 8)
        assert codec().check_static(info.frame_id, corrupted) is FrameError.BAD_CHECKSUM, bits


def test_a_payload_under_another_id_is_caught() -> None:
    c = codec()
    for a in c.messages:
        frame = TxSequencer(c).encode(a.name, mid_values(a))
        for b in c.messages:
            if b.name != a.name and b.length == a.length:
                assert c.check_static(b.frame_id, frame) is FrameError.BAD_CHECKSUM


@pytest.mark.parametrize("name", MESSAGES)
def test_alive_counter_sequence_repeat_skip_and_resync(name: str) -> None:
    c = codec()
    info = c.message(name)
    tx, rx = TxSequencer(c), RxChecker(c)
    values = mid_values(info)
    frames = [tx.encode(name, values) for _ in range(40)]
    for k, frame in enumerate(frames[:20]):
        error, decoded = rx.decode_checked(info.frame_id, frame)
        assert error is None and decoded is not None
        assert decoded[ALIVE_SIGNAL] == k % 16
    # The same frame again: a stuck sender.
    assert rx.decode_checked(info.frame_id, frames[19]) == (FrameError.ALIVE_REPEAT, None)
    # Two frames lost: the next one is flagged but usable, and the one after is fine again.
    error, decoded = rx.decode_checked(info.frame_id, frames[22])
    assert error is FrameError.ALIVE_SKIP and decoded == c.decode(info.frame_id, frames[22])
    assert rx.check_frame(info.frame_id, frames[23]) is None
    # After a reset (e.g. a node timeout) any counter is accepted once.
    rx.reset(info.frame_id)
    assert rx.check_frame(info.frame_id, frames[30]) is None
    assert rx.check_frame(info.frame_id, frames[30]) is FrameError.ALIVE_REPEAT
    rx.reset()
    assert rx.check_frame(info.frame_id, frames[5]) is None
    assert tx.next_counter(name) == 40 % 16
    tx.reset(name)
    assert tx.next_counter(name) == 0


def test_alive_counters_are_per_message() -> None:
    c = codec()
    tx, rx = TxSequencer(c), RxChecker(c)
    for _ in range(20):
        for name in ("Valve_Command", "IO_Command"):
            frame = tx.encode(name, mid_values(c.message(name)))
            assert rx.check_frame(c.frame_id(name), frame) is None


@pytest.mark.parametrize(
    ("name", "raw"),
    [
        ("CTRL_Heartbeat", {"CtrlState": 3}),
        ("CTRL_Heartbeat", {"CtrlState": 15}),
        ("CTRL_Heartbeat", {"CtrlMode": 4}),
        ("Valve_Command", {"ValveOpeningCmd": 32769}),
        ("Valve_Feedback", {"ValvePosition": 65535}),
        ("ADC_Measurement", {"SpringPressureGauge": 64639}),
        ("ADC_Measurement", {"SupplyPressureGauge": 3448}),
        ("ADC_Heartbeat", {"PotSupplyVoltage": 60001}),
        ("IO_Heartbeat", {"NodeState": 4}),
    ],
)
def test_out_of_range_raw_values_are_rejected(name: str, raw: dict[str, int]) -> None:
    c = codec()
    fid = c.frame_id(name)
    rx = RxChecker(c)
    assert rx.check_frame(fid, raw_frame(name, {ALIVE_SIGNAL: 3})) is None
    bad = raw_frame(name, {**raw, ALIVE_SIGNAL: 4})
    assert c.check_static(fid, bad) is FrameError.OUT_OF_RANGE
    assert rx.decode_checked(fid, bad) == (FrameError.OUT_OF_RANGE, None)
    # The counter state moved on with the rejected frame: the next one is in sequence.
    assert rx.check_frame(fid, raw_frame(name, {ALIVE_SIGNAL: 5})) is None
    # The range edges themselves are fine.
    for s in c.message(name).signals:
        edge = raw_frame(name, {s.name: int(s.raw_maximum)})
        assert c.check_static(fid, edge) is None, s.name


def test_wrong_dlc_unknown_id_and_extended_format() -> None:
    c = codec()
    rx = RxChecker(c)
    frame = TxSequencer(c).encode("Valve_Command", mid_values(c.message("Valve_Command")))
    assert rx.decode_checked(0x30, frame[:-1]) == (FrameError.WRONG_DLC, None)
    assert rx.decode_checked(0x30, frame + b"\x00") == (FrameError.WRONG_DLC, None)
    assert rx.decode_checked(0x30, b"") == (FrameError.WRONG_DLC, None)
    assert rx.decode_checked(0x31, frame) == (FrameError.UNKNOWN_ID, None)
    assert rx.decode_checked(0x30, frame, is_extended_id=True) == (FrameError.UNKNOWN_ID, None)
    assert rx.check_frame(0x30, frame) is None
    with pytest.raises(DecodeError):
        c.decode(0x31, frame)
    with pytest.raises(DecodeError):
        c.decode(0x30, frame[:-1])


@FAST
@given(
    frame_id=st.one_of(st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF)),
    payload=st.binary(max_size=64),
    extended=st.booleans(),
    as_bytearray=st.booleans(),
)
def test_fuzz_random_frames_never_raise_and_are_classified(
    frame_id: int, payload: bytes, extended: bool, as_bytearray: bool
) -> None:
    data = bytearray(payload) if as_bytearray else payload
    c, rx = codec(), RxChecker(codec())
    for _ in range(2):  # the second pass sees the counter state of the first
        error, values = rx.decode_checked(frame_id, data, extended)
        assert error is None or isinstance(error, FrameError)
        assert (values is None) == (error not in (None, FrameError.ALIVE_SKIP))
        static = c.check_static(frame_id, data, extended)
        assert static is None or isinstance(static, FrameError)
        if values is not None:
            _assert_in_range(c.message_by_id(frame_id), values)


def _assert_in_range(info: MessageInfo, values: Mapping[str, float]) -> None:
    for s in info.signals:
        assert s.minimum is not None and s.maximum is not None
        tol = abs(s.scale) / 2
        assert s.minimum - tol <= values[s.name] <= s.maximum + tol, s.name


@FAST
@given(
    name=st.sampled_from(MESSAGES),
    payloads=st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=20),
)
def test_fuzz_frames_with_good_crc_follow_the_reference_model(
    name: str, payloads: list[bytes]
) -> None:
    """Random payloads with a valid CRC: only range and counter verdicts are possible, and
    they agree with a plain reference model of the rules in docs/CAN.md."""
    c = codec()
    info = c.message(name)
    rx = RxChecker(c)
    last: int | None = None
    for p in payloads:
        frame = with_crc(info.frame_id, p[: info.length])
        raw = ct_decode(db(), info.frame_id, frame, scaling=False)
        alive = int(raw[ALIVE_SIGNAL])
        in_range = all(s.raw_minimum <= raw[s.name] <= s.raw_maximum for s in info.signals)
        if not in_range:
            expected: FrameError | None = FrameError.OUT_OF_RANGE
        elif last is None or alive_delta(last, alive) == 1:
            expected = None
        elif alive == last:
            expected = FrameError.ALIVE_REPEAT
        else:
            expected = FrameError.ALIVE_SKIP
        error, values = rx.decode_checked(info.frame_id, frame)
        assert error is expected
        if values is not None:
            _assert_in_range(info, values)
            assert same(values, c.decode(info.frame_id, frame))
        last = alive


# --------------------------------------------------------------------------- encode errors


def test_encode_errors_are_explicit_and_do_not_advance_the_counter() -> None:
    c = codec()
    tx = TxSequencer(c)
    good = {"ValveOpeningCmd": 0.5, "ValveEnable": 1}
    bad_values: list[dict[str, object]] = [
        {"ValveOpeningCmd": 1.01, "ValveEnable": 1},
        {"ValveOpeningCmd": -0.01, "ValveEnable": 1},
        {"ValveOpeningCmd": math.nan, "ValveEnable": 1},
        {"ValveOpeningCmd": math.inf, "ValveEnable": 1},
        {"ValveOpeningCmd": "half", "ValveEnable": 1},
        {"ValveOpeningCmd": 0.5, "ValveEnable": 2},
        {"ValveOpeningCmd": 0.5, "ValveEnable": -1},
        {"ValveOpeningCmd": 0.5},
        {"ValveOpeningCmd": 0.5, "ValveEnabel": 1},
        {**good, "Extra": 1},
        {**good, ALIVE_SIGNAL: 3},
    ]
    for values in bad_values:
        with pytest.raises(EncodeError):
            tx.encode("Valve_Command", values)  # type: ignore[arg-type]
        assert tx.next_counter("Valve_Command") == 0
    with pytest.raises(KeyError):
        tx.encode("NoSuchMessage", good)
    with pytest.raises(EncodeError, match=ALIVE_SIGNAL):
        c.encode("Valve_Command", good)
    with pytest.raises(EncodeError, match=ALIVE_SIGNAL):
        c.encode("Valve_Command", {**good, ALIVE_SIGNAL: 16})
    with pytest.raises(EncodeError):
        c.pack("Valve_Command", good)  # pack wants every signal, the counter and CRC too
    with pytest.raises(EncodeError):
        c.pack("Valve_Command", {**good, ALIVE_SIGNAL: 0, CHECKSUM_SIGNAL: 256})
    # Flags take 0/1, True/False and values that round to them, as cantools does.
    a = tx.encode("Valve_Command", {"ValveOpeningCmd": 0.5, "ValveEnable": True})
    b = c.encode("Valve_Command", {"ValveOpeningCmd": 0.5, "ValveEnable": 0.9, ALIVE_SIGNAL: 0})
    assert a == b == c.encode("Valve_Command", {**good, ALIVE_SIGNAL: 0, CHECKSUM_SIGNAL: 99})


def test_metadata_lookups() -> None:
    c = codec()
    assert c.frame_id("ADC_Measurement") == 0x40 and c.name_of(0x40) == "ADC_Measurement"
    assert c.message_by_id(0x40) is c.message("ADC_Measurement")
    assert [m.frame_id for m in c.messages] == sorted(m.frame_id for m in c.messages)
    with pytest.raises(KeyError):
        c.message("Nope")
    with pytest.raises(KeyError):
        c.message_by_id(0x7FF)
    with pytest.raises(KeyError):
        c.message("ADC_Measurement").signal("Nope")


# --------------------------------------------------------------------------- unsupported DBCs


def _one_message(signals: str, length: int = 8, extra: str = "") -> str:
    return f'VERSION ""\nNS_ :\nBS_:\nBU_: N\nBO_ 100 M: {length} N\n{signals}\n\n{extra}\n'


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            _one_message(
                ' SG_ Mux M : 0|8@1+ (1,0) [0|0] "" N\n SG_ A m0 : 8|8@1+ (1,0) [0|0] "" N'
            ),
            "multiplexed",
        ),
        (_one_message(' SG_ Crc8 : 4|8@1+ (1,0) [0|255] "" N'), "Crc8"),
        (_one_message(' SG_ AliveCounter : 6|4@1+ (1,0) [0|15] "" N'), "AliveCounter"),
        (_one_message(' SG_ AliveCounter : 0|4@1+ (1,0) [0|9] "" N'), "AliveCounter"),
        (_one_message(' SG_ A : 0|8@1+ (1,0) [0|300] "" N'), "cannot hold"),
        (
            _one_message(' SG_ A : 0|8@1+ (1,0) [0|3] "" N', extra='VAL_ 100 A 7 "seven" ;'),
            "value table",
        ),
    ],
)
def test_unsupported_or_inconsistent_dbc_is_refused(text: str, match: str) -> None:
    database = load_dbc_text(text, strict=False)
    with pytest.raises(DbcError, match=match):
        FrameCodec.from_database(database)


def test_missing_dbc_file_is_a_dbc_error(tmp_path: Path) -> None:
    with pytest.raises(DbcError):
        FrameCodec.from_dbc(tmp_path / "missing.dbc")
    broken = tmp_path / "broken.dbc"
    broken.write_text("this is not a DBC")
    with pytest.raises(DbcError):
        FrameCodec.from_dbc(broken)


# --------------------------------------------------------------------------- a real virtual bus


def test_round_trip_of_every_message_through_a_python_can_virtual_bus() -> None:
    c = codec()
    tx, rx = TxSequencer(c), RxChecker(c)

    def bus() -> can.BusABC:
        return can.Bus(
            interface="virtual",
            channel="test-codec",
            ignore_config=True,
            receive_own_messages=False,
        )

    sender, receiver = bus(), bus()
    try:
        for _ in range(3):
            for info in c.messages:
                values = mid_values(info)
                data = tx.encode(info.name, values)
                sender.send(
                    can.Message(arbitration_id=info.frame_id, data=data, is_extended_id=False)
                )
                msg = receiver.recv(timeout=2.0)
                assert msg is not None, info.name
                assert sender.recv(timeout=0) is None  # receive_own_messages=False holds
                assert msg.arbitration_id == info.frame_id and bytes(msg.data) == data
                error, decoded = rx.decode_checked(msg.arbitration_id, msg.data, msg.is_extended_id)
                assert error is None, (info.name, error)
                assert decoded is not None
                for k, v in values.items():
                    s = info.signal(k)
                    assert decoded[k] == pytest.approx(v, abs=abs(s.scale) / 2 + 1e-12), k
    finally:
        sender.shutdown()
        receiver.shutdown()
