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
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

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


# What a host stall does to this rig: the simulated nodes (normal priority) miss their 20 ms
# command watchdog and vent, and the controller trips on what that shows (the valve node's
# watchdog fault, a node not ok, outputs not where commanded); or the controller's own loop
# misses its overrun limit. Any other trip is the code's.
NODE_WATCHDOG_TRIPS = frozenset(
    {"node_lost", "valve_fault", "valve_feedback", "bleed_feedback", "isolation_feedback",
     "exciter_feedback"}
)  # fmt: skip


def _host_caused(trips: list[str]) -> str:
    """'loop_overrun', 'node_watchdog', or '' (not the host's doing)."""
    if "loop_overrun" in trips:
        return "loop_overrun"
    if trips and set(trips) <= NODE_WATCHDOG_TRIPS:
        return "node_watchdog"
    return ""


def _first_trips(st: dict[str, Any]) -> list[str]:
    """The trips that started a fault (the status's latched and active trips within 50 ms of
    the earliest), not those that followed from the vent."""
    trips = [*st.get("trips_latched", []), *st.get("trips_active", [])]
    times = [t["tripped_t_ns"] for t in trips if t.get("tripped_t_ns") is not None]
    if not times:
        return sorted({t["name"] for t in trips})
    t0 = min(times)
    return sorted(
        {t["name"] for t in trips if t.get("tripped_t_ns") is not None
         and t["tripped_t_ns"] - t0 <= 50_000_000}
    )  # fmt: skip


def arm_and_hold(
    ctl: Callable[..., subprocess.CompletedProcess[str]],
    proc: subprocess.Popen[str],
    err_path: Path,
    holding: Callable[[dict[str, Any]], bool],
    deadline_s: float = 90.0,
) -> dict[str, Any]:
    """Arm in type 1 until, 1.5 s after an accepted arm, ``holding(status)``. The simulated
    nodes run at normal priority: a host stall longer than their 20 ms command watchdog (RPDO
    deadline on CANopen) vents them, as it should, and the controller trips; that is the host,
    not what the caller tests, so it resets and arms again (each retry printed) until
    ``deadline_s``. A trip that is neither that nor loop_overrun fails at once."""
    deadline = time.monotonic() + deadline_s
    st: dict[str, Any] = {}
    last = ""
    attempt = 0

    def check_fault(st: dict[str, Any]) -> None:
        nonlocal attempt
        if st.get("state") != "fault":
            return
        first = _first_trips(st)
        kind = _host_caused(first)
        assert kind, f"a trip the host did not cause: {first}: {st.get('fault_cause')}"
        attempt += 1
        print(f"retry {attempt} ({kind}): {st.get('fault_cause')}")

    while time.monotonic() < deadline:
        assert proc.poll() is None, err_path.read_text()[-2000:]
        r = ctl("status", "--json")
        if r.returncode != 0:
            time.sleep(0.3)
            continue
        check_fault(json.loads(r.stdout))
        ctl("reset")
        ctl("mode", "type1")
        r = ctl("arm")
        last = (r.stdout + r.stderr)[-500:]
        if r.returncode != 0:
            time.sleep(0.3)
            continue
        time.sleep(1.5)  # holding
        r = ctl("status", "--json")
        if r.returncode != 0:
            continue
        st = json.loads(r.stdout)
        if holding(st):
            return st
        check_fault(st)
    raise AssertionError(
        f"not holding within {deadline_s} s: {st.get('state')} {st.get('fault_cause')} "
        f"{st.get('measurements')}; last arm: {last}"
    )


def _last_armed_stretch(states: list[str]) -> tuple[int, int]:
    """[start, stop) of the last unbroken run of "armed"."""
    stop = max(i for i, s in enumerate(states) if s == "armed") + 1
    start = stop - 1
    while start > 0 and states[start - 1] == "armed":
        start -= 1
    return start, stop


