"""Logging on stderr: plain lines on a terminal, syslog priority prefixes under systemd.

When systemd connects stderr to the journal it sets ``JOURNAL_STREAM=<dev>:<inode>``
of that stream; a line starting with ``<N>`` (the syslog priority, sd-daemon(3))
is then stored with priority N, so ``journalctl -p warning -u navd`` shows
navd's warnings.  The prefix is used only if stderr really is that stream (a
child whose stderr was redirected keeps plain lines).
"""

from __future__ import annotations

import logging
import os
import sys
from typing import TextIO

# logging level -> syslog priority (sd-daemon.h SD_ERR, SD_WARNING, SD_INFO, SD_DEBUG)
_PRIORITY = {logging.CRITICAL: 2, logging.ERROR: 3, logging.WARNING: 4, logging.INFO: 6, logging.DEBUG: 7}


def stderr_is_journal(stream: TextIO, env: dict[str, str] | None = None) -> bool:
    """True if ``stream`` is the journal stream systemd announced in ``JOURNAL_STREAM``."""
    value = (os.environ if env is None else env).get("JOURNAL_STREAM", "")
    dev, _, ino = value.partition(":")
    if not (dev.isdigit() and ino.isdigit()):
        return False
    try:
        st = os.fstat(stream.fileno())
    except (OSError, ValueError, AttributeError):
        return False
    return st.st_dev == int(dev) and st.st_ino == int(ino)


class JournalPriorityFormatter(logging.Formatter):
    """Prefixes every line of a record with ``<priority>`` (multi-line messages keep their priority)."""

    def format(self, record: logging.LogRecord) -> str:
        prio = _PRIORITY.get(record.levelno)
        if prio is None:  # custom levels: the nearest standard one below
            prio = next((p for lvl, p in sorted(_PRIORITY.items(), reverse=True) if record.levelno >= lvl), 7)
        text = super().format(record)
        return "\n".join(f"<{prio}>{line}" for line in text.split("\n"))


def configure_logging(verbose: bool, stream: TextIO | None = None) -> None:
    """Root logger on stderr: journal priorities under systemd, plain ``LEVEL name: message`` otherwise."""
    root = logging.getLogger()
    if root.handlers:  # like logging.basicConfig: an embedding program (or pytest) owns the handlers
        return
    out = sys.stderr if stream is None else stream
    handler = logging.StreamHandler(out)
    if stderr_is_journal(out):
        handler.setFormatter(JournalPriorityFormatter("%(name)s: %(message)s"))
    else:
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if verbose else logging.INFO)
