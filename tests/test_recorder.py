"""Tests of drivers.recorder: round trips, crash durability, the consumer thread, disk errors."""

from __future__ import annotations

import dataclasses
import enum
import errno
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import mcap.writer
import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import Writer

from drivers import recorder as rec_mod
from drivers.recorder import (
    FOXGLOVE_LOG_SCHEMA,
    FOXGLOVE_LOG_SCHEMA_NAME,
    LogLevel,
    McapRecorder,
    RecorderError,
    RecorderThread,
    encode_json,
    is_complete,
    log_message,
    read_messages,
    recover,
    schema_for_fields,
    unique_path,
)

REPO = Path(__file__).resolve().parents[1]

CYCLE_FIELDS: dict[str, Any] = {
    "seq": int,
    "t_ns": int,
    "height_m": float,
    "state": str,
    "bleed_open": bool,
}
CYCLE_SCHEMA = schema_for_fields(CYCLE_FIELDS, title="airspring.Cycle")


def cycle(seq: int) -> dict[str, Any]:
    return {
        "seq": seq,
        "t_ns": seq * 4_000_000,
        "height_m": 0.18415 + seq * 1e-7,
        "state": ("HOLD", "ARMED", "VENT")[seq % 3],
        "bleed_open": seq % 2 == 0,
    }


def snapshot(path: Path, into: Path) -> Path:
    """What a reader would find on disk if the writer died now (its user-space buffers lost)."""
    into.write_bytes(path.read_bytes())
    return into


# ---------------------------------------------------------------------------------------------
# Encoding and schemas
# ---------------------------------------------------------------------------------------------


class Mode(enum.Enum):
    HOLD = "h"
    VENT = "v"


class Level(enum.IntEnum):
    LOW = 1
    HIGH = 2


class Colour(enum.StrEnum):
    RED = "red"


class Point(NamedTuple):
    x_m: float
    y_m: float


@dataclasses.dataclass(frozen=True)
class Inner:
    x_m: float
    mode: Mode


def test_encode_json_conventions() -> None:
    value = {
        "nan": float("nan"),
        "inf": float("-inf"),
        "f64": np.float64(1.25),
        "f32": np.float32(0.5),
        "i64": np.int64(-3),
        "b": np.bool_(True),
        "arr": np.array([[1.0, np.nan], [2.0, 3.0]]),
        "mode": Mode.VENT,
        "level": Level.HIGH,
        "colour": Colour.RED,
        "inner": Inner(x_m=float("nan"), mode=Mode.HOLD),
        "raw": b"\x00\xff",
        "tuple": (1, 2.5),
    }
    data = encode_json(value)
    assert b" " not in data  # compact separators
    assert json.loads(data) == {
        "nan": None,
        "inf": None,
        "f64": 1.25,
        "f32": 0.5,
        "i64": -3,
        "b": True,
        "arr": [[1.0, None], [2.0, 3.0]],
        "mode": "VENT",
        "level": 2,
        "colour": "red",
        "inner": {"x_m": None, "mode": "HOLD"},
        "raw": "AP8=",
        "tuple": [1, 2.5],
    }
    # The fast path (no NaN) gives the same bytes as the stdlib.
    plain = {"a": 1, "b": [1.5, "x", None, True]}
    assert encode_json(plain) == json.dumps(plain, separators=(",", ":")).encode()
    with pytest.raises(TypeError):
        encode_json({"x": object()})
    # A NamedTuple message is an object; nested tuples stay arrays, as in the stdlib.
    assert json.loads(encode_json(Point(1.0, float("nan")))) == {"x_m": 1.0, "y_m": None}
    assert json.loads(encode_json({"p": Point(1.0, 2.0)})) == {"p": [1.0, 2.0]}


