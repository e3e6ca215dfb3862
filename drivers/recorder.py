"""MCAP recording of cycle reports: JSON messages with JSON Schemas, crash-durable, Foxglove-ready.

Three layers, each usable alone:

- :class:`McapRecorder` — a single-threaded MCAP writer. JSON-encoded messages
  (``message_encoding="json"``) with JSON Schemas (``schema encoding="jsonschema"``), which
  Foxglove decodes without plugins. Small chunks (64 KiB by default) bound the stall that chunk
  compression adds to one ``write`` call, and a timer (``flush_interval_s``, checked on every
  write) closes the open chunk and flushes + fsyncs the file, so a ``kill -9`` or a crash loses at
  most about one flush interval of data.
- :func:`read_messages`, :func:`recover`, :func:`is_complete` — read back complete files through
  the summary index, and crashed files (no summary, torn last record) through the stream reader
  up to the last intact chunk, without raising on the torn tail; rewrite a crashed file into a
  complete, indexed one.
- :class:`RecorderThread` — the consumer thread of DESIGN.md. The control loop calls
  :meth:`RecorderThread.offer`, which never blocks and never raises: it puts into a bounded queue
  or counts a drop. The thread encodes and writes, flushes on the timer while idle, counts
  errors (ENOSPC, permissions, unserialisable payloads), keeps the last one, and reopens a new
  file after an I/O failure.

JSON conventions (see :func:`encode_json`): non-finite floats become ``null`` (JSON has no NaN and
Foxglove's JSON.parse would reject the whole message); plain ``Enum`` members become their
``name``; ``IntEnum``/``StrEnum`` members are ints/strs and encode as their value; numpy scalars
and arrays become Python numbers and lists; dataclass instances become objects; bytes become
base64 strings (``contentEncoding: base64`` in the schema, which Foxglove decodes). Tuples are
arrays, as in the stdlib, except that a top-level ``NamedTuple`` message becomes an object.

Foxglove reads JSON integers as JavaScript numbers: integers above 2**53 (e.g. wall-clock
nanoseconds since 1970) lose precision in its panels. MCAP's own ``log_time`` is exact.

Nothing here imports numpy; compression degrades to none when zstandard/lz4 is not installed.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import enum
import errno
import io
import json
import logging
import math
import os
import queue
import struct
import threading
import time
import types
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final, Literal, NamedTuple, Protocol, cast

from mcap.exceptions import McapError, UnsupportedCompressionError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from airspring_rt.errors import AirspringError

__all__ = [
    "FOXGLOVE_LOG_SCHEMA",
    "FOXGLOVE_LOG_SCHEMA_NAME",
    "Compression",
    "LogLevel",
    "McapRecorder",
    "RecordedMessage",
    "RecorderError",
    "RecorderLike",
    "RecorderStats",
    "RecorderThread",
    "encode_json",
    "is_complete",
    "log_message",
    "read_messages",
    "recover",
    "schema_for_fields",
    "unique_path",
]

_log = logging.getLogger(__name__)

MESSAGE_ENCODING: Final = "json"
SCHEMA_ENCODING: Final = "jsonschema"
MCAP_MAGIC: Final = b"\x89MCAP0\r\n"

Compression = Literal["zstd", "lz4"] | None
_COMPRESSION_TYPES: Final[dict[str | None, CompressionType]] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    None: CompressionType.NONE,
}


class RecorderError(AirspringError):
    """Misuse of a recorder (unknown topic, duplicate topic, write after close, bad file)."""


# --------------------------------------------------------------------------------------------
# JSON encoding
# --------------------------------------------------------------------------------------------

_dataclass_fields: dict[type, tuple[str, ...]] = {}


def _json_default(obj: object) -> object:
    """``default=`` hook: called only for objects the C encoder does not know."""
    if isinstance(obj, enum.Enum):
        return obj.name if obj.name is not None else obj.value
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays, without importing numpy
    if tolist is not None and callable(tolist):
        return tolist()
    cls = type(obj)
    names = _dataclass_fields.get(cls)
    if names is None and dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        names = tuple(f.name for f in dataclasses.fields(obj))
        _dataclass_fields[cls] = names
    if names is not None:
        return {name: getattr(obj, name) for name in names}  # shallow: the encoder recurses
    if isinstance(obj, bytes | bytearray | memoryview):
        return base64.b64encode(obj).decode("ascii")
    if isinstance(obj, Mapping):
        return dict(obj)
    if isinstance(obj, set | frozenset):
        return list(obj)
    raise TypeError(f"cannot encode {cls.__name__} as JSON")


def _finite(obj: object) -> object:
    """Slow path: a deep copy with non-finite floats replaced by None (JSON null)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str | int):  # int covers bool, IntEnum; str covers StrEnum
        return obj
    if isinstance(obj, dict):
        return {key: _finite(value) for key, value in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(value) for value in obj]
    return _finite(_json_default(obj))


_ENCODER: Final = json.JSONEncoder(separators=(",", ":"), default=_json_default, allow_nan=False)


def encode_json(obj: object) -> bytes:
    """Compact JSON bytes for ``obj`` (see the module docstring for the conventions).

    The fast path is one call of the C encoder. Only when a non-finite float is present (the
    encoder raises ``ValueError``) is the value copied with NaN/inf replaced by ``null``.

    :raises TypeError: an object of a type with no JSON form.
    """
    if isinstance(obj, tuple) and hasattr(obj, "_asdict"):
        obj = obj._asdict()  # a NamedTuple report becomes an object (nested ones stay arrays)
    try:
        return _ENCODER.encode(obj).encode()
    except ValueError:
        return _ENCODER.encode(_finite(obj)).encode()


# --------------------------------------------------------------------------------------------
# Schemas
# --------------------------------------------------------------------------------------------

FieldSpec = type | Mapping[str, Any] | Any


def _field_schema(spec: FieldSpec) -> dict[str, Any]:
    if isinstance(spec, Mapping):
        return dict(spec)  # a ready JSON schema, e.g. another schema_for_fields() result
    args = typing.get_args(spec)
    if typing.get_origin(spec) in (typing.Union, types.UnionType):
        others = [arg for arg in args if arg is not type(None)]
        if len(others) == 1:  # Optional[X]: None is recorded as null, the schema names X
            return _field_schema(others[0])
        raise TypeError(f"no JSON schema for a union of several types: {spec!r}")
    origin = getattr(spec, "__origin__", None)
    if origin in (list, tuple):
        if not args:  # Foxglove rejects an array schema without an item type
            raise TypeError(f"give the item type of {spec!r}, e.g. list[float]")
        return {"type": "array", "items": _field_schema(args[0])}
    if isinstance(spec, type) and issubclass(spec, enum.Enum):
        members = list(cast("Iterable[enum.Enum]", spec))
        if issubclass(spec, int):
            # Foxglove shows the member names for integer constants given as oneOf/const.
            return {
                "oneOf": [{"title": m.name, "const": int(cast(int, m))} for m in members],
            }
        if issubclass(spec, str):
            return {"type": "string", "enum": [m.value for m in members]}  # encoded as value
        return {"type": "string", "enum": [m.name for m in members]}
    if spec is bool:
        return {"type": "boolean"}
    if isinstance(spec, type) and issubclass(spec, int):
        return {"type": "integer"}
    if isinstance(spec, type) and issubclass(spec, float):
        return {"type": "number"}
    if isinstance(spec, type) and issubclass(spec, str):
        return {"type": "string"}
    if isinstance(spec, type) and issubclass(spec, bytes | bytearray):
        return {"type": "string", "contentEncoding": "base64"}
    raise TypeError(f"no JSON schema for field type {spec!r}")


def schema_for_fields(
    fields: Mapping[str, FieldSpec],
    *,
    title: str | None = None,
    description: str | None = None,
    descriptions: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """A JSON Schema (object) for a flat mapping of field name to Python type.

    ``int``→integer, ``float``→number, ``str``→string, ``bool``→boolean,
    ``bytes``→base64 string, ``list[float]`` or ``tuple[float, ...]``→array of number,
    ``X | None``→as ``X`` (None is recorded as null), an ``IntEnum``→integer constants
    (``oneOf``/``const``, shown by name in Foxglove), other ``Enum``→string with its member names
    (matching :func:`encode_json`), a mapping→taken as a ready (nested) schema.

    Float fields stay ``"type": "number"`` although NaN is recorded as ``null``: Foxglove's JSON
    schema parser rejects type lists such as ``["number", "null"]``.
    """
    properties: dict[str, Any] = {}
    for name, spec in fields.items():
        prop = _field_schema(spec)
        if descriptions and name in descriptions:
            prop["description"] = descriptions[name]
        properties[name] = prop
    schema: dict[str, Any] = {"type": "object", "properties": properties}
    if title is not None:
        schema["title"] = title
    if description is not None:
        schema["description"] = description
    return schema


class LogLevel(enum.IntEnum):
    """``foxglove.LogLevel``."""

    UNKNOWN = 0
    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


FOXGLOVE_LOG_SCHEMA_NAME: Final = "foxglove.Log"
FOXGLOVE_LOG_SCHEMA: Final[dict[str, Any]] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "description": "Timestamp of log message",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
            },
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [{"title": level.name, "const": level.value} for level in LogLevel],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}


