"""The daemon's two processes: the shared-memory rings between them, the loop's swap of a new
cycle between two cycles, and what each process does when the other is killed with SIGKILL."""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.loopproc import Loop, LoopSpec, build_cycle, build_port
from airspring_rt.app.rt import RealtimeStatus
from airspring_rt.app.shmring import Ring
from airspring_rt.cycle import Command, CommandKind
from tests.conftest import ROOT
from tests.test_daemon import BIN, _free_port, _write_config

# -- the ring ---------------------------------------------------------------------------------


def test_ring_keeps_order_counts_drops_and_never_waits() -> None:
    r = Ring(4, 64)
    assert [r.offer(bytes([i])) for i in range(6)] == [True] * 4 + [False] * 2
    assert r.dropped == 2 and r.pending() == 4
    assert r.take() == b"\x00"
    assert r.offer(b"late")  # a slot is free again
    assert r.offer(b"x" * 61) is False and r.dropped == 3  # larger than a slot: refused
    assert [r.take() for _ in range(5)] == [b"\x01", b"\x02", b"\x03", b"late", None]
    assert r.offer(b"")  # an empty payload is a payload
    assert r.take() == b""


def test_ring_wraps_many_times() -> None:
    r = Ring(3, 32)
    for i in range(1000):
        assert r.offer_obj(("n", i))
        assert r.drain(10) == [("n", i)]
    assert r.head == 1000 and r.dropped == 0


def test_ring_crosses_a_process_boundary(tmp_path: Path) -> None:
    """A child attaches to the memfd passed to it and writes; we read what it wrote."""
    r = Ring(8, 128)
    code = (
        "import sys; from airspring_rt.app.shmring import Ring\n"
        f"w = Ring.attach({r.descriptor()!r})\n"
        "[w.offer_obj(('child', i)) for i in range(10)]\n"
    )
    subprocess.run([sys.executable, "-c", code], pass_fds=(r.fd,), cwd=ROOT, check=True, timeout=60)
    assert r.drain(100) == [("child", i) for i in range(8)]
    assert r.dropped == 2  # the ring held 8; the child was never blocked


def test_counters_are_never_seen_torn_by_the_other_process() -> None:
    """A child advances ``tail`` (as the consumer does) as fast as it can for a second; every
    value we read of it here is one it held: it never goes back. Regression: the counters were
    written with ``struct.pack_into``, which zeroes the word before packing, so the producer
    now and then read ``tail`` as 0, took a near-empty ring for full and dropped a report (a
    seq gap in a daemon recording every few thousand cycles; 5 % of these reads went back)."""
    from airspring_rt.app.shmring import _TAIL

    r = Ring(8, 64)
    code = (
        "import time; from airspring_rt.app.shmring import Ring, _TAIL\n"
        f"c = Ring.attach({r.descriptor()!r}); v = 1 << 20; end = time.monotonic() + 1.0\n"
        "while time.monotonic() < end:\n"
        "    for _ in range(1000):\n"
        "        v += 1; c._put(_TAIL, v)\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code], pass_fds=(r.fd,), cwd=ROOT)
    reads = back = last = 0
    try:
        while child.poll() is None:
            for _ in range(1000):
                v = r._get(_TAIL)
                back += v < last
                last = max(last, v)
            reads += 1000
    finally:
        if child.poll() is None:
            child.kill()
        child.wait()
    assert child.returncode == 0
    assert last > 1 << 20, "the child never wrote: the test saw nothing"
    assert back == 0, f"{back} of {reads} reads went back (a torn or zeroed counter)"


# -- the loop, in this process ----------------------------------------------------------------


@pytest.fixture
def loop() -> Loop:
    cfg = load_config(ROOT / "config" / "sim.yaml")
    to_io, to_loop = Ring(256, 8192), Ring(8, 256 * 1024)
    spec = LoopSpec(cfg, to_io.descriptor(), to_loop.descriptor(), parent_pid=os.getppid())
    lp = Loop(spec, RealtimeStatus(), build_port(cfg))
    lp._test_rings = (to_io, to_loop)  # type: ignore[attr-defined]
    return lp


def _run(lp: Loop, n: int, t0: int) -> int:
    period = lp.cfg.control.period_ns
    for i in range(n):
        lp._step(t0 + i * period)
    return t0 + n * period


def test_a_new_cycle_is_swapped_in_between_cycles_while_disarmed(loop: Loop) -> None:
    to_io, to_loop = loop._test_rings  # type: ignore[attr-defined]
    try:
        t = _run(loop, 5, 10**9)
        old = loop.cycle
        cfg2 = load_config(ROOT / "config" / "sim.yaml", {"control.g0_scale": 0.5})
        # the I/O process sends it pickled; the loop keeps the bytes until the swap (the
        # unpickle, ~1 ms, never lands in an armed period: benchmarks/bench_cycle_swap.py)
        data = pickle.dumps(build_cycle(cfg2, RealtimeStatus()), protocol=pickle.HIGHEST_PROTOCOL)
        assert to_loop.offer_obj(("cycle", data))
        # a command in the same cycle defers the swap: commands are never lost to a swap
        assert to_loop.offer_obj(("cmd", Command(kind=CommandKind.MODE, seq=7)))
        t = _run(loop, 1, t)
        assert loop.cycle is old
        assert loop.pending_cycle == data  # drained, not yet unpickled
        t = _run(loop, 1, t)
        assert loop.cycle is not old and loop.cycle.cfg.control.g0_scale == 0.5
        assert loop.cycle.io is loop.port.io  # bound to the loop's own port
        msgs = to_io.drain(10_000)
        assert ("swapped", cfg2.source) in msgs
        reports = [m[1] for m in msgs if m[0] == "r"]
        assert [r.seq for r in reports][-2:] == [6, 7]  # seq carries on: a gap means a loss
        assert any(res.command.seq == 7 for r in reports for res in r.results)
        _run(loop, 3, t)
        assert loop.cycle.state.value == "disarmed"
    finally:
        loop.port.close()


def test_the_loop_never_waits_for_a_full_ring(loop: Loop) -> None:
    """The I/O process takes nothing: quiet reports are dropped and counted; reports with a
    result are kept in the backlog and arrive, in order, once the ring drains."""
    to_io, to_loop = loop._test_rings  # type: ignore[attr-defined]
    try:
        n = to_io.slots + 50
        t = _run(loop, n, 10**9)
        assert to_io.pending() == to_io.slots and to_io.dropped >= 40
        to_loop.offer_obj(("cmd", Command(kind=CommandKind.MODE, seq=42)))
        _run(loop, 1, t)
        assert loop.backlog  # it waits here, not in the loop's call
        to_io.drain(to_io.slots)
        _run(loop, 1, t + loop.cfg.control.period_ns)
        got = [m for m in to_io.drain(100) if m[0] == "r"]
        assert any(res.command.seq == 42 for m in got for res in m[1].results)
    finally:
        loop.port.close()


# -- SIGKILL of either process ----------------------------------------------------------------


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def _start(tmp: Path, extra: str = "") -> tuple[subprocess.Popen[str], int, Path]:
    cfg = _write_config(tmp, _free_port(), extra)
    err = tmp / "err.txt"
    proc = subprocess.Popen(
        [str(BIN / "airspringd"), "--config", str(cfg), "--no-record"],
        stdout=subprocess.DEVNULL, stderr=err.open("w"), text=True, cwd=tmp,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if '"event": "nodes"' in err.read_text():
            kids = _children(proc.pid)
            assert len(kids) == 1, kids
            return proc, kids[0], err
        assert proc.poll() is None, err.read_text()
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("the loop never started: " + err.read_text()[-2000:])


def _events(err: Path) -> list[dict[str, object]]:
    return [json.loads(ln) for ln in err.read_text().splitlines() if ln.startswith("{")]


def test_sigkill_of_the_loop_ends_the_io_process_non_zero(tmp_path: Path) -> None:
    proc, loop_pid, err = _start(tmp_path)
    try:
        os.kill(loop_pid, signal.SIGKILL)
        assert proc.wait(timeout=20) == 1
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    ended = [e for e in _events(err) if e["event"] == "loop process ended"]
    assert ended and ended[0]["exit"] == -signal.SIGKILL, _events(err)[-3:]


def test_sigkill_of_the_io_process_makes_the_loop_vent_and_exit(tmp_path: Path) -> None:
    """This test process becomes a child subreaper, so the orphaned loop process is reparented
    to it and its exit status can be read: 3 = it saw the I/O process gone, wrote the safe
    outputs and the nodes confirmed them (4 if they never did)."""
    import ctypes

    from airspring_rt.app.loopproc import EXIT_IO_GONE

    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_child_subreaper = 36
    assert libc.prctl(pr_set_child_subreaper, 1, 0, 0, 0) == 0, ctypes.get_errno()
    loop_pid = -1
    try:
        proc, loop_pid, _ = _start(tmp_path)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 15
        status = None
        while time.monotonic() < deadline:
            pid, st = os.waitpid(loop_pid, os.WNOHANG)  # ours now: reparented to us
            if pid == loop_pid:
                status = st
                break
            time.sleep(0.05)
        assert status is not None, "the loop process outlived the I/O process by 15 s"
        assert os.waitstatus_to_exitcode(status) == EXIT_IO_GONE  # vented, confirmed
        loop_pid = -1
    finally:
        libc.prctl(pr_set_child_subreaper, 0, 0, 0, 0)
        if loop_pid > 0 and Path(f"/proc/{loop_pid}").exists():
            os.kill(loop_pid, signal.SIGKILL)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(loop_pid, 0)


def test_a_hung_io_process_makes_the_loop_vent_and_end(tmp_path: Path) -> None:
    """SIGSTOP the I/O process (hung, not dead: nobody can disarm, record or see the stand):
    after daemon.io_stall of silence the loop writes the safe outputs, has them confirmed and
    exits 3; woken, the I/O process finds its loop gone and exits 1 saying why. (A 1 s stall
    with a 1.0 s lower bound failed in CI at 0.96 s: the silence counts from the last message
    the loop drained, which a starved I/O process may have sent well before the SIGSTOP.)"""
    from airspring_rt.app.loopproc import EXIT_IO_GONE

    proc, loop_pid, err = _start(tmp_path, '  io_stall: "2 s"\n')
    try:
        time.sleep(3.0)  # the loop runs well past io_stall while the I/O process answers
        assert proc.poll() is None and Path(f"/proc/{loop_pid}").exists()
        os.kill(proc.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        deadline = t0 + 20
        state = ""
        while time.monotonic() < deadline:
            try:
                state = Path(f"/proc/{loop_pid}/stat").read_text().split()[2]
            except FileNotFoundError:
                state = "gone"
            if state in ("Z", "gone"):  # exited; its stopped parent cannot reap it yet
                break
            time.sleep(0.05)
        ended_s = time.monotonic() - t0
        assert state in ("Z", "gone"), "the loop kept running under a hung I/O process"
        # counted from the I/O process's last message drained by the loop: normally one 100 ms
        # "alive" before the stop, but the I/O process runs at normal priority and a loaded host
        # can starve it for longer before the SIGSTOP; half of io_stall still catches a unit
        # error (ms for s, a stall not counted at all), the upper bound a stall never noticed
        assert 0.5 * 2.0 <= ended_s < 12.0, ended_s
        os.kill(proc.pid, signal.SIGCONT)
        assert proc.wait(timeout=30) == 1
        ev = [e for e in _events(err) if e.get("event") == "loop process ended"]
        assert ev and ev[-1]["exit"] == EXIT_IO_GONE, ev
        assert "silent longer than daemon.io_stall (2 s)" in str(ev[-1]["reason"])
        stopped = [e for e in _events(err) if e.get("event") == "stopped"]
        assert not stopped or stopped[-1].get("safe_outputs_confirmed") is not False
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if Path(f"/proc/{loop_pid}").exists():
            with contextlib.suppress(ProcessLookupError):
                os.kill(loop_pid, signal.SIGKILL)


def test_simulator_requests_are_applied_by_the_loop_between_cycles(loop: Loop) -> None:
    to_io, to_loop = loop._test_rings  # type: ignore[attr-defined]
    try:
        to_loop.offer_obj(("sim", 3, "sim_input", "estop", 0.0, False))
        to_loop.offer_obj(("sim", 4, "sim_fault", "leak", 1e-6, True))
        to_loop.offer_obj(("sim", 5, "sim_fault", "no_such_fault", 0.0, True))
        _run(loop, 1, 10**9)
        sims = [m for m in to_io.drain(100) if m[0] == "sim"]
        assert sims[0] == ("sim", 3, True, "estop bad", "sim_input")
        assert sims[1][:3] == ("sim", 4, True) and loop.port.rig.stand.faults.on("leak")  # type: ignore[attr-defined]
        assert sims[2][:3] == ("sim", 5, False)
        assert loop.port.rig.ecus.estop_ok is False  # type: ignore[attr-defined]
    finally:
        loop.port.close()


def test_a_message_larger_than_a_slot_is_counted_and_blocks_nothing(loop: Loop) -> None:
    to_io, _ = loop._test_rings  # type: ignore[attr-defined]
    try:
        loop.send("log", "info", "huge", {"text": "x" * 10_000})  # > the 8 KiB slot
        assert loop.backlog_lost == 1 and not loop.backlog
        _run(loop, 3, 10**9)
        assert [m[0] for m in to_io.drain(10)] == ["r", "r", "r"]
    finally:
        loop.port.close()


def _io_side(tmp: Path) -> tuple[Any, list[tuple[str, str, dict[str, object]]]]:
    """The daemon's I/O side in this process (not run), on a free loopback port, with a log
    that keeps (level, event, fields); the caller closes ``dmn.mav``."""
    from airspring_rt.app import daemon as daemon_mod

    cfg_path = _write_config(tmp, _free_port())
    events: list[tuple[str, str, dict[str, object]]] = []

    class Log:
        def __getattr__(self, level: str) -> object:
            return lambda event, **kw: events.append((level, event, kw))

    dmn = daemon_mod.Daemon(load_config(cfg_path), cfg_path, record_dir=None, log=Log())
    return dmn, events


def test_a_report_lost_between_the_processes_is_counted_and_recorded(
    loop: Loop, tmp_path: Path
) -> None:
    """The I/O process sees each cycle's seq: a gap (reports the full ring refused) becomes
    reports_lost in status and a warning event naming where the gap is, so the recording
    explains its own gap. Fed here with the loop's real reports, two of them withheld."""
    to_io, _ = loop._test_rings  # type: ignore[attr-defined]
    dmn, events = _io_side(tmp_path)
    try:
        _run(loop, 6, 10**9)
        reports = [m[1] for m in to_io.drain(10_000) if m[0] == "r"]
        assert [r.seq for r in reports] == [1, 2, 3, 4, 5, 6]
        for r in reports[:2] + reports[4:]:  # seq 3 and 4 never arrive
            dmn._report(r, 0)
        assert dmn.reports_lost == 2
        (warn,) = [kw for lvl, ev, kw in events if kw.get("name") == "reports_lost"]
        assert str(warn["detail"]).startswith("2 cycle report(s) after seq 2 ")
        assert any(m["name"] == "reports_lost" for m in dmn.desk.messages)
    finally:
        dmn.mav.close()
        loop.port.close()


def test_a_parameter_is_acked_only_if_it_can_be_applied_and_reverted_if_not(
    tmp_path: Path,
) -> None:
    """PARAM_SET builds the whole config before the ack (the loader's refusal is the ack's
    reason); a change the daemon then cannot apply (armed in between) puts the table back on
    the value in force, says so, and announces it to every ground station."""
    dmn, events = _io_side(tmp_path)
    try:
        dmn.shared.last_state = "disarmed"
        ok, now, why = dmn.params.try_set("CTL_G0_SCALE", 0.5)
        assert ok and now == 0.5 and why == ""
        dmn.shared.last_state = "armed"  # armed before the consumer applied it
        for name, value in dmn.params.drain_changes():
            dmn._param_change(name, value)
        assert dmn.params.get("CTL_G0_SCALE") == 1.0 and dmn.cfg.control.g0_scale == 1.0
        (warn,) = [kw for lvl, ev, kw in events if lvl == "warning" and kw.get("name") == "param"]
        assert "CTL_G0_SCALE not applied (only while disarmed); it stays 1.0" in str(warn)
        dmn.shared.last_state = "disarmed"
        assert dmn.params.try_set("CTL_G0_SCALE", 0.5)[0]
        for name, value in dmn.params.drain_changes():
            dmn._param_change(name, value)
        assert dmn.cfg.control.g0_scale == 0.5 and dmn.params.get("CTL_G0_SCALE") == 0.5
    finally:
        dmn.mav.close()


def test_a_machine_without_total_store_order_refuses_to_arm() -> None:
    """The rings' plain stores are proven on x86 (TSO) only: elsewhere the daemon's cycle
    carries a named pre-arm refusal (it still runs, records and answers status)."""
    from airspring_rt.app.shmring import ordering_blockers

    assert ordering_blockers("x86_64") == ()
    assert ordering_blockers("AMD64") == ()
    why = ordering_blockers("aarch64")
    assert len(why) == 1 and "aarch64" in why[0] and "total store order" in why[0]
    cfg = load_config(ROOT / "config" / "sim.yaml")
    cyc = build_cycle(cfg, RealtimeStatus())
    assert not any("platform:" in b for b in cyc.extra_blockers)  # this machine is x86
