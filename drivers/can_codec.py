"""The stand's CAN frame codec: DBC-driven, precompiled, and it never raises on a bad frame.

The DBC (``config/airspring.dbc``) is the single source of truth for IDs, layouts, scaling,
ranges, rates and timeouts. :meth:`FrameCodec.from_dbc` loads it with cantools once, at start-up,
and derives from each message's signal layout (start bit, length, byte order, signedness,
IEEE-float flag, scale, offset, range) a small set of Python functions specialised to that
layout: plain integer shifts and masks, the scale and offset as constants. cantools' generic
path costs ≈10 µs per frame (encode + decode; ≈5 µs with ``strict=False,
decode_choices=False``); the specialised functions ≈1 µs, ≈1.7 µs with the CRC, alive counter
and range checks (``benchmarks/bench_can_codec.py``). Nothing in them
is written by hand per message: the generator is tested byte-for-byte against cantools over
our map and over randomly generated layouts (``tests/test_can_codec.py``).

Why generated source rather than a loop over a signal table: the loop costs ≈0.15 µs per
signal in interpreter overhead; the generated function has none. DBC-derived constants enter
the generated text only as literals that Python itself writes — ``repr`` of an int, a finite
float or a str, each of which evaluates back to exactly the same value — and anything else
through the function's namespace; so no DBC text is ever evaluated as code. The generated
functions see only the few builtins they use.

Framing rules (end-to-end protection on top of CAN's own CRC-15; see ``docs/CAN.md``):

* ``AliveCounter``: a message's rolling counter, +1 modulo 2**length per frame sent.
* ``Crc8``: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xor-out 0xFF, not reflected) over the
  frame ID (two bytes, low byte first; four for an extended ID) followed by every payload byte
  except the CRC byte itself, in order. Mixing in the ID catches a payload sent under the
  wrong ID; the CRC catches corruption between the sender's software and ours (buffers,
  gateways, a node writing a half-updated frame), which CAN's wire CRC cannot see.

Receiving: :class:`RxChecker` classifies every received frame as one of :class:`FrameError`
or good, keeping one alive counter per ID. :meth:`RxChecker.decode_checked` never raises for
any frame ID and any payload bytes; the caller counts the errors. The codec itself is
immutable after construction and may be shared between threads; a :class:`RxChecker` or
:class:`TxSequencer` belongs to one thread.
"""

from __future__ import annotations

import enum
import math
import os
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Final, Literal, TypeAlias, cast

import cantools
from cantools.database.can import Database, Message, Signal
from cantools.errors import Error as CantoolsError

from airspring_rt.errors import AirspringError

__all__ = [
    "ALIVE_SIGNAL",
    "CHECKSUM_SIGNAL",
    "RESULT_UNKNOWN_ID",
    "RESULT_WRONG_DLC",
    "CanCodecError",
    "DbcError",
    "DecodeError",
    "EncodeError",
    "FrameCodec",
    "FrameData",
    "FrameError",
    "MessageInfo",
    "RxChecker",
    "RxEntry",
    "RxResult",
    "SignalInfo",
    "TxSequencer",
    "alive_delta",
    "crc8_sae_j1850",
    "next_alive",
]

FrameData: TypeAlias = bytes | bytearray | memoryview
"""What a received payload may be (python-can hands over a ``bytearray``)."""

Values: TypeAlias = dict[str, int | float]

ALIVE_SIGNAL: Final = "AliveCounter"
"""Name of the rolling counter signal; a message without it has no sequence check."""
CHECKSUM_SIGNAL: Final = "Crc8"
"""Name of the CRC signal; a message without it has no checksum check."""

_CYCLE_ATTRIBUTE: Final = "GenMsgCycleTime"
_TIMEOUT_ATTRIBUTE: Final = "RxTimeoutMs"
_MAX_STANDARD_ID: Final = 0x7FF
_MAX_EXTENDED_ID: Final = 0x1FFFFFFF


# --------------------------------------------------------------------------- errors


class CanCodecError(AirspringError):
    """Root of the codec's errors (set-up and programming errors, never a received frame)."""


class DbcError(CanCodecError):
    """The DBC uses a feature the codec does not support, or is inconsistent."""


class EncodeError(CanCodecError):
    """A value cannot be encoded: missing or unknown signal, wrong type, out of range."""


class DecodeError(CanCodecError):
    """:meth:`FrameCodec.decode` was given an unknown ID or a payload of the wrong length.

    Only the unchecked decode raises it; :meth:`RxChecker.decode_checked` classifies instead.
    """


class FrameError(enum.Enum):
    """Why a received frame was rejected (or, for ``ALIVE_SKIP``, flagged)."""

    UNKNOWN_ID = "unknown_id"
    """No message with this ID (and this standard/extended format) in the map."""
    WRONG_DLC = "wrong_dlc"
    """The payload length differs from the message's DBC length."""
    BAD_CHECKSUM = "bad_checksum"
    """``Crc8`` does not match the ID and payload."""
    OUT_OF_RANGE = "out_of_range"
    """A signal's raw value lies outside its DBC [minimum, maximum]: a sender bug."""
    ALIVE_REPEAT = "alive_repeat"
    """The alive counter did not advance: a stuck sender or a duplicated frame."""
    ALIVE_SKIP = "alive_skip"
    """The alive counter advanced by more than one: frames were lost (data itself is good)."""


# --------------------------------------------------------------------------- CRC and counters


