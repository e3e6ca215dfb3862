"""``airspringd --config FILE``: the composition root that the stand computer runs.

Two processes, and who owns what:

* **the loop process** (:mod:`airspring_rt.app.loopproc`, spawned at start): the
  :class:`~airspring_rt.app.rt.RealtimeRunner` calls one :class:`~airspring_rt.cycle.ControlCycle`
  per period against the I/O port (the stand's CAN bus, or the embedded simulator's plant and
  nodes on a ``virtual`` bus, stepped around each cycle); the nodes' heartbeats; READY and
  WATCHDOG from completed cycles. SCHED_FIFO, affinity and locked memory are applied to it
  alone. No MAVLink, no recording, no logging.
* **the I/O process** (this module, the main process at normal priority): takes the loop's
  reports off a shared-memory ring; sends MAVLink telemetry; polls MAVLink for commands and
  parameter changes and puts them on the loop's bounded command ring; acks each command when
  its result comes back in a report; records events and every report (the recorder thread,
  :class:`drivers.recorder.RecorderThread`); renders logs (one event per state change, trip,
  refusal, command, drop — nothing per cycle). A new config or parameter set is loaded,
  validated and built into a cycle here; the loop swaps it in between two cycles.

Every output of the I/O process is a sink (:mod:`airspring_rt.app.sinks`): the structured
log, the MCAP recorder, the live view, MAVLink telemetry and the report subscribers are
adapters of one :class:`~airspring_rt.app.sinks.ReportSink` interface, registered in one list
(:attr:`Daemon.sinks`, built in ``Daemon.__init__``). Each report and each
:class:`~airspring_rt.app.sinks.Event` goes to every sink in turn; a sink that raises is
counted (``sink_failures`` in status) and logged, rate-limited, and never stops the others.

Start is always ``disarmed``. SIGTERM/SIGINT (to this process): the loop is asked to stop,
writes the safe outputs until the nodes confirm them, ``STOPPING=1``, exit 0. SIGHUP: the
config file is read again and its controller parameters applied — only while disarmed
(otherwise refused and logged). If the loop process ends unasked, this process says so (log,
STATUSTEXT) and exits 1; if this process dies, the loop writes the safe outputs and exits, and
the nodes' watchdogs hold them. Exit status: 0 clean stop, 2 bad configuration, 1 anything else.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import errno
import json
import os
import pickle
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from airspring_rt.app.config_loader import load_config, parse_networks
from airspring_rt.app.lockstep import (
    _EVENT_SCHEMA,
    CYCLE_TOPIC,
    EVENTS_TOPIC,
    _report_schema,
)
from airspring_rt.app.logs import configure_logging
from airspring_rt.app.loophealth import LoopHealth, cannot_hold_period, overrun_advice
from airspring_rt.app.loopproc import LoopSpec, build_cycle
from airspring_rt.app.programme_host import ProgrammeHost
from airspring_rt.app.resolved import resolved_values, source_chain
from airspring_rt.app.rt import RealtimeStatus
from airspring_rt.app.sdnotify import SdNotifier
from airspring_rt.app.shmring import Ring
from airspring_rt.app.sinks import (
    LOG_TOPIC,
    Event,
    LiveViewSink,
    LogSink,
    MavlinkSink,
    RecorderSink,
    Sinks,
    SubscriberSink,
)
from airspring_rt.app.status import StatusDesk, build_status, fit_status
from airspring_rt.config import StandConfig
from airspring_rt.cycle import CycleReport
from airspring_rt.errors import AirspringError, ConfigError
from drivers.mavlink_link import (
    MAX_TEXT_BYTES,
    PROGRAMME_ACTIONS,
    PROGRAMME_NAMES,
    SIM_FAULT_NAMES,
    SIM_INPUT_NAMES,
    STATUS_PREFIX,
    Inbound,
    InboundKind,
    MavlinkComponent,
    ParamSpec,
    ParamTable,
    ParamType,
    load_signing_key,
    report_view,
)
from drivers.recorder import (
    FOXGLOVE_LOG_SCHEMA,
    FOXGLOVE_LOG_SCHEMA_NAME,
    McapRecorder,
    RecorderThread,
    schema_for_fields,
    unique_path,
)

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_CONFIG = 2
# loop -> I/O: ~4 s of reports at 250 Hz; I/O -> loop: commands and whole cycles (config swaps)
REPORT_RING_SLOTS = 1024
REPORT_SLOT_BYTES = 32 * 1024  # a report with every trip's detail at once fits
COMMAND_RING_SLOTS = 64
MAX_PEERS = 32  # ground stations and clients heard within 5 s that get telemetry
COMMAND_SLOT_BYTES = 256 * 1024
CONFIG_TOPIC = "/airspring/config"

# Parameters an operator may change (only while disarmed): MAVLink name -> (config key, spec)
_PARAMS: dict[str, tuple[str, float, float, ParamType]] = {
    "CTL_G0_SCALE": ("control.g0_scale", 0.01, 10.0, ParamType.FLOAT),
    "CTL_SP_SLEW": ("control.setpoint_slew", 0.0, 0.25, ParamType.FLOAT),  # m/s
    "CTL_START_SLEW": ("control.start_slew", 2.54e-5, 0.25, ParamType.FLOAT),  # m/s
    "CTL_FF_ENABLE": ("control.feedforward", 0, 1, ParamType.INT),
    "CTL_COMP_MODE": ("control.gain_compensation", 0, 2, ParamType.INT),  # none, valve, pressure
}
_COMP = ("none", "valve", "pressure")


def _param_value(cfg: StandConfig, name: str) -> float:
    c = cfg.control
    return {
        "CTL_G0_SCALE": c.g0_scale,
        "CTL_SP_SLEW": c.setpoint_slew_m_s,
        "CTL_START_SLEW": c.start_slew_m_s,
        "CTL_FF_ENABLE": float(c.feedforward),
        "CTL_COMP_MODE": float(_COMP.index(c.gain_compensation)),
    }[name]


def _override(name: str, value: float) -> tuple[str, Any]:
    key = _PARAMS[name][0]
    if name == "CTL_FF_ENABLE":
        return key, bool(round(value))
    if name == "CTL_COMP_MODE":
        return key, _COMP[round(value)]
    if name in ("CTL_SP_SLEW", "CTL_START_SLEW"):
        return key, f"{value!r} m/s"
    return key, float(value)


@dataclasses.dataclass
class Shared:
    """The I/O process's view of the loop: counters from its reports, flags set by signals."""

    cycles: int = 0
    dropped_reports: int = 0
    stop: threading.Event = dataclasses.field(default_factory=threading.Event)
    reload: threading.Event = dataclasses.field(default_factory=threading.Event)
    last_state: str = "disarmed"
    # status: the consumer asks, the loop takes a snapshot between two cycles
    snapshot: dict[str, Any] | None = None


