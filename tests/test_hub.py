"""navd.daemon.hub: bounded fan-out, drops counted, sequence order, a slow consumer never blocks."""

from __future__ import annotations

import asyncio
import threading

from navd.daemon.hub import Hub, Subscription, ThreadSubscription


def test_sequence_numbers_are_global_and_increasing() -> None:
    hub = Hub()
    a = hub.subscribe(Subscription("a", 10))
    b = hub.subscribe(Subscription("b", 10, topics=["/imu"]))
    for i in range(5):
        hub.publish("/imu" if i % 2 == 0 else "/gnss/fix", i, i)
    got_a = a.drain()
    assert [e.seq for e in got_a] == [1, 2, 3, 4, 5]
    assert [e.item for e in b.drain()] == [0, 2, 4]
    assert hub.published == {"/imu": 3, "/gnss/fix": 2}


def test_full_queue_drops_incoming_and_counts_without_affecting_others() -> None:
    hub = Hub()
    slow = hub.subscribe(Subscription("slow", 3))
    fast = hub.subscribe(Subscription("fast", 100))
    for i in range(10):
        hub.publish("/imu", i, 0)
    assert [e.item for e in slow.drain()] == [0, 1, 2]
    assert slow.dropped == 7 and slow.delivered == 3
    assert slow.take_dropped_seqs() == [4, 5, 6, 7, 8, 9, 10]
    assert slow.take_dropped_seqs() == []
    assert len(fast.drain()) == 10 and fast.dropped == 0
    assert hub.stats()["subscribers"]["slow"]["dropped"] == 7


def test_async_get_wakes_consumer() -> None:
    async def main() -> list[int]:
        hub = Hub()
        sub = hub.subscribe(Subscription("s", 10))
        loop = asyncio.get_running_loop()
        for i in range(3):
            loop.call_later(0.01 * (i + 1), hub.publish, "/x", i, 0)
        return [(await asyncio.wait_for(sub.get(), 1.0)).item for _ in range(3)]

    assert asyncio.run(main()) == [0, 1, 2]


def test_stalled_thread_consumer_never_blocks_publisher() -> None:
    hub = Hub()
    sub = hub.subscribe(ThreadSubscription("rec", 50))
    release = threading.Event()
    got: list[int] = []

    def worker() -> None:
        release.wait(5)  # a stalled disk
        while (env := sub.queue.get()) is not None:
            got.append(env.item)

    th = threading.Thread(target=worker)
    th.start()
    for i in range(1000):  # would deadlock if publish blocked
        hub.publish("/imu", i, 0)
    assert sub.dropped == 950 and sub.delivered == 50
    sub.close()
    release.set()
    th.join(5)
    assert got == list(range(50))