def test_schema_for_fields() -> None:
    schema = schema_for_fields(
        {"t_ns": int, "height_m": float, "state": str, "bleed_open": bool},
        title="airspring.Cycle",
        descriptions={"height_m": "spring height"},
    )
    assert schema == {
        "type": "object",
        "title": "airspring.Cycle",
        "properties": {
            "t_ns": {"type": "integer"},
            "height_m": {"type": "number", "description": "spring height"},
            "state": {"type": "string"},
            "bleed_open": {"type": "boolean"},
        },
    }
    assert list(schema["properties"]) == ["t_ns", "height_m", "state", "bleed_open"]
    more = schema_for_fields(
        {
            "mode": Mode,
            "level": Level,
            "colour": Colour,
            "raw": bytes,
            "v": list[float],
            "inner": schema_for_fields({"x_m": float}),
            "maybe": float | None,
            "names": tuple[str, ...],
        }
    )["properties"]
    assert more["maybe"] == {"type": "number"}
    assert more["names"] == {"type": "array", "items": {"type": "string"}}
    assert more["mode"] == {"type": "string", "enum": ["HOLD", "VENT"]}
    assert more["level"] == {"oneOf": [{"title": "LOW", "const": 1}, {"title": "HIGH", "const": 2}]}
    assert more["colour"] == {"type": "string", "enum": ["red"]}
    assert more["raw"] == {"type": "string", "contentEncoding": "base64"}
    assert more["v"] == {"type": "array", "items": {"type": "number"}}
    assert more["inner"] == {"type": "object", "properties": {"x_m": {"type": "number"}}}
    with pytest.raises(TypeError):
        schema_for_fields({"x": complex})
    with pytest.raises(TypeError):
        schema_for_fields({"x": int | str})
    with pytest.raises(TypeError):
        schema_for_fields({"x": list})

    class Legacy(str, enum.Enum):  # noqa: UP042  (the pre-StrEnum idiom, on purpose)
        A = "a"

    assert schema_for_fields({"x": Legacy})["properties"]["x"]["enum"] == ["a"]
    assert json.loads(encode_json({"x": Legacy.A})) == {"x": "a"}


# ---------------------------------------------------------------------------------------------
# Round trip
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("compression", ["zstd", "lz4", None])
def test_round_trip_three_topics(tmp_path: Path, compression: rec_mod.Compression) -> None:
    path = tmp_path / "run.mcap"
    aux_schema = schema_for_fields({"i": int, "v": list[float], "note": str})
    topics = ["/cycle", "/aux", "/log"]
    expected: dict[str, list[tuple[int, Any]]] = {topic: [] for topic in topics}
    with McapRecorder(path, compression=compression, flush_interval_s=0.05) as rec:
        assert rec.compression == compression
        ids = [
            rec.register("/cycle", "airspring.Cycle", CYCLE_SCHEMA),
            rec.register("/aux", "airspring.Aux", aux_schema),
            rec.register("/log", FOXGLOVE_LOG_SCHEMA_NAME, FOXGLOVE_LOG_SCHEMA),
        ]
        assert ids == [1, 2, 3]
        for i in range(10_000):
            t_ns = 1_000_000_000 + i * 1_000_000
            k = i % 3
            msg: dict[str, Any]
            if k == 0:
                msg = cycle(i)
            elif k == 1:
                msg = {"i": i, "v": [i * 0.1, -i / 7.0], "note": f"n{i}\u00b5"}
            else:
                msg = log_message(t_ns, LogLevel.INFO, f"line {i}", file="x.py", line=i)
            # alternate topic names and channel ids
            rec.write(topics[k] if i % 2 else ids[k], t_ns, msg)
            expected[topics[k]].append((t_ns, msg))
    assert is_complete(path)

    got: dict[str, list[tuple[int, Any]]] = {topic: [] for topic in topics}
    for topic, t_ns, message in read_messages(path):
        got[topic].append((t_ns, message))
    assert got == expected
    assert [m.message for m in read_messages(path, "/aux")] == [m for _, m in expected["/aux"]]

    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 10_000
        assert len(summary.chunk_indexes) > 1  # small chunks and timer flushes
        by_topic = {channel.topic: channel for channel in summary.channels.values()}
        assert set(by_topic) == set(topics)
        for channel in by_topic.values():
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        assert json.loads(summary.schemas[by_topic["/cycle"].schema_id].data) == CYCLE_SCHEMA
        assert summary.schemas[by_topic["/log"].schema_id].name == "foxglove.Log"
        assert reader.get_header().library == "airspring-rt"
        # the mcap library's own decoder-free reader agrees
        assert sum(1 for _ in reader.iter_messages()) == 10_000


def test_recorder_misuse(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    rec = McapRecorder(path)
    rec.register("/c", "C", CYCLE_SCHEMA)
    with pytest.raises(RecorderError):
        rec.register("/c", "C", CYCLE_SCHEMA)
    with pytest.raises(RecorderError):
        rec.write("/nope", 0, {})
    with pytest.raises(RecorderError):
        rec.write(99, 0, {})
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RecorderError):
        rec.write("/c", 0, cycle(0))
    with pytest.raises(FileExistsError):  # a recording is never clobbered by default
        McapRecorder(path)
    with pytest.raises(RecorderError):
        McapRecorder(tmp_path / "b.mcap", compression="gzip")  # type: ignore[arg-type]
    assert unique_path(path) == tmp_path / "a.1.mcap"
    assert unique_path(tmp_path / "fresh.mcap") == tmp_path / "fresh.mcap"