def log_message(
    t_ns: int,
    level: LogLevel | int,
    message: str,
    *,
    name: str = "airspring-rt",
    file: str = "",
    line: int = 0,
) -> dict[str, Any]:
    """A message for a channel registered with :data:`FOXGLOVE_LOG_SCHEMA`."""
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return {
        "timestamp": {"sec": sec, "nsec": nsec},
        "level": int(level),
        "message": message,
        "name": name,
        "file": file,
        "line": line,
    }


# --------------------------------------------------------------------------------------------
# The writer
# --------------------------------------------------------------------------------------------


def _finish_chunk_public(writer: Writer) -> None:
    """mcap >= 1.6: ``Writer.flush()`` ends the open chunk, writes it and flushes the stream."""
    flush: Callable[[], None] = writer.flush  # unannotated in mcap
    flush()


def _finish_chunk_private(writer: Writer) -> None:
    """Older mcap: ``Writer.__finalize_chunk`` (name-mangled) ends and writes the open chunk.

    The caller flushes the stream afterwards. Tested against the installed version.
    """
    finalize: Callable[[], None] = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
    finalize()


_finish_chunk: Callable[[Writer], None] = (
    _finish_chunk_public if callable(getattr(Writer, "flush", None)) else _finish_chunk_private
)

# fsync on a pipe or a character device (e.g. /dev/full) fails with these: nothing to sync.
_FSYNC_UNSUPPORTED: Final = frozenset({errno.EINVAL, errno.EROFS, errno.ENOTSUP})