def _make_crc8_table(poly: int) -> bytes:
    table = bytearray(256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return bytes(table)


_CRC8_POLY: Final = 0x1D
_CRC8_INIT: Final = 0xFF
_CRC8_XOROUT: Final = 0xFF
_CRC8_TABLE: Final = _make_crc8_table(_CRC8_POLY)


def crc8_sae_j1850(data: Iterable[int], state: int = _CRC8_INIT) -> int:
    """CRC-8/SAE-J1850 of ``data`` (check value of ``b"123456789"``: 0x4B).

    ``state`` continues a running CRC (the raw register, before the final xor); the result
    has the final xor applied.
    """
    table = _CRC8_TABLE
    for byte in data:
        state = table[state ^ byte]
    return state ^ _CRC8_XOROUT


def _crc_id_bytes(frame_id: int, is_extended_id: bool) -> bytes:
    return frame_id.to_bytes(4 if is_extended_id else 2, "little")


def _crc_seed(frame_id: int, is_extended_id: bool) -> int:
    """The CRC register after the frame ID bytes (computed once per message)."""
    state = _CRC8_INIT
    for byte in _crc_id_bytes(frame_id, is_extended_id):
        state = _CRC8_TABLE[state ^ byte]
    return state


def next_alive(counter: int, modulus: int = 16) -> int:
    """The alive counter value after ``counter`` (rolling 0 .. modulus-1)."""
    return (counter + 1) % modulus


def alive_delta(previous: int, current: int, modulus: int = 16) -> int:
    """How far the counter advanced from ``previous`` to ``current`` (0 = repeat, 1 = good)."""
    return (current - previous) % modulus


# --------------------------------------------------------------------------- metadata


@dataclass(frozen=True, slots=True)
class SignalInfo:
    """One signal's layout and meaning, as the DBC declares it."""

    name: str
    start: int
    """DBC start bit (LSB for little-endian, MSB in sawtooth numbering for big-endian)."""
    length: int
    byte_order: Literal["little_endian", "big_endian"]
    is_signed: bool
    is_float: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    raw_minimum: float
    """Smallest raw value a valid frame may carry (derived from ``minimum``)."""
    raw_maximum: float
    """Largest raw value a valid frame may carry (derived from ``maximum``)."""
    unit: str
    comment: str
    choices: Mapping[int, str]
    """Value table (VAL_): raw value to name; empty if none."""
    receivers: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class MessageInfo:
    """One message's identity, timing and signals, as the DBC declares them."""

    name: str
    frame_id: int
    is_extended_id: bool
    length: int
    """DLC in bytes."""
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    cycle_time_ms: int | None
    """``GenMsgCycleTime``: the sender's period."""
    timeout_ms: int | None
    """``RxTimeoutMs``: after this long without a valid frame the receiver acts."""
    comment: str
    signals: tuple[SignalInfo, ...]
    alive_signal: str | None
    checksum_signal: str | None

    @property
    def cycle_time_ns(self) -> int | None:
        """``cycle_time_ms`` in integer nanoseconds."""
        return None if self.cycle_time_ms is None else self.cycle_time_ms * 1_000_000

    @property
    def timeout_ns(self) -> int | None:
        """``timeout_ms`` in integer nanoseconds."""
        return None if self.timeout_ms is None else self.timeout_ms * 1_000_000

    @property
    def signal_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.signals)

    def signal(self, name: str) -> SignalInfo:
        """The signal called ``name``; ``KeyError`` if there is none."""
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(f"message {self.name} has no signal {name!r}")


# --------------------------------------------------------------------------- layout analysis


_ConvKind = Literal["identity", "linear_int", "linear"]


@dataclass(frozen=True, slots=True)
class _Field:
    """Where a signal's raw bits live and how raw and physical values relate."""

    info: SignalInfo
    big_endian: bool
    lsb: int
    """Bit position of the raw value's LSB in the payload as one integer: little-endian
    payload integer for Intel signals, big-endian payload integer for Motorola signals."""
    mask: int
    kind: _ConvKind
    scale: float
    offset: float
    raw_lo: float
    raw_hi: float
    field_lo: float
    field_hi: float


def _conversion_kind(scale: float, offset: float, is_float: bool) -> _ConvKind:
    # Mirrors cantools.database.conversion.BaseConversion.factory, whose choice decides
    # whether a decoded value is an int or a float and how encoding rounds.
    if scale == 1 and offset == 0:
        return "identity"
    if float(scale).is_integer() and float(offset).is_integer() and not is_float:
        return "linear_int"
    return "linear"


def _to_raw(kind: _ConvKind, scale: float, offset: float, is_float: bool, value: float) -> float:
    """Physical to raw exactly as the generated encoder does (and as cantools does)."""
    if kind == "identity":
        return value if is_float else round(value)
    if kind == "linear_int":
        shifted = value - offset
        quotient, remainder = divmod(shifted, scale)
        return round(quotient) if remainder == 0 else round(shifted / scale)
    raw = (value - offset) / scale
    return raw if is_float else round(raw)


def _bit_position(sig: Signal, length_bytes: int, msg_name: str) -> tuple[bool, int]:
    if sig.byte_order == "little_endian":
        lsb = sig.start
        if lsb + sig.length > 8 * length_bytes:
            raise DbcError(f"{msg_name}.{sig.name} does not fit in {length_bytes} bytes")
        return False, lsb
    msb_byte, msb_bit = divmod(sig.start, 8)
    msb = (length_bytes - 1 - msb_byte) * 8 + msb_bit
    lsb = msb - (sig.length - 1)
    if msb_byte >= length_bytes or lsb < 0:
        raise DbcError(f"{msg_name}.{sig.name} does not fit in {length_bytes} bytes")
    return True, lsb


def _comment_text(comment: object) -> str:
    if comment is None:
        return ""
    if isinstance(comment, str):
        return comment
    if isinstance(comment, Mapping):
        return str(next(iter(comment.values()), ""))
    return str(comment)


def _attribute(msg: Message, name: str) -> int | None:
    dbc = msg.dbc
    if dbc is None or name not in dbc.attributes:
        return None
    value = dbc.attributes[name].value
    return int(value) if value not in (None, "") else None


