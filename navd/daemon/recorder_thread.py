"""The recorder worker thread: hub queue -> RecordingManager (disk stalls never block the loop).

Loop affinity: :meth:`RecorderThread.run` is the only code that touches the
manager once started; the loop thread only sets ``reopen_requested`` (SIGHUP)
and closes the subscription (the thread ends after the queued items).

Items come in batches (:class:`navd.daemon.hub.BatchSubscription`, every
``BATCH_S``): a kill -9 loses at most ``[recording] flush_interval_s`` plus that
interval of data.
"""

from __future__ import annotations

import logging
import threading

from navd.daemon.hub import BatchSubscription
from navd.daemon.os_thread import name_os_thread
from navd.recording.rotation import RecordingManager

log = logging.getLogger(__name__)

BATCH_S = 0.03  # the recorder takes what the hub queued this often [s] (one wake-up per batch)


class RecorderThread(threading.Thread):
    """Owns the RecordingManager; writes what the hub queues; ``None`` ends it."""

    def __init__(self, manager: RecordingManager, sub: BatchSubscription) -> None:
        super().__init__(name="navd-recorder", daemon=True)
        self.manager = manager
        self.sub = sub
        self.reopen_requested = threading.Event()
        self.failed: str | None = None
        self.write_errors = 0

    def run(self) -> None:
        name_os_thread(self.name)
        sub = self.sub
        m = self.manager
        try:
            while True:
                batch = sub.take()
                if self.reopen_requested.is_set():
                    self.reopen_requested.clear()
                    m.reopen()
                if batch is None:
                    break
                for env in batch:
                    try:
                        m.write(env.topic, env.item, env.t_ns, env.seq, env.payload)
                    except (TypeError, ValueError) as e:  # a message the writer refuses: counted, skipped
                        self.write_errors += 1
                        if self.write_errors <= 3:
                            log.error("cannot record %s message: %s", env.topic, e)
                m.maybe_flush()  # on time also while idle
        except Exception as e:  # a bug here must not take navigation down: log, stop recording
            self.failed = repr(e)
            log.exception("recorder thread failed")
        finally:
            try:
                m.close()
            except Exception:
                log.exception("closing the recording failed")