class McapRecorder:
    """Writes one MCAP file of JSON messages. Not thread-safe: use it from one thread.

    :param path: file to create, or a binary stream to write to (the caller then owns and
        closes the stream; ``fsync`` is applied when it has a ``fileno``).
    :param profile: MCAP header profile (empty for JSON).
    :param chunk_size: uncompressed chunk size that triggers compression and a chunk write;
        it bounds the worst ``write`` stall (64 KiB ≈ 2.5 ms with zstd, 1 MiB ≈ 50 ms).
    :param flush_interval_s: at most this long between a write and its chunk being on disk
        (closed, written, fsynced); checked in :meth:`write`. ``0`` flushes on every write,
        ``None`` only on :meth:`flush` and :meth:`close`.
    :param compression: ``"zstd"``, ``"lz4"`` or ``None``; degrades to ``None`` (with a logged
        warning) when the library is missing. :attr:`compression` tells what is used.
    :param fsync: fsync the file on every flush (protects against power loss, not only crashes).
    :param overwrite: replace an existing file; by default an existing file is an error, so a
        recording is never clobbered.
    :param clock: monotonic nanoseconds for the flush timer.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | IO[bytes],
        *,
        profile: str = "",
        chunk_size: int = 64 * 1024,
        flush_interval_s: float | None = 0.5,
        compression: Compression = "zstd",
        library: str = "airspring-rt",
        fsync: bool = True,
        overwrite: bool = False,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if compression not in _COMPRESSION_TYPES:
            raise RecorderError(f"compression must be 'zstd', 'lz4' or None, not {compression!r}")
        if chunk_size <= 0:
            raise RecorderError(f"chunk_size must be positive, not {chunk_size}")
        self._owns_stream = not hasattr(path, "write")
        self._wrapped = False
        self.path: Path | None
        created = False
        if self._owns_stream:
            self.path = Path(cast("str | os.PathLike[str]", path))
            created = not overwrite or not self.path.exists()
            self._stream: IO[bytes] = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        else:
            self.path = None
            stream = cast("IO[bytes]", path)
            # mcap wraps a raw stream in its own BufferedWriter, which our flush would not reach.
            self._wrapped = isinstance(stream, io.RawIOBase)
            self._stream = io.BufferedWriter(stream) if self._wrapped else stream
        self._clock = clock
        self._fsync = fsync
        self._flush_interval_ns = (
            None if flush_interval_s is None else max(0, round(flush_interval_s * 1e9))
        )
        self._channels: dict[int, str] = {}
        self._topics: dict[str, int] = {}
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._sequence: dict[int, int] = {}
        self._closed = False
        self._dirty = False
        self.message_count = 0
        """Messages handed to the MCAP writer."""
        self.payload_bytes = 0
        """Sum of the (uncompressed) message payload sizes."""
        self.last_flush_ns: int | None = None
        """Clock time of the last completed flush."""
        self.file_bytes = 0
        """File size at the last flush."""
        try:
            self._writer, self.compression = self._make_writer(chunk_size, compression)
            self._writer.start(profile=profile, library=library)
            self._flush_stream()  # surface a full disk or a bad stream now, not later
        except BaseException:
            if self._owns_stream:
                with contextlib.suppress(OSError):
                    self._stream.close()
                if created and self.path is not None:  # no empty file per retry on a full disk
                    with contextlib.suppress(OSError):
                        self.path.unlink()
            raise
        self.last_flush_ns = clock()

    def _make_writer(self, chunk_size: int, compression: Compression) -> tuple[Writer, Compression]:
        try:
            writer = Writer(
                self._stream, chunk_size=chunk_size, compression=_COMPRESSION_TYPES[compression]
            )
            return writer, compression
        except UnsupportedCompressionError:
            _log.warning("MCAP %s compression unavailable; recording uncompressed", compression)
            writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.NONE)
            return writer, None

    # -- set-up ----------------------------------------------------------------------------

    def register(
        self,
        topic: str,
        schema_name: str,
        schema: Mapping[str, Any],
        *,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """Add a JSON channel with its JSON Schema; returns the channel id.

        Identical schemas (same name and content) are stored once and shared.
        """
        self._check_open()
        if topic in self._topics:
            raise RecorderError(f"topic {topic!r} is already registered")
        # Key order is kept: Foxglove lists the fields in the order of "properties".
        data = json.dumps(schema, separators=(",", ":")).encode()
        schema_id = self._schemas.get((schema_name, data))
        if schema_id is None:
            schema_id = self._writer.register_schema(schema_name, SCHEMA_ENCODING, data)
            self._schemas[(schema_name, data)] = schema_id
        channel_id = self._writer.register_channel(
            topic, MESSAGE_ENCODING, schema_id, dict(metadata or {})
        )
        self._topics[topic] = channel_id
        self._channels[channel_id] = topic
        self._sequence[channel_id] = 0
        return channel_id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Store a key-value record (run id, configuration digest, software version …)."""
        self._check_open()
        self._writer.add_metadata(name, dict(data))

    # -- the hot path of the consumer thread -------------------------------------------------

    def channel_id(self, topic_or_channel: str | int) -> int:
        """The channel id of a registered topic (or a checked channel id)."""
        if isinstance(topic_or_channel, str):
            try:
                return self._topics[topic_or_channel]
            except KeyError:
                raise RecorderError(f"topic {topic_or_channel!r} is not registered") from None
        if topic_or_channel not in self._channels:
            raise RecorderError(f"channel {topic_or_channel!r} is not registered")
        return topic_or_channel

    @staticmethod
    def encode(message: object) -> bytes:
        """:func:`encode_json`."""
        return encode_json(message)

    def write(
        self,
        topic_or_channel: str | int,
        log_time_ns: int,
        message: object,
        publish_time_ns: int | None = None,
    ) -> None:
        """Encode ``message`` as JSON and add it; flushes when the flush interval has passed."""
        channel = self.channel_id(topic_or_channel)
        self.write_raw(channel, log_time_ns, encode_json(message), publish_time_ns)

    def write_raw(
        self,
        channel: str | int,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
    ) -> None:
        """Add already-encoded JSON bytes; flushes when the flush interval has passed."""
        self._check_open()
        channel_id = self.channel_id(channel)
        sequence = self._sequence[channel_id]
        self._sequence[channel_id] = (sequence + 1) & 0xFFFF_FFFF
        self._writer.add_message(
            channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=sequence,
        )
        self.message_count += 1
        self.payload_bytes += len(data)
        self._dirty = True
        self.maybe_flush()

    # -- durability --------------------------------------------------------------------------

    def flush_due_in_ns(self) -> int | None:
        """Nanoseconds until a flush is due (≤ 0: due now); None when nothing waits for one."""
        if not self._dirty or self._flush_interval_ns is None or self.last_flush_ns is None:
            return None
        return self.last_flush_ns + self._flush_interval_ns - self._clock()

    def maybe_flush(self) -> bool:
        """Flush if the flush interval has passed since the last flush; True if it flushed."""
        due = self.flush_due_in_ns()
        if due is not None and due <= 0:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk, write it with its message index, flush and fsync the file.

        Afterwards a reader of the file (even after this process is killed) sees every message
        written so far. Each flush ends a chunk, so very frequent flushes compress less well.
        """
        self._check_open()
        _finish_chunk(self._writer)
        self._flush_stream()
        self._dirty = False
        self.last_flush_ns = self._clock()

    def _flush_stream(self) -> None:
        self._stream.flush()
        if self._fsync:
            try:
                fd = self._stream.fileno()
            except (OSError, io.UnsupportedOperation, AttributeError):
                fd = -1
            if fd >= 0:
                try:
                    os.fsync(fd)
                except OSError as exc:
                    if exc.errno not in _FSYNC_UNSUPPORTED:  # pipes, character devices
                        raise
        with contextlib.suppress(OSError, ValueError):
            self.file_bytes = self._stream.tell()

    # -- end ---------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def topics(self) -> dict[str, int]:
        """Registered topics and their channel ids."""
        return dict(self._topics)

    def close(self) -> None:
        """Write the last chunk and the summary (indexes, statistics), flush, fsync, close.

        Idempotent. If writing the summary fails the file is closed anyway (it then reads as a
        crashed file, see :func:`read_messages` and :func:`recover`) and the error propagates.
        """
        if self._closed:
            return
        self._closed = True
        try:
            finish: Callable[[], None] = self._writer.finish  # unannotated in mcap
            finish()
            self._flush_stream()
            self.last_flush_ns = self._clock()
            self._dirty = False
        finally:
            self._release()

    def abort(self) -> None:
        """Close the file without writing anything more (after an I/O error). Never raises."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self._release()

    def _release(self) -> None:
        if self._owns_stream:
            self._stream.close()
        elif self._wrapped:
            cast(io.BufferedWriter, self._stream).detach()  # the caller's raw stream stays open

    def _check_open(self) -> None:
        if self._closed:
            raise RecorderError("the recorder is closed")

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def unique_path(path: str | os.PathLike[str]) -> Path:
    """``path`` if it does not exist, else ``stem.1.suffix``, ``stem.2.suffix`` … (first free).

    Convenient in a :class:`RecorderThread` factory, which opens a fresh file after each
    I/O failure.
    """
    candidate = Path(path)
    n = 0
    while candidate.exists():
        n += 1
        candidate = Path(path).with_name(f"{Path(path).stem}.{n}{Path(path).suffix}")
    return candidate


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