def _analyse_signal(msg: Message, sig: Signal) -> _Field:
    where = f"{msg.name}.{sig.name}"
    if sig.is_multiplexer or sig.multiplexer_ids:
        raise DbcError(f"{where}: multiplexed signals are not supported")
    conv = sig.conversion
    is_float = bool(conv.is_float)
    if is_float and sig.length not in (32, 64):
        raise DbcError(f"{where}: IEEE float signals must be 32 or 64 bits long")
    if sig.length < 1 or sig.length > 64:
        raise DbcError(f"{where}: length {sig.length} is outside 1..64")
    scale, offset = conv.scale, conv.offset
    if scale == 0:
        raise DbcError(f"{where}: scale 0")
    kind = _conversion_kind(scale, offset, is_float)
    if kind == "linear_int":
        scale, offset = int(scale), int(offset)
    big_endian, lsb = _bit_position(sig, msg.length, msg.name)

    if is_float:
        field_lo, field_hi = -math.inf, math.inf
    elif sig.is_signed:
        field_lo, field_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        field_lo, field_hi = 0, (1 << sig.length) - 1

    # The raw range a valid frame may carry: exactly the raw values that encoding a physical
    # value inside [minimum, maximum] produces (rounding is monotonic, so the rounded bounds).
    # Encoding and the receive check both compare raw values against it, so whatever we
    # encode passes our own check, and a received value off the DBC range by more than half a
    # resolution step is rejected.
    raw_a: float = field_lo if scale > 0 else field_hi
    raw_b: float = field_hi if scale > 0 else field_lo
    if sig.minimum is not None:
        raw_a = _to_raw(kind, scale, offset, is_float, sig.minimum)
    if sig.maximum is not None:
        raw_b = _to_raw(kind, scale, offset, is_float, sig.maximum)
    raw_lo, raw_hi = min(raw_a, raw_b), max(raw_a, raw_b)
    # A range written at the field's limit may land a hair outside it after the decimal text
    # went through float arithmetic (fields wider than 53 bits): clamp that, refuse the rest.
    slack = 1e-9 * max(abs(raw_lo), abs(raw_hi), 1.0)
    if field_lo - slack <= raw_lo < field_lo:
        raw_lo = field_lo
    if field_hi < raw_hi <= field_hi + slack:
        raw_hi = field_hi
    if raw_lo < field_lo or raw_hi > field_hi:
        raise DbcError(
            f"{where}: range [{sig.minimum}, {sig.maximum}] needs raw values "
            f"{raw_lo}..{raw_hi}, which {sig.length} bits cannot hold"
        )
    choices = {int(k): str(v) for k, v in (sig.choices or {}).items()}
    for raw in choices:
        if not raw_lo <= raw <= raw_hi:
            raise DbcError(f"{where}: value table entry {raw} lies outside the signal's range")

    info = SignalInfo(
        name=sig.name,
        start=sig.start,
        length=sig.length,
        byte_order="big_endian" if big_endian else "little_endian",
        is_signed=bool(sig.is_signed),
        is_float=is_float,
        scale=scale,
        offset=offset,
        minimum=sig.minimum,
        maximum=sig.maximum,
        raw_minimum=raw_lo,
        raw_maximum=raw_hi,
        unit=sig.unit or "",
        comment=_comment_text(sig.comment),
        choices=MappingProxyType(choices),
        receivers=tuple(sig.receivers or ()),
    )
    return _Field(
        info=info,
        big_endian=big_endian,
        lsb=lsb,
        mask=(1 << sig.length) - 1,
        kind=kind,
        scale=scale,
        offset=offset,
        raw_lo=raw_lo,
        raw_hi=raw_hi,
        field_lo=field_lo,
        field_hi=field_hi,
    )


def _byte_slot(f: _Field, length_bytes: int) -> tuple[int, int] | None:
    """(byte index, shift) if the field lies inside one byte, else None."""
    byte = length_bytes - 1 - f.lsb // 8 if f.big_endian else f.lsb // 8
    shift = f.lsb % 8
    if shift + f.info.length > 8:
        return None
    return byte, shift


# --------------------------------------------------------------------------- code generation


RxResult: TypeAlias = tuple[FrameError | None, Values | None]
"""``(error, values)`` of :meth:`RxChecker.decode_checked`."""

_PackFn: TypeAlias = Callable[[Mapping[str, float]], int]
_FrameFn: TypeAlias = Callable[[Mapping[str, float], int], bytes]
_DecodeFn: TypeAlias = Callable[[FrameData], Values]
_RxFn: TypeAlias = Callable[[FrameData, dict[int, int]], RxResult]
_CrcFn: TypeAlias = Callable[[FrameData], int]

_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")


def _f32_from_bits(bits: int) -> float:
    return cast(float, _F32.unpack(_U32.pack(bits))[0])


def _f64_from_bits(bits: int) -> float:
    return cast(float, _F64.unpack(_U64.pack(bits))[0])


def _f32_to_bits(value: float) -> int:
    return cast(int, _U32.unpack(_F32.pack(value))[0])


def _f64_to_bits(value: float) -> int:
    return cast(int, _U64.unpack(_F64.pack(value))[0])


# Results that carry no values are shared, never rebuilt per frame (the last two are
# RESULT_UNKNOWN_ID and RESULT_WRONG_DLC, for callers of RxChecker.inline_parts).
_RESULT_BAD_CHECKSUM: Final[RxResult] = (FrameError.BAD_CHECKSUM, None)
_RESULT_OUT_OF_RANGE: Final[RxResult] = (FrameError.OUT_OF_RANGE, None)
_RESULT_ALIVE_REPEAT: Final[RxResult] = (FrameError.ALIVE_REPEAT, None)
_RESULT_UNKNOWN_ID: Final[RxResult] = (FrameError.UNKNOWN_ID, None)
_RESULT_WRONG_DLC: Final[RxResult] = (FrameError.WRONG_DLC, None)


RESULT_UNKNOWN_ID: Final = _RESULT_UNKNOWN_ID
"""``decode_checked``'s result for an unknown ID (or the wrong standard/extended format)."""
RESULT_WRONG_DLC: Final = _RESULT_WRONG_DLC
"""``decode_checked``'s result for a payload of the wrong length."""