def test_failed_open_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def full_disk(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full_disk)
    path = tmp_path / "never.mcap"
    with pytest.raises(OSError, match="No space left"):
        McapRecorder(path)
    assert not path.exists()  # a retry loop on a full disk does not litter empty files


def test_identical_schemas_are_stored_once(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    with McapRecorder(path) as rec:
        rec.register("/a", "C", CYCLE_SCHEMA)
        rec.register("/b", "C", CYCLE_SCHEMA)
        rec.write("/a", 1, cycle(1))
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    assert len(summary.schemas) == 1 and len(summary.channels) == 2


def test_compression_degrades_when_library_missing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(mcap.writer, "zstandard", None)
    path = tmp_path / "plain.mcap"
    with McapRecorder(path, compression="zstd") as rec:
        assert rec.compression is None
        rec.register("/c", "C", CYCLE_SCHEMA)
        rec.write("/c", 5, cycle(5))
    assert [m.message for m in read_messages(path)] == [cycle(5)]


# ---------------------------------------------------------------------------------------------
# Durability without a subprocess
# ---------------------------------------------------------------------------------------------


def test_flush_puts_complete_chunks_on_disk(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    rec = McapRecorder(path, flush_interval_s=None)
    rec.register("/c", "C", CYCLE_SCHEMA)
    for i in range(100):
        rec.write("/c", i, cycle(i))
    rec.flush()
    crashed = snapshot(path, tmp_path / "crashed.mcap")
    for i in range(100, 110):  # buffered, not flushed: lost in a crash
        rec.write("/c", i, cycle(i))
    assert not is_complete(crashed)
    assert [m.message for m in read_messages(crashed)] == [cycle(i) for i in range(100)]
    # The mcap indexed reader cannot open such a file (FACTS.md); read_messages can.
    with open(crashed, "rb") as stream, pytest.raises(McapError):
        list(make_reader(stream).iter_messages())
    rec.close()
    assert len(list(read_messages(path))) == 110


def test_timer_flush_on_write(tmp_path: Path) -> None:
    now = [0]
    path = tmp_path / "timer.mcap"
    rec = McapRecorder(path, flush_interval_s=0.5, clock=lambda: now[0])
    rec.register("/c", "C", CYCLE_SCHEMA)
    rec.write("/c", 0, cycle(0))
    assert rec.flush_due_in_ns() == 500_000_000
    now[0] = 400_000_000
    rec.write("/c", 1, cycle(1))
    assert list(read_messages(snapshot(path, tmp_path / "a.mcap"))) == []  # not due yet
    now[0] = 500_000_000
    rec.write("/c", 2, cycle(2))  # due: this write closes the chunk and fsyncs
    assert rec.last_flush_ns == 500_000_000
    assert rec.flush_due_in_ns() is None  # nothing unflushed
    got = [m.message for m in read_messages(snapshot(path, tmp_path / "b.mcap"))]
    assert got == [cycle(0), cycle(1), cycle(2)]
    rec.close()


def test_chunk_hooks_work_on_installed_mcap(tmp_path: Path) -> None:
    """Both ways of forcing a chunk out work with the installed mcap version."""
    assert rec_mod._finish_chunk is (
        rec_mod._finish_chunk_public if hasattr(Writer, "flush") else rec_mod._finish_chunk_private
    )
    for hook in (rec_mod._finish_chunk_public, rec_mod._finish_chunk_private):
        if hook is rec_mod._finish_chunk_public and not hasattr(Writer, "flush"):
            continue
        path = tmp_path / f"{hook.__name__}.mcap"
        rec = McapRecorder(path, flush_interval_s=None)
        rec.register("/c", "C", CYCLE_SCHEMA)
        rec.write("/c", 1, cycle(1))
        hook(rec._writer)
        rec._stream.flush()
        got = [m.message for m in read_messages(snapshot(path, tmp_path / "snap.mcap"))]
        assert got == [cycle(1)], hook.__name__
        rec.write("/c", 2, cycle(2))
        rec.close()
        assert [m.message for m in read_messages(path)] == [cycle(1), cycle(2)]


@pytest.mark.parametrize("compression", ["zstd", None])
def test_any_truncation_reads_a_prefix_and_recovers(
    tmp_path: Path, compression: rec_mod.Compression
) -> None:
    """Cut a finished file at many offsets: never raises, always a prefix of what was written."""
    path = tmp_path / "full.mcap"
    with McapRecorder(path, chunk_size=2048, compression=compression) as rec:
        rec.register("/c", "C", CYCLE_SCHEMA)
        rec.register("/log", FOXGLOVE_LOG_SCHEMA_NAME, FOXGLOVE_LOG_SCHEMA)
        rec.add_metadata("run", {"id": "42"})
        for i in range(600):
            rec.write("/c", i, cycle(i))
            if i % 50 == 0:
                rec.write("/log", i, log_message(i, LogLevel.WARNING, f"w{i}"))
                rec.flush()
    full = list(read_messages(path))
    data = path.read_bytes()
    cut_path = tmp_path / "cut.mcap"
    counts = []
    for cut in [*range(0, 64), *range(64, len(data), 97), len(data) - 1]:
        cut_path.write_bytes(data[:cut])
        got = list(read_messages(cut_path))
        assert got == full[: len(got)], cut
        counts.append(len(got))
    assert counts == sorted(counts) and counts[-1] > 0.9 * len(full)

    cut_path.write_bytes(data[: len(data) * 2 // 3])
    partial = list(read_messages(cut_path))
    dst = tmp_path / "recovered.mcap"
    assert recover(cut_path, dst) == len(partial) > 0
    assert is_complete(dst)
    assert list(read_messages(dst)) == partial
    with open(dst, "rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["run"] == {"id": "42"}
        assert metadata["airspring.recovery"]["messages"] == str(len(partial))
        assert reader.get_header().library == "airspring-rt"


def test_read_messages_edge_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert list(read_messages(empty)) == []
    half_magic = tmp_path / "half.mcap"
    half_magic.write_bytes(b"\x89MCA")
    assert list(read_messages(half_magic)) == []
    assert recover(half_magic, tmp_path / "half_rec.mcap") == 0
    assert is_complete(tmp_path / "half_rec.mcap")
    not_mcap = tmp_path / "junk.mcap"
    not_mcap.write_bytes(b"hello world, not mcap")
    with pytest.raises(RecorderError):
        list(read_messages(not_mcap))
    with pytest.raises(RecorderError):
        recover(not_mcap, not_mcap)
    no_messages = tmp_path / "none.mcap"
    with McapRecorder(no_messages) as rec:
        rec.register("/c", "C", CYCLE_SCHEMA)
    assert list(read_messages(no_messages)) == []


# ---------------------------------------------------------------------------------------------
# Crash durability: a writer process killed with SIGKILL
# ---------------------------------------------------------------------------------------------

CHILD = r"""
import sys, time
from drivers.recorder import McapRecorder, schema_for_fields
fields = {"seq": int, "t_ns": int, **{f"x{k}": float for k in range(23)}}
rec = McapRecorder(sys.argv[1], flush_interval_s=0.2, chunk_size=64 * 1024)
rec.register("/cycle", "airspring.Cycle", schema_for_fields(fields))
seq = 0
while True:
    t_ns = time.monotonic_ns()
    msg = {"seq": seq, "t_ns": t_ns, **{f"x{k}": seq * 1e-3 + k for k in range(23)}}
    rec.write("/cycle", t_ns, msg)
    if seq % 20 == 0:
        sys.stdout.write(f"{seq} {t_ns}\n")
        sys.stdout.flush()
    seq += 1
    time.sleep(0.0005)
"""


def test_sigkill_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    reported: list[tuple[int, int]] = []
    try:
        assert child.stdout is not None
        for line in child.stdout:
            seq, t_ns = map(int, line.split())
            reported.append((seq, t_ns))
            if t_ns - reported[0][1] >= 2_500_000_000:  # 2.5 s of recording
                break
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
        if child.stdout is not None:
            child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    assert len(reported) > 10, "the writer did not run"

    assert not is_complete(path)
    messages = list(read_messages(path, "/cycle"))
    seqs = [m.message["seq"] for m in messages]
    assert seqs == list(range(len(seqs))), "messages are missing or out of order"
    assert all(m.log_time_ns == m.message["t_ns"] for m in messages)
    last_t_ns = reported[-1][1]
    must_have = [seq for seq, t_ns in reported if t_ns <= last_t_ns - 1_000_000_000]
    assert must_have, "not enough history"
    assert max(must_have) < len(seqs), (
        f"lost messages older than 1 s: have {len(seqs)}, need > {max(must_have)}"
    )

    dst = tmp_path / "recovered.mcap"
    assert recover(path, dst) == len(messages)
    with open(dst, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(messages)
        assert len(summary.chunk_indexes) >= 1
        recovered = [json.loads(m.data)["seq"] for _, _, m in reader.iter_messages()]
    assert recovered == seqs


# ---------------------------------------------------------------------------------------------
# RecorderThread
# ---------------------------------------------------------------------------------------------


class GatedRecorder(McapRecorder):
    """A real recorder whose writes wait at a gate: the slowest disk imaginable."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.entered = threading.Event()
        self.gate = threading.Event()

    def write_raw(
        self,
        channel: str | int,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
    ) -> None:
        self.entered.set()
        self.gate.wait(60)
        super().write_raw(channel, log_time_ns, data, publish_time_ns)


def test_thread_drops_and_counts_when_full_and_offer_never_blocks(tmp_path: Path) -> None:
    rec = GatedRecorder(tmp_path / "gated.mcap")
    rec.register("/c", "C", CYCLE_SCHEMA)
    thread = RecorderThread(rec, queue_size=8)
    thread.start()
    try:
        assert thread.offer("/c", 0, cycle(0))
        assert rec.entered.wait(30), "the writer never took the first report"
        # The writer is now blocked inside write_raw. Offer from a helper thread so that a
        # blocking offer would fail this test instead of hanging it.
        results: list[bool] = []
        producer = threading.Thread(
            target=lambda: results.extend(thread.offer("/c", i, cycle(i)) for i in range(1, 1001))
        )
        producer.start()
        producer.join(30)
        assert not producer.is_alive(), "offer blocked"
        assert not rec.gate.is_set()
        assert results == [True] * 8 + [False] * 992
        stats = thread.stats()
        assert (stats.offered, stats.dropped, stats.queued, stats.written) == (1001, 992, 8, 0)
    finally:
        rec.gate.set()
        thread.stop()
    stats = thread.stats()
    assert (stats.written, stats.dropped, stats.lost, stats.errors) == (9, 992, 0, 0)
    assert not thread.alive
    assert [m.message["seq"] for m in read_messages(tmp_path / "gated.mcap")] == list(range(9))
    assert not thread.offer("/c", 2000, cycle(2000))  # after stop: dropped, not raised
    assert thread.stats().dropped == 993


def test_thread_writes_flushes_when_idle_and_closes(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"

    def open_recorder() -> McapRecorder:
        rec = McapRecorder(path, flush_interval_s=0.05)
        rec.register("/c", "C", CYCLE_SCHEMA)
        return rec

    with RecorderThread(open_recorder) as thread:
        for i in range(50):
            assert thread.offer("/c", i, cycle(i))
        # No more writes: the idle thread's timer flush must still put them on disk.
        deadline = time.monotonic() + 20
        got: list[Any] = []
        while time.monotonic() < deadline and len(got) < 50:
            time.sleep(0.02)
            got = [m.message for m in read_messages(snapshot(path, tmp_path / "snap.mcap"))]
        assert got == [cycle(i) for i in range(50)]
        assert thread.stats().last_flush_ns is not None
        assert not is_complete(path)
    stats = thread.stats()
    assert stats.offered == stats.written == 50 and stats.errors == 0
    assert stats.bytes_written == sum(len(encode_json(cycle(i))) for i in range(50))
    assert stats.files_opened == 1 and stats.file_bytes == path.stat().st_size
    assert is_complete(path)


def test_thread_counts_bad_payloads_and_unknown_topics(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    rec = McapRecorder(path)
    rec.register("/c", "C", CYCLE_SCHEMA)
    thread = RecorderThread(rec)
    thread.start()
    thread.offer("/c", 0, cycle(0))
    thread.offer("/c", 1, {"bad": object()})
    thread.offer("/elsewhere", 2, cycle(2))
    thread.offer("/c", 3, cycle(3))
    thread.stop()
    stats = thread.stats()
    assert (stats.written, stats.lost, stats.errors, stats.dropped) == (2, 2, 2, 0)
    assert thread.last_error is not None and "/elsewhere" in thread.last_error
    assert [m.message["seq"] for m in read_messages(path)] == [0, 3]


def assert_balanced(thread: RecorderThread) -> None:
    stats = thread.stats()
    assert stats.offered == stats.dropped + stats.written + stats.lost, stats


def test_thread_survives_a_path_that_cannot_be_created(tmp_path: Path) -> None:
    blocker = tmp_path / "regular_file"
    blocker.write_text("not a directory")
    thread = RecorderThread(lambda: McapRecorder(blocker / "x.mcap"), retry_interval_s=0.0)
    thread.start()
    for i in range(100):
        assert thread.offer("/c", i, cycle(i))  # no exception reaches the caller
    assert thread.alive
    thread.stop()
    stats = thread.stats()
    assert stats.errors >= 1 and stats.written == 0 and stats.lost == 100
    assert stats.files_opened == 0
    assert thread.last_error is not None and "NotADirectoryError" in thread.last_error
    assert_balanced(thread)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_thread_survives_a_full_disk() -> None:
    # /dev/full: every write fails with ENOSPC, as on a full file system.
    thread = RecorderThread(lambda: McapRecorder("/dev/full", overwrite=True), retry_interval_s=0.0)
    thread.start()
    for i in range(20):
        thread.offer("/c", i, cycle(i))
    thread.stop()
    stats = thread.stats()
    assert stats.errors >= 1 and stats.written == 0
    assert thread.last_error is not None and "No space left on device" in thread.last_error
    assert_balanced(thread)


class FillingDisk(io.BytesIO):
    """A stream on a disk that fills up: a short write, then ENOSPC."""

    def __init__(self, capacity: int) -> None:
        super().__init__()
        self.capacity = capacity

    def write(self, data: Any) -> int:
        room = self.capacity - self.tell()
        if len(data) > room:
            super().write(bytes(data)[: max(room, 0)])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().write(data)


def test_thread_reopens_a_new_file_after_a_write_failure(tmp_path: Path) -> None:
    disk = FillingDisk(capacity=8000)
    second = tmp_path / "second.mcap"
    opened: list[str] = []

    def open_recorder() -> McapRecorder:
        rec = (
            McapRecorder(disk, flush_interval_s=0)
            if not opened
            else McapRecorder(second, flush_interval_s=0)
        )
        opened.append("x")
        rec.register("/c", "C", CYCLE_SCHEMA)
        return rec

    thread = RecorderThread(open_recorder, queue_size=1000, retry_interval_s=0.0)
    thread.start()
    for i in range(200):
        assert thread.offer("/c", i, cycle(i))
    thread.stop()
    stats = thread.stats()
    assert stats.files_opened == 2 and stats.errors == 1 and stats.dropped == 0
    assert stats.lost >= 1
    assert thread.last_error is not None and "No space left on device" in thread.last_error
    assert_balanced(thread)

    # The abandoned file reads as a crashed file: a prefix of the reports.
    first_file = tmp_path / "first.mcap"
    first_file.write_bytes(disk.getvalue())
    first = [m.message["seq"] for m in read_messages(first_file)]
    assert first == list(range(len(first))) and len(first) > 0
    # The new file holds the rest, contiguous, up to the last report.
    assert is_complete(second)
    rest = [m.message["seq"] for m in read_messages(second)]
    assert rest == list(range(rest[0], 200))
    assert len(first) + len(rest) + stats.lost == 200


def test_rotation_by_size_keeps_every_message(tmp_path: Path) -> None:
    """Files rotate once they pass the size limit; every offered message is in exactly one
    complete file, in order."""
    from drivers.recorder import McapRecorder, RecorderThread, is_complete, read_messages
    from drivers.recorder import schema_for_fields as sff

    counter = iter(range(1000))

    def factory() -> McapRecorder:
        rec = McapRecorder(
            tmp_path / f"run-{next(counter):03d}.mcap", flush_interval_s=0.0, fsync=False
        )
        rec.register("/t", "T", sff({"i": int, "pad": str}))
        return rec

    th = RecorderThread(factory, rotate_bytes=64 * 1024, queue_size=10_000)
    th.start()
    for i in range(5000):
        assert th.offer("/t", i, {"i": i, "pad": "x" * 40})
    th.stop()
    st = th.stats()
    files = sorted(tmp_path.glob("run-*.mcap"))
    assert st.rotations >= 2 and len(files) == st.rotations + 1
    seen = [m.message["i"] for f in files for m in read_messages(f)]
    assert seen == list(range(5000))
    assert all(is_complete(f) for f in files)