class RecordedMessage(NamedTuple):
    topic: str
    log_time_ns: int
    message: Any


_TORN_TAIL_ERRORS: Final = (McapError, EOFError, struct.error, ValueError, RuntimeError)


def _zstd_error() -> type[Exception] | None:
    try:
        import zstandard
    except ImportError:  # pragma: no cover - zstandard is installed with mcap here
        return None
    return cast("type[Exception]", zstandard.ZstdError)


_ZSTD_ERROR: Final = _zstd_error()


def _is_torn_tail_error(exc: BaseException) -> bool:
    return isinstance(exc, _TORN_TAIL_ERRORS) or (
        _ZSTD_ERROR is not None and isinstance(exc, _ZSTD_ERROR)
    )


def _check_magic(stream: IO[bytes], where: str) -> bool:
    """True if a full MCAP magic starts the stream; False for an empty or partly written one."""
    head = stream.read(len(MCAP_MAGIC))
    if head == MCAP_MAGIC:
        return True
    if MCAP_MAGIC.startswith(head):
        return False  # the writer died before it finished the 8 magic bytes
    raise RecorderError(f"{where}: not an MCAP file (starts with {head!r})")


def _iter_stream_records(stream: IO[bytes], where: str) -> Iterator[object]:
    """Records in file order (chunks opened and CRC-checked), ending quietly at a torn tail."""
    if not _check_magic(stream, where):
        return
    stream.seek(0)
    records = StreamReader(stream, validate_crcs=True).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception as exc:
            if _is_torn_tail_error(exc):
                _log.debug("%s: stopped at a torn tail: %r", where, exc)
                return
            raise
        yield record
        if isinstance(record, Footer):
            return


def is_complete(path: str | os.PathLike[str]) -> bool:
    """True if the file ends with a footer and the closing magic (it was closed properly)."""
    try:
        with open(path, "rb") as stream:
            size = stream.seek(0, io.SEEK_END)
            if size < 2 * len(MCAP_MAGIC):
                return False
            stream.seek(size - len(MCAP_MAGIC))
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return False
            stream.seek(0)
            summary = make_reader(stream).get_summary()
            return summary is not None
    except Exception:
        return False


def _iter_indexed(
    stream: IO[bytes], topics: list[str] | None
) -> Iterator[tuple[Channel, Message]] | None:
    """Messages via the summary index, or None when the file has no usable summary."""
    try:
        size = stream.seek(0, io.SEEK_END)
        if size < 2 * len(MCAP_MAGIC):
            return None
        stream.seek(size - len(MCAP_MAGIC))
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return None
        stream.seek(0)
        reader = make_reader(stream)
        summary = reader.get_summary()
    except Exception as exc:
        if _is_torn_tail_error(exc) or isinstance(exc, OSError):
            return None
        raise
    if summary is None or not summary.chunk_indexes:
        return None
    return (
        (channel, message)
        for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False)
    )