class _Generator:
    """Writes and compiles the specialised functions of one message.

    Constants enter the source as literals only when they are ints, finite floats or strs
    (whose ``repr`` is an exact literal); anything else goes through the namespace.
    """

    def __init__(
        self, msg_name: str, frame_id: int, is_extended_id: bool, length: int, fields: list[_Field]
    ) -> None:
        self.msg_name = msg_name
        self.frame_id = frame_id
        self.length = length
        self.fields = fields
        self.crc_seed = _crc_seed(frame_id, is_extended_id)
        self.ns: dict[str, Any] = {
            "__builtins__": {"int": int, "float": float, "round": round, "divmod": divmod},
            "_T": _CRC8_TABLE,
            "_f32_from_bits": _f32_from_bits,
            "_f64_from_bits": _f64_from_bits,
            "_f32_to_bits": _f32_to_bits,
            "_f64_to_bits": _f64_to_bits,
            "_BAD": _RESULT_BAD_CHECKSUM,
            "_OOR": _RESULT_OUT_OF_RANGE,
            "_REPEAT": _RESULT_ALIVE_REPEAT,
            "_SKIP": FrameError.ALIVE_SKIP,
            "_range_error": self._range_error,
            "_value_error": self._value_error,
            "_missing": self._missing,
            "KeyError": KeyError,
            "_CONVERSION_ERRORS": (TypeError, ValueError, ArithmeticError, struct.error),
        }
        self._n_consts = 0

    # ---- helpers

    def _range_error(self, sig: str, value: object) -> EncodeError:
        f = next(f for f in self.fields if f.info.name == sig)
        return EncodeError(
            f"{self.msg_name}.{sig}: {value!r} is outside the DBC range "
            f"[{f.info.minimum}, {f.info.maximum}] (raw {f.raw_lo}..{f.raw_hi})"
        )

    def _value_error(self, exc: BaseException) -> EncodeError:
        return EncodeError(f"{self.msg_name}: a value cannot be encoded ({exc!r})")

    def _missing(self, exc: KeyError) -> EncodeError:
        return EncodeError(f"{self.msg_name}: missing signal {exc}")

    def lit(self, value: object) -> str:
        if type(value) is int:
            return f"({value})"
        if type(value) is float and math.isfinite(value):
            return f"({value!r})"
        if type(value) is str:
            return repr(value)
        self._n_consts += 1
        key = f"_C{self._n_consts}"
        self.ns[key] = value
        return key

    def _compile(self, fn_name: str, lines: list[str], as_name: str | None = None) -> Any:
        """Compile and return ``fn_name``. ``as_name``: a function compiled after the codec
        was built (a sender): into a copy of the namespace, so the shared one is never
        written once the codec may be in use."""
        src = "\n".join(lines) + "\n"
        code = compile(src, f"<can_codec {self.msg_name}.{as_name or fn_name}>", "exec")
        ns = self.ns if as_name is None else dict(self.ns)
        exec(code, ns)
        return ns[fn_name]

    # ---- decode

    def _read_payload(self, fields: list[_Field]) -> list[str]:
        lines = []
        if any(not f.big_endian for f in fields):
            lines.append("    x = int.from_bytes(d, 'little')")
        if any(f.big_endian for f in fields):
            lines.append("    b = int.from_bytes(d, 'big')")
        return lines

    def _extract(self, i: int, f: _Field) -> list[str]:
        src = "b" if f.big_endian else "x"
        if f.lsb == 0:
            expr = f"{src} & {f.mask}" if f.info.length < 8 * self.length else src
        elif f.lsb + f.info.length >= 8 * self.length:
            expr = f"{src} >> {f.lsb}"
        else:
            expr = f"{src} >> {f.lsb} & {f.mask}"
        lines = [f"    r{i} = {expr}"]
        if f.info.is_float:
            conv = "_f32_from_bits" if f.info.length == 32 else "_f64_from_bits"
            lines.append(f"    r{i} = {conv}(r{i})")
        elif f.info.is_signed:
            lines.append(f"    r{i} -= (r{i} & {1 << (f.info.length - 1)}) << 1")
        return lines

    def _physical(self, i: int, f: _Field) -> str:
        # The same arithmetic as cantools' raw_to_scaled: raw * scale + offset.
        # "+ 0" changes nothing but the sign of a zero, which only a negative scale makes.
        if f.kind == "identity":
            return f"r{i}"
        product = f"r{i} * {self.lit(f.scale)}"
        if f.offset == 0 and not (f.scale < 0 and f.kind == "linear"):
            return product
        return f"{product} + {self.lit(f.offset)}"

    def _range_test(self, i: int, f: _Field) -> str | None:
        lo, hi = self.lit(f.raw_lo), self.lit(f.raw_hi)
        if f.info.is_float:
            return f"not {lo} <= r{i} <= {hi}"  # also rejects NaN
        parts = []
        if f.raw_lo > f.field_lo:
            parts.append(f"r{i} < {lo}")
        if f.raw_hi < f.field_hi:
            parts.append(f"r{i} > {hi}")
        return " or ".join(parts) if parts else None

    def _dict_literal(self, fields: list[_Field]) -> str:
        items = ", ".join(f"{f.info.name!r}: {self._physical(i, f)}" for i, f in enumerate(fields))
        return "{" + items + "}"

    def _crc_lines(self, crc_byte: int, source: str) -> list[str]:
        lines = []
        state = str(self.crc_seed)
        for k in range(self.length):
            if k != crc_byte:
                lines.append(f"    c = _T[{state} ^ {source}[{k}]]")
                state = "c"
        lines.append(f"    c = {state} ^ {_CRC8_XOROUT}")
        return lines

    def decoder(self) -> _DecodeFn:
        fields = self.fields
        lines = ["def decode(d):", *self._read_payload(fields)]
        for i, f in enumerate(fields):
            lines += self._extract(i, f)
        lines.append(f"    return {self._dict_literal(fields)}")
        return cast(_DecodeFn, self._compile("decode", lines))

    def crc(self, crc_byte: int) -> _CrcFn:
        lines = ["def crc(d, _T=_T):", *self._crc_lines(crc_byte, "d"), "    return c"]
        return cast(_CrcFn, self._compile("crc", lines))

    def receiver(self, crc_byte: int | None, alive: tuple[int, int, int] | None) -> _RxFn:
        """CRC → alive counter read (state updated) → extraction and range → counter verdict.

        ``alive`` is (byte index, shift, mask). ``last`` maps frame ID to the last counter.
        """
        fields = self.fields
        lines = ["def rx(d, last, _T=_T):"]
        if crc_byte is not None:
            lines += self._crc_lines(crc_byte, "d")
            lines += [f"    if c != d[{crc_byte}]:", "        return _BAD"]
        if alive is not None:
            byte, shift, mask = alive
            read = f"d[{byte}] >> {shift}" if shift else f"d[{byte}]"
            if shift + mask.bit_length() < 8:
                read += f" & {mask}"
            lines += [
                f"    a = {read}",
                f"    p = last.get({self.frame_id})",
                f"    last[{self.frame_id}] = a",
            ]
        lines += self._read_payload(fields)
        tests = []
        for i, f in enumerate(fields):
            lines += self._extract(i, f)
            test = self._range_test(i, f)
            if test is not None:
                tests.append(test)
        if tests:
            lines += ["    if " + " or ".join(tests) + ":", "        return _OOR"]
        values = self._dict_literal(fields)
        if alive is not None:
            mask = alive[2]
            lines += [
                f"    if p is not None and a != (p + 1) & {mask}:",
                "        if a == p:",
                "            return _REPEAT",
                f"        return (_SKIP, {values})",
            ]
        lines.append(f"    return (None, {values})")
        return cast(_RxFn, self._compile("rx", lines))

    # ---- encode

    def _encode_one(self, i: int, f: _Field, arg: int | None = None) -> list[str]:
        name = f.info.name
        is_float = f.info.is_float
        lo, hi = self.lit(f.raw_lo), self.lit(f.raw_hi)
        target = "b" if f.big_endian else "x"
        shift = f" << {f.lsb}" if f.lsb else ""
        fail = f"raise _range_error({name!r}, v)"
        # the value: from the mapping, or (a sender) its positional argument
        lines = [f"        v = values[{name!r}]" if arg is None else f"        v = a{arg}"]
        if (
            f.kind == "identity"
            and not is_float
            and f.info.length == 1
            and (f.raw_lo, f.raw_hi)
            == (
                0,
                1,
            )
        ):
            # A flag: 0 and 1 (and True/False, 0.0/1.0) straight through, anything else
            # through cantools' rounding and the range check.
            return [
                *lines,
                "        if v == 1:",
                f"            {target} |= {1 << f.lsb}",
                "        elif v != 0:",
                "            r = round(v)",
                "            if r == 1:",
                f"                {target} |= {1 << f.lsb}",
                "            elif r != 0:",
                f"                {fail}",
            ]
        if f.kind == "identity":
            if is_float:
                lines.append("        r = v")
            else:
                lines += ["        r = v if v.__class__ is int else round(v)"]
        elif f.kind == "linear_int":
            scale = self.lit(f.scale)
            t = "v"
            if f.offset != 0:
                lines.append(f"        t = v - {self.lit(f.offset)}")
                t = "t"
            # For a float, divmod's remainder is 0 exactly when the quotient is an integral
            # float equal to t / scale (fmod is exact; the division is correctly rounded), so
            # both branches are round(t / scale): a float takes it without the divmod.
            lines += [
                f"        if {t}.__class__ is float:",
                f"            r = round({t} / {scale})",
                "        else:",
                f"            q, m = divmod({t}, {scale})",
                f"            r = round(q) if m == 0 else round({t} / {scale})",
            ]
        else:
            offset = "v" if f.offset == 0 else f"(v - {self.lit(f.offset)})"
            expr = f"{offset} / {self.lit(f.scale)}"
            lines.append(f"        r = {expr}" if is_float else f"        r = round({expr})")
        # Both bounds always, for floats (NaN fails the chain) and ints alike: a raw value
        # outside the field would otherwise be masked silently.
        lines += [f"        if not {lo} <= r <= {hi}:", f"            {fail}"]
        if is_float:
            conv = "_f32_to_bits" if f.info.length == 32 else "_f64_to_bits"
            lines.append(f"        r = {conv}(r)")
        placed = f"(r & {f.mask})" if f.info.is_signed else "r"
        lines.append(f"        {target} |= {placed}{shift}")
        return lines

    def _encode_body(
        self, fields: list[_Field], start: str, args: list[int] | None = None
    ) -> list[str]:
        lines = [f"    x = {start}"]
        big = any(f.big_endian for f in fields)
        if big:
            lines.append("    b = 0")
        lines.append("    try:")
        for i, f in enumerate(fields):
            lines += self._encode_one(i, f, None if args is None else args[i])
        if not fields:
            lines.append("        pass")
        lines += [
            "    except KeyError as e:",
            "        raise _missing(e) from None",
            "    except _CONVERSION_ERRORS as e:",
            "        raise _value_error(e) from None",
        ]
        if big:
            lines.append(f"    x |= int.from_bytes(b.to_bytes({self.length}, 'big'), 'little')")
        return lines

    def packer(self) -> _PackFn:
        """Every signal, laid out as cantools does; the little-endian payload integer."""
        lines = ["def pack(values):", *self._encode_body(self.fields, "0"), "    return x"]
        return cast(_PackFn, self._compile("pack", lines))

    def _frame_lines(
        self,
        framed: list[_Field],
        alive_pos: int | None,
        crc_byte: int | None,
        args: list[int] | None,
    ) -> list[str]:
        """The body of :meth:`framer` (the frame bytes in ``d``)."""
        start = f"alive << {alive_pos}" if alive_pos is not None else "0"
        lines = self._encode_body(framed, start, args)
        if crc_byte is None:
            lines.append(f"    d = x.to_bytes({self.length}, 'little')")
        else:
            lines.append(f"    d = x.to_bytes({self.length}, 'little')")
            lines += self._crc_lines(crc_byte, "d")
            lines.append(f"    d = (x | c << {8 * crc_byte}).to_bytes({self.length}, 'little')")
        return lines

    def framer(self, framed: list[_Field], alive_pos: int | None, crc_byte: int | None) -> _FrameFn:
        """The framed signals, the given alive counter, the CRC computed: the frame bytes."""
        lines = [
            "def frame(values, alive, _T=_T):",
            *self._frame_lines(framed, alive_pos, crc_byte, None),
            "    return d",
        ]
        return cast(_FrameFn, self._compile("frame", lines))

    def sender_factory(
        self,
        framed: list[_Field],
        alive_pos: int | None,
        crc_byte: int | None,
        alive_mask: int,
        order: tuple[str, ...],
    ) -> Callable[[dict[str, int], str], Callable[..., bytes]]:
        """``make_sender(counters, name)``: a ``send(a0, a1, ...)`` whose arguments are the
        framed signals in ``order`` (a permutation of them) and that does what
        :meth:`TxSequencer.encode` does with ``framer``'s function — the counter of ``name``
        read from ``counters``, the same lines as ``frame`` (only where each ``v`` comes
        from differs), the counter advanced after a frame was made — in one call."""
        args = [order.index(f.info.name) for f in framed]
        params = "".join(f"a{k}, " for k in range(len(order)))
        body = [
            "    alive = _get(_name, 0)",
            *self._frame_lines(framed, alive_pos, crc_byte, args),
            f"    _counters[_name] = (alive + 1) & {alive_mask}",
            "    return d",
        ]
        lines = [
            "def make_sender(_counters, _name):",
            "    _get = _counters.get",
            f"    def send({params}*, _T=_T):",
            *("    " + line for line in body),
            "    return send",
        ]
        return cast(
            Callable[[dict[str, int], str], Callable[..., bytes]],
            self._compile("make_sender", lines, as_name="send"),
        )


