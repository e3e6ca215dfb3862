"""The daemon's loop process: the control cycle, the I/O port and the nodes' heartbeats alone.

:mod:`airspring_rt.app.daemon` (the I/O process) spawns :func:`loop_main` with a
:class:`LoopSpec`. Only this process asks for SCHED_FIFO, CPU affinity and locked memory
(:func:`~airspring_rt.app.rt.prepare_realtime`); MAVLink, recording and logs stay in the I/O
process at normal priority, so neither traffic nor the recorder shares a GIL with the cycle.

Between the two, two :class:`~airspring_rt.app.shmring.Ring` s:

* ``to_io`` (loop → I/O): ``("r", report, late_ns, missed_total)`` per cycle and messages
  (``"started"``, ``"sim"``, ``"swapped"``, ``"log"``, ``"stopped"``, ``"fatal"``). A report that
  finds the ring full is dropped and counted; a report that carries events, command results or
  a state change, and every message, waits in a bounded backlog in this process and is offered
  again next cycle — the loop never waits for the I/O process.
* ``to_loop`` (I/O → loop): ``("cmd", Command)``, ``("cycle", ControlCycle)`` (a new config or
  parameter set, built and validated in the I/O process; swapped in between two cycles, only
  while disarmed and with no command in that cycle), ``("sim", seq, kind, params)`` (the
  embedded simulator's fault and input requests, applied by this process between cycles, so
  the simulator is never mutated from another thread), ``("stop",)``.

READY and WATCHDOG come from here, from completed cycles. If the I/O process dies (its pid is
no longer our parent) or hangs (no message from it for ``daemon.io_stall``, 5 s by default; it
sends ``("alive",)`` every 100 ms when it has nothing else to send — a hung I/O process means
nobody can disarm, record or see the stand, and systemd's watchdog, fed from here, would not
notice) the loop writes the de-energised outputs until the nodes confirm them and exits 3 (4 if
they never confirmed); the nodes' own watchdogs then hold them there. SIGTERM to this process
does the same.
"""

from __future__ import annotations

import collections
import contextlib
import os
import pickle
import signal
import time
import traceback
from dataclasses import dataclass
from typing import Any

from airspring_rt.app.rt import RealtimeRunner, RealtimeStatus, prepare_realtime
from airspring_rt.app.sdnotify import SdNotifier
from airspring_rt.app.shmring import Ring, ordering_blockers
from airspring_rt.config import StandConfig
from airspring_rt.cycle import Command, CommandKind, ControlCycle, CycleReport
from airspring_rt.errors import AirspringError
from airspring_rt.io import Measurements, Outputs
from airspring_rt.supervisor import State

EXIT_IO_GONE = 3  # the loop ended because the I/O process died or hung; safe outputs confirmed
EXIT_IO_GONE_UNCONFIRMED = 4  # ... and the nodes never confirmed the safe outputs
BACKLOG_MAX = 4096  # reports with events/results and messages kept while the ring is full
MAX_INPUTS_PER_CYCLE = 32


class Unbound:
    """The I/O port of a :class:`ControlCycle` built outside the loop process (replaced by the
    loop's own port before the cycle first runs)."""

    def read(self, now_ns: int) -> Measurements:
        raise RuntimeError("a cycle built in the I/O process was run before its port was bound")

    def write(self, outputs: Outputs, now_ns: int) -> None:
        raise RuntimeError("a cycle built in the I/O process was run before its port was bound")


def realtime_blockers(cfg: StandConfig, rt: RealtimeStatus) -> tuple[str, ...]:
    """The real-time requirements of ``cfg`` that did not take effect, as pre-arm refusals."""
    req = [r.strip() for r in cfg.daemon.realtime.require.split(",") if r.strip()]
    missing = rt.missing([r for r in req if r != "none"])
    return tuple(f"real-time: {m} did not take effect" for m in missing)


def build_cycle(cfg: StandConfig, rt: RealtimeStatus, io: Any = None) -> ControlCycle:
    return ControlCycle(
        cfg, io if io is not None else Unbound(), time.perf_counter_ns,
        extra_blockers=realtime_blockers(cfg, rt) + ordering_blockers(),
    )  # fmt: skip