ReportSubscriber = Callable[[CycleReport, int], None]


class Daemon:
    """The I/O process: spawns the loop process (:mod:`airspring_rt.app.loopproc`) and serves
    MAVLink, the recorder and the logs from the loop's reports."""

    def __init__(
        self,
        cfg: StandConfig,
        config_path: Path,
        *,
        record_dir: Path | None,
        log: Any,
        duration_s: float | None = None,
        live_port: int | None = None,
    ) -> None:
        self.cfg = cfg
        self.config_path = config_path
        self.log = log
        self.duration_s = duration_s
        self.shared = Shared()
        self._wall_offset_ns = time.time_ns() - time.monotonic_ns()
        self.notifier = SdNotifier()
        self.rt: RealtimeStatus = RealtimeStatus()
        self.record_dir = record_dir
        self.recording = record_dir is not None
        self.to_io = Ring(REPORT_RING_SLOTS, REPORT_SLOT_BYTES)
        self.to_loop = Ring(COMMAND_RING_SLOTS, COMMAND_SLOT_BYTES)
        self.mav = self._build_mavlink()
        self.recorder = self._build_recorder() if record_dir is not None else None
        self._seq = 0
        self._pending: dict[int, Inbound] = {}
        self._pending_sim: dict[int, Inbound] = {}
        self._overrides: dict[str, Any] = {}
        self._proc: Any = None
        self._loop_pid: int | None = None
        self._stopped: dict[str, Any] | None = None
        self._fatal: tuple[int, str] | None = None
        self._started = False
        self.recorder_ok = True
        self._last: CycleReport | None = None
        self.reports_lost = 0  # cycle reports that never arrived (gaps in seq)
        self._arm_warnings: dict[int, str] = {}  # command seq -> the pre-arm warning it got
        self._validated: dict[str, tuple[float, StandConfig]] = {}  # PARAM_SET, checked
        self._last_state: str | None = None
        self._last_mode: str | None = None
        self.health = LoopHealth(cfg.control.period_ns)
        self._health_view: dict[str, object] = {}
        self._health_at_ns = 0
        self.desk = StatusDesk()
        self._snapshot_asked_ns = -1  # when the loop was last asked for a status snapshot
        self.live = self._build_live_view(live_port) if live_port is not None else None
        # every output, in the order each report and event reaches them (airspring_rt.app.sinks)
        self.sinks = Sinks(log)
        self.sinks.register(LogSink(log))
        if self.recorder is not None:
            self.sinks.register(RecorderSink(self.recorder, self._wall, lambda: self.recording))
        if self.live is not None:
            self.sinks.register(LiveViewSink(self.live))
        self.telemetry = MavlinkSink(self.mav, self._telemetry_extra)
        self.sinks.register(self.telemetry)
        # commissioning programmes (airspring_rt.app.programme_host): fed every report
        self.programmes = ProgrammeHost(
            lambda: self.cfg,
            lambda cmd: self._send_to_loop("cmd", cmd),
            lambda: (record_dir or Path(cfg.daemon.record.directory)) / "programmes",
            log,
        )
        self.subscribe(self.programmes.on_report)

    def subscribe(self, fn: ReportSubscriber) -> None:
        """``fn(report, late_ns)`` for every cycle report the I/O process receives, in order
        (commissioning programmes, tests): a sink after the others. Runs in the I/O process;
        must not block."""
        name = getattr(fn, "__qualname__", None) or type(fn).__name__
        self.sinks.register(SubscriberSink(fn, f"subscriber:{name}"))

    # -- construction --------------------------------------------------------------------

    def _build_mavlink(self) -> MavlinkComponent:
        m = self.cfg.daemon.mavlink
        host, _, port = m.address.rpartition(":")
        key = load_signing_key(Path(m.signing_key)) if m.signing_key else None
        state = signing_state_path(Path(m.signing_key)) if m.signing_key else None
        specs = [
            ParamSpec(
                name,
                _param_value(self.cfg, name),
                lo,
                hi,
                type=typ,
                writable_now=lambda: self.shared.last_state == "disarmed",
            )
            for name, (_, lo, hi, typ) in _PARAMS.items()
        ]
        table = ParamTable(specs, on_change=self._validate_param)
        try:
            comp = MavlinkComponent(
                host.strip("[]"),
                int(port),
                system_id=m.system_id,
                component_id=m.component_id,
                signing_key=key,
                signing_state=state,
                params=table,
                telemetry_hz=m.telemetry_rate_hz,
                max_peers=MAX_PEERS,
                allow_networks=parse_networks(m.allow),
            )
        except OSError as exc:
            why = exc.strerror or str(exc)
            if exc.errno == errno.EADDRINUSE:
                why = "address already in use (another airspringd on this port?)"
            raise ConfigError(
                str(self.config_path), "daemon.mavlink.address", why, found=m.address,
                allowed="a free UDP port on this host's address",
            ) from exc  # fmt: skip
        self.params = table
        self.log.info("mavlink", address=m.address, signing=key is not None, allow=m.allow)
        return comp

    def _build_live_view(self, port: int) -> Any:
        """The Foxglove live view (airspring_rt.app.liveview); a port that cannot be bound
        is logged and the daemon runs without it."""
        from airspring_rt.app.liveview import LiveView, LiveViewError

        topics = {
            CYCLE_TOPIC: ("airspring.CycleReport", _report_schema()),
            EVENTS_TOPIC: ("airspring.Event", _EVENT_SCHEMA),
            LOG_TOPIC: (FOXGLOVE_LOG_SCHEMA_NAME, FOXGLOVE_LOG_SCHEMA),
        }
        try:
            live = LiveView(port, topics)
        except (LiveViewError, ImportError) as exc:
            self.log.warning("live view off", reason=str(exc))
            return None
        self.log.info("live view", address=f"ws://{live.host}:{live.port}")
        return live

    def _build_recorder(self) -> RecorderThread:
        assert self.record_dir is not None
        rec_cfg = self.cfg.daemon.record
        directory = self.record_dir
        cfg = self.cfg

        def factory() -> McapRecorder:
            directory.mkdir(parents=True, exist_ok=True)
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            path = unique_path(directory / f"{cfg.stand_id}-{stamp}.mcap")
            rec = McapRecorder(path, flush_interval_s=rec_cfg.flush_interval_s)
            rec.register(CYCLE_TOPIC, "airspring.CycleReport", _report_schema())
            rec.register(EVENTS_TOPIC, "airspring.Event", _EVENT_SCHEMA)
            rec.register(LOG_TOPIC, FOXGLOVE_LOG_SCHEMA_NAME, FOXGLOVE_LOG_SCHEMA)
            rec.register(
                CONFIG_TOPIC,
                "airspring.Config",
                schema_for_fields({"source": str, "yaml": str, "files": str, "resolved": str}),
            )
            rec.write(CONFIG_TOPIC, time.time_ns(), self._config_message())
            return rec

        return RecorderThread(
            factory,
            queue_size=8192,
            rotate_bytes=int(rec_cfg.rotate_size_bytes),
            rotate_interval_s=rec_cfg.rotate_interval_s,
        )

    def _config_message(self) -> dict[str, object]:
        """Once per file: the top file's text, every file of its ``base:`` chain (JSON list of
        {path, text}) and the resolved configuration in force (JSON list of {key, value,
        unit}, SI units as stored)."""
        chain = source_chain(self.config_path) if self.config_path.is_file() else []
        return {
            "source": self.cfg.source,
            "yaml": chain[0][1] if chain else "",
            "files": json.dumps([{"path": p, "text": t} for p, t in chain]),
            "resolved": json.dumps(resolved_values(self.cfg)),
        }

    def _wall(self, t_ns: int) -> int:
        """A loop time (CLOCK_MONOTONIC) as wall-clock epoch ns, the recordings' one clock
        (one offset per run, so log times never step backwards within a run)."""
        return t_ns + self._wall_offset_ns

    # -- the loop process ------------------------------------------------------------------

    def _spawn_loop(self) -> None:
        """Start the loop process: a fresh interpreter (``python -m …loopproc``) that imports
        only the loop's modules; the two rings' memfds are passed to it, the spec on stdin."""
        spec = LoopSpec(
            cfg=self.cfg,
            to_io=self.to_io.descriptor(),
            to_loop=self.to_loop.descriptor(),
            parent_pid=os.getpid(),
            duration_s=self.duration_s,
            watchdog_interval_ns=self.notifier.watchdog_interval_ns,
        )
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "airspring_rt.app.loopproc"],
            stdin=subprocess.PIPE, pass_fds=(self.to_io.fd, self.to_loop.fd),
        )  # fmt: skip
        assert self._proc.stdin is not None
        self._proc.stdin.write(pickle.dumps(spec, protocol=pickle.HIGHEST_PROTOCOL))
        self._proc.stdin.close()

    def _wait_started(self, timeout_s: float = 60.0) -> bool:
        """Until the loop process says it runs (or fails, or dies)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._drain_loop()
            if self._started or self._fatal is not None:
                return self._started
            if self._proc.poll() is not None:
                self._drain_loop()
                return self._started
            if self.shared.stop.is_set():
                self._fatal = (EXIT_OK, "stopped before the loop had started")
                return False
            for inb in self.mav.poll():  # answer "starting" meanwhile; commands wait in the ring
                self._inbound(inb)
            with contextlib.suppress(OSError, ValueError):
                select.select([self.mav.fileno()], [], [], 0.01)
        self._fatal = (EXIT_FAILED, f"the loop process did not start within {timeout_s:.0f} s")
        return False

    def _send_to_loop(self, *msg: object) -> bool:
        """Offer one message to the loop (bounded: a full ring refuses, never waits)."""
        return self.to_loop.offer_obj(msg)

    def _drain_loop(self, limit: int = 4096) -> int:
        """Handle what the loop process sent: reports and messages, in order."""
        got = 0
        for msg in self.to_io.drain(limit):
            tag = msg[0]
            if tag == "r":
                got += 1
                self._report(msg[1], msg[2])
            elif tag == "sim":
                self._sim_result(msg[1], msg[2], msg[3])
            elif tag == "swapped":
                self._log_event(r_t(self._last), "applied", "parameters", f"in force ({msg[1]})")
            elif tag == "log":
                getattr(self.log, msg[1])(msg[2], **msg[3])
            elif tag == "started":
                self._started = True
                self.rt = msg[1]
                self._loop_pid = msg[3]
                self.log.info("io", **msg[2])
                self.log.info("realtime", loop_pid=msg[3], **self.rt.as_dict())
            elif tag == "snap":
                self.shared.snapshot = msg[1]
            elif tag == "stopped":
                self._stopped = msg[1]
            elif tag == "fatal":
                self._fatal = (msg[1], msg[2])
        return got

    def run(self) -> int:
        self._spawn_loop()
        if not self._wait_started():
            code, reason = self._fatal or (EXIT_FAILED, "the loop process ended at start")
            if code == EXIT_OK:
                self.log.info("stopped", reason=reason)
            else:
                self.log.error("start failed", reason=reason, loop_exit=self._proc.returncode)
            if self._proc.poll() is None:
                self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self.mav.close()
            return code
        self.sinks.start()
        self.log.info("started", state="disarmed", config=str(self.config_path))
        code = EXIT_OK
        try:
            code = self._consume()
        finally:
            self._finish()
        return code

    def _finish(self) -> None:
        proc = self._proc
        if proc.poll() is None:
            if not self._send_to_loop("stop"):  # the ring is full: the signal says the same
                proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + 5.0
            while proc.poll() is None and time.monotonic() < deadline:
                self._drain_loop()
                time.sleep(0.01)
            if proc.poll() is None:
                self.log.error("loop process did not stop; killed", pid=proc.pid)
                proc.kill()
            proc.wait(timeout=5.0)
        self._drain_loop()
        self.notifier.stopping("stopped")
        st = self._stopped or {}
        self.shared.cycles = int(st.get("cycles", 0))
        self.shared.dropped_reports = self.to_io.dropped + int(st.get("backlog_lost", 0))
        self.log.info(
            "stopped", **{k: v for k, v in st.items() if k != "dropped_reports"},
            dropped_reports=self.shared.dropped_reports, loop_exit=proc.returncode,
        )  # fmt: skip
        self.sinks.close()
        if self.recorder is not None:
            rst = self.recorder.stats()
            self.log.info(
                "recorder stopped", written=rst.written, lost=rst.lost, dropped=rst.dropped,
                errors=rst.errors, files=rst.files_opened, rotations=rst.rotations,
            )  # fmt: skip
        self.mav.close()

    # -- the consumer (the I/O process's main thread) ----------------------------------------

    def _log_event(
        self, t_ns: int, kind: str, name: str, detail: str, level: str = "info",
        statustext: str | None = None,
    ) -> None:  # fmt: skip
        """One event to every sink (log line, recording, live view; MAVLink STATUSTEXT when
        ``statustext`` is given) and to the status desk."""
        ev = Event(t_ns, kind, name, detail, level, statustext)
        self.sinks.on_event(ev)
        self.desk.note_event(t_ns, time.time_ns(), kind, name, detail)

    def _report(self, r: CycleReport, late_ns: int) -> None:
        """One cycle report from the loop: state changes, events, command results, recording.

        A report the loop could not hand over (the ring full: this process fell seconds behind)
        leaves a gap in ``seq``; it is counted and becomes a warning event, so a recording's
        gap is explained in the recording itself."""
        prev = self._last
        if prev is not None and r.seq > prev.seq + 1:
            lost = r.seq - prev.seq - 1
            self.reports_lost += lost
            self._log_event(
                r.t_ns, "warning", "reports_lost",
                f"{lost} cycle report(s) after seq {prev.seq} never reached the I/O process "
                f"(it fell behind by more than the report ring holds; the loop ran on); "
                f"{self.reports_lost} so far",
                "warning",
            )  # fmt: skip
        self._last = r
        self.health.add(r.t_ns, r.dt_ns, late_ns, r.exec_ns)
        if r.state.value != self._last_state or r.mode.value != self._last_mode:
            self._log_event(r.t_ns, "state", r.state.value, f"{r.state.value} {r.mode.value}")
            self.notifier.status(f"{r.state.value} {r.mode.value}")
            self._last_state, self._last_mode = r.state.value, r.mode.value
            self.shared.last_state = r.state.value
        for ev in r.safety_events:
            lvl = "warning" if ev.kind in ("trip", "refused") else "info"
            self._log_event(r.t_ns, ev.kind, ev.name, ev.detail, lvl, f"{ev.name}: {ev.detail}")
            if ev.kind == "trip" and ev.name == "loop_overrun":
                self._explain_overrun(r.t_ns, ev.detail)
        for res in r.results:
            prog = res.command.source.startswith("programme:")  # its own seq: not acked here
            inb = None if prog else self._pending.pop(res.command.seq, None)
            if inb is not None:
                why = res.reason
                warned = self._arm_warnings.pop(res.command.seq, None)
                if warned is not None and res.accepted:
                    why = f"{why}; pre-arm warning: {warned}"
                self.mav.ack(inb, res.accepted, why)
            if res.command.source == "reload":
                continue  # the mode carried over a swap: not an operator's command
            self._log_event(
                r.t_ns, "command", res.command.kind.value,
                ("accepted: " if res.accepted else "refused: ") + res.reason,
                "info" if res.accepted else "warning",
            )  # fmt: skip
        self.sinks.on_report(r, late_ns)

    def _explain_overrun(self, t_ns: int, detail: str) -> None:
        """After a loop_overrun trip: what was measured and what it suggests."""
        rtc = self.cfg.daemon.realtime
        text = overrun_advice(
            detail, self.health.summary(), self.rt, self.cfg.control.period_ns, rtc.priority
        )
        self._log_event(t_ns, "advice", "loop_overrun", text, "warning", text)

    def _loop_timing(self) -> dict[str, object]:
        """The loop's timing over the last minute (recomputed at most 4 times a second)."""
        now = time.monotonic_ns()
        if now - self._health_at_ns >= 250_000_000:
            self._health_at_ns = now
            h = self.health.summary(now)
            self._health_view = {
                "missed_per_min": h.missed_periods,
                "worst_gap_ns": h.worst_gap_ns,
                "late_p99_ns": h.late_p99_ns,
                "exec_p99_ns": h.exec_p99_ns,
            }
        return self._health_view

    def prearm_warning(self) -> str | None:
        """A warning (not a refusal) when the last minute shows the host cannot hold the
        period; sent before an ARM is passed on."""
        stall_ns = round(self.cfg.safety.stall_s * 1e9)
        return cannot_hold_period(self.health.summary(), self.cfg.control.period_ns, stall_ns)

    def _telemetry_extra(self) -> dict[str, object]:
        """The I/O process's own fields in MAVLink telemetry (:class:`MavlinkSink`)."""
        return {
            "recording": self.recording,
            "recorder_ok": self.recorder_ok,
            **self._loop_timing(),
        }

    def _loop_ended(self) -> int:
        """The loop process ended without being asked to: report it, exit non-zero."""
        self._drain_loop()
        code = self._proc.returncode
        why = self._fatal[1] if self._fatal is not None else f"exit status {code}"
        if self._stopped is not None and self._stopped.get("reason") == "the I/O process is hung":
            why = (
                f"this I/O process was silent longer than daemon.io_stall "
                f"({self.cfg.daemon.io_stall_s:g} s): the loop vented and ended"
            )
        if self._stopped is not None and self._stopped.get("reason") == "duration":
            return EXIT_OK
        if self._stopped is not None and self._stopped.get("reason") == "SIGTERM":
            self.log.warning("loop process stopped by SIGTERM", pid=self._proc.pid)
            return EXIT_OK
        self.log.error("loop process ended", pid=self._proc.pid, exit=code, reason=why)
        self.mav.statustext(2, f"controller loop ended ({why[-80:]}); the nodes vent")
        return EXIT_FAILED

    def _consume(self) -> int:
        sh = self.shared
        rec_errors_seen = 0
        rec_error_ns = 0
        next_rec_check = 0
        dropped_seen = 0
        sock = self.mav.fileno()
        next_alive = 0
        while not sh.stop.is_set():
            now_alive = time.monotonic_ns()
            if now_alive >= next_alive:  # the loop vents and ends after daemon.io_stall of
                next_alive = now_alive + 100_000_000  # silence; any message will do, so
                if self.to_loop.pending() == 0:  # "alive" never crowds out a command
                    self._send_to_loop("alive")
            got = self._drain_loop()
            if self._proc.poll() is not None:
                return self._loop_ended()
            if self._last is not None and got:
                self.sinks.flush(time.monotonic_ns())
            for inb in self.mav.poll():
                self._inbound(inb)
            self._answer_status(self._last)
            for name, value in self.params.drain_changes():
                self._param_change(name, value)
            if sh.reload.is_set():
                sh.reload.clear()
                self._reload()
            tnow = time.monotonic_ns()
            if self.recorder is not None and tnow >= next_rec_check:
                next_rec_check = tnow + 250_000_000
                rst = self.recorder.stats()
                if rst.errors > rec_errors_seen:
                    rec_errors_seen = rst.errors
                    rec_error_ns = tnow
                    self.recorder_ok = False
                    self.log.warning(
                        "recorder", error=rst.last_error, errors=rst.errors, lost=rst.lost,
                        dropped=rst.dropped, files=rst.files_opened,
                    )  # fmt: skip
                    self._log_event(
                        r_t(self._last), "warning", "recorder", str(rst.last_error), "warning",
                        f"recorder: {rst.last_error}",
                    )  # fmt: skip
                elif not self.recorder_ok and tnow - rec_error_ns > 6_000_000_000:
                    self.recorder_ok = True  # no new error for longer than a retry interval
                    self.log.info("recorder", recovered=True, files=rst.files_opened)
            dropped = self.to_io.dropped
            if dropped != dropped_seen:
                self.log.warning("reports dropped", total=dropped)
                dropped_seen = dropped
            if not got:
                with contextlib.suppress(OSError, ValueError):
                    select.select([sock], [], [], 0.004)
        return EXIT_OK

    # -- operator commands (MAVLink) --------------------------------------------------------

    def _sim_result(self, seq: int, ok: bool, detail: str) -> None:
        inb = self._pending_sim.pop(seq, None)
        if inb is not None:
            self.mav.ack(inb, ok, detail)
        if ok:
            self._log_event(r_t(self._last), "sim", detail.split(" ", maxsplit=1)[0], detail)

    def _sim_request(self, inb: Inbound) -> None:
        """Fault injection into the embedded simulator (refused on the real stand): applied by
        the loop process between two cycles; the ack comes back with its result."""
        if self.cfg.sim is None:
            self.mav.ack(inb, False, "no simulator here: this is the real stand")
            return
        self._seq += 1
        p = inb.params
        if inb.kind is InboundKind.SIM_FAULT:
            msg = ("sim_fault", SIM_FAULT_NAMES[int(p[0])], float(p[1]), p[2] == 1.0)
        else:
            msg = ("sim_input", SIM_INPUT_NAMES[int(p[0])], 0.0, p[1] == 1.0)
        if not self._send_to_loop("sim", self._seq, *msg):
            self.mav.ack(inb, False, "controller busy: command queue full, try again")
            return
        self._pending_sim[self._seq] = inb

    def _ask_snapshot(self) -> None:
        """Ask the loop for a status snapshot if a request waits and none is on its way."""
        snap = self.shared.snapshot
        now = time.monotonic_ns()
        snap_t = snap["t_ns"] if snap else -1
        if self.desk.needs_snapshot(snap_t, self._snapshot_asked_ns, now) and self._send_to_loop(
            "snapshot"
        ):
            self._snapshot_asked_ns = now

    def _answer_status(self, last: CycleReport | None) -> None:
        snap = self.shared.snapshot
        due = self.desk.due(snap["t_ns"] if snap else -1, time.monotonic_ns())
        if self.desk.waiting:
            self._ask_snapshot()
        if not due:
            return
        try:
            text = self._status_text(last, snap)
        except Exception as exc:  # status must never take the I/O side down
            self.log.warning("status failed", reason=f"{type(exc).__name__}: {exc}")
            text = STATUS_PREFIX + json.dumps({"error": f"{type(exc).__name__}: {exc}"})
        for inb in due:
            self.mav.reply_text(inb, text)

    def _status_text(self, last: CycleReport | None, snap: dict[str, Any] | None) -> str:
        runner = (snap or {}).get("runner") or {}
        h = self.health.summary()
        loop = {
            "period_ms": self.cfg.control.period_ns * 1e-6,
            "cycles": runner.get("cycles", 0),
            "missed_periods": runner.get("missed_periods", 0),
            "overruns": runner.get("overruns", 0),
            "lateness": runner.get("lateness", {}),
            "execution": runner.get("execution", {}),
            "last_minute": {
                "missed_periods": h.missed_periods,
                "worst_gap_ms": h.worst_gap_ns * 1e-6,
                "late_p99_us": h.late_p99_ns * 1e-3,
                "exec_p99_us": h.exec_p99_ns * 1e-3,
            },
            "dropped_reports": self.to_io.dropped + int(runner.get("backlog_lost", 0)),
            "reports_lost": self.reports_lost,
            "status_refused": self.desk.refused,
            "report_age_ms": None if last is None else (time.monotonic_ns() - last.t_ns) * 1e-6,
            "realtime": self.rt.as_dict(),
            "write_failures": (snap or {}).get("write_failures"),
            "loop_pid": self._loop_pid,
        }
        sim = (snap or {}).get("sim")
        status = build_status(
            None if last is None else report_view(last),
            snap,
            stand_id=self.cfg.stand_id,
            config_source=str(self.config_path.resolve()),
            trip_events=self.desk.trip_events,
            messages=self.desk.messages,
            loop=loop,
            sim_faults=None if sim is None else sim["faults"],
            sim_inputs=None if sim is None else sim["inputs"],
            recording=self.recording if self.recorder is not None else None,
            display_units=self.cfg.display_units,
            design_window_m=self.cfg.limits.exciter_travel_m,
            design_height_m=self.cfg.spring.design_height_m,
        )
        status["programme"] = self.programmes.status()
        status["sink_failures"] = self.sinks.status()
        return fit_status(status, STATUS_PREFIX, MAX_TEXT_BYTES)

    def _inbound(self, inb: Inbound) -> None:
        if inb.kind is InboundKind.STATUS:
            now = time.monotonic_ns()
            if not self.desk.admit(inb.peer, now):
                self.mav.ack(inb, False, "status rate-limited: at most "
                             f"{self.desk.PER_PEER_PER_S:g} a second per address, "
                             f"{self.desk.TOTAL_PER_S:g} in all")  # fmt: skip
                return
            self.desk.ask(inb, now)
            self._ask_snapshot()
            return
        if inb.kind in (InboundKind.SIM_FAULT, InboundKind.SIM_INPUT):
            self._sim_request(inb)
            return
        if inb.kind is InboundKind.PROGRAMME:
            action = PROGRAMME_ACTIONS[inb.value]
            p = inb.params
            args = p[2:7] if action != "input" else p[2:3]
            name = PROGRAMME_NAMES[int(p[1])] if action == "start" else ""
            ok, why = self.programmes.request(action, name, args)
            self.mav.ack(inb, ok, why)
            self._log_event(r_t(self._last), "programme", name or action, why,
                            "info" if ok else "warning")  # fmt: skip
            return
        if inb.kind in (InboundKind.RECORD_START, InboundKind.RECORD_STOP):
            if self.recorder is None:
                self.mav.ack(inb, False, "recording is not configured (--no-record)")
                return
            self.recording = inb.kind is InboundKind.RECORD_START
            self.mav.ack(inb, True, "recording" if self.recording else "recording paused")
            self.log.info("record", on=self.recording)
            return
        warning = None
        if inb.kind is InboundKind.ARM:
            warning = self.prearm_warning()
            if warning is not None:  # recorded, shown by status, and carried by the ack
                self._log_event(r_t(self._last), "warning", "prearm", warning, "warning",
                                f"pre-arm warning: {warning}")  # fmt: skip
        self._seq += 1
        cmd = inb.to_command(self._seq)
        if cmd is None:
            self.mav.ack(inb, False, "not a cycle command")
            return
        if not self._send_to_loop("cmd", cmd):
            self.mav.ack(inb, False, "controller busy: command queue full, try again")
            return
        self._pending[self._seq] = inb
        if warning is not None:
            self._arm_warnings[self._seq] = warning

    # -- parameters and reload: built and validated here, swapped in by the loop -----------

    def _offer_config(self, new: StandConfig) -> bool:
        cycle = build_cycle(new, self.rt)
        # pickled here, unpickled by the loop only when it swaps (disarmed), not when it drains
        data = pickle.dumps(cycle, protocol=pickle.HIGHEST_PROTOCOL)
        if not self._send_to_loop("cycle", data):
            self.log.warning("parameters refused", reason="command queue full or cycle too large")
            return False
        return True

    def _validate_param(self, name: str, value: float) -> None:
        """The table's on_change, before a PARAM_SET is accepted: the whole config is built
        with the new value, so the loader's refusal (with file, key and range) is what the
        ground station's ack says, and nothing is acked that cannot be applied."""
        key, v = _override(name, value)
        try:
            new = load_config(self.config_path, {**self._overrides, key: v})
        except ConfigError as exc:
            raise ValueError(" ".join(str(exc).split())) from None
        self._validated[name] = (value, new)

    def _param_change(self, name: str, value: float) -> None:
        old = _param_value(self.cfg, name)
        checked = self._validated.pop(name, None)
        new = checked[1] if checked is not None and checked[0] == value else None
        why = ""
        if self.shared.last_state != "disarmed":
            why = "only while disarmed"
        elif new is None:
            why = "not validated"
        elif not self._offer_config(new):
            why = "the loop's command queue is full"
        if why or new is None:
            # acked already: put the table (and every ground station) back on what is in force
            self.params.set_local(name, old)
            self.mav.announce_param(name)
            self._log_event(
                r_t(self._last), "warning", "param",
                f"{name} not applied ({why}); it stays {old!r}", "warning",
                f"{name} not applied ({why}); it stays {old:g}",
            )  # fmt: skip
            return
        key, v = _override(name, value)
        self._overrides[key] = v
        self.cfg = new
        self.log.info("param", name=name, value=value)
        self._log_event(
            r_t(self._last), "param", name, f"{key}: {old!r} -> {_param_value(new, name)!r}"
        )

    def _reload(self) -> None:
        if self.shared.last_state != "disarmed":
            self.log.warning("reload refused", reason="parameters change only while disarmed")
            self.mav.statustext(4, "reload refused: disarm first")
            return
        try:
            new = load_config(self.config_path, self._overrides)
        except ConfigError as exc:
            self.log.warning("reload refused", reason=str(exc))
            return
        before = {row["key"]: row for row in resolved_values(self.cfg)}
        if self._offer_config(new):
            changed = [
                f"{row['key']}: {before[row['key']]['value']!r} -> {row['value']!r}"
                f"{' ' + row['unit'] if row['unit'] else ''}"
                for row in resolved_values(new)
                if row["key"] in before and before[row["key"]]["value"] != row["value"]
            ]
            self.cfg = new
            self.log.info("reload", config=str(self.config_path), changed=changed)
            self._log_event(
                r_t(self._last), "reload", str(self.config_path),
                "; ".join(changed) if changed else "no value changed",
            )  # fmt: skip


