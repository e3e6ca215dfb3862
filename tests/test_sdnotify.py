"""sd_notify against a real AF_UNIX datagram socket (a fake systemd)."""

from __future__ import annotations

import socket
from pathlib import Path

from airspring_rt.app.sdnotify import SdNotifier


def test_messages_reach_the_socket(tmp_path: Path) -> None:
    path = tmp_path / "notify"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(str(path))
    srv.settimeout(2.0)
    try:
        n = SdNotifier(str(path))
        assert n.ready("disarmed")
        assert srv.recv(4096) == b"READY=1\nSTATUS=disarmed"
        assert n.watchdog()
        assert srv.recv(4096) == b"WATCHDOG=1"
        assert n.stopping()
        assert srv.recv(4096) == b"STOPPING=1"
        n.close()
    finally:
        srv.close()


def test_abstract_socket(tmp_path: Path) -> None:
    name = f"airspring-test-{tmp_path.name}"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind("\0" + name)
    srv.settimeout(2.0)
    try:
        n = SdNotifier("@" + name)
        assert n.status("armed type1")
        assert srv.recv(4096) == b"STATUS=armed type1"
    finally:
        srv.close()


def test_without_systemd_is_a_no_op(monkeypatch: object) -> None:
    import pytest

    mp = pytest.MonkeyPatch()
    mp.delenv("NOTIFY_SOCKET", raising=False)
    try:
        n = SdNotifier()
        assert not n.enabled and not n.ready()
    finally:
        mp.undo()


def test_dead_socket_is_counted_not_raised(tmp_path: Path) -> None:
    n = SdNotifier(str(tmp_path / "nobody-listens"))
    assert not n.ready()
    assert n.errors == 1
