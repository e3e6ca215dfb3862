"""systemd's notify protocol (sd_notify(3)) without libsystemd: one datagram per message to
``$NOTIFY_SOCKET`` (a path, or an abstract socket when it starts with ``@``).

The daemon sends ``READY=1`` once the loop runs, ``STATUS=…`` on state changes, ``WATCHDOG=1``
only after completed control cycles (never from a timer that would keep a dead loop alive),
and ``STOPPING=1`` on shutdown. Without ``$NOTIFY_SOCKET`` (not under systemd) every call is a
cheap no-op. Errors are counted, never raised: the stand must not stop because journald is slow.
"""

from __future__ import annotations

import os
import socket


class SdNotifier:
    def __init__(self, address: str | None = None) -> None:
        addr = address if address is not None else os.environ.get("NOTIFY_SOCKET")
        self.enabled = bool(addr)
        self.errors = 0
        self.sent = 0
        self._addr: str | bytes = ""
        self._sock: socket.socket | None = None
        if addr:
            self._addr = "\0" + addr[1:] if addr.startswith("@") else addr
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError:
                self.errors += 1
                self.enabled = False
        usec = os.environ.get("WATCHDOG_USEC")
        pid = os.environ.get("WATCHDOG_PID")
        self.watchdog_interval_ns: int | None = None
        if usec and usec.isdigit() and (not pid or pid == str(os.getpid())):
            self.watchdog_interval_ns = int(usec) * 1000

    def notify(self, *lines: str) -> bool:
        if not self.enabled or self._sock is None:
            return False
        try:
            self._sock.sendto("\n".join(lines).encode(), self._addr)
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str = "") -> bool:
        return self.notify("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
