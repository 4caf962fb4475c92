"""Live vehicle-event detection (navd.analysis.events) in a child process.

The detector analyses a window about once a second (1-7 ms of numpy/scipy
work, mostly holding the GIL).  In the daemon's process that delayed the
event loop: IMU-to-Zenoh latency p99 went from 0.46 ms to 2.2 ms (bench).  A
spawned child has its own interpreter; the daemon only pickles the IMU and
GNSS samples into a pipe.

Threads in the daemon: a sender (bounded BatchSubscription -> pipe, woken once
per ``BATCH_S``, not per sample; a slow child fills the queue, which drops and
counts, never blocks the loop) and a receiver (pipe ->
``loop.call_soon_threadsafe(output, event)``).
"""

from __future__ import annotations

import asyncio
import json
import logging
import multiprocessing as mp
import threading
from collections.abc import Callable
from typing import Any

from navd.config import Config
from navd.daemon.hub import BatchSubscription
from navd.daemon.os_thread import name_os_thread

log = logging.getLogger(__name__)

BATCH_S = 0.2  # samples collected before one pipe write to the detector child
BATCH_MAX = 256


def _child_main(config_json: str, rx: Any, tx: Any) -> None:
    """Child process: samples in, events out; ``None`` ends it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the whole group: the daemon ends us
    from navd import config as cfgmod
    from navd.analysis.events import EventDetector

    det = EventDetector(cfgmod.from_dict(json.loads(config_json)))
    try:
        while (batch := rx.recv()) is not None:
            for item in batch if isinstance(batch, list) else (batch,):
                for ev in det.push(item):
                    tx.send(ev)
        tx.send(("counters", dict(det.counters)))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        pass


class EventsProcess:
    def __init__(self, config: Config, sub: BatchSubscription, loop: asyncio.AbstractEventLoop,
                 output: Callable[[Any], None]) -> None:
        self.sub, self.loop, self.output = sub, loop, output
        ctx = mp.get_context("spawn")  # never fork a process that runs Zenoh threads
        c_rx, self._to_child = ctx.Pipe(duplex=False)
        self._from_child, c_tx = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_child_main, args=(config.to_json(), c_rx, c_tx), name="navd-events",
                                daemon=True)
        self.proc.start()
        c_rx.close()
        c_tx.close()
        self.sent = 0
        self.events = 0
        self.failed: str | None = None
        self.counters: dict[str, int] = {}
        self._threads = [threading.Thread(target=self._send, name="navd-events-tx", daemon=True),
                         threading.Thread(target=self._recv, name="navd-events-rx", daemon=True)]
        for t in self._threads:
            t.start()

    def _send(self) -> None:
        """Samples to the child in batches of BATCH_S: one wake-up, one pickle and one pipe write per
        batch instead of per sample (the detector looks at ~1 s windows, so 0.2 s of delay is free)."""
        name_os_thread("navd-events-tx")
        sub = self.sub
        try:
            while (batch := sub.take(BATCH_S)) is not None:
                for k in range(0, len(batch), BATCH_MAX):
                    items = [env.item for env in batch[k:k + BATCH_MAX]]
                    self._to_child.send(items)
                    self.sent += len(items)
            self._to_child.send(None)
        except (OSError, BrokenPipeError) as e:
            self.failed = f"event detector process gone: {e}"
            log.error("%s", self.failed)

    def _recv(self) -> None:
        name_os_thread("navd-events-rx")
        try:
            while True:
                item = self._from_child.recv()
                if isinstance(item, tuple) and item and item[0] == "counters":
                    self.counters = item[1]
                    continue
                self.events += 1
                try:
                    self.loop.call_soon_threadsafe(self.output, item)
                except RuntimeError:  # the loop has closed
                    return
        except (EOFError, OSError):
            return  # child finished or died

    def stop(self, timeout_s: float = 0.5) -> None:
        """End the child (bounded: terminated if it does not finish in time)."""
        self.sub.close()
        self._threads[0].join(timeout_s)
        self.proc.join(timeout_s)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(0.5)
        self._threads[1].join(0.2)

    def stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {"sent": self.sent, "events": self.events, "alive": self.proc.is_alive()}
        if self.failed:
            out["failed"] = self.failed
        return out
