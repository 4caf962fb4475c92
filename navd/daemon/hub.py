"""Fan-out of driver output to the daemon's consumers, through bounded queues.

Loop affinity: :meth:`Hub.publish` and :class:`Subscription` run on the event
loop thread (drivers emit there).  :class:`ThreadSubscription` hands items to
one worker thread through a ``queue.Queue`` (one wake-up per item);
:class:`BatchSubscription` hands them over in batches (the recorder, the event
detector's sender): ``offer`` only appends to a deque, and the worker takes
everything queued at most every ``interval_s`` (a thread wake-up per batch instead of per
item: at ~450 items/s that was most of the hand-off's CPU).

Invariants:

* ``publish`` never blocks and never awaits: a full subscriber queue drops the
  *incoming* item for that subscriber only and counts it (``dropped``), so a
  slow consumer never blocks a driver or another consumer;
* every published item gets the next value of one global sequence counter
  (``Envelope.seq``).  The daemon records that number as MCAP
  ``Message.sequence``: ordering the engine's inputs by it reproduces the exact
  order of ``Engine.push`` / ``Engine.advance_to`` calls (exact replay).
"""

from __future__ import annotations

import asyncio
import queue
import threading
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any


@dataclass(slots=True)
class Envelope:
    """One published item: global sequence number, topic, log time [ns] and payload.

    ``payload``: the item's JSON bytes (navd.model.schema.encode) once a consumer has encoded it,
    so the next one reuses them (the publisher encodes on the loop thread, the recorder writes the
    same bytes); None until then.
    """

    seq: int
    topic: str
    t_ns: int
    item: Any
    payload: bytes | None = field(default=None, compare=False)


class Subscription:
    """A bounded FIFO consumed on the event loop (``await get()`` or ``drain()``)."""

    def __init__(self, name: str, maxsize: int, topics: Iterable[str] | None = None) -> None:
        if maxsize < 1:
            raise ValueError("maxsize must be >= 1")
        self.name = name
        self.maxsize = maxsize
        self.topics = frozenset(topics) if topics is not None else None
        self.delivered = 0
        self.dropped = 0
        self.high_water = 0
        # seq numbers dropped since the last drain (the engine records them for replay)
        self.dropped_seqs: list[int] = []
        self._items: deque[Envelope] = deque()
        self._waiter: asyncio.Future[None] | None = None

    def wants(self, topic: str) -> bool:
        return self.topics is None or topic in self.topics

    def offer(self, env: Envelope) -> bool:
        """Queue ``env``; False (and counted) if the queue is full."""
        if len(self._items) >= self.maxsize:
            self.dropped += 1
            if len(self.dropped_seqs) < 100_000:
                self.dropped_seqs.append(env.seq)
            return False
        self._items.append(env)
        self.delivered += 1
        self.high_water = max(self.high_water, len(self._items))
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)
        return True

    def drain(self) -> list[Envelope]:
        """Everything queued, oldest first (non-blocking)."""
        out = list(self._items)
        self._items.clear()
        return out

    def take_dropped_seqs(self) -> list[int]:
        out, self.dropped_seqs = self.dropped_seqs, []
        return out

    async def get(self) -> Envelope:
        while not self._items:
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        return self._items.popleft()

    def __len__(self) -> int:
        return len(self._items)

    def stats(self) -> dict[str, int]:
        return {
            "queued": len(self._items),
            "delivered": self.delivered,
            "dropped": self.dropped,
            "high_water": self.high_water,
            "maxsize": self.maxsize,
        }


class ThreadSubscription(Subscription):
    """A bounded queue read by one worker thread (``queue.Queue``; ``None`` ends it)."""

    def __init__(self, name: str, maxsize: int, topics: Iterable[str] | None = None) -> None:
        super().__init__(name, maxsize, topics)
        self.queue: queue.Queue[Envelope | None] = queue.Queue(maxsize=maxsize + 1)

    def offer(self, env: Envelope) -> bool:
        if self.queue.qsize() >= self.maxsize:
            self.dropped += 1
            return False
        try:
            self.queue.put_nowait(env)
        except queue.Full:  # only the end marker slot is left
            self.dropped += 1
            return False
        self.delivered += 1
        self.high_water = max(self.high_water, self.queue.qsize())
        return True

    def close(self) -> None:
        """Tell the worker to finish after the queued items (always fits: one slot is reserved)."""
        self.queue.put(None)

    def __len__(self) -> int:
        return self.queue.qsize()

    def stats(self) -> dict[str, int]:
        s = super().stats()
        s["queued"] = self.queue.qsize()
        return s