# --------------------------------------------------------------------------- per-message codec


@dataclass(frozen=True, slots=True)
class _MessageCodec:
    info: MessageInfo
    frame_id: int
    is_extended_id: bool
    length: int
    pack: _PackFn
    frame: _FrameFn
    sender_factory: Callable[[tuple[str, ...]], _SenderFactory]
    """For an order of :attr:`user_names`: ``make_sender(counters, name)`` (see
    :meth:`_Generator.sender_factory`; compiled once per order)."""
    decode: _DecodeFn
    rx: _RxFn
    crc: _CrcFn | None
    alive_mask: int
    """0 for a message without alive counter (the counter then stays 0)."""
    all_names: frozenset[str]
    user_names: frozenset[str]
    """Signals a :class:`TxSequencer` caller supplies: all but the alive counter and CRC."""
    user_order: tuple[str, ...]
    """:attr:`user_names` in DBC order (the default arguments of a sender)."""


_SenderFactory: TypeAlias = Callable[[dict[str, int], str], Callable[..., bytes]]


def _cached_sender_factories(
    gen: _Generator,
    framed: list[_Field],
    alive_pos: int | None,
    crc_byte: int | None,
    alive_mask: int,
) -> Callable[[tuple[str, ...]], _SenderFactory]:
    # the DBC order now (what the drivers and nodes use); any other order at its first use
    order = tuple(f.info.name for f in framed)
    cache = {order: gen.sender_factory(framed, alive_pos, crc_byte, alive_mask, order)}

    def factory(order: tuple[str, ...]) -> _SenderFactory:
        made = cache.get(order)
        if made is None:
            made = gen.sender_factory(framed, alive_pos, crc_byte, alive_mask, order)
            cache[order] = made
        return made

    return factory


RxEntry: TypeAlias = "_MessageCodec"
"""One message's codec as :meth:`RxChecker.inline_parts` hands it out (``is_extended_id``,
``length``, ``rx``)."""


def _build_message(msg: Message) -> _MessageCodec:
    if msg.is_container:
        raise DbcError(f"{msg.name}: container messages are not supported")
    if msg.is_multiplexed():
        raise DbcError(f"{msg.name}: multiplexed messages are not supported")
    limit = _MAX_EXTENDED_ID if msg.is_extended_frame else _MAX_STANDARD_ID
    if not 0 <= msg.frame_id <= limit:
        raise DbcError(f"{msg.name}: frame ID {msg.frame_id:#x} out of range")
    fields = [_analyse_signal(msg, s) for s in msg.signals]
    by_name = {f.info.name: f for f in fields}
    if len(by_name) != len(fields):
        raise DbcError(f"{msg.name}: duplicate signal names")

    alive = by_name.get(ALIVE_SIGNAL)
    alive_slot: tuple[int, int, int] | None = None
    if alive is not None:
        slot = _byte_slot(alive, msg.length)
        if (
            slot is None
            or alive.kind != "identity"
            or alive.info.is_signed
            or alive.info.is_float
            or alive.raw_lo != 0
            or alive.raw_hi != alive.mask
        ):
            raise DbcError(
                f"{msg.name}.{ALIVE_SIGNAL}: must be an unsigned, unscaled counter over its "
                "whole raw range inside one byte"
            )
        alive_slot = (slot[0], slot[1], alive.mask)
    crc = by_name.get(CHECKSUM_SIGNAL)
    crc_byte: int | None = None
    if crc is not None:
        slot = _byte_slot(crc, msg.length)
        if (
            slot is None
            or slot[1] != 0
            or crc.info.length != 8
            or crc.kind != "identity"
            or crc.info.is_signed
            or crc.info.is_float
            or crc.raw_lo != 0
            or crc.raw_hi != 255
        ):
            raise DbcError(f"{msg.name}.{CHECKSUM_SIGNAL}: must be one whole unsigned byte")
        crc_byte = slot[0]

    info = MessageInfo(
        name=msg.name,
        frame_id=msg.frame_id,
        is_extended_id=bool(msg.is_extended_frame),
        length=msg.length,
        senders=tuple(msg.senders or ()),
        receivers=tuple(sorted({r for f in fields for r in f.info.receivers})),
        cycle_time_ms=msg.cycle_time or _attribute(msg, _CYCLE_ATTRIBUTE) or None,
        timeout_ms=_attribute(msg, _TIMEOUT_ATTRIBUTE) or None,
        comment=_comment_text(msg.comment),
        signals=tuple(f.info for f in fields),
        alive_signal=ALIVE_SIGNAL if alive is not None else None,
        checksum_signal=CHECKSUM_SIGNAL if crc is not None else None,
    )
    gen = _Generator(msg.name, msg.frame_id, info.is_extended_id, msg.length, fields)
    framed = [f for f in fields if f is not alive and f is not crc]
    alive_pos = None if alive_slot is None else 8 * alive_slot[0] + alive_slot[1]
    all_names = frozenset(by_name)
    alive_mask = alive.mask if alive is not None else 0
    return _MessageCodec(
        info=info,
        frame_id=msg.frame_id,
        is_extended_id=info.is_extended_id,
        length=msg.length,
        pack=gen.packer(),
        frame=gen.framer(framed, alive_pos, crc_byte),
        sender_factory=_cached_sender_factories(gen, framed, alive_pos, crc_byte, alive_mask),
        decode=gen.decoder(),
        rx=gen.receiver(crc_byte, alive_slot),
        crc=gen.crc(crc_byte) if crc_byte is not None else None,
        alive_mask=alive_mask,
        all_names=all_names,
        user_names=all_names - {ALIVE_SIGNAL, CHECKSUM_SIGNAL},
        user_order=tuple(f.info.name for f in framed),
    )