def read_messages(
    path: str | os.PathLike[str],
    topics: Iterable[str] | str | None = None,
) -> Iterator[RecordedMessage]:
    """``(topic, log_time_ns, decoded JSON)`` for every JSON message, in file (write) order.

    A complete file is read through its summary index; a crashed or truncated file (no summary)
    through the stream reader, up to the last intact chunk: the torn tail is skipped silently.
    Channels with another message encoding are skipped.
    """
    wanted = [topics] if isinstance(topics, str) else None if topics is None else list(topics)
    where = os.fspath(path)
    with open(path, "rb") as stream:
        indexed = _iter_indexed(stream, wanted)
        if indexed is not None:
            for channel, message in indexed:
                if channel.message_encoding == MESSAGE_ENCODING:
                    yield RecordedMessage(channel.topic, message.log_time, json.loads(message.data))
            return
        stream.seek(0)
        channels: dict[int, Channel] = {}
        wanted_set = None if wanted is None else set(wanted)
        for record in _iter_stream_records(stream, where):
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                known = channels.get(record.channel_id)
                if known is None or known.message_encoding != MESSAGE_ENCODING:
                    continue
                if wanted_set is not None and known.topic not in wanted_set:
                    continue
                yield RecordedMessage(known.topic, record.log_time, json.loads(record.data))


def recover(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    *,
    compression: Compression = "zstd",
    chunk_size: int = 1024 * 1024,
) -> int:
    """Rewrite ``src`` (crashed or complete) into a complete, indexed MCAP file ``dst``.

    Keeps the header, schemas, channels (any encoding), messages with their times and sequence
    numbers, metadata and attachments up to the torn tail, and adds an ``airspring.recovery``
    metadata record naming the source. ``dst`` appears atomically (written beside it, then
    renamed). Returns the number of messages recovered.
    """
    src_path, dst_path = Path(src), Path(dst)
    if dst_path.exists() and src_path.resolve() == dst_path.resolve():
        raise RecorderError(f"recover: source and destination are the same file: {src_path}")
    partial = dst_path.with_name(dst_path.name + ".partial")
    kind = _COMPRESSION_TYPES[compression]
    count = 0
    try:
        with open(src_path, "rb") as source, open(partial, "wb") as out:
            try:
                writer = Writer(out, chunk_size=chunk_size, compression=kind)
            except UnsupportedCompressionError:
                writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.NONE)
            schema_ids: dict[int, int] = {0: 0}
            channel_ids: dict[int, int] = {}
            started = False
            for record in _iter_stream_records(source, os.fspath(src_path)):
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                    continue
                if not started:
                    writer.start()
                    started = True
                if isinstance(record, Schema):
                    if record.id not in schema_ids:
                        schema_ids[record.id] = writer.register_schema(
                            record.name, record.encoding, record.data
                        )
                elif isinstance(record, Channel):
                    if record.id not in channel_ids:
                        channel_ids[record.id] = writer.register_channel(
                            record.topic,
                            record.message_encoding,
                            schema_ids.get(record.schema_id, 0),
                            dict(record.metadata),
                        )
                elif isinstance(record, Message):
                    new_id = channel_ids.get(record.channel_id)
                    if new_id is None:
                        continue  # a message without its channel cannot be interpreted
                    writer.add_message(
                        new_id,
                        log_time=record.log_time,
                        data=record.data,
                        publish_time=record.publish_time,
                        sequence=record.sequence,
                    )
                    count += 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        record.create_time,
                        record.log_time,
                        record.name,
                        record.media_type,
                        record.data,
                    )
            if not started:
                writer.start()
            writer.add_metadata(
                "airspring.recovery", {"source": os.fspath(src_path), "messages": str(count)}
            )
            finish: Callable[[], None] = writer.finish  # unannotated in mcap
            finish()
            out.flush()
            os.fsync(out.fileno())
        os.replace(partial, dst_path)
    except BaseException:
        with contextlib.suppress(OSError):
            partial.unlink()
        raise
    return count


# --------------------------------------------------------------------------------------------
# The consumer thread
# --------------------------------------------------------------------------------------------


class RecorderLike(Protocol):
    """What :class:`RecorderThread` needs of a recorder (:class:`McapRecorder` has it)."""

    def channel_id(self, topic_or_channel: str | int) -> int: ...

    def encode(self, message: object) -> bytes: ...

    def write_raw(
        self, channel: str | int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None
    ) -> None: ...

    def flush_due_in_ns(self) -> int | None: ...

    def maybe_flush(self) -> bool: ...

    def close(self) -> None: ...

    def abort(self) -> None: ...

    @property
    def file_bytes(self) -> int: ...

    @property
    def last_flush_ns(self) -> int | None: ...


@dataclasses.dataclass(frozen=True, slots=True)
class RecorderStats:
    """Counters of a :class:`RecorderThread`. After :meth:`RecorderThread.stop`,
    ``offered == dropped + written + lost``."""

    offered: int
    """Calls of ``offer``."""
    dropped: int
    """Refused by ``offer``: queue full, or offered after ``stop``."""
    written: int
    """Handed to the MCAP writer."""
    lost: int
    """Taken from the queue but not written: no file open, a write failed, not encodable."""
    errors: int
    """Error events (open, write, flush, close, encode)."""
    queued: int
    """Waiting in the queue now."""
    bytes_written: int
    """Sum of the JSON payload sizes written."""
    file_bytes: int
    """Size of the current file at its last flush."""
    files_opened: int
    last_flush_ns: int | None
    """``time.monotonic_ns()`` of the last completed flush (any file)."""
    last_error: str | None
    rotations: int = 0
    """Files closed because they reached the size or age limit."""


_STOP: Final = object()
_MIN_RETRY_WAIT_S: Final = 0.01
RecorderFactory = Callable[[], RecorderLike]


class RecorderThread:
    """A bounded queue and the one thread that writes MCAP (DESIGN.md: the loop never waits).

    :param recorder: an open :class:`McapRecorder`, or a factory that opens one with its
        channels registered. With a factory the thread opens the first file itself (so a bad
        path or a full disk is an error count, never an exception in the caller) and, after an
        I/O failure, abandons the file (it stays readable as a crashed file) and calls the
        factory again after ``retry_interval_s``. The factory should make a new path each
        time (see :func:`unique_path`); the recorder never overwrites a file by default.
    :param queue_size: queued reports beyond which :meth:`offer` drops and counts.

    Counters are exact with one producer thread; with several, the queue bound and the drop
    counter may be off by the number of concurrent producers.
    """

    def __init__(
        self,
        recorder: RecorderLike | RecorderFactory,
        *,
        queue_size: int = 4096,
        retry_interval_s: float = 5.0,
        idle_poll_s: float = 1.0,
        name: str = "mcap-recorder",
        rotate_bytes: int | None = None,
        rotate_interval_s: float | None = None,
    ) -> None:
        if queue_size < 1:
            raise RecorderError(f"queue_size must be at least 1, not {queue_size}")
        if callable(recorder) and not hasattr(recorder, "write_raw"):
            self._factory: RecorderFactory | None = recorder
            self._recorder: RecorderLike | None = None
        else:
            self._factory = None
            self._recorder = cast(RecorderLike, recorder)
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._queue_size = queue_size
        self._retry_interval_ns = round(retry_interval_s * 1e9)
        self._idle_poll_s = idle_poll_s
        self._next_open_ns = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._started = False
        self._stopping = False
        self._offered = 0
        self._dropped = 0
        self._written = 0
        self._lost = 0
        self._errors = 0
        self._bytes = 0
        self._files_opened = 0 if self._factory is not None else 1
        self._last_error: str | None = None
        self._flushed_ns: int | None = None
        if (rotate_bytes is not None or rotate_interval_s is not None) and self._factory is None:
            raise RecorderError("rotation needs a factory that opens the next file")
        self._rotate_bytes = rotate_bytes
        self._rotate_interval_ns = (
            None if rotate_interval_s is None else round(rotate_interval_s * 1e9)
        )
        self._opened_ns = 0
        self._rotations = 0

    # -- producer side (the control loop) ------------------------------------------------------

    def offer(self, topic: str, t_ns: int, payload: object) -> bool:
        """Queue a report for writing; False (and a counted drop) if full or stopped.

        Never blocks, never raises. ``payload`` must not be mutated afterwards (hand over frozen
        values); it is encoded in the writer thread.
        """
        try:
            self._offered += 1
            if self._stopping or self._queue.qsize() >= self._queue_size:
                self._dropped += 1
                return False
            self._queue.put((topic, t_ns, payload))
            return True
        except BaseException:
            self._dropped += 1
            return False

    # -- life cycle ---------------------------------------------------------------------------

    def start(self) -> None:
        if not self._started:
            self._started = True
            self._thread.start()

    def stop(self, timeout_s: float | None = 30.0) -> None:
        """Write what is queued, close the file (with its summary), end the thread."""
        if not self._started:
            self.start()
        if not self._stopping:
            self._stopping = True
            self._queue.put(_STOP)
        self._thread.join(timeout_s)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def last_error(self) -> str | None:
        return self._last_error

    def stats(self) -> RecorderStats:
        recorder = self._recorder
        return RecorderStats(
            offered=self._offered,
            dropped=self._dropped,
            written=self._written,
            lost=self._lost,
            errors=self._errors,
            queued=self._queue.qsize(),
            bytes_written=self._bytes,
            file_bytes=recorder.file_bytes if recorder is not None else 0,
            files_opened=self._files_opened,
            last_flush_ns=self._last_flush_ns(),
            last_error=self._last_error,
            rotations=self._rotations,
        )

    def __enter__(self) -> RecorderThread:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- consumer side ------------------------------------------------------------------------

    def _last_flush_ns(self) -> int | None:
        recorder = self._recorder
        if recorder is not None and recorder.last_flush_ns is not None:
            self._flushed_ns = recorder.last_flush_ns
        return self._flushed_ns

    def _error(self, where: str, exc: BaseException) -> None:
        self._errors += 1
        self._last_error = f"{where}: {type(exc).__name__}: {exc}"
        _log.warning("MCAP recorder %s", self._last_error)

    def _open(self) -> RecorderLike | None:
        if self._recorder is not None or self._factory is None:
            return self._recorder
        now = time.monotonic_ns()
        if now < self._next_open_ns:
            return None
        try:
            self._recorder = self._factory()
            self._files_opened += 1
            self._opened_ns = now
        except Exception as exc:
            self._next_open_ns = now + self._retry_interval_ns
            self._error("open", exc)
        return self._recorder

    def _abandon(self, recorder: RecorderLike, where: str, exc: BaseException) -> None:
        self._error(where, exc)
        self._last_flush_ns()
        recorder.abort()
        self._recorder = None
        self._next_open_ns = time.monotonic_ns() + self._retry_interval_ns

    def _timeout_s(self) -> float:
        recorder = self._recorder
        if recorder is None:
            if self._factory is None:
                return self._idle_poll_s
            wait_ns = self._next_open_ns - time.monotonic_ns()
            # The floor keeps a failing factory with retry_interval_s=0 from spinning.
            return min(self._idle_poll_s, max(_MIN_RETRY_WAIT_S, wait_ns / 1e9))
        due = recorder.flush_due_in_ns()
        if due is None:
            return self._idle_poll_s
        return min(self._idle_poll_s, max(0.0, due / 1e9))

    def _write(self, item: tuple[str, int, object]) -> None:
        recorder = self._open()
        if recorder is None:
            self._lost += 1
            return
        topic, t_ns, payload = item
        try:
            channel = recorder.channel_id(topic)
            data = recorder.encode(payload)
        except Exception as exc:
            self._lost += 1
            self._error(f"encode {topic}", exc)
            return
        try:
            recorder.write_raw(channel, t_ns, data)
        except Exception as exc:
            self._lost += 1
            self._abandon(recorder, f"write {topic}", exc)
            return
        self._written += 1
        self._bytes += len(data)
        self._maybe_rotate(recorder)

    def _maybe_rotate(self, recorder: RecorderLike) -> None:
        """Close the file (complete, with its summary) once it is big or old enough; the next
        write opens a new one through the factory. Sizes are those of the last flush, so a
        file overshoots the limit by at most one flush interval's worth of data."""
        big = self._rotate_bytes is not None and recorder.file_bytes >= self._rotate_bytes
        old = (
            self._rotate_interval_ns is not None
            and time.monotonic_ns() - self._opened_ns >= self._rotate_interval_ns
        )
        if not (big or old):
            return
        try:
            recorder.close()
        except Exception as exc:
            self._error("close on rotation", exc)
            recorder.abort()
        self._last_flush_ns()
        self._recorder = None
        self._next_open_ns = 0
        self._rotations += 1

    def _idle(self) -> None:
        recorder = self._open()
        if recorder is None:
            return
        try:
            recorder.maybe_flush()
        except Exception as exc:
            self._abandon(recorder, "flush", exc)

    def _run(self) -> None:
        self._open()
        while True:
            try:
                item = self._queue.get(timeout=self._timeout_s())
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            try:
                if item is None:
                    self._idle()
                else:
                    self._write(cast("tuple[str, int, object]", item))
            except Exception as exc:  # a bug here must not end recording silently
                self._error("recorder thread", exc)
        recorder = self._recorder
        if recorder is not None:
            try:
                recorder.close()
            except Exception as exc:
                self._error("close", exc)
                recorder.abort()
            self._last_flush_ns()