# -- the I/O port ---------------------------------------------------------------------------


class LoopPort:
    """What the loop drives around each cycle: ``io`` (the cycle's :class:`IoPort`), the
    simulator's or the nodes' side before and after, and requests only a simulator can take."""

    description: dict[str, object]

    def __init__(self, io: Any) -> None:
        self.io = io

    def before(self, now_ns: int) -> None:
        del now_ns

    def after(self, now_ns: int, state: str, mode: str) -> None:
        del now_ns
        self.io.set_status(state, mode)

    def request(self, kind: str, name: str, value: float, flag: bool) -> tuple[bool, str]:
        del kind, name, value, flag
        return False, "no simulator here: this is the real stand"

    def sim_state(self) -> dict[str, object] | None:
        """The embedded simulator's injected faults and inputs (status); None on a stand."""
        return None

    def close(self) -> None:
        self.io.close()


class SimPort(LoopPort):
    """The embedded simulator (``config/sim.yaml``): plant and nodes on a ``virtual`` CAN bus,
    stepped in the loop process around each cycle — the plant advances by the measured time,
    the nodes report, the cycle runs, the nodes take the commands. Fault and input requests
    arrive through the loop's command ring and are applied between cycles."""

    def __init__(self, rig: Any) -> None:
        super().__init__(rig.io)
        self.rig = rig
        self._last_ns: int | None = None

    def before(self, now_ns: int) -> None:
        if self._last_ns is not None:
            self.rig.stand.advance((now_ns - self._last_ns) * 1e-9)
        self._last_ns = now_ns
        self.rig.before_cycle(now_ns)

    def after(self, now_ns: int, state: str, mode: str) -> None:
        self.rig.after_cycle(now_ns, state, mode)

    def request(self, kind: str, name: str, value: float, flag: bool) -> tuple[bool, str]:
        from sim_plant.faults import FAULTS, FaultError

        rig = self.rig
        if kind == "sim_fault":
            try:
                if flag:
                    rig.stand.faults.set(name, value if FAULTS[name] is not None else None)
                else:
                    rig.stand.faults.clear(name)
            except (FaultError, KeyError) as exc:
                return False, str(exc)
            return True, f"fault {name} {'on' if flag else 'cleared'}"
        if name == "estop":
            rig.ecus.estop_ok = flag
        elif name == "personnel_zone":
            rig.ecus.zone_clear = flag
        else:
            return False, f"no simulator input {name!r}"
        return True, f"{name} {'good' if flag else 'bad'}"

    def sim_state(self) -> dict[str, object] | None:
        rig = self.rig
        return {
            "faults": dict(rig.stand.faults.active),
            "inputs": {"estop_ok": rig.ecus.estop_ok, "zone_clear": rig.ecus.zone_clear},
        }

    def close(self) -> None:
        self.rig.close()


def build_port(cfg: StandConfig) -> LoopPort:
    """The one factory of the loop's I/O port, from the config (the embedded simulator when
    ``sim:`` is set, otherwise the stand's CAN bus)."""
    from airspring_rt.app.simrig import build_sim_can, load_codec
    from drivers.can_io import CanIo, open_bus

    if cfg.sim is not None:
        from sim_plant.stand import SimulatedStand

        rig = build_sim_can(cfg, SimulatedStand(cfg), seed=cfg.sim.seed)
        port: LoopPort = SimPort(rig)
        port.description = {
            "path": f"simulated stand on CAN ({cfg.can.protocol})", "channel": rig.channel,
        }  # fmt: skip
        return port
    if cfg.can.protocol == "canopen":
        from drivers.canopen_io import CanopenIo

        port = LoopPort(CanopenIo(open_bus(cfg.can), cfg, bus_factory=lambda: open_bus(cfg.can)))
        port.description = {
            "path": "CANopen", "interface": cfg.can.interface, "channel": cfg.can.channel,
        }  # fmt: skip
        return port
    codec = load_codec(cfg)
    io = CanIo(open_bus(cfg.can), codec, cfg, bus_factory=lambda: open_bus(cfg.can))
    port = LoopPort(io)
    port.description = {"path": "CAN", "interface": cfg.can.interface, "channel": cfg.can.channel}
    return port


