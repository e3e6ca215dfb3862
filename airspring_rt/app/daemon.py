"""``airspringd --config FILE``: the composition root that the stand computer runs.

Threads, and who owns what:

* **main thread = the control loop**: the :class:`~airspring_rt.app.rt.RealtimeRunner` calls
  one :class:`~airspring_rt.cycle.ControlCycle` per period. Per cycle it drains the command
  queue (non-blocking), runs the cycle, offers the report to a bounded queue (drops counted,
  never waits). No logging, no formatting, no file or socket I/O besides the CAN driver.
* **consumer thread**: takes reports off the queue; sends MAVLink telemetry; polls MAVLink for
  commands and parameter changes; acks each command when its result comes back in a report;
  writes events and every report to the recorder's queue; renders logs (one event per state
  change, trip, refusal, command, drop — nothing per cycle); pings the systemd watchdog only
  when the loop has completed cycles since the last ping.
* **recorder thread** (:class:`drivers.recorder.RecorderThread`): MCAP files.
* **the embedded simulator** (``config/sim.yaml``): the simulated plant and its three CAN nodes
  on a ``virtual`` bus (:mod:`airspring_rt.app.simrig`), stepped *in the loop thread* around
  each cycle — nodes report, the cycle runs, the nodes take the commands, the plant advances by
  the measured time. So a stall of this shared, noisy machine stalls the simulated nodes with
  the loop instead of tripping their 20 ms watchdogs on a loop that was not at fault (a real
  node on its own CPU would see the stall; tests/test_two_process.py runs that rig).

Start is always ``disarmed``. SIGTERM/SIGINT: the loop stops, safe outputs are written and
confirmed from the nodes' feedback, ``STOPPING=1``, exit 0. SIGHUP: the config file is read
again and its controller parameters applied — only while disarmed (otherwise refused and
logged). Exit status: 0 clean stop, 2 bad configuration, 1 anything else.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import queue
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.lockstep import (
    _EVENT_SCHEMA,
    CYCLE_TOPIC,
    EVENTS_TOPIC,
    _report_schema,
    report_to_dict,
)
from airspring_rt.app.logs import configure_logging
from airspring_rt.app.rt import RealtimeRunner, RealtimeStatus, prepare_realtime
from airspring_rt.app.sdnotify import SdNotifier
from airspring_rt.app.simrig import SimCanRig, build_sim_can, load_codec
from airspring_rt.config import StandConfig
from airspring_rt.cycle import Command, CommandKind, ControlCycle, CycleReport
from airspring_rt.errors import AirspringError, ConfigError
from airspring_rt.io import Measurements, Outputs
from airspring_rt.supervisor import State
from drivers.can_io import CanIo, open_bus
from drivers.mavlink_link import (
    SIM_FAULT_NAMES,
    SIM_INPUT_NAMES,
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
    LogLevel,
    McapRecorder,
    RecorderThread,
    log_message,
    schema_for_fields,
    unique_path,
)

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_CONFIG = 2
REPORT_QUEUE_SIZE = 1024
CONFIG_TOPIC = "/airspring/config"
LOG_TOPIC = "/log"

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
    """What the loop and the consumer share: queues, counters, flags (no locks needed)."""

    commands: queue.SimpleQueue[Command] = dataclasses.field(default_factory=queue.SimpleQueue)
    reports: queue.SimpleQueue[tuple[CycleReport, int]] = dataclasses.field(
        default_factory=queue.SimpleQueue
    )
    cycles: int = 0
    dropped_reports: int = 0
    stop: threading.Event = dataclasses.field(default_factory=threading.Event)
    reload: threading.Event = dataclasses.field(default_factory=threading.Event)
    pending_cfg: StandConfig | None = None
    last_state: str = "disarmed"


class Daemon:
    def __init__(
        self,
        cfg: StandConfig,
        config_path: Path,
        *,
        record_dir: Path | None,
        log: Any,
        duration_s: float | None = None,
    ) -> None:
        self.cfg = cfg
        self.config_path = config_path
        self.log = log
        self.duration_s = duration_s
        self.shared = Shared()
        self.notifier = SdNotifier()
        self.rt: RealtimeStatus = RealtimeStatus()
        self.rig: SimCanRig | None = None
        self._last_sim_ns: int | None = None
        self.record_dir = record_dir
        self.recording = record_dir is not None
        self.io = self._build_io()
        self.cycle = self._new_cycle(cfg)
        self.mav = self._build_mavlink()
        self.recorder = self._build_recorder() if record_dir is not None else None
        self._seq = 0
        self._pending: dict[int, Inbound] = {}
        self._runner: RealtimeRunner | None = None
        self._overrides: dict[str, Any] = {}

    # -- construction --------------------------------------------------------------------

    def _build_io(self) -> CanIo:
        cfg = self.cfg
        if cfg.sim is not None:
            from sim_plant.stand import SimulatedStand

            stand = SimulatedStand(cfg)
            self.rig = build_sim_can(cfg, stand, seed=cfg.sim.seed)
            self.log.info("io", path="simulated stand on CAN", channel=self.rig.channel)
            return self.rig.io
        codec = load_codec(cfg)
        self.log.info("io", path="CAN", interface=cfg.can.interface, channel=cfg.can.channel)
        return CanIo(open_bus(cfg.can), codec, cfg, bus_factory=lambda: open_bus(cfg.can))

    def _blockers(self, cfg: StandConfig) -> tuple[str, ...]:
        req = [r.strip() for r in cfg.daemon.realtime.require.split(",") if r.strip()]
        missing = self.rt.missing([r for r in req if r != "none"])
        return tuple(f"real-time: {m} did not take effect" for m in missing)

    def _new_cycle(self, cfg: StandConfig) -> ControlCycle:
        return ControlCycle(cfg, self.io, time.perf_counter_ns, extra_blockers=self._blockers(cfg))

    def _build_mavlink(self) -> MavlinkComponent:
        m = self.cfg.daemon.mavlink
        host, _, port = m.address.rpartition(":")
        key = load_signing_key(Path(m.signing_key)) if m.signing_key else None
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
        table = ParamTable(specs)
        comp = MavlinkComponent(
            host.strip("[]"),
            int(port),
            system_id=m.system_id,
            component_id=m.component_id,
            signing_key=key,
            params=table,
            telemetry_hz=m.telemetry_rate_hz,
        )
        self.params = table
        self.log.info("mavlink", address=m.address, signing=key is not None)
        return comp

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
                CONFIG_TOPIC, "airspring.Config", schema_for_fields({"source": str, "yaml": str})
            )
            text = self.config_path.read_text() if self.config_path.is_file() else ""
            rec.write(CONFIG_TOPIC, time.time_ns(), {"source": cfg.source, "yaml": text})
            return rec

        return RecorderThread(
            factory,
            queue_size=8192,
            rotate_bytes=int(rec_cfg.rotate_size_bytes),
            rotate_interval_s=rec_cfg.rotate_interval_s,
        )

    # -- the control loop (main thread) ----------------------------------------------------

    def _step(self, now_ns: int) -> int:
        sh = self.shared
        cmds: list[Command] = []
        for _ in range(32):
            try:
                cmds.append(sh.commands.get_nowait())
            except queue.Empty:
                break
        pending = sh.pending_cfg
        if pending is not None and self.cycle.state is State.DISARMED and not cmds:
            mode = self.cycle.mode
            self.cycle = self._new_cycle(pending)
            self.cfg = pending
            sh.pending_cfg = None
            cmds.append(Command(kind=CommandKind.MODE, mode=mode, source="reload"))
        self._sim_before(now_ns)
        r = self.cycle.run(now_ns, cmds)
        self._sim_after(now_ns, r.state.value, r.mode.value)
        sh.cycles += 1
        if sh.reports.qsize() < REPORT_QUEUE_SIZE:
            sh.reports.put((r, now_ns))
        else:
            sh.dropped_reports += 1
        return r.exec_ns

    def run(self) -> int:
        cfg = self.cfg
        rt = cfg.daemon.realtime
        cpus = () if rt.cpus.strip() == "all" else tuple(int(c) for c in rt.cpus.split(","))
        self.rt = prepare_realtime(priority=rt.priority, cpus=cpus, lock_memory=rt.lock_memory)
        self.cycle = self._new_cycle(cfg)  # with the real-time requirements known
        self.log.info("realtime", **self.rt.as_dict())
        if self.recorder is not None:
            self.recorder.start()
        consumer = threading.Thread(target=self._consume, name="consumer", daemon=True)
        consumer.start()
        t_end = (
            None if self.duration_s is None else time.monotonic_ns() + int(self.duration_s * 1e9)
        )
        self._runner = runner = RealtimeRunner(cfg.control.period_ns, self._step)
        self.notifier.ready("disarmed")
        self.log.info("started", state="disarmed", config=str(self.config_path))
        sh = self.shared

        def should_stop() -> bool:
            return sh.stop.is_set() or (t_end is not None and time.monotonic_ns() >= t_end)

        try:
            runner.run(should_stop)
        finally:
            confirmed = self._safe_shutdown()
            sh.stop.set()
            consumer.join(timeout=5.0)
            self.notifier.stopping("stopped")
            st = runner.stats
            self.log.info(
                "stopped",
                safe_outputs_confirmed=confirmed,
                cycles=st.cycles,
                missed_periods=st.missed_periods,
                lateness=st.lateness.summary(),
                execution=st.execution.summary(),
                dropped_reports=sh.dropped_reports,
            )
            if self.recorder is not None:
                self.recorder.stop()
                rst = self.recorder.stats()
                self.log.info(
                    "recorder stopped", written=rst.written, lost=rst.lost, dropped=rst.dropped,
                    errors=rst.errors, files=rst.files_opened, rotations=rst.rotations,
                )  # fmt: skip
            self.mav.close()
            if self.rig is not None:
                self.rig.close()
            else:
                self.io.close()
        return EXIT_OK

    def _wait_for_nodes(self, timeout_s: float = 3.0) -> bool:
        """Boot: hold the de-energised outputs (the nodes need a command to leave "boot") until
        every node reports operational, for at most ``timeout_s``; the control loop then starts
        disarmed. If a node never comes, the loop starts anyway and node_lost says so."""
        period = self.cfg.control.period_ns
        deadline = time.monotonic_ns() + int(timeout_s * 1e9)
        while time.monotonic_ns() < deadline:
            now = time.monotonic_ns()
            m = self._exchange(Outputs.safe(), now)
            if m.nodes_ok and m.height_age_ns < 5 * period:
                return True
            time.sleep(period * 1e-9)
        return False

    def _sim_before(self, now: int) -> None:
        """Embedded simulator: the plant advances by the measured time, the nodes report."""
        rig = self.rig
        if rig is None:
            return
        if self._last_sim_ns is not None:
            rig.stand.advance((now - self._last_sim_ns) * 1e-9)
        self._last_sim_ns = now
        rig.before_cycle(now)

    def _sim_after(self, now: int, state: str, mode: str) -> None:
        if self.rig is not None:
            self.rig.after_cycle(now, state, mode)
        else:
            self.io.set_status(state, mode)

    def _exchange(self, outputs: Outputs, now: int) -> Measurements:
        """One read/write outside the cycle (boot, shutdown), stepping the embedded simulator."""
        self._sim_before(now)
        m = self.io.read(now)
        self.io.write(outputs, now)
        self._sim_after(now, "disarmed", self.cycle.mode.value)
        return m

    def _safe_shutdown(self) -> bool:
        """Write the de-energised outputs for up to 0.5 s until the nodes confirm them."""
        period = self.cfg.control.period_ns
        t = time.monotonic_ns()
        deadline = t + 500_000_000
        while time.monotonic_ns() < deadline:
            now = time.monotonic_ns()
            m = self._exchange(Outputs.safe(), now)
            if m.valve_position < 0.01 and not m.bleed_closed and not m.exciter_on:
                return True
            time.sleep(period * 1e-9)
        return False

    # -- the consumer thread ----------------------------------------------------------------

    def _log_event(self, t_ns: int, kind: str, name: str, detail: str, level: str = "info") -> None:
        getattr(self.log, level)(kind, name=name, detail=detail)
        if self.recorder is not None and self.recording:
            ev = {"t_ns": t_ns, "t_s": t_ns * 1e-9, "kind": kind, "name": name, "detail": detail}
            self.recorder.offer(EVENTS_TOPIC, t_ns, ev)
            lvl = LogLevel.WARNING if level == "warning" else LogLevel.INFO
            self.recorder.offer(
                LOG_TOPIC, t_ns, log_message(time.time_ns(), lvl, f"{kind} {name}: {detail}")
            )

    def _consume(self) -> None:
        sh = self.shared
        last: CycleReport | None = None
        last_state = last_mode = None
        last_ping_cycles = 0
        next_ping = 0
        dropped_seen = 0
        rec_errors_seen = 0
        rec_error_ns = 0
        next_rec_check = 0
        self.recorder_ok = True
        wd = self.notifier.watchdog_interval_ns
        while not sh.stop.is_set():
            got = False
            try:
                r, _ = sh.reports.get(timeout=0.005)
                got = True
            except queue.Empty:
                r = None
            while r is not None:
                last = r
                if r.state.value != last_state or r.mode.value != last_mode:
                    self._log_event(
                        r.t_ns, "state", r.state.value, f"{r.state.value} {r.mode.value}"
                    )
                    self.notifier.status(f"{r.state.value} {r.mode.value}")
                    last_state, last_mode = r.state.value, r.mode.value
                    sh.last_state = r.state.value
                for ev in r.safety_events:
                    lvl = "warning" if ev.kind in ("trip", "refused") else "info"
                    self._log_event(r.t_ns, ev.kind, ev.name, ev.detail, lvl)
                    self.mav.statustext(4 if lvl == "warning" else 6, f"{ev.name}: {ev.detail}")
                for res in r.results:
                    inb = self._pending.pop(res.command.seq, None)
                    if inb is not None:
                        self.mav.ack(inb, res.accepted, res.reason)
                    self._log_event(
                        r.t_ns, "command", res.command.kind.value,
                        ("accepted: " if res.accepted else "refused: ") + res.reason,
                        "info" if res.accepted else "warning",
                    )  # fmt: skip
                if self.recorder is not None and self.recording:
                    self.recorder.offer(CYCLE_TOPIC, r.t_ns, report_to_dict(r))
                try:
                    r, _ = sh.reports.get_nowait()
                except queue.Empty:
                    r = None
            if last is not None and got:
                lat = self._runner.stats.lateness.max_ns if self._runner else 0
                self.mav.publish(
                    report_view(last, lateness_ns=lat, recording=self.recording,
                                recorder_ok=self.recorder_ok,
                                ready_to_arm=last.state.value == "disarmed" and not last.trips),
                    time.monotonic_ns(),
                )  # fmt: skip
            for inb in self.mav.poll():
                self._inbound(inb)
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
                    self.mav.statustext(4, f"recorder: {rst.last_error}")
                    self._log_event(
                        r_t(last), "warning", "recorder", str(rst.last_error), "warning"
                    )
                elif not self.recorder_ok and tnow - rec_error_ns > 6_000_000_000:
                    self.recorder_ok = True  # no new error for longer than a retry interval
                    self.log.info("recorder", recovered=True, files=rst.files_opened)
            if sh.dropped_reports != dropped_seen:
                self.log.warning("reports dropped", total=sh.dropped_reports)
                dropped_seen = sh.dropped_reports
            if wd is not None:
                tnow = time.monotonic_ns()
                if sh.cycles > last_ping_cycles and tnow >= next_ping:
                    self.notifier.watchdog()
                    last_ping_cycles = sh.cycles
                    next_ping = tnow + wd // 3

    def _sim_request(self, inb: Inbound) -> None:
        """Fault injection into the embedded simulator (refused on the real stand)."""
        rig = self.rig
        if rig is None:
            self.mav.ack(inb, False, "no simulator here: this is the real stand")
            return
        if inb.kind is InboundKind.SIM_FAULT:
            from sim_plant.faults import FaultError

            name = SIM_FAULT_NAMES[int(inb.params[0])]
            on = inb.params[2] == 1.0
            try:
                if on:
                    unit = _fault_unit(name)
                    rig.stand.faults.set(name, inb.params[1] if unit is not None else None)
                else:
                    rig.stand.faults.clear(name)
            except FaultError as exc:
                self.mav.ack(inb, False, str(exc))
                return
            detail = f"fault {name} {'on' if on else 'cleared'}"
        else:
            name = SIM_INPUT_NAMES[int(inb.params[0])]
            good = inb.params[1] == 1.0
            if name == "estop":
                rig.ecus.estop_ok = good
            else:
                rig.ecus.zone_clear = good
            detail = f"{name} {'good' if good else 'bad'}"
        self.mav.ack(inb, True, detail)
        self._log_event(time.monotonic_ns(), "sim", name, detail)

    def _inbound(self, inb: Inbound) -> None:
        if inb.kind in (InboundKind.SIM_FAULT, InboundKind.SIM_INPUT):
            self._sim_request(inb)
            return
        if inb.kind in (InboundKind.RECORD_START, InboundKind.RECORD_STOP):
            if self.recorder is None:
                self.mav.ack(inb, False, "recording is not configured (--no-record)")
                return
            self.recording = inb.kind is InboundKind.RECORD_START
            self.mav.ack(inb, True, "recording" if self.recording else "recording paused")
            self.log.info("record", on=self.recording)
            return
        self._seq += 1
        cmd = inb.to_command(self._seq)
        if cmd is None:
            self.mav.ack(inb, False, "not a cycle command")
            return
        self._pending[self._seq] = inb
        self.shared.commands.put(cmd)

    def _param_change(self, name: str, value: float) -> None:
        if self.shared.last_state != "disarmed":
            self.log.warning("param refused", name=name, reason="only while disarmed")
            return
        key, v = _override(name, value)
        try:
            new = load_config(self.config_path, {**self._overrides, key: v})
        except ConfigError as exc:
            self.log.warning("param refused", name=name, reason=str(exc))
            return
        self._overrides[key] = v
        self.shared.pending_cfg = new
        self.log.info("param", name=name, value=value)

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
        self.shared.pending_cfg = new
        self.log.info("reload", config=str(self.config_path))


def r_t(report: CycleReport | None) -> int:
    return report.t_ns if report is not None else time.monotonic_ns()


def _fault_unit(name: str) -> str | None:
    from sim_plant.faults import FAULTS

    return FAULTS[name]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="airspringd", description="airspring-rt controller daemon")
    p.add_argument("--config", default="config/sim.yaml", help="stand config (YAML)")
    p.add_argument("--record-dir", default=None, help="override daemon.record.directory")
    p.add_argument("--no-record", action="store_true", help="do not record MCAP")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds (tests)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
        daemon = Daemon(cfg, Path(args.config), record_dir=record_dir, log=log,
                        duration_s=args.duration)  # fmt: skip
    except AirspringError as exc:
        log.error("start failed", reason=str(exc))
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
