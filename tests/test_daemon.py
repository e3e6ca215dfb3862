"""airspringd as a subprocess on config/sim.yaml (real time, the simulated stand behind CAN,
real UDP on loopback), driven only through airspringctl — and through a third-party MAVLink
client (pymavlink's mavutil as a plain ground station)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import ROOT

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Daemon:
    proc: subprocess.Popen[str]
    config: Path
    port: int
    record_dir: Path

    def ctl(self, *args: str, timeout: float = 15.0) -> subprocess.CompletedProcess[str]:
        head = 2 if args[0] == "sim" else 1  # `sim input` / `sim fault` take --config after
        cmd = [str(BIN / "airspringctl"), *args[:head], "--config", str(self.config), *args[head:]]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)

    def status(self) -> dict[str, object]:
        r = self.ctl("status", "--json")
        assert r.returncode == 0, r.stderr
        out: dict[str, object] = json.loads(r.stdout)
        return out

    def wait_state(self, state: str, timeout_s: float = 10.0) -> dict[str, object]:
        deadline = time.monotonic() + timeout_s
        st: dict[str, object] = {}
        while time.monotonic() < deadline:
            st = self.status()
            if st["state"] == state:
                return st
            time.sleep(0.2)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=10)
        events = [ln for ln in err.splitlines() if '"trip"' in ln or '"state"' in ln]
        raise AssertionError(f"state never became {state}: {st['state']}; events: {events[-8:]}")


TEST_HOST = ROOT / "tests" / "rig" / "test-host.yaml"  # sim.yaml with a CI host's gaps allowed
TEST_HOST_CANOPEN = ROOT / "tests" / "rig" / "test-host-canopen.yaml"  # sim-canopen.yaml, same


def _write_config(tmp: Path, port: int, extra: str = "", base: Path = TEST_HOST) -> Path:
    cfg = tmp / "stand.yaml"
    mav = f'daemon:\n  mavlink:\n    address: "127.0.0.1:{port}"\n'
    cfg.write_text(f"base: {base}\n{mav}{extra}")
    return cfg


def _start(tmp: Path, extra: str = "", base: Path = TEST_HOST) -> Daemon:
    port = _free_port()
    cfg = _write_config(tmp, port, extra, base)
    rec = tmp / "runs"
    proc = subprocess.Popen(
        [str(BIN / "airspringd"), "--config", str(cfg), "--record-dir", str(rec)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp,
    )  # fmt: skip
    d = Daemon(proc, cfg, port, rec)
    deadline = time.monotonic() + 60  # two interpreters start: seconds on a loaded CI host
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"airspringd exited {proc.returncode}: {proc.stderr.read()}")
        try:
            r = d.ctl("status", "--json", timeout=20)
        except subprocess.TimeoutExpired:
            continue
        if r.returncode == 0:
            return d
        time.sleep(0.3)
    proc.kill()
    raise AssertionError("airspringd did not answer")


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[Daemon]:
    d = _start(tmp_path)
    yield d
    if d.proc.poll() is None:
        d.proc.send_signal(signal.SIGTERM)
        try:
            d.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            d.proc.kill()
            d.proc.wait()


def _request_exciter_when_settled(d: Daemon, timeout_s: float = 30.0) -> None:
    """The exciter is refused while the start ramp (or a step) still runs or the height is
    outside the window; on a slow host that can take longer than any fixed sleep. Wait until
    the active set-point has reached the target and the error is inside half the window, then
    request; a request that still meets an exciter_window / still-lifting refusal (the height
    moved between the status and the request) is retried, any other refusal fails at once."""
    deadline = time.monotonic() + timeout_s
    st: dict[str, Any] = {}
    r = None
    while time.monotonic() < deadline:
        st = d.status()
        assert st["state"] == "armed", (st["state"], st.get("fault_cause"))
        sp = st["setpoint"]
        err, win = sp.get("error_m"), sp.get("exciter_window_m")
        if (
            sp.get("active_m") is not None
            and sp.get("active_m") == sp.get("target_m")
            and err is not None
            and win is not None
            and abs(err) < win / 2
        ):
            r = d.ctl("exciter", "request")
            if r.returncode == 0:
                return
            assert "exciter_window" in r.stderr, r.stdout + r.stderr
        time.sleep(0.2)
    raise AssertionError(
        f"exciter never accepted within {timeout_s} s: setpoint {st.get('setpoint')}, "
        f"exciter {st.get('exciter')}, last answer {None if r is None else r.stderr[-500:]}"
    )


def test_operator_session_through_airspringctl(daemon: Daemon) -> None:
    """arm, type 1, step, exciter, a trip injected into the simulator, reset, disarm; the
    status shows each transition; SIGTERM ends with exit 0 and safe outputs confirmed."""
    st = daemon.wait_state("disarmed", timeout_s=15)
    assert st["armed"] is False
    assert daemon.ctl("mode", "type1").returncode == 0
    r = daemon.ctl("arm")
    assert r.returncode == 0, r.stdout + r.stderr
    st = daemon.wait_state("armed")
    assert st["mode"] == "type1"
    assert daemon.ctl("step", "0.05 in").returncode == 0
    _request_exciter_when_settled(daemon)
    # a trip: the E-stop chain opens in the simulator
    assert daemon.ctl("sim", "input", "estop", "pressed").returncode == 0
    st = daemon.wait_state("fault")
    r = daemon.ctl("reset")
    assert r.returncode == 1 and "refused" in r.stderr  # the trip is still active
    assert daemon.ctl("sim", "input", "estop", "released").returncode == 0
    time.sleep(0.5)
    assert daemon.ctl("reset").returncode == 0
    st = daemon.wait_state("disarmed")
    assert st["armed"] is False  # a reset never arms
    assert daemon.ctl("disarm").returncode == 0
    daemon.proc.send_signal(signal.SIGTERM)
    _, err = daemon.proc.communicate(timeout=15)
    assert daemon.proc.returncode == 0, err[-2000:]
    stopped = [json.loads(ln) for ln in err.splitlines() if '"stopped"' in ln]
    assert stopped and stopped[-1]["safe_outputs_confirmed"] is True
    assert list(daemon.record_dir.glob("*.mcap"))


def test_canopen_daemon_session(tmp_path: Path) -> None:
    """airspringd on config/sim-canopen.yaml (its test-host overlay): the embedded simulated
    CiA 401 modules behind the CANopen port. Status shows each node operational with a fresh
    heartbeat and no EMCY; arm, a 0.02 in step, disarm; SIGTERM exits 0 with the de-energised
    outputs confirmed by the devices."""
    from tests.conftest import IN_M, canopen_cfg

    co = canopen_cfg().can.canopen
    assert co is not None
    d = _start(tmp_path, base=TEST_HOST_CANOPEN)
    try:
        st = d.wait_state("disarmed", timeout_s=15)
        assert st["stand_id"] == "langley-canopen-sim"
        nodes = st["nodes"]
        assert isinstance(nodes, dict) and set(nodes) == {n.name for n in co.nodes}, nodes
        for name, nd in nodes.items():
            assert nd["nmt"] == "operational" and nd["phase"] == "operational", (name, nd)
            assert nd["heartbeat_age_ms"] < nd["heartbeat_timeout_ms"], (name, nd)
            assert nd["emcy_active"] == [] and nd["failure"] == "", (name, nd)
        text = d.ctl("status")
        assert text.returncode == 0
        for n in co.nodes:
            assert f"node       {n.name} (id {n.node_id}) operational" in text.stdout, text.stdout
        assert d.ctl("mode", "type1").returncode == 0
        r = d.ctl("arm")
        assert r.returncode == 0, r.stdout + r.stderr
        st = d.wait_state("armed")
        assert st["mode"] == "type1"
        assert d.ctl("step", "0.02 in").returncode == 0
        # it follows: within 5 mil of the new set-point (type 1 settles in ~2.3 s, the paper's
        # figure; a loaded host's real time is slower, so poll instead of sleeping a guess)
        deadline = time.monotonic() + 20.0
        while True:
            time.sleep(0.5)
            st = d.status()
            assert st["state"] == "armed", st["fault_cause"]
            sp = st["setpoint"]
            assert abs(sp["target_m"] - 0.02 * IN_M) < 1e-9, sp  # type: ignore[index]
            if abs(sp["error_m"]) < 0.005 * IN_M:  # type: ignore[index]
                break
            assert time.monotonic() < deadline, sp
        assert d.ctl("disarm").returncode == 0
        st = d.wait_state("disarmed")
        assert all(nd["nmt"] == "operational" for nd in st["nodes"].values())  # type: ignore[attr-defined]
        d.proc.send_signal(signal.SIGTERM)
        _, err = d.proc.communicate(timeout=15)
        assert d.proc.returncode == 0, err[-2000:]
    finally:
        if d.proc.poll() is None:
            d.proc.kill()
            d.proc.wait()
    stopped = [json.loads(ln) for ln in err.splitlines() if '"stopped"' in ln]
    assert stopped and stopped[-1]["safe_outputs_confirmed"] is True


def test_refusals_have_reasons_and_exit_codes(daemon: Daemon, tmp_path: Path) -> None:
    daemon.wait_state("disarmed", timeout_s=15)
    r = daemon.ctl("set-height", "3 in")  # beyond the stops
    assert r.returncode == 1 and "set-point bound" in r.stderr
    r = daemon.ctl("set-height", "3 kg")
    assert r.returncode == 2
    r = daemon.ctl("params", "set", "CTL_G0_SCALE", "50")  # out of range
    assert r.returncode == 1
    r = daemon.ctl("params", "get", "CTL_G0_SCALE")
    assert r.returncode == 0 and "1.0" in r.stdout
    # an unreachable daemon: distinct exit status within a few seconds
    (tmp_path / "x").mkdir()
    dead = _write_config(tmp_path / "x", _free_port())
    t0 = time.monotonic()
    r = subprocess.run(
        [str(BIN / "airspringctl"), "status", "--config", str(dead)],
        capture_output=True, text=True, timeout=15, check=False,
    )  # fmt: skip
    # (the client's own timeout is a few seconds; 15 s leaves room for a slow host's
    # interpreter start while still catching a client that waits for ever)
    assert r.returncode == 3 and time.monotonic() - t0 < 15.0
    # malformed MAVLink datagrams are ignored; the daemon keeps answering
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(50):
            s.sendto(os.urandom(40), ("127.0.0.1", daemon.port))
    assert daemon.status()["state"] == "disarmed"


def test_third_party_ground_station_lists_params_and_arms(daemon: Daemon) -> None:
    from pymavlink import mavutil

    daemon.wait_state("disarmed", timeout_s=15)
    gcs = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{daemon.port}", source_system=255, source_component=190
    )
    try:
        gcs.mav.heartbeat_send(
            mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
        )
        hb = gcs.wait_heartbeat(timeout=5)
        assert hb is not None
        gcs.target_system, gcs.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        gcs.mav.param_request_list_send(gcs.target_system, gcs.target_component)
        names = set()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and len(names) < 5:
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
            if m is not None:
                names.add(m.param_id)
        assert "CTL_G0_SCALE" in names
        arm = mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        gcs.mav.command_long_send(
            gcs.target_system, gcs.target_component, arm, 0, 1, 0, 0, 0, 0, 0, 0
        )
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()
    daemon.wait_state("armed")


def test_signed_commands(tmp_path: Path) -> None:
    """With a key configured, unsigned commands are refused; airspringctl signs with the key
    from the same config and is accepted; a world-readable key is refused at start."""
    key = tmp_path / "mavlink.key"
    key.write_bytes(os.urandom(32))
    key.chmod(stat.S_IRUSR | stat.S_IWUSR)
    d = _start(tmp_path, extra=f"    signing_key: {key}\n")
    try:
        d.wait_state("disarmed", timeout_s=15)
        assert d.ctl("mode", "type1").returncode == 0
        from drivers.mavlink_link import MavlinkClient

        c = MavlinkClient("127.0.0.1", d.port, timeout_s=2.0)
        ok, _, reason = c.arm()
        assert not ok and "unsigned" in reason.lower()
    finally:
        d.proc.send_signal(signal.SIGTERM)
        d.proc.wait(timeout=10)
    bad = tmp_path / "bad"
    bad.mkdir()
    key.chmod(0o644)
    port = _free_port()
    cfg = _write_config(bad, port, extra=f"    signing_key: {key}\n")
    r = subprocess.run(
        [str(BIN / "airspringd"), "--config", str(cfg), "--no-record", "--duration", "1"],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    assert r.returncode == 2 and "mode" in (r.stderr + r.stdout).lower()


def test_bad_config_exits_2_naming_the_key(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(f"base: {ROOT / 'config' / 'sim.yaml'}\ncontrol:\n  loop_rate: '5 kg'\n")
    r = subprocess.run(
        [str(BIN / "airspringd"), "--config", str(cfg)],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    assert r.returncode == 2 and "control.loop_rate" in r.stderr


def test_systemd_notify_watchdog_and_sighup(tmp_path: Path) -> None:
    """Under systemd: READY=1 once the loop runs, WATCHDOG=1 while cycles complete (interval
    from WATCHDOG_USEC), STATUS on state changes, a SIGHUP reload while disarmed, STOPPING=1 and
    exit 0 on SIGTERM. A fake systemd: an AF_UNIX datagram socket."""
    sock_path = tmp_path / "notify"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(str(sock_path))
    srv.settimeout(0.2)
    port = _free_port()
    cfg = _write_config(tmp_path, port)
    env = {**os.environ, "NOTIFY_SOCKET": str(sock_path), "WATCHDOG_USEC": "600000"}
    err_path = tmp_path / "stderr.log"  # a file, so the test can watch it while it runs
    with err_path.open("w") as err_f:
        proc = subprocess.Popen(
            [str(BIN / "airspringd"), "--config", str(cfg), "--no-record"],
            stdout=subprocess.DEVNULL, stderr=err_f, text=True, cwd=tmp_path, env=env,
        )  # fmt: skip

    def events() -> list[str]:
        return [
            json.loads(ln)["event"]
            for ln in err_path.read_text().splitlines()
            if ln.startswith("{") and ln.endswith("}")
        ]

    got: list[str] = []
    try:
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and sum(m == "WATCHDOG=1" for m in got) < 4:
            with contextlib.suppress(TimeoutError):
                got.append(srv.recv(4096).decode())
        proc.send_signal(signal.SIGHUP)
        # the reload is logged once the daemon has handled the signal: wait for it (a slow
        # host may take longer than any fixed sleep) before SIGTERM
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and "reload" not in events():
            assert proc.poll() is None, err_path.read_text()[-2000:]
            with contextlib.suppress(TimeoutError):
                got.append(srv.recv(4096).decode())
        proc.send_signal(signal.SIGTERM)
        end = time.monotonic() + 10
        while time.monotonic() < end and not any(m.startswith("STOPPING=1") for m in got):
            with contextlib.suppress(TimeoutError):
                got.append(srv.recv(4096).decode())
        proc.wait(timeout=10)
    finally:
        srv.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = err_path.read_text()
    assert proc.returncode == 0
    assert got[0].startswith("READY=1")
    assert sum(m == "WATCHDOG=1" for m in got) >= 4
    assert any(m.startswith("STATUS=disarmed") for m in got)
    assert any(m.startswith("STOPPING=1") for m in got)
    events = [json.loads(ln)["event"] for ln in err.splitlines() if ln.startswith("{")]
    assert "reload" in events


def test_status_requests_are_rationed_per_address(daemon: Daemon) -> None:
    """A burst of unsigned STAND_STATUS requests from one address gets at most the desk's
    per-address rate of 12.8 kB answers; the rest are refused with a short ack naming the
    limit, and counted in status (an amplifier otherwise: a few dozen bytes in, kB out)."""
    from pymavlink import mavutil

    from airspring_rt.app.status import StatusDesk
    from drivers.mavlink_link import MAV_CMD_STAND_STATUS

    daemon.wait_state("disarmed", timeout_s=15)
    gcs = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{daemon.port}", source_system=255, source_component=191
    )
    n = 40
    try:
        gcs.mav.heartbeat_send(
            mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
        )
        hb = gcs.wait_heartbeat(timeout=5)
        assert hb is not None
        ts, tc = hb.get_srcSystem(), hb.get_srcComponent()
        t0 = time.monotonic()
        for k in range(n):  # a burst: the bucket's depth is answered, the rest refused
            gcs.mav.command_long_send(ts, tc, MAV_CMD_STAND_STATUS, 0, k, 0, 0, 0, 0, 0, 0)
        burst_s = time.monotonic() - t0
        # the answers (12 x ~256 chunks) overflow this socket's receive buffer: what arrives
        # is best effort, the daemon's own count below is the measure
        refusals: list[str] = []
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            m = gcs.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
            if m is not None and m.get_type() == "STATUSTEXT" and "rate-limited" in m.text:
                refusals.append(m.text)
    finally:
        gcs.close()
    assert refusals, "no refusal named the limit"
    per = int(StatusDesk.PER_PEER_PER_S)
    loop = daemon.status()["loop"]  # (airspringctl asks from another address)
    assert isinstance(loop, dict)
    refilled = int(StatusDesk.PER_PEER_PER_S * (burst_s + 0.2)) + 1  # while it arrived
    assert n - per - refilled <= loop["status_refused"] <= n - per, (loop, burst_s)
