"""The recorder worker thread: hub queue -> RecordingManager (disk stalls never block the loop).

Loop affinity: :meth:`RecorderThread.run` is the only code that touches the
manager once started; the loop thread only sets ``reopen_requested`` (SIGHUP)
and closes the subscription (``None`` ends the thread after the queued items).
"""

from __future__ import annotations

import logging
import queue
import threading

from navd.daemon.hub import Envelope, ThreadSubscription
from navd.recording.rotation import RecordingManager

log = logging.getLogger(__name__)

IDLE_FLUSH_S = 0.2  # an idle queue flushes the recording at least this often [s]


class RecorderThread(threading.Thread):
    """Owns the RecordingManager; writes what the hub queues; ``None`` ends it."""

    def __init__(self, manager: RecordingManager, sub: ThreadSubscription) -> None:
        super().__init__(name="navd-recorder", daemon=True)
        self.manager = manager
        self.sub = sub
        self.reopen_requested = threading.Event()
        self.failed: str | None = None
        self.write_errors = 0

    def run(self) -> None:
        q = self.sub.queue
        m = self.manager
        try:
            while True:
                env: Envelope | None | bool
                try:
                    env = q.get(timeout=IDLE_FLUSH_S)
                except queue.Empty:  # idle: flush on time
                    env = False
                if self.reopen_requested.is_set():
                    self.reopen_requested.clear()
                    m.reopen()
                if env is None:
                    break
                if isinstance(env, Envelope):
                    try:
                        m.write(env.topic, env.item, env.t_ns, env.seq)
                    except (TypeError, ValueError) as e:  # a message the writer refuses: counted, skipped
                        self.write_errors += 1
                        if self.write_errors <= 3:
                            log.error("cannot record %s message: %s", env.topic, e)
                else:
                    m.maybe_flush()
        except Exception as e:  # a bug here must not take navigation down: log, stop recording
            self.failed = repr(e)
            log.exception("recorder thread failed")
        finally:
            try:
                m.close()
            except Exception:
                log.exception("closing the recording failed")
