"""systemd notification protocol (sd_notify) with the standard library only.

Under systemd (``Type=notify``) ``NOTIFY_SOCKET`` names a datagram socket
(``@name`` = abstract namespace).  Outside systemd every call is a no-op.
Errors are logged once, never raised: a lost notification must not stop
navigation.  ``WATCHDOG_USEC`` (for this PID) gives the ping period: half of it.
"""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger(__name__)


class Notifier:
    def __init__(self, env: dict[str, str] | None = None) -> None:
        e = os.environ if env is None else env
        addr = e.get("NOTIFY_SOCKET") or ""
        if addr.startswith("@"):
            addr = "\0" + addr[1:]
        self._addr = addr
        self._sock: socket.socket | None = None
        self._warned = False
        self.sent = 0
        self.failed = 0
        self.watchdog_period_s: float | None = None
        usec, pid = e.get("WATCHDOG_USEC"), e.get("WATCHDOG_PID")
        if usec and (not pid or pid == str(os.getpid())):
            try:
                self.watchdog_period_s = int(usec) / 1e6 / 2
            except ValueError:
                log.warning("ignoring bad WATCHDOG_USEC=%r", usec)

    @property
    def enabled(self) -> bool:
        return bool(self._addr)

    def notify(self, state: str) -> bool:
        if not self._addr:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)  # a stuck receiver must never stall the event loop
            self._sock.sendto(state.encode(), self._addr)
            self.sent += 1
            return True
        except OSError as e:  # includes BlockingIOError: the receiver's queue is full
            self.failed += 1
            if not self._warned:
                log.warning("sd_notify to %r failed: %s", self._addr, e)
                self._warned = True
            return False

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, status: str) -> bool:
        return self.notify(f"STATUS={status}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def reloading(self) -> bool:
        return self.notify("RELOADING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