# -- the loop -------------------------------------------------------------------------------


@dataclass
class LoopSpec:
    """Everything the spawned loop process gets (pickled once, at spawn)."""

    cfg: StandConfig
    to_io: tuple[int, int, int]  # Ring.descriptor() of each ring (fds passed to the child)
    to_loop: tuple[int, int, int]
    parent_pid: int
    duration_s: float | None = None
    watchdog_interval_ns: int | None = None
    notify: bool = True


class Loop:
    def __init__(self, spec: LoopSpec, rt: RealtimeStatus, port: LoopPort) -> None:
        self.spec = spec
        self.to_io = Ring.attach(spec.to_io)
        self.to_loop = Ring.attach(spec.to_loop)
        self.cfg = spec.cfg
        self.rt = rt
        self.port = port
        self.cycle = build_cycle(spec.cfg, rt, port.io)
        self.notifier = SdNotifier() if spec.notify else SdNotifier("")
        self.backlog: collections.deque[bytes] = collections.deque()
        self.backlog_lost = 0
        # a swapped-in cycle, still pickled: unpickled only at the swap, while disarmed, not in
        # whichever (armed) period drains it (≈1 ms of a 4 ms period here,
        # benchmarks/bench_cycle_swap.py)
        self.pending_cycle: bytes | None = None
        self.stop_requested = False
        self.stop_reason = ""
        self.runner = RealtimeRunner(spec.cfg.control.period_ns, self._step)
        self._last_state = ""
        self._next_ping = 0
        self.snapshot_wanted = False  # status: a snapshot on request only, never every cycle
        self.io_alive_ns = time.monotonic_ns()  # the I/O process's last "alive"

    # -- messages to the I/O process (never waiting) ---------------------------------------

    def _flush_backlog(self) -> None:
        ring = self.to_io
        bl = self.backlog
        while bl and ring.free() > 0:
            if not ring.offer(bl[0]):  # larger than a slot: it can never go; drop, count
                self.backlog_lost += 1
            bl.popleft()

    def send(self, *msg: object, important: bool = True) -> None:
        data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
        self._flush_backlog()
        if len(data) > self.to_io.slot_bytes - 4:
            self.backlog_lost += 1  # never fits: counted, and it must not block what follows
            return
        if self.backlog or not self.to_io.offer(data):
            if not important:
                if self.backlog:  # the ring may have room, but this must not pass the backlog
                    self.backlog_lost += 1
                return  # a full ring counted it itself
            if len(self.backlog) < BACKLOG_MAX:
                self.backlog.append(data)
            else:
                self.backlog_lost += 1

    # -- one period -------------------------------------------------------------------------

    def _inputs(self) -> list[Command]:
        cmds: list[Command] = []
        msgs = self.to_loop.drain(MAX_INPUTS_PER_CYCLE)
        if msgs:  # any message shows the I/O process alive
            self.io_alive_ns = time.monotonic_ns()
        for msg in msgs:
            tag = msg[0]
            if tag == "cmd":
                cmds.append(msg[1])
            elif tag == "cycle":
                self.pending_cycle = msg[1]
            elif tag == "sim":
                _, seq, kind, name, value, flag = msg
                ok, detail = self.port.request(kind, name, value, flag)
                self.send("sim", seq, ok, detail, kind)
            elif tag == "snapshot":
                self.snapshot_wanted = True
            elif tag == "stop":
                self.stop_requested = True
                self.stop_reason = "stop requested"
            # ("alive",): nothing more to do
        return cmds

    def _swap(self, cmds: list[Command]) -> None:
        data = self.pending_cycle
        if data is None or self.cycle.state is not State.DISARMED or cmds:
            return
        new: ControlCycle = pickle.loads(data)  # our parent built it
        mode = self.cycle.mode
        new.io = self.port.io
        new.continue_after(self.cycle)
        self.cycle = new
        self.cfg = new.cfg
        self.pending_cycle = None
        cmds.append(Command(kind=CommandKind.MODE, mode=mode, source="reload"))
        self.send("swapped", new.cfg.source)

    def _step(self, now_ns: int) -> int:
        cmds = self._inputs()
        if self.pending_cycle is not None:
            self._swap(cmds)
        port = self.port
        port.before(now_ns)
        r: CycleReport = self.cycle.run(now_ns, cmds)
        port.after(now_ns, r.state.value, r.mode.value)
        st = self.runner.stats
        important = bool(r.results or r.events or r.state.value != self._last_state)
        self._last_state = r.state.value
        self.send("r", r, self.runner.last_late_ns, st.missed_periods, important=important)
        if self.snapshot_wanted:
            self.snapshot_wanted = False
            self.send("snap", self._snapshot(now_ns, st))
        wd = self.spec.watchdog_interval_ns
        if wd is not None and now_ns >= self._next_ping:
            self.notifier.watchdog()  # from a completed cycle
            self._next_ping = now_ns + wd // 3
        return r.exec_ns

    def _snapshot(self, now_ns: int, st: Any) -> dict[str, Any]:
        """What only the loop knows, for ``airspringctl status``: the supervisor's and the
        bank's view (:func:`airspring_rt.app.status.safe_loop_snapshot`), the runner's counts,
        the cycle's write failures, the CANopen nodes' health (where the port has nodes of
        its own) and the embedded simulator's faults and inputs."""
        from airspring_rt.app.status import safe_loop_snapshot

        snap = safe_loop_snapshot(self.cycle, now_ns)
        snap["runner"] = {
            "cycles": st.cycles,
            "missed_periods": st.missed_periods,
            "overruns": st.overruns,
            "lateness": st.lateness.summary(),
            "execution": st.execution.summary(),
            "backlog_lost": self.backlog_lost,
        }
        snap["write_failures"] = self.cycle.write_failures
        health = getattr(self.port.io, "node_health", None)  # the CANopen port's nodes
        if health is not None:
            try:
                snap["nodes"] = health(now_ns)
            except Exception as exc:  # status must never take the loop down
                snap["nodes"] = {"error": f"{type(exc).__name__}: {exc}"}
        snap["sim"] = self.port.sim_state()
        return snap

    def _exchange(self, outputs: Outputs, now: int) -> Measurements:
        """One read/write outside the cycle (boot, shutdown), stepping the embedded simulator."""
        self.port.before(now)
        m: Measurements = self.port.io.read(now)
        self.port.io.write(outputs, now)
        self.port.after(now, "disarmed", self.cycle.mode.value)
        return m

    def wait_for_nodes(self, timeout_s: float = 3.0) -> bool:
        """Boot: hold the de-energised outputs (the nodes need a command to leave "boot") until
        every node reports operational, for at most ``timeout_s``; the loop then starts
        disarmed. If a node never comes, the loop starts anyway and node_lost says so."""
        period = self.cfg.control.period_ns
        deadline = time.monotonic_ns() + int(timeout_s * 1e9)
        while time.monotonic_ns() < deadline:
            m = self._exchange(Outputs.safe(), time.monotonic_ns())
            if m.nodes_ok and m.height_age_ns < 5 * period:
                return True
            time.sleep(period * 1e-9)
        return False

    def safe_shutdown(self) -> bool:
        """Write the de-energised outputs for up to 0.5 s until the nodes confirm them."""
        period = self.cfg.control.period_ns
        deadline = time.monotonic_ns() + 500_000_000
        while time.monotonic_ns() < deadline:
            m = self._exchange(Outputs.safe(), time.monotonic_ns())
            if m.valve_position < 0.01 and not m.bleed_closed and not m.exciter_on:
                return True
            time.sleep(period * 1e-9)
        return False

    def run(self) -> int:
        spec = self.spec
        t_end = (
            None if spec.duration_s is None else time.monotonic_ns() + int(spec.duration_s * 1e9)
        )
        parent = spec.parent_pid
        stall_ns = round(self.cfg.daemon.io_stall_s * 1e9)

        def should_stop() -> bool:
            if self.stop_requested:
                return True
            if os.getppid() != parent:
                self.stop_reason = "the I/O process is gone"
                return True
            if time.monotonic_ns() - self.io_alive_ns > stall_ns:
                # hung, not dead: nobody can disarm, record or see the stand; end as if dead
                self.stop_reason = "the I/O process is hung"
                return True
            if t_end is not None and time.monotonic_ns() >= t_end:
                self.stop_reason = "duration"
                return True
            return False

        nodes = self.wait_for_nodes()
        self.io_alive_ns = time.monotonic_ns()  # the I/O process's silence counts from here
        self.send("log", "info", "nodes", {"operational": nodes})
        self.notifier.ready("disarmed")
        try:
            self.runner.run(should_stop)
        finally:
            confirmed = self.safe_shutdown()
            st = self.runner.stats
            self.send(
                "stopped",
                {
                    "reason": self.stop_reason,
                    "safe_outputs_confirmed": confirmed,
                    "cycles": st.cycles,
                    "missed_periods": st.missed_periods,
                    "lateness": st.lateness.summary(),
                    "lateness_uncapped": st.wakeup.summary(),
                    "execution": st.execution.summary(),
                    "dropped_reports": self.to_io.dropped,
                    "backlog_lost": self.backlog_lost,
                },
            )
            _drain_backlog(self, 2.0 if os.getppid() == parent else 0.0)
            self.port.close()
        if self.stop_reason in ("the I/O process is gone", "the I/O process is hung"):
            # nobody reads the ring: the exit status says it
            return EXIT_IO_GONE if confirmed else EXIT_IO_GONE_UNCONFIRMED
        return 0


def _drain_backlog(loop: Loop, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while loop.backlog and time.monotonic() < deadline:
        loop._flush_backlog()
        time.sleep(0.005)


def loop_main(spec: LoopSpec) -> None:
    """Entry point of the spawned loop process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the I/O process decides; Ctrl-C goes there
    running: list[Loop] = []

    def on_term(signum: int, frame: object) -> None:
        del signum, frame
        if not running:  # still starting: nothing was commanded yet; the nodes hold safe
            os._exit(0)
        for lp in running:
            lp.stop_requested = True
            lp.stop_reason = "SIGTERM"

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # a reload is the I/O process's business
    cfg = spec.cfg
    rtc = cfg.daemon.realtime
    try:
        port = build_port(cfg)
    except Exception as exc:  # e.g. can.CanError: the bus would not open; said, exit non-zero
        code = 2 if isinstance(exc, AirspringError) else 1
        Ring.attach(spec.to_io).offer_obj(("fatal", code, f"{type(exc).__name__}: {exc}"))
        os._exit(code)
    cpus = () if rtc.cpus.strip() == "all" else tuple(int(c) for c in rtc.cpus.split(","))
    rt = prepare_realtime(priority=rtc.priority, cpus=cpus, lock_memory=rtc.lock_memory)
    loop = Loop(spec, rt, port)
    running.append(loop)
    loop.send("started", rt, dict(port.description), os.getpid())
    try:
        code = loop.run()
    except BaseException:  # reported to the I/O process, then exit non-zero
        with contextlib.suppress(Exception):
            loop.to_io.offer_obj(("fatal", 1, traceback.format_exc(limit=8)))
        os._exit(1)
    os._exit(code)


def main() -> None:
    """``python -m airspring_rt.app.loopproc``: the pickled :class:`LoopSpec` on stdin (the
    I/O process starts us so; a fresh interpreter that imports only what the loop needs)."""
    import sys

    _set_name(b"airspring-loop")
    spec = pickle.loads(sys.stdin.buffer.read())  # our parent wrote it
    sys.stdin.close()
    loop_main(spec)


def _set_name(name: bytes) -> None:
    import ctypes
    import ctypes.util

    lib = ctypes.util.find_library("c")
    if lib is not None:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(lib).prctl(15, name, 0, 0, 0)  # PR_SET_NAME: `ps -L`, `top`


if __name__ == "__main__":
    main()
