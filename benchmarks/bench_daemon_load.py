"""Benchmark: the daemon's loop under traffic and CPU load, SCHED_FIFO against priority 0.

For each scheduling row (the loop process at SCHED_FIFO ``--priority``, then at priority 0) and
each phase, one ``airspringd`` on the embedded default (``config/sim.yaml``, recording into a
temp dir, MAVLink on a free 127.0.0.1 port) runs for ``--duration`` seconds; it is put in
type 1 and armed, then the phase's load runs until the daemon stops:

* **quiet**: nothing but this process's one status poll a second;
* **flood**: ``--rate`` datagrams/s (default 5,000) from 8 sockets, half random garbage, half
  valid read-only requests (HEARTBEAT, PARAM_REQUEST_LIST, REQUEST_MESSAGE), plus 20 clients
  polling ``status`` (a child process; bounded by the duration);
* **hog**: one busy-looping process per CPU at normal priority (bounded by the duration).

Figures come from the loop process's own histograms in the daemon's ``stopped`` event (wake-up
lateness *uncapped*: a stall counts whole; quantiles are bucket upper edges, 1.12× wide) and its
trip events. Every ratio is against the quiet phase of the same row, in the same run.
Everything started here is stopped by its PID.

Run: ``.venv/bin/python benchmarks/bench_daemon_load.py [--duration 20] [--priority 70]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
LOOPBACK = "127.0.0.1"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen[Any] | multiprocessing.Process, grace_s: float) -> None:
    if isinstance(proc, subprocess.Popen):
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return
    proc.join(timeout=grace_s)
    if proc.is_alive():
        proc.kill()
        proc.join()


# -- loads ------------------------------------------------------------------------------------


def _flood(port: int, rate: int, until: float, pollers: int) -> None:
    from pymavlink.dialects.v20 import common as mavlink

    from drivers.mavlink_link import MavlinkClient, MavlinkError

    class _Out:
        def __init__(self) -> None:
            self.frames: list[bytes] = []

        def write(self, b: bytes) -> None:
            self.frames.append(bytes(b))

    out = _Out()
    mav = mavlink.MAVLink(out, 255, 190)
    mav.send(mav.heartbeat_encode(6, 8, 0, 0, 0))
    mav.send(mav.param_request_list_encode(1, 1))
    mav.send(mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
    valid = out.frames
    rng = random.Random(1)
    garbage = [rng.randbytes(rng.randint(8, 280)) for _ in range(64)]

    def poll() -> None:
        while time.monotonic() < until:
            try:
                with MavlinkClient(LOOPBACK, port, timeout_s=1.0) as c:
                    while time.monotonic() < until:
                        c.status(timeout_s=1.0)
                        time.sleep(0.2)
            except (MavlinkError, OSError):
                time.sleep(0.2)

    threads = [threading.Thread(target=poll, daemon=True) for _ in range(pollers)]
    for t in threads:
        t.start()
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(8)]
    for s in socks:
        s.connect((LOOPBACK, port))
    per_tick = max(1, rate // 1000)
    next_t = time.monotonic()
    i = 0
    while time.monotonic() < until:
        for _ in range(per_tick):
            frame = valid[i % len(valid)] if i % 2 else garbage[i % len(garbage)]
            with contextlib.suppress(OSError):
                socks[i % len(socks)].send(frame)
            i += 1
        next_t += 1e-3
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    for s in socks:
        s.close()


def _hog(until: float) -> None:
    x = 0
    while time.monotonic() < until:
        x += 1


# -- one phase --------------------------------------------------------------------------------


def _overlay(tmp: Path, port: int, priority: int) -> Path:
    cfg = tmp / f"stand_{priority}_{port}.yaml"
    cpus = '"1"' if priority > 0 and (os.cpu_count() or 1) > 1 else "all"
    cfg.write_text(
        f"base: {ROOT / 'config' / 'sim.yaml'}\n"
        "daemon:\n"
        f'  mavlink:\n    address: "{LOOPBACK}:{port}"\n'
        f"  realtime:\n    priority: {priority}\n    cpus: {cpus}\n"
        f"    lock_memory: {'true' if priority > 0 else 'false'}\n"
    )
    return cfg


def run_phase(tmp: Path, phase: str, priority: int, duration_s: float, rate: int) -> dict[str, Any]:
    from drivers.mavlink_link import MavlinkClient, MavlinkError

    port = _free_port()
    cfg = _overlay(tmp, port, priority)
    err_path = tmp / f"d_{priority}_{phase}.stderr"
    with err_path.open("w") as err:
        proc = subprocess.Popen(
            [str(BIN / "airspringd"), "--config", str(cfg), "--duration", str(duration_s),
             "--record-dir", str(tmp / f"runs_{priority}_{phase}")],
            stdout=subprocess.DEVNULL, stderr=err, cwd=tmp,
        )  # fmt: skip
    loads: list[multiprocessing.Process] = []
    armed_at = None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and '"event": "nodes"' not in err_path.read_text():
            if proc.poll() is not None:
                raise RuntimeError(err_path.read_text()[-2000:])
            time.sleep(0.1)
        with MavlinkClient(LOOPBACK, port, timeout_s=3.0) as c:
            c.set_mode("type1")
            for _ in range(20):
                with_reset = c.reset() if c.status().get("state") == "fault" else None
                del with_reset
                if c.arm()[0]:
                    armed_at = time.monotonic()
                    break
                time.sleep(0.5)
        ctx = multiprocessing.get_context("spawn")
        until = time.monotonic() + duration_s
        if phase == "flood":
            loads.append(ctx.Process(target=_flood, args=(port, rate, until, 20)))
        elif phase == "hog":
            loads += [ctx.Process(target=_hog, args=(until,)) for _ in range(os.cpu_count() or 1)]
        for p in loads:
            p.start()
        while proc.poll() is None:
            try:
                with MavlinkClient(LOOPBACK, port, timeout_s=2.0) as c:
                    c.status(timeout_s=2.0)
            except (MavlinkError, OSError):
                pass
            time.sleep(1.0)
    finally:
        _stop(proc, duration_s + 60)
        for p in loads:
            _stop(p, 5)
    events = [json.loads(ln) for ln in err_path.read_text().splitlines() if ln.startswith("{")]
    stopped = next((e for e in events if e.get("event") == "stopped"), {})
    rt = next((e for e in events if e.get("event") == "realtime"), {})
    trips = [e for e in events if e.get("event") == "trip"]
    advice = [e["detail"] for e in events if e.get("event") == "advice"]
    return {
        "phase": phase,
        "priority": priority,
        "sched_fifo": rt.get("sched_fifo"),
        "armed": armed_at is not None,
        "stopped": stopped,
        "trips": [t.get("name") for t in trips],
        "advice": advice[:1],
        "rc": proc.returncode,
    }


def _row(r: dict[str, Any], base: dict[str, Any] | None) -> str:
    s = r["stopped"]
    cycles = s.get("cycles", 0)
    missed = s.get("missed_periods", 0)
    late = s.get("lateness_uncapped", {})
    exe = s.get("execution", {})

    def ratio(key: str, sub: str | None = None) -> str:
        if base is None:
            return ""
        b = base["stopped"]
        a_v = s.get(key, 0) if sub is None else s.get(key, {}).get(sub, 0)
        b_v = b.get(key, 0) if sub is None else b.get(key, {}).get(sub, 0)
        return f" (×{a_v / b_v:.2f})" if b_v else " (×-)"

    return (
        f"{r['phase']:6s} armed {'yes' if r['armed'] else 'NO ':3s} cycles {cycles:6d} "
        f"missed {missed:6d}{ratio('missed_periods')} "
        f"late p50 {late.get('p50_ns', 0) / 1e3:7.0f} us p99 {late.get('p99_ns', 0) / 1e3:8.0f} us"
        f"{ratio('lateness_uncapped', 'p99_ns')} p99.9 {late.get('p999_ns', 0) / 1e3:8.0f} us "
        f"max {late.get('max_ns', 0) / 1e3:8.0f} us  exec p99 {exe.get('p99_ns', 0) / 1e3:6.0f} us"
        f"{ratio('execution', 'p99_ns')}  trips {','.join(r['trips']) or 'none'}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="s per phase")
    ap.add_argument("--priority", type=int, default=70, help="SCHED_FIFO priority of the row")
    ap.add_argument("--rate", type=int, default=5000, help="flood datagrams/s")
    ap.add_argument("--no-fifo", action="store_true")
    ap.add_argument("--phases", default="quiet,flood,hog")
    args = ap.parse_args(argv)
    rows = [] if args.no_fifo else [args.priority]
    rows.append(0)
    phases = args.phases.split(",")
    print(f"bench_daemon_load: {args.duration:g} s per phase, flood {args.rate}/s + 20 pollers, "
          f"hog {os.cpu_count()} CPUs; host load {os.getloadavg()[0]:.1f}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="airspring-load-") as d:
        tmp = Path(d)
        for prio in rows:
            results = [run_phase(tmp, ph, prio, args.duration, args.rate) for ph in phases]
            fifo = results[0]["sched_fifo"]
            print(f"\nloop priority {prio} (sched_fifo {fifo}), ratios against quiet:")
            base = results[0] if results[0]["phase"] == "quiet" else None
            for r in results:
                print("  " + _row(r, base if r is not base else None))
                for a in r["advice"]:
                    print(f"    advice: {a}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
