"""Benchmark: the real-time runner of ``airspringd`` at 1 kHz against the machine's floor.

One run prints, for each scheduling row (SCHED_OTHER, then SCHED_FIFO 50 when it takes effect):

* wake-up lateness p50/p99/p99.9/max of the runner *inside the real daemon* — ``airspringd``
  started as a subprocess on ``config/sim.yaml`` (embedded simulator, CAN driver on python-can's
  ``virtual`` bus, MCAP recording into a temp dir, MAVLink on a free 127.0.0.1 port) with
  ``control.loop_rate: "1000 Hz"``, while a MAVLink client in this process polls ``status``
  (HEARTBEAT + SYS_STATUS requests, the daemon streams NAMED_VALUE_FLOAT telemetry to it). The
  figures come from the daemon's own histograms, logged as JSON on stderr in its ``stopped``
  event; their quantiles are **bucket upper edges** (log buckets, 10^(1/10) ≈ 1.26× wide), so
  they overstate the true quantile by up to 26 %;
* beside it, a minimal C loop (``benchmarks/c/loop.c``: ``clock_nanosleep(CLOCK_MONOTONIC,
  TIMER_ABSTIME)``, 1 ns timer slack, the runner's own skip-and-count bookkeeping), compiled here
  with ``cc -O2`` into a temp dir, for the same duration, with **exact** quantiles (nearest rank)
  from its own samples — and the same samples put through the daemon's Histogram, so that the
  ratio runner/C is also given bucket-edge against bucket-edge;
* execution time per cycle p50/p99 (the cycle's own ``exec_ns``: controller, supervisor, report,
  CAN driver read+write on the virtual bus; the simulated nodes and plant that the daemon steps
  around the cycle in the loop thread are outside this window), missed periods, dropped reports.

The C loop and the daemon run **one after the other** (C first, then the daemon, per row), not
concurrently: this guest has 2 vCPUs and the daemon keeps two processes (the loop process; the
I/O process with its recorder thread) plus this process's MAVLink client busy; run together,
each would add its own scheduling noise to the other's figures, and the C loop would stop
being the machine's floor.
The price is that they see different hypervisor stalls (FACTS.md: 5–35 ms, several a second),
so the tails of one row are not paired sample for sample; read them as distributions.

Every process started here is stopped by its PID: the C loop ends on its own after the duration
(and is killed by PID past a timeout); the daemon is given ``--duration`` and is sent SIGTERM,
then SIGKILL, by PID if it outlives it. SCHED_FIFO processes are bounded the same way (and by
the kernel's RT throttling, 95 % of each second). The whole run takes ≈ 45 s at the default 10 s.

Lateness, in both loops, is the residual after whole missed periods are skipped: below one
period by construction; what lies beyond is counted as missed periods (printed per row).

Run: ``.venv/bin/python benchmarks/bench_runner.py [--duration 10] [--no-fifo]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from airspring_rt.app.rt import Histogram  # noqa: E402

C_SOURCE = ROOT / "benchmarks" / "c" / "loop.c"
RATE_HZ = 1000
PERIOD_NS = 1_000_000_000 // RATE_HZ
QS = (("p50", 0.5), ("p99", 0.99), ("p99.9", 0.999))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop_pid(proc: subprocess.Popen[Any], grace_s: float) -> None:
    """Wait up to ``grace_s``; then SIGTERM, then SIGKILL — by this process's PID only."""
    try:
        proc.wait(timeout=grace_s)
        return
    except subprocess.TimeoutExpired:
        pass
    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, sig)
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


# -- the C floor --------------------------------------------------------------------------


@dataclass
class CResult:
    samples_ns: np.ndarray
    info: dict[str, Any]

    def exact(self, q: float) -> int:
        """Nearest-rank quantile: the smallest sample with at least q·n samples at or below."""
        s = self.samples_ns
        return int(s[max(0, math.ceil(q * len(s)) - 1)])

    def bucketed(self) -> Histogram:
        h = Histogram()
        for v in self.samples_ns.tolist():
            h.add(int(v))
        return h


def compile_c(tmp: Path) -> Path | None:
    cc = shutil.which("cc")
    if cc is None:
        return None
    exe = tmp / "loop"
    subprocess.run([cc, "-O2", "-o", str(exe), str(C_SOURCE)], check=True, timeout=60)
    return exe


