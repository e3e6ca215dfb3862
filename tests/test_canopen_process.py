"""The CANopen stand in two processes: ``airspring-sim --protocol canopen`` (the simulated CiA
401 devices around the plant) and the controller (``tests/rig/controller_process.py`` with
``config/sim-canopen.yaml``: the real cycle and the CANopen port in real time), over python-can's
``udp_multicast`` inside a network namespace this test creates and deletes. Killing the
controller leaves the devices' outputs at their configured error values, each within its RPDO
deadline of the last command (and well inside the 300 ms heartbeat consumer time)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

from tests.conftest import ROOT, canopen_cfg
from tests.test_two_process import netns, pytestmark  # noqa: F401  (the fixture, the skip)

GROUP = "239.74.163.3"
CFG = ROOT / "config" / "sim-canopen.yaml"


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


def test_sigkill_of_the_controller_leaves_the_devices_at_their_error_values(
    netns: str,  # noqa: F811
    tmp_path: Path,
) -> None:
    status = tmp_path / "sim.json"
    sim = _sim(netns, status, 60.0)
    ctrl = None
    try:
        assert _wait_for(sim.stderr, "simulating", 60.0)  # the devices boot
        ctrl = subprocess.Popen(
            ["ip", "netns", "exec", netns, sys.executable,
             str(ROOT / "tests" / "rig" / "controller_process.py"),
             str(CFG), "udp_multicast", GROUP, "30", str(tmp_path / "ctrl.json")],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        # configured, started, armed (on a loaded machine the loop may trip loop_overrun
        # first and never arm: the devices were commanded either way, which is what counts)
        armed = _wait_for(ctrl.stdout, "armed", 45.0)
        time.sleep(1.0)  # holding
        assert ctrl.poll() is None, ctrl.communicate()[1][-2000:]
        ctrl.send_signal(signal.SIGKILL)  # `ip netns exec` execs: the same PID
        ctrl.wait(timeout=10)
        time.sleep(1.0)  # more than the 300 ms consumer time
        sim.send_signal(signal.SIGTERM)
        assert sim.wait(timeout=30) == 0
    finally:
        for p in (ctrl, sim):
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
    for n in co.nodes:
        if not n.outputs:
            continue
        dev = rec["counters"][n.name]
        assert dev["comm_error"] and dev["rpdos"] > 50, dev  # it had been commanded
        late_ms = (dev["comm_error_ns"] - dev["last_rpdo_ns"]) / 1e6
        # the deadline plus the device's own period and lateness (it checks once per period;
        # on a loaded machine the simulator's loop runs late too)
        slack_ms = 4.0 + rec["counters"]["realtime"]["max_late_ns"] / 1e6
        print(f"{n.name}: error values {late_ms:.1f} ms after the last command (armed: {armed})")
        assert n.rpdo_deadline_s * 1e3 <= late_ms <= n.rpdo_deadline_s * 1e3 + slack_ms