# --------------------------------------------------------------------------- public API


class FrameCodec:
    """Encoder/decoder for every message of one DBC. Immutable; share it freely.

    Values are plain numbers in the DBC's physical units (ints where the DBC scaling is
    integral, floats otherwise, exactly as cantools returns them with
    ``decode_choices=False``); value tables are metadata (:attr:`SignalInfo.choices`).
    Encoding accepts numbers only (no choice names) and checks every value against its DBC
    range after rounding to the signal's resolution.
    """

    __slots__ = ("_by_id", "_by_name", "_database", "_messages")

    def __init__(self, database: Database) -> None:
        codecs = [_build_message(m) for m in database.messages]
        by_name = {c.info.name: c for c in codecs}
        if len(by_name) != len(codecs):
            raise DbcError("duplicate message names")
        by_id = {c.frame_id: c for c in codecs}
        if len(by_id) != len(codecs):
            raise DbcError("duplicate frame IDs")
        self._database = database
        self._by_name: Final = by_name
        self._by_id: Final = by_id
        self._messages: Final = tuple(c.info for c in sorted(codecs, key=lambda c: c.frame_id))

    @classmethod
    def from_dbc(cls, path: str | os.PathLike[str]) -> FrameCodec:
        """Load a DBC file (cantools, strict layout checks) and build the codec."""
        try:
            database = cantools.database.load_file(os.fspath(path), database_format="dbc")
        except (OSError, CantoolsError) as exc:
            raise DbcError(f"{os.fspath(path)}: {exc}") from exc
        if not isinstance(database, Database):
            raise DbcError(f"{os.fspath(path)}: not a CAN database")
        return cls(database)

    @classmethod
    def from_database(cls, database: Database) -> FrameCodec:
        return cls(database)

    # ---- metadata

    @property
    def database(self) -> Database:
        """The cantools database the codec was built from (for tools and tests)."""
        return self._database

    @property
    def messages(self) -> tuple[MessageInfo, ...]:
        """Every message, in ID (priority) order."""
        return self._messages

    def message(self, name: str) -> MessageInfo:
        return self._codec(name).info

    def message_by_id(self, frame_id: int) -> MessageInfo:
        try:
            return self._by_id[frame_id].info
        except KeyError:
            raise KeyError(f"no message with frame ID {frame_id:#x}") from None

    def frame_id(self, name: str) -> int:
        return self._codec(name).frame_id

    def user_signals(self, name: str) -> tuple[str, ...]:
        """The signals a sender supplies (all but ``AliveCounter`` and ``Crc8``), in DBC
        order: the arguments of :meth:`TxSequencer.sender`'s function."""
        return self._codec(name).user_order

    def name_of(self, frame_id: int) -> str:
        return self.message_by_id(frame_id).name

    def _codec(self, name: str) -> _MessageCodec:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"no message named {name!r}") from None

    # ---- encode

    def pack(self, name: str, values: Mapping[str, float]) -> bytes:
        """Lay out every signal (alive counter and CRC included, as given) exactly as
        cantools' ``encode_message`` does. No CRC is computed: this is the layout primitive.

        Raises :class:`EncodeError` for a missing, unknown, non-numeric or out-of-range value.
        """
        c = self._codec(name)
        if len(values) != len(c.all_names):
            _wrong_keys(c, values, c.all_names)
        return c.pack(values).to_bytes(c.length, "little")

    def encode(self, name: str, values: Mapping[str, float]) -> bytes:
        """A complete frame from the caller's signals, ``AliveCounter`` included; the CRC is
        computed (a ``Crc8`` in ``values`` is ignored).

        The sending side that owns the counter uses :class:`TxSequencer` instead.
        """
        c = self._codec(name)
        alive = 0
        if c.alive_mask:
            value = values.get(ALIVE_SIGNAL)
            if type(value) is not int or not 0 <= value <= c.alive_mask:
                raise EncodeError(
                    f"{name}.{ALIVE_SIGNAL}: {value!r} is not an integer 0..{c.alive_mask}"
                )
            alive = value
        n = len(values) - (ALIVE_SIGNAL in values) - (CHECKSUM_SIGNAL in values)
        if n != len(c.user_names):
            _wrong_keys(c, values, c.all_names)
        return c.frame(values, alive)

    # ---- decode

    def decode(self, frame_id: int, data: FrameData) -> Values:
        """Every signal of the frame, unchecked (no CRC, range or counter check), exactly as
        cantools' ``decode_message(..., decode_choices=False)``.

        Raises :class:`DecodeError` for an unknown ID or a wrong length. Frames from the bus
        go through :meth:`RxChecker.decode_checked`, which never raises.
        """
        c = self._by_id.get(frame_id)
        if c is None:
            raise DecodeError(f"unknown frame ID {frame_id:#x}")
        if len(data) != c.length:
            raise DecodeError(f"{c.info.name}: {len(data)} bytes instead of {c.length}")
        return c.decode(data)

    def checksum(self, frame_id: int, data: FrameData) -> int:
        """The CRC the frame should carry (its own CRC byte is skipped). Raises
        :class:`DecodeError` for an unknown ID, a wrong length or a message without CRC."""
        c = self._by_id.get(frame_id)
        if c is None:
            raise DecodeError(f"unknown frame ID {frame_id:#x}")
        if c.crc is None:
            raise DecodeError(f"{c.info.name} has no {CHECKSUM_SIGNAL}")
        if len(data) != c.length:
            raise DecodeError(f"{c.info.name}: {len(data)} bytes instead of {c.length}")
        return c.crc(data)

    def check_static(
        self, frame_id: int, data: FrameData, is_extended_id: bool = False
    ) -> FrameError | None:
        """The stateless checks (ID, DLC, CRC, range), no alive counter. Never raises."""
        c = self._by_id.get(frame_id)
        if c is None or c.is_extended_id != is_extended_id:
            return FrameError.UNKNOWN_ID
        if len(data) != c.length:
            return FrameError.WRONG_DLC
        return c.rx(data, {})[0]