def run_c(exe: Path, tmp: Path, duration_s: float, priority: int) -> CResult:
    out = tmp / f"c_late_{priority}.bin"
    proc = subprocess.Popen(
        [str(exe), str(PERIOD_NS), str(duration_s), str(priority), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        stdout, stderr = proc.communicate(timeout=duration_s + 10)
    except subprocess.TimeoutExpired:
        _stop_pid(proc, 0)
        raise RuntimeError("C loop outlived its duration; killed by PID") from None
    if proc.returncode != 0:
        raise RuntimeError(f"C loop failed ({proc.returncode}): {stderr.strip()}")
    info = json.loads(stdout.strip().splitlines()[-1])
    info["stderr"] = stderr.strip()
    samples = np.sort(np.fromfile(out, dtype=np.int64))
    return CResult(samples, info)


# -- the daemon ---------------------------------------------------------------------------


@dataclass
class DaemonResult:
    stopped: dict[str, Any]
    realtime: dict[str, Any]
    polls_ok: int = 0
    polls_failed: int = 0
    telemetry_values: int = 0  # NAMED_VALUE_FLOAT names seen by the client
    late_us_seen: float | None = None
    events: list[str] = field(default_factory=list)


def _overlay(tmp: Path, port: int, priority: int) -> Path:
    cfg = tmp / f"bench_{priority}.yaml"
    cfg.write_text(
        f"base: {ROOT / 'config' / 'sim.yaml'}\n"
        "control:\n"
        f'  loop_rate: "{RATE_HZ} Hz"\n'
        "daemon:\n"
        "  mavlink:\n"
        f'    address: "127.0.0.1:{port}"\n'
        "  realtime:\n"
        f"    priority: {priority}\n"
    )
    return cfg


def _poll_status(port: int, proc: subprocess.Popen[Any], until: float, res: DaemonResult) -> None:
    """A MAVLink ground station: announce, then ask for status every 0.2 s until ``until``."""
    from drivers.mavlink_link import MavlinkClient, MavlinkError

    client: MavlinkClient | None = None
    names: set[str] = set()
    try:
        while time.monotonic() < until and proc.poll() is None:
            try:
                if client is None:
                    client = MavlinkClient("127.0.0.1", port, timeout_s=1.0)
                    client.wait_heartbeat()
                st = client.status(timeout_s=1.0)
                res.polls_ok += 1
                values = st.get("values", {})
                assert isinstance(values, dict)
                names.update(values)
                if "late_us" in values:
                    res.late_us_seen = float(values["late_us"])
            except MavlinkError:
                res.polls_failed += 1
                if client is not None:
                    client.close()
                    client = None
                time.sleep(0.05)  # the daemon is not up yet (or was busy): try again
                continue
            time.sleep(0.2)
    finally:
        if client is not None:
            client.close()
    res.telemetry_values = len(names)


def run_daemon(tmp: Path, duration_s: float, priority: int) -> DaemonResult:
    port = _free_port()
    cfg = _overlay(tmp, port, priority)
    rec = tmp / f"runs_{priority}"
    err_path = tmp / f"daemon_{priority}.stderr"
    airspringd = Path(sys.executable).parent / "airspringd"
    cmd = [
        str(airspringd),
        "--config",
        str(cfg),
        "--record-dir",
        str(rec),
        "--duration",
        str(duration_s),
    ]
    with open(err_path, "w") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, cwd=tmp)
        res = DaemonResult(stopped={}, realtime={})
        try:
            # start-up (imports, simulator, CAN rig) + the run; poll status all along
            _poll_status(port, proc, time.monotonic() + duration_s + 15, res)
        finally:
            _stop_pid(proc, duration_s + 15)
    for line in err_path.read_text().splitlines():
        try:
            ev = json.loads(line)
        except json.JSONDecodeError:
            continue
        if ev.get("event") == "stopped":
            res.stopped = ev
        elif ev.get("event") == "realtime":
            res.realtime = ev
        elif ev.get("level") in ("warning", "error"):
            res.events.append(f"{ev.get('event')}: {ev.get('name', '')} {ev.get('detail', '')}")
    if not res.stopped:
        tail = err_path.read_text().splitlines()[-5:]
        raise RuntimeError(f"no 'stopped' event from airspringd (rc {proc.returncode}): {tail}")
    res.stopped["rc"] = proc.returncode
    res.stopped["mcap_bytes"] = sum(p.stat().st_size for p in rec.glob("*.mcap"))
    return res


# -- report -------------------------------------------------------------------------------


def _us(ns: float) -> str:
    return f"{ns / 1e3:9.1f}"


def report_row(label: str, d: DaemonResult, c: CResult | None) -> list[str]:
    s = d.stopped
    lat, exe = s["lateness"], s["execution"]
    lines = [f"--- {label}", ""]
    head = f"{'wake-up lateness [µs]':34}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}{'n':>8}"
    lines += [head, "-" * len(head)]
    r_q = [lat["p50_ns"], lat["p99_ns"], lat["p999_ns"]]
    lines.append(
        f"{'runner (daemon, bucket edges)':34}"
        + "".join(_us(v) for v in r_q)
        + _us(lat["max_ns"])
        + f"{lat['n']:8d}"
    )
    if c is not None:
        c_q = [c.exact(q) for _, q in QS]
        hb = c.bucketed().summary()
        cb_q = [hb["p50_ns"], hb["p99_ns"], hb["p999_ns"]]
        n = len(c.samples_ns)
        lines.append(
            f"{'C clock_nanosleep (exact)':34}"
            + "".join(_us(v) for v in c_q)
            + _us(int(c.samples_ns[-1]))
            + f"{n:8d}"
        )
        lines.append(
            f"{'C clock_nanosleep (bucket edges)':34}"
            + "".join(_us(v) for v in cb_q)
            + _us(hb["max_ns"])
            + f"{n:8d}"
        )

        def ratio(a: list[int], b: list[int]) -> str:
            return "".join(
                f"{x / y:9.2f}" if y > 0 else f"{'inf':>9}" for x, y in zip(a, b, strict=True)
            )

        lines.append(f"{'ratio runner/C (edges / exact)':34}" + ratio(r_q, c_q))
        lines.append(f"{'ratio runner/C (edges / edges)':34}" + ratio(r_q, cb_q))
    lines.append("")
    lines.append(f"{'execution per cycle [µs]':34}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}")
    lines.append(
        f"{'cycle incl. CAN I/O (bucket edges)':34}"
        + "".join(_us(exe[k]) for k in ("p50_ns", "p99_ns", "p999_ns", "max_ns"))
    )
    lines.append("")
    cyc = s["cycles"]
    missed = s["missed_periods"]
    lines.append(
        f"runner: cycles {cyc}, missed periods {missed} "
        f"({100 * missed / max(1, cyc + missed):.1f} % of deadlines), "
        f"dropped reports {s['dropped_reports']}, "
        f"safe outputs confirmed {s['safe_outputs_confirmed']}, rc {s['rc']}"
    )
    if c is not None:
        ci = c.info
        tot = ci["cycles"] + ci["missed_periods"]
        lines.append(
            f"C loop: cycles {ci['cycles']}, missed periods {ci['missed_periods']} "
            f"({100 * ci['missed_periods'] / max(1, tot):.1f} % of deadlines), "
            f"max raw lateness {ci['max_raw_late_ns'] / 1e6:.1f} ms, "
            f"SCHED_FIFO {ci['sched_fifo']}"
        )
    rt = d.realtime
    lines.append(
        f"daemon realtime: sched_fifo {rt.get('sched_fifo')} priority {rt.get('priority')}"
        f", timer_slack_ns {rt.get('timer_slack_ns')}, gc_frozen {rt.get('gc_frozen')}"
        f"{', notes ' + '; '.join(rt['notes']) if rt.get('notes') else ''}"
    )
    lines.append(
        f"telemetry: {d.polls_ok} status polls answered ({d.polls_failed} failed/"
        f"before start-up), {d.telemetry_values} NAMED_VALUE_FLOAT names received, "
        f"last late_us {d.late_us_seen}; recorded {s['mcap_bytes'] / 1e6:.1f} MB MCAP"
    )
    if d.events:
        lines.append(f"daemon warnings: {len(d.events)} (first: {d.events[0]})")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=10.0, help="seconds per measurement")
    p.add_argument("--no-fifo", action="store_true", help="skip the SCHED_FIFO 50 row")
    args = p.parse_args(argv)
    t0 = time.monotonic()
    rows: list[tuple[str, int]] = [("SCHED_OTHER (daemon.realtime.priority: 0)", 0)]
    if not args.no_fifo:
        rows.append(("SCHED_FIFO 50 (daemon.realtime.priority: 50; C: sched_setscheduler)", 50))
    out = [
        f"bench_runner: {RATE_HZ} Hz, {args.duration:g} s per measurement, "
        f"{os.cpu_count()} CPUs, {os.uname().release}; per row the C loop, then the daemon "
        "(sequential, not concurrent). Daemon quantiles are histogram bucket upper edges "
        "(≤ 26 % above the true value); C quantiles exact (nearest rank). Lateness is the "
        "residual after whole missed periods are skipped (both loops), so it stays below one "
        "period by construction: the tail beyond is the missed-periods count.",
    ]
    with tempfile.TemporaryDirectory(prefix="bench_runner_") as td:
        tmp = Path(td)
        exe = compile_c(tmp)
        if exe is None:
            out.append("cc not found: no C floor measured")
        for label, prio in rows:
            c = run_c(exe, tmp, args.duration, prio) if exe is not None else None
            if prio > 0 and c is not None and not c.info["sched_fifo"]:
                out.append(f"--- {label}: SCHED_FIFO refused ({c.info['stderr']}); row skipped")
                continue
            d = run_daemon(tmp, args.duration, prio)
            out += report_row(label, d, c)
            print("\n".join(out), flush=True)
            out = []
    print(f"\nwall time {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
