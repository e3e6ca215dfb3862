"""The CANopen stand in two processes: ``airspring-sim --protocol canopen`` (the simulated CiA
401 devices around the plant) and ``airspringd`` on the CANopen node table
(``tests/rig/test-host-canopen.yaml``: ``config/sim-canopen.yaml`` without its embedded
simulator, so the daemon's loop builds the hardware CANopen port), over python-can's
``udp_multicast`` inside a network namespace this test creates and deletes. Killing the
controller (its loop process, then its I/O process) while armed and energised leaves the
devices' outputs at their configured error values, each within its RPDO deadline of the last
command (and well inside the 300 ms heartbeat consumer time)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from tests.conftest import ROOT, canopen_cfg
from tests.test_two_process import (  # noqa: F401  (the fixture, the skip)
    arm_and_hold,
    netns,
    pytestmark,
)

GROUP = "239.74.163.3"
CFG = ROOT / "config" / "sim-canopen.yaml"
BIN = Path(sys.executable).parent


def _sim(ns: str, status: Path, duration_s: float) -> subprocess.Popen[str]:
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, sys.executable, "-m", "sim_plant.process",
         "--config", str(CFG), "--protocol", "canopen", "--interface", "udp_multicast",
         "--channel", GROUP, "--duration", str(duration_s), "--status-file", str(status)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _wait_for(stream: IO[str] | None, word: str, timeout_s: float) -> bool:
    """True once a line of ``stream`` holds ``word``; False after ``timeout_s``. A reader
    thread keeps draining the pipe afterwards (so the process never blocks on it)."""
    assert stream is not None
    found = threading.Event()

    def read() -> None:
        for line in stream:
            if word in line:
                found.set()

    threading.Thread(target=read, daemon=True).start()
    return found.wait(timeout_s)


def _energised(st: dict[str, Any]) -> bool:
    """Armed and controlling with the outputs that differ from the devices' error values
    energised: the valve commanded open and enabled (the positioner's stem reads open) and the
    supply isolation valve open (the discrete module's feedback contact). The bleed is no
    such output: the stand controls against its constant bleed (``ControlCycle`` commands it
    open, de-energised, whenever it controls), as the error value also leaves it."""
    m = st.get("measurements") or {}
    return bool(
        st.get("state") == "armed"
        and (st.get("values") or {}).get("valve_cmd", 0.0) > 0.0
        and (m.get("valve_position") or 0.0) > 0.01
        and m.get("isolation_open") is True
    )


def test_sigkill_of_the_controller_leaves_the_devices_at_their_error_values(
    netns: str,  # noqa: F811
    tmp_path: Path,
) -> None:
    port = 14_601
    cfg = tmp_path / "stand.yaml"
    cfg.write_text(
        f"base: {ROOT / 'tests' / 'rig' / 'test-host-canopen.yaml'}\n"
        "sim: null\n"
        f"can:\n  interface: udp_multicast\n  channel: {GROUP}\n"
        f'daemon:\n  mavlink:\n    address: "127.0.0.1:{port}"\n'
    )
    status = tmp_path / "sim.json"
    ns = ["ip", "netns", "exec", netns]
    sim = _sim(netns, status, 300.0)  # SIGTERMed once the controller is gone
    err_path = tmp_path / "airspringd.stderr"  # a file: retries may log more than a pipe holds
    d = None

    def ctl(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [*ns, str(BIN / "airspringctl"), args[0], "--config", str(cfg), *args[1:]]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=15, check=False)

    try:
        assert _wait_for(sim.stderr, "simulating", 60.0)  # the devices boot
        with err_path.open("w") as err_f:
            d = subprocess.Popen(
                [*ns, str(BIN / "airspringd"), "--config", str(cfg), "--no-record"],
                cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err_f, text=True,
            )  # fmt: skip
        # Armed and energised before the kill. A host stall longer than the simulated devices'
        # 20 ms RPDO deadline makes them take their error values (as it should) and the
        # controller trips: arm_and_hold resets and arms again until a 90 s deadline (each
        # retry printed), and fails at once on a trip of any other kind.
        st: dict[str, Any] = arm_and_hold(ctl, d, err_path, _energised)
        m = st["measurements"]
        print(f"armed before the kill: valve {m['valve_position']:.3f} open, isolation open")
        loop_pid = int(st["loop"]["loop_pid"])
        # No software of ours runs any more: the loop process (the only one on the bus) first,
        # then the I/O process (left alone it would notice the loop ended and exit; it never
        # writes to the bus). `ip netns exec` execs the daemon: the same PID.
        os.kill(loop_pid, signal.SIGKILL)
        os.kill(d.pid, signal.SIGKILL)
        d.wait(timeout=10)
        time.sleep(1.0)  # more than the 300 ms consumer time
        sim.send_signal(signal.SIGTERM)  # `ip netns exec` execs it: same PID; it writes status
        assert sim.wait(timeout=30) == 0
    finally:
        for p in (d, sim):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    rec = json.loads(status.read_text())
    assert rec["protocol"] == "canopen"
    co = canopen_cfg().can.canopen
    assert co is not None
    errors = {s.name: s.error_value_si for n in co.nodes for s in n.outputs}
    assert rec["outputs"] == errors  # valve closed, bleed open, isolation shut, beacon on
    truth = rec["truth"]
    assert truth["bleed_open"] and not truth["supply_isolation_open"]
    assert truth["valve_command"] == 0.0  # the positioner's 4-20 mA output at its error value
    for n in co.nodes:
        if not n.outputs:
            continue
        dev = rec["counters"][n.name]
        assert dev["comm_error"] and dev["rpdos"] > 50, dev  # it had been commanded
        late_ms = (dev["comm_error_ns"] - dev["last_rpdo_ns"]) / 1e6
        # the deadline plus the device's own period and lateness (it checks once per period;
        # on a loaded machine the simulator's loop runs late too)
        slack_ms = 4.0 + rec["counters"]["realtime"]["max_late_ns"] / 1e6
        print(f"{n.name}: error values {late_ms:.1f} ms after the last command")
        assert n.rpdo_deadline_s * 1e3 <= late_ms <= n.rpdo_deadline_s * 1e3 + slack_ms