def _wrong_keys(c: _MessageCodec, values: Mapping[str, object], allowed: frozenset[str]) -> None:
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise EncodeError(f"{c.info.name}: unknown signal(s) {', '.join(unknown)}")
    missing = sorted(allowed - set(values))
    raise EncodeError(f"{c.info.name}: missing signal(s) {', '.join(missing)}")


class TxSequencer:
    """The sending side of one node: owns each message's alive counter.

    :meth:`encode` takes every signal except ``AliveCounter`` and ``Crc8`` and returns the
    complete frame; each message's counter starts at 0 and advances by one per frame.
    """

    __slots__ = ("_by_name", "_counters")

    def __init__(self, codec: FrameCodec) -> None:
        self._by_name = codec._by_name
        self._counters: dict[str, int] = {}

    def encode(self, name: str, values: Mapping[str, float]) -> bytes:
        """The next frame of ``name``. Raises :class:`EncodeError` for a missing, unknown,
        non-numeric or out-of-range value (the counter then does not advance)."""
        c = self._by_name.get(name)
        if c is None:
            raise KeyError(f"no message named {name!r}")
        if len(values) != len(c.user_names):
            _wrong_keys(c, values, c.user_names)
        alive = self._counters.get(name, 0)
        data = c.frame(values, alive)
        self._counters[name] = (alive + 1) & c.alive_mask
        return data

    def sender(self, name: str, signals: Iterable[str] | None = None) -> Callable[..., bytes]:
        """The next frame of ``name`` from positional values: a function of the signals
        ``signals`` (every signal of :meth:`FrameCodec.user_signals`, each once, in any
        order; default: that order) that returns exactly what :meth:`encode` returns for
        the same values as a mapping, and advances the same counter (:meth:`next_counter`
        and :meth:`reset` see it). No mapping is built or looked up per frame: the hot-path
        form of :meth:`encode`. Raises :class:`EncodeError` as :meth:`encode` does (the
        counter then does not advance); a wrong number of values is a ``TypeError``. A
        ``signals`` that is not the message's set raises :class:`EncodeError` here."""
        c = self._by_name.get(name)
        if c is None:
            raise KeyError(f"no message named {name!r}")
        order = c.user_order if signals is None else tuple(signals)
        if len(order) != len(c.user_order) or set(order) != c.user_names:
            raise EncodeError(
                f"{name}: the sender's signals {order} are not the message's {c.user_order}"
            )
        return c.sender_factory(order)(self._counters, name)

    def next_counter(self, name: str) -> int:
        """The alive counter the next frame of ``name`` will carry."""
        if name not in self._by_name:
            raise KeyError(f"no message named {name!r}")
        return self._counters.get(name, 0)

    def reset(self, name: str | None = None) -> None:
        """Restart one message's counter (or all) at 0, as after a node reboot."""
        if name is None:
            self._counters.clear()
        else:
            self._counters.pop(name, None)


class RxChecker:
    """The receiving side: classifies each frame, tracking one alive counter per ID.

    Check order: unknown ID (or wrong standard/extended format) → wrong DLC → bad CRC →
    out of range → alive counter. Every frame whose CRC is good updates the counter state
    (an out-of-range one too), so one lost frame costs one ``ALIVE_SKIP``, not a stream of
    them. The first frame after construction or :meth:`reset` is accepted whatever its
    counter.
    """

    __slots__ = ("_by_id", "_last")

    def __init__(self, codec: FrameCodec) -> None:
        self._by_id = codec._by_id
        self._last: dict[int, int] = {}

    def decode_checked(
        self, frame_id: int, data: FrameData, is_extended_id: bool = False
    ) -> RxResult:
        """``(error, values)``; never raises, for any ID and any payload bytes.

        ``values`` is not None exactly when the payload itself is trustworthy: known ID,
        right length, good CRC, every signal in range, counter not repeated. ``error`` is not
        None when there is something to count. Both are set for ``ALIVE_SKIP``: frames were
        lost before this one, but this one is good and fresh.
        """
        c = self._by_id.get(frame_id)
        if c is None or c.is_extended_id != is_extended_id:
            return _RESULT_UNKNOWN_ID
        if len(data) != c.length:
            return _RESULT_WRONG_DLC
        return c.rx(data, self._last)

    def inline_parts(self) -> tuple[Mapping[int, RxEntry], dict[int, int]]:
        """What a receive loop needs to inline :meth:`decode_checked` (the CAN driver's hot
        path, one call fewer per frame): the codecs by frame ID and this checker's counter
        state. With ``codecs, last = rx.inline_parts()``, ``decode_checked(fid, data, ext)``
        is, exactly::

            c = codecs.get(fid)
            if c is None or c.is_extended_id != ext: RESULT_UNKNOWN_ID
            elif len(data) != c.length: RESULT_WRONG_DLC
            else: c.rx(data, last)

        ``last`` is the checker's own dict (``reset`` clears it in place), so the two forms
        may be mixed freely."""
        return self._by_id, self._last

    def check_frame(
        self, frame_id: int, data: FrameData, is_extended_id: bool = False
    ) -> FrameError | None:
        """The classification of :meth:`decode_checked` alone (updates the counter state)."""
        return self.decode_checked(frame_id, data, is_extended_id)[0]

    def reset(self, frame_id: int | None = None) -> None:
        """Forget the last counter of one ID (or all): after a timeout or a node restart."""
        if frame_id is None:
            self._last.clear()
        else:
            self._last.pop(frame_id, None)