class BatchSubscription(Subscription):
    """A bounded queue read in batches by one worker thread: :meth:`take` waits up to ``interval_s``
    and returns everything queued (oldest first), or None once :meth:`close` was called and the
    queue is empty.

    ``offer`` (loop thread) appends to a deque (atomic under the GIL) and never wakes the worker,
    so the worker sees an item at most ``interval_s`` after it was offered (plus scheduling).
    """

    def __init__(self, name: str, maxsize: int, topics: Iterable[str] | None = None, *,
                 interval_s: float = 0.03) -> None:
        super().__init__(name, maxsize, topics)
        self.interval_s = interval_s
        self._closed = False
        self._wake = threading.Event()  # set by close() only: ends the worker's wait early

    def offer(self, env: Envelope) -> bool:
        items = self._items
        if len(items) >= self.maxsize:
            self.dropped += 1
            return False
        items.append(env)
        self.delivered += 1
        n = len(items)
        if n > self.high_water:
            self.high_water = n
        return True

    def take(self, timeout_s: float | None = None) -> list[Envelope] | None:
        """Wait ``timeout_s`` (default ``interval_s``) unless closed, then everything queued;
        None when closed and drained (the worker ends)."""
        if not self._closed:
            self._wake.wait(self.interval_s if timeout_s is None else timeout_s)
        closed = self._closed  # read first: every offer() came before close(), so it is queued by now
        items = self._items
        pop = items.popleft
        out = [pop() for _ in range(len(items))]  # popleft, not list()+clear(): offer() may append meanwhile
        if not out and closed:
            return None
        return out

    def close(self) -> None:
        """Tell the worker to finish after the queued items."""
        self._closed = True
        self._wake.set()

    async def get(self) -> Envelope:  # pragma: no cover - a thread's queue, not the loop's
        raise TypeError("BatchSubscription is read by a thread with take()")


class DirectSubscription(Subscription):
    """Hands each item to ``fn`` inside :meth:`Hub.publish`, on the loop thread (no queue, no task
    wake-up).  For a consumer that never blocks (the Zenoh publisher: ``CongestionControl.DROP``);
    an exception in ``fn`` is counted in ``dropped``, never raised into the driver."""

    def __init__(self, name: str, fn: Callable[[Envelope], None], topics: Iterable[str] | None = None) -> None:
        super().__init__(name, 1, topics)
        self.fn = fn
        self.errors: list[str] = []

    def offer(self, env: Envelope) -> bool:
        try:
            self.fn(env)
        except Exception as e:
            self.dropped += 1
            if len(self.errors) < 3:
                self.errors.append(repr(e))
            return False
        self.delivered += 1
        return True

    async def get(self) -> Envelope:  # pragma: no cover - nothing is queued
        raise TypeError("DirectSubscription queues nothing")


class Hub:
    """Assigns sequence numbers and offers every item to the matching subscriptions."""

    def __init__(self) -> None:
        self._subs: list[Subscription] = []
        self._seq = 0
        self.published: dict[str, int] = {}
        self._routes: dict[str, tuple[Subscription, ...]] = {}  # topic -> the subscriptions that want it

    def subscribe(self, sub: Subscription, *, first: bool = False) -> Subscription:
        """Add ``sub``; ``first``: offered before the others (a direct consumer whose encoded
        payload the queued ones then reuse)."""
        if first:
            self._subs.insert(0, sub)
        else:
            self._subs.append(sub)
        self._routes.clear()
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        if sub in self._subs:
            self._subs.remove(sub)
        self._routes.clear()

    def next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def publish(self, topic: str, item: Any, t_ns: int) -> Envelope:
        self._seq += 1
        env = Envelope(self._seq, topic, t_ns, item)
        published = self.published
        published[topic] = published.get(topic, 0) + 1
        route = self._routes.get(topic)
        if route is None:  # first item of this topic since the subscriptions changed
            route = self._routes[topic] = tuple(sub for sub in self._subs if sub.wants(topic))
        for sub in route:
            sub.offer(env)
        return env

    @property
    def seq(self) -> int:
        return self._seq

    def stats(self) -> dict[str, Any]:
        return {
            "published": dict(self.published),
            "subscribers": {s.name: s.stats() for s in self._subs},
        }