def test_controller_and_simulator_in_two_processes(netns: str, tmp_path: Path) -> None:
    """The controller holds height armed for 3 s without a break, the last 1.2 s within
    0.01 in of H. On a shared CI host a stall can trip it through the nodes' 20 ms watchdog (or
    loop_overrun): it resets and arms again (each trip printed); or disturb the height without
    a trip: it holds on until settled; both within a 90 s deadline. A trip of any other kind
    fails the test."""
    import signal

    cfg = ROOT / "tests" / "rig" / "test-host.yaml"  # sim.yaml with a CI host's gaps allowed
    sim_status = tmp_path / "sim.json"
    ctrl_out = tmp_path / "ctrl.json"
    sim = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "sim_plant.process",
         "--config", str(cfg), "--interface", "udp_multicast", "--channel", GROUP,
         "--duration", "300", "--status-file", str(sim_status)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        ctrl = subprocess.run(
            ["ip", "netns", "exec", netns, sys.executable,
             str(ROOT / "tests" / "rig" / "controller_process.py"),
             str(cfg), "udp_multicast", GROUP, "90", str(ctrl_out), "3", str(0.01 * IN_M)],
            cwd=ROOT, capture_output=True, text=True, timeout=150, check=False,
        )  # fmt: skip
        print(ctrl.stdout)
        assert ctrl.returncode == 0, ctrl.stderr[-2000:]
        assert sim.poll() is None, "the simulator ended before the controller"
        sim.send_signal(signal.SIGTERM)  # `ip netns exec` execs it: same PID; it writes status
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
    sim_counts = json.loads(sim_status.read_text())
    c = sim_counts["counters"]
    wd = c["valve"]["watchdog_trips"] + c["io"]["watchdog_trips"]
    episodes = rec["trip_episodes"]
    kinds = [_host_caused(e["trips"]) for e in episodes]
    for e, k in zip(episodes, kinds, strict=True):
        print(f"trip at {e['t_s']:.3f} s ({k or 'NOT host-caused'}): {e['trips_0_2_s']}")
    assert all(kinds), [e for e, k in zip(episodes, kinds, strict=True) if not k]
    # every node-watchdog trip confirmed by the simulator: its nodes' watchdogs tripped that
    # often, beyond the two at the end (the controller exits before the simulator)
    assert wd >= 2 + kinds.count("node_watchdog"), (wd, kinds)
    start, stop = _last_armed_stretch(states)
    armed = rec["heights_m"][start:stop]
    # the last second armed: back at height after the vent that preceded arming
    dev = [abs(h - rec["design_height_m"]) for h in armed[-300:-50]]
    assert len(armed) >= 500 and max(dev) < 0.01 * IN_M, (len(armed), max(dev) / IN_M)
    io = rec["io_stats"]
    assert io["frames_good"] > 1000 and io["io_errors"] == 0


def test_sigkill_of_the_daemon_leaves_the_nodes_safe(netns: str, tmp_path: Path) -> None:
    """airspringd (CAN on udp_multicast) against airspring-sim in another process: armed, then
    SIGKILL — no software of ours runs any more; the simulated valve and I/O nodes' watchdogs
    close the valve, open the bleed and switch the exciter off by themselves."""
    import signal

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
         "--interface", "udp_multicast", "--channel", GROUP, "--duration", "300",
         "--status-file", str(sim_status)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    err_path = tmp_path / "airspringd.stderr"  # a file: retries may log more than a pipe holds
    with err_path.open("w") as err_f:
        d = subprocess.Popen(
            [*ns, str(Path(sys.executable).parent / "airspringd"), "--config", str(cfg),
             "--no-record"],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err_f, text=True,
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
        # Armed and controlling before the kill (host-caused trips retried: arm_and_hold).
        arm_and_hold(
            ctl, d, err_path,
            lambda st: st["state"] == "armed" and st["values"]["valve_cmd"] > 0.0,
        )  # fmt: skip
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