def signing_state_path(key_path: Path) -> Path:
    """Where the signing stream table is kept across restarts: systemd's state directory
    (``StateDirectory=``, writable under ``ProtectSystem=strict``), otherwise beside the key."""
    state_dir = os.environ.get("STATE_DIRECTORY")
    if state_dir:
        return Path(state_dir.split(":")[0]) / "mavlink-streams.json"
    return key_path.with_name(key_path.name + ".streams.json")


def r_t(report: CycleReport | None) -> int:
    return report.t_ns if report is not None else time.monotonic_ns()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="airspringd", description="airspring-rt controller daemon")
    p.add_argument(
        "--config", default=None,
        help="stand config (YAML); default $AIRSPRING_CONFIG, else the repo's config/sim.yaml",
    )  # fmt: skip
    p.add_argument("--record-dir", default=None, help="override daemon.record.directory")
    p.add_argument("--no-record", action="store_true", help="do not record MCAP")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds (tests)")
    p.add_argument(
        "--live-view", type=int, nargs="?", const=8765, default=None, metavar="PORT",
        help="Foxglove WebSocket live view on 127.0.0.1:PORT (default 8765; $AIRSPRING_LIVE_VIEW)",
    )  # fmt: skip
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.config is None:
        from airspring_rt.app.cli import CONFIG_ENV, default_config

        args.config = os.environ.get(CONFIG_ENV, "").strip() or str(default_config())
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"airspringd: {exc}", file=sys.stderr)  # noqa: T201 - before logging exists
        return EXIT_BAD_CONFIG
    log = configure_logging(level=cfg.daemon.log_level)
    record_dir: Path | None = None
    if not args.no_record:
        record_dir = Path(
            args.record_dir or os.environ.get("AIRSPRING_RECORD_DIR") or cfg.daemon.record.directory
        )
    try:
        live = args.live_view
        env_live = os.environ.get("AIRSPRING_LIVE_VIEW", "").strip()
        if live is None and env_live:
            live = int(env_live) if env_live.isdigit() else 8765
        daemon = Daemon(cfg, Path(args.config), record_dir=record_dir, log=log,
                        duration_s=args.duration, live_port=live)  # fmt: skip
    except AirspringError as exc:
        log.error("start failed", reason=str(exc))
        print(f"airspringd: {exc}", file=sys.stderr)  # noqa: T201 - the one line an operator reads
        return EXIT_BAD_CONFIG
    except OSError as exc:
        log.error("start failed", reason=f"{type(exc).__name__}: {exc}")
        return EXIT_FAILED
    sh = daemon.shared

    def on_stop(signum: int, frame: object) -> None:
        del frame
        sh.stop.set()

    def on_hup(signum: int, frame: object) -> None:
        del frame
        sh.reload.set()

    signal.signal(signal.SIGTERM, on_stop)
    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGHUP, on_hup)
    return daemon.run()


if __name__ == "__main__":
    sys.exit(main())
