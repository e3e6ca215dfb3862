"""Issue 11, E: the operator's ground station on another computer. airspringd listens on a
stand-network address, which the loader allows only with signing and an allow-list; a
ground station (pymavlink's ``mavutil``) in a second network namespace reaches it over a veth
pair. Both namespaces and the pair are made by this test and removed by it; nothing here
touches the host's network (the 10.99.x addresses exist only inside the two namespaces)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import ROOT

BIN = Path(sys.executable).parent
STAND, GCS, OTHER_GCS = "10.99.0.1", "10.99.0.2", "10.99.1.2"  # OTHER_GCS: not allowed
PORT = 14560

#: The project's network rule is loopback only (multicast only inside a test-made namespace).
#: This test gives veth ends non-loopback addresses, even though they exist only inside its own
#: two namespaces, so it runs only when asked: ``AIRSPRING_STAND_NETWORK_TEST=1 pytest …``.
pytestmark = [
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("ip") is None,
        reason="needs root and iproute2 to create network namespaces",
    ),
    pytest.mark.skipif(
        os.environ.get("AIRSPRING_STAND_NETWORK_TEST") != "1",
        reason="non-loopback addresses (inside test-made namespaces): "
        "set AIRSPRING_STAND_NETWORK_TEST=1 to run",
    ),
]


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=False)


@pytest.fixture
def two_netns() -> Iterator[tuple[str, str]]:
    tag = uuid.uuid4().hex[:6]
    ns_s, ns_g = f"airspring-s-{tag}", f"airspring-g-{tag}"
    if _ip("netns", "add", ns_s).returncode != 0:
        pytest.skip("cannot create a network namespace")
    try:
        assert _ip("netns", "add", ns_g).returncode == 0
        r = _ip(
            "-n", ns_s, "link", "add", "vs", "type", "veth", "peer", "name", "vg", "netns", ns_g
        )
        assert r.returncode == 0, r.stderr
        for ns, dev, addrs in ((ns_s, "vs", ("10.99.0.1/24", "10.99.1.1/24")),
                               (ns_g, "vg", ("10.99.0.2/24", "10.99.1.2/24"))):  # fmt: skip
            for a in addrs:
                assert _ip("-n", ns, "addr", "add", a, "dev", dev).returncode == 0
            assert _ip("-n", ns, "link", "set", dev, "up").returncode == 0
            assert _ip("-n", ns, "link", "set", "lo", "up").returncode == 0
        yield ns_s, ns_g
    finally:
        _ip("netns", "delete", ns_g)  # the veth pair goes with it
        _ip("netns", "delete", ns_s)


GCS_SCRIPT = textwrap.dedent(
    """
    import json, os, socket, sys, time
    os.environ["MAVLINK20"] = "1"  # signing is MAVLink 2 only; mavutil defaults to 1
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink
    stand, port, key_path, other = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
    key = open(key_path, "rb").read()
    out = {}

    def ack_of(conn, cmd):
        deadline = time.monotonic() + 8
        while time.monotonic() < deadline:
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
            if m is not None and m.command == cmd:
                return m.result
        return None

    gcs = mavutil.mavlink_connection(f"udpout:{stand}:{port}", source_system=255,
                                     source_component=190)
    gcs.setup_signing(key, sign_outgoing=True, link_id=1)
    gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
    out["heartbeat"] = hb is not None and hb.get_srcSystem() == 1
    gcs.mav.command_long_send(1, 1, 176, 0, 1, 2, 0, 0, 0, 0, 0)  # DO_SET_MODE type1, signed
    out["signed_ack"] = ack_of(gcs, 176)

    plain = mavutil.mavlink_connection(f"udpout:{stand}:{port}", source_system=254,
                                       source_component=190)
    plain.mav.heartbeat_send(6, 8, 0, 0, 0)
    plain.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # ARM, unsigned
    out["unsigned_ack"] = ack_of(plain, 400)

    class _Out:
        frames = []
        def write(self, b):
            self.frames.append(bytes(b))
    w = _Out()
    mav = mavlink.MAVLink(w, 253, 190)
    mav.send(mav.heartbeat_encode(6, 8, 0, 0, 0))
    mav.send(mav.param_request_list_encode(1, 1))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((other, 0))  # a ground station on a network the stand does not allow
    s.settimeout(3.0)
    for f in w.frames:
        s.sendto(f, (stand, port))
    try:
        s.recvfrom(65535)
        out["not_listed_answered"] = True
    except (TimeoutError, socket.timeout):
        out["not_listed_answered"] = False
    print(json.dumps(out))
    """
)


def test_a_ground_station_on_the_stand_network_signed_and_refused(
    two_netns: tuple[str, str], tmp_path: Path
) -> None:
    ns_s, ns_g = two_netns
    key = tmp_path / "mavlink.key"
    key.write_bytes(os.urandom(32))
    key.chmod(stat.S_IRUSR | stat.S_IWUSR)
    cfg = tmp_path / "stand.yaml"
    cfg.write_text(
        f"base: {ROOT / 'config' / 'sim.yaml'}\n"
        f'daemon:\n  mavlink:\n    address: "{STAND}:{PORT}"\n'
        f"    signing_key: {key}\n    allow: 10.99.0.0/24\n"
        # a loaded test host must not trip loop_overrun (a fault refuses the mode change)
        'safety:\n  stall: "10 s"\n  overrun_fraction: 1.0\n  overrun_factor: 10.0\n'
    )
    err = tmp_path / "err.txt"
    d = subprocess.Popen(
        ["ip", "netns", "exec", ns_s, str(BIN / "airspringd"), "--config", str(cfg), "--no-record"],
        stdout=subprocess.DEVNULL, stderr=err.open("w"), cwd=tmp_path,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and '"event": "nodes"' not in err.read_text():
            assert d.poll() is None, err.read_text()[-2000:]
            time.sleep(0.2)
        script = tmp_path / "gcs.py"
        script.write_text(GCS_SCRIPT)
        g = subprocess.run(
            ["ip", "netns", "exec", ns_g, sys.executable, str(script), STAND, str(PORT),
             str(key), OTHER_GCS],
            capture_output=True, text=True, timeout=90, check=False, cwd=ROOT,
        )  # fmt: skip
        assert g.returncode == 0, g.stderr[-2000:]
        out = json.loads(g.stdout.strip().splitlines()[-1])
    finally:
        if d.poll() is None:
            d.send_signal(signal.SIGTERM)  # ip netns exec execs the daemon: same PID
            try:
                d.wait(timeout=20)
            except subprocess.TimeoutExpired:
                d.kill()
                d.wait()
    events = [json.loads(ln) for ln in err.read_text().splitlines() if ln.startswith("{")]
    said = [e for e in events if e["event"] in ("command", "refused", "trip", "state")]
    assert out["heartbeat"], out
    assert out["signed_ack"] == 0, (out, said)  # MAV_RESULT_ACCEPTED
    assert out["unsigned_ack"] == 2, out  # MAV_RESULT_DENIED: "unsigned command refused"
    assert out["not_listed_answered"] is False, out
    mav = next(e for e in events if e["event"] == "mavlink")
    assert mav["address"] == f"{STAND}:{PORT}" and mav["signing"] and mav["allow"]
