"""OS-level names for the daemon's own threads (``top -H``, /proc/PID/task/*/comm, bench_daemon's
per-thread CPU line)."""

from __future__ import annotations

import ctypes
import ctypes.util

_PR_SET_NAME = 15
_libc: ctypes.CDLL | None = None


def name_os_thread(name: str) -> None:
    """Give the calling thread ``name`` (first 15 bytes) in the OS (``top -H``, /proc/PID/task/*/comm);
    Linux only, silently nothing elsewhere."""
    global _libc
    try:
        if _libc is None:
            _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        _libc.prctl(_PR_SET_NAME, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass
