"""Issue 7 acceptance: the daemon's MCAP recording survives kill -9, rotates, and outlives a full
disk and an unwritable directory without stopping the loop.

The daemon runs as a subprocess on the embedded default (config/sim.yaml through the overlay of
tests/test_daemon.py), except the rotation test: ``daemon.record.rotate_size`` cannot go below
1 MiB and a 250 Hz run writes ~19 KB/s, so a subprocess would need ~55 s to rotate once. That
test runs :class:`airspring_rt.app.daemon.Daemon` in-process with the size limit lowered past
the config's range, which still exercises the daemon's own file factory (names, the config
message at the head of each file, same-second names) and its RecorderThread.

Both the daemon and this test read CLOCK_MONOTONIC (``time.monotonic_ns``; a cycle's ``t_ns``
is the runner's wake-up time on it), so the data lost at a kill is measured directly: the kill
instant minus the ``t_ns`` of the last cycle on disk.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import os
import re
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from drivers.recorder import is_complete, read_messages
from tests.test_daemon import BIN, Daemon, _free_port, _start, _write_config
from tests.test_mcap_node import _validate, node_reader

__all__ = ["node_reader"]  # the fixture, imported for the tests below

CYCLE = "/airspring/cycle"
CONFIG = "/airspring/config"
EVENTS = "/airspring/events"
PERIOD_NS = 4_000_000  # 250 Hz, control.loop_rate of config/sim.yaml
NAME = re.compile(r"^langley-sim-\d{8}T\d{6}Z(\.\d+)?\.mcap$")
MAX_LOSS_S = 0.5  # the bound on what a kill -9 may lose (flush_interval 0.25 s + a stall)


# -- helpers ---------------------------------------------------------------------------------


def _launch(tmp: Path, record_dir: Path) -> tuple[Daemon, Path]:
    """airspringd with ``--record-dir record_dir``, stderr to a file (polled by the tests, and
    never a full pipe); returns once it answers ``airspringctl status``."""
    port = _free_port()
    cfg = _write_config(tmp, port)
    err_path = tmp / "airspringd.stderr"
    with open(err_path, "w") as err:
        proc = subprocess.Popen(
            [str(BIN / "airspringd"), "--config", str(cfg), "--record-dir", str(record_dir)],
            stdout=subprocess.DEVNULL, stderr=err, text=True, cwd=tmp,
        )  # fmt: skip
    d = Daemon(proc, cfg, port, record_dir)
    try:
        _wait(lambda: proc.poll() is not None or d.ctl("status", timeout=20).returncode == 0, 60)
    except BaseException:
        _stop(d, signal.SIGKILL)
        raise
    assert proc.poll() is None, f"airspringd exited {proc.returncode}: {err_path.read_text()}"
    return d, err_path


def _stop(d: Daemon, sig: int = signal.SIGTERM, timeout_s: float = 20.0) -> int:
    """Signal the daemon by its PID and reap it; SIGKILL if it does not end in time."""
    if d.proc.poll() is None:
        os.kill(d.proc.pid, sig)
    try:
        return d.proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        os.kill(d.proc.pid, signal.SIGKILL)
        d.proc.wait(timeout=10)
        raise AssertionError(
            f"airspringd did not stop within {timeout_s} s of signal {sig}"
        ) from exc


def _wait(cond: Callable[[], bool], timeout_s: float, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@contextlib.contextmanager
def _running(d: Daemon) -> Iterator[Daemon]:
    try:
        yield d
    finally:
        if d.proc.poll() is None:
            with contextlib.suppress(AssertionError):
                _stop(d, signal.SIGKILL)


def _answers(d: Daemon) -> None:
    """The daemon is up and answers ``airspringctl status`` (its state is not the point here:
    on a starved machine the simulated nodes may trip it to fault)."""
    assert d.proc.poll() is None, f"airspringd exited {d.proc.returncode}"
    assert d.status()["state"] in ("disarmed", "armed", "fault")


def _assert_loop_ran(stderr: str, run_s: float) -> None:
    """The "stopped" event: safe outputs confirmed, and the loop ran all along. ``run_s``: how
    long the daemon had run when the test asked it to stop (taken before the signal, so the
    time the stop itself takes on a slow host does not count as cycles owed)."""
    stopped = [e for e in _json_lines(stderr) if e.get("event") == "stopped"]
    assert stopped, stderr[-2000:]
    assert stopped[-1]["safe_outputs_confirmed"] is True
    assert stopped[-1]["cycles"] >= 0.5 * run_s * 1e9 / PERIOD_NS


def _json_lines(text: str) -> list[dict[str, Any]]:
    out = []
    for line in text.splitlines():
        with contextlib.suppress(ValueError):
            obj = json.loads(line)
            if isinstance(obj, dict):
                out.append(obj)
    return out


def _recorder_warning_events(stderr: str) -> list[dict[str, Any]]:
    """Structured (structlog JSON) warnings that are about the recorder."""
    return [
        e
        for e in _json_lines(stderr)
        if e.get("level") == "warning" and "record" in json.dumps(e).lower()
    ]


def _assert_contiguous(
    cycles: list[dict[str, Any]], events: list[dict[str, Any]] | None = None
) -> int:
    """seq increments by one and t_ns increases, message after message.

    With ``events`` (the same file's ``/airspring/events``), a gap is allowed only where the
    daemon said so in the recording: a ``reports_lost`` warning naming the seq after which the
    reports were lost (the I/O process fell behind by more than the report ring holds, e.g. a
    host stall; the loop ran on). Returns how many cycles were lost that way."""
    assert cycles, "no cycles"
    explained = {e["detail"] for e in events or [] if e.get("name") == "reports_lost"}
    lost = 0
    for a, b in itertools.pairwise(cycles):
        if b["seq"] != a["seq"] + 1:
            n = b["seq"] - a["seq"] - 1
            said = [
                d for d in explained if d.startswith(f"{n} cycle report(s) after seq {a['seq']} ")
            ]
            assert n > 0 and said, f"seq gap {a['seq']} -> {b['seq']} not reported in the recording"
            lost += n
        assert b["t_ns"] > a["t_ns"], f"time went back at seq {b['seq']}"
    return lost


def _ctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / "airspringctl"), *args], capture_output=True, text=True, timeout=60, check=False
    )


# -- 1. kill -9 --------------------------------------------------------------------------------


def test_kill_9_loses_at_most_half_a_second_and_the_file_reads_everywhere(
    tmp_path: Path, node_reader: Path, record_property: Callable[[str, object], None]
) -> None:
    d = _start(tmp_path)
    with _running(d):
        # ~750 cycles; every cycle is recorded, armed or not. Slept in short steps, each
        # one's overshoot measured: a host stall in this window delays the daemon's time-based
        # flush as much as this test's wake-ups, and is allowed for in the loss bound below.
        overshoot_s = 0.0
        end = time.monotonic() + 3.0
        while (left := end - time.monotonic()) > 0:
            step = min(0.02, left)
            t = time.monotonic()
            time.sleep(step)
            overshoot_s = max(overshoot_s, time.monotonic() - t - step)
        kill_ns = time.monotonic_ns()
        os.kill(d.proc.pid, signal.SIGKILL)
        d.proc.wait(timeout=10)
    assert d.proc.returncode == -signal.SIGKILL
    files = sorted(d.record_dir.glob("*.mcap"))
    assert len(files) == 1 and NAME.match(files[0].name), files
    crashed = files[0]
    assert not is_complete(crashed)  # no summary: it really is a crashed file

    msgs = list(read_messages(crashed))
    assert msgs[0].topic == CONFIG  # the config heads every file
    cycles = [m.message for m in msgs if m.topic == CYCLE]
    _assert_contiguous(cycles, [m.message for m in msgs if m.topic == EVENTS])
    assert cycles[0]["seq"] == 1  # from the first cycle on
    # one clock in the crashed file too: every cycle at wall time = its monotonic t + 1 offset
    offsets = {m.log_time_ns - m.message["t_ns"] for m in msgs if m.topic == CYCLE}
    assert len(offsets) == 1 and offsets.pop() > 10**18  # epoch ns, not boot time
    loss_s = (kill_ns - cycles[-1]["t_ns"]) * 1e-9
    span_ns = cycles[-1]["t_ns"] - cycles[0]["t_ns"]
    skipped = round(span_ns / PERIOD_NS) - (len(cycles) - 1)
    record_property("kill9_loss_s", round(loss_s, 3))
    record_property("test_sleep_overshoot_s", round(overshoot_s, 3))
    record_property("cycles", len(cycles))
    record_property("skipped_periods", skipped)
    print(f"kill -9: {len(cycles)} cycles on disk, last {loss_s:.3f} s before the kill, "
          f"{skipped} skipped periods over {span_ns * 1e-9:.2f} s")  # fmt: skip
    # the flush interval (0.25 s) + 0.25 s + the longest stall this test saw of itself in the
    # same 3 s: a missing time-based flush still loses the whole run
    assert 0 < loss_s <= MAX_LOSS_S + overshoot_s, (loss_s, overshoot_s)
    run_s = (kill_ns - cycles[0]["t_ns"]) * 1e-9
    assert len(cycles) >= 0.8 * (run_s - MAX_LOSS_S - overshoot_s) * 1e9 / PERIOD_NS

    # the independent reader, in stream mode (no summary to index), sees the same messages
    res = _validate(node_reader, crashed, "--stream")
    assert res["ok"], res
    counts = res["counts"]
    assert isinstance(counts, dict) and counts[CYCLE] == len(cycles)

    # airspringctl report reads the crashed file as it is
    r = _ctl("report", str(crashed), "--no-plot")
    assert r.returncode == 0, r.stderr
    assert f"{len(cycles)} cycles over" in r.stdout and "exec_p99_us" in r.stdout, r.stdout

    # airspringctl recover writes a complete, indexed copy
    fixed = tmp_path / "fixed.mcap"
    r = _ctl("recover", str(crashed), str(fixed))
    assert r.returncode == 0, r.stderr
    assert f": {len(msgs)} messages recovered" in r.stdout, r.stdout
    assert is_complete(fixed)
    assert [m.message for m in read_messages(fixed, CYCLE)] == cycles
    res = _validate(node_reader, fixed)  # indexed mode: summary, chunk indexes, CRCs
    assert res["ok"], res
    assert res["messages"] == len(msgs)
    r = _ctl("recover", str(crashed))  # default destination beside the source
    assert r.returncode == 0 and is_complete(crashed.with_name(crashed.stem + ".recovered.mcap"))
    assert _ctl("report", str(fixed), "--no-plot").returncode == 0


def test_recover_refuses_bad_input_with_exit_2(tmp_path: Path) -> None:
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("not an mcap file\n")
    for args in ([str(not_mcap)], [str(tmp_path / "missing.mcap")], [str(tmp_path)]):
        r = _ctl("recover", *args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("airspringctl")
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob("*.recovered.mcap"))


# -- 2. rotation -------------------------------------------------------------------------------


class _Log:
    """Stands in for the structlog logger (keeps the process's structlog configuration)."""

    def __init__(self) -> None:
        self.events: list[tuple[str, str, dict[str, Any]]] = []

    def __getattr__(self, level: str) -> Callable[..., None]:
        return lambda event, **kw: self.events.append((level, event, kw))


def test_daemon_rotates_files_and_keeps_every_cycle_once(tmp_path: Path) -> None:
    from airspring_rt.app import daemon as daemon_mod
    from airspring_rt.app.config_loader import load_config

    # the loop runs in a spawned process of its own: gc.freeze, timer slack and affinity are
    # applied there, never to the pytest process
    overlay = _write_config(tmp_path, _free_port(), '  record:\n    flush_interval: "50 ms"\n')
    cfg = load_config(overlay)
    # 4 KiB (< the 1 MiB minimum): ~14 files in 3 s at ~19 KB/s, so >= 2 rotations holds even
    # when a slow host records a fraction of the cycles
    record = dataclasses.replace(cfg.daemon.record, rotate_size_bytes=4 * 1024)
    cfg = dataclasses.replace(cfg, daemon=dataclasses.replace(cfg.daemon, record=record))
    rec_dir = tmp_path / "runs"
    dmn = daemon_mod.Daemon(cfg, overlay, record_dir=rec_dir, log=_Log(), duration_s=3.0)
    assert dmn.run() == 0
    assert dmn.recorder is not None
    st = dmn.recorder.stats()
    files = list(rec_dir.glob("*.mcap"))
    # every file opened is on disk (none overwritten); the last rotation may be the last thing
    # the recorder did (a write filled the file, then the stop came before the next write or
    # idle tick opened a new one: the fresh-clone CI saw 52 rotations and 52 files), so the files
    # are the rotations, or the rotations plus the file open at the stop
    assert st.rotations >= 2 and len(files) == st.files_opened, (st, files)
    assert st.files_opened in (st.rotations, st.rotations + 1), (st, files)
    assert st.errors == 0 and st.lost == 0 and st.dropped == 0, st
    assert all(NAME.match(f.name) for f in files), files
    assert all(is_complete(f) for f in files)  # rotation closes each file with its summary

    per_file = []
    for f in files:
        msgs = list(read_messages(f))
        assert msgs[0].topic == CONFIG and msgs[0].message["yaml"] == overlay.read_text()
        assert sum(m.topic == CONFIG for m in msgs) == 1
        per_file.append(msgs)
    per_file.sort(key=lambda msgs: msgs[0].log_time_ns)
    cycles = [m.message for msgs in per_file for m in msgs if m.topic == CYCLE]
    _assert_contiguous(cycles)  # in file order: every cycle exactly once, none lost between
    assert cycles[0]["seq"] == 1
    assert sum(len(msgs) for msgs in per_file) == st.written + len(files)  # + config by factory
    assert dmn.shared.dropped_reports == 0 and len(cycles) == dmn.shared.cycles


# -- 3. disk full ------------------------------------------------------------------------------


def test_disk_full_is_survived_and_recording_resumes(tmp_path: Path) -> None:
    mnt = tmp_path / "runs"
    mnt.mkdir()
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(mnt)],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs (needs root): {res.stderr.strip()[:200]}")
    try:
        filler = mnt / "filler"
        filler.write_bytes(b"\0" * (256 * 1024))  # leaves ~44 KiB: about 2 s of recording
        d, err_path = _launch(tmp_path, mnt)
        t0 = time.monotonic()
        with _running(d):
            _wait(lambda: "No space left on device" in err_path.read_text(), 30, "ENOSPC")
            _answers(d)  # the loop and the consumer go on
            first = list(mnt.glob("*.mcap"))
            assert len(first) == 1, first
            filler.unlink()  # space again: the recorder opens a new file on its next retry
            _wait(lambda: len(list(mnt.glob("*.mcap"))) == 2, 15, "a new file after the retry")
            time.sleep(1.0)
            _answers(d)
            run_s = time.monotonic() - t0
            assert _stop(d) == 0
        stderr = err_path.read_text()
        _assert_loop_ran(stderr, run_s)
        assert re.search(r"MCAP recorder \w+.*No space left on device", stderr)

        crashed = first[0]
        assert not is_complete(crashed)  # abandoned at the failure, readable as a crashed file
        before_msgs = list(read_messages(crashed))
        before = [m.message for m in before_msgs if m.topic == CYCLE]
        _assert_contiguous(before, [m.message for m in before_msgs if m.topic == EVENTS])
        assert before[0]["seq"] == 1
        (resumed,) = [f for f in mnt.glob("*.mcap") if f != crashed]
        assert is_complete(resumed)  # closed properly at SIGTERM
        msgs = list(read_messages(resumed))
        assert msgs[0].topic == CONFIG
        after = [m.message for m in msgs if m.topic == CYCLE]
        lost = _assert_contiguous(after, [m.message for m in msgs if m.topic == EVENTS])
        gap_s = (after[0]["t_ns"] - before[-1]["t_ns"]) * 1e-9
        print(
            f"disk full: {len(before)} cycles before, {len(after)} after, {gap_s:.2f} s gap; "
            f"{lost} report(s) lost in the resumed file, each reported there"
        )
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=30, check=False)
    assert _recorder_warning_events(stderr), "no structured warning about the recorder"


# -- 4. unwritable directory -------------------------------------------------------------------


def test_unwritable_record_dir_is_survived_and_retried(tmp_path: Path) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file: nothing can be created under it, not even by root\n")
    rec_dir = blocker / "runs"
    d, err_path = _launch(tmp_path, rec_dir)
    t0 = time.monotonic()
    with _running(d):
        _wait(lambda: "Not a directory" in err_path.read_text(), 20, "the open error")
        _answers(d)
        blocker.unlink()
        blocker.mkdir()  # the directory can be made now: the next retry records
        _wait(lambda: any(rec_dir.glob("*.mcap")), 15, "a file after the retry")
        time.sleep(0.8)
        _answers(d)
        run_s = time.monotonic() - t0
        assert _stop(d) == 0
    stderr = err_path.read_text()
    assert re.search(r"MCAP recorder open: NotADirectoryError", stderr), stderr[-2000:]
    _assert_loop_ran(stderr, run_s)
    (f,) = rec_dir.glob("*.mcap")
    assert is_complete(f)
    msgs = list(read_messages(f))
    assert msgs[0].topic == CONFIG
    _assert_contiguous(
        [m.message for m in msgs if m.topic == CYCLE],
        [m.message for m in msgs if m.topic == EVENTS],
    )
    assert _recorder_warning_events(stderr), "no structured warning about the recorder"
