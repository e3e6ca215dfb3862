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
