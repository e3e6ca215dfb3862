"""Two processes over CAN: the controller (real cycle + CAN driver, real time) against
``airspring-sim`` (plant + simulated nodes) in another process, over python-can's
``udp_multicast`` — inside a network namespace this test creates and removes, never in the
host namespace (whose default route leaves the machine)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import IN_M, ROOT

GROUP = "239.74.163.2"

pytestmark = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None,
    reason="needs root and iproute2 to create a network namespace",
)


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=False)


@pytest.fixture
def netns() -> Iterator[str]:
    name = f"airspring-{uuid.uuid4().hex[:8]}"
    res = _ip("netns", "add", name)
    if res.returncode != 0:
        pytest.skip(f"cannot create a network namespace: {res.stderr.strip()}")
    try:
        assert _ip("netns", "exec", name, "ip", "link", "set", "lo", "up").returncode == 0
        r = _ip("netns", "exec", name, "ip", "route", "add", "224.0.0.0/4", "dev", "lo")
        assert r.returncode == 0, r.stderr
        yield name
    finally:
        _ip("netns", "delete", name)


def test_controller_and_simulator_in_two_processes(netns: str, tmp_path: Path) -> None:
    cfg = ROOT / "config" / "sim.yaml"
    sim_status = tmp_path / "sim.json"
    ctrl_out = tmp_path / "ctrl.json"
    sim = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "sim_plant.process",
         "--config", str(cfg), "--interface", "udp_multicast", "--channel", GROUP,
         "--duration", "8", "--status-file", str(sim_status)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        ctrl = subprocess.run(
            ["ip", "netns", "exec", netns, sys.executable,
             str(ROOT / "tests" / "rig" / "controller_process.py"),
             str(cfg), "udp_multicast", GROUP, "6", str(ctrl_out)],
            cwd=ROOT, capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert ctrl.returncode == 0, ctrl.stderr[-2000:]
        _, sim_err = sim.communicate(timeout=30)
        assert sim.returncode == 0, sim_err[-2000:]
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    rec = json.loads(ctrl_out.read_text())
    results = rec["results"]
    assert ["arm", True] in [r[:2] for r in results], results
    states = rec["states"]
    assert "armed" in states
    armed = [h for h, s in zip(rec["heights_m"], states, strict=True) if s == "armed"]
    # the last second armed: back at height after the vent that preceded arming
    dev = [abs(h - rec["design_height_m"]) for h in armed[-300:-50]]
    assert len(armed) > 500 and max(dev) < 0.01 * IN_M, (len(armed), max(dev) / IN_M)
    io = rec["io_stats"]
    assert io["frames_good"] > 1000 and io["io_errors"] == 0
    sim_counts = json.loads(sim_status.read_text())
    assert sim_counts  # the simulator wrote its counters


def test_sigkill_of_the_daemon_leaves_the_nodes_safe(netns: str, tmp_path: Path) -> None:
    """airspringd (CAN on udp_multicast) against airspring-sim in another process: armed, then
    SIGKILL — no software of ours runs any more; the simulated valve and I/O nodes' watchdogs
    close the valve, open the bleed and switch the exciter off by themselves."""
    import signal
    import time

    port = 14_600
    cfg = tmp_path / "stand.yaml"
    cfg.write_text(
        f"base: {ROOT / 'tests' / 'rig' / 'test-host.yaml'}\n"
        "sim: null\n"
        f"can:\n  interface: udp_multicast\n  channel: {GROUP}\n"
        f'daemon:\n  mavlink:\n    address: "127.0.0.1:{port}"\n'
    )
    sim_status = tmp_path / "sim.json"
    ns = ["ip", "netns", "exec", netns]
    sim = subprocess.Popen(
        [*ns, sys.executable, "-m", "sim_plant.process", "--config", str(ROOT / "config/sim.yaml"),
         "--interface", "udp_multicast", "--channel", GROUP, "--duration", "30",
         "--status-file", str(sim_status)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    d = subprocess.Popen(
        [*ns, str(Path(sys.executable).parent / "airspringd"), "--config", str(cfg), "--no-record"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip

    def ctl(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [
            *ns,
            str(Path(sys.executable).parent / "airspringctl"),
            args[0],
            "--config",
            str(cfg),
        ]
        return subprocess.run(
            [*cmd, *args[1:]], capture_output=True, text=True, timeout=15, check=False
        )

    try:
        # Armed and controlling before the kill. The simulated nodes' process runs at normal
        # priority: a host stall longer than their 20 ms command watchdog vents them (as it
        # should) and the controller trips; that is the host, not what this test is about, so
        # it resets and arms again (each retry printed), at most three times.
        st: dict[str, object] = {}
        for attempt in range(3):
            deadline = time.monotonic() + 15
            armed = False
            while time.monotonic() < deadline and not armed:
                ctl("reset")
                ctl("mode", "type1")
                armed = ctl("arm").returncode == 0
                time.sleep(0.3)
            assert armed, d.stderr.read() if d.poll() is not None else "arm never accepted"
            time.sleep(1.5)
            st = json.loads(ctl("status", "--json").stdout)
            if st["state"] == "armed" and st["values"]["valve_cmd"] > 0.0:  # type: ignore[index]
                break
            print(f"retry {attempt + 1}: {st.get('state')} {st.get('fault_cause')}")
        assert st["state"] == "armed" and st["values"]["valve_cmd"] > 0.0, (  # type: ignore[index]
            st.get("state"),
            st.get("fault_cause"),
            st.get("trips_active"),
            st.get("trips_latched"),
        )
        # the daemon runs as a child of `ip netns exec`, which execs it: same PID
        os.kill(d.pid, signal.SIGKILL)
        d.wait(timeout=10)
        time.sleep(1.0)  # the nodes' watchdogs: 20 ms command, 300 ms heartbeat
        sim.send_signal(signal.SIGTERM)  # `ip netns exec` execs it: same PID; it writes its status
        _, sim_err = sim.communicate(timeout=30)
        assert sim.returncode == 0, sim_err[-2000:]
    finally:
        for p in (d, sim):
            if p.poll() is None:
                p.kill()
                p.wait()
    status = json.loads(sim_status.read_text())
    c = status["counters"]
    assert c["valve_tripped"] and c["io_tripped"]
    assert c["valve"]["watchdog_trips"] >= 1 and c["io"]["watchdog_trips"] >= 1
    truth = status["truth"]
    assert truth["valve_command"] == 0.0 and truth["bleed_open"] is True
